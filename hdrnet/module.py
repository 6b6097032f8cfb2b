"""The LightningModule: a thin wrapper that takes the network and the loss as modules and shares
one step across train/val/test. The network itself (hdrnet.models) imports without Lightning."""

from __future__ import annotations

from typing import Any

import lightning as L
import torch
from lightning.pytorch.cli import LRSchedulerCallable, OptimizerCallable

from hdrnet import __version__
from hdrnet.losses import HDRLoss
from hdrnet.metrics import epe, hdr_metrics
from hdrnet.models.candidates import merge_true_exposures
from hdrnet.models.inputs import Frames, Scales
from hdrnet.models.network import HDRNet

__all__ = ["HDRVideoModule", "CHECKPOINT_KEY", "FREEZABLE", "freeze_parts",
           "transfer_matching", "weights_source"]

#: where hdrnet keeps the network's plain-type configuration inside a Lightning checkpoint
CHECKPOINT_KEY = "hdrnet"
#: the network's parts with parameters, which ``HDRVideoModule(frozen=...)`` can keep fixed
FREEZABLE = ("flow_net", "refine", "merge")


def _default_optimizer(params: Any) -> torch.optim.Optimizer:
    return torch.optim.AdamW(params, lr=3e-4, weight_decay=1e-4)


def weights_source(spec: str, num_exposures: int) -> tuple[str | None, int]:
    """A config's weights spec -> (path or None for a shipped model, its exposure count).

    "default" is the shipped model for ``num_exposures``; "shipped:K" the shipped K-exposure
    model (e.g. a 3-exposure run started from the 2-exposure one); anything else a path.
    """
    if spec == "default":
        return None, num_exposures
    if spec.startswith("shipped:"):
        k = spec.split(":", 1)[1]
        if k not in ("2", "3"):
            raise ValueError(f"{spec}: the shipped models are shipped:2 and shipped:3")
        return None, int(k)
    return spec, num_exposures


def transfer_matching(net: HDRNet, source: str) -> list[str]:
    """Copy the parameters of ``source`` (a path, "default" or "shipped:K") whose names and
    shapes match into ``net``; returns the names copied."""
    from hdrnet.inference import load_model

    other = load_model(*weights_source(source, net.num_exposures)).state_dict()
    own = net.state_dict()
    copied = [k for k, v in other.items() if k in own and own[k].shape == v.shape]
    net.load_state_dict({**own, **{k: other[k] for k in copied}})
    return copied


def freeze_parts(net: HDRNet, names: list[str]) -> list[str]:
    """Keep the named parts of ``net`` (of :data:`FREEZABLE`) as they are: their parameters
    stop requiring gradients. Returns the names, sorted; ValueError for an unknown part or for
    all of them (nothing left to train)."""
    frozen = sorted(set(names))
    unknown = [name for name in frozen if name not in FREEZABLE]
    if unknown:
        raise ValueError(f"frozen: unknown parts {unknown}; the network's parts are "
                         f"{', '.join(FREEZABLE)}")
    if len(frozen) == len(FREEZABLE):
        raise ValueError(f"frozen: {frozen} leaves nothing to train")
    for name in frozen:
        getattr(net, name).requires_grad_(False)
    return frozen


