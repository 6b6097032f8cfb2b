"""Lightning data module: synthetic HDR video (optionally mixed with HDR video on disk)."""

from __future__ import annotations

import math
from pathlib import Path

import lightning as L
import torch
from torch.utils.data import ConcatDataset, DataLoader, Dataset

from hdrnet.data.datasets import (
    SEED_STRIDE,
    HDRFolderDataset,
    PanningHDRVideoDataset,
    SyntheticHDRVideoDataset,
    frames_per_sample,
)
from hdrnet.data.synthetic import MOTION_REFERENCE_SIZE, SceneConfig
from hdrnet.data.synthetic.camera import check_noise_scale

__all__ = ["HDR_FOLDER_FRACTION", "MIN_CROP_SIZE", "SPLIT_OFFSETS", "HDRVideoDataModule"]

#: Dataset seed of a split: ``3 * seed + offset``. Each dataset seed owns the sample seeds
#: ``[dataset_seed * SEED_STRIDE, dataset_seed * SEED_STRIDE + SEED_STRIDE)``, so splits never
#: share a sample, for any two base seeds.
SPLIT_OFFSETS = {"train": 0, "val": 1, "test": 2}
#: Smallest crop: the network's total stride (shared/DESIGN.md, "any H, W >= 32").
MIN_CROP_SIZE = 32
#: Share of training samples drawn from ``hdr_root`` when it is given.
HDR_FOLDER_FRACTION = 0.5
#: The panning training samples' dataset seed is the train split's plus this (a seed no split
#: of any base seed below 1000 uses: splits are 3 * seed + 0..2).
PAN_SEED_OFFSET = 3000


