"""Tests of the procedural HDR clip generator and its ground truth (hdrnet.data.synthetic)."""

from __future__ import annotations

import math
import re

import pytest
import torch
import torch.nn.functional as F

from hdrnet.data.bench import benchmark_generator
from hdrnet.data.synthetic import (
    CameraParams,
    SceneConfig,
    generate_clip,
    random_camera,
    render_exposures,
)
from hdrnet.photometry import (
    GammaResponse,
    LinearResponse,
    SigmoidResponse,
    SRGBResponse,
    tonemapped,
)

# Tolerances of the warp test, in μ-law units T(H / 2^2) (shared/DESIGN.md: the metrics'
# domain, log-like above ~1/5000 of the saturation point). Warping frame j onto frame i with the
# exact flow still resamples the textures twice (texture -> frame j, frame j -> frame i) with a
# bilinear kernel, which blurs sharp texture edges (two-tone patterns, dead-leaves discs, cast
# shadows, lights) differently in the two frames. Measured at 128x128 over 40 clips x 3 frame
# pairs: median error <= 0.0044, 99th percentile <= 0.060; shifting the exact flow by only
# 0.5 px raises the median by at least 2.6x. So: median < 0.005 (about 0.06 stop), 99th
# percentile < 0.08, and the exact flow must beat a half-pixel error by 2x (which catches
# convention slips that the absolute bounds alone might not).
WARP_MEDIAN_TOL = 5e-3
WARP_P99_TOL = 8e-2
#: Pixels dropped around layer edges and occlusions before comparing (alpha ramps ~1 px wide,
#: plus the bilinear footprint).
EDGE_MARGIN = 2


def warp(image: torch.Tensor, flow: torch.Tensor) -> torch.Tensor:
    """Backward warp (C, H, W) by flow (2, H, W) in pixels: bilinear, align_corners=True."""
    _, h, w = image.shape
    ys, xs = torch.meshgrid(torch.arange(h, dtype=image.dtype), torch.arange(w, dtype=image.dtype),
                            indexing="ij")
    gx = (xs + flow[0]) * (2.0 / (w - 1)) - 1.0
    gy = (ys + flow[1]) * (2.0 / (h - 1)) - 1.0
    grid = torch.stack([gx, gy], dim=-1)[None]
    return F.grid_sample(image[None], grid, mode="bilinear", padding_mode="zeros",
                         align_corners=True)[0]


def erode(mask: torch.Tensor, r: int) -> torch.Tensor:
    """Binary erosion of a (1, H, W) bool mask by a (2r+1)^2 square."""
    return (-F.max_pool2d(-mask[None].float(), 2 * r + 1, 1, r))[0] > 0.5


def comparable(clip, i: int, occ: torch.Tensor) -> torch.Tensor:
    """Pixels of frame i that are visible in the other frame and away from layer edges."""
    lab = clip.labels[i].float()[None, None]
    lo = -F.max_pool2d(-lab, 2 * EDGE_MARGIN + 1, 1, EDGE_MARGIN)
    hi = F.max_pool2d(lab, 2 * EDGE_MARGIN + 1, 1, EDGE_MARGIN)
    return (erode(occ < 0.5, EDGE_MARGIN) & (lo == hi)[0])[0]


def tone(x: torch.Tensor) -> torch.Tensor:
    return tonemapped(x, -2.0)


pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def clips128():
    return [generate_clip(3, 128, 128, seed=s) for s in (1, 2, 3)]


# ----------------------------------------------------------------------------- basics
def test_clip_shapes_and_values():
    clip = generate_clip(4, 48, 64, seed=0)
    assert clip.hdr.shape == (4, 3, 48, 64) and clip.hdr.dtype == torch.float32
    assert torch.isfinite(clip.hdr).all() and (clip.hdr >= 0).all()
    assert clip.labels.shape == (4, 48, 64) and clip.labels.dtype == torch.uint8
    flow, occ = clip.flow_occlusion(0, 3)
    assert flow.shape == (2, 48, 64) and flow.dtype == torch.float32
    assert occ.shape == (1, 48, 64) and set(occ.unique().tolist()) <= {0.0, 1.0}
    assert torch.equal(clip.flow(0, 3), flow)
    assert torch.equal(clip.occlusion(0, 3), occ)
    # the flow of a frame to itself is zero, nothing occluded
    assert clip.flow(2, 2).abs().max() < 1e-4
    assert clip.occlusion(2, 2).sum() == 0


