"""``--exposures auto``: the cycle and EV gaps found from synthetic clips with known exposures
(several responses, noise, motion), refusals on weak evidence, EXIF exposure times, the CLI."""

import numpy as np
import pytest
import torch
from conftest import make_clip

from hdrnet.cli.reconstruct import main as reconstruct
from hdrnet.data.synthetic import CameraParams, SceneConfig, generate_clip, render_exposures
from hdrnet.exposure_estimation import (
    DARKEST_EV,
    estimate_cycle,
    exif_exposures,
    pair_steps,
    tone_quantiles,
)
from hdrnet.io import InputError, LDRSequence, read_exr, write_ldr
from hdrnet.photometry import GammaResponse, NoiseModel, SigmoidResponse, SRGBResponse

#: the issue's bar: every gap within 0.1 EV
GAP_TOLERANCE = 0.1

CASES = [  # cycle, response, motion, bits, seed
    ((-2.0, 1.0), SRGBResponse(), "slow", 8, 1),
    ((-1.5, 1.5), GammaResponse(2.2), "normal", 8, 2),
    ((-3.0, 0.0), SigmoidResponse(0.9, 0.6), "normal", 10, 3),
    ((-1.0, 1.0), GammaResponse(1.9), "slow", 8, 4),
    ((-2.0, 0.0, 2.0), SRGBResponse(), "normal", 8, 5),
    ((-3.0, -1.0, 1.5), GammaResponse(2.4), "slow", 8, 6),
    ((-2.0, -0.5, 1.0), SigmoidResponse(0.8, 0.55), "normal", 10, 7),
]


def _render(cycle, response, motion, bits, seed, frames=16, size=(192, 256)):
    clip = generate_clip(frames, *size, seed=seed, config=SceneConfig(motion=motion))
    camera = CameraParams(response=response, noise=NoiseModel(shot=1e-3, read=2e-3), bits=bits,
                          gain=1.1, white_balance=(1.1, 1.0, 0.9))
    evs = torch.tensor([cycle[i % len(cycle)] for i in range(frames)])
    ldr = render_exposures(clip.hdr, evs, camera, torch.Generator().manual_seed(seed))
    return [f.permute(1, 2, 0).numpy() for f in ldr]


@pytest.mark.parametrize("cycle,response,motion,bits,seed", CASES)
def test_cycle_and_gaps_found_from_frames(cycle, response, motion, bits, seed, one_thread):
    frames = _render(cycle, response, motion, bits, seed)
    found, confidence, uncertainty = estimate_cycle(tone_quantiles(frames), response)
    assert len(found) == len(cycle)  # the cycle length exactly
    assert min(found) == pytest.approx(DARKEST_EV)  # the stated offset convention
    true = np.array(cycle) - min(cycle) + DARKEST_EV
    assert np.abs(np.array(found) - true).max() <= GAP_TOLERANCE, (found, true)
    assert confidence >= 0.8 and uncertainty <= 0.05


def test_cycle_starting_mid_way_is_found_from_the_first_frame(one_thread):
    frames = _render((-2.0, 0.0, 2.0), SRGBResponse(), "slow", 8, 11)[1:]  # starts at EV 0
    found, _, _ = estimate_cycle(tone_quantiles(frames), "srgb")
    np.testing.assert_allclose(found, [0.0, 2.0, -2.0], atol=GAP_TOLERANCE)


def test_no_alternation_is_refused(one_thread):
    frames = _render((0.0,), SRGBResponse(), "slow", 8, 12, frames=8)
    with pytest.raises(InputError, match="fit no 2- or 3-exposure cycle"):
        estimate_cycle(tone_quantiles(frames), "srgb", "clip/")


def test_frames_without_well_exposed_tones_are_refused_by_name(one_thread):
    frames = [np.full((64, 64, 3), 1.0 if i % 2 else 0.0, np.float32) for i in range(6)]
    steps, weak = pair_steps(tone_quantiles(frames), "srgb")
    assert steps == {} and weak == [0, 1, 2, 3, 4]
    with pytest.raises(InputError, match=r"clip/: .*only 0 of 5 .*frames 0-1, 1-2"):
        estimate_cycle(tone_quantiles(frames), "srgb", "clip/")


def test_unrelated_frames_are_refused(one_thread):
    rng = np.random.default_rng(0)
    frames = [rng.random((64, 64, 3)).astype(np.float32) ** rng.uniform(0.3, 3) for _ in range(9)]
    with pytest.raises(InputError, match="exposures auto"):
        estimate_cycle(tone_quantiles(frames), "srgb")


def test_exif_exposure_times(tmp_path):
    from PIL import Image
    from PIL.TiffImagePlugin import IFDRational

    rng = np.random.default_rng(1)
    times = [IFDRational(1, 400), IFDRational(1, 50)]
    for i in range(4):
        im = Image.fromarray((rng.random((16, 16, 3)) * 255).astype(np.uint8))
        exif = Image.Exif()
        exif.get_ifd(0x8769)[33434] = times[i % 2]  # ExposureTime lives in the Exif IFD
        im.save(tmp_path / f"f{i}.jpg", exif=exif, quality=95)
    paths = sorted(tmp_path.glob("*.jpg"))
    assert exif_exposures(paths) == pytest.approx([-2.0, 1.0, -2.0, 1.0])
    # TIFF: in the main IFD; ISO doubles the exposure of the second frame
    for i, iso in enumerate([100, 200, 100]):
        im = Image.fromarray((rng.random((16, 16, 3)) * 255).astype(np.uint8))
        im.save(tmp_path / f"t{i}.tif", tiffinfo={33434: IFDRational(1, 100), 34855: iso})
    assert exif_exposures(sorted(tmp_path.glob("*.tif"))) == pytest.approx([-2.0, -1.0, -2.0])
    (tmp_path / "f4.png").touch()
    assert exif_exposures(paths + [tmp_path / "f4.png"]) is None  # PNG: no EXIF here


def test_reconstruct_exposures_auto(tmp_path, tiny_weights, one_thread, capsys):
    clip = tmp_path / "clip"
    clip.mkdir()
    for i, frame in enumerate(_render((-2.0, 1.0), SRGBResponse(), "slow", 8, 21, frames=8,
                                      size=(96, 128))):
        write_ldr(clip / f"f{i:02d}.png", np.ascontiguousarray(frame), bits=8)
    out = tmp_path / "out"
    assert reconstruct([str(clip), "--exposures", "auto", "--output", str(out), "--model",
                        str(tiny_weights)]) == 0
    printed = capsys.readouterr().out
    assert "2-exposure cycle [-2.00, +1.0" in printed or "2-exposure cycle [-2.00, +0.9" in printed
    evs = [float(read_exr(out / f"f{i:02d}.exr")[1]["ev"]) for i in range(8)]
    assert evs[0] == evs[2] == -2.0 and abs(evs[1] - 1.0) <= GAP_TOLERANCE and evs[3] == evs[1]


def test_reconstruct_exposures_auto_refusal_is_one_line(tmp_path, tiny_weights, capsys):
    make_clip(tmp_path / "clip", frames=3)  # tiny, smooth: too little evidence
    seq = LDRSequence(tmp_path / "clip", exposures="0,1")
    assert len(seq) == 3
    code = reconstruct([str(tmp_path / "clip"), "--exposures", "auto", "--output",
                        str(tmp_path / "out"), "--model", str(tiny_weights), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "exposures auto" in err[0] and "clip" in err[0]
