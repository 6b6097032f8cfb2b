"""hdrnet plot: curves from a CSVLogger metrics.csv, one-line refusals."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from hdrnet.cli.plot import main, read_metrics

CSV = """epoch,step,train/loss,val/psnr_t,val/psnr_l,val/epe
0,9,0.08,,,
0,19,0.07,,,
0,24,,30.5,31.0,3.2
0,29,0.065,,,
0,49,,31.5,31.9,2.9
"""


def test_reads_columns_and_draws(tmp_path: Path) -> None:
    path = tmp_path / "metrics.csv"
    path.write_text(CSV)
    data = read_metrics(path)
    np.testing.assert_array_equal(data["val/psnr_t"][0], [24, 49])
    np.testing.assert_array_equal(data["train/loss"][1], [0.08, 0.07, 0.065])
    assert main([str(path)]) == 0
    img = cv2.imread(str(tmp_path / "curves.png"))
    assert img is not None and img.shape[0] > 200 and img.shape[1] > 400
    # the curves are drawn in colour (the frame and text are black on white)
    colourful = (img.max(2).astype(int) - img.min(2).astype(int)) > 60
    assert int(colourful.sum()) > 100


def test_bad_csv_is_one_line(tmp_path: Path, capsys) -> None:  # noqa: ANN001
    path = tmp_path / "x.csv"
    path.write_text("a,b\n1,2\n")
    assert main([str(path), "--output", str(tmp_path / "o.png")]) == 2
    assert capsys.readouterr().err.strip() == (
        f"hdrnet plot: error: {path}: not a Lightning CSVLogger metrics.csv (no 'step' column)")
    assert not (tmp_path / "o.png").exists()
    assert main([str(tmp_path / "missing.csv")]) == 2


def test_overlaid_runs_are_named_in_a_legend(tmp_path: Path, capsys) -> None:  # noqa: ANN001
    from hdrnet.cli.plot import LEGEND_H, run_label

    paths = []
    for name in ("matched", "cnn_only"):
        (tmp_path / name / "version_0").mkdir(parents=True)
        paths.append(tmp_path / name / "version_0" / "metrics.csv")
        paths[-1].write_text(CSV)
    assert run_label(paths[0]) == "matched/version_0"
    assert run_label(tmp_path / "docs" / "run" / "metrics.csv") == "run"
    one, two = tmp_path / "one.png", tmp_path / "two.png"
    assert main([str(paths[0]), "--output", str(one)]) == 0
    assert main([*map(str, paths), "--output", str(two)]) == 0
    a, b = cv2.imread(str(one)), cv2.imread(str(two))
    assert b.shape[0] == a.shape[0] + LEGEND_H and b.shape[1] == a.shape[1]
    band = b[:LEGEND_H]
    # both runs' colours are in the band (BGR: the first blue-ish, the second orange-ish)
    assert bool(((band[..., 0] > 150) & (band[..., 2] < 80)).any())
    assert bool(((band[..., 2] > 180) & (band[..., 0] < 80)).any())
    assert main([*map(str, paths), "--labels", "a", "--output", str(tmp_path / "x.png")]) == 2
    assert capsys.readouterr().err.strip().endswith("1 labels for 2 CSV files")