def test_config_validation():
    with pytest.raises(ValueError, match=re.escape(
            "motion must be one of ['fast', 'normal', 'slow'] or pixels per frame, got "
            "'warp speed'")):
        SceneConfig(motion="warp speed")
    with pytest.raises(ValueError, match="^motion in pixels per frame must be >= 0, got -3.0$"):
        SceneConfig(motion=-3.0)
    with pytest.raises(ValueError, match=re.escape(
            "num_layers must be a range 0 <= lo <= hi <= 254, got (5, 2)")):
        SceneConfig(num_layers=(5, 2))
    with pytest.raises(ValueError, match="^frame size must be at least 8x8, got 256x4$"):
        SceneConfig(height=4)
    with pytest.raises(ValueError, match="^num_frames must be >= 1, got 0$"):
        generate_clip(0, 32, 32)
    with pytest.raises(IndexError, match="^frame 2 out of range for a clip of 2 frames$"):
        generate_clip(2, 32, 32).flow(0, 2)
    assert SceneConfig(motion="12.5").motion_px() == 12.5
    assert SceneConfig(height=128, width=512, motion="normal").motion_px() == pytest.approx(10.0)


def test_determinism():
    a = generate_clip(3, 64, 64, seed=7)
    b = generate_clip(3, 64, 64, seed=7)
    c = generate_clip(3, 64, 64, seed=8)
    assert torch.equal(a.hdr, b.hdr) and torch.equal(a.labels, b.labels)
    assert torch.equal(a.flow(0, 2), b.flow(0, 2))
    assert not torch.equal(a.hdr, c.hdr)
    # no global RNG is touched or used
    state = torch.random.get_rng_state()
    torch.manual_seed(123)
    d = generate_clip(3, 64, 64, seed=7)
    torch.manual_seed(456)
    e = generate_clip(3, 64, 64, seed=7)
    torch.random.set_rng_state(state)
    assert torch.equal(d.hdr, e.hdr) and torch.equal(d.hdr, a.hdr)


# ----------------------------------------------------------------------------- geometry
def test_deformation_inverse_round_trip(clips128):
    """from_layer inverts to_layer (fixed-point inversion of the deformation) to < 1e-3 px."""
    clip = clips128[0]
    pts = torch.rand(2, 500, generator=torch.Generator().manual_seed(0)) * 127.0
    for k in range(clip.num_layers):
        for t in clip.times.tolist():
            back = clip.from_layer(k, t, clip.to_layer(k, t, pts))
            assert (back - pts).abs().max() < 1e-3


def test_flow_maps_layer_points_exactly(clips128):
    """Where visible, p + flow(i, j) shows the same layer point u in frame j as p in frame i."""
    for clip in clips128:
        for i, j in ((1, 0), (1, 2), (0, 2)):
            flow, occ = clip.flow_occlusion(i, j)
            visible = (occ[0] < 0.5).reshape(-1)
            lab = clip.labels[i].reshape(-1).long()
            ys, xs = torch.meshgrid(torch.arange(128.0), torch.arange(128.0), indexing="ij")
            p = torch.stack([xs.reshape(-1), ys.reshape(-1)])
            q = p + flow.reshape(2, -1)
            for k in lab[visible].unique().tolist():
                sel = visible & (lab == k)
                ui = clip.to_layer(k, float(clip.times[i]), p[:, sel])
                uj = clip.to_layer(k, float(clip.times[j]), q[:, sel])
                assert (ui - uj).abs().max() < 1e-3
            # ... and that layer is the topmost one there: nearest labels agree almost everywhere
            qi = q.round().long()
            inside = visible & (qi[0] >= 0) & (qi[0] < 128) & (qi[1] >= 0) & (qi[1] < 128)
            lab_j = clip.labels[j][qi[1, inside], qi[0, inside]].long()
            assert (lab_j == lab[inside]).float().mean() > 0.98


def test_flow_warp_reproduces_frames(clips128):
    """warp(frame_j, flow(i, j)) ~ frame_i outside occlusions and layer edges."""
    for clip in clips128:
        for i, j in ((1, 0), (1, 2), (0, 2)):
            flow, occ = clip.flow_occlusion(i, j)
            valid = comparable(clip, i, occ)
            assert valid.float().mean() > 0.3
            err = (tone(warp(clip.hdr[j], flow)) - tone(clip.hdr[i])).abs()[:, valid]
            assert err.median() < WARP_MEDIAN_TOL, (i, j, float(err.median()))
            assert err.flatten().quantile(0.99) < WARP_P99_TOL
            shifted = flow + torch.tensor([0.5, 0.0])[:, None, None]
            err_shift = (tone(warp(clip.hdr[j], shifted)) - tone(clip.hdr[i])).abs()[:, valid]
            assert err.median() < 0.5 * err_shift.median()


