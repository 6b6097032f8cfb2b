"""The HDRFlow-architecture stand-in that benchmarks/speed.py --baseline hdrflow times: its size
matches the published network, and one frame's forward runs (random weights, so shapes only)."""

import importlib.util
from pathlib import Path

import pytest
import torch

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "hdrflow_arch.py"
_spec = importlib.util.spec_from_file_location("hdrflow_arch", _PATH)
hdrflow_arch = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(hdrflow_arch)


def test_two_exposure_parameter_count_is_hdrflows():
    n = sum(p.numel() for p in hdrflow_arch.build(2).parameters())
    assert abs(n - 3.3e6) / 3.3e6 < 0.10
    assert n == 3_269_865  # the count of the public model definition (models/model_2E.py)


@pytest.mark.parametrize("k", [2, 3])
@pytest.mark.parametrize("size", [(64, 96), (50, 70)])  # 50x70 is padded to 64x80 and cropped
def test_one_frame_forward(k, size):
    torch.manual_seed(0)
    net = hdrflow_arch.build(k)
    with torch.inference_mode():
        out = net(*hdrflow_arch.frame_inputs(k, *size))
    assert out.shape == (1, 3, *size) and torch.isfinite(out).all()
