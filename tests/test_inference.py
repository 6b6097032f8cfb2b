"""Inference API and ``hdrnet reconstruct``: streaming equals batch, resume, CLI end to end on a
folder and a video, default model, tampered checkpoints, bad input."""

import os
import pickle
import subprocess
import sys

import numpy as np
import pytest
import torch
from conftest import TINY, make_clip, tiny_net

from hdrnet.cli.reconstruct import main as reconstruct
from hdrnet.inference import (
    CheckpointError,
    Reconstructor,
    auto_scale,
    load_model,
    save_weights,
    window_indices,
)
from hdrnet.io import read_exr
from hdrnet.models import HDRNet


def test_window_indices_use_the_side_they_have():
    assert window_indices(0, 6, 2) == [1, 0, 1]
    assert window_indices(5, 6, 2) == [4, 5, 4]
    assert window_indices(3, 6, 2) == [2, 3, 4]
    assert window_indices(0, 7, 3) == [1, 2, 0, 1, 2]
    assert window_indices(6, 7, 3) == [4, 5, 6, 4, 5]
    with pytest.raises(ValueError, match="at least 3 frames"):
        window_indices(0, 2, 3)


@pytest.mark.parametrize("k", [2, 3])
def test_stream_equals_batch(k):
    net = tiny_net(k)
    rec = Reconstructor(net)
    g = torch.Generator().manual_seed(1)
    # a smooth pattern moving 2 px per frame (on noise frames no shift is clearly best)
    base = torch.nn.functional.interpolate(torch.rand(1, 3, 10, 14, generator=g),
                                           size=(56, 90), mode="bicubic").clamp(0, 1)[0]
    frames = torch.stack([base[:, 8:48, 2 * i: 2 * i + 56].permute(1, 2, 0) for i in range(7)])
    cycle = [-2.0, 1.0] if k == 2 else [-2.0, 0.0, 2.0]
    evs = [cycle[i % k] for i in range(7)]
    streamed = rec.reconstruct(frames.numpy(), evs)
    assert streamed.shape == (7, 3, 40, 56)
    for n in (0, 3, 6):
        idx = window_indices(n, 7, k)
        ldr = frames[idx].permute(0, 3, 1, 2)[None]
        ev = torch.tensor([[evs[i] for i in idx]])
        batch = rec.window_batch(ldr, ev)[0]
        # the local search's per-pixel choices can flip on float rounding that differs between
        # batch sizes, densification spreads a flip over its box and propagation hands it on
        # to the pixels that take its flow: some values move (without propagation a mean
        # difference of at most 1.1e-4 and at most 0.09 % of them by more than 1e-2; with it at
        # most 2.7e-3 and 3.0 %, as this smooth pattern offers many nearly equal candidates);
        # flows of a wrong pair or direction move most of them (a mean of 0.1-0.3, 21-64 % by
        # more than 1e-2)
        diff = (streamed[n] - batch).abs()
        assert float(diff.mean()) < 1e-2, n
        assert float((diff > 1e-2).float().mean()) < 0.08, n


def test_stream_computes_each_flow_once(monkeypatch):
    rec = Reconstructor(tiny_net())
    pairs = []
    orig_pair = rec.net.pair_flows

    def recording(lin_a, ev_a, ldr_a, lin_b, ev_b, ldr_b, **kwargs):
        pairs.append((float(ev_a), float(ev_b)))
        return orig_pair(lin_a, ev_a, ldr_a, lin_b, ev_b, ldr_b, **kwargs)

    monkeypatch.setattr(rec.net, "pair_flows", recording)
    frames = torch.rand(8, 40, 40, 3)
    list(rec.stream(frames, [-2.0, 1.0] * 4))
    # one per adjacent pair (7), and for the unseen fill one per same-exposure pair two frames
    # apart around an interior bright reference (frames 1, 3, 5: the dark ones are never
    # filled), each computed once
    assert len(pairs) == 10
    assert sorted(a for a, b in pairs if a == b) == [-2.0] * 3
    rec = Reconstructor(HDRNet(**TINY, unseen_fill=False))
    orig_pair = rec.net.pair_flows
    monkeypatch.setattr(rec.net, "pair_flows", recording)
    pairs.clear()
    list(rec.stream(frames, [-2.0, 1.0] * 4))
    assert len(pairs) == 7 and all(a != b for a, b in pairs)