class HDRVideoDataModule(L.LightningDataModule):
    """Training, validation and test data for hdrnet.

    Training samples are procedural clips with exact flow (:class:`SyntheticHDRVideoDataset`),
    with EV jitter and flip/rotation augmentation; with ``hdr_root`` half of them are random
    re-exposed crops of the user's HDR video (:class:`HDRFolderDataset`, no flow). Validation
    and test sets are fixed synthetic sets (no augmentation, no jitter) from their own seeds.

    Args:
        exposures: the exposure cycle in EV, at least two distinct values.
        crop_size: square crop side in pixels (>= 32).
        train_samples: samples per training epoch.
        val_samples: validation samples.
        test_samples: test samples.
        batch_size: samples per batch.
        num_workers: DataLoader worker processes (0 = in the main process).
        seed: base seed; split seeds are ``3 * seed + {0, 1, 2}``.
        motion: "slow", "normal", "fast" or the largest per-frame displacement in pixels.
        ev_jitter: training-time offset of the whole cycle, U(-ev_jitter, ev_jitter) stops.
        augment: training-time paired flips and quarter turns.
        hdr_root: optional folder of HDR EXR sequences to mix into training.
        max_motion: training only: each window's motion is drawn uniformly from 0 to this many
            pixels per frame at 256² (scaled to ``crop_size``); None uses ``motion``.
        photo_probability: chance that a scene layer's albedo is a bundled photograph
            (:mod:`hdrnet.data.photos`), in every split.
        pan_fraction: share of the synthetic training samples that are a panning camera over a
            wide static scene (:class:`~hdrnet.data.datasets.PanningHDRVideoDataset`: every
            frame moves by a homography, as in real panning shots), turning at 0 to
            ``max_motion`` (or the ``motion`` preset) pixels per frame at 256², scaled to the
            crop; validation and test stay as they are.
        pan_object: those pans carry one object that moves on its own across the scene
            (``PanningHDRVideoDataset(moving_object=True)``, the benchmark's ``pan_object``).
        noise_scale: training only: a factor on the random cameras' shot and read noise
            levels, or a range ``[lo, hi]`` from which each training window draws its factor
            log-uniformly (e.g. ``[0.1, 1]``: cameras up to ten times quieter); validation and
            test keep the cameras' own levels.

    Example:
        >>> dm = HDRVideoDataModule(crop_size=64, train_samples=4, batch_size=2, num_workers=0)
        >>> dm.setup("fit")
        >>> next(iter(dm.train_dataloader()))["ldr"].shape
        torch.Size([2, 3, 3, 64, 64])
    """

    def __init__(
        self,
        exposures: list[float] = [-2.0, 1.0],  # noqa: B006 - read-only; LightningCLI wants a list
        crop_size: int = 256,
        train_samples: int = 20000,
        val_samples: int = 64,
        test_samples: int = 64,
        batch_size: int = 8,
        num_workers: int = 1,
        seed: int = 0,
        motion: str = "normal",
        ev_jitter: float = 0.5,
        augment: bool = True,
        hdr_root: str | None = None,
        max_motion: float | None = None,
        photo_probability: float = 0.0,
        pan_fraction: float = 0.0,
        pan_object: bool = False,
        noise_scale: float | list[float] = 1.0,
    ) -> None:
        super().__init__()
        try:
            evs = [float(v) for v in exposures]
        except (TypeError, ValueError):
            raise ValueError(f"exposures must be numbers (EV), got {exposures!r}") from None
        if len(evs) < 2 or len(set(evs)) != len(evs):
            raise ValueError(f"exposures must hold at least two distinct EVs (e.g. [-2, 1]), "
                             f"got {evs}")
        if not all(math.isfinite(v) for v in evs):
            raise ValueError(f"exposures must be finite, got {evs}")
        if crop_size < MIN_CROP_SIZE:
            raise ValueError(f"crop_size must be >= {MIN_CROP_SIZE}, got {crop_size}")
        for name, value in (("train_samples", train_samples), ("val_samples", val_samples),
                            ("test_samples", test_samples)):
            if not 1 <= value <= SEED_STRIDE:
                raise ValueError(f"{name} must be between 1 and {SEED_STRIDE}, got {value}")
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        if num_workers < 0:
            raise ValueError(f"num_workers must be >= 0, got {num_workers}")
        if seed < 0:
            raise ValueError(f"seed must be >= 0, got {seed}")
        SceneConfig(height=crop_size, width=crop_size, motion=motion)  # validates motion
        if not (ev_jitter >= 0 and math.isfinite(ev_jitter)):
            raise ValueError(f"ev_jitter must be a finite number >= 0, got {ev_jitter}")
        if hdr_root is not None and not Path(hdr_root).is_dir():
            raise ValueError(f"hdr_root {hdr_root!r} is not a folder")
        self.save_hyperparameters()
        self.exposures = evs
        self.crop_size = int(crop_size)
        self.train_samples = int(train_samples)
        self.val_samples = int(val_samples)
        self.test_samples = int(test_samples)
        self.batch_size = int(batch_size)
        self.num_workers = int(num_workers)
        self.seed = int(seed)
        self.motion = motion
        self.ev_jitter = float(ev_jitter)
        self.augment = bool(augment)
        self.hdr_root = hdr_root
        if max_motion is not None and not (max_motion >= 0 and math.isfinite(max_motion)):
            raise ValueError(f"max_motion must be a finite number >= 0, got {max_motion}")
        self.max_motion = max_motion
        self.scene = SceneConfig(photo_probability=photo_probability)  # validates it
        if not 0.0 <= pan_fraction <= 1.0:
            raise ValueError(f"pan_fraction must be in [0, 1], got {pan_fraction}")
        self.pan_fraction = float(pan_fraction)
        self.pan_object = bool(pan_object)
        self.noise_scale = check_noise_scale(noise_scale)
        self.train_set: Dataset | None = None
        self.val_set: Dataset | None = None
        self.test_set: Dataset | None = None

    @property
    def num_exposures(self) -> int:
        """K, the length of the exposure cycle."""
        return len(self.exposures)

    @property
    def frames_per_sample(self) -> int:
        """N = 2K - 1 frames per sample."""
        return frames_per_sample(self.num_exposures)

    def split_seed(self, split: str) -> int:
        """Dataset seed of ``split`` ("train", "val" or "test")."""
        return 3 * self.seed + SPLIT_OFFSETS[split]

    def _synthetic(self, split: str, num_samples: int) -> SyntheticHDRVideoDataset:
        train = split == "train"
        return SyntheticHDRVideoDataset(
            num_samples,
            size=(self.crop_size, self.crop_size),
            exposures=self.exposures,
            seed=self.split_seed(split),
            motion=self.motion,
            ev_jitter=self.ev_jitter if train else 0.0,
            augment=self.augment if train else False,
            scene=self.scene,
            motion_range=(0.0, self.max_motion) if train and self.max_motion is not None else None,
            noise_scale=self.noise_scale if train else 1.0,
        )

    def _synthetic_mix(self, num_samples: int) -> Dataset:
        """The synthetic training samples: layered clips and, by ``pan_fraction``, pans (from
        a dataset seed of their own, so they never repeat a layered clip's scene)."""
        n_pan = int(round(num_samples * self.pan_fraction))
        if n_pan == 0:
            return self._synthetic("train", num_samples)
        reach = self.max_motion if self.max_motion is not None else SceneConfig(
            height=MOTION_REFERENCE_SIZE, width=MOTION_REFERENCE_SIZE, motion=self.motion
        ).motion_px()
        scaled = min(reach * self.crop_size / MOTION_REFERENCE_SIZE, self.crop_size / 4)
        pans = PanningHDRVideoDataset(
            n_pan, self.crop_size, self.exposures, seed=self.split_seed("train") + PAN_SEED_OFFSET,
            scene=self.scene, pan_range=(0.0, scaled), ev_jitter=self.ev_jitter,
            moving_object=self.pan_object, noise_scale=self.noise_scale)
        if n_pan == num_samples:
            return pans
        return ConcatDataset([self._synthetic("train", num_samples - n_pan), pans])

    def setup(self, stage: str | None = None) -> None:
        """Build the datasets the stage needs (``fit``, ``validate``, ``test`` or None: all)."""
        if stage in (None, "fit") and self.train_set is None:
            if self.hdr_root is None:
                self.train_set = self._synthetic_mix(self.train_samples)
            else:
                n_folder = max(1, int(self.train_samples * HDR_FOLDER_FRACTION))
                n_synth = max(1, self.train_samples - n_folder)
                folder = HDRFolderDataset(
                    self.hdr_root,
                    exposures=self.exposures,
                    size=(self.crop_size, self.crop_size),
                    num_samples=n_folder,
                    seed=self.split_seed("train"),
                    ev_jitter=self.ev_jitter,
                    augment=self.augment,
                )
                self.train_set = ConcatDataset([self._synthetic_mix(n_synth), folder])
        if stage in (None, "fit", "validate") and self.val_set is None:
            self.val_set = self._synthetic("val", self.val_samples)
        if stage in (None, "test") and self.test_set is None:
            self.test_set = self._synthetic("test", self.test_samples)

    def _loader(self, dataset: Dataset | None, shuffle: bool) -> DataLoader:
        if dataset is None:
            raise RuntimeError("call setup() before asking for a dataloader")
        return DataLoader(
            dataset,
            batch_size=self.batch_size,
            shuffle=shuffle,
            drop_last=shuffle and len(dataset) >= self.batch_size,  # type: ignore[arg-type]
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
            pin_memory=torch.cuda.is_available(),
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader(self.train_set, shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader(self.val_set, shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader(self.test_set, shuffle=False)