class HDRVideoModule(L.LightningModule):
    """Trains, validates and tests an :class:`HDRNet` on batches of the data module.

    Args:
        net: the network.
        loss: the training loss (default :class:`HDRLoss` with its default weights).
        optimizer: optimiser factory (LightningCLI: ``class_path: torch.optim.AdamW``).
        scheduler: learning-rate scheduler factory, stepped every optimisation step.
        weights: start from these weights: a file of :func:`hdrnet.inference.save_weights`,
            a checkpoint, "default" for the shipped model or "shipped:K" for the shipped
            K-exposure one (its configuration must match ``net``'s).
        transfer_weights: initialise every parameter whose name and shape match from this
            weights file, checkpoint or "shipped:K", leave the rest as built (e.g. a 3-exposure model from
            the 2-exposure one: the flow CNN and refinement head carry over, the merge head,
            whose inputs depend on the exposure count, starts from its prior).
        frozen: parts of the network whose parameters stay as loaded, by name: "flow_net",
            "refine", "merge" (e.g. ``[flow_net]`` fine-tunes the heads to the flows the
            network makes; those flows then need no autograd graph, so a step costs less).
        test_scale: resolution of the test and predict steps: "auto" runs flow and heads at
            :func:`hdrnet.inference.auto_scale`'s multipliers for the frame size, as
            ``hdrnet reconstruct`` does (frames of training size run as trained); "native"
            always runs as trained.
        oracle_merge: train, validate and test the merge head alone on the true missing
            exposure(s) of each window, perfectly aligned and nothing occluded
            (:func:`~hdrnet.models.candidates.merge_true_exposures`), scored by the loss's
            HDR terms: the merge given perfect alignment and refinement, for the benchmark's
            oracle rows. The flow CNN and the refinement head are frozen; the data must have
            the true exposures (``oracle_lin``: synthetic data has them).
    """

    def __init__(self, net: HDRNet, loss: HDRLoss | None = None,
                 optimizer: OptimizerCallable = _default_optimizer,
                 scheduler: LRSchedulerCallable | None = None,
                 weights: str | None = None, transfer_weights: str | None = None,
                 frozen: list[str] | None = None, test_scale: str = "auto",
                 oracle_merge: bool = False) -> None:
        super().__init__()
        if test_scale not in ("auto", "native"):
            raise ValueError(f"test_scale must be 'auto' or 'native', got {test_scale!r}")
        self.test_scale = test_scale
        if weights is not None:
            from hdrnet.inference import load_model

            loaded = load_model(*weights_source(weights, net.num_exposures))
            if loaded.config != net.config:
                raise ValueError(f"{weights}: the weights are for a network configured as "
                                 f"{loaded.config}, the config asks for {net.config}")
            net.load_state_dict(loaded.state_dict())
        if transfer_weights is not None:
            self.transferred = transfer_matching(net, transfer_weights)
        self.oracle_merge = oracle_merge
        frozen = list(frozen or [])
        if oracle_merge:  # nothing but the merge head sees the true exposures
            frozen += ["flow_net", "refine"]
        self.frozen = freeze_parts(net, frozen)
        self.net = net
        self.loss = loss if loss is not None else HDRLoss()
        self.optimizer_factory = optimizer
        self.scheduler_factory = scheduler

    # ------------------------------------------------------------------ set-up checks
    def setup(self, stage: str) -> None:
        dm = getattr(self.trainer, "datamodule", None) if self._trainer is not None else None
        exposures = getattr(dm, "exposures", None)
        if exposures is not None:
            k = len(exposures)
            if k != self.net.num_exposures:
                raise ValueError(
                    f"the data's exposure pattern {list(exposures)} has {k} exposures but the "
                    f"network is built for {self.net.num_exposures}: set model.net.init_args."
                    f"num_exposures: {k} (or use a config for {k} exposures)")

    # ------------------------------------------------------------------ steps
    def forward(self, frames: Frames, **options: Any) -> dict:
        """The network's forward (:meth:`HDRNet.forward`)."""
        return self.net(frames, **options)

    def scales_for(self, frames: Frames, stage: str) -> Scales:
        """Resolution multipliers of a step: as trained, except test and predict steps with
        ``test_scale="auto"``."""
        if stage in ("test", "predict") and self.test_scale == "auto":
            from hdrnet.inference import auto_scale

            return auto_scale(self.net, *frames.size)
        return Scales()

    def _step(self, batch: dict, stage: str) -> torch.Tensor:
        if self.oracle_merge:
            return self._oracle_merge_step(batch, stage)
        want_levels = self.loss.needs_flow_levels and "flow_ref_to" in batch
        frames = Frames.of(batch)
        scales = self.scales_for(frames, stage)
        out = self.net(frames, scales=scales, flow_levels=want_levels)
        terms = self.loss(out, batch, self.net, flow_scale=self.net.flow_scale * scales.flow)
        metrics = self._log_terms(terms, out["hdr"], batch, stage)
        if "flow_ref_to" in batch and bool(batch.get("has_flow", torch.ones(1)).all()):
            n = batch["ev"].shape[1]
            idx = [i for i in range(n) if i != n // 2]
            pred = out["flow_ref_to"][:, idx].flatten(0, 1).detach()
            metrics["epe"] = epe(pred, batch["flow_ref_to"][:, idx].flatten(0, 1)).mean()
        self._log_metrics(metrics, batch, stage)
        return terms["loss"]

    def _oracle_merge_step(self, batch: dict, stage: str) -> torch.Tensor:
        """The merge head over the reference and the true missing exposure(s) (``oracle_merge``)."""
        if "oracle_lin" not in batch:
            raise ValueError("oracle_merge: the data has no true missing exposures "
                             "(oracle_lin); only synthetic data has them")
        c = batch["ev"].shape[1] // 2
        scale = self.net.merge.scale * self.scales_for(Frames.of(batch), stage).heads
        hdr = merge_true_exposures(self.net.merge, batch["lin"][:, c], batch["ev"][:, c],
                                   batch["oracle_lin"], batch["oracle_ev"], scale=scale)
        terms = self.loss.weighted(self.loss.hdr_terms(hdr, batch))
        self._log_metrics(self._log_terms(terms, hdr, batch, stage), batch, stage)
        return terms["loss"]

    def _log_terms(self, terms: dict, hdr: torch.Tensor, batch: dict, stage: str) -> dict:
        """Logs the loss and its terms; returns the HDR metrics of ``hdr`` (batch means)."""
        bs = batch["ldr"].shape[0]
        on_step = stage == "train"
        self.log_dict({f"{stage}/{k}": v.detach() for k, v in terms.items() if k != "loss"},
                      on_step=on_step, on_epoch=not on_step, batch_size=bs,
                      prog_bar=False, sync_dist=not on_step)
        self.log(f"{stage}/loss", terms["loss"].detach(), on_step=on_step,
                 on_epoch=not on_step, batch_size=bs, prog_bar=True, sync_dist=not on_step)
        return {k: v.mean() for k, v in
                hdr_metrics(hdr.detach(), batch["hdr"], batch["ev"].amin(1)).items()}

    def _log_metrics(self, metrics: dict, batch: dict, stage: str) -> None:
        on_step = stage == "train"
        self.log_dict({f"{stage}/{k}": v for k, v in metrics.items()}, on_step=on_step,
                      on_epoch=not on_step, batch_size=batch["ldr"].shape[0],
                      prog_bar=stage != "train", sync_dist=not on_step)

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        return self._step(batch, "train")

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        self._step(batch, "val")

    def test_step(self, batch: dict, batch_idx: int) -> None:
        self._step(batch, "test")

    def on_predict_start(self) -> None:
        from hdrnet.inference import Reconstructor

        if any(p.dtype != torch.float32 for p in self.net.parameters()):
            raise ValueError("hdrnet predict runs the network in float32: use "
                             "--trainer.precision 32 (or 16-mixed / bf16-mixed on CUDA)")
        scale = None if self.test_scale == "auto" else 1
        self._reconstructor = Reconstructor(self.net, device=self.device, scale=scale)

    def predict_step(self, batch: dict, batch_idx: int) -> dict:
        """HDR of every reference of a chunk of :class:`hdrnet.predict.ClipChunks`, streamed
        as ``hdrnet reconstruct`` streams a clip (each flow computed once per chunk)."""
        from hdrnet.predict import predict_chunk

        return predict_chunk(self._reconstructor, batch)

    def configure_callbacks(self) -> list:
        """Every run stops on a NaN or infinite loss before it reaches the weights
        (:class:`hdrnet.training_safety.NonFiniteLossGuard`)."""
        from hdrnet.training_safety import NonFiniteLossGuard

        return [NonFiniteLossGuard()]

    # ------------------------------------------------------------------ optimisation
    def configure_optimizers(self) -> Any:
        opt = self.optimizer_factory([p for p in self.parameters() if p.requires_grad])
        if self.scheduler_factory is None:
            return opt
        sched = self.scheduler_factory(opt)
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}

    # ------------------------------------------------------------------ checkpoints
    def on_save_checkpoint(self, checkpoint: dict) -> None:
        checkpoint[CHECKPOINT_KEY] = {"net_config": dict(self.net.config), "version": __version__}

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        saved = checkpoint.get(CHECKPOINT_KEY, {}).get("net_config")
        if saved is not None and saved.get("num_exposures") != self.net.num_exposures:
            raise ValueError(
                f"checkpoint is for {saved.get('num_exposures')} exposures but the network is "
                f"built for {self.net.num_exposures}")
