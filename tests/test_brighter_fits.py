"""A dark reference's flows to brighter neighbours take their global motion fits
(:mod:`hdrnet.models.brighter_fits`)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from conftest import tiny_net

from hdrnet.models.brighter_fits import fit_brighter_flows
from hdrnet.models.inputs import Ablation, Frames
from hdrnet.photometry import get_response

H, W, V, U = 64, 96, 3, 5  # frame size, the camera's motion and an object's (px per frame)
OBJECT = (slice(8, 24), slice(60, 80))  # the object's pixels in the reference
WRONG = (slice(36, 60), slice(8, 40))  # where the own flows are off (background only)


def _texture(seed: int, h: int, w: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return F.interpolate(torch.rand(1, 3, h // 4, w // 4, generator=g), size=(h, w),
                         mode="bicubic", align_corners=False).clamp(0.05, 1.0) * 0.7


def _window(noise: float = 0.002):
    """A dark reference (EV -2) between two brighter neighbours (EV +1): a background that
    moves V px per frame and an object that moves U px the other way. Returns the linear
    frames (1, 3, 3, H, W) and the true flows ref->a, ref->b (1, 2, H, W)."""
    big, obj = _texture(3, H, W + 4 * V), _texture(4, 16, 20)

    def frame(t: int) -> torch.Tensor:  # t = -1, 0, 1: a, the reference, b
        x = big[..., 2 * V - t * V:2 * V - t * V + W].clone()
        y0, x0 = OBJECT[0].start, OBJECT[1].start - t * U
        x[..., y0:y0 + 16, x0:x0 + 20] = obj
        return x

    g = torch.Generator().manual_seed(5)
    ref = frame(0) / 8 + noise * torch.randn(1, 3, H, W, generator=g)
    lin = torch.stack([frame(-1), ref.clamp_min(0.0), frame(1)], 1)
    flows = []
    for t in (-1, 1):
        f = torch.zeros(1, 2, H, W)
        f[:, 0] = t * V  # a(p + flow) = ref(p)
        f[:, 0, OBJECT[0], OBJECT[1]] = -t * U
        flows.append(f)
    return lin, flows


def test_a_dark_references_flows_to_brighter_neighbours_take_the_fit_but_not_on_an_object() -> None:
    lin, (true_a, true_b) = _window()
    ev = torch.tensor([[1.0, -2.0, 1.0]])
    own = [f.clone() for f in (true_a, true_b)]
    for f in own:  # off by 0.6 px on part of the background
        f[:, 0, WRONG[0], WRONG[1]] += 0.6
    zero = torch.zeros_like(true_a)
    out_a, same, out_b = fit_brighter_flows(list(lin.unbind(1)), ev, [own[0], zero, own[1]], grid=1)
    assert same is zero
    inner = (slice(WRONG[0].start + 3, WRONG[0].stop - 3), slice(WRONG[1].start + 3, WRONG[1].stop - 3))
    for out, true, mine in ((out_a, true_a, own[0]), (out_b, true_b, own[1])):
        before = float((mine - true)[..., inner[0], inner[1]].norm(dim=1).mean())
        after = float((out - true)[..., inner[0], inner[1]].norm(dim=1).mean())
        assert before > 0.55 and after < 0.05, (before, after)
        # the object moves unlike the camera: its own (right) flows stay, away from its rim
        core = (slice(OBJECT[0].start + 3, OBJECT[0].stop - 3),
                slice(OBJECT[1].start + 3, OBJECT[1].stop - 3))
        torch.testing.assert_close(out[..., core[0], core[1]], true[..., core[0], core[1]])


def test_a_bright_reference_keeps_its_flows_in_a_batch_with_a_dark_one() -> None:
    lin, (true_a, true_b) = _window()
    own = [f.clone() for f in (true_a, true_b)]
    for f in own:
        f[:, 0, WRONG[0], WRONG[1]] += 0.6
    # row 0: the dark reference between brighter neighbours; row 1: a bright one (EV +1
    # between EV -2), whose flows are not this step's to change
    lin2 = torch.cat([lin, lin], 0)
    ev = torch.tensor([[1.0, -2.0, 1.0], [-2.0, 1.0, -2.0]])
    flows = [torch.cat([f, f], 0) for f in (own[0], torch.zeros_like(own[0]), own[1])]
    out = fit_brighter_flows(list(lin2.unbind(1)), ev, flows, grid=1)
    for o, f in zip(out, flows):
        assert torch.equal(o[1:], f[1:])
    assert float((out[0][:1] - true_a)[..., WRONG[0], WRONG[1]].abs().mean()) < 0.1
    # a window with no brighter neighbour keeps its flows as they are
    alone = [f[1:] for f in flows]
    kept = fit_brighter_flows(list(lin2[1:].unbind(1)), ev[1:], alone, grid=1)
    assert all(o is f for o, f in zip(kept, alone))


def test_the_network_changes_only_a_dark_references_own_flows() -> None:
    net = tiny_net(2)
    lin, _ = _window()
    ldr = get_response("srgb").forward(lin.clamp(0, 1))
    frames = Frames(ldr, lin, torch.tensor([[1.0, -2.0, 1.0]]))
    with torch.inference_mode():
        on, _ = net.window_flows(frames)
        off, _ = net.window_flows(frames, ablation=Ablation(brighter_fits=False))
    assert torch.equal(on.to_ref, off.to_ref)  # the occlusion test's flows are not touched
    assert not torch.equal(on.ref_to, off.ref_to)
    assert on.motion is None  # no darker neighbour: no fits of the bright reference's kind
