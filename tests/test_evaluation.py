"""The evaluation protocol against hand-computed values on tiny tensors, and ``hdrnet
evaluate`` / ``hdrnet test -c configs/test_deephdrvideo.yaml`` end to end on fixtures."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from hdrnet.evaluation import (
    gt_divisor,
    psnr_l,
    psnr_t,
    pu21_encode,
    pu21_psnr,
    replace_well_exposed,
    ssim_t,
    temporal_error,
)
from hdrnet.evaluation.pu21 import PU21_PARAMS
from hdrnet.evaluation.results import format_summary, read_results, write_results
from hdrnet.models.inputs import Frames

pytestmark = pytest.mark.usefixtures("one_thread")

MU = 5000.0


def T(h: float) -> float:  # noqa: N802 - the protocol's name for the μ-law tone map
    return math.log(1 + MU * h) / math.log(1 + MU)


def const(value: float, size: int = 16) -> torch.Tensor:
    return torch.full((1, 3, size, size), float(value))


# ----------------------------------------------------------------------------- metrics
def test_divisor_is_gt_max_only_above_one():
    gt = const(0.5)
    gt[0, 1, 3, 4] = 4.0
    assert gt_divisor(gt).tolist() == [4.0]
    assert gt_divisor(const(0.5)).tolist() == [1.0]


def test_psnr_t_and_l_hand_computed():
    # GT max 0.5 <= 1: no division
    want_t = -10 * math.log10((T(0.25) - T(0.5)) ** 2)
    assert float(psnr_t(const(0.25), const(0.5))) == pytest.approx(want_t, abs=1e-4)
    assert want_t == pytest.approx(21.79, abs=0.01)
    assert float(psnr_l(const(0.25), const(0.5))) == pytest.approx(-10 * math.log10(0.0625),
                                                                   abs=1e-4)
    # GT max 4: both divided by 4, the prediction's 8 clipped to 1
    gt, pred = const(2.0), const(8.0)
    gt[..., 0, 0] = 4.0
    pred[..., 0, 0] = 4.0
    n = gt.numel()
    mse = (n - 3) / n * (T(1.0) - T(0.5)) ** 2
    assert float(psnr_t(pred, gt)) == pytest.approx(-10 * math.log10(mse), abs=1e-3)
    assert float(psnr_t(gt, gt)) == pytest.approx(100.0)  # the MSE floor's cap


def test_ssim_t_hand_computed_for_flat_images():
    # constant images: SSIM = (2xy + C1) / (x^2 + y^2 + C1), C1 = (0.01 * data range)^2
    x, y, c1 = T(0.25), T(0.5), 0.01**2
    want = (2 * x * y + c1) / (x * x + y * y + c1)
    assert float(ssim_t(const(0.25), const(0.5))) == pytest.approx(want, abs=1e-5)
    assert float(ssim_t(const(0.3), const(0.3))) == pytest.approx(1.0, abs=1e-6)


def test_pu21_hand_computed():
    p1, p2, p3, p4, p5, p6, p7 = PU21_PARAMS

    def v(y: float) -> float:
        return p7 * (((p1 + p2 * y**p4) / (1 + p3 * y**p4)) ** p5 - p6)

    ys = torch.tensor([0.001, 0.005, 1.0, 100.0, 2000.0, 20000.0], dtype=torch.float64)
    got = pu21_encode(ys).tolist()
    assert got[0] == got[1] == pytest.approx(v(0.005), abs=1e-9)  # clamped at L_min
    assert abs(got[1]) < 1e-3  # the encoding starts at 0
    assert got[3] == pytest.approx(256.38, abs=0.01)  # 100 cd/m^2: about an SDR display's 256
    assert got[5] == pytest.approx(v(10000.0), rel=1e-12)  # clamped at L_max
    # PU21-PSNR of flat images: GT 0.5 -> 2000 cd/m^2, prediction 0.25 -> 1000 cd/m^2
    want = 20 * math.log10(256.0 / abs(v(2000.0) - v(1000.0)))
    assert float(pu21_psnr(const(0.25), const(0.5))) == pytest.approx(want, abs=1e-4)


def test_temporal_error_hand_computed():
    g = torch.Generator().manual_seed(0)
    prev = torch.rand(3, 32, 40, generator=g)
    cur = torch.roll(prev, shifts=2, dims=2)  # content moved 2 px right
    flow = torch.zeros(1, 2, 32, 40)
    flow[:, 0] = -2.0  # each pixel of cur is 2 px left in prev
    err = float(temporal_error(cur, prev, flow, -flow, 1.0))
    assert err < 1e-5  # the rolled-in border columns are out of frame and left out
    assert float(temporal_error(cur, prev, 0 * flow, 0 * flow, 1.0)) > 0.05
    # a global gain with no motion: the mean μ-law difference, by hand
    a, b = const(0.5, 8)[0], const(0.25, 8)[0]
    zero = torch.zeros(1, 2, 8, 8)
    assert float(temporal_error(a, b, zero, zero, 1.0)) == pytest.approx(T(0.5) - T(0.25),
                                                                         abs=1e-6)


def test_replace_well_exposed_only_where_the_reference_is_well_exposed():
    ldr = torch.tensor([0.5, 0.99, 0.02, 0.5]).view(1, 1, 2, 2).expand(1, 3, 2, 2)
    lin = ldr**2.2
    pred = torch.full((1, 3, 2, 2), 7.0)
    out = replace_well_exposed(pred, ldr, lin, torch.tensor([1.0]), hdr_scale=0.5)
    want = 0.5**2.2 / 2.0 * 0.5  # lin / 2^EV, times dataset units per EV-0 unit
    assert out[0, :, 0, 0].tolist() == pytest.approx([want] * 3)
    assert out[0, :, 0, 1].tolist() == [7.0] * 3 and out[0, :, 1, 0].tolist() == [7.0] * 3


def test_summary_means_per_type(tmp_path):
    rows = [{"scene": "a", "frame": f"f{i}", "index": i, "ref_ev": e, "exposure": t,
             "num_exposures": 2, "window": "full", "psnr_t": p, "psnr_l": 1.0, "ssim_t": 0.5,
             "pu21_psnr": 2.0, "temporal_err": math.nan, "temporal_err_gt": math.nan}
            for i, (e, t, p) in enumerate([(-3, "low", 30.0), (0, "high", 20.0),
                                           (-3, "low", 32.0)])]
    write_results(tmp_path / "r.csv", rows, replaced=False)
    back = read_results(tmp_path / "r.csv")
    assert [r["psnr_t"] for r in back] == ["30.000000", "20.000000", "32.000000"]
    assert back[0]["temporal_err"] == ""
    text = format_summary(back, "x", replaced=False, unscored=0)
    assert "| 2 | low | 2 | 31.00 |" in text and "| 2 | high | 1 | 20.00 |" in text
    assert "| 2 | all | 3 | 27.33 |" in text


# ----------------------------------------------------------------------------- end to end
def _recompute_psnr_t(pred: np.ndarray, gt: np.ndarray) -> float:
    """An independent numpy implementation of the protocol's PSNR-T."""
    d = gt.max() if gt.max() > 1 else 1.0
    tp = np.log1p(MU * np.clip(pred / d, 0, 1)) / np.log1p(MU)
    tg = np.log1p(MU * np.clip(gt / d, 0, 1)) / np.log1p(MU)
    return float(-10 * np.log10(np.mean((tp.astype(np.float64) - tg) ** 2)))


