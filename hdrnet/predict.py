"""``hdrnet predict``: the reconstruction through Lightning, so a long clip can be split over
several devices or machines (each rank writes its own frames).

    hdrnet predict -c configs/predict.yaml --data.input clip/ --data.output out/ \
        [--data.exposures "[-2, 1]"] [--trainer.devices 2 --trainer.strategy ddp]

The clip is split into chunks of up to ``chunk_size`` consecutive frames still to be written.
A chunk carries its frames plus the K - 1 frames beyond each end that its windows read
(:func:`hdrnet.cycle.window_indices`), and the predict step streams it with
:meth:`hdrnet.inference.Reconstructor.stream`: each flow is computed once per chunk, and every
frame equals ``hdrnet reconstruct``'s (same graph, scales and tiling).
"""

from __future__ import annotations

from typing import Any, Sequence

import lightning as L
import numpy as np
import torch
from lightning.pytorch.callbacks import BasePredictionWriter
from torch.utils.data import DataLoader, Dataset

from hdrnet.cycle import window_indices

__all__ = ["ClipChunks", "ClipPredictDataModule", "HDRPredictionWriter", "chunk_runs"]


def chunk_runs(todo: Sequence[int], chunk_size: int) -> list[list[int]]:
    """Split sorted frame indices into runs of consecutive indices of at most ``chunk_size``."""
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be at least 1, got {chunk_size}")
    runs: list[list[int]] = []
    for n in todo:
        if runs and n == runs[-1][-1] + 1 and len(runs[-1]) < chunk_size:
            runs[-1].append(n)
        else:
            runs.append([n])
    return runs


class ClipChunks(Dataset):
    """One chunk of frames still to be written per item.

    An item: ``ldr`` (F, 3, H, W) codes of frames ``first`` .. ``first`` + F - 1, ``refs`` the
    frames to reconstruct from them, ``exposures`` (F,) those frames' EVs, the ``response``
    spec, and per reference its ``source`` frame path. The F frames hold every window of the
    references (:func:`hdrnet.cycle.window_indices`) and reach a clip end wherever a window
    does, so the chunk streamed as a clip of its own gives the clip's windows.
    """

    def __init__(self, input: str, output: str, exposures: Sequence[float] | None = None,
                 exposure_offset: int = 0, response: str = "srgb", num_exposures: int | None = None,
                 overwrite: bool = False, chunk_size: int = 8) -> None:
        from hdrnet.io import LDRSequence
        from hdrnet.io.outputs import FrameWriter
        from hdrnet.photometry import get_response

        spec = ",".join(str(e) for e in exposures) if exposures is not None else None
        self.seq = LDRSequence(input, exposures=spec, exposure_offset=exposure_offset)
        get_response(response)  # a bad spec fails here, before any work
        self.response = response
        self.k = num_exposures or len(set(self.seq.exposures))
        #: the products' names, attributes and resume rule, as ``hdrnet reconstruct``'s
        self.writer = FrameWriter.for_sequence(output, self.seq)
        # resume: what is there is verified, not trusted by name; stale temp files removed
        self.todo = self.writer.plan(self.seq.size, self.seq.exposures, self.seq.paths,
                                     overwrite=overwrite).todo
        self.chunks = chunk_runs(sorted(self.todo), chunk_size)

    def __len__(self) -> int:
        return len(self.chunks)

    def __getitem__(self, j: int) -> dict[str, Any]:
        refs = self.chunks[j]
        total = len(self.seq)
        needed = [i for n in (refs[0], refs[-1]) for i in window_indices(n, total, self.k)]
        first, last = min(needed + refs), max(needed + refs)
        ldr = torch.stack([torch.from_numpy(np.ascontiguousarray(self.seq[i])).permute(2, 0, 1)
                           for i in range(first, last + 1)]).float()
        return {"ldr": ldr, "first": first, "refs": torch.tensor(refs),
                "exposures": torch.tensor([float(e) for e in
                                           self.seq.exposures[first:last + 1]]),
                "response": self.response,
                "source": [str(self.seq.paths[n]) for n in refs]}


def _unbatch(batch: dict) -> dict:
    """The one chunk of a batch of one (the loader's batch_size is 1)."""
    out = {}
    for key, value in batch.items():
        if torch.is_tensor(value):
            out[key] = value[0]
        elif key == "source":  # a list of per-reference strings: [(s,), (s,), ...]
            out[key] = [v[0] for v in value]
        else:
            out[key] = value[0]
    return out


