"""``hdrnet export CKPT OUT.pt``: turn a Lightning training checkpoint into a plain weights file
(the format the package ships, loadable with ``weights_only=True``)."""

from __future__ import annotations

import argparse
import sys

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="hdrnet export", description=__doc__)
    p.add_argument("checkpoint", help="a Lightning checkpoint of HDRVideoModule (e.g. last.ckpt)")
    p.add_argument("output", help="weights file to write (.pt)")
    p.add_argument("--note", default="", help="free text stored in the file's metadata")
    args = p.parse_args(argv)
    import torch

    from hdrnet import __version__
    from hdrnet.inference import CheckpointError, load_model, save_weights

    try:
        net = load_model(args.checkpoint)
        ckpt = torch.load(args.checkpoint, map_location="cpu", weights_only=True)
    except CheckpointError as exc:
        print(f"hdrnet export: error: {exc}", file=sys.stderr)
        return 2
    meta = {"source": str(args.checkpoint), "global_step": int(ckpt.get("global_step", -1)),
            "epoch": int(ckpt.get("epoch", -1)), "hdrnet_version": __version__,
            "note": args.note}
    path = save_weights(net, args.output, meta)
    size = path.stat().st_size / 1e6
    print(f"wrote {path} ({size:.1f} MB, step {meta['global_step']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