@pytest.fixture(scope="module")
def dhv_root(tmp_path_factory) -> Path:
    from test_real_datasets import write_dhv_real

    return write_dhv_real(tmp_path_factory.mktemp("dhv") / "root")


@pytest.fixture(scope="module")
def weights(tmp_path_factory) -> Path:
    from conftest import tiny_net

    from hdrnet.inference import save_weights

    return save_weights(tiny_net(), tmp_path_factory.mktemp("w") / "tiny.pt")


@pytest.fixture(scope="module")
def evaluated(dhv_root, weights, tmp_path_factory):
    from hdrnet.cli import main

    out = tmp_path_factory.mktemp("eval") / "out"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["evaluate", str(dhv_root), "--format", "deephdrvideo", "--output", str(out),
                   "--model", str(weights), "--replace-well-exposed"])
    assert rc == 0
    return out, buf.getvalue()


def test_evaluate_writes_every_output(evaluated, dhv_root):
    out, printed = evaluated
    rows = list(csv.DictReader(open(out / "results.csv")))
    assert [(r["scene"], r["frame"]) for r in rows] == (
        [("static_a", f"img_{i:02d}") for i in range(6)] + [("dynamic_b", "img_02")])
    assert [r["window"] for r in rows[:6]] == ["clip end"] + ["full"] * 4 + ["clip end"]
    assert {r["exposure"] for r in rows} == {"low", "high"}
    assert rows[0]["temporal_err"] == "" and float(rows[1]["temporal_err"]) >= 0
    mean = sum(float(r["psnr_t"]) for r in rows) / len(rows)
    assert printed.strip().splitlines()[-1] == f"mean PSNR-T {mean:.2f} dB over 7 frames"
    assert (out / "grid.png").is_file()
    summary = (out / "summary.md").read_text()
    assert "5 with a full window, 2 at a clip's ends" in summary
    assert "not scored: 4" in summary  # dynamic_b's frames that point at the centre's HDR
    assert "psnr_t_replaced" in rows[0] and "## Prediction replaced" in (out /
                                                                        "summary.md").read_text()


