"""Programmatic inference: load a model (the shipped one by default) and reconstruct HDR video as a
stream, one frame at a time, with each flow between two frames computed once.

    >>> from hdrnet import Reconstructor
    >>> rec = Reconstructor()                                    # the shipped 2-exposure model
    >>> for i, hdr in rec.stream(frames, exposures, "srgb"):    # frames (T, H, W, 3) in [0, 1]
    ...     ...                                                  # hdr (3, H, W), EV-0 units
"""

from __future__ import annotations

import contextlib
import copy
import functools
from collections import OrderedDict
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np
import torch
from torch import Tensor

from hdrnet import validation
from hdrnet.cycle import check_cycle, window_indices
from hdrnet.models.inputs import Ablation, Flows, Frames, Scales
from hdrnet.models.network import HDRNet, match_gains
from hdrnet.photometry import Response, get_response, linearize
from hdrnet.validation import CheckpointError

__all__ = [
    "load_model",
    "save_weights",
    "default_weights_path",
    "Reconstructor",
    "window_indices",
    "auto_scale",
    "keep_large_allocations",
    "CheckpointError",
]

WEIGHTS_FORMAT = validation.WEIGHTS_FORMAT
#: auto_scale keeps the flow CNN's input at most this long on its long side (640 px: 720p runs
#: the flow at 1/2, 1080p at 1/4, 4K at 1/8 of the frame)
FLOW_MAX_SIDE = 640
#: ... and the heads' input at most this long (1080p heads at 1/4, 4K at 1/8)
HEAD_MAX_SIDE = 480
#: frames with more pixels than this (above 1080p) are reconstructed in tiles by default ...
AUTO_TILE_PIXELS = 1920 * 1088
#: ... of at most this side (plus margins): a 4K frame in 6 x 3 tiles; 4K 2-exposure peak
#: resident memory 3.70 GB (1080-px tiles: 4.38 GB; untiled: 9.38 GB), README "Speed and memory"
DEFAULT_TILE = 720


def default_weights_path(num_exposures: int = 2) -> Path:
    """The shipped model for ``num_exposures`` inside the package."""
    return Path(str(resources.files("hdrnet") / "weights" / f"hdrnet_{num_exposures}exp.pt"))


def save_weights(net: HDRNet, path: str | Path, meta: dict | None = None) -> Path:
    """Save plain weights + the network's configuration (loadable with weights_only=True)."""
    path = Path(path)
    payload = {
        "format": WEIGHTS_FORMAT,
        "net_config": dict(net.config),
        "state_dict": {k: v.detach().cpu().clone() for k, v in net.state_dict().items()},
        "meta": dict(meta or {}),
    }
    from hdrnet.io.errors import atomic_path

    with atomic_path(path) as tmp:  # never a half-written weights file
        torch.save(payload, tmp)
    return path


def load_model(source: str | Path | None = None, num_exposures: int = 2,
               map_location: str | torch.device = "cpu") -> HDRNet:
    """Load an :class:`HDRNet` from the shipped weights (default), a weights file written by
    :func:`save_weights`, or a Lightning checkpoint of :class:`hdrnet.module.HDRVideoModule`.

    Always ``torch.load(..., weights_only=True)``: a file that needs arbitrary unpickling (a
    tampered or foreign checkpoint) is refused with :class:`CheckpointError` and nothing of it
    runs.
    """
    validation.check_model(source)
    path = Path(source) if source is not None else default_weights_path(
        validation.check_num_exposures(num_exposures))
    if not path.is_file():
        hint = " (the shipped model is missing from this install)" if source is None else ""
        what = "is a folder, not a checkpoint" if path.is_dir() else "no such checkpoint"
        raise CheckpointError(f"{validation.one_line(str(path))}: {what}{hint}")
    # one-line CheckpointErrors for unreadable, unsafe, malformed or misfitting files
    ckpt = validation.read_checkpoint(path, map_location)
    return validation.build_network(path, *validation.checkpoint_contents(path, ckpt)).eval()


