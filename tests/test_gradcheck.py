"""Gradients, the kornia way: float64 ``torch.autograd.gradcheck`` of the differentiable pieces
(correlation, soft-argmax and the flow decoder, flow resizing, backward warping, the camera
responses, the refinement and merge heads) on tiny inputs, and the identities they must keep:
a one-hot cost volume's soft-argmax is its displacement, and an untrained HDRNet given zero
flow and identical neighbours is the classical weighted merge of :mod:`hdrnet.photometry`.

The network is used through module functions, :meth:`HDRNet.reconstruct` and
:meth:`HDRNet.merge_candidates` only (never its forward), so these tests do not depend on how
the forward pass is spelled.
"""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch.autograd import gradcheck

from hdrnet.models import HDRNet
from hdrnet.models.candidates import DARK_TIE_BREAK, DARK_TIE_SHARPNESS
from hdrnet.models.correlation import correlation, displacements, soft_argmax
from hdrnet.models.flow_net import MultiExposureFlowNet
from hdrnet.models.heads import PRIOR_EPS, MergeHead, RefineHead
from hdrnet.models.network import CANONICAL
from hdrnet.models.warp import backward_warp, resize_flow
from hdrnet.photometry import (
    GammaResponse,
    LinearResponse,
    SigmoidResponse,
    SRGBResponse,
    TabulatedResponse,
    clip_consistency,
    clipped_floor,
    hat_weight,
    merge_exposures,
    reference_band,
)

D64 = torch.float64


@pytest.fixture(autouse=True)
def _seeded_one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    yield
    torch.set_num_threads(threads)


def _rand(*shape: int, lo: float = 0.0, hi: float = 1.0) -> torch.Tensor:
    return (lo + (hi - lo) * torch.rand(*shape, dtype=D64)).requires_grad_()


# ============================================================================ correlation
@pytest.mark.parametrize("d", [1, 2])
def test_gradcheck_correlation(d: int) -> None:
    f1, f2 = _rand(1, 3, 4, 5, lo=-1), _rand(1, 3, 4, 5, lo=-1)
    assert gradcheck(lambda a, b: correlation(a, b, d), (f1, f2))


def test_gradcheck_soft_argmax() -> None:
    cost = _rand(2, 9, 3, 4, lo=-1)
    sharpness = torch.tensor(3.0, dtype=D64, requires_grad=True)
    assert gradcheck(lambda c, s: soft_argmax(c, 1, s), (cost, sharpness))


@settings(max_examples=10, deadline=None)
@given(d=st.integers(1, 3), k=st.integers(0, 48), sharpness=st.floats(50.0, 200.0))
def test_one_hot_cost_gives_back_its_displacement(d: int, k: int, sharpness: float) -> None:
    """A cost volume that is 1 at displacement k and 0 elsewhere decodes to that (dx, dy)."""
    n = (2 * d + 1) ** 2
    k %= n
    cost = torch.zeros(1, n, 2, 3, dtype=D64)
    cost[:, k] = 1.0
    flow = soft_argmax(cost, d, sharpness)
    want = displacements(d, dtype=D64)[k].view(1, 2, 1, 1).expand_as(flow)
    # the other n - 1 weights are e^-s each: the error is below n * 2d * e^-s
    assert torch.allclose(flow, want, rtol=0.0, atol=n * 2 * d * torch.exp(
        torch.tensor(-sharpness, dtype=D64)).item() + 1e-12)


def test_one_hot_correlation_of_a_shifted_impulse() -> None:
    """The correlation of a map with its copy shifted by (dx, dy) peaks at that displacement,
    and its soft-argmax decodes it."""
    d, dx, dy = 2, 1, -2
    f1 = torch.zeros(1, 1, 9, 9, dtype=D64)
    f1[0, 0, 4, 4] = 1.0
    f2 = torch.roll(f1, shifts=(dy, dx), dims=(2, 3))  # f2[p + (dx, dy)] = f1[p]
    cost = correlation(f1, f2, d)[..., 4:5, 4:5]  # at the impulse
    k = int(cost.flatten().argmax())
    assert displacements(d)[k].tolist() == [dx, dy]
    flow = soft_argmax(cost, d, 100.0)
    assert torch.allclose(flow.flatten(), torch.tensor([dx, dy], dtype=D64), atol=1e-12)


