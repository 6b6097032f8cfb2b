"""Tiled reconstruction: warps, occlusion tests, refinement and merge per tile, so that memory
is bounded by the tile size rather than by the frame size.

The flows are computed for the whole frame (at the flow CNN's reduced resolution, upsampled);
then :meth:`HDRNet.reconstruct` runs on crops of every per-pixel input
(``HDRNet.forward(..., tile=...)`` comes here), and the noise filter of the merged HDR
(:mod:`hdrnet.models.denoise`) runs once on the assembled frame. A crop is the tile
widened by

- a context margin for the heads' receptive field (:func:`context_margin`): the refinement and
  merge U-Nets are convolutional, so outside that distance the crop's edges (zero padding of
  the convolutions, replicate padding to the stride) cannot reach the tile;
- a motion margin: the largest displacement of the reference -> neighbour flows within the
  widened tile, plus the warp's bilinear support, so every warp and forward-backward test of
  a pixel that matters samples real data, and the out-of-frame test sees the frame's own edges
  wherever the crop touches them;

and its origin is aligned to the heads' pooling grid (:func:`alignment`), so box downsampling
and bilinear upsampling fall on the same samples as for the whole frame. Tiles therefore equal
the untiled result up to the far tail of the receptive field (tests/test_tiling.py states the
tolerance).
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Iterator

from torch import Tensor

from hdrnet.models.denoise import denoise_window
from hdrnet.models.inputs import Ablation, Flows, Frames, Scales

if TYPE_CHECKING:
    from hdrnet.models.network import HDRNet

__all__ = ["HEAD_RECEPTIVE_RADIUS", "context_margin", "alignment", "tile_boxes",
           "reconstruct_tiled", "release_free_memory"]

#: receptive-field radius of one head's U-Net in head pixels: 3x3 convolutions at strides
#: 1, 2, 2, 4 (encoder: 1 + 1 + 2 + 2 + 4), bilinear upsampling and 3x3 convolutions back up
#: (decoder: 4 + 2 + 2 + 1 + 1 for the output layer) = 20
HEAD_RECEPTIVE_RADIUS = 20
#: head pixels of context beyond one receptive radius (see :func:`context_margin`)
CONTEXT_SLACK = 5
#: HeadUNet pads its input to a multiple of this (two stride-2 levels)
HEAD_UNET_MULTIPLE = 4
#: pixels beyond the largest displacement that a bilinear warp reads
WARP_SUPPORT = 2
_LIBC = None  # ctypes handle of glibc, False where absent (release_free_memory)


def _head_scales(net: HDRNet, scales: Scales) -> tuple[int, int]:
    return net.refine.scale * scales.heads, net.merge.scale * scales.heads


def context_margin(net: HDRNet, scales: Scales = Scales()) -> int:
    """Pixels of context each side of a tile, at the heads' scale for ``scales``: one head's
    receptive radius plus :data:`CONTEXT_SLACK` head pixels. The merge head sees the
    refinement head's output, so the strict bound is twice that, but the far tail of the
    chained fields carries almost nothing: with the shipped model on a 1080p frame (heads at
    1/4) this margin gave a largest relative difference of 3.9e-4 against the untiled frame,
    and the strict bound 6.8e-4 (float rounding of different-size convolutions), both under
    two half-float EXR steps."""
    return (HEAD_RECEPTIVE_RADIUS + CONTEXT_SLACK) * max(_head_scales(net, scales))


def alignment(net: HDRNet, scales: Scales = Scales()) -> int:
    """Crop origins are multiples of this: the heads' pooling grid in full-resolution pixels,
    which also holds the flow CNN's grid (the occlusion tests and the unseen fill run there)."""
    return math.lcm(*_head_scales(net, scales), net.flow_scale * scales.flow) * HEAD_UNET_MULTIPLE


def tile_boxes(height: int, width: int, tile: int) -> Iterator[tuple[int, int, int, int]]:
    """(y0, y1, x0, x1) of tiles of at most ``tile`` x ``tile`` covering the frame, of
    near-equal sizes (no sliver at the end)."""
    ny, nx = math.ceil(height / tile), math.ceil(width / tile)
    ys = [round(i * height / ny) for i in range(ny + 1)]
    xs = [round(i * width / nx) for i in range(nx + 1)]
    for y0, y1 in zip(ys, ys[1:]):
        for x0, x1 in zip(xs, xs[1:]):
            yield y0, y1, x0, x1


