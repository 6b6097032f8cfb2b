"""The ``hdrnet`` commands (hdrnet.cli): one jsonargparse parser per command with argparse's help
and error lines, values that start with '-', the dispatcher and its entry points; the product
writer (hdrnet.io.outputs.FrameWriter) that reconstruct uses; and that no writer leaves a temp
file behind when it fails."""

from __future__ import annotations

import importlib
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import OpenEXR
import pytest
import torch

import hdrnet.io.exr as exr_module
from hdrnet import __version__
from hdrnet.cli import SUBCOMMANDS
from hdrnet.cli import main as hdrnet_main
from hdrnet.cli.parsing import VALUES_RULE
from hdrnet.cli.reconstruct import build_parser as reconstruct_parser
from hdrnet.cli.reconstruct import main as reconstruct
from hdrnet.cli.synth import main as synth
from hdrnet.io import InputError, LDRSequence, read_exr
from hdrnet.io.errors import TEMP_PATTERN
from hdrnet.io.exr import REC709_CHROMATICITIES
from hdrnet.io.outputs import HDR_UNITS, FrameWriter, frame_attributes, source_file

ROOT = Path(__file__).resolve().parents[1]


def _temps(folder: Path) -> list[str]:
    """Temp files of atomic writes anywhere under ``folder``."""
    return sorted(p.name for p in folder.rglob("*") if TEMP_PATTERN.match(p.name))


def _error_line(err: str) -> str:
    """The last line of a usage error (after the usage text)."""
    return err.strip().splitlines()[-1]


# ----------------------------------------------------------------------------- parsing
@pytest.mark.parametrize("spelling", [["--exposures", "-2,1"], ["--exposures=-2,1"]])
def test_negative_exposures_both_spellings(spelling):
    args = reconstruct_parser().parse_args(["in", "-o", "out", *spelling])
    assert args.exposures == "-2,1"
    from hdrnet.cli.evaluate import build_parser as evaluate_parser
    from hdrnet.cli.synth import build_parser as synth_parser

    assert evaluate_parser().parse_args(["root", "--format", "exr", "--output", "o",
                                         *spelling]).exposures == "-2,1"
    assert synth_parser().parse_args(["--output", "o", *spelling]).exposures == "-2,1"


def test_negative_numbers_and_lists_are_values():
    args = reconstruct_parser().parse_args(
        ["in", "-o", "out", "--exposures", "-2.5,0,1e-1", "--exposure-offset", "-1"])
    assert (args.exposures, args.exposure_offset) == ("-2.5,0,1e-1", -1)
    args = reconstruct_parser().parse_args(["in", "-o", "out", "--exposures", "-2"])
    assert args.exposures == "-2"


def test_a_dash_word_after_an_option_is_still_an_option(capsys):
    with pytest.raises(SystemExit) as exit_:
        reconstruct_parser().parse_args(["in", "-o", "out", "--exposures", "--quiet"])
    assert exit_.value.code == 2
    assert _error_line(capsys.readouterr().err) == (
        "hdrnet reconstruct: error: argument --exposures: expected one argument")


