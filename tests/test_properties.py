"""Properties over random inputs and parameters (hypothesis, few examples): the camera
responses invert, exposure matching composes, the tone map inverts, the merge of exact
exposures is the scene."""

from __future__ import annotations

import math

import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from hdrnet.photometry import (
    GAMMA_LIMITS,
    SIGMOID_N_LIMITS,
    SIGMOID_SIGMA_LIMITS,
    GammaResponse,
    LinearResponse,
    Response,
    SigmoidResponse,
    SRGBResponse,
    TabulatedResponse,
    expose,
    match_exposure,
    merge_exposures,
    mu_law,
    mu_law_inverse,
)

D64 = torch.float64
#: the offset gamma and sigmoid curves add before their power (keeps the gradient finite at 0)
CURVE_EPS = 1e-6
FEW = settings(max_examples=25, deadline=None)


def _x(seed: int, n: int = 64) -> torch.Tensor:
    """n linear values in [0, 1], both ends included."""
    x = torch.rand(n, generator=torch.Generator().manual_seed(seed), dtype=D64)
    x[0], x[-1] = 0.0, 1.0
    return x


@st.composite
def responses(draw: st.DrawFn) -> tuple[Response, float]:
    """A response with random parameters, and the round-trip tolerance it is held to."""
    kind = draw(st.sampled_from(["linear", "srgb", "gamma", "sigmoid", "table"]))
    if kind == "linear":
        return LinearResponse(), 1e-15
    if kind == "srgb":
        return SRGBResponse(), 1e-12
    if kind == "gamma":
        gamma = draw(st.floats(0.5, 4.0))  # inside GAMMA_LIMITS, the range of real cameras
        assert GAMMA_LIMITS[0] <= gamma <= GAMMA_LIMITS[1]
        # x -> (x + e)^(1/g) -> x + e: the offset comes back, nothing else
        return GammaResponse(gamma), CURVE_EPS + 1e-12
    if kind == "sigmoid":
        n, sigma = draw(st.floats(0.5, 2.0)), draw(st.floats(0.3, 3.0))
        assert SIGMOID_N_LIMITS[0] <= n <= SIGMOID_N_LIMITS[1]
        assert SIGMOID_SIGMA_LIMITS[0] <= sigma <= SIGMOID_SIGMA_LIMITS[1]
        return SigmoidResponse(n, sigma), CURVE_EPS + 1e-12
    steps = draw(st.lists(st.floats(0.05, 1.0), min_size=2, max_size=6))
    rises = draw(st.lists(st.floats(0.05, 1.0), min_size=len(steps), max_size=len(steps)))
    xs = torch.tensor([0.0, *steps], dtype=D64).cumsum(0)
    ys = torch.tensor([0.0, *rises], dtype=D64).cumsum(0)
    return TabulatedResponse(xs / xs[-1], ys / ys[-1]), 1e-9


@FEW
@given(responses(), st.integers(0, 2**16))
def test_inverse_of_forward_is_identity(case: tuple[Response, float], seed: int) -> None:
    response, tol = case
    x = _x(seed)
    back = response.inverse(response.forward(x))
    assert back.dtype == D64
    assert float((back - x).abs().max()) <= tol, response


@FEW
@given(responses(), st.integers(0, 2**16))
def test_responses_are_monotone_maps_of_the_unit_range(case: tuple[Response, float],
                                                       seed: int) -> None:
    response = case[0]
    x = _x(seed).sort().values
    y = response.forward(x)
    assert float(y.min()) >= 0.0 and float(y.max()) <= 1.0
    assert bool((y.diff() >= 0).all()), response
    assert bool((response.inverse(y).diff() >= 0).all()), response


@FEW
@given(st.floats(-6.0, 6.0), st.floats(-6.0, 6.0), st.integers(0, 2**16))
def test_match_exposure_round_trip_where_unclipped(ev_a: float, ev_b: float, seed: int) -> None:
    """Re-exposing a to b and back returns a wherever neither exposure clips."""
    ldr = _x(seed).view(1, 1, 4, 16).expand(1, 3, 4, 16)
    there = match_exposure(ldr, ev_a, ev_b, "srgb")
    back = match_exposure(there, ev_b, ev_a, "srgb")
    lin = SRGBResponse().inverse(ldr)
    unclipped = lin * 2.0 ** (ev_b - ev_a) < 1.0
    assert torch.allclose(back[unclipped], ldr[unclipped], rtol=0.0, atol=1e-9)


@FEW
@given(st.floats(1.0, 1e4), st.integers(0, 2**16))
def test_mu_law_inverts(mu: float, seed: int) -> None:
    h = _x(seed)
    t = mu_law(h, mu)
    assert float(t[0]) == 0.0 and math.isclose(float(t[-1]), 1.0, abs_tol=1e-12)
    assert torch.allclose(mu_law_inverse(t, mu), h, rtol=0.0, atol=1e-9)


@FEW
@given(st.floats(-3.0, -1.0), st.lists(st.floats(-3.0, 3.0), min_size=1, max_size=3),
       st.integers(0, 2**16))
def test_merge_of_exact_exposures_is_the_scene(ev0: float, more: list[float], seed: int) -> None:
    """Noiseless, unquantised exposures of one scene merge back to it wherever one of them is
    unclipped in every channel (a clipped code has hat weight 0; every other estimate is
    exact)."""
    evs = [ev0, *more]  # the darkest at most EV -1: the scene below 2 is unclipped there
    g = torch.Generator().manual_seed(seed)
    hdr = 2.0 ** (torch.rand(1, 3, 8, 8, generator=g, dtype=D64) * 6 - 3)
    ev = torch.tensor([evs], dtype=D64)
    ldrs = torch.stack([expose(hdr, e, "srgb", bits=None) for e in evs], 1)
    merged = merge_exposures(ldrs, ev, "srgb")
    # pixels the darkest frame records unclipped in all channels (the hat is the channels' min)
    seen = (hdr * 2.0 ** min(evs) < 1.0).all(1, keepdim=True).expand_as(hdr)
    assert bool(seen.any())
    assert torch.allclose(merged[seen], hdr[seen], rtol=1e-9, atol=0.0)
