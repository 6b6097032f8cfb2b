"""The global motion hypothesis: the affine fit, its inverse and crops, and where it replaces a
bright reference's flows (hdrnet/models/global_motion.py)."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from conftest import tiny_net
from torch import Tensor

from hdrnet.models.alignment import align_homography, best_start, robust_costs, smoothed
from hdrnet.models.global_motion import (
    TRUST_MIN,
    fill_global_motion,
    fit_homography,
    fit_motions,
    motion_trust,
    neighbour_pair,
)
from hdrnet.models.homography import (
    constant_velocity,
    homography_power,
    inverse_homography,
    largest_displacement,
    motion_field,
    shift_homography,
)
from hdrnet.models.inputs import Ablation, Flows, Frames
from hdrnet.models.warp import backward_warp
from hdrnet.photometry import get_response

#: an affine motion (last row 0, 0, 1) and a camera turning by 0.1 rad about its vertical
#: axis (focal length 80 px, principal point at (48, 32)): H = K R K^-1
AFFINE = torch.tensor([[[1.02, -0.01, 3.0], [0.015, 1.01, -2.0], [0.0, 0.0, 1.0]]])


def _turning_camera(angle: float = 0.1, f: float = 80.0, c=(48.0, 32.0)) -> Tensor:
    from hdrnet.data.datasets.panning import turning_homography

    hom = turning_homography(angle, f, c)
    return (hom / hom[2, 2]).float()[None]


def test_fit_recovers_an_affine_motion_despite_outliers_and_masked_pixels() -> None:
    g = torch.Generator().manual_seed(0)
    size = (64, 96)
    flow = motion_field(AFFINE, size) + 0.05 * torch.randn(1, 2, *size, generator=g)
    # an independently moving object, which the robust weights must leave out ...
    flow[..., 10:30, 20:50] += torch.tensor([9.0, -7.0]).view(1, 2, 1, 1)
    # ... and a region the weights exclude, with garbage in it
    flow[..., 40:, 60:] = 100.0
    weight = torch.ones(1, 1, *size)
    weight[..., 40:, 60:] = 0.0
    got = fit_homography(flow[..., ::2, ::2], weight[..., ::2, ::2], step=2)
    error = (motion_field(got, size) - motion_field(AFFINE, size)).abs().max()
    assert float(error) < 0.1
    # the projective terms would only fit the noise: the fit stays affine
    torch.testing.assert_close(got[0, 2], torch.tensor([0.0, 0.0, 1.0]), atol=0, rtol=0)
    # plain least squares (weights that never fall off) is pulled off by the object
    plain = fit_homography(flow[..., ::2, ::2], weight[..., ::2, ::2], step=2, scale=1e9)
    assert float((motion_field(plain, size) - motion_field(AFFINE, size)).abs().max()) > 0.5


def test_fit_keeps_to_the_camera_when_a_large_object_moves_far_on_its_own() -> None:
    # a turning camera, and an object over 40 % of the samples moving 30 px the other way: a
    # least-squares start lands between the two and the reweighting settles on the object
    size = (64, 96)
    hom = _turning_camera(0.08)
    camera = motion_field(hom, size)
    flow = camera.clone()
    flow[..., :, :38] += torch.tensor([-30.0, 4.0]).view(1, 2, 1, 1)
    got = fit_homography(flow[..., ::2, ::2], torch.ones(1, 1, 32, 48), step=2)
    off = lambda m: float((motion_field(m, size) - camera)[..., 8:-8, 50:-8]  # noqa: E731
                          .norm(dim=1).mean())
    assert off(got) < 0.5  # (its projective terms lost to the object's samples: affine)
    with pytest.MonkeyPatch.context() as mp:  # the least-squares start
        mp.setattr("hdrnet.models.global_motion.FIT_START_SCALE", float("inf"))
        assert off(fit_homography(flow[..., ::2, ::2], torch.ones(1, 1, 32, 48), step=2)) > 3.0


def test_fit_recovers_a_turning_camera_that_no_affine_motion_explains() -> None:
    size = (64, 96)
    hom = _turning_camera()
    flow = motion_field(hom, size)
    assert float(flow.abs().max()) > 8.0
    got = fit_homography(flow[..., ::2, ::2], torch.ones(1, 1, 32, 48), step=2)
    assert float((motion_field(got, size) - flow).abs().max()) < 0.02
    # the best affine motion (the same fit with the projective row held at 0, 0, 1) cannot
    fitted = torch.linalg.lstsq(
        torch.stack([torch.arange(96.0).repeat(64), torch.arange(64.0).repeat_interleave(96),
                     torch.ones(64 * 96)], 1).double(),
        flow.flatten(2)[0].T.double()).solution.T.float()
    affine = torch.cat([fitted + torch.eye(2, 3), torch.tensor([[0.0, 0.0, 1.0]])])[None]
    assert float((motion_field(affine, size) - flow).abs().max()) > 0.5


def _texture(h: int, w: int, seed: int = 2) -> Tensor:
    """(1, 1, h, w) random texture in [0.1, 0.9] with detail at 4 to 16 px, as natural images
    have at every scale."""
    g = torch.Generator().manual_seed(seed)
    octaves = [F.interpolate(torch.rand(1, 1, h // f, w // f, generator=g), size=(h, w),
                             mode="bicubic") for f in (4, 8, 16)]
    return 0.1 + 0.8 * (sum(octaves) / len(octaves)).clamp(0, 1)


def test_image_alignment_recovers_a_turning_camera_from_a_rough_start() -> None:
    h, w = 96, 128
    hom = _turning_camera(0.12, 100.0, (63.5, 47.5))
    src = _texture(h, w)
    dst = backward_warp(src, motion_field(inverse_homography(hom), (h, w)))  # dst(H p) = src(p)
    # a start off by about 3.5 px, half its projective terms missing, as a fit to a noisy
    # flow is
    start = hom.clone()
    start[0, 2, :2] *= 0.5
    start[0, :2, 2] += torch.tensor([1.5, -1.0])
    weight = torch.ones(1, 1, h, w)
    inner = (slice(16, -16), slice(24, -24))
    err = lambda m: float((motion_field(m, (h, w)) - motion_field(hom, (h, w)))  # noqa: E731
                          [..., inner[0], inner[1]].norm(dim=1).mean())
    assert err(start) > 3.0
    got = align_homography(src, dst, start, weight)
    assert err(got) < 0.02
    # the exact answer stays, to float precision
    same = align_homography(src, src, torch.eye(3)[None], weight)
    torch.testing.assert_close(same, torch.eye(3)[None], atol=1e-4, rtol=0)


def test_image_alignment_is_not_drawn_to_half_pixel_offsets_on_noisy_frames() -> None:
    """Bilinear interpolation averages the warped image's noise most at half-pixel offsets, so
    on a noisy frame (a dark neighbour gained up to a bright reference) a warp a fraction of a
    pixel off costs less than the true one; both images smoothed alike first, the true motion
    wins again."""
    h, w = 96, 128
    hom = torch.tensor([[[1.0, 0.0, 2.0], [0.0, 1.0, -1.0], [0.0, 0.0, 1.0]]])  # whole pixels
    clean = _texture(h, w)
    g = torch.Generator().manual_seed(3)
    dst = backward_warp(clean, motion_field(inverse_homography(hom), (h, w)))
    dst = dst + 0.03 * torch.randn(dst.shape, generator=g)  # eight times the reference's noise
    src = clean + 0.03 / 8 * torch.randn(dst.shape, generator=g)
    start = hom.clone()
    start[0, :2, 2] += torch.tensor([0.3, -0.2])  # a start as a fit to a flow gives
    weight = torch.ones(1, 1, h, w)
    err = lambda m: float((motion_field(m, (h, w)) - motion_field(hom, (h, w)))  # noqa: E731
                          [..., 8:-8, 8:-8].norm(dim=1).mean())
    costs = robust_costs(src, dst, [start, hom], weight, blur=0.0)
    assert float(costs[0, 1]) > float(costs[0, 0])  # unsmoothed, the true motion costs more
    assert err(align_homography(src, dst, start, weight, blur=0.0)) > 0.2
    assert float(robust_costs(src, dst, [start, hom], weight).diff(dim=1)) < 0
    assert err(align_homography(src, dst, start, weight)) < 0.05


def test_smoothing_keeps_flat_images_and_sigma_zero_is_the_image_itself() -> None:
    flat = torch.full((2, 1, 12, 16), 0.4)
    torch.testing.assert_close(smoothed(flat, 0.7), flat)
    x = torch.rand(1, 2, 12, 16, generator=torch.Generator().manual_seed(0))
    assert smoothed(x, 0.0) is x
    y = smoothed(x, 1.0)
    assert y.shape == x.shape and float(y.std()) < float(x.std())
    # each channel on its own
    torch.testing.assert_close(y[:, 1:], smoothed(x[:, 1:], 1.0))


def test_the_inverse_homography_undoes_the_motion() -> None:
    size = (48, 64)
    for hom in (AFFINE, _turning_camera()):
        fwd, back = motion_field(hom, size), motion_field(inverse_homography(hom), size)
        # p -> p + fwd(p) -> (that) + back(that) = p: back sampled where fwd lands
        round_trip = fwd + backward_warp(back, fwd)
        assert float(round_trip[..., 10:-10, 16:-16].abs().max()) < 1e-3


def test_a_crops_motion_is_the_crop_of_the_frames_motion() -> None:
    for hom in (AFFINE, _turning_camera()):
        full = motion_field(hom, (40, 50))
        crop = motion_field(shift_homography(hom, 12, 7), (20, 30))
        torch.testing.assert_close(crop, full[..., 7:27, 12:42], atol=1e-4, rtol=0)
        assert largest_displacement(hom, (7, 27, 12, 42)) == pytest.approx(
            float(full[..., 7:27, 12:42].abs().max()), rel=0.05)


def _scene(h: int = 64, w: int = 96, v: int = 4, block: bool = True):
    """A bright reference (EV +1) between two dark neighbours (EV -2) of a texture moving v px
    per frame to the left; the reference is clipped in a block in the middle (``block``), where
    the scene is brighter by 1.2 (reference units), so the neighbours clip there too once
    gained to its exposure. Returns the linear frames (1, 3, 3, H, W), the true flows ref->a,
    ref->b and the clipped block."""
    g = torch.Generator().manual_seed(1)
    big = F.interpolate(torch.rand(1, 3, (h + 4 * v) // 4, (w + 4 * v) // 4, generator=g),
                        size=(h + 4 * v, w + 4 * v), mode="bicubic").clamp(0.05, 1.0) * 0.7
    clipped = (slice(20, 44), slice(30, 66))
    if block:  # in the scene's coordinates, which are the reference's
        big[..., 2 * v + 20:2 * v + 44, 2 * v + 30:2 * v + 66] += 1.2
    texture = lambda dx: big[..., 2 * v:2 * v + h, 2 * v + dx:2 * v + dx + w]  # noqa: E731
    # ref(p) = T(p); a = frame c-1 sees T one step back: a(p - v) = T(p) -> a(q) = T(q + v)
    # the reference stays below the clipping ramp (0.8) outside the block
    ref, a, b = texture(0).clamp(max=1.0), texture(v) / 8, texture(-v) / 8
    lin = torch.stack([a, ref, b], 1)
    flow_a = torch.tensor([-float(v), 0.0]).view(1, 2, 1, 1).expand(1, 2, h, w)
    return lin, flow_a.clone(), -flow_a, clipped


def _own_flows(flow_a, flow_b, clipped):
    """The true flows with zeros (guesses) in the clipped block, and their backward flows."""
    own = []
    for f in (flow_a, flow_b, -flow_a, -flow_b):
        f = f.clone()
        f[..., clipped[0], clipped[1]] = 0.0
        own.append(f)
    return tuple(own)


def test_where_the_reference_is_clipped_the_affine_hypothesis_replaces_wrong_flows() -> None:
    lin, flow_a, flow_b, clipped = _scene()
    own = _own_flows(flow_a, flow_b, clipped)
    motion = fit_motions(lin[:, 1], [own[0], own[1]])  # [1, 2, 2, 3]
    torch.testing.assert_close(motion_field(motion[:, 0], (64, 96)), flow_a, atol=1e-3, rtol=0)
    darker = torch.tensor([True])
    out = fill_global_motion(lin[:, 1], lin[:, 0], lin[:, 2], own, motion[:, 0], motion[:, 1],
                             darker)
    inner = (slice(26, 38), slice(36, 60))  # inside the block, away from its blurred rim
    torch.testing.assert_close(out[0][..., inner[0], inner[1]],
                               flow_a[..., inner[0], inner[1]], atol=1e-3, rtol=0)
    torch.testing.assert_close(out[1][..., inner[0], inner[1]],
                               flow_b[..., inner[0], inner[1]], atol=1e-3, rtol=0)
    # where the reference is well exposed nothing changes
    for got, was in zip(out, own):
        torch.testing.assert_close(got[..., :12, :], was[..., :12, :], atol=0, rtol=0)
    # neighbours no darker than the reference: no fill at all
    same = fill_global_motion(lin[:, 1], lin[:, 0], lin[:, 2], own, motion[:, 0], motion[:, 1],
                              torch.tensor([False]))
    assert all(s is o for s, o in zip(same, own))


def test_fits_that_bring_unclipped_pixels_under_a_clipped_reference_replace_nothing() -> None:
    # a small bright object moves on its own (20 px per frame) over a panned background: the
    # reference clips on it, and the dark neighbours show it, bright, at its own positions. The
    # background's fits land both neighbours on the same static background there, so they agree
    # as well as the object's own flows make them, and a trusted frame's fill would take the
    # fits; but gained to the reference's exposure that background does not clip where the
    # reference does, so with the gain given the own flows stay
    h, w, v, d = 64, 96, 4, 20
    lin, flow_a, flow_b, _ = _scene(h, w, v, block=False)
    lin = lin.clone()
    obj = (slice(26, 36), slice(40, 50))
    lin[:, 1, :, obj[0], obj[1]] = 1.0  # the reference clips on the object (2.4 in its units)
    lin[:, 0, :, obj[0], obj[1].start - d:obj[1].stop - d] = 0.3
    lin[:, 2, :, obj[0], obj[1].start + d:obj[1].stop + d] = 0.3
    own = [f.clone() for f in (flow_a, flow_b, -flow_a, -flow_b)]
    own[0][:, 0, obj[0], obj[1]], own[1][:, 0, obj[0], obj[1]] = -float(d), float(d)
    shift = lambda dx: torch.tensor([[[1.0, 0.0, dx], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]])  # noqa: E731
    args = (lin[:, 1], lin[:, 0], lin[:, 2], tuple(own), shift(-float(v)), shift(float(v)),
            torch.tensor([True]))
    inner = (slice(28, 34), slice(42, 48))
    plain = fill_global_motion(*args, trust=torch.tensor([1.0]))
    torch.testing.assert_close(plain[0][..., inner[0], inner[1]],
                               flow_a[..., inner[0], inner[1]], atol=1e-3, rtol=0)
    tested = fill_global_motion(*args, trust=torch.tensor([1.0]), gain=torch.tensor([8.0]))
    for got, was in zip(tested[:2], own[:2]):
        torch.testing.assert_close(got[..., inner[0], inner[1]], was[..., inner[0], inner[1]],
                                   atol=1e-3, rtol=0)


def test_a_wrong_affine_motion_is_not_picked() -> None:
    lin, flow_a, flow_b, clipped = _scene()
    own = (flow_a, flow_b, -flow_a, -flow_b)  # right everywhere
    wrong = torch.tensor([[[1.0, 0.0, 5.0], [0.0, 1.0, 3.0], [0.0, 0.0, 1.0]]])
    out = fill_global_motion(lin[:, 1], lin[:, 0], lin[:, 2], own, wrong,
                             inverse_homography(wrong), torch.tensor([True]))
    assert all(o is w for o, w in zip(out, own))


def test_trusted_fits_replace_own_flows_a_fraction_of_a_pixel_off() -> None:
    # the own flows 0.3 px off in the clipped block: on this smooth texture the neighbours
    # agree better with the right fit by less than MARGIN, so the plain test keeps them; a
    # frame whose fits earned trust takes the fits wherever they do at least as well (within
    # TRUST_TOLERANCE); a pair with a frame two away (trusted_only) keeps the plain test
    lin, flow_a, flow_b, clipped = _scene()
    own = []
    for f in (flow_a, flow_b, -flow_a, -flow_b):
        f = f.clone()
        f[:, 0, clipped[0], clipped[1]] += 0.3
        own.append(f)
    motion = fit_motions(lin[:, 1], [own[0], own[1]])
    trust = motion_trust(lin[:, 1], lin[:, 0], lin[:, 2], own[:2], motion[:, 0], motion[:, 1])
    assert float(trust) >= TRUST_MIN
    args = (lin[:, 1], lin[:, 0], lin[:, 2], tuple(own), motion[:, 0], motion[:, 1],
            torch.tensor([True]))
    inner = (slice(26, 38), slice(36, 60))

    def error(out: tuple[torch.Tensor, ...]) -> float:
        return float((out[0] - flow_a)[..., inner[0], inner[1]].abs().max())
    assert abs(error(fill_global_motion(*args)) - 0.3) < 1e-4
    assert error(fill_global_motion(*args, trust=trust)) < 1e-3
    assert abs(error(fill_global_motion(*args, trust=trust, trusted_only=True)) - 0.3) < 1e-4
    assert abs(error(fill_global_motion(*args, trust=torch.tensor([TRUST_MIN - 0.01]))) - 0.3) < 1e-4


def test_where_one_neighbour_sees_a_clipped_pixel_only_trusted_fits_fill_it() -> None:
    # the clipped block reaches the left edge: there frame a's warp (4 px to the left) leaves
    # the frame and only frame b sees the pixels, which no agreement test can check
    lin, flow_a, flow_b, _ = _scene()
    clipped = (slice(20, 44), slice(0, 40))
    lin = lin.clone()
    lin[:, 1, :, clipped[0], clipped[1]] = 1.0
    own = _own_flows(flow_a, flow_b, clipped)
    motion = fit_motions(lin[:, 1], [own[0], own[1]])
    trust = motion_trust(lin[:, 1], lin[:, 0], lin[:, 2], own[:2], motion[:, 0], motion[:, 1])
    assert float(trust) >= TRUST_MIN
    args = (lin[:, 1], lin[:, 0], lin[:, 2], own, motion[:, 0], motion[:, 1],
            torch.tensor([True]))
    band = (slice(26, 38), slice(0, 2))  # a's warp is out of the frame here, b's is not
    untrusted = fill_global_motion(*args)  # (out of the frame is a soft mask: a faint rim)
    torch.testing.assert_close(untrusted[1][..., band[0], band[1]],
                               own[1][..., band[0], band[1]], atol=0.01, rtol=0)
    trusted = fill_global_motion(*args, trust=trust)
    torch.testing.assert_close(trusted[1][..., band[0], band[1]],
                               flow_b[..., band[0], band[1]], atol=1e-3, rtol=0)
    # frame a, whose warp leaves the frame there, keeps its own flow
    torch.testing.assert_close(trusted[0][..., band[0], band[1]],
                               own[0][..., band[0], band[1]], atol=0.01, rtol=0)
    # inside, where both see, the tested fill is the same either way
    inner = (slice(26, 38), slice(12, 34))
    torch.testing.assert_close(trusted[0][..., inner[0], inner[1]],
                               untrusted[0][..., inner[0], inner[1]], atol=0, rtol=0)
    # a wrong motion earns no trust
    wrong = torch.tensor([[[1.0, 0.0, 5.0], [0.0, 1.0, 3.0], [0.0, 0.0, 1.0]]])
    assert float(motion_trust(lin[:, 1], lin[:, 0], lin[:, 2], own[:2], wrong,
                              inverse_homography(wrong))) < TRUST_MIN


def test_a_right_fit_earns_trust_where_the_own_flows_are_nearly_right_too() -> None:
    # noisy dark neighbours, and own flows a fraction of a pixel off in the clipped block, as
    # the search leaves them: the neighbours agree about as well with either pair there, so
    # without the tolerance the noise decides each pixel and the right fit earns no trust
    lin, flow_a, flow_b, clipped = _scene()
    g = torch.Generator().manual_seed(3)
    lin = lin.clone()
    for i in (0, 2):
        lin[:, i] = (lin[:, i] + 0.002 * torch.randn(lin[:, i].shape, generator=g)).clamp_min(0)
    own = [f.clone() for f in (flow_a, flow_b, -flow_a, -flow_b)]
    for f, dx in zip(own, (0.3, 0.3, -0.3, -0.3)):
        f[:, 0, clipped[0], clipped[1]] += dx
    motion = torch.eye(3).repeat(1, 2, 1, 1)  # [1, 2, 3, 3]: the true translations
    motion[0, 0, 0, 2], motion[0, 1, 0, 2] = float(flow_a[0, 0, 0, 0]), float(flow_b[0, 0, 0, 0])
    torch.testing.assert_close(motion_field(motion[:, 0], (64, 96)), flow_a, atol=1e-4, rtol=0)
    trust = motion_trust(lin[:, 1], lin[:, 0], lin[:, 2], own[:2], motion[:, 0], motion[:, 1])
    assert float(trust) >= TRUST_MIN
    # no tolerance (what a pair with a frame two away gets): the noise decides, and it is lost
    assert float(motion_trust(lin[:, 1], lin[:, 0], lin[:, 2], own[:2], motion[:, 0],
                              motion[:, 1], tolerance=0.0)) < TRUST_MIN


def test_the_fits_refined_on_the_images_mend_a_fit_to_a_wrong_flow() -> None:
    lin, flow_a, flow_b, clipped = _scene()
    own = list(_own_flows(flow_a, flow_b, clipped))
    own[0] = own[0] + torch.tensor([1.5, 1.0]).view(1, 2, 1, 1)  # off by 1.8 px everywhere
    fitted = fit_motions(lin[:, 1], [own[0]])
    refined = fit_motions(lin[:, 1], [own[0]], frames=[lin[:, 0]],
                          gains=torch.tensor([[8.0]]))
    inner = (slice(8, -8), slice(12, -12))
    err = lambda m: float((motion_field(m, (64, 96)) - flow_a)  # noqa: E731
                          [..., inner[0], inner[1]].norm(dim=1).mean())
    assert err(fitted[:, 0]) > 1.5
    assert err(refined[:, 0]) < 0.1


def test_tiles_see_the_whole_frames_motion(one_thread) -> None:
    net = tiny_net(2)
    lin, flow_a, flow_b, clipped = _scene(96, 192)
    own = _own_flows(flow_a, flow_b, clipped)
    ldr = get_response("srgb").forward(lin.clamp(0, 1))
    ev = torch.tensor([[-2.0, 1.0, -2.0]])
    zero = torch.zeros_like(flow_a)
    _, motion, trust = net.window_fits(list(lin.unbind(1)), ev, [own[0], zero, own[1]])
    assert trust.shape == (1, 1) and float(trust) >= TRUST_MIN
    flows = Flows(torch.stack([own[0], zero, own[1]], 1), torch.stack([own[2], zero, own[3]], 1),
                  None, motion, trust)
    frames = Frames(ldr, lin, ev)
    with torch.inference_mode():
        full = net(frames, flows)
        without = net(frames, Flows(flows.ref_to, flows.to_ref))["hdr"]
        off = net(frames, flows, ablation=Ablation(global_motion=False))["hdr"]
        tiled = net(frames, flows, tile=48)["hdr"]
    # the hypothesis ran: the filled flows are the true ones inside the block
    inner = (slice(26, 38), slice(36, 60))
    torch.testing.assert_close(full["flow_ref_to"][:, 0, :, inner[0], inner[1]],
                               flow_a[..., inner[0], inner[1]], atol=1e-3, rtol=0)
    assert float((full["hdr"] - without).abs().max()) > 1e-3
    torch.testing.assert_close(off, without, atol=0, rtol=0)
    rel = float(((tiled - full["hdr"]).abs() / full["hdr"].abs().clamp_min(0.01)).max())
    assert rel <= 1e-3


def test_with_a_neighbour_two_frames_away_only_a_trusted_frame_is_filled() -> None:
    """``trusted_only`` (3 exposures): the same tested fill where the frame's fits have earned
    trust, none at all where they have not."""
    lin, flow_a, flow_b, clipped = _scene()
    own = _own_flows(flow_a, flow_b, clipped)
    motion = fit_motions(lin[:, 1], [own[0], own[1]])
    args = (lin[:, 1], lin[:, 0], lin[:, 2], own, motion[:, 0], motion[:, 1],
            torch.tensor([True]))
    trust = motion_trust(lin[:, 1], lin[:, 0], lin[:, 2], own[:2], motion[:, 0], motion[:, 1])
    assert float(trust) >= TRUST_MIN
    plain = fill_global_motion(*args)
    trusted = fill_global_motion(*args, trust=trust, trusted_only=True)
    inner = (slice(26, 38), slice(36, 60))
    torch.testing.assert_close(trusted[0][..., inner[0], inner[1]],
                               flow_a[..., inner[0], inner[1]], atol=1e-3, rtol=0)
    for t, p in zip(trusted, plain):
        torch.testing.assert_close(t, p, atol=0, rtol=0)
    untrusted = fill_global_motion(*args, trust=torch.tensor([TRUST_MIN - 0.01]),
                                   trusted_only=True)
    assert all(u is o for u, o in zip(untrusted, own))
    assert all(u is o for u, o in zip(fill_global_motion(*args, trusted_only=True), own))
    # per row: of two copies of the frame, only the trusted one is filled
    two = lambda x: tuple(map(two, x)) if isinstance(x, tuple) else torch.cat([x, x], 0)  # noqa: E731
    both = fill_global_motion(*(two(a) for a in args[:6]), torch.tensor([True, True]),
                              trust=torch.tensor([TRUST_MIN - 0.01, float(trust)]),
                              trusted_only=True)
    for got, t, o in zip(both, trusted, own):
        torch.testing.assert_close(got[:1], o, atol=0, rtol=0)
        torch.testing.assert_close(got[1:], t, atol=1e-6, rtol=0)


@pytest.mark.parametrize("k", [2, 3])
def test_the_network_gates_the_fill_by_trust_only_with_3_exposures(k, monkeypatch) -> None:
    """The network asks for ``trusted_only`` exactly when a neighbour is two frames away."""
    import hdrnet.models.network as network

    seen = []

    def spy(*args, **kwargs):
        seen.append(kwargs["trusted_only"])
        return fill_global_motion(*args, **kwargs)

    monkeypatch.setattr(network, "fill_global_motion", spy)
    ev = torch.tensor([{2: [-2.0, 1.0, -2.0], 3: [-2.0, 0.0, 2.0, -2.0, 0.0]}[k]])
    radiance = torch.rand(1, 1, 3, 32, 32, generator=torch.Generator().manual_seed(0)) * 0.2
    radiance[..., 8:24, 8:24] = 2.0  # a light: the bright reference clips there
    lin = (radiance * torch.exp2(ev)[..., None, None, None]).clamp(0.0, 1.0)
    with torch.no_grad():
        tiny_net(k)(Frames(get_response("srgb").forward(lin), lin, ev))
    assert seen and set(seen) == {k > 2}


def test_the_network_fits_motions_only_when_configured() -> None:
    net = tiny_net(2)
    lin, *_ = _scene(64, 64)
    ldr = get_response("srgb").forward(lin.clamp(0, 1))
    frames = Frames(ldr, lin, torch.tensor([[-2.0, 1.0, -2.0]]))
    with torch.no_grad():
        flows, _ = net.window_flows(frames)
        assert flows.motion is not None and flows.motion.shape == (1, 3, 3, 3)
        off, _ = net.window_flows(frames, ablation=Ablation(global_motion=False))
        assert off.motion is None


def test_both_shipped_models_run_it() -> None:
    from hdrnet.inference import load_model

    assert load_model(None, 2).global_motion
    assert load_model(None, 3).global_motion  # its fill gated by trust (trusted_only)


def test_the_global_candidate_mends_a_region_the_search_got_wrong() -> None:
    from hdrnet.models.global_motion import with_global_candidate

    g = torch.Generator().manual_seed(3)
    h, w, v = 64, 96, 5
    big = F.interpolate(torch.rand(1, 3, h // 4 + 4, w // 4 + 4, generator=g),
                        size=(h + 16, w + 16), mode="bicubic").clamp(0, 1)
    a, b = big[..., 8:8 + h, 8:8 + w], big[..., 8:8 + h, 8 + v:8 + v + w]  # b(q) = a(q + v)
    imgs = torch.cat([a, b], 0)
    true = torch.zeros(2, 2, h, w)
    true[0, 0], true[1, 0] = -v, v  # a->b, b->a
    flow = true.clone()
    flow[..., 20:40, 30:60] = 0.0  # a region the search got wrong as a whole
    out = with_global_candidate(imgs, flow)
    inside = (..., slice(24, 36), slice(36, 54))
    # the robust fit, not quite blind to the wrong region: within 0.05 px
    torch.testing.assert_close(out[inside], true[inside], atol=0.05, rtol=0)
    # where the flow was right it stays right (taken over only where the fit, within 0.05 px
    # of it, happens to match a little better)
    torch.testing.assert_close(out[..., :16, :], flow[..., :16, :], atol=0.05, rtol=0)
    # gradients reach the flow it started from
    start = flow.clone().requires_grad_(True)
    with_global_candidate(imgs, start).sum().backward()
    torch.testing.assert_close(start.grad, torch.ones_like(start))


def test_fits_of_half_precision_flows_are_float32_homographies() -> None:
    hom = torch.tensor([[[1.01, 0.002, 7.25], [-0.003, 1.004, 1.5], [0.0, 0.0, 1.0]]])
    size = (1080, 1920)
    want = motion_field(hom, size)
    step = 16
    for dtype in (torch.bfloat16, torch.float16):
        got = fit_homography(want[..., ::step, ::step].to(dtype),
                             torch.ones(1, 1, 68, 120), step)
        # a half-precision 1.01 is off by 0.4 %, 8 px across a 1080p frame: fits stay float32
        assert got.dtype == torch.float32
        # only the samples' own rounding (|flow| < 27 px: bf16 steps of 1/8 px) remains
        assert float((motion_field(got, size) - want).abs().max()) < 0.15


def test_panning_samples_move_by_a_homography_with_exact_flows() -> None:
    from hdrnet.data.datasets import PanningHDRVideoDataset
    from hdrnet.models.global_motion import fit_homography

    ds = PanningHDRVideoDataset(2, (64, 96), (-2.0, 1.0), seed=11, pan=5.0, phase=1)
    s = ds[0]
    assert torch.equal(s["ldr"], ds[0]["ldr"])  # deterministic
    assert float(s["ev"][1]) == 1.0
    c = 1
    for i in (0, 2):
        flow, back = s["flow_ref_to"][i:i + 1], s["flow_to_ref"][i:i + 1]
        assert 4.0 < float(flow[0, 0].abs().mean()) < 6.0
        # forward and backward flows undo each other, inside the frame
        round_trip = flow + backward_warp(back, flow)
        assert float(round_trip[..., 4:-4, 12:-12].abs().max()) < 1e-3
        # a homography explains them; the best affine motion does not
        hom = fit_homography(flow[..., ::2, ::2], torch.ones(1, 1, 32, 48), step=2)
        assert hom[0, 2, :2].abs().max() > 0
        assert float((motion_field(hom, (64, 96)) - flow).abs().max()) < 0.05
    # the neighbour at the oracle's exposure, warped onto the reference, is the oracle's instant
    warped = backward_warp(s["lin"][c - 1:c], s["flow_ref_to"][c - 1:c])
    inside = (..., slice(4, -4), slice(16, -16))
    aligned = float((warped - s["oracle_lin"][:1])[inside].abs().mean())
    unaligned = float((s["lin"][c - 1:c] - s["oracle_lin"][:1])[inside].abs().mean())
    assert aligned < 0.5 * unaligned


def test_a_panning_sample_with_a_moving_object_keeps_exact_flows() -> None:
    from hdrnet.data.datasets import PanningHDRVideoDataset

    kw = {"pan": 6.0, "phase": 1}  # a bright reference, darker neighbours: little clips
    plain = PanningHDRVideoDataset(1, (96, 128), (-2.0, 1.0), seed=3, **kw)[0]
    moving = PanningHDRVideoDataset(1, (96, 128), (-2.0, 1.0), seed=3, moving_object=True, **kw)[0]
    obj = (plain["hdr"] - moving["hdr"]).abs().amax(0) > 1e-6  # the object at the reference
    assert 0.005 < float(obj.float().mean()) < 0.5
    # the object moves on its own: its pixels' flows are not the pan's
    differs = (plain["flow_ref_to"] - moving["flow_ref_to"]).norm(dim=1) > 0.5  # [N, H, W]
    assert bool(differs[0][obj].any()) and not bool(differs[0][~obj].any())
    # the two neighbours share an exposure: warped by the true flows they agree where both
    # see the reference's pixel, the object's included
    wa, wb = (backward_warp(moving["lin"][i:i + 1], moving["flow_ref_to"][i:i + 1])[0]
              for i in (0, 2))
    seen = ((moving["occ_ref_to"][0, 0] < 0.5) & (moving["occ_ref_to"][2, 0] < 0.5)
            & (torch.maximum(wa, wb).amax(0) < 0.95) & (torch.minimum(wa, wb).amax(0) > 0.1))
    gap = (wa - wb).abs().mean(0)  # the noise of two 8-bit frames, and motion edges
    assert int((seen & obj).sum()) > 100
    assert float(gap[seen & obj].mean()) < 1.5 * float(gap[seen & ~obj].mean()) + 0.005
    # the scene behind the object in a neighbour is occluded there
    assert float(moving["occ_ref_to"].mean()) > float(plain["occ_ref_to"].mean())


def test_every_view_of_a_pan_samples_the_scene_alike() -> None:
    """The reference is as sharp as its neighbours (each pixel the mean of 2x2 samples, the
    scene at a sub-pixel offset from every view): its high-frequency energy over theirs
    stays within 0.8-1.25 in each of 12 windows. When it sampled the scene at the scene's
    own pixels and its neighbours between them, it was 1.19-1.71 in every one."""
    from hdrnet.data.datasets import PanningHDRVideoDataset

    def detail(x: torch.Tensor) -> float:  # Laplacian energy of the luminance, relative
        y = x.mean(0)
        lap = 4 * y[1:-1, 1:-1] - y[:-2, 1:-1] - y[2:, 1:-1] - y[1:-1, :-2] - y[1:-1, 2:]
        return float((lap ** 2).mean() / (y ** 2).mean())

    for evs in ((-2.0, 1.0), (-2.0, 0.0, 2.0)):
        ds = PanningHDRVideoDataset(12, (128, 192), evs, seed=11, pan_range=(1.0, 6.0))
        for i in range(len(ds)):
            frames, _ = ds.render(i)
            energy = [detail(f) for f in frames]
            c = len(energy) // 2
            others = (sum(energy) - energy[c]) / (len(energy) - 1)
            assert 0.8 < energy[c] / others < 1.25, (evs, i, energy)


def test_a_far_frames_motion_continues_the_adjacent_ones_where_its_own_flow_is_wrong() -> None:
    # a camera turning at a constant rate: the frame d away moves by H^d; the far frames'
    # flows point the wrong way (as a search over twice the motion can end)
    h, w = 96, 128
    src = _texture(h, w)
    homs = {d: _turning_camera(0.08 * d, 100.0, (63.5, 47.5)) for d in (-2, -1, 1, 2)}
    frames = {d: backward_warp(src, motion_field(inverse_homography(m), (h, w)))
              for d, m in homs.items()}
    offsets = [-2, -1, 0, 1, 2]
    flows = [motion_field(homs[d], (h, w)) * (-1.0 if abs(d) == 2 else 1.0) if d else
             torch.zeros(1, 2, h, w) for d in offsets]
    lin = [frames[d] if d else None for d in offsets]
    gains = torch.ones(1, 5)
    inner = (slice(16, -16), slice(24, -24))
    err = lambda m, d: float((motion_field(m, (h, w)) - motion_field(homs[d], (h, w)))  # noqa: E731
                             [..., inner[0], inner[1]].norm(dim=1).mean())
    alone = fit_motions(src, flows, frames=lin, gains=gains)
    continued = fit_motions(src, flows, frames=lin, gains=gains, offsets=offsets)
    for i, d in enumerate(offsets):
        if abs(d) == 2:  # the fit to its own flow is far off; the continued start is right
            assert err(alone[:, i], d) > 5.0
            assert err(continued[:, i], d) < 0.1
        elif d:  # the adjacent frames are as before
            torch.testing.assert_close(continued[:, i], alone[:, i])
    # the continued motions themselves: H^2 from the same side, (H^-1)^2 from the other
    pred = constant_velocity([homs[-2], homs[-1], torch.eye(3)[None], homs[1], homs[2]],
                             offsets, 0)
    assert len(pred) == 2
    for m in pred:
        assert err(m, -2) < 0.01


def test_the_best_start_is_the_candidate_whose_warp_matches() -> None:
    h, w = 64, 96
    src = _texture(h, w)
    hom = _turning_camera(0.1, 80.0, (47.5, 31.5))
    dst = backward_warp(src, motion_field(inverse_homography(hom), (h, w)))
    wrong = inverse_homography(hom)
    got = best_start(src, dst, [wrong, hom, torch.eye(3)[None]], torch.ones(1, 1, h, w))
    torch.testing.assert_close(got, hom)
    # a margin keeps the first unless another beats it by that fraction of its cost
    close = hom.clone()
    close[0, 0, 2] += 0.02  # a fiftieth of a pixel off: about the same cost
    assert torch.equal(best_start(src, dst, [close, hom], torch.ones(1, 1, h, w), margin=0.05),
                       close)


def test_a_power_of_a_turn_is_the_turn_by_that_fraction() -> None:
    size, centre = (96, 128), (63.5, 47.5)
    turn = _turning_camera(0.3, 100.0, centre)
    for p in (0.5, 1 / 3, 2 / 3, -0.5):
        torch.testing.assert_close(homography_power(turn, p, size),
                                   _turning_camera(0.3 * p, 100.0, centre), atol=1e-5, rtol=0)
    half = homography_power(turn, 0.5, size)
    twice = half @ half
    torch.testing.assert_close(twice / twice[:, 2:, 2:], turn, atol=1e-5, rtol=0)
    # a shift (a defective matrix: no eigenvector basis) goes to that fraction of the shift
    shift = torch.tensor([[[1.0, 0.0, 30.0], [0.0, 1.0, -12.0], [0.0, 0.0, 1.0]]])
    torch.testing.assert_close(homography_power(shift, 2 / 3, size),
                               torch.tensor([[[1.0, 0.0, 20.0], [0.0, 1.0, -8.0], [0.0, 0.0, 1.0]]]),
                               atol=1e-4, rtol=0)
    torch.testing.assert_close(homography_power(torch.eye(3)[None], 0.5, size), torch.eye(3)[None])


def _clipped_pan(h: int = 96, w: int = 128, angles=(-0.06, 0.06), level: float = 2.5):
    """A camera turning over a texture (by ``angles`` from the reference to the frames before
    and after it: at a constant rate by default): the reference (its view, ``level`` times the
    scene) bright enough to clip over most of the frame, and its two darker neighbours (half
    the scene), which see it all; linear values (1, 3, h, w), and the true motions
    ref -> before, ref -> after."""
    scene = _texture(h, w).expand(1, 3, h, w)
    homs = [_turning_camera(t, 100.0, ((w - 1) / 2, (h - 1) / 2)) for t in angles]
    a, b = (backward_warp(scene, motion_field(inverse_homography(m), (h, w))) for m in homs)
    ref = (scene * level).clamp(max=1.0)  # at 2.5, 0.4 and up clips: most of the frame
    return ref, a * 0.5, b * 0.5, homs


def test_where_the_reference_clips_the_motion_between_its_neighbours_replaces_wrong_fits(
) -> None:
    h, w = 96, 128
    ref, a, b, (true_a, true_b) = _clipped_pan(h, w)
    inner = (slice(16, -16), slice(24, -24))
    err = lambda m, t: float((motion_field(m, (h, w)) - motion_field(t, (h, w)))  # noqa: E731
                             [..., inner[0], inner[1]].norm(dim=1).mean())
    # fits to a reference that sees little: both about 3 px off, the same way (as a fit that
    # follows an object moving on its own is), so their difference is nearly right
    wrong_a, wrong_b = true_a.clone(), true_b.clone()
    wrong_a[0, 0, 2] += 3.0
    wrong_b[0, 0, 2] += 3.5
    gains = (torch.tensor([5.0]), torch.tensor([5.0]))  # the neighbours are 5x darker
    got_a, got_b = neighbour_pair(ref, a, b, wrong_a, wrong_b, 1, gains)
    assert err(wrong_a, true_a) > 2.5 and err(wrong_b, true_b) > 2.5
    assert err(got_a, true_a) < 0.1 and err(got_b, true_b) < 0.1
    # right fits stay as they are: the neighbours' pair is not clearly better
    kept = neighbour_pair(ref, a, b, true_a, true_b, 1, gains)
    assert torch.equal(kept[0], true_a) and torch.equal(kept[1], true_b)
    # a camera that speeds up: the neighbours' pair makes them agree, but misplaces
    # the reference by about 3 px, which its well-exposed part shows (a reference that
    # clips from 0.5 up, so that it has some); the fits stay
    ref, a, b, (true_a, true_b) = _clipped_pan(h, w, (-0.03, 0.09), level=2.0)
    off_b = true_b.clone()
    off_b[0, 0, 2] += 1.0
    kept = neighbour_pair(ref, a, b, true_a, off_b, 1, (torch.tensor([4.0]), torch.tensor([4.0])))
    assert torch.equal(kept[0], true_a) and torch.equal(kept[1], off_b)
    # neighbours one frame before and two after (3 exposures): a third and two thirds of the
    # way, at constant velocity
    ref, a, b, (true_a, true_b) = _clipped_pan(h, w, (-0.04, 0.08))
    got_a, got_b = neighbour_pair(ref, a, b, wrong_a, wrong_b, 1, gains, (-1, 2))
    assert err(got_a, true_a) < 0.1 and err(got_b, true_b) < 0.1


@pytest.mark.parametrize("k", [2, 3])
def test_the_network_tries_the_neighbours_motion_for_every_missing_exposure(k, monkeypatch
                                                                           ) -> None:
    """Once per missing exposure of a bright reference's window (whose neighbours lie on both
    sides of it), at their offsets; ``Ablation(neighbour_motion=False)`` switches it off."""
    import hdrnet.models.global_motion as global_motion

    calls = []

    def spy(*args):
        calls.append(args[-1])
        return neighbour_pair(*args)

    monkeypatch.setattr(global_motion, "neighbour_pair", spy)
    ev = torch.tensor([{2: [-2.0, 1.0, -2.0], 3: [-2.0, 0.0, 2.0, -2.0, 0.0]}[k]])
    radiance = torch.rand(1, 1, 3, 32, 32, generator=torch.Generator().manual_seed(0)) * 0.2
    radiance[..., 8:24, 8:24] = 2.0  # a light: the bright reference clips there
    lin = (radiance * torch.exp2(ev)[..., None, None, None]).clamp(0.0, 1.0)
    frames = Frames(get_response("srgb").forward(lin), lin, ev)
    net = tiny_net(k)
    expected = {2: [(-1, 1)], 3: [(-2, 1), (-1, 2)]}[k]
    with torch.no_grad():
        net.window_flows(frames)
        assert sorted(calls) == expected
        net.window_flows(frames, ablation=Ablation(neighbour_motion=False))
        assert sorted(calls) == expected
