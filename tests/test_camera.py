"""Camera and exposure model: response round trips, exposure matching identities, noise
statistics, quantisation, weights and the μ-law tone map."""

import math

import pytest
import torch

from hdrnet import photometry as cam

RESPONSES = ["linear", "srgb", "gamma", "gamma:2.6", "sigmoid", "sigmoid:0.7,0.5"]


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


@pytest.mark.parametrize("spec", RESPONSES)
def test_response_round_trip_and_monotone(spec):
    r = cam.get_response(spec)
    x = torch.linspace(0.001, 1.0, 1001, dtype=torch.float64)
    y = r.forward(x)
    assert torch.allclose(r.inverse(y), x, atol=2e-5)
    assert (y.diff() >= 0).all()
    assert abs(float(r.forward(torch.tensor(1.0))) - 1.0) < 1e-4
    assert float(r.forward(torch.tensor(0.0))) < 1e-2


def test_tabulated_response_from_file(tmp_path):
    path = tmp_path / "crf.txt"
    xs = torch.linspace(0, 1, 64)
    path.write_text("# x y\n" + "\n".join(f"{a:.6f} {a ** 0.45:.6f}" for a in xs.tolist()))
    r = cam.get_response(str(path))
    x = torch.rand(1000, dtype=torch.float64)
    assert torch.allclose(r.inverse(r.forward(x)), x, atol=1e-6)
    one_col = tmp_path / "one.csv"
    one_col.write_text("\n".join(f"{v:.6f}" for v in (xs ** 0.5).tolist()))
    assert torch.allclose(cam.get_response(str(one_col)).forward(torch.tensor([0.25])),
                          torch.tensor([0.5]), atol=0.02)


@pytest.mark.parametrize("spec", ["banana", "", " "])
def test_unknown_responses_are_named(spec):
    with pytest.raises(ValueError) as err:
        cam.get_response(spec)
    assert str(err.value) == (f"unknown response {spec!r}: use linear, srgb, gamma[:γ], "
                              "sigmoid[:n,σ] or a table file")


