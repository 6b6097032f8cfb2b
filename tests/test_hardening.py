"""Regression tests of issue 11: every case of the hostile-but-fair campaign, by class
(silently wrong, tracebacks, resume, leftovers, multi-line errors, valid input refused, too
lenient, the API's obscure errors), and training fault tolerance."""

import os
import subprocess
import sys
import warnings
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from conftest import make_clip, tiny_net

from hdrnet.cli.reconstruct import main as reconstruct
from hdrnet.inference import CheckpointError, Reconstructor, load_model, save_weights
from hdrnet.io import (
    InputError,
    LDRSequence,
    list_frames,
    parse_exposure_cycle,
    read_exr,
    read_ldr,
    read_sidecar,
    write_exr,
    write_ldr,
)
from hdrnet.io.errors import remove_stale_temps
from hdrnet.io.png import raw_png
from hdrnet.photometry import TabulatedResponse, get_response, load_response_table

EVS6 = [-2.0, 1.0] * 3


def _one_line(text: str) -> str:
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, lines
    return lines[0]


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def _args(clip, out, weights, *extra):
    return [str(clip), "--exposures=-2,1", "--output", str(out), "--model", str(weights),
            "--quiet", *extra]


@pytest.fixture
def rec(one_thread):
    return Reconstructor(tiny_net())


@pytest.fixture
def frames():
    return torch.rand(6, 40, 48, 3, generator=torch.Generator().manual_seed(0)).numpy()


# ----------------------------------------------------------------------------- 1 silently wrong
@pytest.mark.parametrize("kind", ["loop", "dangling", "device"])
def test_frame_that_is_no_file_is_refused_not_dropped(clip_dir, kind):
    target = clip_dir / "frame_003.png"
    target.unlink()
    target.symlink_to({"loop": "frame_003.png", "dangling": "gone.png",
                       "device": "/dev/null"}[kind])
    with pytest.raises(InputError, match="frame_003.png: is"):
        list_frames(clip_dir)
    with pytest.raises(InputError, match="frame_003.png"):
        LDRSequence(clip_dir, exposures="-2,1")


def test_huge_exposures_are_refused_everywhere(tmp_path, rec, frames, clip_dir):
    with pytest.raises(ValueError, match="^exposures: the exposure of frame 0 is 1e.308"):
        rec.reconstruct(frames, [1e308, -2.0] * 3)
    with pytest.raises(ValueError, match="^exposures: .*frame 1 is -1e.308"):
        rec.reconstruct(frames, [1.0, -1e308] * 3)
    with pytest.raises(InputError, match="beyond ±64 stops"):
        parse_exposure_cycle("-2,1e308")
    with pytest.raises(InputError, match="exposure of frame 0 is"):
        LDRSequence(clip_dir, exposures=[1e308, 1.0] * 3)
    side = tmp_path / "e.txt"
    side.write_text("ev\n-2\n1e300\n")
    with pytest.raises(InputError, match="e.txt: the exposure of frame b is"):
        read_sidecar(side, ["a", "b"])
    side.write_text("exposure_time\n1e-300\n1e300\n")  # converts to +-996 EV
    with pytest.raises(InputError, match="beyond ±64 stops"):
        read_sidecar(side, ["a", "b"])


def test_path_string_as_frames_is_refused(rec, clip_dir):
    with pytest.raises(ValueError, match="^frames is a path .*LDRSequence"):
        rec.reconstruct(str(clip_dir), EVS6)
    with pytest.raises(ValueError, match="^frames is a path"):
        rec.reconstruct(clip_dir, EVS6)


def test_ambiguous_channel_layout_is_refused(rec):
    with pytest.raises(ValueError, match=r"^frames: frame \d has shape \(3, 40, 3\).*first or last"):
        rec.reconstruct(np.random.rand(6, 3, 40, 3).astype(np.float32), EVS6)


def test_float_frames_out_of_code_range_are_refused(rec, frames):
    with pytest.raises(ValueError, match="frames: frame .* values from .* to 25"):
        rec.reconstruct(frames * 255.0, EVS6)


