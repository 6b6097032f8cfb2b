"""Tiled reconstruction equals the untiled one; tiles cover the frame; the Reconstructor's
automatic tiling."""

import pytest
import torch
from conftest import tiny_net

from hdrnet.inference import AUTO_TILE_PIXELS, Reconstructor
from hdrnet.models.inputs import Ablation, Flows, Frames, Scales
from hdrnet.models.tiling import alignment, context_margin, reconstruct_tiled, tile_boxes
from hdrnet.photometry import get_response

#: tiled vs untiled, relative to max(|HDR|, 0.01): float rounding of different-size
#: convolutions only (the margins cover the receptive field and the motion); the shipped model
#: on a 1080p frame measured 3.9e-4, under two half-float EXR steps (2^-11 each)
TILE_TOLERANCE = 1e-3


def _window(h, w, seed=0, motion=6.0):
    """A smooth 2-exposure window with the tiny net's flows, scaled to ``motion`` px."""
    net = tiny_net(2)
    g = torch.Generator().manual_seed(seed)
    base = torch.rand(9, 1, h // 6, w // 6, generator=g)
    ldr = torch.nn.functional.interpolate(base, size=(h, w), mode="bicubic").clamp(0, 1)
    ldr = ldr.view(1, 3, 3, h, w)
    ev = torch.tensor([[1.0, -2.0, 1.0]])
    lin = get_response("srgb").inverse(ldr)
    with torch.inference_mode():
        # the frames are unrelated images: the local search would make the flows noise
        smooth = Ablation(local_search=False)
        f01, f10, _ = net.pair_flows(lin[:, 1], ev[:, 1], ldr[:, 1], lin[:, 0], ev[:, 0],
                                     ldr[:, 0], ablation=smooth)
        f21, f12, _ = net.pair_flows(lin[:, 1], ev[:, 1], ldr[:, 1], lin[:, 2], ev[:, 2],
                                     ldr[:, 2], ablation=smooth)
    z = torch.zeros_like(f01)
    gain = motion / max(float(f01.abs().max()), float(f21.abs().max()), 1e-6)
    fr = torch.stack([f01 * gain, z, f21 * gain], 1)
    ft = torch.stack([f10 * gain, z, f12 * gain], 1)
    return net, Frames(ldr, lin, ev), Flows(fr, ft)


def _rel(a, b):
    return float(((a - b).abs() / b.abs().clamp_min(0.01)).max())


@pytest.mark.parametrize("size,tile", [((120, 200), 48), ((97, 131), 40)])
def test_tiled_equals_untiled(size, tile, one_thread):
    net, frames, flows = _window(*size, motion=12.0)
    with torch.inference_mode():
        full = net(frames, flows)["hdr"]
        tiled = net(frames, flows, tile=tile)["hdr"]  # both end with the whole frame's noise filter
        unfiltered = net(frames, flows, ablation=Ablation(denoise=False))["hdr"]
        raw = Ablation(denoise=False)  # the tiles' merge, before the filter
        merged = reconstruct_tiled(net, frames, flows, tile, ablation=raw)
        bare = reconstruct_tiled(net, frames, flows, tile, margin=0, ablation=raw)
    assert tiled.shape == full.shape
    assert _rel(tiled, full) <= TILE_TOLERANCE and _rel(merged, unfiltered) <= TILE_TOLERANCE
    # the margins matter: without context the tile edges differ (seams)
    assert _rel(bare, unfiltered) > 10 * _rel(merged, unfiltered)


def test_motion_margin_is_needed(monkeypatch, one_thread):
    import math

    import hdrnet.models.tiling as tiling

    net, frames, flows = _window(96, 160, seed=1, motion=30.0)
    with torch.inference_mode():
        full = net(frames, flows, ablation=Ablation(denoise=False))["hdr"]  # as the tiles merge
        with_motion = reconstruct_tiled(net, frames, flows, 40, margin=8, ablation=Ablation(denoise=False))
        monkeypatch.setattr(tiling, "WARP_SUPPORT", -math.ceil(float(flows.ref_to.abs().max())))
        without = reconstruct_tiled(net, frames, flows, 40, margin=8, ablation=Ablation(denoise=False))
    # warps that read past a crop without the motion margin go wrong by far more
    assert _rel(without, full) > 10 * _rel(with_motion, full)


def test_tile_boxes_cover_the_frame_once():
    seen = torch.zeros(101, 157, dtype=torch.int32)
    boxes = list(tile_boxes(101, 157, 40))
    for y0, y1, x0, x1 in boxes:
        assert y1 - y0 <= 40 and x1 - x0 <= 40
        seen[y0:y1, x0:x1] += 1
    assert bool((seen == 1).all()) and len(boxes) == 3 * 4


def test_margins_follow_the_head_scale():
    net = tiny_net(2)
    assert alignment(net) == net.refine.scale * 4
    m = context_margin(net)
    assert context_margin(net, Scales(1, 4)) == 4 * m and alignment(net, Scales(1, 4)) == 32


def test_reconstructor_tiles_large_frames(monkeypatch, one_thread):
    import hdrnet.models.tiling as tiling

    calls = []
    orig = tiling.reconstruct_tiled

    def spy(net, frames, flows, tile, **kwargs):
        calls.append(tile)
        return orig(net, frames, flows, tile, **kwargs)

    monkeypatch.setattr(tiling, "reconstruct_tiled", spy)
    frames = torch.rand(3, 64, 96, 3)
    untiled = Reconstructor(tiny_net()).reconstruct(frames, [-2.0, 1.0, -2.0])
    tiled = Reconstructor(tiny_net(), tile=40).reconstruct(frames, [-2.0, 1.0, -2.0])
    assert calls == [40] * 3  # untiled frames never enter the tiler
    assert _rel(tiled, untiled) <= TILE_TOLERANCE
    assert Reconstructor(tiny_net())._tile(2160, 3840) is not None
    assert 2160 * 3840 > AUTO_TILE_PIXELS >= 1080 * 1920
    assert Reconstructor(tiny_net(), tile=0)._tile(2160, 3840) is None
    with pytest.raises(ValueError, match="tile"):
        Reconstructor(tiny_net(), tile=-3)


def test_tiled_equals_untiled_with_the_unseen_fill(one_thread):
    """A bright reference with a clipped region: the fill's neighbour flows are cropped with
    the frames, and the tiles still equal the whole frame (the shipped model: its neighbour
    flows pass the fill's consistency test, a random network's do not)."""
    from hdrnet.inference import load_model

    net = load_model()
    g = torch.Generator().manual_seed(4)
    h, w = 96, 136
    base = torch.nn.functional.interpolate(torch.rand(1, 3, h // 8, w // 8, generator=g),
                                           size=(h, w), mode="bicubic").clamp(0, 1)
    hdr = base * 0.3
    hdr[..., 30:60, 40:90] = 4.0  # clipped in the bright reference, seen by the dark ones
    ev = torch.tensor([[-2.0, 1.0, -2.0]])
    lin = (hdr.unsqueeze(1) * torch.exp2(ev).view(1, 3, 1, 1, 1)).clamp(0, 1)
    lin = torch.cat([lin[:, :1].roll(2, -1), lin[:, 1:2], lin[:, 2:].roll(-2, -1)], 1)
    frames = Frames(get_response("srgb").forward(lin), lin, ev)
    with torch.inference_mode():
        flows, _ = net.window_flows(frames)
        assert flows.between is not None
        full = net(frames, flows)
        tiled = net(frames, flows, tile=40)["hdr"]
        no_fill = net(frames, flows, ablation=Ablation(unseen_fill=False))["hdr"]
    assert not torch.allclose(full["hdr"], no_fill)  # the fill acts in this window
    assert _rel(tiled, full["hdr"]) <= TILE_TOLERANCE
