"""Where a bright reference clips: the sharp warps (:mod:`hdrnet.models.sharp`) and the
warps' mean (:func:`hdrnet.models.candidates.mean_where_clipped`)."""

import torch
from conftest import TINY
from torch.autograd import gradcheck

from hdrnet.models import HDRNet, backward_warp
from hdrnet.models.candidates import CLIPPED_MEAN_CODES, mean_where_clipped
from hdrnet.models.inputs import Ablation, Flows, Frames
from hdrnet.models.occlusion import warp_agreement
from hdrnet.models.sharp import SHARP_CODES, clipped_weight, sharpen_clipped
from hdrnet.photometry import CANONICAL


def _pair(b: int = 3, h: int = 16, w: int = 24, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    img_a = torch.rand(b, 3, h, w, generator=g)
    img_b = (img_a + 0.02 * torch.randn(b, 3, h, w, generator=g)).clamp(0, 1)  # nearly alike
    flow_a = 3 * torch.rand(b, 2, h, w, generator=g) - 1.5
    flow_b = flow_a + 0.1 * torch.randn(b, 2, h, w, generator=g)
    return img_a, img_b, flow_a, flow_b


def test_sharpen_clipped_is_the_whole_frame_cubic_warp_blended_by_weight_and_agreement():
    """Per pixel: the bilinear warp where the weight is 0, else the bilinear warp moved towards
    the clamped bicubic one by the weight times the two bilinear warps' agreement, exactly as
    whole-frame warps would give; a row of zeros is the input itself."""
    img_a, img_b, flow_a, flow_b = _pair()
    lin_a, lin_b = backward_warp(img_a, flow_a), backward_warp(img_b, flow_b)
    weight = torch.zeros(3, 1, 16, 24)
    weight[0] = 1.0
    weight[1, ..., :12] = torch.rand(1, 16, 12, generator=torch.Generator().manual_seed(1))
    out_a, out_b = sharpen_clipped(lin_a, lin_b, img_a, img_b, flow_a, flow_b, weight)
    s = weight * warp_agreement(CANONICAL.forward(lin_a), CANONICAL.forward(lin_b))
    assert s[0].mean() > 0.1  # the warps do agree in places
    for out, lin, img, flow in ((out_a, lin_a, img_a, flow_a), (out_b, lin_b, img_b, flow_b)):
        cubic = backward_warp(img, flow, mode="bicubic").clamp(0, 1)
        assert not torch.allclose(cubic, lin, atol=1e-3)
        torch.testing.assert_close(out, lin + s * (cubic - lin), atol=1e-5, rtol=0)
        assert torch.equal(out[1, ..., 12:], lin[1, ..., 12:]) and torch.equal(out[2], lin[2])
    still = sharpen_clipped(lin_a, lin_b, img_a, img_b, flow_a, flow_b, torch.zeros_like(weight))
    assert still[0] is lin_a and still[1] is lin_b


def test_sharpen_clipped_is_differentiable():
    img_a, img_b, flow_a, flow_b = (x[:1, :, :5, :6].double() for x in _pair())
    flow_a, flow_b = flow_a * 0.3 + 0.25, flow_b * 0.3 + 0.25  # inside, off integer positions
    weight = torch.zeros(1, 1, 5, 6, dtype=torch.float64)
    weight[..., 1:4, 1:5] = 0.7

    def f(ia, fa):
        wa, wb = backward_warp(ia, fa), backward_warp(img_b, flow_b)
        return sharpen_clipped(wa, wb, ia, img_b, fa, flow_b, weight)[0]

    assert gradcheck(f, (img_a.clone().requires_grad_(), flow_a.clone().requires_grad_()))


def test_the_clipped_weight_rises_over_the_sharp_codes_of_the_brightest_channel():
    lo, hi = SHARP_CODES
    codes = torch.tensor([0.5, lo, (lo + hi) / 2, hi, 1.0])
    ref = torch.zeros(1, 3, 1, 5)
    ref[0, 1, 0] = CANONICAL.inverse(codes)  # one channel carries it
    torch.testing.assert_close(clipped_weight(ref)[0, 0, 0], torch.tensor([0.0, 0.0, 0.5, 1.0, 1.0]),
                               atol=1e-5, rtol=0)


def test_the_sharp_warp_acts_only_where_a_bright_reference_clips_and_the_warps_agree():
    """Bicubic warps replace bilinear ones only where the reference is bright and clipped
    (its max channel's code above SHARP_CODES[0]) and its darker neighbours' warps agree; a
    dark reference's window is left exactly as it was."""
    net = HDRNet(**TINY)
    g = torch.Generator().manual_seed(5)
    scene = torch.rand(1, 1, 3, 32, 48, generator=g)  # codes of a static textured scene
    half = torch.zeros(1, 3, 2, 32, 48)
    half[:, :, 0] = 0.5  # the neighbours' content half a pixel to the right
    flows = Flows(half, -half)
    with torch.no_grad():
        for ev, clips in (([-2.0, 1.0, -2.0], True), ([1.0, -2.0, 1.0], False)):
            ev = torch.tensor([ev])
            lin = (scene.pow(2.2) * torch.exp2(ev - ev.max()).view(1, 3, 1, 1, 1)).clamp(0, 1)
            frames = Frames(None, lin.expand(1, 3, 3, 32, 48).contiguous(), ev)
            on = net(frames, flows)
            off = net(frames, flows, ablation=Ablation(sharp_warp=False))
            if not clips:
                assert torch.equal(on["hdr"], off["hdr"])
                continue
            moved = (on["warped"] - off["warped"]).abs().amax((0, 1, 2, 3))  # [H, W]
            bright = scene[0, 0].amax(0) > SHARP_CODES[0]
            assert moved[~bright].max() < 1e-6  # nothing moves where the reference is well exposed
            assert moved[bright].max() > 1e-3
            assert not torch.equal(on["hdr"], off["hdr"])


def _clipped_window(ev_ref: float = 1.0):
    """One 2-exposure merge's inputs: a reference fully clipped on the right half, and two warps
    of the darker exposure (EV -2) that agree on the left 3/4 and differ on the rest."""
    g = torch.Generator().manual_seed(2)
    ref = torch.rand(1, 3, 8, 16, generator=g) * 0.5
    ref[..., 8:] = 1.0
    lin_a = 0.1 + 0.5 * torch.rand(1, 3, 8, 16, generator=g)
    lin_b = lin_a.clone()
    lin_b[..., 12:] = (lin_b[..., 12:] + 0.3).clamp(0, 1)  # a misaligned warp there
    code_a, code_b = CANONICAL.forward(lin_a)[:, None], CANONICAL.forward(lin_b)[:, None]
    occ = torch.zeros(1, 1, 1, 8, 16)
    return ref, torch.tensor([ev_ref]), [lin_a], [lin_b], code_a, code_b, occ, torch.tensor([[-2.0]])


def test_the_merge_takes_the_darker_warps_mean_where_the_reference_clips_and_they_agree():
    ref, ev_ref, lin_a, lin_b, code_a, code_b, occ, ev_k = _clipped_window()
    hdr = torch.full((1, 3, 8, 16), 7.0)  # the learned merge's result, say
    out = mean_where_clipped(hdr, CANONICAL.forward(ref), ev_ref, lin_a, lin_b, code_a, code_b,
                             occ, occ, ev_k)
    mean = 0.5 * (lin_a[0] + lin_b[0]) * 4.0  # EV -2 -> EV-0 units
    torch.testing.assert_close(out[..., 8:12], mean[..., 8:12], atol=1e-5, rtol=0)
    assert torch.equal(out[..., :8], hdr[..., :8])  # the reference is well exposed there
    assert (out[..., 12:] - 7.0).abs().max() < 1e-3  # the warps disagree there
    occluded = occ.clone()
    occluded[..., 8:10] = 1.0
    out = mean_where_clipped(hdr, CANONICAL.forward(ref), ev_ref, lin_a, lin_b, code_a, code_b,
                             occluded, occ, ev_k)
    assert torch.equal(out[..., 8:10], hdr[..., 8:10])  # an occluded warp is not averaged in


def test_the_warps_mean_leaves_a_dark_reference_and_an_unclipped_one_alone():
    ref, _, lin_a, lin_b, code_a, code_b, occ, _ = _clipped_window()
    hdr = torch.full((1, 3, 8, 16), 7.0)
    brighter = mean_where_clipped(hdr, CANONICAL.forward(ref), torch.tensor([-2.0]), lin_a,
                                  lin_b, code_a, code_b, occ, occ, torch.tensor([[1.0]]))
    assert brighter is hdr
    ref[..., 8:] = 0.5
    assert mean_where_clipped(hdr, CANONICAL.forward(ref), torch.tensor([1.0]), lin_a, lin_b,
                              code_a, code_b, occ, occ, torch.tensor([[-2.0]])) is hdr


def test_the_network_takes_the_warps_mean_only_where_a_bright_reference_clips():
    torch.manual_seed(0)
    net = HDRNet(**TINY)
    for p in net.merge.parameters():  # a merge head that does not give the mean by itself
        torch.nn.init.normal_(p, std=0.05)
    g = torch.Generator().manual_seed(6)
    scene = torch.rand(1, 1, 3, 32, 48, generator=g) * 1.6  # linear radiance, EV-0 units
    ev = torch.tensor([[-2.0, 1.0, -2.0]])
    lin = (scene * torch.exp2(ev).view(1, 3, 1, 1, 1)).clamp(0, 1)
    zero = torch.zeros(1, 3, 2, 32, 48)
    with torch.no_grad():
        # without the noise filter, which spreads a change to its neighbours
        on = net(Frames(None, lin, ev), Flows(zero, zero), ablation=Ablation(denoise=False))["hdr"]
        off = net(Frames(None, lin, ev), Flows(zero, zero),
                  ablation=Ablation(clipped_mean=False, denoise=False))["hdr"]
    clipped = CANONICAL.forward(lin[0, 1].amax(0)) > CLIPPED_MEAN_CODES[0]
    moved = (on - off).abs().amax((0, 1))
    assert clipped.float().mean() > 0.1 and (moved[~clipped] == 0).all()
    # where the reference is fully clipped, the result is the dark frames' own radiance (up to
    # the soft occlusion masks' 0.7 % of a consistent pixel), which the learned merge is not
    full = CANONICAL.forward(lin[0, 1].amin(0)) > CLIPPED_MEAN_CODES[1]
    err_on, err_off = ((x[0][:, full] - lin[0, 0][:, full] * 4.0).abs().mean() for x in (on, off))
    assert err_off > 0.003 and err_on < 0.05 * err_off
