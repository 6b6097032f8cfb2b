"""The unseen fill (flows of clipped reference regions from the neighbours' flow), photograph
textures, per-sample motion ranges and the linear HDR loss term."""

from __future__ import annotations

import torch
import torch.nn.functional as F

import hdrnet.models.unseen as unseen
from hdrnet.data.datasets import SyntheticHDRVideoDataset
from hdrnet.data.photos import photo_albedos, random_photo_albedo
from hdrnet.data.synthetic import SceneConfig
from hdrnet.losses import HDRLoss
from hdrnet.models.inputs import Ablation, Frames
from hdrnet.models.network import HDRNet
from hdrnet.models.unseen import (
    CLIP_LO,
    MASK_BLUR,
    fill_unseen,
    match_gate,
    neighbour_flows_to_ref,
    pair_agreement,
    unseen_fields,
    unseen_mask,
)
from hdrnet.photometry import normalize_hdr


def test_constant_velocity_flows_are_exact_fractions() -> None:
    # a uniform motion v per frame: a = c - 1, b = c + 1 (K = 2) see a->b = 2v, b->a = -2v
    v = torch.tensor([3.0, -1.5]).view(1, 2, 1, 1)
    ab = (2 * v).expand(1, 2, 16, 16).contiguous()
    ref_a, ref_b, a_ref, b_ref = neighbour_flows_to_ref(ab, -ab, torch.tensor([0.5]))
    for got, want in ((ref_a, -v), (ref_b, v), (a_ref, v), (b_ref, -v)):
        torch.testing.assert_close(got, want.expand_as(got))
    # K = 3, reference one frame after a and two before b: a->b = 3v
    ref_a, ref_b, a_ref, b_ref = neighbour_flows_to_ref(1.5 * ab, -1.5 * ab, torch.tensor([1 / 3]))
    torch.testing.assert_close(ref_a, (-v).expand_as(ref_a))
    torch.testing.assert_close(ref_b, (2 * v).expand_as(ref_b))
    torch.testing.assert_close(b_ref, (-2 * v).expand_as(b_ref))


def test_unseen_mask_marks_only_clipped_pixels() -> None:
    lin = torch.full((1, 3, 32, 32), 0.1)
    lin[..., 8:24, 8:24] = 1.0
    m = unseen_mask(lin, torch.ones(1))
    assert m[0, 0, 16, 16] == 1.0 and m[0, 0, 0, 0] == 0.0
    # gain: a dark frame matched 8x up clips where its value exceeds 1/8
    m8 = unseen_mask(torch.full((1, 3, 8, 8), 0.2), torch.tensor([8.0]))
    assert bool((m8 == 1.0).all())
    f, g = torch.zeros(1, 2, 32, 32), torch.ones(1, 2, 32, 32)
    torch.testing.assert_close(fill_unseen(f, g, m), m.expand_as(f))


def test_match_gate_trusts_a_flow_that_aligns_the_neighbours() -> None:
    # b is a shifted 3 px to the right: the flow a->b is +3 px in x
    torch.manual_seed(0)
    a = F.avg_pool2d(torch.rand(1, 3, 48, 48), 3, stride=1, padding=1)
    b = torch.roll(a, 3, dims=-1)
    right = torch.zeros(1, 2, 48, 48)
    right[:, 0] = 3.0
    inner = (slice(None), slice(None), slice(8, -8), slice(8, -8))
    assert bool((match_gate(a, b, right)[inner] == 1.0).all())
    assert float(match_gate(a, b, torch.zeros_like(right))[inner].max()) == 0.0


def _uniform_x(dx: float, size: int = 48) -> torch.Tensor:
    flow = torch.zeros(1, 2, size, size)
    flow[:, 0] = dx
    return flow