def test_pred_files_are_in_dataset_units_and_rescore_within_005_db(evaluated, dhv_root):
    from hdrnet.io import read_exr, read_hdr

    out, _ = evaluated
    for r in csv.DictReader(open(out / "results.csv")):
        pred, _ = read_exr(out / "pred" / r["scene"] / f"{r['frame']}.exr")
        lines = (dhv_root / r["scene"] / "img_hdr_list.txt").read_text().split("\n")
        hdr_name = next(ln.split()[1] for ln in lines if ln.startswith(r["frame"]))
        gt = read_hdr(dhv_root / r["scene"] / hdr_name)
        assert abs(_recompute_psnr_t(pred, gt) - float(r["psnr_t"])) < 0.05


def test_oracle_prediction_scores_high_so_units_are_exact(dhv_root, weights, tmp_path):
    """A network whose HDR is the linearised reference (EV-0 units): where the reference is
    the darkest exposure of an unclipped scene the protocol must see it as (almost) exact,
    which it does only if EV-0 -> dataset units is right (a 2^3 error costs > 10 dB)."""
    import lightning as L

    from hdrnet.data.real import BenchmarkDataModule
    from hdrnet.evaluation.callback import EvaluationWriter
    from hdrnet.inference import load_model
    from hdrnet.module import HDRVideoModule

    net = load_model(weights)
    c = 1

    def oracle(_m, inputs, out):
        frames = inputs[0]
        return {**out, "hdr": frames.lin[:, c] * torch.exp2(-frames.ev[:, c]).view(-1, 1, 1, 1)}

    net.register_forward_hook(oracle)
    trainer = L.Trainer(accelerator="cpu", logger=False, enable_progress_bar=False,
                        enable_model_summary=False,
                        callbacks=[EvaluationWriter(str(tmp_path), temporal=False)])
    trainer.test(HDRVideoModule(net), datamodule=BenchmarkDataModule(str(dhv_root)),
                 verbose=False)
    rows = read_results(tmp_path / "results.csv")
    low = [float(r["psnr_t"]) for r in rows if r["exposure"] == "low"]
    assert len(low) == 4 and min(low) > 45.0


def test_resume_skips_scored_scenes(evaluated, dhv_root, weights):
    from hdrnet.cli import main

    out, _ = evaluated
    stamp = (out / "pred" / "static_a" / "img_00.exr").stat().st_mtime_ns
    before = (out / "results.csv").read_text()
    assert main(["evaluate", str(dhv_root), "--format", "deephdrvideo", "--output", str(out),
                 "--model", str(weights), "--replace-well-exposed"]) == 0
    assert (out / "pred" / "static_a" / "img_00.exr").stat().st_mtime_ns == stamp
    assert (out / "results.csv").read_text() == before


