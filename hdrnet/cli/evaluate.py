"""``hdrnet evaluate``: score hdrnet on a public HDR video dataset by the field's protocol.

    hdrnet evaluate ROOT --format deephdrvideo|realhdrv|exr --output DIR [--model CKPT]

A thin command over the Lightning test loop that ``hdrnet test -c configs/test_<format>.yaml
--data.root ROOT`` runs (the same module, data module and
:class:`hdrnet.evaluation.callback.EvaluationWriter`), once per exposure count found in ROOT,
each with the model for that count. Writes DIR/results.csv, DIR/summary.md,
DIR/pred/<scene>/<frame>.exr (dataset units), DIR/grid.png; its last line is
``mean PSNR-T <x> dB over <n> frames``. A second run resumes: scenes already in results.csv
are skipped (``--overwrite`` starts again).
"""

from __future__ import annotations

import sys
from pathlib import Path

from jsonargparse import Namespace

from hdrnet.cli.parsing import VALUES_RULE, CommandParser, integer, real

__all__ = ["build_parser", "evaluate", "main"]


def build_parser() -> CommandParser:
    """The options of ``hdrnet evaluate``."""
    from hdrnet.data.real.datamodule import FORMATS

    p = CommandParser("hdrnet evaluate", "Score hdrnet on a public HDR video dataset by the "
                      "field's protocol (README: 'Evaluating on public HDR video datasets').",
                      epilog=VALUES_RULE)
    p.add_argument("root", help="the dataset folder")
    p.add_argument("--format", required=True, choices=FORMATS, help="the dataset's layout")
    p.add_argument("--output", required=True, help="folder for results.csv, summary.md, pred/")
    p.add_argument("--model", default=None,
                   help="checkpoint or weights file (default: the shipped model for the "
                        "scenes' exposure count)")
    p.add_argument("--num-exposures", type=integer, default=None, choices=(2, 3),
                   help="score only the scenes with this many exposures (default: all)")
    p.add_argument("--ev-gap", type=real, default=3.0,
                   help="realhdrv: EV gap between Input_k folders (default 3)")
    p.add_argument("--exposures", default="-2,1",
                   help="exr: the EV cycle the sequences are rendered with, e.g. "
                        "--exposures -2,0,2 (default -2,1)")
    p.add_argument("--response", default=None,
                   help="exr: camera response (default srgb); realhdrv: gamma:<g> (default "
                        "gamma:2.2)")
    p.add_argument("--interior-only", action="store_true",
                   help="score only frames with a complete window (no clip-end frames)")
    p.add_argument("--replace-well-exposed", action="store_true",
                   help="also report metrics with the prediction replaced by the linearised "
                        "reference where it is well exposed (separate columns)")
    p.add_argument("--no-temporal", action="store_true", help="skip the temporal columns")
    p.add_argument("--overwrite", action="store_true", help="rescore scenes already scored")
    p.add_argument("--device", default="cpu", help="cpu (default), cuda, ...")
    return p


def evaluate(args: Namespace) -> list[dict[str, str]]:
    """Run the test loop for every exposure count in the root; returns results.csv's rows."""
    import lightning as L

    from hdrnet.data.real.datamodule import BenchmarkDataModule, load_clips
    from hdrnet.evaluation.callback import EvaluationWriter
    from hdrnet.evaluation.results import read_results
    from hdrnet.inference import CheckpointError, load_model
    from hdrnet.io import InputError, parse_exposure_cycle
    from hdrnet.losses import HDRLoss
    from hdrnet.module import HDRVideoModule

    cycle = parse_exposure_cycle(args.exposures) if args.format == "exr" else None
    clips = load_clips(args.root, args.format, args.num_exposures, args.ev_gap, cycle,
                       args.response)
    counts = sorted({c.num_exposures for c in clips})
    device = str(args.device)
    accelerator = "gpu" if device.startswith("cuda") else "cpu"
    devices = [int(device.split(":", 1)[1])] if device.startswith("cuda:") else 1
    done = set() if args.overwrite else {r["scene"] for r in
                                         read_results(Path(args.output) / "results.csv")}
    if args.model is not None:  # one model: every scene must fit it, checked before any run
        takes = load_model(args.model).num_exposures
        other = [k for k in counts if k != takes]
        if other:
            hint = (f" (add --num-exposures {takes} to score only those that fit)"
                    if takes in counts else "")
            raise CheckpointError(f"{args.model}: a {takes}-exposure model, but scenes in "
                                  f"{args.root} have {other[0]} exposures{hint}")
    for j, k in enumerate(counts):
        if all(c.scene in done for c in clips if c.num_exposures == k):
            continue  # every scene of this count already scored (resume)
        net = load_model(args.model, num_exposures=k)
        module = HDRVideoModule(net=net, loss=HDRLoss(ec_motion=0.0, flow=0.0))
        dm = BenchmarkDataModule(args.root, args.format, num_exposures=k, ev_gap=args.ev_gap,
                                 exposures=cycle, response=args.response,
                                 interior_only=args.interior_only)
        writer = EvaluationWriter(args.output, replace_well_exposed=args.replace_well_exposed,
                                  temporal=not args.no_temporal,
                                  resume=not (args.overwrite and j == 0))
        trainer = L.Trainer(accelerator=accelerator, devices=devices, logger=False,
                            enable_checkpointing=False, enable_model_summary=False,
                            enable_progress_bar=True, callbacks=[writer])
        try:
            trainer.test(module, datamodule=dm, verbose=False)
        except (InputError, CheckpointError):
            sys.stderr.write("\n")  # the error's line starts after the progress bar
            raise
    rows = read_results(Path(args.output) / "results.csv")
    if not rows:
        raise InputError(args.root, "no frame was scored")
    return rows


def main(argv: list[str] | None = None) -> int:
    """Run ``hdrnet evaluate``: 0 on success, 2 for a bad dataset or model (one line)."""
    from hdrnet.evaluation.results import mean_psnr_t
    from hdrnet.inference import CheckpointError
    from hdrnet.io import InputError

    args = build_parser().parse_args(argv)
    try:
        rows = evaluate(args)
    except (InputError, CheckpointError) as exc:
        print(f"hdrnet evaluate: error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.output)
    print(f"wrote {out / 'results.csv'}, {out / 'summary.md'}, {out / 'grid.png'}, "
          f"{out / 'pred'}/")
    print(f"mean PSNR-T {mean_psnr_t(rows):.2f} dB over {len(rows)} frames")
    return 0