def auto_scale(net: HDRNet, height: int, width: int) -> Scales:
    """Multipliers (flow, heads) of the network's own flow and head scales for a frame size:
    the smallest powers of two that bring the flow CNN's input under FLOW_MAX_SIDE and the
    heads' under HEAD_MAX_SIDE. Small frames (the training sizes) run as trained: (1, 1)."""
    side = max(height, width)

    def mult(base: int, limit: int) -> int:
        m = 1
        while side / (base * m) > limit:
            m *= 2
        return m

    return Scales(mult(net.flow_scale, FLOW_MAX_SIDE), mult(net.refine.scale, HEAD_MAX_SIDE))


_ALLOCATOR_TUNED = False


def keep_large_allocations() -> None:
    """Ask glibc's malloc to serve large blocks from its heap and keep freed memory.

    By default every full-resolution temporary (25 MB at 1080p) is a fresh mmap that the kernel
    zero-fills page by page, then unmaps on free; the network's elementwise full-resolution work
    spends most of its time in those page faults. ``HDRNET_KEEP_MALLOC=0 python
    benchmarks/speed.py --sizes 1080p --exposures 2`` against the default: 1.70 -> 1.25 s per
    frame on this project's 2-core machine.
    Called once, when a CPU :class:`Reconstructor` is made (never at import); a no-op where
    glibc is absent or HDRNET_KEEP_MALLOC=0.
    """
    global _ALLOCATOR_TUNED
    import ctypes
    import os

    if _ALLOCATOR_TUNED or os.environ.get("HDRNET_KEEP_MALLOC", "1") == "0":
        return
    _ALLOCATOR_TUNED = True
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return
    m_trim_threshold, m_mmap_threshold = -1, -3  # glibc's mallopt parameter numbers
    libc.mallopt(m_mmap_threshold, 1 << 30)
    libc.mallopt(m_trim_threshold, 1 << 30)


@dataclass
class _Frame:
    ldr: Tensor  # [1, 3, H, W]
    lin: Tensor
    ev: Tensor  # [1]
    #: (gain, flow scale, finer) -> the frame as the flow CNN sees it (HDRNet.flow_image)
    flow_images: dict = field(default_factory=dict)


