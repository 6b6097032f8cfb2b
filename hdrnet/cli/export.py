"""``hdrnet export CKPT OUT.pt``: turn a Lightning training checkpoint into a plain weights file
(the format the package ships, loadable with ``weights_only=True``)."""

from __future__ import annotations

import sys

from hdrnet.cli.parsing import CommandParser

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """Run ``hdrnet export``: 0 on success, 2 for a file that is no checkpoint."""
    p = CommandParser("hdrnet export", __doc__)
    p.add_argument("checkpoint", help="a Lightning checkpoint of HDRVideoModule (e.g. last.ckpt)")
    p.add_argument("output", help="weights file to write (.pt)")
    p.add_argument("--note", default="", help="free text stored in the file's metadata")
    args = p.parse_args(argv)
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
        path = save_weights(net, args.output, meta)  # atomic
    except (CheckpointError, InputError) as exc:
        print(f"hdrnet export: error: {one_line(exc)}", file=sys.stderr)
        return 2
    size = path.stat().st_size / 1e6
    print(f"wrote {path} ({size:.1f} MB, step {meta['global_step']})")
    return 0


def _count(ckpt: object, key: str) -> int:
    """A checkpoint's step or epoch counter, -1 where it holds none (a plain weights file)."""
    value = ckpt.get(key, -1) if isinstance(ckpt, dict) else -1
    return int(value) if isinstance(value, int) and not isinstance(value, bool) else -1