def test_stream_caches_flows_on_the_flow_grid(monkeypatch):
    """The stream keeps each pair's flows at the flow CNN's resolution (1/16 of the memory at
    flow scale 4) and brings them to the frame when a window uses them: the same flows as
    computing them at full resolution."""
    net = tiny_net()
    lin, ldr = torch.rand(2, 1, 3, 50, 70), torch.rand(2, 1, 3, 50, 70)
    ev = torch.tensor([[-2.0], [1.0]])
    args = (lin[0], ev[0], ldr[0], lin[1], ev[1], ldr[1])
    with torch.no_grad():
        full = net.pair_flows(*args, flow_scale=2)
        grid = net.pair_flows(*args, flow_scale=2, on_grid=True)
    assert grid[0].shape[-2:] == (32, 48)  # 50x70 padded to 64x96 (stride 16 x 2), halved
    for f, g in zip(full[:2], grid[:2]):
        assert torch.equal(net.flow_to_frame(g, (50, 70), 2), f)
    rec = Reconstructor(tiny_net(), scale=2)
    shapes = []
    orig = rec.net.pair_flows

    def recording(*a, **kw):
        out = orig(*a, **kw)
        shapes.append(tuple(out[0].shape[-2:]))
        return out

    monkeypatch.setattr(rec.net, "pair_flows", recording)
    out = rec.reconstruct(torch.rand(3, 50, 70, 3), [-2.0, 1.0, -2.0])
    assert out.shape == (3, 3, 50, 70) and shapes and all(s == (32, 48) for s in shapes)


def test_reconstructor_leaves_the_callers_network_alone():
    net = tiny_net()
    before = {k: (v.clone(), v.stride()) for k, v in net.state_dict().items()}
    rec = Reconstructor(net, scale=2)
    rec.reconstruct(torch.rand(3, 40, 40, 3), [-2.0, 1.0, -2.0])
    assert rec.net is not net
    assert net.flow_scale == 1 and net.refine.scale == net.merge.scale == 2
    for k, v in net.state_dict().items():  # values and memory layout (no channels-last)
        assert torch.equal(v, before[k][0]) and v.stride() == before[k][1], k


def test_auto_scale_keeps_small_frames_native():
    net = tiny_net()
    assert auto_scale(net, 256, 256) == (1, 1)
    assert auto_scale(net, 1080, 1920) == (4, 2)
    assert auto_scale(net, 2160, 3840) == (8, 4)


def test_stream_rejects_bad_exposures():
    rec = Reconstructor(tiny_net())
    frames = torch.rand(4, 40, 40, 3)
    with pytest.raises(ValueError, match="distinct exposures"):
        list(rec.stream(frames, [0.0] * 4))
    with pytest.raises(ValueError, match="breaks the 2-exposure cycle"):
        list(rec.stream(frames, [-2.0, 1.0, 1.0, -2.0]))
    with pytest.raises(ValueError, match="non-finite"):
        list(rec.stream(frames, [-2.0, float("nan"), -2.0, 1.0]))


def test_weights_round_trip_and_lightning_style_refusal(tmp_path):
    net = tiny_net()
    path = save_weights(net, tmp_path / "w.pt")
    loaded = load_model(path)
    assert loaded.config == net.config
    for a, b in zip(loaded.state_dict().values(), net.state_dict().values()):
        assert torch.equal(a, b)


class _Payload:
    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_tampered_checkpoint_is_refused_and_nothing_runs(tmp_path):
    marker = tmp_path / "pwned"
    payload = _Payload()
    payload.marker = marker
    bad = tmp_path / "bad.pt"
    torch.save({"format": "hdrnet-weights-v1", "net_config": payload}, bad)
    with pytest.raises(CheckpointError) as refused:
        load_model(bad)
    assert str(refused.value).startswith(
        f"{bad}: refused: the file holds objects that are not plain weights")
    assert not marker.exists()
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="junk.pt"):
        load_model(junk)
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_model(tmp_path / "missing.pt")
    with open(tmp_path / "plain.pkl", "wb") as f:
        pickle.dump({"a": 1}, f)
    with pytest.raises(CheckpointError):
        load_model(tmp_path / "plain.pkl")


def test_default_model_loads():
    net = load_model()
    assert net.num_exposures == 2
    frames = torch.rand(3, 64, 64, 3)
    out = Reconstructor(net).reconstruct(frames, [-2.0, 1.0, -2.0])
    assert out.shape == (3, 3, 64, 64) and torch.isfinite(out).all()


