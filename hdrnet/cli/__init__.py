"""The ``hdrnet`` console script: one module of this package per command.

    hdrnet fit|validate|test|predict -c configs/....yaml   (LightningCLI: hdrnet.cli.train)
    hdrnet synth --output DIR ...                         (synthetic clip with ground truth)
    hdrnet reconstruct INPUT --exposures -2,1 --output DIR (HDR from footage)
    hdrnet export CKPT OUT.pt                             (training checkpoint -> weights)
    hdrnet plot runs/NAME/version_N/metrics.csv           (training curves as a PNG)
    hdrnet evaluate ROOT --format deephdrvideo --output DIR (score on a public dataset)
    hdrnet demo --output demo_out                         (synth + reconstruct + PSNR-T)

Every command's options are parsed by :class:`hdrnet.cli.parsing.CommandParser`
(jsonargparse); a command's ``main(argv)`` returns its exit status.
"""

from __future__ import annotations

import importlib
import sys

__all__ = ["main"]

#: command -> the module whose ``main(argv)`` runs it; any other command goes to LightningCLI
SUBCOMMANDS = {
    "synth": "hdrnet.cli.synth",
    "reconstruct": "hdrnet.cli.reconstruct",
    "export": "hdrnet.cli.export",
    "evaluate": "hdrnet.cli.evaluate",
    "plot": "hdrnet.cli.plot",
    "demo": "hdrnet.cli.demo",
}


def main(argv: list[str] | None = None) -> int:
    """Run ``hdrnet <command> ...``; ``argv`` without the program name (default
    ``sys.argv[1:]``). Returns the exit status."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] in SUBCOMMANDS:
        module = importlib.import_module(SUBCOMMANDS[args[0]])
        return int(module.main(args[1:]) or 0)
    from hdrnet.cli.train import main as train

    return train(args, from_argv=argv is None)
