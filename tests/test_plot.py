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