# ----------------------------------------------------------------------------- 2 tracebacks
@pytest.mark.parametrize("option", [["--scale", "0"], ["--scale", "-1"], ["--scale", "3"],
                                    ["--threads", "0"], ["--threads", "-1"]])
def test_bad_numbers_are_argparse_errors(tmp_path, clip_dir, tiny_weights, option, capsys):
    with pytest.raises(SystemExit) as exit_:
        reconstruct(_args(clip_dir, tmp_path / "o", tiny_weights, *option))
    assert exit_.value.code == 2
    assert f"argument {option[0]}:" in capsys.readouterr().err


@pytest.mark.parametrize("device", ["nonsense", "cuda:abc", "mps", "meta", "cuda:99"])
def test_bad_device_one_line(tmp_path, clip_dir, tiny_weights, device, capsys):
    assert reconstruct(_args(clip_dir, tmp_path / "o", tiny_weights, "--device", device)) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("hdrnet reconstruct: error: device ") and device in line
    assert not list((tmp_path / "o").glob("*.exr"))


def _malformed(tmp_path):
    good = torch.load(save_weights(tiny_net(), tmp_path / "good.pt"), weights_only=True)
    files = {
        "int_meta.pt": {"hdrnet": 1, "state_dict": {}},
        "no_config.pt": {"format": "hdrnet-weights-v1", "state_dict": good["state_dict"]},
        "list.pt": [1, 2, 3],
        "bad_config.pt": {**good, "net_config": {**good["net_config"], "num_exposures": 7}},
        "unknown_key.pt": {**good, "net_config": {**good["net_config"], "rm -rf": 1}},
        "misfit.pt": {**good, "net_config": {**good["net_config"],
                                            "feature_channels": [16, 32, 48]}},
        "nan.pt": {**good, "state_dict": {k: v * float("nan") if v.is_floating_point() else v
                                          for k, v in good["state_dict"].items()}},
        "not_tensors.pt": {**good, "state_dict": {"a": 1}},
    }
    for name, payload in files.items():
        torch.save(payload, tmp_path / name)
    (tmp_path / "trunc.pt").write_bytes((tmp_path / "good.pt").read_bytes()[:3000])
    return [tmp_path / n for n in [*files, "trunc.pt"]]


def test_malformed_checkpoints_one_line_everywhere(tmp_path, clip_dir, capsys):
    from hdrnet.cli.export import main as export

    for path in _malformed(tmp_path):
        with pytest.raises(CheckpointError) as err:
            load_model(path)
        assert str(err.value).startswith(str(path)) and "\n" not in str(err.value), path
        assert reconstruct(_args(clip_dir, tmp_path / "o", path)) == 2
        assert _one_line(capsys.readouterr().err).startswith("hdrnet reconstruct: error: ")
        assert export([str(path), str(tmp_path / "x.pt")]) == 2
        assert _one_line(capsys.readouterr().err).startswith(f"hdrnet export: error: {path}")
    assert not (tmp_path / "x.pt").exists() and not list((tmp_path / "o").glob("*.exr"))


def test_shape_mismatch_is_summarised(tmp_path):
    bad = _malformed(tmp_path)[5]
    with pytest.raises(CheckpointError, match=r"misfit.pt: weights do not fit the network: \d+ "
                                              r"of another shape \(e.g. .*file \(8, .*network \(16,"):
        load_model(bad)


@pytest.mark.parametrize("command, case", [("test", "shipped"), ("test", "truncated"),
                                           ("test", "int_meta"), ("test", "missing"),
                                           ("predict", "shipped"), ("predict", "truncated")])