def test_flow_matches_project_warp(clips128):
    """The ground-truth flow follows the project's warp convention (hdrnet.models.warp)."""
    models_warp = pytest.importorskip("hdrnet.models.warp")
    clip = clips128[1]
    flow, occ = clip.flow_occlusion(1, 2)
    ours = warp(clip.hdr[2], flow)
    theirs = models_warp.backward_warp(clip.hdr[2][None], flow[None], padding_mode="zeros")[0]
    valid = comparable(clip, 1, occ)
    assert (ours - theirs).abs()[:, valid].max() < 1e-3 * ours[:, valid].max()


def test_forward_backward_consistency(clips128):
    """flow(i, j)(p) + flow(j, i)(p + flow(i, j)(p)) = 0 where p stays visible."""
    clip = clips128[2]
    fwd, occ = clip.flow_occlusion(1, 2)
    bwd = clip.flow(2, 1)
    valid = comparable(clip, 1, occ)
    loop = (fwd + warp(bwd, fwd)).norm(dim=0)[valid]
    assert loop.median() < 0.01
    assert loop.quantile(0.99) < 0.1


def test_occlusion_out_of_frame_and_disocclusion():
    clip = generate_clip(3, 96, 96, seed=4, config=SceneConfig(motion="fast"))
    flow, occ = clip.flow_occlusion(0, 2)
    ys, xs = torch.meshgrid(torch.arange(96.0), torch.arange(96.0), indexing="ij")
    qx, qy = xs + flow[0], ys + flow[1]
    outside = (qx < 0) | (qx > 95) | (qy < 0) | (qy > 95)
    assert outside.any()
    assert (occ[0][outside] == 1).all()
    # occlusion by layers: occluded pixels also inside the frame
    assert (occ[0][~outside] == 1).any()


# ----------------------------------------------------------------------------- photometry
def test_dynamic_range_at_least_16_stops():
    for seed in (0, 5):
        hdr = generate_clip(3, 128, 128, seed=seed).hdr.flatten()
        positive = hdr[hdr > 0]
        lo, hi = torch.quantile(positive, torch.tensor([1e-4, 1 - 1e-4]))
        assert math.log2(hi / lo) >= 16.0, (seed, float(lo), float(hi))
        assert math.log2(positive.max() / positive.min()) >= 16.0


def test_ev_camera_sees_clipped_highlights_and_noisy_shadows():
    """Levels suit an EV -2 / +1 pattern: highlights clip even at EV -2, shadows sit near the
    noise floor at EV -2 and are well exposed at EV +1."""
    hdr = generate_clip(3, 128, 128, seed=2).hdr
    dark, bright = hdr * 2.0**-2, hdr * 2.0**1
    assert (dark > 1.0).float().mean() > 1e-4  # clipped in the darkest frame
    assert (bright > 1.0).float().mean() > 0.02  # clipped in the bright frame
    assert (dark < 4e-3).float().mean() > 0.01  # within ~2 read-noise sigma of zero


def test_motion_magnitudes():
    """"normal" gives tens of pixels between frames at 256x256; presets are ordered."""
    peaks = []
    for seed in (0, 1, 2):
        clip = generate_clip(3, 256, 256, seed=seed, config=SceneConfig(motion="normal"))
        peaks.append(max(float(clip.flow(1, j).norm(dim=0).max()) for j in (0, 2)))
    assert min(peaks) > 10.0 and max(peaks) > 20.0, peaks
    means = []
    for motion in ("slow", "normal", "fast"):
        clip = generate_clip(3, 96, 96, seed=3, config=SceneConfig(motion=motion))
        means.append(float(clip.flow(1, 2).norm(dim=0).mean()))
    assert means[0] < means[1] < means[2], means
    still = generate_clip(3, 64, 64, seed=3, config=SceneConfig(motion=0.0))
    assert still.flow(0, 2).abs().max() < 1e-3
    assert torch.allclose(still.hdr[0], still.hdr[2], atol=1e-4, rtol=1e-4)


def test_render_exposures_follow_the_evs():
    """Mean linear exposure over unclipped pixels is 2^EV times the camera's radiance."""
    clip = generate_clip(3, 96, 96, seed=6)
    evs = torch.tensor([-2.0, 1.0, -2.0])
    camera = random_camera(torch.Generator().manual_seed(3))
    camera.bits = 16
    ldr = render_exposures(clip.hdr, evs, camera, torch.Generator().manual_seed(0))
    assert ldr.shape == clip.hdr.shape and ldr.min() >= 0 and ldr.max() <= 1
    lin = camera.response.inverse(ldr)
    radiance = camera.radiance(clip.hdr)
    for n, ev in enumerate(evs.tolist()):
        x = radiance[n] * 2.0**ev
        ok = (x > 0.05) & (x < 0.8)
        assert ok.sum() > 500
        ratio = lin[n][ok].sum() / radiance[n][ok].sum()
        assert ratio == pytest.approx(2.0**ev, rel=0.03)
    assert ldr[1].mean() > ldr[0].mean() and ldr[1].mean() > ldr[2].mean()
    with pytest.raises(ValueError, match=re.escape("evs must be (3,), got (2,)")):
        render_exposures(clip.hdr, evs[:2], camera)