def test_the_reference_keeps_its_own_flows_where_they_align_the_neighbours_better(
        monkeypatch) -> None:
    # the reference sees texture T, fully clipped; a saw it 3 px to the left (ref->a = -3 px),
    # b 3 px to the right (ref->b = +3 px)
    torch.manual_seed(0)
    texture = F.avg_pool2d(torch.rand(1, 3, 48, 48), 3, stride=1, padding=1)
    lin_a, lin_b = torch.roll(texture, -3, dims=-1), torch.roll(texture, 3, dims=-1)
    right = (_uniform_x(-3.0), _uniform_x(3.0))
    inner = (slice(None), slice(None), slice(10, -10), slice(10, -10))
    assert float(pair_agreement(lin_a, lin_b, *right)[inner].max()) < 1e-5
    assert float(pair_agreement(lin_a, lin_b, _uniform_x(0.0), _uniform_x(0.0))[inner].min()) > 0.05
    # a wrong (zero) neighbour flow that the neighbour gates let through
    monkeypatch.setattr(unseen, "MATCH_LO", 100.0)
    monkeypatch.setattr(unseen, "MATCH_HI", 1000.0)
    args = (torch.ones(1, 3, 48, 48), lin_a, lin_b, torch.zeros(1, 2, 2, 48, 48),
            torch.tensor([0.5]), torch.tensor([True]), torch.tensor([8.0]))
    untested = unseen_fields(*args)[1][0]
    assert bool((untested[inner] == 1.0).all())  # the whole clipped reference would be filled
    kept = unseen_fields(*args, own=right)[1][0]
    assert float(kept[inner].max()) == 0.0  # its own flows align a and b, the fill does not
    tie = unseen_fields(*args, own=(_uniform_x(0.0), _uniform_x(0.0)))[1][0]
    torch.testing.assert_close(tie, untested)  # no better: the fill stays


def test_the_reference_keeps_its_own_flows_where_the_neighbours_clip_where_it_clips(
        monkeypatch) -> None:
    # a bright square on a dark textured scene; a saw it 3 px to the left, b 3 px to the
    # right, but the reference (fully clipped on the square, gain 8) sits 2 px right of the
    # midpoint (an accelerating object): the neighbours' own flow a->b = +6 px is right, and
    # its halves make a and b agree exactly as well as the reference's true flows do
    torch.manual_seed(0)
    scene = 0.02 + 0.03 * F.avg_pool2d(torch.rand(1, 3, 64, 64), 3, stride=1, padding=1)
    scene[..., 24:40, 24:40] = 0.5
    lin_a, lin_b = torch.roll(scene, -3, dims=-1), torch.roll(scene, 3, dims=-1)
    lin_ref = (8.0 * torch.roll(scene, 2, dims=-1)).clamp(max=1.0)
    between = torch.stack([_uniform_x(6.0, 64), _uniform_x(-6.0, 64)], 1)
    own = (_uniform_x(-5.0, 64), _uniform_x(1.0, 64))  # the true ref->a, ref->b
    monkeypatch.setattr(unseen, "MASK_BLUR", 1)
    args = (lin_ref, lin_a, lin_b, between, torch.tensor([0.5]), torch.tensor([True]),
            torch.tensor([8.0]))
    subs, (untested, _, _) = unseen_fields(*args)
    torch.testing.assert_close(subs[0], _uniform_x(-3.0, 64))  # the midpoint's flows
    code = [unseen.CANONICAL.forward(x.clamp(0.0, 1.0)) for x in (lin_ref, lin_a, lin_b)]
    edge = (slice(None), slice(None), slice(28, 36), slice(26, 30))  # inside its left edge
    assert float(pair_agreement(code[1], code[2], *subs[:2])[edge].max()) < 1e-5  # no power
    assert float(unseen.reference_disagreement(code[0], lin_a, lin_b, torch.tensor([8.0]),
                                               *subs[:2])[edge].min()) > 0.02
    assert float(untested[edge].min()) > 0.5  # the square would be filled by the midpoint
    tested = unseen_fields(*args, own=own)[1][0]
    assert float(tested[edge].max()) == 0.0  # its own flows clip where it clips: they stay