def test_ckpt_path_refusals_are_one_line(tmp_path, monkeypatch, capsys, command, case):
    import re

    from hdrnet.cli import main as cli

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["hdrnet"])  # LightningCLI warns about pytest's own argv
    root = Path(__file__).parents[1]
    paths = {"shipped": str(root / "hdrnet" / "weights" / "hdrnet_2exp.pt"),
             "truncated": str(_malformed(tmp_path)[-1]),
             "int_meta": str(tmp_path / "int_meta.pt"),
             "missing": str(tmp_path / "missing.ckpt")}
    problems = {"shipped": "is a plain weights file .* use --model.weights",
                "truncated": "not a readable checkpoint", "int_meta": "not an hdrnet checkpoint",
                "missing": "no such checkpoint"}
    config = ["-c", str(root / "configs" / "tiny.yaml")] if command == "test" else [
        "-c", str(root / "configs" / "predict.yaml"), "--data.input", "in", "--data.output", "o"]
    assert cli([command, *config, "--ckpt_path", paths[case]]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith(f"hdrnet {command}: error: {paths[case]}: ")
    assert re.search(problems[case], line), line


# ----------------------------------------------------------------------------- 3 resume
def test_resume_verifies_what_it_skips(tmp_path, clip_dir, tiny_weights, capsys):
    out = tmp_path / "out"
    assert reconstruct(_args(clip_dir, out, tiny_weights)) == 0
    reference = read_exr(out / "frame_001.exr")[0]
    (out / "frame_001.exr").write_bytes(b"unreadable")  # from before: redone
    assert reconstruct(_args(clip_dir, out, tiny_weights)) == 0
    np.testing.assert_array_equal(read_exr(out / "frame_001.exr")[0], reference)
    (out / "frame_002.exr").unlink()
    (out / "frame_002.exr").mkdir()  # a folder does not count as done
    assert reconstruct(_args(clip_dir, out, tiny_weights)) == 2
    assert "frame_002.exr: is a folder" in _one_line(capsys.readouterr().err)
    (out / "frame_002.exr").rmdir()
    # an EXR of another frame (other exposure pattern) is refused, not skipped or clobbered
    write_exr(out / "frame_002.exr", np.ones((48, 64, 3), np.float32),
              attributes={"ev": 1.0, "frame_index": 2})
    assert reconstruct(_args(clip_dir, out, tiny_weights)) == 2
    assert "frame_002.exr: holds frame_index 2 at EV 1.0" in capsys.readouterr().err
    write_exr(out / "frame_002.exr", np.ones((40, 64, 3), np.float32),
              attributes={"ev": -2.0, "frame_index": 2})
    assert reconstruct(_args(clip_dir, out, tiny_weights)) == 2
    assert "is 64x40 but the input frames are 64x48" in capsys.readouterr().err
    assert reconstruct(_args(clip_dir, out, tiny_weights, "--overwrite")) == 0
    assert read_exr(out / "frame_002.exr")[0].shape == (48, 64, 3)


# ----------------------------------------------------------------------------- 4 leftovers
def test_stale_temps_of_killed_runs_are_removed(tmp_path, clip_dir, tiny_weights):
    out = tmp_path / "out"
    out.mkdir()
    dead, alive = _dead_pid(), os.getpid()
    stale = out / f".frame_0007.exr.tmp-{dead}-0a1b2c3d"
    live = out / f".frame_0008.exr.tmp-{alive}-0a1b2c3d"
    other = out / f".notes.tmp-{dead}-xyz"  # not our pattern
    for p in (stale, live, other):
        p.write_bytes(b"partial")
    assert reconstruct(_args(clip_dir, out, tiny_weights)) == 0
    assert not stale.exists() and live.exists() and other.exists()
    assert remove_stale_temps(tmp_path / "nowhere") == []


def test_killed_reconstruct_leaves_nothing_after_rerun(tmp_path, clip_dir, tiny_weights):
    out = tmp_path / "out"
    code = ("import os, signal, sys\n"
            "import hdrnet.io.exr as exr\n"
            "orig = exr.OpenEXR.File.write\n"
            "def write(self, path):\n"
            "    orig(self, path)\n"
            "    os.kill(os.getpid(), signal.SIGKILL)\n"
            "exr.OpenEXR.File.write = write\n"
            "from hdrnet.cli.reconstruct import main\n"
            f"sys.exit(main({_args(clip_dir, out, tiny_weights)!r}))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True)
    assert proc.returncode == -9
    assert [p.name for p in out.iterdir()][0].startswith(".frame_")  # the torn write's temp
    assert reconstruct(_args(clip_dir, out, tiny_weights)) == 0
    assert sorted(p.name for p in out.iterdir()) == [f"frame_{i:03d}.exr" for i in range(6)]


# ----------------------------------------------------------------------------- 5 one line
def _png_with_size(path: Path, width: int, height: int) -> None:
    """A PNG whose header states width x height over a few bytes of pixels."""
    path.write_bytes(raw_png(np.zeros((1, 21, 3), np.uint8), header_size=(width, height)))


def test_decompression_bomb_is_one_line_no_warning(tmp_path):
    _png_with_size(tmp_path / "bomb.png", 10000, 10000)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(InputError, match=r"bomb.png: frame is 10000x10000 \(100 Mpx\), beyond"):
            read_ldr(tmp_path / "bomb.png")
    assert not caught


def test_names_with_line_breaks_and_bad_bytes_are_escaped(tmp_path):
    err = InputError(tmp_path / "a\nb.png", "bad\rthing")
    assert "\n" not in str(err) and "a\\nb.png: bad\\rthing" in str(err)
    name = os.fsdecode(b"x\xff.png")
    assert str(InputError(name, "p")) == "x\\xff.png: p"


def test_refusal_carries_no_warning(tmp_path, clip_dir, capsys):
    bad = _malformed(tmp_path)[-1]
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        assert reconstruct(_args(clip_dir, tmp_path / "o", bad)) == 2
    _one_line(capsys.readouterr().err)


# ----------------------------------------------------------------------------- 6 valid input
def test_sidecar_comments_after_fields(tmp_path):
    side = tmp_path / "exposures.csv"
    side.write_text("frame,ev # stops\na.png,-2  # dark\nshot#1.png,1\n")
    assert read_sidecar(side, ["a.png", "shot#1.png"]) == [-2.0, 1.0]


def test_non_utf8_names(tmp_path, tiny_weights, one_thread):
    clip = tmp_path / "clip"
    make_clip(clip, frames=4)
    try:
        (clip / "frame_001.png").rename(clip / os.fsdecode(b"frame_001\xff.png"))
    except (OSError, UnicodeError):
        pytest.skip("the file system refuses non-UTF-8 names")
    out = tmp_path / "out"
    assert reconstruct(_args(clip, out, tiny_weights)) == 0
    written = out / os.fsdecode(b"frame_001\xff.exr")
    image, attrs = read_exr(written)
    assert image.shape == (48, 64, 3) and attrs["ev"] == 1.0
    assert reconstruct(_args(clip, out, tiny_weights)) == 0  # resume reads it back


# ----------------------------------------------------------------------------- 7 too lenient
@pytest.mark.parametrize("spec", ["-2,,1", "-2,1,", ",-2,1", "-2, ,1"])
def test_empty_cycle_fields_refused(spec):
    with pytest.raises(InputError, match="empty value"):
        parse_exposure_cycle(spec)


@pytest.mark.parametrize("spec", ["gamma:1e-300", "gamma:1e300", "gamma:inf", "sigmoid:inf,1",
                                  "sigmoid:1,1e-300", "sigmoid:0.9,nan"])
def test_degenerate_responses_refused(spec):
    with pytest.raises(ValueError, match="must be a number from"):
        get_response(spec)


def test_response_tables_must_span_the_codes(tmp_path):
    table = tmp_path / "flat.txt"
    table.write_text("0.5\n" * 16)
    with pytest.raises(ValueError, match="flat.txt: tabulated response rises only"):
        load_response_table(table)
    table.write_text("\n".join(str(v) for v in range(0, 256, 5)))
    with pytest.raises(ValueError, match=r"outside \[0, 1\] \(divide 8-bit codes by 255\)"):
        load_response_table(table)
    table.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ValueError, match="not a UTF-8 text file"):
        load_response_table(table)
    assert TabulatedResponse([0.0, 1.0], [0.0, 1.0]).inverse(torch.tensor([0.25])).item() == 0.25


def test_png_without_iend_is_refused(tmp_path):
    path = write_ldr(tmp_path / "f.png", np.full((40, 40, 3), 0.5, np.float32))
    path.write_bytes(path.read_bytes()[:-12])  # IEND cut: the pixels are all there
    with pytest.raises(InputError, match="f.png: PNG is corrupt or truncated: its end"):
        read_ldr(path)


# ----------------------------------------------------------------------------- 8 the API
def test_api_argument_errors_name_the_argument(rec, frames, one_thread):
    cases = [
        (dict(frames=np.random.rand(6, 40, 48, 4).astype(np.float32)), "^frames: .*4\\)"),
        (dict(frames=np.random.rand(6, 40, 48, 1).astype(np.float32)), "^frames: .*1\\)"),
        (dict(frames=[frames[0], frames[1][:36]] + list(frames[2:])),
         "^frames: frame 0 is 48x40 but frame 1 is 48x36"),
        (dict(frames=(f for f in frames), length=6), "^frames: a generator cannot be indexed"),
        (dict(frames=frames, only=[99]), "^only: 99 is not a frame index"),
        (dict(frames=frames, only=[-1]), "^only: -1"),
        (dict(frames=frames, length=5), "^length is 5 but frames holds 6"),
        (dict(frames=frames, exposures="-2,1"), "^exposures must be a sequence"),
        (dict(frames=frames, exposures=["a"] * 6), "^exposures: the exposure of frame 0 is 'a'"),
        (dict(frames=frames[0]), "^frames: an array of frames has 4 dimensions"),
        (dict(frames=frames.astype(bool)), "^frames: frame .* dtype bool"),
        (dict(frames=torch.from_numpy(frames).permute(0, 3, 1, 2).to(torch.complex64)),
         "^frames: frame .* dtype complex64"),
    ]
    for kwargs, message in cases:
        kwargs.setdefault("exposures", EVS6)
        with pytest.raises(ValueError, match=message):
            list(rec.stream(**kwargs))
    for kwargs, message in [(dict(scale=0), "^scale must be"), (dict(scale=(1, 3)), "^scale"),
                            (dict(threads=0), "^threads must be"),
                            (dict(model=123), "^model must be an HDRNet"),
                            (dict(device=5), "^device must be a string")]:
        with pytest.raises(ValueError, match=message):
            Reconstructor(**kwargs)


# ----------------------------------------------------------------------------- training
def test_checkpoint_write_failure_leaves_previous_intact(tmp_path, monkeypatch):
    from hdrnet.training_safety import AtomicCheckpointIO, CheckpointWriteError

    io = AtomicCheckpointIO()
    target = tmp_path / "last.ckpt"
    io.save_checkpoint({"step": 1}, target)

    def full_disk(obj, f, *a, **kw):
        Path(f).write_bytes(b"half a checkpoint")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(torch, "save", full_disk)
    with pytest.raises(CheckpointWriteError, match="last.ckpt: cannot write the checkpoint "
                                                   r"\(No space left on device\); the previous"):
        io.save_checkpoint({"step": 2}, target)
    assert torch.load(target, weights_only=True) == {"step": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["last.ckpt"]


def test_atomic_model_checkpoint_removes_stale_temps_and_keeps_state_key(tmp_path):
    from lightning.pytorch.callbacks import ModelCheckpoint

    from hdrnet.training_safety import AtomicCheckpointIO, AtomicModelCheckpoint

    stale = tmp_path / f".last.ckpt.tmp-{_dead_pid()}-00ff00ff"
    stale.write_bytes(b"torn")
    callback = AtomicModelCheckpoint(dirpath=tmp_path, save_last=True)
    assert callback.state_key == ModelCheckpoint(dirpath=tmp_path, save_last=True).state_key
    from lightning.fabric.plugins.io.torch_io import TorchCheckpointIO

    strategy = SimpleNamespace(checkpoint_io=TorchCheckpointIO())
    trainer = SimpleNamespace(strategy=strategy, is_global_zero=True, fast_dev_run=False,
                              default_root_dir=str(tmp_path), loggers=[], world_size=1)
    trainer.strategy.broadcast = lambda obj, src=0: obj
    callback.setup(trainer, None, "fit")
    assert isinstance(trainer.strategy.checkpoint_io, AtomicCheckpointIO)
    assert not stale.exists()


def test_last_checkpoint_holds_the_final_step_of_a_run_stopped_between_saves(tmp_path):
    import lightning as L

    from hdrnet.training_safety import AtomicModelCheckpoint

    class Tiny(L.LightningModule):
        def __init__(self):
            super().__init__()
            self.layer = torch.nn.Linear(2, 1)

        def training_step(self, batch, batch_idx):
            return self.layer(batch).square().mean()

        def configure_optimizers(self):
            return torch.optim.SGD(self.parameters(), lr=0.1)

    callback = AtomicModelCheckpoint(dirpath=tmp_path, filename="step{step}", save_last=True,
                                     auto_insert_metric_name=False, every_n_train_steps=2,
                                     save_top_k=-1)
    trainer = L.Trainer(max_steps=3, callbacks=[callback], logger=False, enable_progress_bar=False,
                        enable_model_summary=False, accelerator="cpu", default_root_dir=tmp_path)
    trainer.fit(Tiny(), torch.utils.data.DataLoader(torch.randn(8, 2), batch_size=2))
    assert sorted(p.name for p in tmp_path.glob("step*.ckpt")) == ["step2.ckpt"]
    last = torch.load(tmp_path / "last.ckpt", weights_only=True)
    assert last["global_step"] == 3  # not the periodic save's step 2


def test_nan_loss_stops_with_step_and_seed(monkeypatch):
    from hdrnet.training_safety import NonFiniteLossError, NonFiniteLossGuard

    monkeypatch.setenv("PL_GLOBAL_SEED", "7")
    guard = NonFiniteLossGuard()
    trainer = SimpleNamespace(global_step=123, current_epoch=2,
                              callback_metrics={"train/hdr": torch.tensor(float("nan")),
                                                "train/et": torch.tensor(0.5)})
    guard.on_train_batch_start(trainer, None, {"index": torch.tensor([4, 9])}, 17)
    guard.on_before_backward(trainer, None, torch.tensor(0.25))  # finite: nothing
    with pytest.raises(NonFiniteLossError, match=r"loss is nan at step 123 \(epoch 2, batch 17\)"
                                                 r", run seed 7, batch index: \[4, 9\]; "
                                                 "non-finite terms: hdr;"):
        guard.on_before_backward(trainer, None, torch.tensor(float("nan")))


def test_tiff_decoders_print_nothing(tmp_path, capfd):
    import cv2

    path = tmp_path / "lzw.tif"
    cv2.imwrite(str(path), (np.random.default_rng(0).random((64, 64, 3)) * 65535).astype(
        np.uint16))  # OpenCV writes LZW: decoded through OpenCV's libtiff
    data = bytearray(path.read_bytes())
    capfd.readouterr()
    damaged = tmp_path / "damaged.tif"
    damaged.write_bytes(bytes(data[:200]) + bytes(np.random.default_rng(1).integers(
        0, 256, 1800, dtype=np.uint8)) + bytes(data[2000:]))
    with pytest.raises(InputError, match="damaged.tif: cannot decode the compressed 16-bit"):
        read_ldr(damaged)
    cut = tmp_path / "cut.tif"
    cut.write_bytes(bytes(data[: len(data) // 2]))  # its directory is at the end: gone
    with pytest.raises(InputError, match="cut.tif: TIFF holds no image"):
        read_ldr(cut)
    out, err = capfd.readouterr()
    assert out == "" and err == "", (out, err)


def test_read_only_frames_raise_no_warning(rec, frames):
    frames.flags.writeable = False  # e.g. a memory-mapped clip
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = rec.reconstruct(frames, EVS6)
    assert out.shape == (6, 3, 40, 48) and torch.isfinite(out).all()