class Reconstructor:
    """Streams HDR frames out of an alternating-exposure clip.

    Args:
        model: an :class:`HDRNet` (the reconstructor runs its own copy, so the caller's network
            is left as it is), a checkpoint path, or None for the shipped model.
        num_exposures: which shipped model to load when ``model`` is None.
        device: "cpu" (default), "cuda", "cuda:1", ...
        precision: "fp32", or "fp16"/"bf16" (CUDA autocast).
        threads: torch CPU threads (None leaves torch's setting).
        scale: resolution multiplier of flow and heads (one int for both, or (flow, heads));
            None picks :func:`auto_scale` per frame size.
        tile: warps, refinement and merge run on tiles of at most this side (plus margins,
            :mod:`hdrnet.models.tiling`) so that memory does not grow with the frame; 0 never tiles;
            None (default) tiles frames larger than AUTO_TILE_PIXELS with DEFAULT_TILE on the
            CPU and never on a GPU (a 4K frame untiled needs about 9 GB there).
        denoise: the graph's last stage, the merged frame's noise filter
            (:mod:`hdrnet.models.denoise`); False keeps the merge's own noise and grain.
    """

    def __init__(self, model: HDRNet | str | Path | None = None, num_exposures: int = 2,
                 device: str | torch.device = "cpu", precision: str = "fp32",
                 threads: int | None = None, scale: int | tuple[int, int] | None = None,
                 tile: int | None = None, denoise: bool = True) -> None:
        if not isinstance(denoise, bool):
            raise ValueError(f"denoise must be True or False, got {denoise!r}")
        self.ablation = Ablation(denoise=denoise)
        if tile is not None and (isinstance(tile, bool) or not isinstance(tile, int)
                                 or tile < 0):
            raise ValueError(f"tile must be None, 0 or a positive number of pixels, got {tile!r}")
        self.tile = tile
        self.device = validation.check_device(device)  # ValueErrors naming the argument
        threads, scale = validation.check_threads(threads), validation.check_scale(scale)
        validation.check_model(model)
        if precision not in ("fp32", "fp16", "bf16"):
            raise ValueError(f"precision must be fp32, fp16 or bf16, got {precision!r}")
        if precision != "fp32" and self.device.type != "cuda":
            raise ValueError(f"{precision} autocast needs a CUDA device, got {self.device}")
        self.precision = precision
        if threads is not None:
            torch.set_num_threads(int(threads))
        if self.device.type == "cpu":
            keep_large_allocations()
        net = copy.deepcopy(model) if isinstance(model, HDRNet) else load_model(model,
                                                                                 num_exposures)
        self.net = net.to(self.device).eval()
        # the heads' convolutions run faster in channels-last on oneDNN (about 2x for one head
        # at 480x272 in a one-off check); the flow CNN's, at lower resolution, do not
        self.net.refine.to(memory_format=torch.channels_last)
        self.net.merge.to(memory_format=torch.channels_last)
        self.scale = None if scale is None else Scales(*((scale, scale) if isinstance(scale, int)
                                                         else scale))

    @property
    def num_exposures(self) -> int:
        return self.net.num_exposures

    def _autocast(self) -> contextlib.AbstractContextManager:
        if self.precision == "fp32":
            return contextlib.nullcontext()
        dtype = torch.float16 if self.precision == "fp16" else torch.bfloat16
        return torch.autocast(self.device.type, dtype=dtype)

    # ------------------------------------------------------------------ streaming core
    @torch.inference_mode()
    def stream(self, frames: Sequence | np.ndarray | Tensor | Callable[[int], np.ndarray],
               exposures: Sequence[float], response: Response | str = "srgb",
               length: int | None = None, only: Sequence[int] | None = None
               ) -> Iterator[tuple[int, Tensor]]:
        """Yield ``(index, hdr)`` for every frame, in order; ``hdr`` is (3, H, W) float32 on the
        CPU, in EV-0 units.

        Args:
            frames: (T, H, W, 3) array / (T, 3, H, W) tensor of codes in [0, 1], a sequence of
                (H, W, 3) arrays (e.g. :class:`hdrnet.io.LDRSequence`), or a function i -> frame.
                Only the frames of the current window are held in memory.
            exposures: EV of every frame.
            response: the camera response (object or spec, e.g. "srgb", "gamma:2.2").
            length: number of frames when ``frames`` is a function.
            only: reconstruct just these frame indices (e.g. to resume); the frames and flows
                they need are still read and computed, nothing else.
        """
        response = get_response(response)
        frames, only = validation.check_stream(frames, exposures, length, only)  # ValueErrors
        get = frames if callable(frames) and not hasattr(frames, "__len__") else frames.__getitem__
        total = len(frames) if length is None and hasattr(frames, "__len__") else length
        if total is None:
            raise ValueError("length is required when frames is a function")
        if len(exposures) != total:
            raise ValueError(f"{len(exposures)} exposures for {total} frames")
        evs = check_cycle(exposures, self.num_exposures)
        k = self.num_exposures
        frame_cache: OrderedDict[int, _Frame] = OrderedDict()
        # (i, j) -> flows i->j, j->i; (i, j, "between") -> the unseen fill's
        flow_cache: dict[tuple, tuple[Tensor, Tensor]] = {}
        scale = None
        todo = range(total) if only is None else sorted(set(int(i) for i in only))
        for n in todo:
            idx = window_indices(n, total, k)
            for i in idx:
                if i not in frame_cache:
                    frame_cache[i] = self._load(get(i), evs[i], response)
            ref = frame_cache[n]
            if scale is None:
                h, w = ref.ldr.shape[-2:]
                scale = self.scale or auto_scale(self.net, h, w)
                flow_scale = self.net.flow_scale * scale.flow
            with self._autocast():
                pair = functools.partial(self._pair_flows, frames=frame_cache, cache=flow_cache,
                                         flow_scale=flow_scale)  # (i, j) -> flows i->j, j->i
                size = tuple(ref.ldr.shape[-2:])
                zero = ref.ldr.new_zeros((1, 2, *ref.ldr.shape[-2:]))
                flows = [tuple(self.net.flow_to_frame(f, size, flow_scale) for f in pair(n, i))
                         if i != n else (zero, zero) for i in idx]
                # the unseen fill's flows between the two neighbours of each missing exposure,
                # needed only where they are darker than the reference (a dark reference is
                # never filled); at a clip's ends both neighbours can be one frame: no fill
                groups = [(idx[a], idx[b]) for a, b in zip(*self.net.group_frames(len(idx)))]
                between = None
                if (self.net.fills_unseen(flow_scale=flow_scale) and all(a != b for a, b in groups)
                        and any(evs[a] < evs[n] for a, _ in groups)):
                    between = torch.stack([torch.stack([
                        self.net.flow_to_frame(f, size, flow_scale) for f in self._between_flows(
                            a, b, frame_cache, flow_cache, flow_scale)], 1) for a, b in groups], 1)
                # the global motion fits, over the whole frame (before any tiling)
                window_ev = torch.stack([frame_cache[i].ev[0] for i in idx])[None]
                ref_to, motion, trust = self.net.window_fits(
                    [frame_cache[i].lin for i in idx], window_ev, [f for f, _ in flows], scale,
                    self.ablation)
                # kept per frame: a tile stacks only its crops, no full-size window copy
                window = Frames(tuple(frame_cache[i].ldr for i in idx),
                                tuple(frame_cache[i].lin for i in idx), window_ev)
                hdr = self.net(window, Flows(tuple(ref_to), tuple(b for _, b in flows),
                                             between, motion, trust),
                               scales=scale, tile=self._tile(h, w), intermediates=False,
                               ablation=self.ablation)["hdr"]
            yield n, hdr[0].float().cpu()
            # keep only what later windows can still use: memory stays flat
            lowest = n + 1 - (k - 1)
            for i in [i for i in frame_cache if i < lowest]:
                del frame_cache[i]
            for key in [key for key in flow_cache if key[0] < lowest]:
                del flow_cache[key]

    def _pair_flows(self, i: int, j: int, frames: dict[int, _Frame],
                    cache: dict[tuple, tuple[Tensor, Tensor]], flow_scale: int
                    ) -> tuple[Tensor, Tensor]:
        """Flows i->j and j->i on the flow CNN's grid (:meth:`HDRNet.flow_to_frame` brings
        them to the frame), each pair computed once and cached under (min, max): 1/flow_scale²
        of full-resolution flows' memory."""
        key = (min(i, j), max(i, j))
        if key not in cache:
            a, b = frames[key[0]], frames[key[1]]
            f_ab, f_ba, _ = self.net.pair_flows(a.lin, a.ev, a.ldr, b.lin, b.ev, b.ldr,
                                                flow_scale=flow_scale, on_grid=True,
                                                images=self._flow_images(
                                                    a, b, flow_scale,
                                                    self.net.refines_finer(flow_scale)))
            cache[key] = (f_ab.float(), f_ba.float())
        f_ab, f_ba = cache[key]
        return (f_ab, f_ba) if key[0] == i else (f_ba, f_ab)

    def _between_flows(self, a: int, b: int, frames: dict[int, _Frame],
                       cache: dict[tuple, tuple[Tensor, Tensor]], flow_scale: int
                       ) -> tuple[Tensor, Tensor]:
        """Flows a->b and b->a of the unseen fill (:meth:`HDRNet.between_flows`) on the flow
        CNN's grid, computed once and cached under (min, max, "between")."""
        key = (min(a, b), max(a, b), "between")
        if key not in cache:
            fa, fb = frames[key[0]], frames[key[1]]
            f_ab, f_ba = self.net.between_flows(
                fa.lin, fa.ev, fa.ldr, fb.lin, fb.ev, fb.ldr, flow_scale=flow_scale,
                on_grid=True, images=self._flow_images(fa, fb, flow_scale))
            cache[key] = (f_ab.float(), f_ba.float())
        f_ab, f_ba = cache[key]
        return (f_ab, f_ba) if key[0] == a else (f_ba, f_ab)

    def _flow_images(self, a: _Frame, b: _Frame, flow_scale: int, finer: bool = False
                     ) -> tuple[Tensor, Tensor]:
        """The pair's :meth:`HDRNet.flow_image`, each made once per frame, gain, scale and grid
        (a 2-exposure frame meets two gains in three pairs)."""
        gains = match_gains(a.ev, b.ev)
        out = []
        for frame, gain in zip((a, b), gains):
            key = (float(gain), flow_scale, finer)
            if key not in frame.flow_images:
                frame.flow_images[key] = self.net.flow_image(frame.lin, frame.ldr, gain,
                                                             flow_scale, finer)
            out.append(frame.flow_images[key])
        return out[0], out[1]

    def _tile(self, height: int, width: int) -> int | None:
        """Tile side for a frame size (None: untiled)."""
        if self.tile is None:  # bounded host memory on the CPU; a GPU runs whole frames
            big = height * width > AUTO_TILE_PIXELS and self.device.type == "cpu"
            return DEFAULT_TILE if big else None
        return self.tile or None

    def _load(self, frame: np.ndarray | Tensor, ev: float, response: Response) -> _Frame:
        t = torch.as_tensor(np.asarray(frame) if not torch.is_tensor(frame) else frame)
        if not t.is_floating_point():  # integer codes: scale by the type's range
            top = {torch.uint8: 255.0, torch.int16: 32767.0, torch.int32: 2.0**31 - 1}
            if t.dtype not in top and str(t.dtype) != "torch.uint16":
                raise ValueError(f"frames of dtype {t.dtype} are not supported")
            t = t.to(torch.float32) / top.get(t.dtype, 65535.0)
        t = t.to(torch.float32)
        if t.ndim != 3:
            raise ValueError(f"a frame must be (H, W, 3) or (3, H, W), got {tuple(t.shape)}")
        if t.shape[-1] == 3 and t.shape[0] != 3:
            t = t.permute(2, 0, 1)
        ldr = t.contiguous()[None].to(self.device)
        if not torch.isfinite(ldr).all():
            raise ValueError("frame holds non-finite values")
        ldr = ldr.clamp(0.0, 1.0)
        return _Frame(ldr=ldr, lin=linearize(ldr, response),
                      ev=torch.tensor([ev], dtype=torch.float32, device=self.device))

    # ------------------------------------------------------------------ conveniences
    def reconstruct(self, frames: Sequence | np.ndarray | Tensor, exposures: Sequence[float],
                    response: Response | str = "srgb") -> Tensor:
        """All HDR frames at once, (T, 3, H, W). For long clips prefer :meth:`stream`."""
        return torch.stack([hdr for _, hdr in self.stream(frames, exposures, response)])

    def window_batch(self, ldr: Tensor, ev: Tensor, response: Response | str = "srgb") -> Tensor:
        """The network's batch forward on ready windows (B, N, 3, H, W), (B, N) -> (B, 3, H, W)."""
        response = get_response(response)
        with torch.inference_mode(), self._autocast():
            ldr = ldr.to(self.device)
            out = self.net(Frames(ldr, linearize(ldr, response), ev.to(self.device)),
                           ablation=self.ablation)
        return out["hdr"].float().cpu()
