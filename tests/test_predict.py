"""``hdrnet predict`` in process: chunks stream through the same graph as ``hdrnet reconstruct``,
give its frames, and compute each flow once per chunk."""

import lightning as L
import pytest
import torch
from conftest import make_clip, tiny_net

from hdrnet.inference import Reconstructor
from hdrnet.io import LDRSequence
from hdrnet.models import HDRNet
from hdrnet.module import HDRVideoModule
from hdrnet.predict import ClipPredictDataModule, HDRPredictionWriter, chunk_runs


def test_chunk_runs_split_at_gaps_and_size():
    assert chunk_runs([0, 1, 2, 3, 4], 2) == [[0, 1], [2, 3], [4]]
    assert chunk_runs([0, 1, 4, 5, 6], 8) == [[0, 1], [4, 5, 6]]
    assert chunk_runs([], 3) == []
    with pytest.raises(ValueError, match="chunk_size"):
        chunk_runs([0], 0)


def _count_pairs(monkeypatch) -> list:
    calls = []
    orig = HDRNet.pair_flows

    def counting(self, lin_a, *args, **kwargs):
        calls.append(lin_a.shape[0])
        return orig(self, lin_a, *args, **kwargs)

    monkeypatch.setattr(HDRNet, "pair_flows", counting)
    return calls


def _predict(clip, out, chunk_size, net, cycle=(-2.0, 1.0)):
    """Frame index -> HDR of ``trainer.predict`` with the EXR writer (frames already in
    ``out`` are skipped)."""
    trainer = L.Trainer(accelerator="cpu", logger=False, enable_progress_bar=False,
                        enable_model_summary=False, callbacks=[HDRPredictionWriter()])
    dm = ClipPredictDataModule(str(clip), str(out), exposures=list(cycle),
                               chunk_size=chunk_size)
    preds = trainer.predict(HDRVideoModule(net), datamodule=dm, return_predictions=True)
    return {n: hdr for p in preds for n, hdr in zip(p["index"], p["hdr"])}


@pytest.mark.parametrize("k", [2, 3])
def test_predict_equals_reconstruct_and_computes_each_flow_once_per_chunk(
        tmp_path, monkeypatch, one_thread, k):
    cycle = (-2.0, 1.0) if k == 2 else (-2.0, 0.0, 2.0)
    clip = tmp_path / "clip"
    evs = make_clip(clip, frames=7, cycle=cycle)
    net = tiny_net(k)
    calls = _count_pairs(monkeypatch)
    seq = LDRSequence(str(clip), exposures=",".join(map(str, cycle)))
    streamed = Reconstructor(net).reconstruct(seq, evs, "srgb")
    stream_calls = len(calls)
    calls.clear()
    # one chunk: the same flows as one stream, each computed once; for 2 exposures that is the
    # 6 adjacent pairs and the 3 same-exposure pairs around the bright references 1, 3, 5
    whole = _predict(clip, tmp_path / "one", 7, net, cycle)
    assert len(calls) == stream_calls
    if k == 2:
        assert stream_calls == 9
    assert sorted(whole) == list(range(7))
    for n in range(7):
        torch.testing.assert_close(whole[n], streamed[n], rtol=0, atol=0)
    calls.clear()
    # chunks [0-2], [3-5], [6]: each streams its own windows, with its own flows
    chunked = _predict(clip, tmp_path / "three", 3, net, cycle)
    per_chunk = []
    for refs in ([0, 1, 2], [3, 4, 5], [6]):
        calls_before = len(calls)
        list(Reconstructor(net).stream(seq, evs, "srgb", only=refs))
        per_chunk.append(len(calls) - calls_before)
    assert len(calls) == 2 * sum(per_chunk)  # predict's calls, then the same again above
    if k == 2:  # frames 0-3: 3 adjacent + (0, 2); 2-6: 4 + (2, 4), (4, 6); 5-6: (5, 6)
        assert per_chunk == [4, 6, 1]
    for n in range(7):
        torch.testing.assert_close(chunked[n], streamed[n], rtol=0, atol=0)


def test_predict_writes_only_missing_frames(tmp_path, one_thread):
    from hdrnet.io import read_exr

    clip, out = tmp_path / "clip", tmp_path / "out"
    make_clip(clip, frames=5)
    net = tiny_net()
    first = _predict(clip, out, 2, net)
    assert sorted(first) == list(range(5))
    written = sorted(p.stem for p in out.glob("*.exr"))
    assert written == [f"frame_{i:03d}" for i in range(5)]
    img, attrs = read_exr(out / "frame_002.exr")
    assert int(attrs["frame_index"]) == 2 and float(attrs["ev"]) == -2.0
    assert attrs["source_file"] == "frame_002.png"  # relative, as hdrnet reconstruct writes
    (out / "frame_003.exr").unlink()
    again = _predict(clip, out, 2, net)
    assert sorted(again) == [3]
    torch.testing.assert_close(again[3], first[3], rtol=0, atol=0)  # a resumed frame is the same


def test_predict_refuses_half_weights(tmp_path):
    clip = tmp_path / "clip"
    make_clip(clip, frames=3)
    module = HDRVideoModule(tiny_net().half())
    trainer = L.Trainer(accelerator="cpu", logger=False, enable_progress_bar=False,
                        enable_model_summary=False)
    dm = ClipPredictDataModule(str(clip), str(tmp_path / "out"), exposures=[-2.0, 1.0])
    with pytest.raises(ValueError, match="^hdrnet predict runs the network in float32"):
        trainer.predict(module, datamodule=dm, return_predictions=True)
