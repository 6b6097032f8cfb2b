"""``EvaluationWriter``: a Lightning callback that scores the test loop's reconstructions by
the protocol of :mod:`hdrnet.evaluation.protocol` and writes them out.

It listens to the network's forward during ``trainer.test`` (the module's own test step runs
unchanged), so ``hdrnet test -c configs/test_<format>.yaml`` and ``hdrnet evaluate`` run the
same loop. Per scored frame it writes ``<output>/pred/<scene>/<frame stem>.exr`` (float32, in
the dataset's HDR units: the network's EV-0 output times the sample's ``hdr_scale``) and a row
of ``results.csv``; per scene a picture row under ``<output>/grid/``; at the end
``summary.md`` and ``grid.png``. Scenes already in ``results.csv`` are skipped (resume).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import lightning as L
from lightning.pytorch.callbacks import Callback
from torch import Tensor

from hdrnet.evaluation import results as res
from hdrnet.evaluation.protocol import (
    frame_metrics,
    gt_divisor,
    normalise_pair,
    replace_well_exposed,
)
from hdrnet.evaluation.temporal import estimate_flow, temporal_error
from hdrnet.photometry import mu_law

__all__ = ["EvaluationWriter"]


class EvaluationWriter(Callback):
    """Scores and writes every test sample of a :class:`~hdrnet.data.real.BenchmarkDataModule`.

    Args:
        output: the output folder.
        replace_well_exposed: also report the metrics of the prediction replaced by the
            linearised reference where that is well exposed (``*_replaced`` columns).
        temporal: compute the temporal-stability columns.
        resume: skip the scenes already in ``results.csv``; False starts it afresh.
    """

    def __init__(self, output: str = "eval_out", replace_well_exposed: bool = False,
                 temporal: bool = True, resume: bool = True) -> None:
        super().__init__()
        self.output = Path(output)
        self.replace = bool(replace_well_exposed)
        self.temporal = bool(temporal)
        self.resume = bool(resume)
        self.rows: list[dict] = []
        self._pending: list[dict] = []
        self._captured: dict[str, Tensor] = {}
        self._hook: Any = None
        self._prev: tuple[str, int, Tensor, Tensor] | None = None

    # ------------------------------------------------------------------ set-up
    def setup(self, trainer: L.Trainer, pl_module: L.LightningModule, stage: str) -> None:
        if stage != "test":
            return
        if trainer.world_size > 1:
            raise ValueError("EvaluationWriter writes one results.csv: run it on one device "
                             "(--trainer.devices 1)")
        dm = trainer.datamodule
        if dm is None or not hasattr(dm, "clips"):
            raise ValueError("EvaluationWriter scores a benchmark's test split: use it with "
                             "hdrnet.data.real.BenchmarkDataModule (configs/test_<format>.yaml)")
        self.rows = res.read_results(self.output / "results.csv") if self.resume else []
        done = sorted({r["scene"] for r in self.rows})
        dm.skip_scenes = sorted(set(dm.skip_scenes) | set(done))
        self._pending, self._prev = [], None

    def on_test_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        def keep(_module: Any, _inputs: Any, out: dict) -> None:
            self._captured["hdr"] = out["hdr"].detach()

        self._hook = pl_module.net.register_forward_hook(keep)

    # ------------------------------------------------------------------ per batch
    def on_test_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule, outputs: Any,
                          batch: Any, batch_idx: int, dataloader_idx: int = 0) -> None:
        pred_ev0 = self._captured.pop("hdr").float().cpu()
        c = batch["ev"].shape[1] // 2
        for b in range(pred_ev0.shape[0]):
            self._score(pred_ev0[b], {k: (v[b] if isinstance(v, (Tensor, list)) else v)
                                      for k, v in batch.items()}, c)

    def _score(self, pred_ev0: Tensor, s: dict, c: int) -> None:
        from hdrnet.io import write_exr
        from hdrnet.io.outputs import frame_attributes

        scene, frame, index = str(s["scene"]), str(s["frame"]), int(s["index"])
        if self._pending and self._pending[-1]["scene"] != scene:
            self._flush()
        scale = float(s["hdr_scale"])
        pred = (pred_ev0.double() * scale).float()  # the dataset's units
        gt = s["gt"].float().cpu()
        metrics = frame_metrics(pred[None], gt[None])
        row: dict[str, Any] = {
            "scene": scene, "frame": frame, "index": index,
            "ref_ev": float(s["ev"][c]), "exposure": str(s["exposure_type"]),
            "num_exposures": (s["ev"].shape[0] + 1) // 2,
            "window": "full" if bool(s["full_window"]) else "clip end",
            **{k: float(v[0]) for k, v in metrics.items()},
            "temporal_err": math.nan, "temporal_err_gt": math.nan,
        }
        if self.temporal and self._prev is not None and self._prev[:2] == (scene, index - 1):
            prev_pred, prev_gt = self._prev[2], self._prev[3]
            fwd, bwd = estimate_flow(gt, prev_gt)
            d = gt_divisor(gt[None])[0]
            row["temporal_err"] = float(temporal_error(pred, prev_pred, fwd, bwd, d))
            row["temporal_err_gt"] = float(temporal_error(gt, prev_gt, fwd, bwd, d))
        if self.replace:
            rep = replace_well_exposed(pred[None], s["ldr"][c][None].float().cpu(),
                                       s["lin"][c][None].float().cpu(),
                                       s["ev"][c].reshape(1).float().cpu(), scale)
            for k, v in frame_metrics(rep, gt[None]).items():
                row[k + res.REPLACED] = float(v[0])
        self._prev = (scene, index, pred, gt)
        write_exr(self.output / "pred" / scene / f"{frame}.exr", pred, half=False,
                  compression="zip",
                  attributes=frame_attributes(index, row["ref_ev"], scene=scene,
                                              hdr_units=f"dataset units (EV-0 x {scale:.9g})"))
        if not any(r["scene"] == scene for r in self._pending):
            p, g = normalise_pair(pred[None], gt[None])
            image = res.grid_row(s["ldr"][c].float().cpu(), mu_law(p[0]), mu_law(g[0]))
            from hdrnet.io import write_ldr

            write_ldr(self.output / "grid" / f"{scene}.png", image, bits=8)
        self._pending.append(row)

    def _flush(self) -> None:
        """A scene is complete: add its rows to results.csv."""
        if not self._pending:
            return
        self.rows += self._pending
        self._pending = []
        res.write_results(self.output / "results.csv", self.rows, self.replace)

    # ------------------------------------------------------------------ end
    @staticmethod
    def _unscored(dm: Any) -> int:
        """Frames without their own ground truth in every scene of the root (all exposure
        counts, also those another run of the same root scores)."""
        from hdrnet.data.real.datamodule import load_clips

        clips = load_clips(dm.root, dm.format, None, dm.ev_gap, dm.exposure_cycle, dm.response)
        return sum(c.unscored for c in clips)

    def on_test_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if self._hook is not None:
            self._hook.remove()
            self._hook = None
        self._flush()
        if not self.rows:
            return
        res.write_results(self.output / "results.csv", self.rows, self.replace)
        dm = trainer.datamodule
        unscored = self._unscored(dm)
        name = f"{getattr(dm, 'format', 'dataset')} {getattr(dm, 'root', '')}".strip()
        res.write_summary(self.output / "summary.md",
                          res.format_summary(self.rows, name, self.replace, unscored))
        scenes = list(dict.fromkeys(r["scene"] for r in self.rows))
        rows = [self.output / "grid" / f"{sc}.png" for sc in scenes]
        res.write_grid(self.output / "grid.png", [p for p in rows if p.is_file()])
