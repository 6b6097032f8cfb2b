"""Flow hypotheses (the flow CNN at two resolutions, chosen per pixel by matching error)."""

from __future__ import annotations

import pytest
import torch
from conftest import tiny_net

from hdrnet.models.hypotheses import (
    _box,
    _box_many,
    densify,
    match_error,
    propagate,
    refine_flows,
    select_flows,
)
from hdrnet.models.inputs import Ablation, Frames
from hdrnet.models.network import HDRNet, match_gains
from hdrnet.models.warp import backward_warp


def _pair(shift: int, size: int = 64, seed: int = 0) -> torch.Tensor:
    """Frames a, b stacked (2, 3, H, W): b is a textured image, a the same moved by ``shift``
    px to the right, so the flow a->b is (-shift, 0) and b->a is (+shift, 0) inside."""
    g = torch.Generator().manual_seed(seed)
    tex = torch.rand(1, 3, size, size + shift, generator=g)
    b = tex[..., shift:]
    a = tex[..., :-shift]
    return torch.cat([a, b], 0)


def _uniform(flow_x: float, rows: int, size: int) -> torch.Tensor:
    f = torch.zeros(rows, 2, size, size)
    f[:, 0] = flow_x
    return f


def test_match_error_is_zero_for_the_true_flow_and_large_for_a_wrong_one() -> None:
    imgs = _pair(6)
    a, b = imgs[:1], imgs[1:]
    right = match_error(a, b, _uniform(-6.0, 1, 64))[..., 12:-12, 12:-12]
    wrong = match_error(a, b, _uniform(0.0, 1, 64))[..., 12:-12, 12:-12]
    assert float(right.max()) < 1e-5
    assert float(wrong.min()) > 0.1


def test_selection_keeps_the_matching_hypothesis_per_row_and_pixel() -> None:
    imgs = _pair(6)
    true = torch.cat([_uniform(-6.0, 1, 64), _uniform(6.0, 1, 64)])
    zero = torch.zeros_like(true)
    for order in ([zero, true], [true, zero]):
        got = select_flows(imgs, order)
        inner = (..., slice(12, -12), slice(12, -12))  # away from the out-of-frame border
        assert torch.equal(got[inner], true[inner]), order[0] is zero


def test_ties_keep_the_first_hypothesis() -> None:
    flat = torch.full((2, 3, 32, 32), 0.5)  # nothing to match: every flow is as good
    first, second = torch.zeros(2, 2, 32, 32), torch.full((2, 2, 32, 32), 3.0)
    assert torch.equal(select_flows(flat, [first, second]), first)
    assert select_flows(flat, [first]) is first


def test_network_runs_with_and_without_the_coarse_hypothesis() -> None:
    net = tiny_net()
    assert net.coarse_hypothesis  # on by default, and for weights saved before it existed
    g = torch.Generator().manual_seed(1)
    ldr = torch.rand(1, 3, 3, 64, 64, generator=g)
    frames = Frames(ldr, ldr ** 2.2, torch.tensor([[1.0, -2.0, 1.0]]))
    with torch.no_grad():
        on = net(frames)["flow_ref_to"]
        off = net(frames, ablation=Ablation(coarse_hypothesis=False))["flow_ref_to"]
        off_net = HDRNet(**{**net.config, "coarse_hypothesis": False})
        off_net.load_state_dict(net.state_dict())
        off_cfg = off_net.eval()(frames)["flow_ref_to"]
    torch.testing.assert_close(off, off_cfg)
    assert not torch.equal(on, off)  # random weights: the coarse CNN's flow wins somewhere


def test_the_unseen_fills_neighbour_flow_runs_the_coarse_hypothesis_too() -> None:
    """The flow between the two same-exposure neighbours spans twice the per-frame motion: it
    runs the CNN at both resolutions, and the ablation switches the coarse one off there too."""
    from hdrnet.models.unseen import NEIGHBOUR_SEARCH_ROUNDS

    net = tiny_net()
    g = torch.Generator().manual_seed(6)
    lin = torch.rand(2, 1, 3, 64, 64, generator=g)
    ev = torch.tensor([[-2.0], [-2.0]])
    pair = (lin[0], ev[0], lin[0], lin[1], ev[1], lin[1])
    with torch.no_grad():
        on = net.between_flows(*pair)[0]
        off = net.between_flows(*pair, ablation=Ablation(coarse_hypothesis=False))[0]
        one_pass = net.pair_flows(*pair, ablation=Ablation(coarse_hypothesis=False, densify=False),
                                  rounds=NEIGHBOUR_SEARCH_ROUNDS)[0]
    assert torch.equal(off, one_pass)
    assert not torch.equal(on, off)  # random weights: the coarse CNN's flow wins somewhere


