"""Training and evaluation data: procedural HDR clips with exact flow, datasets, data module.

- :mod:`hdrnet.data.synthetic`: the procedural clip generator and the re-exposing camera.
- :mod:`hdrnet.data.datasets`: torch datasets (synthetic, HDR folders, real LDR clips, cache).
- :mod:`hdrnet.data.bench`: :func:`benchmark_generator`, the speed of the synthetic pipeline.
- :mod:`hdrnet.data.datamodule`: :class:`HDRVideoDataModule` for LightningCLI (imported on first
  use, so the rest of the package imports without Lightning).
- :mod:`hdrnet.cli.synth`: ``hdrnet synth``.
"""

from __future__ import annotations

from typing import Any

from hdrnet.data.bench import benchmark_generator
from hdrnet.data.datasets import (
    SEED_STRIDE,
    CachedDataset,
    HDRFolderDataset,
    LDRClipDataset,
    SyntheticHDRVideoDataset,
    exposure_cycle,
    flip_rotate,
    frames_per_sample,
    make_sample,
    oracle_exposures,
)
from hdrnet.data.synthetic import (
    CameraParams,
    SceneConfig,
    SyntheticClip,
    generate_clip,
    random_camera,
    render_exposures,
)

__all__ = [
    "SEED_STRIDE",
    "CachedDataset",
    "CameraParams",
    "HDRFolderDataset",
    "HDRVideoDataModule",
    "LDRClipDataset",
    "SceneConfig",
    "SyntheticClip",
    "SyntheticHDRVideoDataset",
    "benchmark_generator",
    "exposure_cycle",
    "flip_rotate",
    "frames_per_sample",
    "generate_clip",
    "make_sample",
    "oracle_exposures",
    "random_camera",
    "render_exposures",
]


def __getattr__(name: str) -> Any:
    if name == "HDRVideoDataModule":
        from hdrnet.data.datamodule import HDRVideoDataModule

        return HDRVideoDataModule
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