def test_fill_changes_only_clipped_regions_of_a_bright_reference() -> None:
    torch.manual_seed(0)
    net = HDRNet(2).eval()
    ds = SyntheticHDRVideoDataset(2, size=64, exposures=(-2.0, 1.0), seed=3)
    for i in range(2):  # phase 0: dark reference, phase 1: bright reference
        s = ds[i]
        frames = Frames(s["ldr"][None], s["lin"][None], s["ev"][None])
        with torch.no_grad():
            on = net(frames)
            off = net(frames, ablation=Ablation(unseen_fill=False))
        bright_ref = bool(s["ev"][1] > s["ev"].min())
        changed = (on["flow_ref_to"] - off["flow_ref_to"]).abs().amax(2)[0, 0]  # [H, W]
        if not bright_ref:  # neighbours brighter: no fill at all
            assert float(changed.max()) == 0.0
            continue
        # the reference's flows change only near its (partly) clipped pixels: the mask starts
        # at CLIP_LO and is widened by two MASK_BLUR filters
        near = (s["lin"][1].amax(0) > CLIP_LO).float()[None, None]
        near = F.max_pool2d(near, 2 * MASK_BLUR - 1, stride=1, padding=MASK_BLUR - 1)[0, 0] > 0
        assert bool(near.any()) and bool((~near).any())
        assert float(changed[~near].max()) == 0.0
        assert float(changed[near].max()) > 0.0


def test_fill_is_differentiable() -> None:
    net = HDRNet(2)
    s = SyntheticHDRVideoDataset(1, size=64, seed=4)[0]
    out = net(Frames(s["ldr"][None], s["lin"][None].requires_grad_(), s["ev"][None]))
    out["hdr"].mean().backward()
    assert all(p.grad is not None for p in net.flow_net.parameters() if p.requires_grad)


def test_photo_albedos_have_unit_mean_luminance() -> None:
    photos = photo_albedos()
    assert len(photos) >= 8
    luma = torch.tensor([0.2126, 0.7152, 0.0722]).view(3, 1, 1)
    for p in photos:
        mean = float((p * luma).sum(0).mean())
        assert 0.8 < mean <= 1.0 + 1e-3  # clipping at MAX_ALBEDO lowers it a little
    g = torch.Generator().manual_seed(0)
    big = random_photo_albedo(g, 900, 1300)  # larger than any photograph: mirror-tiled
    assert big is not None and big.shape == (3, 900, 1300) and torch.isfinite(big).all()


def test_photo_scenes_and_motion_ranges_are_deterministic() -> None:
    kw = dict(size=64, seed=9, scene=SceneConfig(photo_probability=1.0), motion_range=(0.0, 40.0))
    a, b = SyntheticHDRVideoDataset(3, **kw), SyntheticHDRVideoDataset(3, **kw)
    for i in range(3):
        torch.testing.assert_close(a[i]["ldr"], b[i]["ldr"])
    # motions differ per sample and stay within the range (40 px at 256 = 10 px at 64, plus
    # the layers' own rotation and deformation)
    peaks = [float(a[i]["flow_ref_to"].abs().amax()) for i in range(3)]
    assert len(set(peaks)) == 3 and max(peaks) < 40.0


def test_linear_term_counts_highlight_errors() -> None:
    s = SyntheticHDRVideoDataset(1, size=64, seed=1)[0]
    batch = {k: v[None] for k, v in s.items()}
    net = HDRNet(2)
    with torch.no_grad():
        out = net(Frames.of(batch))
    off, on = HDRLoss(hdr_linear=0.0)(out, batch, net), HDRLoss(hdr_linear=1.0)(out, batch, net)
    assert "hdr_linear" not in off and float(on["hdr_linear"]) > 0
    torch.testing.assert_close(on["loss"] - off["loss"], on["hdr_linear"])
    # the squared term on the same values: the mean of the squared errors, which weighs the
    # largest errors most (PSNR-L's measure)
    sq = HDRLoss(hdr_linear=0.0, hdr_linear_mse=100.0)(out, batch, net)
    ev_min = batch["ev"].amin(1)
    err = normalize_hdr(out["hdr"], ev_min) - normalize_hdr(batch["hdr"], ev_min)
    torch.testing.assert_close(sq["hdr_linear_mse"], err.square().mean())
    torch.testing.assert_close(sq["loss"] - off["loss"], 100.0 * sq["hdr_linear_mse"])