def release_free_memory() -> None:
    """Hand the C heap's free pages back to the OS (glibc ``malloc_trim``; a no-op elsewhere).

    :func:`hdrnet.inference.keep_large_allocations` keeps freed blocks for speed; tiles of
    varying crop sizes between long-lived frames and flows fragment that heap, and resident
    memory then grows frame by frame (4K: 3.2 -> 4.7 -> 5.1 -> 5.8 GB over four frames in one
    measurement). Trimming before the tiles and after each keeps it near the live set; what it
    costs (the next tile's pages are faulted in afresh) is small next to a tile's compute.
    """
    global _LIBC
    if _LIBC is None:
        import ctypes

        try:
            _LIBC = ctypes.CDLL("libc.so.6")
            _LIBC.malloc_trim  # noqa: B018 - glibc only
        except (OSError, AttributeError):
            _LIBC = False
    if _LIBC:
        _LIBC.malloc_trim(0)


def reconstruct_tiled(net: HDRNet, frames: Frames, flows: Flows, tile: int | None, *,
                      scales: Scales = Scales(), ablation: Ablation = Ablation(),
                      margin: int | None = None) -> Tensor:
    """HDR of the window's reference, :meth:`HDRNet.reconstruct` run tile by tile.

    Args:
        net: the network.
        frames, flows: the window and its full-resolution flows of the whole frame, stacked or
            per frame (then a tile stacks only its crops, so no full-size window is built).
        tile: largest tile side in pixels (without margins); None or a frame that fits one
            tile runs untiled.
        scales, ablation: as for :meth:`HDRNet.forward`.
        margin: context margin (default :func:`context_margin`).

    Returns:
        (B, 3, H, W) HDR in EV-0 units.
    """
    h, w = frames.size
    if tile is None or (h <= tile and w <= tile):
        return net.reconstruct(frames.stacked(codes=False), flows.stacked(), scales=scales,
                               ablation=ablation, intermediates=False)["hdr"]
    if tile < 1:
        raise ValueError(f"tile must be a positive number of pixels, got {tile}")
    # the noise filter runs once on the whole frame, by the whole frame's noise level, after the
    # tiles (which give their merge's relative noise map for it)
    tile_ablation = dataclasses.replace(ablation, denoise=False)
    with_map = ablation.denoise and ablation.noise_map
    margin = context_margin(net, scales) if margin is None else int(margin)
    align = alignment(net, scales)
    on_cpu = frames.device.type == "cpu"
    if on_cpu:
        release_free_memory()  # the flows' temporaries, before the tiles reuse the heap
    out = rel = None
    for y0, y1, x0, x1 in tile_boxes(h, w, tile):
        cy0, cy1 = max(y0 - margin, 0), min(y1 + margin, h)
        cx0, cx1 = max(x0 - margin, 0), min(x1 + margin, w)
        # where the warps of this region read: its largest displacement, both axes
        reach = max(float(f[..., cy0:cy1, cx0:cx1].abs().amax()) for f in flows.fields())
        if flows.motion is not None:  # the global motion hypothesis's fields too
            from hdrnet.models.homography import largest_displacement

            reach = max(reach, largest_displacement(flows.motion, (cy0, cy1, cx0, cx1)))
        reach = max(math.ceil(reach) + WARP_SUPPORT, 0)
        cy0, cy1 = max(cy0 - reach, 0), min(cy1 + reach, h)
        cx0, cx1 = max(cx0 - reach, 0), min(cx1 + reach, w)
        cy0, cx0 = cy0 - cy0 % align, cx0 - cx0 % align
        box = (cy0, cy1, cx0, cx1)
        part = net.reconstruct(frames.stacked(box, codes=False), flows.stacked(box), scales=scales,
                               ablation=tile_ablation, intermediates=False, noise_map=with_map)
        if out is None:
            out = part["hdr"].new_empty((*part["hdr"].shape[:-2], h, w))
            rel = part["noise_map"].new_empty((*out.shape[:-3], 1, h, w)) if with_map else None
        out[..., y0:y1, x0:x1] = part["hdr"][..., y0 - cy0:y1 - cy0, x0 - cx0:x1 - cx0]
        if with_map:
            rel[..., y0:y1, x0:x1] = part["noise_map"][..., y0 - cy0:y1 - cy0, x0 - cx0:x1 - cx0]
        del part
        if on_cpu:
            release_free_memory()
    return denoise_window(out, frames, rel=rel) if ablation.denoise else out