def predict_chunk(reconstructor: Any, batch: dict) -> dict[str, Any]:
    """Stream one chunk (a loader batch of one) -> ``hdr`` (R, 3, H, W) and per-reference
    ``index``, ``ev``, ``source``."""
    chunk = _unbatch(batch)
    first = int(chunk["first"])
    refs = [int(n) for n in chunk["refs"]]
    frames = chunk["ldr"]  # the chunk is streamed as a clip of its own: local indices
    evs = chunk["exposures"].tolist()
    local = [n - first for n in refs]
    hdrs = [hdr for _, hdr in reconstructor.stream(frames, evs, chunk["response"], only=local)]
    return {"hdr": torch.stack(hdrs), "index": refs, "ev": [evs[i] for i in local],
            "source": chunk["source"]}


class ClipPredictDataModule(L.LightningDataModule):
    """Chunks of a user's clip for ``trainer.predict``.

    Args:
        input: folder of frames or a video file.
        output: folder the EXRs go to (read by :class:`HDRPredictionWriter`).
        exposures: EV cycle (default: the sidecar file in the input folder).
        exposure_offset: position in the cycle of the first frame.
        response: camera response spec.
        overwrite: recompute frames already written.
        chunk_size: frames per chunk (one loader item; the unit a device streams); larger
            chunks recompute fewer flows at their ends and hold more frames in memory.
        num_workers: loader processes.
    """

    def __init__(self, input: str, output: str, exposures: list[float] | None = None,
                 exposure_offset: int = 0, response: str = "srgb", overwrite: bool = False,
                 chunk_size: int = 8, num_workers: int = 0) -> None:
        super().__init__()
        if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
            raise ValueError(f"data.chunk_size must be a positive number of frames, "
                             f"got {chunk_size!r}")
        self.input, self.output = input, output
        #: the cycle as given (None: the input's sidecar); ``exposures`` becomes the clip's
        #: distinct EVs after ``setup`` (what the module checks its exposure count against)
        self.cycle = exposures
        self.exposures = exposures
        self.exposure_offset = exposure_offset
        self.response = response
        self.overwrite = overwrite
        self.chunk_size, self.num_workers = chunk_size, num_workers
        self.dataset: ClipChunks | None = None

    def setup(self, stage: str) -> None:
        self.dataset = ClipChunks(self.input, self.output, self.cycle, self.exposure_offset,
                                  self.response, overwrite=self.overwrite,
                                  chunk_size=self.chunk_size)
        self.exposures = sorted(set(self.dataset.seq.exposures))
        # every rank must list the frames to do before any rank writes one
        if self.trainer is not None:
            self.trainer.strategy.barrier("hdrnet-predict-setup")

    def teardown(self, stage: str) -> None:
        """Close the clip (a video's ffmpeg decoder and its pipes)."""
        if self.dataset is not None:
            self.dataset.seq.close()

    def predict_dataloader(self) -> DataLoader:
        assert self.dataset is not None
        return DataLoader(self.dataset, batch_size=1, shuffle=False,
                          num_workers=self.num_workers)


class HDRPredictionWriter(BasePredictionWriter):
    """Writes each predicted frame with the clip's :class:`hdrnet.io.outputs.FrameWriter`
    (``<output>/<stem>.exr``, the attributes and atomic write of ``hdrnet reconstruct``).

    Args:
        half: half-float EXRs (default), else float32.
        compression: EXR compression (``piz`` default).
    """

    def __init__(self, half: bool = True, compression: str = "piz") -> None:
        super().__init__(write_interval="batch")
        self.half, self.compression = half, compression
        self._writer: Any = None

    def on_predict_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        from hdrnet.io.outputs import FrameWriter

        dataset = trainer.datamodule.dataset
        self._writer = FrameWriter(dataset.writer.output, dataset.seq.names, dataset.seq.path,
                                   half=self.half, compression=self.compression)

    def write_on_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule,
                           prediction: Any, batch_indices: Any, batch: Any, batch_idx: int,
                           dataloader_idx: int = 0) -> None:
        writer = self._writer
        for r, hdr in enumerate(prediction["hdr"]):
            writer.write(int(prediction["index"][r]), hdr, float(prediction["ev"][r]),
                         prediction["source"][r])