def test_without_the_coarse_hypothesis_the_flow_is_interpolated_once() -> None:
    """Switched off (and the local search, which works on the CNN's input grid), pair_flows
    is the flow CNN's last level resized straight to the frame, at every flow scale."""
    from hdrnet.models.layers import crop_to
    from hdrnet.models.warp import resize_flow

    net = tiny_net()
    g = torch.Generator().manual_seed(2)
    lin = torch.rand(2, 1, 3, 37, 53, generator=g)
    ev = torch.tensor([[1.0], [-2.0]])
    with torch.no_grad():
        for scale in (1, 2):
            f_ab, _, _ = net.pair_flows(lin[0], ev[0], lin[0], lin[1], ev[1], lin[1],
                                        flow_scale=scale,
                                        ablation=Ablation(coarse_hypothesis=False,
                                                          local_search=False))
            gains = match_gains(ev[0], ev[1])
            small = torch.cat([net.flow_image(lin[i], lin[i], gains[i], scale) for i in (0, 1)])
            last = net._flow_pyramid(small, torch.tensor([False, True]))[-1]
            padded = (small.shape[-2] * scale, small.shape[-1] * scale)
            want = crop_to(resize_flow(last, padded), (37, 53))[:1]
            torch.testing.assert_close(f_ab, want)


