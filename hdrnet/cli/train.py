"""``hdrnet fit|validate|test|predict``: LightningCLI over :class:`hdrnet.module.HDRVideoModule`
and the data module the subcommand needs (training clips, a benchmark's test split, or a
user's clip for predict). Checkpoints given with ``--ckpt_path`` are checked weights-only
first, so a wrong file is refused in one line.
"""

from __future__ import annotations

import sys

__all__ = ["main"]


def main(args: list[str], from_argv: bool = False) -> int:
    """Run LightningCLI on ``args`` (``from_argv``: let it read ``sys.argv`` itself, as the
    console script does); returns the exit status: 2 for a refused input or checkpoint, 1
    for a run stopped by a training fault."""
    from lightning.pytorch.cli import LightningCLI, SaveConfigCallback

    from hdrnet.data.real.datamodule import config_selects_benchmark
    from hdrnet.module import HDRVideoModule

    if args and args[0] == "predict":
        from hdrnet.predict import ClipPredictDataModule as DataModule
    elif args and args[0] == "test" and config_selects_benchmark(args):
        from hdrnet.data.real.datamodule import BenchmarkDataModule as DataModule
    else:
        from hdrnet.data.datamodule import HDRVideoDataModule as DataModule

    class HDRNetCLI(LightningCLI):
        def add_arguments_to_parser(self, parser) -> None:  # noqa: ANN001
            if DataModule.__name__ == "HDRVideoDataModule":
                parser.link_arguments("data.exposures", "model.net.init_args.num_exposures",
                                      compute_fn=lambda e: len(set(e)))
            elif DataModule.__name__ == "BenchmarkDataModule":
                parser.link_arguments("data.num_exposures", "model.net.init_args.num_exposures")

    from hdrnet.inference import CheckpointError
    from hdrnet.io import InputError
    from hdrnet.io.errors import one_line
    from hdrnet.training_safety import TrainingFault
    from hdrnet.validation import check_training_checkpoint, network_shell

    def ckpt_path(config: dict, subcommand: str | None) -> str | None:
        path = config[subcommand].get("ckpt_path") if subcommand else None
        return None if path in ("last", "best", "hpc", "registry") else path

    def parse_ckpt_path(cli: LightningCLI) -> None:
        """--ckpt_path is read weights-only before LightningCLI reads it: a one-line refusal
        for what is not a training checkpoint (plain weights: --model.weights)."""
        subcommand = cli.config.get("subcommand")
        path = ckpt_path(cli.config, subcommand)
        if path is not None:  # before Lightning prints anything: the refusal is one line
            net = getattr(getattr(cli.config[subcommand], "model", None), "net", None)
            shell = network_shell(getattr(net, "class_path", None), getattr(net, "init_args", {}))
            check_training_checkpoint(path, shell, resume=subcommand == "fit")
        LightningCLI._parse_ckpt_path(cli)

    def check_ckpt_fits(cli: LightningCLI) -> None:
        """... and its weights must fit the model the config builds."""
        path = ckpt_path(cli.config_init, cli.subcommand)
        if path is not None:
            check_training_checkpoint(path, cli.model.net, resume=cli.subcommand == "fit")

    HDRNetCLI._parse_ckpt_path = parse_ckpt_path
    for name in ("fit", "validate", "test", "predict"):
        setattr(HDRNetCLI, f"before_{name}", check_ckpt_fits)

    predicting = bool(args) and args[0] == "predict"
    try:
        HDRNetCLI(
            HDRVideoModule,
            DataModule,
            args=None if from_argv else args,
            # predict has no log folder: no config.yaml dropped into the user's working folder
            save_config_callback=None if predicting else SaveConfigCallback,
            save_config_kwargs={"overwrite": True},
            trainer_defaults={
                "logger": {"class_path": "lightning.pytorch.loggers.CSVLogger",
                           "init_args": {"save_dir": "runs"}},
            },
            auto_configure_optimizers=False,
        )
    except (InputError, CheckpointError, ValueError) as exc:
        print(f"hdrnet {args[0] if args else ''}: error: {one_line(exc)}", file=sys.stderr)
        return 2
    except TrainingFault as exc:  # NaN loss, checkpoint not written: the run stopped
        print(f"hdrnet {args[0] if args else ''}: error: {one_line(exc)}", file=sys.stderr)
        return 1
    return 0
