"""The training tool chain end to end: ``hdrnet fit`` on the tiny config writes metrics.csv with
every loss term, ``hdrnet test`` runs from its checkpoint, checkpoints load with
weights_only=True, a 2-process DDP fit works, and configs that cannot work fail clearly."""

import csv
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "configs" / "tiny.yaml"
TERMS = ["hdr", "missing", "ec_grad", "ec_motion", "et", "flow", "loss"]


def _hdrnet(*args: str, cwd: Path, timeout: int = 300) -> subprocess.CompletedProcess:
    exe = os.path.join(os.path.dirname(sys.executable), "hdrnet")
    env = dict(os.environ, PYTHONWARNINGS="ignore::DeprecationWarning")
    return subprocess.run([exe, *args], cwd=cwd, capture_output=True, text=True, env=env,
                          timeout=timeout)


def _metrics(run_root: Path) -> tuple[list[str], list[dict]]:
    files = sorted(run_root.rglob("metrics.csv"))
    assert files, f"no metrics.csv under {run_root}"
    with open(files[-1]) as f:
        rows = list(csv.DictReader(f))
    return list(rows[0].keys()), rows


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    work = tmp_path_factory.mktemp("fit")
    res = _hdrnet("fit", "-c", str(TINY), cwd=work)
    assert res.returncode == 0, res.stderr[-3000:]
    return work, res


def test_fit_writes_metrics_with_every_term(fitted):
    work, res = fitted
    cols, rows = _metrics(work / "runs")
    for term in TERMS:
        assert f"train/{term}" in cols, term
        assert f"val/{term}" in cols, term
    for metric in ("psnr_t", "psnr_l", "ssim_t", "epe"):
        assert f"val/{metric}" in cols
    vals = [float(r["train/loss"]) for r in rows if r.get("train/loss")]
    assert vals and all(math.isfinite(v) for v in vals)  # finite, logged every step
    assert "tensorboard" not in (res.stderr + res.stdout).lower()


def test_checkpoint_loads_weights_only_and_exports(fitted, tmp_path):
    work, _ = fitted
    ckpt = work / "checkpoints" / "tiny" / "last.ckpt"
    assert ckpt.exists()
    state = torch.load(ckpt, map_location="cpu", weights_only=True)
    assert state["hdrnet"]["net_config"]["num_exposures"] == 2
    out = tmp_path / "w.pt"
    res = _hdrnet("export", str(ckpt), str(out), cwd=work)
    assert res.returncode == 0, res.stderr
    from hdrnet.inference import load_model

    assert load_model(out).num_exposures == 2


@pytest.mark.slow
def test_test_from_checkpoint(fitted):
    work, _ = fitted
    ckpt = work / "checkpoints" / "tiny" / "last.ckpt"
    res = _hdrnet("test", "-c", str(TINY), "--ckpt_path", str(ckpt), cwd=work)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "test/psnr_t" in res.stdout


def test_checkpoint_for_other_exposure_count_is_refused(fitted):
    work, _ = fitted
    ckpt = work / "checkpoints" / "tiny" / "last.ckpt"
    res = _hdrnet("test", "-c", str(TINY), "--data.exposures", "[-2.0, 0.0, 2.0]",
                  "--ckpt_path", str(ckpt), cwd=work)
    assert res.returncode != 0
    assert res.stderr.strip() == (f"hdrnet test: error: {ckpt}: checkpoint is for 2 exposures "
                                  "but the network is built for 3")


def test_bad_exposure_pattern_is_a_clear_error(tmp_path):
    res = _hdrnet("fit", "-c", str(TINY), "--data.exposures", "[1.0]", cwd=tmp_path)
    assert res.returncode != 0
    assert "hdrnet fit: error: num_exposures must be 2 or 3, got 1" in res.stderr


@pytest.mark.slow
def test_ddp_two_processes(tmp_path):
    res = _hdrnet("fit", "-c", str(TINY), "--trainer.strategy", "ddp",
                  "--trainer.devices", "2", "--trainer.max_steps", "2", cwd=tmp_path,
                  timeout=400)
    assert res.returncode == 0, res.stderr[-3000:]
    assert (tmp_path / "checkpoints" / "tiny" / "last.ckpt").exists()
    _, rows = _metrics(tmp_path / "runs")
    assert any(r.get("train/loss") for r in rows)