def _shifted_pair(dx: float, size: int = 48, seed: int = 3) -> torch.Tensor:
    """A smooth texture and the same sampled dx px to the right: (2, 3, H, W), flow a->b is
    (dx, 0) and b->a (-dx, 0) away from the borders."""
    g = torch.Generator().manual_seed(seed)
    coarse = torch.rand(1, 3, size // 4, size // 4, generator=g)
    b = torch.nn.functional.interpolate(coarse, size=(size, size), mode="bicubic",
                                        align_corners=False).clamp(0, 1)
    a = backward_warp(b, _uniform(dx, 1, size))
    return torch.cat([a, b], 0)


def test_local_search_recovers_a_small_residual_to_sub_pixel() -> None:
    imgs = _shifted_pair(2.3)
    true = torch.cat([_uniform(2.3, 1, 48), _uniform(-2.3, 1, 48)])
    start = torch.cat([_uniform(0.5, 1, 48), _uniform(-0.5, 1, 48)])  # 1.8 px off
    got = refine_flows(imgs, start)
    inner = (..., slice(10, -10), slice(10, -10))
    before = (start - true)[inner].norm(dim=1).mean()  # end-point error, px
    after = (got - true)[inner].norm(dim=1).mean()
    assert float(before) > 1.7 and float(after) < 0.25, (float(before), float(after))


def test_local_search_lowers_the_matching_error_from_a_bad_start() -> None:
    imgs = _shifted_pair(1.7)
    b = imgs.shape[0] // 2
    other = torch.cat([imgs[b:], imgs[:b]])
    start = torch.zeros(2, 2, 48, 48)  # 1.7 px off, and 1.7 px too far for one round
    got = refine_flows(imgs, start)
    inner = (..., slice(8, -8), slice(8, -8))
    before = match_error(imgs, other, start)[inner].mean()
    after = match_error(imgs, other, got)[inner].mean()
    assert float(after) < 0.5 * float(before), (float(before), float(after))


def test_local_search_keeps_the_flow_where_nothing_can_be_matched() -> None:
    flat = torch.full((2, 3, 32, 32), 0.9)  # clipped or flat: every shift matches as well
    flow = torch.full((2, 2, 32, 32), 1.25)
    # to float rounding: a bilinear warp of a flat image is flat within 6e-8
    torch.testing.assert_close(refine_flows(flat, flow), flow, rtol=0.0, atol=1e-4)


def test_the_local_search_can_be_switched_off() -> None:
    net = tiny_net()
    assert net.local_search  # on by default, and for weights saved before it existed
    g = torch.Generator().manual_seed(2)
    lin = torch.rand(2, 1, 3, 64, 64, generator=g)
    ev = torch.tensor([[-2.0], [1.0]])
    with torch.no_grad():
        on = net.pair_flows(lin[0], ev[0], lin[0], lin[1], ev[1], lin[1])[0]
        off = net.pair_flows(lin[0], ev[0], lin[0], lin[1], ev[1], lin[1],
                             ablation=Ablation(local_search=False))[0]
        off_net = HDRNet(**{**net.config, "local_search": False})
        off_net.load_state_dict(net.state_dict())
        assert torch.equal(off, off_net.pair_flows(lin[0], ev[0], lin[0], lin[1], ev[1],
                                                   lin[1])[0])
    assert not torch.equal(on, off)


def test_densify_averages_by_confidence_and_keeps_what_nothing_outweighs() -> None:
    flow = torch.zeros(1, 2, 20, 20)
    flow[:, 0, :, :10] = 3.0
    conf = torch.zeros(1, 1, 20, 20)
    conf[..., :, 5] = 1.0  # only one column, inside the 3-px region, is sure of itself
    out = densify(flow, conf, radius=2)
    assert torch.equal(out[..., :, 3:8], torch.full_like(out[..., :, 3:8], 0.0).index_fill_(
        1, torch.tensor([0]), 3.0))  # every box holding the column takes its flow
    assert torch.equal(out[..., :, 8:], flow[..., :, 8:])  # no confidence in the box: kept


def test_search_with_densification_fills_a_flat_region_from_the_texture_around_it() -> None:
    """A flat square inside a textured frame: block matching cannot tell its flow, so a wrong
    start stays wrong there without densification; with it the square takes the confident flow
    of the texture around it, and the textured region's (right) flow stays."""
    g = torch.Generator().manual_seed(5)
    coarse = torch.rand(1, 3, 12, 12, generator=g)
    b = torch.nn.functional.interpolate(coarse, size=(48, 48), mode="bicubic",
                                        align_corners=False).clamp(0, 1)
    b[..., 18:30, 18:30] = 0.5  # flat in b and (moved 2 px) in a
    a = backward_warp(b, _uniform(2.0, 1, 48))
    imgs = torch.cat([a, b])
    flow = torch.cat([_uniform(2.0, 1, 48), _uniform(-2.0, 1, 48)])
    flow[:1, 0, 20:26, 20:26] = -3.0  # 5 px wrong, and no shift can tell inside the square
    square = (slice(0, 1), 0, slice(21, 25), slice(21, 25))
    plain = refine_flows(imgs, flow, dense=0, variational=False)  # densification alone
    assert float((plain[square] - 2.0).abs().mean()) > 4.0
    dense = refine_flows(imgs, flow, variational=False)
    assert float((dense[square] - 2.0).abs().mean()) < 2.0
    ring = (slice(0, 1), slice(None), slice(6, 12), slice(8, 40))  # textured, right already
    torch.testing.assert_close(dense[ring], flow[ring], rtol=0.0, atol=0.05)


def test_refine_flows_without_densification_is_the_plain_search() -> None:
    imgs = _shifted_pair(1.7)
    start = torch.zeros(2, 2, 48, 48)
    plain = refine_flows(imgs, start, dense=0)
    assert not torch.equal(plain, refine_flows(imgs, start))
    again = refine_flows(imgs, start, rounds=0, dense=0, variational=False)
    assert torch.equal(again, start)


@pytest.mark.parametrize("shift,size,levels", [(8.0, 96, 1), (14.0, 128, 2)])
def test_each_coarse_search_level_reaches_further(shift: float, size: int, levels: int) -> None:
    """From a zero start, a shift beyond what the search finds with one level less (its first
    rounds see no better shift nearby: 8 px on the grid itself, 7 px on the grid halved) is
    found with one more (4 px on the grid halved, 3.5 px on the grid quartered). Without
    propagation, which spreads what a few pixels near the edges find (the level's reach alone
    is tested)."""
    imgs = _shifted_pair(shift, size=size)
    true = torch.cat([_uniform(shift, 1, size), _uniform(-shift, 1, size)])
    start = torch.zeros(2, 2, size, size)
    inner = (..., slice(size // 4, -(size // 4)), slice(size // 4, -(size // 4)))
    fewer = refine_flows(imgs, start, levels=levels - 1, steps=())
    more = refine_flows(imgs, start, levels=levels, steps=())
    assert float((fewer - true)[inner].norm(dim=1).mean()) > 4.0
    assert float((more - true)[inner].norm(dim=1).mean()) < 0.2


def test_the_search_box_filter_equals_the_padded_box() -> None:
    """The running-sum box filter (edge windows from the edge sample, no padded copy) against
    the replicate-padded average pooling, on grids from too small for the edge formulas up."""
    g = torch.Generator().manual_seed(0)
    for shape, radius in [((2, 25, 30, 41), 4), ((1, 1, 10, 10), 4), ((1, 3, 9, 20), 4),
                          ((2, 2, 17, 13), 2), ((1, 1, 6, 6), 1)]:
        x = torch.rand(*shape, generator=g)
        assert torch.allclose(_box_many(x, radius), _box(x, radius), atol=1e-6)
        assert torch.allclose(_box_many(x, radius, 0.5), 0.5 * _box(x, radius), atol=1e-6)


def test_densify_stays_within_the_flows_it_averages() -> None:
    """Near-zero confidence beside a confident stretch of the same rows: the weighted average
    stays a convex combination of the box's flows (float32 running sums made flows of
    thousands of pixels from ones of at most 250 there)."""
    g = torch.Generator().manual_seed(0)
    confidence = torch.rand(2, 1, 136, 240, generator=g) * 300
    confidence[..., :, 120:] = torch.rand(2, 1, 136, 120, generator=g) * 1e-7
    confidence[..., 60:, :] = torch.rand(2, 1, 76, 240, generator=g) * 1e-7
    flow = torch.randn(2, 2, 136, 240, generator=g) * 50
    out = densify(flow, confidence)
    assert float(out.abs().max()) <= float(flow.abs().max()) + 1e-3


def test_propagation_spreads_a_matching_flow_into_a_region_the_search_missed() -> None:
    """The true flow on the left half, a wrong one (far beyond any search round) on the right:
    each step hands the pixels one step right of the true region its flow, since it matches
    better there, so after steps 16, 8, 4, 2 the true flow reaches 30 px into the wrong half;
    pixels left of it keep theirs (nothing to their right matches better)."""
    imgs = _pair(6)
    a, b = imgs[:1], imgs[1:]
    true = _uniform(-6.0, 1, 64)
    flow = true.clone()
    flow[..., 32:] = 9.0
    out = propagate(a, b, flow, steps=(16, 8, 4, 2))
    rows = slice(12, -12)
    assert torch.equal(out[..., rows, :60], true[..., rows, :60])
    assert not torch.equal(out[..., rows, 60:], true[..., rows, 60:])
    # a single step of 4 reaches 4 px: the columns beyond keep the wrong flow
    one = propagate(a, b, flow, steps=(4,))
    assert torch.equal(one[..., rows, :36], true[..., rows, :36])
    assert torch.equal(one[..., rows, 36:], flow[..., rows, 36:])


def test_propagation_keeps_the_flow_where_nothing_matches_better() -> None:
    flat = torch.full((1, 3, 40, 40), 0.5)  # every flow matches as well: ties keep the own
    g = torch.Generator().manual_seed(1)
    flow = torch.randn(1, 2, 40, 40, generator=g)
    assert torch.equal(propagate(flat, flat, flow), flow)
    # and steps as long as the grid are left out, not padded past it
    small = torch.rand(1, 3, 12, 12, generator=g)
    assert propagate(small, small, torch.zeros(1, 2, 12, 12), steps=(16, 2)).shape == (1, 2, 12, 12)


def test_refine_flows_without_propagation_is_the_search_before_it() -> None:
    g = torch.Generator().manual_seed(4)
    imgs = torch.rand(2, 3, 64, 64, generator=g)
    start = torch.randn(2, 2, 64, 64, generator=g) * 3
    on, off = refine_flows(imgs, start), refine_flows(imgs, start, steps=())
    assert not torch.equal(on, off)
    _assert_the_ablation_changes_pair_flows(imgs, Ablation(propagation=False))


def _assert_the_ablation_changes_pair_flows(imgs: torch.Tensor, ablation: Ablation) -> None:
    """The network's ``ablation`` switches its part off in ``pair_flows`` of the pair ``imgs``."""
    net = tiny_net()
    lin = imgs[:, None]
    ev = torch.tensor([[-2.0], [1.0]])
    with torch.no_grad():
        full = net.pair_flows(lin[0], ev[0], lin[0], lin[1], ev[1], lin[1])[0]
        ablated = net.pair_flows(lin[0], ev[0], lin[0], lin[1], ev[1], lin[1], ablation=ablation)[0]
    assert not torch.equal(full, ablated)


def test_the_finest_grids_search_one_pixel_around_what_the_coarser_ones_found(monkeypatch) -> None:
    """Coarse to fine over four grids: the two coarsest try every shift within ±2 px, the two
    finest within ±1 px; a search on one grid alone (its coarsest) keeps ±2."""
    import hdrnet.models.hypotheses as hypotheses

    reach: dict[int, set[int]] = {}
    inner = hypotheses._search_round

    def recording(src, other, flow, search, radius):
        reach.setdefault(src.shape[-1], set()).add(search)
        return inner(src, other, flow, search, radius)

    monkeypatch.setattr(hypotheses, "_search_round", recording)
    imgs = torch.rand(2, 3, 256, 256, generator=torch.Generator().manual_seed(0))
    refine_flows(imgs, torch.zeros(2, 2, 256, 256), dense=1, steps=())
    assert reach == {256: {1}, 128: {1}, 64: {2}, 32: {2}}
    reach.clear()
    refine_flows(imgs, torch.zeros(2, 2, 256, 256), dense=0, levels=0)
    assert reach == {256: {2}}


def test_the_variational_refinement_smooths_a_noisy_flow_towards_the_true_one() -> None:
    """A smooth texture moved by a sub-pixel shift, and a flow with independent per-pixel
    noise around it: the refinement brings the end-point error down, and on a flat image
    (no data term) a constant flow stays as it is."""
    from hdrnet.models.hypotheses import variational_refine

    imgs = _shifted_pair(1.3, size=64)
    true = torch.cat([_uniform(1.3, 1, 64), _uniform(-1.3, 1, 64)])
    noisy = true + 0.4 * torch.randn(true.shape, generator=torch.Generator().manual_seed(0))
    other = torch.cat([imgs[1:], imgs[:1]])
    got = variational_refine(imgs, other, noisy)
    inner = (..., slice(12, -12), slice(12, -12))
    before = (noisy - true)[inner].norm(dim=1).mean()
    after = (got - true)[inner].norm(dim=1).mean()
    assert float(after) < 0.5 * float(before), (float(before), float(after))
    flat = torch.full((2, 3, 32, 32), 0.4)
    const = torch.full((2, 2, 32, 32), 0.75)
    torch.testing.assert_close(variational_refine(flat, flat, const), const)


def test_the_search_keeps_its_variational_refinement_only_where_it_matches_better() -> None:
    from hdrnet.models.hypotheses import variational_refine

    g = torch.Generator().manual_seed(7)
    imgs = torch.rand(2, 3, 64, 64, generator=g)
    start = torch.randn(2, 2, 64, 64, generator=g)
    on, off = refine_flows(imgs, start), refine_flows(imgs, start, variational=False)
    other = torch.cat([imgs[1:], imgs[:1]])
    smooth = variational_refine(imgs, other, off)
    # every pixel has the search's flow or the refined one (to float rounding), and both occur
    took_smooth = (on - smooth).abs().amax(1) < 1e-4
    took_search = (on - off).abs().amax(1) < 1e-4
    assert bool((took_smooth | took_search).all())
    assert bool((took_smooth & ~took_search).any()) and bool((took_search & ~took_smooth).any())
    _assert_the_ablation_changes_pair_flows(imgs, Ablation(variational=False))


def test_the_variational_smoothness_pulls_little_across_an_image_edge() -> None:
    from hdrnet.models.hypotheses import _neighbour_weights

    img = torch.zeros(1, 3, 8, 8)
    img[..., 4:] = 0.8  # a vertical edge between columns 3 and 4
    up, down, left, right = _neighbour_weights(img, 0.05)
    torch.testing.assert_close(up + down + left + right, torch.ones(1, 1, 8, 8))
    assert float(right[0, 0, 3, 3]) < 1e-3 and float(left[0, 0, 3, 4]) < 1e-3  # across the edge
    assert abs(float(up[0, 0, 3, 3]) - 1 / 3) < 1e-3  # along it: the other three share
    torch.testing.assert_close(up[0, 0, 3, 1], torch.tensor(0.25))  # flat: the plain mean


def test_the_finer_grid_mends_a_sub_pixel_error_the_coarse_grid_left() -> None:
    """A coarse grid's flow, upsampled onto the grid twice as fine, is 0.6 px off there: the
    finer grid's round and variational step bring it within a quarter pixel, and gradients
    pass to the flow it started from unchanged."""
    from hdrnet.models.hypotheses import refine_on_finer_grid

    imgs = _shifted_pair(2.3, size=64)
    true = torch.cat([_uniform(2.3, 1, 64), _uniform(-2.3, 1, 64)])
    start = (true + torch.cat([_uniform(0.6, 1, 64), _uniform(-0.6, 1, 64)])).requires_grad_()
    got = refine_on_finer_grid(imgs, start)
    inner = (..., slice(12, -12), slice(12, -12))
    before = (start.detach() - true)[inner].norm(dim=1).mean()
    after = (got.detach() - true)[inner].norm(dim=1).mean()
    assert float(before) > 0.55 and float(after) < 0.25, (float(before), float(after))
    got.sum().backward()
    assert torch.equal(start.grad, torch.ones_like(start))


def test_only_large_frames_end_the_search_on_the_finer_grid() -> None:
    """The finer grid runs where the flow grid is FINER_GRID_MIN_SCALE or more times coarser
    than the frame, with the search on and not switched off; its images are the grid's at
    twice the resolution (their 2x2 means are the grid's), and a pair's flows come back on it
    (on_grid) as the stream caches them, equal to the flows made from those images."""
    from hdrnet.models.hypotheses import FINER_GRID_MIN_SCALE
    from hdrnet.models.layers import downsample

    net = tiny_net()
    s = FINER_GRID_MIN_SCALE
    assert [net.refines_finer(f) for f in (1, 2, s, 2 * s)] == [False, False, True, True]
    assert not net.refines_finer(s, Ablation(finer_grid=False))
    assert not net.refines_finer(s, Ablation(local_search=False))
    g = torch.Generator().manual_seed(4)
    lin = torch.rand(2, 1, 3, 100, 140, generator=g)
    ev = torch.tensor([[1.0], [-2.0]])
    gains = match_gains(ev[0], ev[1])
    coarse = net.flow_image(lin[0], lin[0], gains[0], s)
    fine = net.flow_image(lin[0], lin[0], gains[0], s, finer=True)
    assert fine.shape[-2:] == (2 * coarse.shape[-2], 2 * coarse.shape[-1])
    torch.testing.assert_close(downsample(fine, 2), coarse)
    with torch.no_grad():
        args = (lin[0], ev[0], lin[0], lin[1], ev[1], lin[1])
        images = tuple(net.flow_image(lin[i], lin[i], gains[i], s, finer=True) for i in (0, 1))
        on_grid, _, _ = net.pair_flows(*args, flow_scale=s, on_grid=True, images=images)
        full, _, _ = net.pair_flows(*args, flow_scale=s)
        off, _, _ = net.pair_flows(*args, flow_scale=s, ablation=Ablation(finer_grid=False))
    assert on_grid.shape[-2:] == fine.shape[-2:]
    torch.testing.assert_close(net.flow_to_frame(on_grid, (100, 140), s), full)
    assert not torch.equal(full, off)
