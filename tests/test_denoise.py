"""The merged HDR's noise filter (hdrnet/models/denoise.py) and the merge prior's exposure weight."""

import math

import pytest
import torch
import torch.nn.functional as F
from conftest import tiny_net

from hdrnet.models.denoise import _IMMERKAER, denoise_hdr, noise_levels, pixel_noise
from hdrnet.models.inputs import Ablation, Frames
from hdrnet.models.network import CANONICAL
from hdrnet.photometry import mu_law, mu_law_inverse


def _noisy(level: float, size=(96, 128), seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """A smooth ramp of tones 0.2 .. 0.8 and the same with white noise of std ``level``."""
    g = torch.Generator().manual_seed(seed)
    clean = torch.linspace(0.2, 0.8, size[1]).expand(1, 3, *size).clone()
    return clean, clean + level * torch.randn(clean.shape, generator=g)


@pytest.mark.parametrize("level", [0.004, 0.02])
def test_the_noise_level_function_reads_the_noise_of_a_frame(level):
    """White noise of a known level on a ramp (which the operator cancels): every filled bin
    reads the level, about 14 % high (the channel mean's median, as documented)."""
    _, noisy = _noisy(level)
    levels = noise_levels(noisy)
    assert levels.shape == (1, 8)
    ratio = levels[0, 2:6] / level  # the ramp's tones fill bins 1 .. 6; edges bins are partial
    assert ((ratio > 1.0) & (ratio < 1.3)).all(), ratio


def test_the_strided_operator_is_the_3x3_convolution_and_large_frames_read_alike():
    t = torch.rand(1, 3, 40, 50, generator=torch.Generator().manual_seed(1))
    kernel = torch.tensor(_IMMERKAER).expand(3, 1, 3, 3)
    direct = F.conv2d(t, kernel, groups=3).abs().mean(1).flatten()
    # one bin holds every pixel: its level is the median of the direct response, scaled
    level = noise_levels(t, bins=1)[0, 0]
    expected = torch.quantile(direct, 0.5) / (6 * math.sqrt(2) * torch.erfinv(torch.tensor(0.5)))
    torch.testing.assert_close(level, expected)
    _, small = _noisy(0.01, (256, 256))
    _, large = _noisy(0.01, (1080, 1920))  # read on a grid of stride 4
    torch.testing.assert_close(noise_levels(large)[0, 3:5], noise_levels(small)[0, 3:5], rtol=0.08, atol=0)


def test_pixel_noise_interpolates_between_bin_centres():
    levels = torch.tensor([[0.0, 1.0]])  # bins centred on tones 0.25 and 0.75
    t = torch.tensor([0.1, 0.25, 0.5, 0.75, 0.9]).view(1, 1, 1, 5).expand(1, 3, 1, 5)
    torch.testing.assert_close(pixel_noise(t, levels).flatten(), torch.tensor([0.0, 0.0, 0.5, 1.0, 1.0]))


def test_the_filter_in_strips_equals_the_whole_frame(monkeypatch):
    """Strips of 5 rows against one strip for the whole frame, when the result is written strip
    by strip (inference) and when the strips are concatenated (autograd)."""
    import hdrnet.models.denoise as denoise

    g = torch.Generator().manual_seed(2)
    hdr = torch.rand(2, 3, 37, 29, generator=g) * 5.0  # some pixels beyond saturation (4)
    ev_min = torch.tensor([-2.0, -2.0])
    with torch.no_grad():
        whole = denoise_hdr(hdr, ev_min)
    monkeypatch.setattr(denoise, "STRIP_ROWS", 5)
    with torch.no_grad():
        written = denoise_hdr(hdr, ev_min)
    concatenated = denoise_hdr(hdr.requires_grad_(), ev_min)
    assert not torch.equal(whole, hdr)  # it filtered something
    torch.testing.assert_close(written, whole, rtol=0, atol=0)
    torch.testing.assert_close(concatenated.detach(), whole, rtol=0, atol=0)


def test_the_filter_removes_noise_keeps_an_edge_and_leaves_clean_and_clipped_pixels():
    """In the tone-mapped domain: the noise of a flat region falls several-fold, a step far above
    the noise stays a step, a noiseless ramp barely moves, clipped pixels keep their value."""
    g = torch.Generator().manual_seed(4)
    tone = torch.full((1, 3, 64, 64), 0.4)
    tone[..., 32:, :] = 0.6  # a step of 0.2 between rows 31 and 32
    noisy_t = tone + 0.01 * torch.randn(tone.shape, generator=g)
    hdr = mu_law_inverse(noisy_t) * 4.0  # EV-0 units, saturation 4 (EV_min -2)
    ev_min = torch.tensor([-2.0])
    out_t = mu_law(denoise_hdr(hdr, ev_min) / 4.0)
    flat = (slice(None), slice(None), slice(4, 28), slice(4, 60))
    assert (out_t[flat] - 0.4).std() < 0.35 * (noisy_t[flat] - 0.4).std()
    assert abs(out_t[..., 30, :].mean() - 0.4) < 0.01 and abs(out_t[..., 33, :].mean() - 0.6) < 0.01

    _, ramp = _noisy(0.0, (64, 64))
    ramp = (torch.round(ramp * 255) / 255)  # noiseless but quantised
    clean = mu_law_inverse(ramp) * 4.0
    clean[..., :8, :8] = 9.0  # clipped (beyond the saturation point 4)
    out = denoise_hdr(clean, ev_min)
    assert (mu_law(out / 4.0) - mu_law(clean / 4.0)).abs().max() < 2 / 255
    assert torch.equal(out[..., :8, :8], clean[..., :8, :8])


def test_the_graph_filters_its_merged_frame_and_ablation_switches_it_off():
    net = tiny_net(2)
    g = torch.Generator().manual_seed(5)
    lin = (torch.rand(1, 3, 3, 48, 48, generator=g) * 0.5).clamp(0, 1)
    frames = Frames(CANONICAL.forward(lin), lin, torch.tensor([[1.0, -2.0, 1.0]]))
    with torch.no_grad():
        raw = net(frames, ablation=Ablation(denoise=False))["hdr"]
        filtered = net(frames)["hdr"]
    assert not torch.allclose(raw, filtered)
    # the noise of this random frame is smoothed: the filtered frame varies less
    assert (filtered[..., 1:, :] - filtered[..., :-1, :]).abs().mean() < \
        (raw[..., 1:, :] - raw[..., :-1, :]).abs().mean()


def test_the_merge_prior_weighs_brighter_candidates_by_their_exposure():
    """A dark reference and three brighter candidates (the refined exposure and two warps, 3
    stops brighter), all well exposed but measuring different radiances: the prior's merge is
    the hat-weighted mean with the brighter ones weighing 2^3 times more."""
    net = tiny_net(2)
    h, w = 4, 4
    ref_hdr, other_hdr = 0.2, 0.21  # EV-0 units: codes inside the hat's top and the band
    ev_ref, ev_k = torch.tensor([-2.0]), torch.tensor([[1.0]])
    ref = torch.full((1, 3, h, w), ref_hdr * 2.0 ** -2)
    other = CANONICAL.forward(torch.full((1, 1, 3, h, w), other_hdr * 2.0))
    occ = torch.zeros(1, 1, 1, h, w)
    with torch.no_grad():
        weighted = net.merge_candidates(ref, ev_ref, other, other, other, occ, occ, ev_k,
                                        learned=False)
        plain = net.merge_candidates(ref, ev_ref, other, other, other, occ, occ, ev_k,
                                     learned=False, exposure_weight=False)
    torch.testing.assert_close(weighted, torch.full_like(weighted, (ref_hdr + 24 * other_hdr) / 25),
                               rtol=1e-4, atol=0)
    torch.testing.assert_close(plain, torch.full_like(plain, (ref_hdr + 3 * other_hdr) / 4),
                               rtol=1e-4, atol=0)


def test_the_reconstructor_runs_the_filter_unless_told_not_to():
    from hdrnet.inference import Reconstructor

    net = tiny_net(2)
    g = torch.Generator().manual_seed(7)
    frames = (torch.rand(4, 40, 56, 3, generator=g) * 0.6).numpy()  # noisy codes
    evs = [-2.0, 1.0, -2.0, 1.0]
    with_filter = Reconstructor(net).reconstruct(frames, evs)
    without = Reconstructor(net, denoise=False).reconstruct(frames, evs)
    assert with_filter.shape == without.shape and not torch.allclose(with_filter, without)
    with pytest.raises(ValueError, match="denoise"):
        Reconstructor(net, denoise="no")


def test_the_blend_returns_its_weights_and_the_merge_noise_follows_them():
    from hdrnet.models.candidates import merge_noise
    from hdrnet.models.heads import _blend

    g = torch.Generator().manual_seed(8)
    logits = torch.randn(1, 4, 5, 6, generator=g)
    cands = [torch.rand(1, 3, 5, 6, generator=g) for _ in range(4)]
    out, w = _blend(logits, cands, weights=True)
    torch.testing.assert_close(out, _blend(logits, cands))
    torch.testing.assert_close(w, torch.softmax(logits, 1))
    # [ref, L, a, b]: a dark reference (EV -2) and three candidates 3 stops brighter (noise 1/8)
    shares = torch.tensor([0.1, 0.5, 0.2, 0.2]).view(1, 4, 1, 1)
    evs, ev_ref = torch.tensor([[-2.0, 1.0, 1.0, 1.0]]), torch.tensor([-2.0])
    n = 2.0 ** -3
    own = merge_noise(shares, evs, ev_ref)  # L as a capture of its own
    torch.testing.assert_close(own.flatten(), torch.tensor([(0.01 + (0.25 + 0.04 + 0.04) * n * n) ** 0.5]))
    # L made of the two warps alone: their weights add up, the reference's stays
    warps = merge_noise(shares, evs, ev_ref, torch.tensor([0.5, 0.5, 0.0]).view(1, 1, 3, 1, 1))
    torch.testing.assert_close(warps.flatten(), torch.tensor([(0.01 + 2 * 0.45 ** 2 * n * n) ** 0.5]))
    # both warps occluded, L the re-exposed reference: its weight is the reference's
    ref_only = merge_noise(shares, evs, ev_ref, torch.tensor([0.0, 0.0, 1.0]).view(1, 1, 3, 1, 1))
    torch.testing.assert_close(ref_only.flatten(), torch.tensor([(0.36 + 0.08 * n * n) ** 0.5]))
    assert float(ref_only) > 4 * float(warps)


def test_the_noise_level_function_reads_per_unit_of_the_map_on_a_strided_grid():
    """Noise proportional to a two-level map (1 | 1/4) on a frame large enough for a stride of 2:
    read per unit of the map, the levels are those of the same noise at the map's 1 everywhere."""
    clean, uniform = _noisy(0.02, (600, 600), seed=3)
    rel = torch.ones(1, 1, 600, 600)
    rel[..., 300:, :] = 0.25  # the bottom half: every tone bin holds both
    mixed = clean + (uniform - clean) * rel
    with_map = noise_levels(mixed, rel=rel)[0, 2:6]
    torch.testing.assert_close(with_map, noise_levels(uniform)[0, 2:6], rtol=0.1, atol=0)
    assert bool((noise_levels(mixed)[0, 2:6] < 0.8 * with_map).all())  # without it: in between


def test_the_noise_map_filters_each_pixel_by_its_own_noise():
    """A flat frame whose left half holds 4x the noise of its right half (a merge that took the
    reference alone there, the averaged brighter warps elsewhere). One level per tone reads
    between the two and under-filters the left; the map (1 left, 1/4 right) filters each half
    by its own noise: the left's residual noise falls, and the right is still smoothed to well
    below its own noise (no longer by the left's level, which would also flatten its texture)."""
    g = torch.Generator().manual_seed(9)
    h, w = 64, 128
    t_clean = torch.full((1, 3, h, w), 0.5)
    rel = torch.ones(1, 1, h, w)
    rel[..., w // 2:] = 0.25
    t_noisy = t_clean + 0.03 * rel * torch.randn(1, 3, h, w, generator=g)
    ev_min = torch.tensor([0.0])  # saturation point 1: hdr is normalised already
    hdr = mu_law_inverse(t_noisy)
    with torch.no_grad():
        plain = mu_law(denoise_hdr(hdr, ev_min)) - t_clean
        mapped = mu_law(denoise_hdr(hdr, ev_min, rel=rel)) - t_clean
    left, right = (slice(None), slice(None), slice(4, -4), slice(4, w // 2 - 4)), \
        (slice(None), slice(None), slice(4, -4), slice(w // 2 + 4, -4))
    assert float(mapped[left].std()) < 0.8 * float(plain[left].std())
    assert float(mapped[right].std()) < 0.5 * float((t_noisy - t_clean)[right].std())
    assert float(mapped[right].std()) > float(plain[right].std())  # less than the left's level
    # a map of ones is no map
    torch.testing.assert_close(denoise_hdr(hdr, ev_min, rel=torch.ones_like(rel)), denoise_hdr(hdr, ev_min))


def test_the_graph_runs_the_noise_map_unless_told_not_to():
    net = tiny_net(2)
    g = torch.Generator().manual_seed(5)
    lin = (torch.rand(1, 3, 3, 48, 48, generator=g) * 0.5).clamp(0, 1)
    frames = Frames(CANONICAL.forward(lin), lin, torch.tensor([[-2.0, 1.0, -2.0]]))
    with torch.no_grad():
        mapped = net(frames)["hdr"]
        plain = net(frames, ablation=Ablation(noise_map=False))["hdr"]
    assert not torch.allclose(mapped, plain)