def test_gradcheck_flow_decoder() -> None:
    """The whole expanding decoder (correlation, soft-argmax, warps, combination layers) of a
    tiny flow CNN, in float64, with every learned head made non-zero."""
    net = MultiExposureFlowNet((2, 2, 2), (2, 2), max_displacement=1).to(D64)
    for head in (net.predict16, net.predict8, net.combine4.predict, net.combine2.predict):
        torch.nn.init.normal_(head.weight, std=0.1)
    sizes = [(2, 8, 8), (2, 4, 4), (2, 2, 2)]  # 1/2, 1/4, 1/8 of a 16 x 16 frame
    fa = [_rand(1, *s, lo=-1) for s in sizes]
    fb = [_rand(1, *s, lo=-1) for s in sizes]

    def flows(*f: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return tuple(net.decode(list(f[:3]), list(f[3:])))

    assert gradcheck(flows, (*fa, *fb), fast_mode=True)


# ============================================================================ warping
@pytest.mark.parametrize("size", [(6, 10), (3, 4), (5, 7)])
def test_gradcheck_resize_flow(size: tuple[int, int]) -> None:
    flow = _rand(1, 2, 3, 5, lo=-2, hi=2)
    assert gradcheck(lambda f: resize_flow(f, size), (flow,))


def test_resize_flow_scales_a_constant_flow_exactly() -> None:
    flow = torch.tensor([1.5, -0.5], dtype=D64).view(1, 2, 1, 1).expand(1, 2, 3, 4)
    out = resize_flow(flow, (6, 12))
    assert torch.equal(out[0, 0], torch.full((6, 12), 4.5, dtype=D64))
    assert torch.equal(out[0, 1], torch.full((6, 12), -1.0, dtype=D64))


@pytest.mark.parametrize("padding_mode", ["border", "zeros"])
@pytest.mark.parametrize("mode", ["bilinear", "bicubic"])
def test_gradcheck_backward_warp(padding_mode: str, mode: str) -> None:
    image = _rand(1, 2, 5, 6)
    # sub-pixel flows away from integer positions (bilinear sampling has kinks there)
    flow = (0.2 + 0.6 * torch.rand(1, 2, 5, 6, dtype=D64)) * torch.sign(
        torch.randn(1, 2, 5, 6, dtype=D64))
    flow = (flow + torch.randint(-1, 2, (1, 2, 5, 6))).requires_grad_()
    assert gradcheck(lambda i, f: backward_warp(i, f, padding_mode, mode), (image, flow))


@pytest.mark.parametrize("mode", ["bilinear", "bicubic"])
def test_backward_warp_by_an_integer_shift_is_the_shift(mode: str) -> None:
    image = torch.rand(1, 3, 5, 6, dtype=D64)
    flow = torch.zeros(1, 2, 5, 6, dtype=D64)
    flow[:, 0] = 1.0  # each pixel reads its right neighbour
    out = backward_warp(image, flow, mode=mode)
    assert torch.allclose(out[..., :-1], image[..., 1:], rtol=0.0, atol=1e-12)
    assert torch.allclose(out[..., -1], image[..., -1], rtol=0.0, atol=1e-12)  # border


def test_a_bicubic_warp_by_half_a_pixel_keeps_fine_detail_that_a_bilinear_one_blurs() -> None:
    # a horizontal cosine of period 3 px, shifted by half a pixel: the bilinear sample halves
    # its amplitude (cos(pi / 3)), the cubic convolution keeps ~0.9 of it
    x = torch.arange(48, dtype=D64)
    image = torch.cos(2 * math.pi * x / 3).expand(1, 1, 8, 48).contiguous()
    flow = torch.zeros(1, 2, 8, 48, dtype=D64)
    flow[:, 0] = 0.5
    truth = torch.cos(2 * math.pi * (x + 0.5) / 3)
    inner = slice(4, -4)  # away from the border padding
    err = {m: (backward_warp(image, flow, mode=m)[0, 0, 4, inner] - truth[inner]).abs().max()
           for m in ("bilinear", "bicubic")}
    assert err["bilinear"] > 0.4
    assert err["bicubic"] < 0.5 * err["bilinear"]


def test_backward_warp_refuses_an_unknown_mode() -> None:
    with pytest.raises(ValueError, match="mode must be"):
        backward_warp(torch.rand(1, 1, 4, 4), torch.zeros(1, 2, 4, 4), mode="nearest")


# ============================================================================ responses
RESPONSES = {
    "linear": LinearResponse(),
    "srgb": SRGBResponse(),
    "gamma": GammaResponse(2.4),
    "sigmoid": SigmoidResponse(0.8, 0.6),
    "table": TabulatedResponse([0.0, 0.3, 0.7, 1.0], [0.0, 0.5, 0.8, 1.0]),
}


@pytest.mark.parametrize("name", list(RESPONSES))
def test_gradcheck_responses(name: str) -> None:
    response = RESPONSES[name]
    # inside (0, 1) and off the kinks (sRGB's knee, the table's nodes in x and in y)
    x = _rand(2, 3, 2, 2, lo=0.05, hi=0.95)
    with torch.no_grad():
        for node in (0.3, 0.5, 0.7, 0.8):
            x += (x - node).abs().lt(1e-3) * 3e-3
    assert gradcheck(response.forward, (x,))
    assert gradcheck(response.inverse, (x,))


# ============================================================================ heads
def _head_inputs(h: int = 8, w: int = 8) -> dict[str, torch.Tensor]:
    return {
        "ref_matched": _rand(1, 3, h, w, lo=0.1, hi=0.9),
        "warp_a": _rand(1, 3, h, w, lo=0.1, hi=0.9),
        "warp_b": _rand(1, 3, h, w, lo=0.1, hi=0.9),
        "occ_a": _rand(1, 1, h, w, lo=0.05, hi=0.95),
        "occ_b": _rand(1, 1, h, w, lo=0.05, hi=0.95),
    }


@pytest.mark.parametrize("learned", [True, False])
def test_gradcheck_refine_head(learned: bool) -> None:
    head = RefineHead(scale=2, channels=(2, 2, 2)).to(D64)
    torch.nn.init.normal_(head.net.out.weight, std=0.1)  # an untrained head outputs zeros
    inputs = _head_inputs()
    gap = torch.tensor([2.0], dtype=D64)

    def refine(*x: torch.Tensor) -> torch.Tensor:
        return head(*x, gap, learned=learned)

    assert gradcheck(refine, tuple(inputs.values()), fast_mode=True)


@pytest.mark.parametrize("learned", [True, False])
def test_gradcheck_merge_head(learned: bool) -> None:
    head = MergeHead(num_exposures=2, scale=2, channels=(2, 2, 2)).to(D64)
    torch.nn.init.normal_(head.net.out.weight, std=0.1)
    hdrs = _rand(1, head.num_candidates, 3, 8, 8, lo=0.1, hi=4.0)
    prior = _rand(1, head.num_candidates, 8, 8, lo=0.05, hi=1.0)
    feats = _rand(1, 3 + 6, 8, 8)
    assert gradcheck(lambda a, p, f: head(list(a.unbind(1)), p, [f], learned=learned),
                     (hdrs, prior, feats), fast_mode=True)


# ============================================================================ merge identity
def _reconstruct(net: HDRNet, ldr, ev, lin, flow_ref_to, flow_to_ref, **kwargs) -> dict:
    """:meth:`HDRNet.reconstruct` with the given flows, whichever way it takes its inputs."""
    try:
        from hdrnet.models.inputs import Flows, Frames
    except ImportError:  # reconstruct(ldr, ev, lin, flow_ref_to, flow_to_ref)
        return net.reconstruct(ldr, ev, lin, flow_ref_to, flow_to_ref)
    return net.reconstruct(Frames(ldr=ldr, lin=lin, ev=ev),
                           Flows(ref_to=flow_ref_to, to_ref=flow_to_ref), **kwargs)


def _classical(codes: torch.Tensor, evs: torch.Tensor, vis: torch.Tensor) -> torch.Tensor:
    """photometry.merge_exposures of candidate codes (the reference first) with the merge's
    prior as weights: hat weight x visibility x 2^ΔEV for candidates brighter than the
    reference (EXPOSURE_WEIGHT 1) + the dark tie-break + the heads' prior floor."""
    darkness = torch.exp2(-DARK_TIE_SHARPNESS * (evs - evs.amin(1, keepdim=True)))
    brighter = torch.exp2((evs - evs[:, :1]).clamp_min(0.0)).view(*evs.shape, 1, 1, 1)
    weights = hat_weight(codes) * vis * brighter + DARK_TIE_BREAK * darkness.view(*evs.shape, 1, 1, 1)
    return merge_exposures(codes, evs, CANONICAL, weights=weights + PRIOR_EPS)


@pytest.mark.parametrize("ev_ref", [-2.0, 1.0])
def test_untrained_hdrnet_with_zero_flow_is_the_classical_merge(ev_ref: float) -> None:
    """Zero flow, a static scene (both neighbours the same frame): the warps are the
    neighbours, the missing exposure is them, and the untrained merge head is the classical
    weighted merge of the candidates [reference, missing, warp a, warp b]. (Where a bright
    reference clips, the network then moves to the darker warps' mean, which this merge is
    not: the identity is of the merge without that step, which moves only those pixels.)"""
    from hdrnet.models.candidates import CLIPPED_MEAN_CODES
    from hdrnet.models.inputs import Ablation

    net = HDRNet(num_exposures=2, feature_channels=(4, 4, 4), fusion_channels=(4, 4),
                 head_channels=(4, 4, 4)).eval()
    ev_nb = 1.0 if ev_ref < 0 else -2.0
    scene = torch.rand(1, 3, 32, 32) * 4.0  # HDR, EV-0 units, spanning clipping
    evs = torch.tensor([[ev_nb, ev_ref, ev_nb]])
    lin = (scene.unsqueeze(1) * torch.exp2(evs).view(1, 3, 1, 1, 1)).clamp(0.0, 1.0)
    ldr = CANONICAL.forward(lin)
    zero = torch.zeros(1, 3, 2, 32, 32)
    with torch.no_grad():
        # the merge itself: reconstruct's noise filter of the merged HDR off
        out = _reconstruct(net, ldr, evs, lin, zero, zero,
                           ablation=Ablation(clipped_mean=False, denoise=False))
        with_mean = _reconstruct(net, ldr, evs, lin, zero, zero, ablation=Ablation(denoise=False))["hdr"]
    clipped = CANONICAL.forward(lin[:, 1]).amax(1, keepdim=True) > CLIPPED_MEAN_CODES[0]
    assert torch.equal(with_mean * ~clipped, out["hdr"] * ~clipped)
    if ev_ref < ev_nb:  # a dark reference: nothing moves
        assert torch.equal(with_mean, out["hdr"])
    else:  # where the bright reference clips, the mean does move the result
        assert bool(clipped.any()) and not torch.equal(with_mean, out["hdr"])
    nb_code = CANONICAL.forward(lin[:, 0])
    warped, occ, missing = out["warped"], out["occlusion"], out["missing"]
    # kornia's zero-flow resampling is exact to float32 rounding of its normalised grid
    # (~4e-6 in linear values, at most ~2e-5 in gamma codes)
    assert torch.allclose(warped[:, 0, 0], nb_code, rtol=0.0, atol=5e-5)
    assert torch.equal(warped[:, 0, 0], warped[:, 0, 1])
    assert float(occ.max()) < 0.05  # consistent zero flow: nothing is occluded
    # the refinement prior gives the matched reference the weight occ_a * occ_b only
    leak = (occ[:, 0, 0] * occ[:, 0, 1] + PRIOR_EPS) / (2.0 * (1.0 - occ.amax(2)[:, 0]))
    assert bool(((missing[:, 0] - nb_code).abs() <= leak + 5e-5).all())
    # the identity: candidates as the network formed them, weights as the classical merge's
    codes = torch.cat([CANONICAL.forward(lin[:, 1]).unsqueeze(1), missing, warped[:, :, 0],
                       warped[:, :, 1]], 1)
    cand_evs = torch.tensor([[ev_ref, ev_nb, ev_nb, ev_nb]])
    # warps of a brighter neighbour also lose their weight where the reference says they
    # must be clipped (clip_consistency)
    seen = clip_consistency(lin[:, 1], torch.tensor([[2.0 ** (ev_nb - ev_ref)]]))[:, 0]
    vis = torch.cat([torch.ones(1, 2, 1, 32, 32), (1.0 - occ[:, 0]) * seen], 1)
    # ... never below what the clipped reference proves (clipped_floor), never far from a
    # well-exposed one (reference_band)
    want = reference_band(clipped_floor(_classical(codes, cand_evs, vis), lin[:, 1], evs[:, 1]),
                          lin[:, 1], evs[:, 1])
    # the network takes the candidates' HDR from their linear values where it has them, the
    # classical merge decodes their codes: the canonical curve's round trip is exact to 1e-6 in
    # linear values (its offset at 0, float32 rounding), 4e-6 in EV-0 units at EV -2
    assert torch.allclose(out["hdr"], want, rtol=1e-5, atol=5e-6)
    # and merge_candidates alone gives the same on those candidates
    with torch.no_grad():
        direct = net.merge_candidates(lin[:, 1], evs[:, 1], missing, warped[:, :, 0],
                                      warped[:, :, 1], occ[:, :, 0], occ[:, :, 1], evs[:, :1])
    assert torch.allclose(direct, want, rtol=1e-5, atol=1e-7)


def test_merge_candidates_well_exposed_static_scene_recovers_it() -> None:
    """Where every candidate is well exposed, the merge is the scene itself (every candidate
    is an exact exposure of it): the classical merge's defining property."""
    net = HDRNet(num_exposures=2, feature_channels=(4, 4, 4), fusion_channels=(4, 4),
                 head_channels=(4, 4, 4)).eval()
    scene = 0.2 + 0.1 * torch.rand(1, 3, 8, 8)  # codes inside the hat's flat top at both EVs
    ev_ref, ev_nb = torch.tensor([0.0]), torch.tensor([[1.0]])
    nb = CANONICAL.forward(scene * 2.0).unsqueeze(1)
    zeros = torch.zeros(1, 1, 1, 8, 8)
    with torch.no_grad():
        hdr = net.merge_candidates(scene, ev_ref, nb, nb, nb, zeros, zeros, ev_nb)
    assert torch.allclose(hdr, scene, rtol=1e-5, atol=0.0)
