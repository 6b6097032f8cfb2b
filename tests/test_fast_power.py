"""The camera curves' exp(log) power in float32 (the dtype the graph runs in): close to the
exact power, monotone, and with finite gradients at 0, in float32 and float16."""

import torch

from hdrnet.photometry import GammaResponse, SRGBResponse


def test_curves_match_the_exact_power_and_stay_monotone():
    x = torch.linspace(0.0, 1.0, 65536)
    for resp in (GammaResponse(2.2), GammaResponse(1.8), SRGBResponse()):
        for f, exact in ((resp.forward, None), (resp.inverse, None)):
            y = f(x)
            ref = f(x.double()).float() if exact is None else exact
            assert bool((y[1:] >= y[:-1]).all()), (resp, f.__name__)
            big = ref > 1e-4
            rel = ((y - ref).abs() / ref.clamp_min(1e-12))[big].max()
            assert float(rel) < 2e-6, (resp, f.__name__, float(rel))
    g = GammaResponse(2.2)
    assert float(g.inverse(torch.zeros(1))) == 0.0 and float(g.inverse(torch.ones(1))) == 1.0
    torch.testing.assert_close(g.forward(torch.tensor([0.5])), torch.tensor([0.5 ** (1 / 2.2)]))


def test_gradients_are_finite_at_zero():
    for dtype in (torch.float32, torch.float16):
        for resp in (GammaResponse(2.2), SRGBResponse()):
            for f in (resp.forward, resp.inverse):
                x = torch.tensor([0.0, 1e-3, 0.5, 1.0], dtype=dtype, requires_grad=True)
                f(x).sum().backward()
                assert bool(torch.isfinite(x.grad).all()), (dtype, resp, f.__name__, x.grad)


def test_hat_weight_equals_the_per_channel_definition_bit_for_bit():
    """hat_weight reduces the channels first; the per-channel trapezoid's minimum is the same
    to the bit, inside and outside [0, 1], for 1 and 3 channels and any leading dims."""
    from hdrnet.photometry import hat_weight

    g = torch.Generator().manual_seed(0)
    for shape in ((2, 3, 17, 9), (1, 4, 3, 8, 8), (5, 1, 6, 6)):
        x = torch.rand(shape, generator=g) * 1.4 - 0.2
        x.view(-1)[:4] = torch.tensor([0.0, 0.05, 0.95, 1.0])  # the trapezoid's corners
        for low, high in ((0.05, 0.95), (0.1, 0.8)):
            up = (x / low).clamp(0.0, 1.0)
            down = ((1.0 - x) / (1.0 - high)).clamp(0.0, 1.0)
            ref = torch.minimum(up, down).amin(dim=-3, keepdim=True)
            assert torch.equal(hat_weight(x, low, high), ref), (shape, low, high)
