"""Training that survives faults: atomic checkpoints, a stop on a NaN loss, a clear full-disk
error.

- :class:`AtomicModelCheckpoint`: Lightning's ``ModelCheckpoint`` whose files are written to a
  temp name in the same folder, flushed to disk and renamed into place
  (:func:`hdrnet.io.errors.atomic_path`), so a run killed at any moment (SIGKILL, power loss)
  leaves either the previous ``last.ckpt`` or the new one, never a torn file; temp files of a
  killed run are removed when the next run starts. A write that fails (no space left) raises
  :class:`CheckpointWriteError` and leaves the previous checkpoint as it was.
- :class:`NonFiniteLossGuard`: stops the run before a NaN or infinite loss reaches the
  weights, with :class:`NonFiniteLossError` naming the step, the batch and the run's seed.
  :class:`hdrnet.module.HDRVideoModule` adds it to every run.

The command line (``hdrnet fit``) prints a :class:`TrainingFault` as one line.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch
from lightning.fabric.plugins.io.torch_io import TorchCheckpointIO
from lightning.pytorch import Callback, LightningModule, Trainer
from lightning.pytorch.callbacks import ModelCheckpoint

from hdrnet.io.errors import InputError, atomic_path, one_line, remove_stale_temps

__all__ = [
    "AtomicCheckpointIO",
    "AtomicModelCheckpoint",
    "CheckpointWriteError",
    "NonFiniteLossError",
    "NonFiniteLossGuard",
    "TrainingFault",
]


class TrainingFault(RuntimeError):
    """A training run stopped for a reason the user can act on (one-line message)."""


class CheckpointWriteError(TrainingFault):
    """A checkpoint could not be written (full disk, no permission); the previous one is
    intact."""


class NonFiniteLossError(TrainingFault):
    """The training loss became NaN or infinite."""


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class AtomicCheckpointIO(TorchCheckpointIO):
    """``torch.save`` to a temp file beside the checkpoint, fsync, then rename.

    Raises:
        CheckpointWriteError: the file could not be written; nothing is left of the attempt.
    """

    def save_checkpoint(self, checkpoint: dict[str, Any], path: Any,
                        storage_options: Any | None = None) -> None:
        if storage_options is not None:
            raise TypeError("AtomicCheckpointIO takes no storage_options")
        target = Path(os.fspath(path))
        try:
            with atomic_path(target) as tmp:
                try:
                    torch.save(checkpoint, tmp)
                    _fsync(tmp)
                except OSError as exc:  # no space, no permission, I/O error
                    problem = exc.strerror or one_line(exc, 200)
                    raise CheckpointWriteError(
                        f"{one_line(str(target))}: cannot write the checkpoint ({problem}); "
                        "the previous checkpoint is intact") from None
        except CheckpointWriteError:
            raise
        except (InputError, RuntimeError) as exc:  # the rename; torch's own write errors
            problem = exc.problem if isinstance(exc, InputError) else one_line(exc, 200)
            raise CheckpointWriteError(
                f"{one_line(str(target))}: checkpoint not written: {problem}; the previous "
                "checkpoint is intact") from None


class AtomicModelCheckpoint(ModelCheckpoint):
    """:class:`~lightning.pytorch.callbacks.ModelCheckpoint` with atomic writes.

    Takes ModelCheckpoint's arguments. On set-up it makes the trainer write checkpoints
    through :class:`AtomicCheckpointIO` (where the trainer uses Lightning's default
    ``TorchCheckpointIO``) and removes temp files that a killed run left in ``dirpath``. With
    ``save_last``, ``last.ckpt`` is also written when training ends after steps that no
    checkpoint holds yet (a ``max_time`` stop between two periodic saves). Its
    state in a checkpoint is stored under ModelCheckpoint's key, so checkpoints of runs made
    with the plain ModelCheckpoint resume with it and the other way round.
    """

    def setup(self, trainer: Trainer, pl_module: LightningModule, stage: str) -> None:
        super().setup(trainer, pl_module, stage)
        if type(trainer.strategy.checkpoint_io) is TorchCheckpointIO:
            trainer.strategy.checkpoint_io = AtomicCheckpointIO()
        if trainer.is_global_zero and self.dirpath is not None:
            remove_stale_temps(self.dirpath)

    def on_train_end(self, trainer: Trainer, pl_module: LightningModule) -> None:
        """With ``save_last``, ``last.ckpt`` holds the final step: a run stopped by
        ``max_time`` or ``max_steps`` between two ``every_n_train_steps`` saves would
        otherwise leave it at the save before (ModelCheckpoint writes it at train end only
        when no checkpoint was written at all)."""
        if (self.save_last and not self._should_skip_saving_checkpoint(trainer)
                and self._last_global_step_saved != trainer.global_step):
            self._save_last_checkpoint(trainer, self._monitor_candidates(trainer))
        super().on_train_end(trainer, pl_module)

    @property
    def state_key(self) -> str:
        return super().state_key.replace(type(self).__qualname__, "ModelCheckpoint", 1)


class NonFiniteLossGuard(Callback):
    """Stops training when the loss is NaN or infinite, before its backward pass, so no
    optimiser step applies it and every checkpoint holds finite weights.

    Raises:
        NonFiniteLossError: naming the global step, epoch and batch index, the run's seed
            (``seed_everything``, which with them reproduces the batch), the batch's own
            sample seeds or indices where the batch carries them, and the loss terms that
            were not finite.
    """

    def __init__(self) -> None:
        self._batch: Any = None
        self._batch_idx = -1

    def on_train_batch_start(self, trainer: Trainer, pl_module: LightningModule, batch: Any,
                             batch_idx: int) -> None:
        self._batch, self._batch_idx = batch, batch_idx

    def on_before_backward(self, trainer: Trainer, pl_module: LightningModule,
                           loss: torch.Tensor) -> None:
        if bool(torch.isfinite(loss.detach()).all()):
            return
        seed = os.environ.get("PL_GLOBAL_SEED", "not set")
        where = (f"step {trainer.global_step} (epoch {trainer.current_epoch}, batch "
                 f"{self._batch_idx}), run seed {seed}")
        if isinstance(self._batch, dict):
            for key in ("seed", "index"):
                value = self._batch.get(key)
                if isinstance(value, torch.Tensor):
                    where += f", batch {key}: {value.flatten().tolist()[:8]}"
        bad = []
        for name, value in trainer.callback_metrics.items():
            if (name.startswith("train/") and isinstance(value, torch.Tensor)
                    and not bool(torch.isfinite(value).all())):
                bad.append(name[len("train/"):])
        terms = f"; non-finite terms: {', '.join(sorted(bad))}" if bad else ""
        raise NonFiniteLossError(
            f"training loss is {float(loss.detach().float().flatten()[0])} at {where}{terms}; "
            "stopped before the update: the last checkpoint holds finite weights (lower the "
            "learning rate or the loss weights, then resume from it)")