@pytest.mark.parametrize("argv, line", [
    (["in"], "the following arguments are required: --output/-o"),
    (["in", "-o", "x", "--threads", "0"], "argument --threads: must be 1 or more, got 0"),
    (["in", "-o", "x", "--scale", "3"],
     "argument --scale: must be a power of two (1, 2, 4, 8, ...), got 3"),
    (["in", "-o", "x", "--nits", "lots"], "argument --nits: invalid float value: 'lots'"),
    (["in", "-o", "x", "--exposure-offset", "x"],
     "argument --exposure-offset: invalid int value: 'x'"),
    (["in", "-o", "x", "--precision", "fp8"],
     "argument --precision: invalid choice: 'fp8' (choose from 'fp32', 'fp16', 'bf16')"),
    (["in", "-o", "x", "--bogus"], "unrecognized arguments: --bogus"),
])
def test_reconstruct_usage_errors_are_argparse_lines(argv, line, capsys):
    with pytest.raises(SystemExit) as exit_:
        reconstruct(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: hdrnet reconstruct ")
    assert _error_line(err) == f"hdrnet reconstruct: error: {line}"


@pytest.mark.parametrize("argv, line", [
    (["--size", "10x10"], "argument --size: size 10x10: width and height must be >= 32"),
    (["--frames", "x"], "argument --frames: invalid int value: 'x'"),
    (["--bits", "12"], "argument --bits: invalid choice: 12 (choose from 8, 16)"),
    (["--motion", "warp"], "argument --motion: 'warp': use slow, normal, fast or pixels per "
                           "frame (>= 0)"),
])
def test_synth_usage_errors_are_one_line(tmp_path, argv, line, capsys):
    assert synth(["--output", str(tmp_path / "x"), *argv]) == 2
    assert capsys.readouterr().err == f"hdrnet synth: error: {line} (see --help)\n"
    assert not (tmp_path / "x").exists()


def test_synth_names_a_missing_option_as_typed(capsys):
    assert synth(["--frames", "3"]) == 2
    assert capsys.readouterr().err == ("hdrnet synth: error: the following arguments are "
                                       "required: --output (see --help)\n")


def test_help_is_as_written_with_the_values_rule(capsys):
    with pytest.raises(SystemExit) as exit_:
        reconstruct(["--help"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    flat = " ".join(text.split())
    assert " ".join(VALUES_RULE.split()) in flat
    assert "--quiet no progress bar" in flat  # the help line, nothing appended
    assert "(type:" not in text and "default: null" not in text and "(required)" not in text
    assert text.startswith("usage: hdrnet reconstruct ")


def test_plot_keys_option(tmp_path, capsys):
    from hdrnet.cli.plot import main as plot

    csv = tmp_path / "metrics.csv"
    csv.write_text("epoch,step,train/loss\n0,1,0.5\n0,2,0.4\n")
    out = tmp_path / "c.png"
    assert plot([str(csv), "--keys", "train/loss", "--output", str(out)]) == 0
    assert capsys.readouterr().out == f"wrote {out}\n"
    import cv2

    assert cv2.imread(str(out)).shape == (280, 840, 3)  # one panel, padded to a row of two


# ----------------------------------------------------------------------------- dispatch
def test_every_command_has_its_module_and_the_old_ones_are_gone():
    assert set(SUBCOMMANDS) == {"synth", "reconstruct", "export", "evaluate", "plot", "demo"}
    for name, module in SUBCOMMANDS.items():
        assert module == f"hdrnet.cli.{name}" and callable(importlib.import_module(module).main)
    for old in ("hdrnet.reconstruct_cli", "hdrnet.export_cli", "hdrnet.evaluate_cli",
                "hdrnet.plot_cli", "hdrnet.data.synth_cli"):
        assert importlib.util.find_spec(old) is None, old


def test_console_script_points_at_main():
    tomllib = pytest.importorskip("tomllib")
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts == {"hdrnet": "hdrnet.cli:main"}
    module, func = scripts["hdrnet"].split(":")
    assert getattr(importlib.import_module(module), func) is hdrnet_main


def test_dispatcher_returns_the_command_status(tmp_path, capsys):
    assert hdrnet_main(["plot", str(tmp_path / "missing.csv")]) == 2
    assert capsys.readouterr().err.startswith(f"hdrnet plot: error: {tmp_path / 'missing.csv'}: ")


@pytest.mark.parametrize("module, prog", [("hdrnet.demo", "python -m hdrnet.demo"),
                                          ("hdrnet.cli", "hdrnet demo")])
def test_module_spellings_run(module, prog):
    argv = [sys.executable, "-m", module] + (["demo"] if module == "hdrnet.cli" else [])
    proc = subprocess.run([*argv, "--help"], capture_output=True, text=True, cwd=ROOT,
                          env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(f"usage: {prog} [--output OUTPUT]")


# ----------------------------------------------------------------------------- product writer
def test_frame_writer_names_attributes_and_resume(tmp_path, clip_dir):
    seq = LDRSequence(clip_dir, exposures="-2,1")
    writer = FrameWriter.for_sequence(tmp_path / "out", seq)
    assert writer.targets == [tmp_path / "out" / f"frame_{i:03d}.exr" for i in range(6)]
    hdr = torch.rand(3, 48, 64, dtype=torch.float64) * 4
    path = writer.write(3, hdr, seq.exposures[3], seq.paths[3])
    image, attrs = read_exr(path)
    assert attrs == {"ev": 1.0, "frame_index": 3, "source_file": "frame_003.png",
                     "hdr_units": "linear EV-0", "hdrnet_version": __version__,
                     "chromaticities": pytest.approx(REC709_CHROMATICITIES)}
    np.testing.assert_allclose(image, hdr.permute(1, 2, 0).numpy(), rtol=1e-3)
    with OpenEXR.File(str(path)) as f:
        assert f.header()["compression"] == OpenEXR.PIZ_COMPRESSION
        assert f.channels()["RGB"].pixels.dtype == np.float16

    plan = writer.plan(seq.size, seq.exposures, seq.paths)
    assert plan.todo == [0, 1, 2, 4, 5] and plan.redo == 0
    assert writer.plan(seq.size, seq.exposures, seq.paths, overwrite=True).todo == list(range(6))
    shifted = [seq.exposures[(i + 1) % 2] for i in range(6)]  # another exposure pattern
    with pytest.raises(InputError, match=r"frame_003.exr: holds frame_index 3 at EV 1.0, but "
                                         r"frame 3 is EV -2"):
        writer.plan(seq.size, shifted, seq.paths)


def test_frame_writer_float32_zip_and_refusals(tmp_path):
    writer = FrameWriter(tmp_path, ["a"], tmp_path / "clip.mp4", half=False, compression="zip")
    path = writer.write(0, torch.full((3, 4, 5), 70000.0), -2, tmp_path / "clip.mp4")
    image, attrs = read_exr(path)
    assert image.max() == 70000.0 and attrs["source_file"] == "clip.mp4"
    with pytest.raises(ValueError, match="unknown EXR compression 'lzw'"):
        FrameWriter(tmp_path, ["a"], tmp_path, compression="lzw")
    with pytest.raises(InputError, match=r"a.exr: image holds 1 NaN"):
        hdr = torch.zeros(3, 4, 5)
        hdr[0, 0, 0] = float("nan")
        writer.write(0, hdr, 0.0, tmp_path / "clip.mp4")
    assert read_exr(path)[0].max() == 70000.0 and _temps(tmp_path) == []


def test_source_file_and_attributes(tmp_path):
    (tmp_path / "in").mkdir()
    assert source_file(tmp_path / "in" / "f.png", tmp_path / "in") == "f.png"
    assert source_file(tmp_path / "elsewhere" / "f.png", tmp_path / "in") == "f.png"
    assert source_file(tmp_path / "v.mov", tmp_path / "v.mov") == "v.mov"
    assert frame_attributes(2, -2, hdr_units="dataset units", scene="s") == {
        "ev": -2.0, "frame_index": 2, "hdr_units": "dataset units", "scene": "s"}
    assert HDR_UNITS == "linear EV-0"


def test_reconstruct_writes_what_the_frame_writer_writes(tmp_path, clip_dir, tiny_weights):
    out = tmp_path / "out"
    assert reconstruct([str(clip_dir), "--exposures", "-2,1", "--output", str(out), "--model",
                        str(tiny_weights), "--quiet"]) == 0
    seq = LDRSequence(clip_dir, exposures="-2,1")
    writer = FrameWriter.for_sequence(tmp_path / "again", seq)
    for i in (0, 5):
        image, attrs = read_exr(out / f"frame_{i:03d}.exr")
        again = writer.write(i, torch.from_numpy(image).permute(2, 0, 1), seq.exposures[i],
                             seq.paths[i])
        image2, attrs2 = read_exr(again)
        assert attrs2 == attrs and attrs["source_file"] == f"frame_{i:03d}.png"
        np.testing.assert_array_equal(image2, image)


# ----------------------------------------------------------------------------- no temp left
class _TornExr:
    """OpenEXR.File whose write puts half a file on disk, then fails like a full disk (or is
    interrupted)."""

    error: type[BaseException] = RuntimeError

    def __init__(self, *args: object) -> None:
        pass

    def write(self, name: bytes) -> None:
        Path(os.fsdecode(name)).write_bytes(b"v/1\x01partial")
        raise self.error("No space left on device")


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
def test_frame_writer_failure_leaves_no_temp(tmp_path, monkeypatch, error):
    writer = FrameWriter(tmp_path / "out", ["f"], tmp_path)
    monkeypatch.setattr(_TornExr, "error", error)
    monkeypatch.setattr(exr_module.OpenEXR, "File", _TornExr)
    with pytest.raises(InputError if error is RuntimeError else KeyboardInterrupt):
        writer.write(0, torch.ones(3, 4, 4), 0.0, tmp_path / "f.png")
    assert list((tmp_path / "out").iterdir()) == []


def test_reconstruct_failing_write_leaves_no_temp(tmp_path, clip_dir, tiny_weights, monkeypatch,
                                                  capsys):
    monkeypatch.setattr(exr_module.OpenEXR, "File", _TornExr)
    out = tmp_path / "out"
    assert reconstruct([str(clip_dir), "--exposures=-2,1", "--output", str(out), "--model",
                        str(tiny_weights), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err == (f"hdrnet reconstruct: error: {out / 'frame_000.exr'}: cannot write the EXR "
                   "(No space left on device)\n")
    assert list(out.iterdir()) == []


def _partial_save(obj: object, f: object, *args: object, **kwargs: object) -> None:
    Path(f).write_bytes(b"PK\x03\x04partial")
    raise OSError(28, "No space left on device")


def _writers(tmp_path: Path) -> dict:
    """Every atomic writer, each writing ``tmp_path/out/<name>``."""
    from hdrnet.cli import synth as synth_module
    from hdrnet.cli.reconstruct import write_preview_video
    from hdrnet.evaluation.results import write_summary
    from hdrnet.inference import save_weights
    from hdrnet.io import write_exr, write_ldr, write_sidecar
    from hdrnet.io.radiance import write_hdr
    from hdrnet.io.video_out import write_hdr10_video, write_sdr_video
    from hdrnet.training_safety import AtomicCheckpointIO

    out = tmp_path / "out"
    img = np.full((16, 16, 3), 0.5, np.float32)
    return {
        "a.exr": lambda: write_exr(out / "a.exr", img),
        "a.png": lambda: write_ldr(out / "a.png", img),
        "a.tif": lambda: write_ldr(out / "a.tif", img, bits=16),
        "a.hdr": lambda: write_hdr(out / "a.hdr", img),
        "exposures.csv": lambda: write_sidecar(out / "exposures.csv", ["a", "b"], [-2, 1]),
        "summary.md": lambda: write_summary(out / "summary.md", "# x\n"),
        "w.pt": lambda: save_weights(_tiny(), out / "w.pt"),
        "last.ckpt": lambda: AtomicCheckpointIO().save_checkpoint({"a": 1}, out / "last.ckpt"),
        "hdr10.mp4": lambda: write_hdr10_video([img, img], out / "hdr10.mp4", (16, 16), 10.0,
                                               100, 50, lossless=True, preset="ultrafast"),
        "sdr.mp4": lambda: write_sdr_video([np.zeros((16, 16, 3), np.uint8)] * 2,
                                           out / "sdr.mp4", 10.0),
        "preview.mp4": lambda: write_preview_video([_png(tmp_path)] * 2, out / "preview.mp4"),
        "fwd.npy": lambda: synth_module._write_npy(out / "fwd.npy", torch.zeros(2, 4, 4)),
        "occ.png": lambda: synth_module._write_mask(out / "occ.png", torch.ones(1, 4, 4)),
    }


def _tiny() -> torch.nn.Module:
    from conftest import tiny_net

    return tiny_net()


def _png(tmp_path: Path) -> Path:
    from hdrnet.io import write_ldr

    path = tmp_path / "src.png"
    if not path.exists():
        write_ldr(path, np.zeros((16, 16, 3), np.float32))
    return path


WRITERS = ["a.exr", "a.png", "a.tif", "a.hdr", "exposures.csv", "summary.md", "w.pt",
           "last.ckpt", "hdr10.mp4", "sdr.mp4", "preview.mp4", "fwd.npy", "occ.png"]


@pytest.mark.parametrize("name", WRITERS)
def test_no_writer_leaves_a_temp_when_the_rename_fails(tmp_path, monkeypatch, name):
    write = _writers(tmp_path)[name]
    write()  # works, leaves only its file
    out = tmp_path / "out"
    assert [p.name for p in out.iterdir()] == [name]
    before = (out / name).read_bytes()

    def no_rename(src: object, dst: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", no_rename)
    with pytest.raises(Exception) as err:  # noqa: B017 - each writer names its own error
        write()
    assert "No space left on device" in str(err.value), err.value
    assert [p.name for p in out.iterdir()] == [name] and (out / name).read_bytes() == before


@pytest.mark.parametrize("name", ["w.pt", "last.ckpt"])
def test_torch_writers_leave_no_temp_on_a_torn_write(tmp_path, monkeypatch, name):
    write = _writers(tmp_path)[name]
    monkeypatch.setattr(torch, "save", _partial_save)
    with pytest.raises(Exception, match="No space left on device"):
        write()
    assert list((tmp_path / "out").iterdir()) == []


def test_video_writers_leave_no_temp_when_a_frame_fails(tmp_path):
    from hdrnet.cli.reconstruct import write_preview_video
    from hdrnet.io.video_out import write_hdr10_video

    out = tmp_path / "out"
    out.mkdir()

    def frames():
        yield np.full((16, 16, 3), 0.5, np.float32)
        raise RuntimeError("decoder died")

    with pytest.raises(RuntimeError, match="decoder died"):
        write_hdr10_video(frames(), out / "v.mp4", (16, 16), 10.0, 100, 50, preset="ultrafast")
    with pytest.raises(InputError, match="preview.mp4: cannot write the file"):
        write_preview_video([_png(tmp_path), tmp_path / "gone.png"], out / "preview.mp4")
    assert list(out.iterdir()) == []


def test_export_without_switches_a_weightless_part_off_and_keeps_the_weights(tmp_path, capsys):
    """``hdrnet export W.pt OUT.pt --without unseen_fill``: the same weights and metadata, that
    part off in the configuration; an unknown part is refused and nothing is written."""
    from conftest import TINY

    from hdrnet.cli.export import main as export
    from hdrnet.inference import load_model, save_weights
    from hdrnet.models import HDRNet

    src = save_weights(HDRNet(**TINY), tmp_path / "w.pt", {"source": "run/last.ckpt",
                                                           "global_step": 7, "epoch": 0})
    out = tmp_path / "off.pt"
    assert export([str(src), str(out), "--without", "unseen_fill", "--note", "n"]) == 0
    net, before = load_model(out), load_model(src)
    assert not net.unseen_fill and before.unseen_fill
    assert {**net.config, "unseen_fill": True} == before.config
    assert all(torch.equal(v, before.state_dict()[k]) for k, v in net.state_dict().items())
    meta = torch.load(out, weights_only=True)["meta"]
    assert (meta["source"], meta["global_step"], meta["note"]) == ("run/last.ckpt", 7, "n")
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        export([str(src), str(tmp_path / "x.pt"), "--without", "refinement"])
    assert exc.value.code == 2 and "refinement is not one of" in capsys.readouterr().err
    assert not (tmp_path / "x.pt").exists()


def test_export_with_switches_a_weightless_part_on(tmp_path, capsys):
    """``--with local_search``: weights trained without the search, written with it on; a part
    named by both options is refused and nothing is written."""
    from conftest import TINY

    from hdrnet.cli.export import main as export
    from hdrnet.inference import load_model, save_weights
    from hdrnet.models import HDRNet

    src = save_weights(HDRNet(**{**TINY, "local_search": False, "unseen_fill": False}),
                       tmp_path / "w.pt", {})
    out = tmp_path / "on.pt"
    assert export([str(src), str(out), "--with", "local_search", "--without",
                   "occlusion_fixing"]) == 0
    net, before = load_model(out), load_model(src)
    assert net.local_search and not net.occlusion_fixing and not net.unseen_fill
    assert {**net.config, "local_search": False, "occlusion_fixing": True} == before.config
    assert all(torch.equal(v, before.state_dict()[k]) for k, v in net.state_dict().items())
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        export([str(src), str(tmp_path / "x.pt"), "--with", "local_search", "--without",
                "local_search"])
    assert exc.value.code == 2 and "named by both" in capsys.readouterr().err
    assert not (tmp_path / "x.pt").exists()
