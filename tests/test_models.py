"""Network tests, the kornia way: shapes, identities, float64 gradcheck, bad input, and a tiny
overfit."""

import pytest
import torch
import torch.nn.functional as F
from conftest import TINY, tiny_net

from hdrnet.losses import HDRLoss
from hdrnet.models import HDRNet, backward_warp, correlation, occlusion_mask, resize_flow
from hdrnet.models.inputs import Ablation, Flows, Frames, Scales
from hdrnet.models.layers import upsample_to
from hdrnet.models.network import CANONICAL
from hdrnet.models.occlusion import (
    BRIGHTER_TOLERANCE,
    fb_inconsistency,
    fb_tolerance,
    fill_occlusions,
    out_of_frame,
    warp_agreement,
    warp_with_mask,
)


def _window(k: int, b: int = 2, h: int = 45, w: int = 70, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    n = 2 * k - 1
    ldr = torch.rand(b, n, 3, h, w, generator=g)
    cycle = [-2.0, 1.0] if k == 2 else [-2.0, 0.0, 2.0]
    ev = torch.tensor([[cycle[i % k] for i in range(n)]] * b)
    return ldr, ev, ldr.pow(2.2)


@pytest.mark.parametrize("k", [2, 3])
def test_output_shapes_odd_sizes(k):
    net = HDRNet(num_exposures=k, **TINY)
    ldr, ev, lin = _window(k)
    out = net(Frames(ldr, lin, ev), flow_levels=True)
    assert out["hdr"].shape == (2, 3, 45, 70)
    assert out["missing"].shape == (2, k - 1, 3, 45, 70)
    assert out["warped"].shape == (2, k - 1, 2, 3, 45, 70)
    assert out["flow_ref_to"].shape == (2, 2 * k - 1, 2, 45, 70)
    assert len(out["flow_levels_ref_to"]) == 4
    assert (out["hdr"] >= 0).all() and torch.isfinite(out["hdr"]).all()


def test_forward_takes_a_frames_window():
    net = HDRNet(num_exposures=2, **TINY)
    ldr, ev, lin = _window(2)
    with pytest.raises(ValueError, match="^forward takes a Frames"):
        net(ldr)
    with pytest.raises(ValueError, match="^frames.ldr is None"):
        net(Frames(None, lin, ev))


def test_wrong_frame_count_and_small_frames_refused():
    net = HDRNet(num_exposures=2, **TINY)
    ldr, ev, lin = _window(3)
    with pytest.raises(ValueError, match="3 frames for 2 exposures"):
        net(Frames(ldr, lin, ev))
    ldr, ev, lin = _window(2, h=20, w=40)
    with pytest.raises(ValueError, match="at least 32"):
        net(Frames(ldr, lin, ev))


def test_zero_flow_warps_to_input():
    img = torch.rand(2, 3, 17, 23)
    assert torch.allclose(backward_warp(img, torch.zeros(2, 2, 17, 23)), img, atol=1e-5)


def test_integer_flow_shifts():
    img = torch.rand(1, 1, 10, 12)
    flow = torch.zeros(1, 2, 10, 12)
    flow[:, 0] = 2.0  # sample 2 px to the right
    out = backward_warp(img, flow)
    assert torch.allclose(out[..., :-2], img[..., 2:], atol=1e-5)


def test_resize_flow_scales_vectors():
    flow = torch.ones(1, 2, 9, 9)
    up = resize_flow(flow, (18, 18))
    assert torch.allclose(up, torch.full_like(up, 2.0))


def test_gradcheck_warp_and_occlusion():
    g = torch.Generator().manual_seed(1)
    img = torch.rand(1, 2, 6, 7, dtype=torch.float64, generator=g, requires_grad=True)
    # fractional flows keep bilinear sampling away from its kinks
    flow = (torch.rand(1, 2, 6, 7, dtype=torch.float64, generator=g) * 2 - 1 + 0.37)
    flow.requires_grad_(True)
    back = (torch.rand(1, 2, 6, 7, dtype=torch.float64, generator=g) * 2 - 1 + 0.21)
    back.requires_grad_(True)
    assert torch.autograd.gradcheck(backward_warp, (img, flow))
    assert torch.autograd.gradcheck(fb_inconsistency, (flow, back))
    assert torch.autograd.gradcheck(out_of_frame, (flow,))
    assert torch.autograd.gradcheck(occlusion_mask, (flow, back))


def _moving_square(shift: int = 4):
    """A square at x in [10, 20) in frame a moves right by ``shift`` px in frame b."""
    h, w = 32, 40
    fa = torch.zeros(1, 2, h, w)
    fb = torch.zeros(1, 2, h, w)
    fa[:, 0, 8:24, 10:20] = shift
    fb[:, 0, 8:24, 10 + shift:20 + shift] = -shift
    return fa, fb


def test_occlusion_mask_finds_disocclusion():
    fa, fb = _moving_square(4)
    occ = occlusion_mask(fa, fb)[0, 0]
    # background of a at x in [20, 24) is covered by the square in b
    assert (occ[8:24, 20:24] > 0.9).all()
    # the square itself and the far background are visible
    assert (occ[8:24, 10:20] < 0.1).all()
    assert (occ[:, 26:38] < 0.1).all()
    # moving right out of the frame
    flow = torch.zeros(1, 2, 8, 8)
    flow[:, 0, :, 6:] = 3.0
    oof = out_of_frame(flow)[0, 0]
    assert (oof[:, 6:] > 0.9).all() and (oof[:, :5] < 0.1).all()


@pytest.mark.parametrize("shape,size", [((1, 2, 7, 9), (28, 36)), ((2, 3, 5, 4), (10, 12)),
                                        ((1, 1, 4, 6), (12, 6))])
def test_upsampling_by_whole_factors_equals_interpolate(shape, size):
    x = torch.randn(*shape, generator=torch.Generator().manual_seed(0))
    ref = F.interpolate(x, size=size, mode="bilinear", align_corners=False)
    with torch.no_grad():  # the phase path (no autograd)
        fast = upsample_to(x, size)
    assert fast.shape == ref.shape and fast.is_contiguous()
    assert torch.allclose(fast, ref, atol=1e-6)
    x.requires_grad_(True)  # under autograd: interpolate, whose gradient flows
    upsample_to(x, size).sum().backward()
    assert x.grad is not None and torch.isfinite(x.grad).all()


@pytest.mark.parametrize("cut", [(0, 0), (3, 5)])
def test_occlusion_mask_on_the_flow_grid_matches_the_full_resolution_one(cut):
    """Flows upsampled from a 1/4 grid (as the flow CNN's are at 1080p): the tests' logits made
    on that grid and upsampled find the same disocclusion and out-of-frame regions, as sharply,
    as the tests at full resolution (edges within a pixel), and the warped image is the same."""
    s = 4
    fa, fb = _moving_square(2)  # on the grid: a 2-px shift is 8 px at full resolution
    fa[:, 0, :, 34:] = 1.5  # the right edge moves out of the frame
    size = (fa.shape[-2] * s, fa.shape[-1] * s)
    up_a, up_b = resize_flow(fa, size), resize_flow(fb, size)
    # a frame that is not a multiple of the grid (e.g. a tile): cut rows and columns off
    size = (size[0] - cut[0], size[1] - cut[1])
    up_a, up_b = up_a[..., : size[0], : size[1]], up_b[..., : size[0], : size[1]]
    img = torch.rand(1, 3, *size, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        warped, occ = warp_with_mask(img, up_a, up_b, scale=s)
        warped_full, occ_full = warp_with_mask(img, up_a, up_b)
    assert torch.allclose(warped, warped_full, atol=1e-5)
    assert ((occ > 0.5) != (occ_full > 0.5)).float().mean() < 0.025
    assert (occ - occ_full).abs().mean() < 0.025
    occ = occ[0, 0]
    assert (occ[40:88, 81:87] > 0.6).all()  # the background the square uncovers, 8 px wide
    assert (occ[40:88, 100:130] < 0.1).all() and (occ[:, :4] < 0.1).all()  # visible
    assert (occ[:, 140:] > 0.9).all()  # matches beyond the right edge


@pytest.mark.parametrize("size", [(64, 96), (61, 93)])
def test_the_grid_out_of_frame_test_finds_the_frame_edge_of_any_size(size):
    """A uniform 2.5-px motion to the right and down, on a frame that is or is not a multiple
    of the flow grid (a tile need not be): the grid's test flags the same last columns and rows
    as the full-resolution one, to the pixel."""
    flow = torch.full((1, 2, size[0] // 4 + 1, size[1] // 4 + 1), 2.5 / 4)
    full = resize_flow(flow, ((size[0] // 4 + 1) * 4, (size[1] // 4 + 1) * 4))
    full = full[..., : size[0], : size[1]].contiguous()
    img = torch.rand(1, 3, *size, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        _, occ = warp_with_mask(img, full, -full, scale=4)
        _, occ_full = warp_with_mask(img, full, -full)
    assert torch.equal(occ > 0.5, occ_full > 0.5)
    assert (occ[0, 0, :, -2:] > 0.5).all() and (occ[0, 0, :-4, :-4] < 0.1).all()


def test_a_brighter_neighbours_test_tolerates_flow_noise_not_occlusions():
    """The consistency test for a reference's brighter neighbours (:func:`fb_tolerance`) lets a
    1.5-px round-trip error of a noisy flow pass, which the strict test flags, and still finds
    a disocclusion; per row of a batch, at full resolution and on the flow grid alike."""
    fa, fb = _moving_square(4)
    tol = fb_tolerance(torch.tensor([True, False]))  # darker, brighter neighbours
    assert tol.flatten().tolist() == [1.0, BRIGHTER_TOLERANCE]
    img = torch.rand(2, 3, *fa.shape[-2:], generator=torch.Generator().manual_seed(0))
    for s in (1, 4):  # flows made on a grid of 1/s and upsampled (s px of motion per grid px)
        noisy = fb.clone()
        noisy[:, 0, :, 26:38] += 1.5 / s  # a region whose backward flow is 1.5 px off
        size = (fa.shape[-2] * s, fa.shape[-1] * s)
        ab, ba = (resize_flow(f, size).repeat(2, 1, 1, 1) for f in (fa, noisy))
        with torch.no_grad():
            _, occ = warp_with_mask(F.interpolate(img, size=size), ab, ba, scale=s, tolerance=tol)
        strict, loose = occ[0, 0], occ[1, 0]
        x = slice(26 * s + s, 38 * s - s)  # the noisy region, away from its edges
        assert (strict[:, x] > 0.9).all() and (loose[:, x] < 0.1).all(), s
        rows, cols = slice(8 * s + s, 24 * s - s), slice(20 * s + 1, 24 * s - 1)
        assert (loose[rows, cols] > 0.9).all(), s  # the disocclusion, found by both
        assert (strict[rows, cols] > 0.9).all(), s
    # a tolerance of 1 is the strict test itself
    assert torch.equal(occlusion_mask(fa, noisy, tolerance=torch.ones(1, 1, 1, 1)),
                       occlusion_mask(fa, noisy))


def test_warp_agreement_is_one_for_equal_warps_and_near_zero_for_a_ghost():
    a = torch.rand(2, 1, 3, 5, 6, generator=torch.Generator().manual_seed(0))
    same, ghost = warp_agreement(a, a), warp_agreement(a, a + 0.3)
    assert same.shape == (2, 1, 1, 5, 6) and torch.equal(same, torch.ones_like(same))
    assert (ghost < 1e-6).all()


def test_the_merge_takes_a_clipped_reference_from_the_refined_exposure_where_its_warps_disagree():
    """A bright reference clipped everywhere: its value must come from the darker candidates.
    Where one warped neighbour is a ghost (another radiance), neither warp is trusted and the
    merge follows the refined exposure, instead of averaging the ghost in."""
    net = tiny_net(2)
    h, w = 8, 8
    ref = torch.ones(1, 3, h, w)  # EV +1, clipped
    code = lambda x: CANONICAL.forward(torch.full((1, 1, 3, h, w), x))  # noqa: E731
    true, wrong = 3.0, 1.0  # radiance (EV-0 units) of the scene and of the ghost
    occ = torch.zeros(1, 1, 1, h, w)
    ev_ref, ev_k = torch.tensor([1.0]), torch.tensor([[-2.0]])
    with torch.no_grad():
        hdr = net.merge_candidates(ref, ev_ref, code(true / 4), code(true / 4), code(wrong / 4),
                                   occ, occ, ev_k, learned=False)
        agreed = net.merge_candidates(ref, ev_ref, code(true / 4), code(true / 4),
                                      code(true / 4), occ, occ, ev_k, learned=False)
    torch.testing.assert_close(agreed, torch.full_like(agreed, true), rtol=1e-3, atol=0)
    torch.testing.assert_close(hdr, torch.full_like(hdr, true), rtol=1e-3, atol=0)


def test_fill_occlusions_takes_the_visible_neighbour():
    a, b = torch.zeros(1, 3, 4, 4), torch.ones(1, 3, 4, 4)
    occ_a = torch.zeros(1, 1, 4, 4)
    occ_a[..., :2] = 1
    fa, fb = fill_occlusions(a, b, occ_a, torch.zeros_like(occ_a))
    assert torch.equal(fa[..., :2], b[..., :2]) and torch.equal(fa[..., 2:], a[..., 2:])
    assert torch.equal(fb, b)


def test_correlation_matches_definition():
    g = torch.Generator().manual_seed(0)
    f1, f2 = torch.randn(2, 5, 6, 7, generator=g), torch.randn(2, 5, 6, 7, generator=g)
    out = correlation(f1, f2, 2)
    p = F.pad(f2, (2, 2, 2, 2))
    dy, dx = 1, 3  # displacement (-1, +1)
    ref = (f1 * p[:, :, dy:dy + 6, dx:dx + 7]).mean(1)
    assert out.shape == (2, 25, 6, 7)
    assert torch.allclose(out[:, dy * 5 + dx], ref, atol=1e-6)


def _batch(k: int = 2, size: int = 64, b: int = 2):
    ldr, ev, lin = _window(k, b=b, h=size, w=size)
    g = torch.Generator().manual_seed(3)
    return {"ldr": ldr, "ev": ev, "lin": lin,
            "hdr": torch.rand(b, 3, size, size, generator=g) * 2,
            "oracle_lin": torch.rand(b, k - 1, 3, size, size, generator=g)}


def test_hdr_loss_gradient_reaches_flow_weights():
    # random weights everywhere: the flow heads' zero init would hide the earlier layers'
    # gradient for exactly the first step
    net = tiny_net().train()
    batch = _batch()
    out = net(Frames.of(batch))
    loss = HDRLoss(hdr=1.0, missing=0, ec_grad=0, ec_motion=0, et=0, flow=0)
    loss(out, batch, net)["loss"].backward()
    for name in ("features.dark.layers.0.0.weight", "features.bright.layers.0.0.weight",
                 "predict16.weight", "combine2.predict.weight"):
        grad = dict(net.flow_net.named_parameters())[name].grad
        assert grad is not None and grad.abs().sum() > 0, name


def test_ablations_change_the_output_and_leave_the_network_alone():
    net = HDRNet(**TINY)
    for p in net.parameters():
        torch.nn.init.normal_(p, std=0.05)
    batch = _batch()
    before = {k: v.clone() for k, v in net.state_dict().items()}
    config = dict(net.config)
    with torch.no_grad():
        full = net(Frames.of(batch))["hdr"]
        for ablation in (Ablation(refinement=False), Ablation(learned_merge=False),
                         Ablation(occlusion_fixing=False), Ablation(sharp_warp=False)):
            assert not torch.allclose(full, net(Frames.of(batch), ablation=ablation)["hdr"])
        coarse = net(Frames.of(batch), scales=Scales(2, 2))["hdr"]
        assert coarse.shape == full.shape and not torch.allclose(full, coarse)
        # nothing of the network changed: the same call gives the same output
        torch.testing.assert_close(net(Frames.of(batch))["hdr"], full, rtol=0, atol=0)
    assert net.config == config and net.flow_scale == 1 and net.refine.scale == 2
    for name in ("flow_scale", "unseen_fill", "refinement", "occlusion_fixing"):
        with pytest.raises(AttributeError):  # configuration is read-only
            setattr(net, name, 4)
    assert all(torch.equal(v, before[k]) for k, v in net.state_dict().items())


def test_a_configured_off_part_stays_off():
    """An Ablation switches parts off, never on: a network built without occlusion fixing
    gives the same output with the default Ablation() (all parts on)."""
    net = HDRNet(**TINY, occlusion_fixing=False)
    batch = _batch()
    with torch.no_grad():
        a = net(Frames.of(batch))["hdr"]
        b = net(Frames.of(batch), ablation=Ablation(occlusion_fixing=True))["hdr"]
        c = net(Frames.of(batch), ablation=Ablation(occlusion_fixing=False))["hdr"]
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    torch.testing.assert_close(a, c, rtol=0, atol=0)


@pytest.mark.parametrize("k", [2, 3])
def test_given_flows_equal_the_computed_ones(k):
    """forward(frames, flows) with the flows forward computes itself gives its output: the
    streaming reconstructor's path and the batch path are one graph (the reference is the
    bright exposure here, so the unseen fill runs)."""
    net = HDRNet(num_exposures=k, **TINY)
    for p in net.parameters():
        torch.nn.init.normal_(p, std=0.05)
    frames = Frames.of(_batch(k))
    with torch.no_grad():
        flows, _ = net.window_flows(frames)
        own = net(frames)
        given = net(frames, flows)
        # per-frame tuples, as the stream passes them, give the same result; without the
        # intermediate results nothing is stacked, and the caller's tensors stay as they were
        per_frame = Frames(tuple(x.clone() for x in frames.ldr.unbind(1)),
                           tuple(x.clone() for x in frames.lin.unbind(1)), frames.ev)
        split = Flows(tuple(x.clone() for x in flows.ref_to.unbind(1)),
                      tuple(x.clone() for x in flows.to_ref.unbind(1)), flows.between,
                      flows.motion)
        tupled = net(per_frame, split)["hdr"]
        streamed = net(per_frame, split, intermediates=False)["hdr"]
    for key in ("hdr", "missing", "flow_ref_to"):
        torch.testing.assert_close(own[key], given[key], rtol=0, atol=0)
    torch.testing.assert_close(own["hdr"], tupled, rtol=0, atol=0)
    torch.testing.assert_close(own["hdr"], streamed, rtol=0, atol=0)
    for mine, theirs in ((per_frame.lin, frames.lin), (split.ref_to, flows.ref_to),
                         (split.to_ref, flows.to_ref)):
        torch.testing.assert_close(torch.stack(mine, 1), theirs, rtol=0, atol=0)
    with pytest.raises(ValueError, match="flow_levels"):
        net(frames, flows, flow_levels=True)


def test_tiny_overfit():
    """One fixed batch of two synthetic windows, 40 Adam steps: the loss must fall below 70 % of
    its start (measured: 0.104 -> 0.053). At initialisation the heads output their hand-made
    priors exactly (zero-initialised last layers) and the flow is zero (without the local
    search, which finds flow with no weights: with it the loss starts at 0.064), so any fall
    comes from learned weights; the batch is fixed and noiseless in time, so the curve is deterministic and
    a 30 % margin is far outside step-to-step jitter, yet reached in ~3 s on one core."""
    from torch.utils.data import default_collate

    from hdrnet.data.datasets import SyntheticHDRVideoDataset

    torch.manual_seed(0)
    ds = SyntheticHDRVideoDataset(2, size=64, seed=5)
    batch = default_collate([ds[0], ds[1]])
    net = HDRNet(**TINY, local_search=False)
    loss_fn = HDRLoss(ec_motion=0, flow=0)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    losses = []
    for _ in range(40):
        out = net(Frames.of(batch))
        loss = loss_fn(out, batch, net)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.7 * losses[0], losses


def test_frozen_parts_stay_as_loaded_and_leave_the_optimiser():
    from torch.utils.data import default_collate

    from hdrnet.data import SyntheticHDRVideoDataset
    from hdrnet.module import FREEZABLE, HDRVideoModule

    net = tiny_net().train()
    module = HDRVideoModule(net, frozen=["flow_net"])
    opt = module.configure_optimizers()
    trained = {id(p) for group in opt.param_groups for p in group["params"]}
    assert trained == {id(p) for n, p in net.named_parameters() if not n.startswith("flow_net.")}
    before = {n: p.detach().clone() for n, p in net.named_parameters()}
    ds = SyntheticHDRVideoDataset(2, size=(48, 64), exposures=(-2.0, 1.0), seed=3)
    batch = default_collate([ds[0], ds[1]])
    loss = HDRLoss()
    out = net(Frames.of(batch), flow_levels=loss.needs_flow_levels)
    assert not out["flow_ref_to"].requires_grad  # no autograd graph through the flows
    loss(out, batch, net)["loss"].backward()
    opt.step()
    assert all(p.grad is None for p in net.flow_net.parameters())
    changed = {n for n, p in net.named_parameters() if not torch.equal(p, before[n])}
    assert changed and not any(n.startswith("flow_net.") for n in changed)
    assert any(n.startswith("merge.") for n in changed)
    with pytest.raises(ValueError, match="unknown parts"):
        HDRVideoModule(tiny_net(), frozen=["cnn"])
    with pytest.raises(ValueError, match="leaves nothing to train"):
        HDRVideoModule(tiny_net(), frozen=list(FREEZABLE))


def test_transfer_matching_carries_flow_and_refinement_over(tmp_path):
    from hdrnet.inference import save_weights
    from hdrnet.module import transfer_matching

    src = tiny_net(2)
    path = save_weights(src, tmp_path / "two.pt")
    dst = HDRNet(num_exposures=3, **TINY)
    copied = transfer_matching(dst, str(path))
    assert any(k.startswith("flow_net.") for k in copied)
    assert any(k.startswith("refine.") for k in copied)
    assert torch.equal(dst.flow_net.context[0].weight, src.flow_net.context[0].weight)
    assert dst.merge.net.enc0[0].weight.shape != src.merge.net.enc0[0].weight.shape


def test_ec_motion_moves_l_not_the_flow_cnn():
    """The E_c motion term measures motion with the flow CNN; it must not train the CNN to
    report none (its gradient reaches the refinement head only)."""
    torch.manual_seed(0)
    net = HDRNet(**TINY).train()
    # small but input-dependent flows (consistent, so not all occluded); random heads
    for head in (net.flow_net.predict16, net.flow_net.predict8,
                 net.flow_net.combine4.predict, net.flow_net.combine2.predict):
        torch.nn.init.normal_(head.weight, std=1e-2)
    for p in [*net.refine.parameters(), *net.merge.parameters()]:
        torch.nn.init.normal_(p, std=0.05)
    batch = _batch()
    out = net(Frames.of(batch))
    loss = HDRLoss(hdr=0, missing=0, ec_grad=0, ec_motion=1.0, et=0, flow=0)
    loss(out, batch, net)["loss"].backward()
    refine_grad = sum(p.grad.abs().sum() for p in net.refine.parameters() if p.grad is not None)
    assert refine_grad > 0
    # with the main forward's flows detached, nothing reaches the flow CNN at all
    net.zero_grad()
    with torch.no_grad():
        flows, _ = net.window_flows(Frames.of(batch))
    out = net(Frames.of(batch), flows)
    loss(out, batch, net)["loss"].backward()
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in net.flow_net.parameters())
    assert sum(p.grad.abs().sum() for p in net.refine.parameters() if p.grad is not None) > 0


def test_oracle_merge_trains_the_merge_head_alone_on_the_true_exposures():
    from torch.utils.data import default_collate

    from hdrnet.data import SyntheticHDRVideoDataset
    from hdrnet.metrics import hdr_metrics
    from hdrnet.models.candidates import merge_true_exposures
    from hdrnet.module import HDRVideoModule

    net = tiny_net().train()
    module = HDRVideoModule(net, oracle_merge=True)
    assert module.frozen == ["flow_net", "refine"]
    opt = module.configure_optimizers()
    assert {id(p) for g in opt.param_groups for p in g["params"]} == {
        id(p) for p in net.merge.parameters()}
    ds = SyntheticHDRVideoDataset(2, size=(48, 64), exposures=(-2.0, 1.0), seed=3)
    batch = default_collate([ds[0], ds[1]])
    c = batch["ev"].shape[1] // 2
    # the step's loss is the HDR term of the merge of the true exposures, nothing else
    hdr = merge_true_exposures(net.merge, batch["lin"][:, c], batch["ev"][:, c],
                               batch["oracle_lin"], batch["oracle_ev"])
    expected = module.loss.weighted(module.loss.hdr_terms(hdr, batch))["loss"]
    loss = module.training_step(batch, 0)
    assert torch.allclose(loss, expected)
    before = {n: p.detach().clone() for n, p in net.named_parameters()}
    loss.backward()
    opt.step()
    changed = {n for n, p in net.named_parameters() if not torch.equal(p, before[n])}
    assert changed and all(n.startswith("merge.") for n in changed)
    # the true exposures given, the prior alone (a hat-weighted merge) is close to the truth
    prior = merge_true_exposures(net.merge, batch["lin"][:, c], batch["ev"][:, c],
                                 batch["oracle_lin"], batch["oracle_ev"], learned=False)
    assert hdr_metrics(prior, batch["hdr"], batch["ev"].amin(1))["psnr_t"].min() > 35.0
    with pytest.raises(ValueError, match="no true missing exposures"):
        module.training_step({k: v for k, v in batch.items() if k != "oracle_lin"}, 0)
    with pytest.raises(ValueError, match="leaves nothing to train"):
        HDRVideoModule(tiny_net(), oracle_merge=True, frozen=["merge"])


def test_psnr_l_brightest_weights_leave_out_the_pixels_they_zero():
    """Weights of one are the plain score; a zero weight drops its pixel's error (here the only
    wrong pixel among the brightest, so the rest score the floor)."""
    from hdrnet.metrics import psnr_l_brightest

    target = torch.linspace(0.0, 1.0, 100).view(1, 1, 10, 10).expand(1, 3, 10, 10).contiguous()
    pred = target.clone()
    pred[..., 9, 9] = 0.5  # the brightest pixel, wrong
    plain = psnr_l_brightest(pred, target, 0.0)
    torch.testing.assert_close(psnr_l_brightest(pred, target, 0.0, weight=torch.ones(1, 1, 10, 10)),
                               plain)
    weight = torch.ones(1, 1, 10, 10)
    weight[..., 9, 9] = 0.0
    assert psnr_l_brightest(pred, target, 0.0, weight=weight) > plain + 30