def test_noiseless_camera_is_exact():
    clip = generate_clip(2, 32, 32, seed=1)
    camera = CameraParams(response=SRGBResponse(), noise=None, bits=None)
    ldr = render_exposures(clip.hdr, torch.tensor([-2.0, 1.0]), camera)
    x = clip.hdr * torch.tensor([0.25, 2.0])[:, None, None, None]
    expected = SRGBResponse()(x.clamp(0, 1))
    assert torch.allclose(ldr, expected, atol=1e-6)


def test_random_camera_distribution():
    cams = [random_camera(torch.Generator().manual_seed(s)) for s in range(40)]
    kinds = {type(c.response) for c in cams}
    assert kinds == {SRGBResponse, GammaResponse, SigmoidResponse}
    for c in cams:
        if isinstance(c.response, GammaResponse):
            assert 1.8 <= c.response.gamma <= 2.6
        if isinstance(c.response, SigmoidResponse):
            assert 0.7 <= c.response.n <= 1.0 and 0.5 <= c.response.sigma <= 0.7
        assert c.noise is not None and c.noise.shot > 0 and c.noise.read > 0
        assert c.bits in (8, 10)
    assert sum(c.bits == 8 for c in cams) > len(cams) / 2
    a = random_camera(torch.Generator().manual_seed(9))
    b = random_camera(torch.Generator().manual_seed(9))
    assert repr(a.response) == repr(b.response) and a.noise == b.noise and a.gain == b.gain
    assert not isinstance(a.response, LinearResponse)


def test_benchmark_generator_smoke():
    threads = torch.get_num_threads()
    assert benchmark_generator(n=1, size=48) > 0
    assert benchmark_generator(n=1, size=48, full_sample=False) > 0
    assert torch.get_num_threads() == threads


def test_fixed_phase_shows_the_same_scene_with_every_reference_exposure():
    from hdrnet.data.datasets import SyntheticHDRVideoDataset

    kw = dict(size=48, exposures=(-2.0, 0.0, 2.0), seed=7)
    sets = [SyntheticHDRVideoDataset(2, phase=p, **kw) for p in range(3)]
    for i in range(2):
        samples = [ds[i] for ds in sets]
        refs = sorted(float(s["ev"][2]) for s in samples)
        assert refs == [-2.0, 0.0, 2.0], i  # each exposure once as the reference
        for s in samples[1:]:
            assert torch.equal(s["hdr"], samples[0]["hdr"])  # the same scene and camera
    # the default cycles the phase with the index, as phase = index % K
    default = SyntheticHDRVideoDataset(2, **kw)
    assert torch.equal(default[1]["ldr"], sets[1][1]["ldr"])
    with pytest.raises(ValueError, match="phase must be None or 0..2"):
        SyntheticHDRVideoDataset(2, phase=3, **kw)


def test_noise_scale_scales_the_cameras_noise_and_nothing_else():
    from hdrnet.data.datasets import PanningHDRVideoDataset, SyntheticHDRVideoDataset
    from hdrnet.data.synthetic import random_camera

    full = random_camera(torch.Generator().manual_seed(4))
    tenth = random_camera(torch.Generator().manual_seed(4), noise_scale=0.1)
    assert tenth.noise.shot == pytest.approx(0.1 * full.noise.shot)
    assert tenth.noise.read == pytest.approx(0.1 * full.noise.read)
    assert (tenth.bits, tenth.gain, tenth.white_balance) == (full.bits, full.gain, full.white_balance)
    for make in (lambda **kw: SyntheticHDRVideoDataset(1, size=32, seed=3, **kw),
                 lambda **kw: PanningHDRVideoDataset(1, (32, 48), (-2.0, 1.0), seed=3, pan=2.0, **kw)):
        a, b, none = make()[0], make(noise_scale=0.1)[0], make(noise_scale=0.0)[0]
        torch.testing.assert_close(a["hdr"], b["hdr"], atol=0, rtol=0)  # the same scene
        # less noise: the frames lie closer to the noiseless ones
        err = [float((x["lin"] - none["lin"]).abs().mean()) for x in (a, b)]
        assert err[1] < 0.5 * err[0]
    with pytest.raises(ValueError, match="noise_scale"):
        SyntheticHDRVideoDataset(1, size=32, noise_scale=-1.0)
    with pytest.raises(ValueError, match="noise_scale"):
        random_camera(torch.Generator(), noise_scale=float("nan"))
    with pytest.raises(ValueError, match="one noise factor"):  # a range is drawn per sample
        random_camera(torch.Generator(), noise_scale=(0.1, 1.0))