def test_hdrnet_test_config_runs_the_same_loop(evaluated, dhv_root, weights, tmp_path):
    from hdrnet.cli import main

    out, _ = evaluated
    rc = main(["test", "-c", "configs/test_deephdrvideo.yaml", "--data.root", str(dhv_root),
               "--model.weights", str(weights), "--model.net.init_args.feature_channels",
               "[8, 12, 16]", "--model.net.init_args.fusion_channels", "[16, 24]",
               "--model.net.init_args.max_displacement", "2",
               "--model.net.init_args.head_channels", "[8, 12, 16]",
               "--trainer.callbacks.init_args.output", str(tmp_path / "t"),
               "--trainer.callbacks.init_args.replace_well_exposed", "true",
               "--trainer.logger", "false", "--trainer.enable_progress_bar", "false",
               "--trainer.default_root_dir", str(tmp_path)])  # where config.yaml goes
    assert rc == 0
    assert (tmp_path / "t" / "results.csv").read_text() == (out / "results.csv").read_text()


def test_evaluate_errors_are_one_line(dhv_root, weights, tmp_path, capsys):
    from test_real_datasets import write_dhv_real

    from hdrnet.cli import main

    assert main(["evaluate", str(tmp_path / "nope"), "--format", "deephdrvideo",
                 "--output", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"hdrnet evaluate: error: {tmp_path / 'nope'}: no such folder "
                   "(a DeepHDRVideo root)"]
    three = write_dhv_real(tmp_path / "three", cycle=(-2.0, 0.0, 2.0))
    assert main(["evaluate", str(three), "--format", "deephdrvideo", "--output",
                 str(tmp_path / "o"), "--model", str(weights)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "a 2-exposure model, but scenes" in err[0] and "3 exposures" in err[0]


def test_network_depends_on_ev_differences_only():
    """Why feeding a dataset's EVs as they are is exact: shifting every EV by s scales the
    EV-0 output by 2^-s, so the conversion to the dataset's units does not depend on s."""
    from conftest import tiny_net

    net = tiny_net()
    g = torch.Generator().manual_seed(0)
    ldr = torch.rand(1, 3, 3, 48, 48, generator=g)
    ev = torch.tensor([[0.0, -3.0, 0.0]])
    with torch.no_grad():
        a = net(Frames(ldr, ldr**2.2, ev))["hdr"]
        b = net(Frames(ldr, ldr**2.2, ev + 3.0))["hdr"]
    torch.testing.assert_close(b, a * 2.0**-3, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("fmt", ["realhdrv", "exr"])
def test_evaluate_other_formats(fmt, weights, tmp_path, capsys):
    from test_real_datasets import write_exr_sequences, write_realhdrv

    from hdrnet.cli import main

    root = (write_realhdrv if fmt == "realhdrv" else write_exr_sequences)(tmp_path / "d")
    assert main(["evaluate", str(root), "--format", fmt, "--output", str(tmp_path / "o"),
                 "--model", str(weights)]) == 0
    rows = read_results(tmp_path / "o" / "results.csv")
    frames = ["frame_01", "frame_02", "frame_03", "frame_04"] if fmt == "realhdrv" else [
        f"f{i:03d}" for i in range(5)]
    assert [r["frame"] for r in rows] == frames
    assert capsys.readouterr().out.strip().splitlines()[-1].endswith(f"over {len(frames)} frames")
    assert (tmp_path / "o" / "pred" / rows[0]["scene"] / f"{frames[0]}.exr").is_file()


def test_one_model_on_a_mixed_root_needs_num_exposures(weights, tmp_path, capsys):
    from test_real_datasets import write_dhv_synthetic

    from hdrnet.cli import main

    root = write_dhv_synthetic(tmp_path / "syn")  # scenes_2expo.txt and scenes_3expo.txt
    args = ["evaluate", str(root), "--format", "deephdrvideo", "--output", str(tmp_path / "o"),
            "--model", str(weights)]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].endswith("have 3 exposures (add --num-exposures 2 to score "
                                             "only those that fit)")
    assert not (tmp_path / "o").exists()  # refused before anything ran
    assert main(args + ["--num-exposures", "2"]) == 0
    assert {r["scene"] for r in read_results(tmp_path / "o" / "results.csv")} == {"poker_2expo"}
