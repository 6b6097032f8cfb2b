"""Torch datasets of HDR video samples: synthetic, re-exposed HDR video, real LDR clips, cached.

One sample is a dict of tensors (no batch dimension). With K exposures a sample holds
N = 2K - 1 consecutive frames (3 for two exposures, 5 for three); the reference is frame
c = N // 2, the frame whose HDR the network reconstructs:

================  ==================  ==========================================================
key               shape               meaning
================  ==================  ==========================================================
``ldr``           (N, 3, H, W)        code values in [0, 1]
``lin``           (N, 3, H, W)        ``linearize(ldr, camera.response)``: linear exposure in [0, 1]
``ev``            (N,)                each frame's EV; the cycle runs along the frames and frame
                                      c takes every phase of the cycle over the dataset
``hdr``           (3, H, W)           ground-truth HDR of frame c, EV-0 units, as the camera
                                      records it (its gain and white balance applied)
``flow_ref_to``   (N, 2, H, W)        flow from frame c to frame i (zeros at i = c), pixels
``flow_to_ref``   (N, 2, H, W)        flow from frame i to frame c
``occ_ref_to``    (N, 1, H, W)        1 where frame c's pixel is not visible in frame i
``has_flow``      () bool             whether the flow/occlusion keys hold ground truth
``oracle_ldr``    (K-1, 3, H, W)      frame c's instant at the other exposures, frame c-d's
                                      exposure for d = 1..K-1 (independent noise)
``oracle_lin``    (K-1, 3, H, W)      its linearisation
``oracle_ev``     (K-1,)              its EVs
================  ==================  ==========================================================

:class:`LDRClipDataset` (real footage) has no oracle keys: there is no recording of the other
exposures at the reference instant.

Seeds: sample i of a dataset with seed s is generated from ``s * SEED_STRIDE + i`` only, so
samples are reproducible in any order and in any worker, and datasets with different seeds
never share a sample (for fewer than :data:`SEED_STRIDE` samples).

Modules, one job each (the exposure cycle itself is :mod:`hdrnet.cycle`):
:mod:`~hdrnet.data.datasets.sample` (sample assembly, flips, the seeded base),
:mod:`~hdrnet.data.datasets.synthetic_video`, :mod:`~hdrnet.data.datasets.hdr_folder`,
:mod:`~hdrnet.data.datasets.ldr_clips` and :mod:`~hdrnet.data.datasets.cache` (one dataset each).
"""

from hdrnet.cycle import exposure_cycle, frames_per_sample, oracle_exposures
from hdrnet.data.datasets.cache import CachedDataset
from hdrnet.data.datasets.hdr_folder import HDRFolderDataset
from hdrnet.data.datasets.ldr_clips import LDRClipDataset
from hdrnet.data.datasets.panning import PanningHDRVideoDataset
from hdrnet.data.datasets.sample import SEED_STRIDE, flip_rotate, make_sample
from hdrnet.data.datasets.synthetic_video import SyntheticHDRVideoDataset

__all__ = [
    "SEED_STRIDE",
    "CachedDataset",
    "HDRFolderDataset",
    "LDRClipDataset",
    "PanningHDRVideoDataset",
    "SyntheticHDRVideoDataset",
    "exposure_cycle",
    "flip_rotate",
    "frames_per_sample",
    "make_sample",
    "oracle_exposures",
]
