"""``hdrnet export CKPT OUT.pt``: turn a Lightning training checkpoint into a plain weights file
(the format the package ships, loadable with ``weights_only=True``).

``--without PARTS`` switches parts of the graph that have no weights off in the written file's
configuration (the weights are unchanged), e.g. ``hdrnet export hdrnet/weights/hdrnet_3exp.pt
out.pt --without unseen_fill``; ``--with PARTS`` switches them on (e.g. the local search for
weights trained without it). CKPT may be a plain weights file; then its metadata (source,
step) carries over."""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

from hdrnet.cli.parsing import CommandParser

if TYPE_CHECKING:  # the CLI imports torch only when a command runs
    from hdrnet.models import HDRNet

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """Run ``hdrnet export``: 0 on success, 2 for a file that is no checkpoint."""
    p = CommandParser("hdrnet export", __doc__)
    p.add_argument("checkpoint", help="a Lightning checkpoint of HDRVideoModule (e.g. last.ckpt)")
    p.add_argument("output", help="weights file to write (.pt)")
    p.add_argument("--note", default="", help="free text stored in the file's metadata")
    p.add_argument("--without", default="", metavar="PARTS",
                   help="comma-separated parts with no weights to switch off in the written "
                   "file's configuration: " + ", ".join(WEIGHTLESS_PARTS))
    p.add_argument("--with", dest="with_", default="", metavar="PARTS",
                   help="comma-separated parts with no weights to switch on in the written file's "
                   "configuration (the same parts as --without)")
    args = p.parse_args(argv)
    switches: dict[str, bool] = {}
    for option, listed, on in (("--without", args.without, False), ("--with", args.with_, True)):
        parts = [part.strip() for part in listed.split(",") if part.strip()]
        unknown = [part for part in parts if part not in WEIGHTLESS_PARTS]
        if unknown:
            p.error(f"{option}: {', '.join(unknown)} is not one of {', '.join(WEIGHTLESS_PARTS)}")
        both = [part for part in parts if part in switches]
        if both:
            p.error(f"{', '.join(both)}: named by both --without and --with")
        switches.update(dict.fromkeys(parts, on))
    from pathlib import Path

    from hdrnet import __version__
    from hdrnet.inference import CheckpointError, load_model, save_weights
    from hdrnet.io import InputError
    from hdrnet.io.errors import one_line
    from hdrnet.validation import read_checkpoint

    try:
        net = load_model(args.checkpoint)
        ckpt = read_checkpoint(Path(args.checkpoint))
        meta = {"source": str(args.checkpoint), "global_step": _count(ckpt, "global_step"),
                "epoch": _count(ckpt, "epoch"), "hdrnet_version": __version__,
                "note": args.note}
        old = ckpt.get("meta") if isinstance(ckpt, dict) else None
        if isinstance(old, dict):  # a plain weights file: where its weights came from
            meta.update({k: old[k] for k in ("source", "global_step", "epoch") if k in old})
        if switches:
            net = _switched(net, switches)
        path = save_weights(net, args.output, meta)  # atomic
    except (CheckpointError, InputError) as exc:
        print(f"hdrnet export: error: {one_line(exc)}", file=sys.stderr)
        return 2
    size = path.stat().st_size / 1e6
    print(f"wrote {path} ({size:.1f} MB, step {meta['global_step']})")
    return 0


#: configuration switches of parts with no weights: a file with one off runs the same weights
WEIGHTLESS_PARTS = ("unseen_fill", "coarse_hypothesis", "local_search", "occlusion_fixing",
                    "global_motion")


def _switched(net: HDRNet, switches: dict[str, bool]) -> HDRNet:
    """The same weights in a network whose configuration has the weightless parts named by
    ``switches`` on (True) or off (False)."""
    from hdrnet.models import HDRNet

    switched = HDRNet(**{**net.config, **switches})
    switched.load_state_dict(net.state_dict())
    return switched.eval()


def _count(ckpt: object, key: str) -> int:
    """A checkpoint's step or epoch counter, -1 where it holds none (a plain weights file)."""
    value = ckpt.get(key, -1) if isinstance(ckpt, dict) else -1
    return int(value) if isinstance(value, int) and not isinstance(value, bool) else -1