def test_a_clipped_reference_bounds_the_merge_from_below() -> None:
    # the reference (EV +1) is clipped on its right half: whatever the heads do, the HDR there
    # is at least its clip in EV-0 units, 2^-1
    torch.manual_seed(0)
    net = HDRNet(2).eval()
    s = SyntheticHDRVideoDataset(1, size=64, exposures=(-2.0, 1.0), seed=5, phase=1)[0]
    ldr, lin = s["ldr"].clone(), s["lin"].clone()
    assert float(s["ev"][1]) == 1.0
    ldr[1, :, :, 32:], lin[1, :, :, 32:] = 1.0, 1.0
    with torch.no_grad():
        net.merge.net.out.bias[:4] = torch.tensor([0.0, 9.0, 9.0, 9.0])  # heads that favour
        hdr = net(Frames(ldr[None], lin[None], s["ev"][None]))["hdr"][0]  # the dark warps
    assert float(hdr[..., 32:].min()) >= 0.5 - 1e-6


def test_the_fill_runs_only_on_flow_grids_up_to_its_coarsest() -> None:
    """The unseen fill runs where the flow grid is at most UNSEEN_FILL_MAX_SCALE times coarser
    than the frame (up to 720p): on coarser grids neither a window nor a stream computes the
    neighbours' flows, and the result equals the one with the fill switched off."""
    from conftest import tiny_net

    from hdrnet.inference import Reconstructor
    from hdrnet.models.inputs import Scales
    from hdrnet.photometry import get_response

    net = tiny_net()
    s = unseen.UNSEEN_FILL_MAX_SCALE
    assert [net.fills_unseen(flow_scale=f) for f in (1, s, 2 * s, 4 * s)] == [True, True, False, False]
    assert not net.fills_unseen(Ablation(unseen_fill=False), 1)
    g = torch.Generator().manual_seed(3)
    hdr = F.interpolate(torch.rand(1, 3, 8, 16, generator=g), size=(64, 128), mode="bicubic")
    hdr = hdr.clamp(0.05, 1.0) * 3.0  # bright enough to clip in the EV +1 reference
    ev = torch.tensor([[-2.0, 1.0, -2.0]])
    lin = (hdr.unsqueeze(1) * torch.exp2(ev).view(1, 3, 1, 1, 1)).clamp(0, 1)
    frames = Frames(get_response("srgb").forward(lin), lin, ev)
    coarse = Scales(2 * s // net.flow_scale, 1)
    with torch.inference_mode():
        assert net.window_flows(frames, coarse)[0].between is None
        native, _ = net.window_flows(frames)
        assert native.between is not None
        # given the neighbours' flows anyway, the coarse grid's reconstruction ignores them
        got = net(frames, native, scales=coarse)["hdr"]
        off = net(frames, native, scales=coarse, ablation=Ablation(unseen_fill=False))["hdr"]
    torch.testing.assert_close(got, off, rtol=0, atol=0)

    calls = []
    rec = Reconstructor(net, scale=(2 * s // net.flow_scale, 1))
    inner = rec._between_flows
    rec._between_flows = lambda *a, **kw: calls.append(a) or inner(*a, **kw)
    clip = [lin[0, i % 2].permute(1, 2, 0).numpy() for i in range(4)]
    list(rec.stream(lambda i: clip[i], [-2.0, 1.0, -2.0, 1.0], length=4))
    assert calls == []
    rec = Reconstructor(net, scale=1)
    inner_native = rec._between_flows
    rec._between_flows = lambda *a, **kw: calls.append(a) or inner_native(*a, **kw)
    list(rec.stream(lambda i: clip[i], [-2.0, 1.0, -2.0, 1.0], length=4))
    assert calls  # the bright references at the native grid do compute them
