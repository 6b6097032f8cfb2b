"""``hdrnet predict`` through Lightning with the prediction writer, and the quick modes of both
benchmark scripts (they must keep running in CI)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import TINY, make_clip

ROOT = Path(__file__).resolve().parents[1]


def _run(args, cwd, timeout=400):
    env = dict(os.environ, PYTHONWARNINGS="ignore::DeprecationWarning")
    return subprocess.run(args, cwd=cwd, capture_output=True, text=True, env=env, timeout=timeout)


def test_hdrnet_predict_writes_every_frame(tmp_path, tiny_weights):
    from hdrnet.io import read_exr

    clip = tmp_path / "clip"
    make_clip(clip, frames=5)
    out = tmp_path / "out"
    exe = os.path.join(os.path.dirname(sys.executable), "hdrnet")
    net_args = []
    for key, value in TINY.items():
        v = json.dumps(list(value)) if isinstance(value, tuple) else str(value)
        net_args += [f"--model.net.init_args.{key}", v]
    res = _run([exe, "predict", "-c", str(ROOT / "configs" / "predict.yaml"),
                "--model.weights", str(tiny_weights), *net_args,
                "--data.input", str(clip), "--data.output", str(out),
                "--data.exposures", "[-2.0, 1.0]", "--trainer.accelerator", "cpu"], tmp_path)
    assert res.returncode == 0, res.stderr[-3000:]
    exrs = sorted(out.glob("*.exr"))
    assert [p.stem for p in exrs] == [f"frame_{i:03d}" for i in range(5)]
    img, attrs = read_exr(exrs[2])
    assert img.shape == (48, 64, 3) and np.isfinite(img).all()
    assert int(attrs["frame_index"]) == 2


@pytest.mark.slow
def test_speed_benchmark_quick(tmp_path):
    res = _run([sys.executable, str(ROOT / "benchmarks" / "speed.py"), "--quick", "--output",
                str(tmp_path / "speed.md"), "--baseline", "hdrflow"], tmp_path)
    assert res.returncode == 0, res.stderr[-3000:]
    table = (tmp_path / "speed.md").read_text()
    assert "| quick (128x96) | 2 |" in table and "| quick (128x96) | 3 |" in table
    assert "hdrnet (mean over cycles) / hdrflow |" in table
    rows = json.loads((tmp_path / "speed.json").read_text())
    assert all(r["median_s"] > 0 and r["mean_cycle_s"] > 0 and r["gflop_per_frame"] > 0
               and r["baseline_median_s"] > 0 for r in rows)
    assert [round(r["baseline_params_m"], 2) for r in rows] == [3.27, 5.33]


@pytest.mark.slow
def test_quality_benchmark_quick(tmp_path):
    res = _run([sys.executable, str(ROOT / "benchmarks" / "quality.py"), "--quick",
                "--motions", "fast", "--output", str(tmp_path / "q.md")], tmp_path)
    assert res.returncode == 0, res.stderr[-3000:]
    table = (tmp_path / "q.md").read_text()
    for label in ("hdrnet (shipped model)", "OpenCV DIS", "oracle", "no alignment"):
        assert label in table
    assert (tmp_path / "q.png").stat().st_size > 0


@pytest.mark.slow
def test_train_speed_benchmark_quick(tmp_path):
    res = _run([sys.executable, str(ROOT / "benchmarks" / "train_speed.py"), "--quick",
                "--threads", "1", "--variants", "configured,cached"], ROOT)
    assert res.returncode == 0, res.stderr[-3000:]
    rows = [line for line in res.stdout.splitlines() if line.startswith("| configured")
            or line.startswith("| cached")]
    assert len(rows) == 2
    assert all(float(r.split("|")[2]) > 0 for r in rows)  # windows per second


@pytest.mark.slow
def test_search_from_truth_runs_and_its_true_flows_reach_the_network():
    """The diagnostic's hook hands the true flows to the graph: unsearched they are the
    renderer's own (their end-point error is near zero, the CNN's is not)."""
    res = _run([sys.executable, "benchmarks/search_from_truth.py", "--size", "64",
                "--samples", "1", "--motion", "slow"], ROOT)
    assert res.returncode == 0, res.stderr[-3000:]
    rows = {line.split()[0]: float(line.split()[3]) for line in res.stdout.splitlines()
            if "end-point error" in line}
    assert set(rows) == {"cnn", "true_start", "true_flow"}
    assert rows["true_flow"] < 0.3 < rows["cnn"]


@pytest.mark.slow
def test_clipped_flows_puts_the_true_flows_where_the_reference_clips_and_nowhere_else():
    """The diagnostic's true-in-region way has no flow error where the reference clips, the
    graph's own flows have some, and the true flows with the graph's fills run on them move."""
    res = _run([sys.executable, "benchmarks/clipped_flows.py", "--size", "96x64", "--samples",
                "1", "--clip-code", "0.5"], ROOT)
    assert res.returncode == 0, res.stderr[-3000:]
    rows = [line.split("|")[1:-1] for line in res.stdout.splitlines() if line.startswith("| ")
            and line.split("|")[1].strip() in {"hdrnet", "true_in_region", "true_flow",
                                                "true_with_fills"}]
    epe = {(r[0].strip(), int(r[1])): float(r[6]) for r in rows}
    assert len(epe) == 8  # four ways x two reference exposures
    for ref in (0, 1):
        assert epe[("true_in_region", ref)] == 0.0 == epe[("true_flow", ref)]
        assert epe[("hdrnet", ref)] > 0.0
    assert max(epe[("true_with_fills", ref)] for ref in (0, 1)) > 0.0


def test_the_quality_benchmarks_pans_turn_by_fractions_of_a_pixel_either_way():
    """At 384x256 the motion presets are whole pixels (6 and 40 per frame): the benchmark's
    pans draw their rates around them, so the neighbours are never pixel-shifted copies."""
    import importlib.util

    from hdrnet.data.datasets import PanningHDRVideoDataset
    from hdrnet.data.synthetic import SceneConfig

    spec = importlib.util.spec_from_file_location("quality", ROOT / "benchmarks" / "quality.py")
    quality = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(quality)
    lo, hi = quality.pan_rates((256, 384), "slow")
    assert lo < 6.0 < hi and hi - lo == pytest.approx(1.2)
    ds = PanningHDRVideoDataset(4, (256, 384), (-2.0, 1.0), quality.BENCH_SEED, pan_range=(lo, hi),
                                scene=SceneConfig(photo_probability=0.0))
    # frame c-1's flow onto the reference beside the centre: the pan's rate (either sign)
    rates = [float(ds[i]["flow_to_ref"][0, 0, 128, 191]) for i in range(len(ds))]
    assert all(lo - 0.05 < abs(r) < hi + 0.05 for r in rates)
    assert any(r > 0 for r in rates) and any(r < 0 for r in rates)
    assert all(abs(abs(r) - round(abs(r))) > 0.02 for r in rates)


@pytest.mark.slow
def test_write_costs_benchmark_runs_and_level_1_compresses_less(tmp_path):
    """benchmarks/write_costs.py times the writes and a streamed clip; its PNG at zlib level 1
    (what the project writes) is larger than at level 9, so the level reaches the encoder."""
    res = _run([sys.executable, str(ROOT / "benchmarks" / "write_costs.py"), "--size", "96x64",
                "--repeats", "1", "--png-levels", "1,9", "--stream", "3", "--writes", "thread"],
               tmp_path)
    assert res.returncode == 0, res.stderr[-3000:]
    sizes = {}
    for line in res.stdout.splitlines():
        if "zlib level" in line:
            level = int(line.split("zlib level")[1].split()[0])
            sizes[level] = int(line.split("(")[1].split(" bytes")[0].replace(",", ""))
    assert sizes[1] > sizes[9] > 0
    assert "EXR, half, piz" in res.stdout and "writes thread" in res.stdout


@pytest.mark.slow
def test_warp_sharpness_benchmark_finds_the_cubic_warp_sharper(tmp_path):
    """With the true flow and no noise, a bicubic warp of either darker neighbour keeps more of
    the highlights' detail than a bilinear one, and the true exposure bounds both."""
    res = _run([sys.executable, str(ROOT / "benchmarks" / "warp_sharpness.py"), "--samples", "2",
                "--noise-scale", "0"], tmp_path)
    assert res.returncode == 0, res.stderr[-3000:]
    score = {line.rsplit(None, 1)[0].strip(): float(line.rsplit(None, 1)[1])
             for line in res.stdout.splitlines()[1:]}
    for frame in ("previous", "next"):
        assert score[f"{frame} frame, bicubic"] > score[f"{frame} frame, bilinear"] + 0.5
        assert score["the true missing exposure"] > score[f"{frame} frame, bicubic"]