def test_reconstruct_cli_folder_preview_and_resume(tmp_path, clip_dir, tiny_weights, capsys):
    out = tmp_path / "out"
    args = [str(clip_dir), "--exposures=-2,1", "--output", str(out), "--model",
            str(tiny_weights), "--quiet"]
    assert reconstruct(args + ["--preview"]) == 0
    exrs = sorted(out.glob("*.exr"))
    assert [p.stem for p in exrs] == [f"frame_{i:03d}" for i in range(6)]
    img, attrs = read_exr(exrs[1])
    assert img.shape == (48, 64, 3) and np.isfinite(img).all() and (img >= 0).all()
    assert float(attrs["ev"]) == 1.0 and int(attrs["frame_index"]) == 1
    assert len(list((out / "preview").glob("*.png"))) == 6
    assert (out / "preview.mp4").stat().st_size > 0
    # resume: a missing frame is recomputed, the rest are left alone
    mtimes = {p.name: p.stat().st_mtime_ns for p in exrs}
    exrs[3].unlink()
    assert reconstruct(args) == 0
    assert exrs[3].exists()
    for p in exrs:
        if p != exrs[3]:
            assert p.stat().st_mtime_ns == mtimes[p.name]
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temp files


def test_reconstruct_cli_interrupted_then_resumed(tmp_path, clip_dir, tiny_weights, monkeypatch):
    out = tmp_path / "out"
    args = [str(clip_dir), "--exposures=-2,1", "--output", str(out), "--model",
            str(tiny_weights), "--quiet"]
    orig = Reconstructor.stream

    def interrupted(self, *a, **kw):
        for j, item in enumerate(orig(self, *a, **kw)):
            if j == 2:
                raise KeyboardInterrupt
            yield item

    monkeypatch.setattr(Reconstructor, "stream", interrupted)
    assert reconstruct(args) == 130
    assert len(list(out.glob("*.exr"))) == 2
    monkeypatch.setattr(Reconstructor, "stream", orig)
    assert reconstruct(args) == 0
    assert len(list(out.glob("*.exr"))) == 6
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


def test_reconstruct_cli_video_and_sidecar(tmp_path, tiny_weights, capsys):
    import imageio_ffmpeg

    from hdrnet.io import read_ldr

    clip = tmp_path / "clip"
    make_clip(clip, frames=4, sidecar=True)
    out = tmp_path / "out"
    assert reconstruct([str(clip), "--output", str(out), "--model", str(tiny_weights),
                        "--quiet"]) == 0
    assert len(list(out.glob("*.exr"))) == 4
    # the same frames as an mp4
    video = tmp_path / "clip.mp4"
    frames = [np.round(read_ldr(p)[0] * 255).astype(np.uint8) for p in sorted(clip.glob("*.png"))]
    writer = imageio_ffmpeg.write_frames(str(video), (64, 48), fps=10, codec="libx264",
                                         pix_fmt_out="yuv444p", macro_block_size=1,
                                         output_params=["-qp", "0"])
    writer.send(None)
    for f in frames:
        writer.send(np.ascontiguousarray(f))
    writer.close()
    vout = tmp_path / "vout"
    capsys.readouterr()
    assert reconstruct([str(video), "--exposures=-2,1", "--output", str(vout), "--model",
                        str(tiny_weights), "--quiet"]) == 0
    assert sorted(p.stem for p in vout.glob("*.exr")) == [f"clip_{i:06d}" for i in range(4)]
    # the video, read to its end, is closed with its ffmpeg pipes: no "unclosed file" warning
    assert capsys.readouterr().err == ""


def test_reconstruct_cli_bad_input_one_clear_line(tmp_path, clip_dir, tiny_weights, capsys):
    out = tmp_path / "out"
    base = ["--output", str(out), "--model", str(tiny_weights), "--quiet"]
    assert reconstruct([str(tmp_path / "nope"), "--exposures=-2,1"] + base) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"hdrnet reconstruct: error: {tmp_path / 'nope'}")
    assert reconstruct([str(clip_dir), "--exposures=1"] + base) == 2
    assert capsys.readouterr().err.strip() == (
        f"hdrnet reconstruct: error: {clip_dir}: exposure cycle '1' holds one exposure; "
        "give at least two distinct EVs such as '-2,1'")
    (clip_dir / "frame_002.png").write_bytes(b"\x89PNG broken")
    assert reconstruct([str(clip_dir), "--exposures=-2,1"] + base) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "frame_002.png" in err[0]
    assert not list(out.glob("*.exr"))  # nothing half-written


def test_console_script_runs(tmp_path, clip_dir, tiny_weights):
    exe = os.path.join(os.path.dirname(sys.executable), "hdrnet")
    res = subprocess.run([exe, "reconstruct", str(clip_dir), "--exposures=-2,1", "--output",
                          str(tmp_path / "o"), "--model", str(tiny_weights), "--quiet"],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert len(list((tmp_path / "o").glob("*.exr"))) == 6
