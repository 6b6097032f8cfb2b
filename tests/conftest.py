"""Shared fixtures: a tiny network, its weights file, and a small alternating-exposure clip."""

from pathlib import Path

import numpy as np
import pytest
import torch

from hdrnet.models import HDRNet
from hdrnet.photometry import expose

TINY = dict(feature_channels=(8, 12, 16), fusion_channels=(16, 24), max_displacement=2,
            head_channels=(8, 12, 16), flow_scale=1)


def tiny_net(num_exposures: int = 2, seed: int = 0) -> HDRNet:
    """A tiny network with random (non-zero) head weights, so every path matters."""
    torch.manual_seed(seed)
    net = HDRNet(num_exposures=num_exposures, **TINY)
    for p in net.parameters():
        torch.nn.init.normal_(p, std=0.05)
    return net.eval()


def make_clip(folder: Path, frames: int = 6, size=(48, 64), cycle=(-2.0, 1.0), seed=0,
              sidecar: bool = False) -> list[float]:
    """Write a moving smooth HDR pattern exposed on an EV cycle as 8-bit PNGs."""
    from hdrnet.io import write_ldr, write_sidecar

    folder.mkdir(parents=True, exist_ok=True)
    g = torch.Generator().manual_seed(seed)
    h, w = size
    base = torch.nn.functional.interpolate(torch.rand(1, 3, h // 8 + 2, w // 8 + 4, generator=g),
                                           size=(h + 16, w + 32), mode="bicubic")
    hdr = base.clamp_min(0.01) ** 3 * 8.0
    evs, names = [], []
    for i in range(frames):
        ev = cycle[i % len(cycle)]
        frame = hdr[..., 8:8 + h, 2 * i:2 * i + w]
        ldr = expose(frame, ev, "srgb", bits=8)[0].permute(1, 2, 0).numpy()
        write_ldr(folder / f"frame_{i:03d}.png", np.ascontiguousarray(ldr), bits=8)
        evs.append(ev)
        names.append(f"frame_{i:03d}")
    if sidecar:
        write_sidecar(folder / "exposures.csv", names, evs)
    return evs


@pytest.fixture(scope="module")
def one_thread():
    """Run on one intra-op thread: these tensors are small, and on a shared machine extra
    threads spin and wait on each other (a 2-core box ran these tests 5x slower with two)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture
def tiny_weights(tmp_path) -> Path:
    from hdrnet.inference import save_weights

    return save_weights(tiny_net(), tmp_path / "tiny.pt")


@pytest.fixture
def clip_dir(tmp_path) -> Path:
    make_clip(tmp_path / "clip")
    return tmp_path / "clip"