def test_bad_response_tables_are_clear(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("0 0\n0.5 0.9\n0.4 1.0\n")
    with pytest.raises(ValueError) as err:
        cam.get_response(str(bad))
    assert str(err.value) == (f"{bad}: a tabulated response must be increasing in x and "
                              "non-decreasing in y")
    nan = tmp_path / "nan.txt"
    nan.write_text("0 0\n0.5 nan\n1 1\n")
    with pytest.raises(ValueError) as err:
        cam.get_response(str(nan))
    assert str(err.value) == f"{nan}: a tabulated response holds non-finite values"
    with pytest.raises(ValueError) as err:
        cam.get_response(str(tmp_path))  # a folder is no table
    assert str(err.value) == f"{tmp_path}: cannot read response table (Is a directory)"


def test_ev_and_exposure_time():
    ev = cam.ev_from_exposure_time([1 / 400, 1 / 50, 1 / 400])
    assert torch.allclose(ev, torch.tensor([-1.5, 1.5, -1.5]), atol=1e-5)
    assert torch.allclose(cam.ev_from_exposure_time([0.01, 0.04], reference=0.01),
                          torch.tensor([0.0, 2.0]))
    assert math.isclose(float(cam.exposure_time_from_ev(2.0, 0.01)), 0.04)
    with pytest.raises(ValueError, match="^exposure times must be positive and finite$"):
        cam.ev_from_exposure_time([0.01, -1.0])


def test_expose_then_hdr_is_identity_where_unclipped():
    g = torch.Generator().manual_seed(0)
    hdr = torch.rand(2, 3, 16, 16, generator=g) * 0.2
    ev = torch.tensor([0.0, 2.0])
    for spec in RESPONSES:
        ldr = cam.expose(hdr, ev, spec, noise=None, bits=None)
        back = cam.ldr_to_hdr(ldr, ev, spec)
        assert torch.allclose(back, hdr, atol=1e-4), spec


def test_match_exposure_identities():
    g = torch.Generator().manual_seed(1)
    ldr = torch.rand(1, 3, 8, 8, generator=g)
    # matching to the same EV changes nothing
    assert torch.allclose(cam.match_exposure(ldr, 1.0, 1.0, "srgb"), ldr, atol=1e-5)
    # darker then back brighter returns the original where nothing clipped
    hdr = torch.rand(1, 3, 8, 8, generator=g) * 0.1
    bright = cam.expose(hdr, 2.0, "gamma", bits=None)
    dark = cam.expose(hdr, 0.0, "gamma", bits=None)
    assert torch.allclose(cam.match_exposure(dark, 0.0, 2.0, "gamma"), bright, atol=1e-4)
    assert torch.allclose(cam.match_exposure(bright, 2.0, 0.0, "gamma"), dark, atol=1e-4)
    # brightening clips at 1
    assert cam.match_exposure(torch.full((1, 3, 2, 2), 0.9), 0.0, 3.0, "srgb").max() <= 1.0


def test_noise_statistics():
    noise = cam.NoiseModel(shot=4e-3, read=1e-2)
    x = torch.full((200_000,), 0.25, dtype=torch.float64)
    g = torch.Generator().manual_seed(2)
    y = noise.sample(x, g)
    expected = math.sqrt(4e-3 * 0.25 + 1e-2**2)
    assert abs(float(y.mean()) - 0.25) < 3 * expected / math.sqrt(x.numel()) * 3
    assert abs(float(y.std()) / expected - 1.0) < 0.02
    # deterministic for a seed
    assert torch.equal(noise.sample(x[:10], torch.Generator().manual_seed(3)),
                       noise.sample(x[:10], torch.Generator().manual_seed(3)))


@pytest.mark.parametrize("bits", [8, 10, 12, 16])
def test_quantisation_levels_and_gradient(bits):
    y = torch.rand(1000, requires_grad=True)
    q = cam.quantize(y, bits)
    levels = 2**bits - 1
    assert torch.allclose(q * levels, torch.round(q * levels), atol=1e-3)
    q.sum().backward()
    assert torch.equal(y.grad, torch.ones_like(y))  # straight-through
    with pytest.raises(ValueError, match="^bit depth must be 8, 10, 12 or 16, got 9$"):
        cam.quantize(y, 9)


def test_weights_and_merge():
    y = torch.tensor([0.0, 0.02, 0.5, 0.99, 1.0]).view(1, 5, 1).expand(3, 5, 1)[None]
    hat = cam.hat_weight(y)[0, 0, :, 0]
    assert hat[0] == 0 and hat[2] == 1 and hat[4] == 0
    we = cam.well_exposedness(y)[0, 0, :, 0]
    assert we.argmax() == 2
    # merging two noiseless exposures of the same scene recovers it
    hdr = torch.rand(1, 3, 8, 8) * 0.5 + 0.01
    evs = torch.tensor([[-1.0, 1.0]])
    ldrs = torch.stack([cam.expose(hdr, e, "srgb", bits=None) for e in (-1.0, 1.0)], 1)
    assert torch.allclose(cam.merge_exposures(ldrs, evs, "srgb"), hdr, rtol=1e-3, atol=1e-4)


def test_mu_law_and_normalisation():
    h = torch.linspace(0, 1, 11)
    t = cam.mu_law(h)
    assert float(t[0]) == 0 and abs(float(t[-1]) - 1) < 1e-6
    assert torch.allclose(cam.mu_law_inverse(t), h, atol=1e-5)
    # saturation point of EV_min = -2 is 4
    assert float(cam.saturation_point(-2.0)) == 4.0
    hdr = torch.tensor([2.0, 8.0]).view(1, 1, 1, 2).expand(1, 3, 1, 2)
    assert torch.allclose(cam.normalize_hdr(hdr, -2.0)[0, 0, 0], torch.tensor([0.5, 1.0]))


def test_tonemapped_is_mu_law_of_normalised_hdr():
    hdr = torch.rand(2, 3, 4, 5) * 16
    ev_min = torch.tensor([-2.0, -3.0])
    assert torch.equal(cam.tonemapped(hdr, ev_min), cam.mu_law(cam.normalize_hdr(hdr, ev_min)))


@pytest.mark.parametrize("spec", RESPONSES)
def test_linearize_is_the_responses_inverse(spec):
    """The data code linearises through :func:`linearize`: bitwise the response's inverse."""
    y = torch.rand(2, 3, 4, 4)
    response = cam.get_response(spec)
    assert torch.equal(cam.linearize(y, response), response.inverse(y))
    assert torch.equal(cam.linearize(y, spec), response.inverse(y))


def test_camera_shim_reexports_photometry():
    import hdrnet.camera as shim

    assert shim.__all__ and all(getattr(shim, n) is getattr(cam, n) for n in shim.__all__)


def test_clip_consistency_drops_brighter_candidates_where_they_must_be_clipped():
    from hdrnet.photometry import clip_consistency

    ref = torch.tensor([0.05, 0.10, 0.20, 0.5]).view(1, 1, 1, 4).expand(1, 3, 1, 4)
    # a neighbour 3 stops brighter clips where the reference exceeds 1/8 = 0.125; one 2 stops
    # darker never does
    w = clip_consistency(ref, torch.tensor([[8.0, 0.25]]))
    assert w.shape == (1, 2, 1, 1, 4)
    bright, dark = w[0, 0, 0, 0], w[0, 1, 0, 0]
    assert torch.equal(bright[:2], torch.ones(2))  # 0.4 and 0.8 after the gain: inside its range
    assert float(bright[2]) < 0.5 and float(bright[3]) == 0.0  # 1.6, 4.0: beyond its clip
    assert torch.equal(dark, torch.ones(4))


def test_clipped_floor_keeps_a_merge_at_least_at_a_clipped_references_value():
    from hdrnet.photometry import clipped_floor

    # reference at EV -2: a channel at its clip (linear 1) proves at least 4 in EV-0 units
    ref = torch.tensor([[0.3, 1.0, 0.995], [1.0, 0.98, 0.2], [0.5, 0.5, 1.0]]).view(1, 3, 1, 3)
    hdr = torch.full((1, 3, 1, 3), 2.0)
    got = clipped_floor(hdr, ref, torch.tensor([-2.0]))
    want = torch.tensor([[2.0, 4.0, 3.98], [4.0, 2.0, 2.0], [2.0, 2.0, 4.0]]).view(1, 3, 1, 3)
    torch.testing.assert_close(got, want)  # channel by channel; 0.98 is not clipped
    brighter = torch.full_like(hdr, 5.0)  # a merge above the floor stays as it is
    assert torch.equal(clipped_floor(brighter, ref, torch.tensor([-2.0])), brighter)


def test_merge_limits_clamp_equals_the_floor_then_the_band_bit_for_bit():
    from hdrnet.photometry import clipped_floor, merge_limits, reference_band

    g = torch.Generator().manual_seed(4)
    ref = torch.rand(2, 3, 24, 20, generator=g) ** 2
    ref[0, :, :4] = 1.0  # clipped
    ref[1, 1, 4:9] = 0.995
    ref[1, :, 9:12] = 0.0  # black
    ev = torch.tensor([-2.0, 1.0])
    hdr = torch.rand(2, 3, 24, 20, generator=g) * 6.0
    lower, upper = merge_limits(ref, ev)
    want = reference_band(clipped_floor(hdr, ref, ev), ref, ev)
    assert torch.equal(hdr.clamp(lower, upper), want)
    assert not torch.equal(want, hdr)  # both bounds bind somewhere
    assert bool(torch.isinf(upper).any()) and bool(torch.isinf(lower).any())


def test_reference_band_keeps_a_merge_near_a_well_exposed_reference():
    from hdrnet.photometry import CANONICAL, REFERENCE_TOLERANCE, reference_band

    # reference at EV +1; codes 0.5 (well exposed), 0.05 (too dark) and 1.0 (clipped)
    codes = torch.tensor([0.5, 0.05, 1.0]).view(1, 1, 1, 3).expand(1, 3, 1, 3)
    ref = CANONICAL.inverse(codes)
    ev = torch.tensor([1.0])
    ghost = ref * 0.5 * 3.0  # a merge three times what the reference measured (EV-0 = lin / 2)
    got = reference_band(ghost, ref, ev)
    top = CANONICAL.inverse(torch.tensor(0.5 + REFERENCE_TOLERANCE)) * 0.5
    torch.testing.assert_close(got[..., 0], top.expand_as(got[..., 0]))  # pulled to the band
    torch.testing.assert_close(got[..., 1:], ghost[..., 1:])  # dark and clipped: untouched
    near = ref * 0.5 * 1.02  # within the band: unchanged
    torch.testing.assert_close(reference_band(near, ref, ev), near)
