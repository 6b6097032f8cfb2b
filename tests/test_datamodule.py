"""Tests of the datasets, the data module and ``hdrnet synth`` (hdrnet.data)."""

from __future__ import annotations

import math
import re
from itertools import pairwise, product

import numpy as np
import pytest
import torch
from test_synthetic import WARP_MEDIAN_TOL, erode, warp

from hdrnet.cli.synth import main as synth_main
from hdrnet.data.datamodule import HDRVideoDataModule
from hdrnet.data.datasets import (
    SEED_STRIDE,
    CachedDataset,
    HDRFolderDataset,
    LDRClipDataset,
    SyntheticHDRVideoDataset,
    exposure_cycle,
    flip_rotate,
    oracle_exposures,
)
from hdrnet.data.synthetic import generate_clip
from hdrnet.photometry import tonemapped

SYNTH_KEYS = {"ldr", "lin", "ev", "hdr", "flow_ref_to", "flow_to_ref", "occ_ref_to", "has_flow",
              "oracle_ldr", "oracle_lin", "oracle_ev"}


def well_exposed_ratio(lin: torch.Tensor, ev: float, hdr: torch.Tensor) -> torch.Tensor:
    """Median of (lin / 2^ev) / hdr where the code is well exposed."""
    ok = (lin > 0.05) & (lin < 0.8)
    return ((lin[ok] / 2.0**ev) / hdr[ok].clamp_min(1e-8)).median()


pytestmark = pytest.mark.usefixtures("one_thread")


# ----------------------------------------------------------------------------- patterns
def test_exposure_cycle_and_oracle_order():
    assert exposure_cycle([-2, 1], phase=0, num_frames=3).tolist() == [1, -2, 1]
    assert exposure_cycle([-2, 1], phase=1, num_frames=3).tolist() == [-2, 1, -2]
    assert exposure_cycle([-2, 0, 2], phase=0, num_frames=5).tolist() == [0, 2, -2, 0, 2]
    assert exposure_cycle([-2, 0, 2], 1, 5, offset=0.5).tolist() == [2.5, -1.5, 0.5, 2.5, -1.5]
    # the exposure of frame c - d, d = 1..K-1
    assert oracle_exposures([-2, 0, 2], phase=0).tolist() == [2, 0]
    assert oracle_exposures([-2, 1], phase=1).tolist() == [-2]


@pytest.mark.parametrize("exposures", [(-2.0, 1.0), (-2.0, 0.0, 2.0)])
def test_synthetic_sample_contract(exposures):
    k = len(exposures)
    n, c = 2 * k - 1, k - 1
    ds = SyntheticHDRVideoDataset(2 * k, size=(48, 64), exposures=exposures, seed=3)
    phases = set()
    for i in range(len(ds)):
        s = ds[i]
        assert set(s) == SYNTH_KEYS
        assert s["ldr"].shape == s["lin"].shape == (n, 3, 48, 64)
        assert s["hdr"].shape == (3, 48, 64)
        assert s["flow_ref_to"].shape == s["flow_to_ref"].shape == (n, 2, 48, 64)
        assert s["occ_ref_to"].shape == (n, 1, 48, 64)
        assert s["oracle_ldr"].shape == s["oracle_lin"].shape == (k - 1, 3, 48, 64)
        assert s["ev"].shape == (n,) and s["oracle_ev"].shape == (k - 1,)
        assert s["has_flow"].dtype == torch.bool and s["has_flow"].ndim == 0 and s["has_flow"]
        assert all(v.dtype == torch.float32 for key, v in s.items() if key != "has_flow")
        assert 0 <= s["ldr"].min() and s["ldr"].max() <= 1
        assert 0 <= s["lin"].min() and s["lin"].max() <= 1
        assert s["flow_ref_to"][c].abs().max() == 0 and s["flow_to_ref"][c].abs().max() == 0
        assert s["occ_ref_to"][c].abs().max() == 0
        # the cycle runs along the frames; the oracle holds frame c-d's exposures
        evs = s["ev"].tolist()
        phase = exposures.index(evs[c])
        phases.add(phase)
        assert evs == exposure_cycle(exposures, phase, n).tolist()
        assert s["oracle_ev"].tolist() == [evs[c - d] for d in range(1, k)]
        # lin, ev and hdr agree: lin / 2^ev = hdr where well exposed
        assert well_exposed_ratio(s["lin"][c], evs[c], s["hdr"]) == pytest.approx(1, rel=0.05)
        for d in range(k - 1):
            ratio = well_exposed_ratio(s["oracle_lin"][d], float(s["oracle_ev"][d]), s["hdr"])
            assert ratio == pytest.approx(1.0, rel=0.05)
    assert phases == set(range(k))  # every phase of the cycle is a reference


def test_synthetic_dataset_determinism_and_seeds():
    a = SyntheticHDRVideoDataset(3, size=32, seed=0)
    b = SyntheticHDRVideoDataset(3, size=32, seed=0)
    other = SyntheticHDRVideoDataset(3, size=32, seed=1)
    for key in ("ldr", "hdr", "flow_ref_to", "oracle_ldr"):
        assert torch.equal(a[2][key], b[2][key])
    assert torch.equal(a[-1]["ldr"], a[2]["ldr"])
    assert not torch.equal(a[0]["hdr"], other[0]["hdr"])
    assert not torch.equal(a[0]["hdr"], a[1]["hdr"])
    assert a.sample_seed(2) == 2 and other.sample_seed(0) == SEED_STRIDE
    with pytest.raises(IndexError, match="^sample 3 out of range for 3 samples$"):
        a[3]
    with pytest.raises(ValueError, match=re.escape(
            "exposures must be at least two distinct EVs, got [-2.0, -2.0]")):
        SyntheticHDRVideoDataset(1, exposures=(-2.0, -2.0))
    with pytest.raises(ValueError, match="^ev_jitter must be >= 0, got -1.0$"):
        SyntheticHDRVideoDataset(1, ev_jitter=-1.0)
    with pytest.raises(ValueError, match=re.escape(
            "size must be (H, W) with H, W >= 8, got (4, 4)")):
        SyntheticHDRVideoDataset(1, size=(4, 4))


def test_ev_jitter_keeps_gaps():
    ds = SyntheticHDRVideoDataset(6, size=32, exposures=(-2.0, 1.0), ev_jitter=0.5)
    offsets = []
    for i in range(len(ds)):
        ev = ds[i]["ev"]
        assert abs(float(ev[1] - ev[0])) == pytest.approx(3.0, abs=1e-5)
        offsets.append(float(ev.min()) + 2.0)
    assert all(abs(o) <= 0.5 for o in offsets) and len({round(o, 4) for o in offsets}) > 3


# ----------------------------------------------------------------------------- augmentation
def _warp_error(frames: torch.Tensor, flows: torch.Tensor, occ: torch.Tensor, c: int, i: int):
    valid = erode(occ[i] < 0.5, 2)[0]

    def t(x: torch.Tensor) -> torch.Tensor:
        return tonemapped(x, -2.0)

    return (t(warp(frames[i], flows[i])) - t(frames[c])).abs()[:, valid]


def test_flip_rotate_keeps_flow_correct():
    """After every flip/rotation the flow still warps frame i onto the reference."""
    clip = generate_clip(3, 64, 64, seed=11)
    c = 1
    flows = torch.stack([clip.flow(c, i) for i in range(3)])
    occ = torch.stack([clip.occlusion(c, i) for i in range(3)])
    sample = {"hdr": clip.hdr[c], "ldr": clip.hdr, "flow_ref_to": flows, "occ_ref_to": occ,
              "ev": torch.zeros(3)}
    base = [_warp_error(clip.hdr, flows, occ, c, i).median() for i in (0, 2)]
    for hflip, vflip, rot in product((False, True), (False, True), range(4)):
        out = flip_rotate(sample, hflip, vflip, rot)
        assert torch.equal(out["ev"], sample["ev"])
        assert torch.equal(out["hdr"], out["ldr"][c])
        for i, b in zip((0, 2), base):
            err = _warp_error(out["ldr"], out["flow_ref_to"], out["occ_ref_to"], c, i)
            assert err.median() < WARP_MEDIAN_TOL
            # warping commutes with grid flips and quarter turns: the same errors
            assert err.median() == pytest.approx(float(b), abs=1e-5)
    # a wrong sign is caught by the same measure
    bad = dict(sample, flow_ref_to=flows * torch.tensor([-1.0, 1.0])[:, None, None])
    assert _warp_error(clip.hdr, bad["flow_ref_to"], occ, c, 0).median() > 2 * base[0]


def test_dataset_augmentation_is_a_flip_rotation_of_the_plain_sample():
    kw = {"num_samples": 4, "size": 48, "exposures": (-2.0, 1.0), "seed": 5}
    plain, aug = SyntheticHDRVideoDataset(**kw), SyntheticHDRVideoDataset(**kw, augment=True)
    changed = 0
    for i in range(len(plain)):
        p, a = plain[i], aug[i]
        matches = [t for t in product((False, True), (False, True), range(4))
                   if torch.equal(flip_rotate(p, *t)["ldr"], a["ldr"])]
        assert matches, "augmented sample is not a flip/rotation of the plain one"
        ref = flip_rotate(p, *matches[0])
        for key in SYNTH_KEYS:
            assert torch.allclose(ref[key], a[key]), key
        changed += not torch.equal(p["ldr"], a["ldr"])
    assert changed > 0


# ----------------------------------------------------------------------------- HDR folders
def _write_hdr_sequences(root, count=2, frames=4, size=(72, 96)):
    from hdrnet.io import write_exr

    for s in range(count):
        clip = generate_clip(frames, *size, seed=100 + s)
        for i in range(frames):
            # arbitrary source units (x 37) that the dataset must normalise away
            write_exr(root / f"seq{s}" / f"{i:05d}.exr", clip.hdr[i] * 37.0)


def test_hdr_folder_dataset(tmp_path):
    from hdrnet.io import InputError

    _write_hdr_sequences(tmp_path)
    (tmp_path / "short").mkdir()  # too short: ignored
    ds = HDRFolderDataset(tmp_path, exposures=(-2.0, 1.0), size=48, num_samples=4, seed=2)
    assert len(ds.sequences) == 2 and len(ds) == 4
    for i in range(len(ds)):
        s = ds[i]
        assert set(s) == SYNTH_KEYS
        assert s["ldr"].shape == (3, 3, 48, 48) and s["hdr"].shape == (3, 48, 48)
        assert not s["has_flow"] and s["flow_ref_to"].abs().max() == 0
        assert s["occ_ref_to"].abs().max() == 0
        # the window's 99.9th percentile lands within a stop (plus the camera's gain and white
        # balance jitter, < 0.4 stop) of the darkest exposure's saturation point
        level = torch.quantile(s["hdr"].amax(0).flatten(), 0.999)
        stops = math.log2(float(level)) - (-float(s["ev"].min()))
        assert -1.5 <= stops <= 1.5, stops
    assert torch.equal(ds[1]["ldr"], ds[1]["ldr"])
    with pytest.raises(InputError) as err:
        HDRFolderDataset(tmp_path / "short", size=48)
    assert str(err.value) == (f"{tmp_path / 'short'}: holds no sequence of at least 3 EXR "
                              "frames (one sub-folder of .exr files per sequence)")
    with pytest.raises(InputError) as err:
        HDRFolderDataset(tmp_path / "missing", size=48)
    assert str(err.value) == f"{tmp_path / 'missing'}: no such folder of HDR sequences"


# ----------------------------------------------------------------------------- synth CLI
def test_synth_cli_writes_a_readable_clip(tmp_path, capsys):
    from hdrnet.io import read_exr, read_ldr, read_sidecar

    out = tmp_path / "clip"
    rc = synth_main(["--output", str(out), "--frames", "5", "--size", "64x48",
                     "--exposures", "-2,1", "--seed", "2"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "preview.png" in printed and str(out / "gt") in printed
    names = [f"frame_{i:04d}" for i in range(5)]
    assert all((out / "ldr" / f"{n}.png").is_file() for n in names)
    assert read_sidecar(out / "ldr" / "exposures.csv", [f"{n}.png" for n in names]) == \
        [-2.0, 1.0, -2.0, 1.0, -2.0]
    image, attrs = read_exr(out / "gt" / "frame_0003.exr")
    assert image.shape == (48, 64, 3) and attrs["frame_index"] == 3 and attrs["ev"] == 1.0
    frame, bits = read_ldr(out / "ldr" / "frame_0001.png")
    assert bits == 8 and frame.shape == (48, 64, 3)
    fwd = np.load(out / "flow" / "fwd_0000.npy")
    bwd = np.load(out / "flow" / "bwd_0003.npy")
    assert fwd.shape == bwd.shape == (2, 48, 64) and fwd.dtype == np.float32
    assert not (out / "flow" / "fwd_0004.npy").exists()
    assert (out / "flow" / "occ_fwd_0000.png").is_file()
    assert (out / "flow" / "occ_bwd_0003.png").is_file()
    assert (out / "preview" / "frame_0004.png").is_file() and (out / "preview.png").is_file()

    # the written clip is a test set: LDRClipDataset windows of 3 frames
    for root in (out, tmp_path):  # the clip itself, or a folder of clips
        ds = LDRClipDataset(root, frames_per_sample=3, response="srgb")
        assert len(ds) == 3
        s = ds[1]  # reference frame 2
        assert ds.reference(1)[1] == "frame_0002"
        assert s["ldr"].shape == (3, 3, 48, 64) and s["ev"].tolist() == [1.0, -2.0, 1.0]
        assert torch.allclose(s["ldr"][0], torch.from_numpy(frame).permute(2, 0, 1))
        gt, _ = read_exr(out / "gt" / "frame_0002.exr")
        assert torch.equal(s["hdr"], torch.from_numpy(gt).permute(2, 0, 1))
        assert not s["has_flow"] and "oracle_ldr" not in s
        assert well_exposed_ratio(s["lin"][1], -2.0, s["hdr"]) == pytest.approx(1.0, rel=0.1)


def test_synth_cli_16_bit_and_spaced_negative_exposures(tmp_path):
    from hdrnet.io import read_ldr

    out = tmp_path / "c16"
    assert synth_main(["--output", str(out), "--frames", "2", "--size", "40",
                       "--exposures", "-3,0", "--bits", "16", "--response", "random",
                       "--motion", "slow"]) == 0
    frame, bits = read_ldr(out / "ldr" / "frame_0000.png")
    assert bits == 16 and frame.shape == (40, 40, 3)


@pytest.mark.parametrize("argv, message", [
    (["--frames", "1"], "--frames: need at least 2 frames, got 1"),
    (["--exposures", "-2,-2"], "--exposures: exposure cycle '-2,-2' holds one exposure; give "
                               "at least two distinct EVs such as '-2,1'"),
    (["--exposures", "a,b"], "--exposures: exposure cycle 'a,b': 'a' is not a number"),
    (["--size", "10x10"], "argument --size: size 10x10: width and height must be >= 32 "
                          "(see --help)"),
    (["--response", "nonsense"], "--response: unknown response 'nonsense': use linear, srgb, "
                                 "gamma[:γ], sigmoid[:n,σ] or a table file"),
    (["--motion", "warp"], "argument --motion: 'warp': use slow, normal, fast or pixels per "
                           "frame (>= 0) (see --help)"),
    (["--bits", "12"], "argument --bits: invalid choice: 12 (choose from 8, 16) (see --help)"),
])
def test_synth_cli_errors(tmp_path, capsys, argv, message):
    rc = synth_main(["--output", str(tmp_path / "x"), "--size", "32", *argv])
    assert rc == 2
    assert capsys.readouterr().err == f"hdrnet synth: error: {message}\n"
    assert not (tmp_path / "x").exists()  # refused before anything is written


# ----------------------------------------------------------------------------- cache
def test_cached_dataset_round_trip(tmp_path):
    from hdrnet.io import InputError

    ds = SyntheticHDRVideoDataset(2, size=32, seed=9)
    folder = CachedDataset.write(ds, tmp_path / "val")
    cached = CachedDataset(folder)
    assert len(cached) == 2
    for i in range(2):
        a, b = ds[i], cached[i]
        assert set(a) == set(b) and all(torch.equal(a[k], b[k]) for k in a)
    with pytest.raises(InputError) as err:
        CachedDataset.write(ds, folder)
    assert str(err.value) == (f"{folder}: already holds 2 cached samples; pass overwrite=True "
                              "to replace them")
    CachedDataset.write(SyntheticHDRVideoDataset(1, size=32, seed=9), folder, overwrite=True)
    assert len(CachedDataset(folder)) == 1
    with pytest.raises(InputError) as err:
        CachedDataset(tmp_path / "empty")
    assert str(err.value) == f"{tmp_path / 'empty'}: no such folder of cached samples"


# ----------------------------------------------------------------------------- data module
def test_datamodule_batches_and_splits():
    dm = HDRVideoDataModule(exposures=[-2.0, 0.0, 2.0], crop_size=32, train_samples=4,
                            val_samples=2, test_samples=2, batch_size=2, num_workers=0)
    assert dm.frames_per_sample == 5 and dm.num_exposures == 3
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert batch["ldr"].shape == (2, 5, 3, 32, 32) and batch["ev"].shape == (2, 5)
    assert batch["oracle_ldr"].shape == (2, 2, 3, 32, 32) and batch["has_flow"].shape == (2,)
    assert dm.train_set.augment and dm.train_set.ev_jitter == 0.5
    assert not dm.val_set.augment and dm.val_set.ev_jitter == 0.0
    val = next(iter(dm.val_dataloader()))
    again = next(iter(dm.val_dataloader()))
    assert torch.equal(val["ldr"], again["ldr"])  # fixed validation set
    dm.setup("test")
    assert not dm.test_set.augment
    assert HDRVideoDataModule(crop_size=32).frames_per_sample == 3
    loader = HDRVideoDataModule(crop_size=32, train_samples=2, num_workers=1)
    loader.setup("fit")
    assert loader.train_dataloader().persistent_workers


def test_datamodule_seeds_never_overlap():
    """Every (base seed, split) owns a disjoint block of sample seeds."""
    blocks = {}
    for seed in range(4):
        dm = HDRVideoDataModule(crop_size=32, seed=seed, train_samples=SEED_STRIDE)
        dm.setup()
        for split, ds in (("train", dm.train_set), ("val", dm.val_set), ("test", dm.test_set)):
            blocks[(seed, split)] = (ds.sample_seed(0), ds.sample_seed(len(ds) - 1))
    spans = sorted(blocks.values())
    assert all(a[1] < b[0] for a, b in pairwise(spans))
    assert len({split_seed for split_seed in (HDRVideoDataModule(seed=s).split_seed(p)
                for s in range(4) for p in ("train", "val", "test"))}) == 12


def test_datamodule_with_hdr_root(tmp_path):
    _write_hdr_sequences(tmp_path, count=1, frames=3, size=(48, 48))
    dm = HDRVideoDataModule(crop_size=32, train_samples=4, batch_size=4, num_workers=0,
                            hdr_root=str(tmp_path))
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert batch["has_flow"].sum() == 2  # half synthetic (flow), half re-exposed HDR video


def test_datamodule_mixes_in_panning_samples():
    from hdrnet.data.datasets import PanningHDRVideoDataset

    dm = HDRVideoDataModule(crop_size=64, train_samples=8, batch_size=8, num_workers=0,
                            max_motion=32.0, pan_fraction=0.25)
    dm.setup("fit")
    pans = dm.train_set.datasets[1]
    assert isinstance(pans, PanningHDRVideoDataset) and len(pans) == 2
    assert pans.pan_range == (0.0, 8.0) and pans.ev_jitter == 0.5  # 32 px at 256², 64² crops
    batch = next(iter(dm.train_dataloader()))  # both kinds collate into one batch
    assert batch["ldr"].shape == (8, 3, 3, 64, 64) and bool(batch["has_flow"].all())
    # each pan turns at its own rate within the range (the flow at the frame centre)
    centre = [float(pans[i]["flow_ref_to"][0, 0, 31:33, 31:33].mean()) for i in range(2)]
    assert all(0.0 < abs(v) <= 8.0 * 1.01 for v in centre)
    assert abs(abs(centre[0]) - abs(centre[1])) > 1e-3
    plain = HDRVideoDataModule(crop_size=32, train_samples=4, num_workers=0)
    plain.setup("fit")
    assert not isinstance(plain.train_set, torch.utils.data.ConcatDataset)
    # the same pans with an object moving on its own: the same scenes, the object pasted over
    moving = HDRVideoDataModule(crop_size=64, train_samples=8, batch_size=8, num_workers=0,
                                max_motion=32.0, pan_fraction=0.25, pan_object=True)
    moving.setup("fit")
    with_object = moving.train_set.datasets[1]
    assert with_object.moving_object and not pans.moving_object
    differs = (with_object[0]["hdr"] - pans[0]["hdr"]).abs().amax(0) > 1e-6
    assert 0.0 < float(differs.float().mean()) < 0.5


def test_datamodule_noise_range_gives_each_training_window_its_own_quieter_camera():
    from hdrnet.data.synthetic.camera import draw_noise_scale

    kw = dict(crop_size=32, train_samples=6, val_samples=2, num_workers=0, pan_fraction=0.5)
    loud, quiet, silent = (HDRVideoDataModule(**kw, noise_scale=f) for f in (1.0, [0.1, 1.0], 0.0))
    for dm in (loud, quiet, silent):
        dm.setup("fit")
    for a, b, none in zip(*(dm.train_set.datasets for dm in (loud, quiet, silent))):
        assert b.noise_scale == (0.1, 1.0) and a.noise_scale == 1.0
        factors = [draw_noise_scale(b.noise_scale, b.sample_seed(j)) for j in range(len(b))]
        assert all(0.1 <= f <= 1.0 for f in factors) and len(set(factors)) == len(factors)
        for j in range(len(b)):
            x, y, clean = a[j], b[j], none[j]
            torch.testing.assert_close(x["hdr"], y["hdr"], atol=0, rtol=0)  # the same scene
            err = [float((s["lin"] - clean["lin"]).abs().mean()) for s in (x, y)]
            assert err[1] < err[0], (j, factors[j])  # and less noise
    # validation keeps the cameras' own levels
    torch.testing.assert_close(loud.val_set[0]["ldr"], quiet.val_set[0]["ldr"], atol=0, rtol=0)


@pytest.mark.parametrize("kwargs, message", [
    ({"pan_fraction": 1.5}, "pan_fraction"),
    ({"noise_scale": [1.0, 0.1]}, "noise_scale"),
    ({"noise_scale": [0.0, 1.0]}, "noise_scale"),
    ({"noise_scale": -1.0}, "noise_scale"),
    ({"exposures": [-2.0]}, "two distinct"),
    ({"exposures": [-2.0, -2.0]}, "two distinct"),
    ({"exposures": [-2.0, float("nan")]}, "finite"),
    ({"crop_size": 16}, "crop_size"),
    ({"train_samples": 0}, "train_samples"),
    ({"val_samples": 0}, "val_samples"),
    ({"batch_size": 0}, "batch_size"),
    ({"num_workers": -1}, "num_workers"),
    ({"seed": -1}, "seed"),
    ({"motion": "warp"}, "motion"),
    ({"ev_jitter": -0.1}, "ev_jitter"),
    ({"hdr_root": "/nonexistent/hdr"}, "hdr_root"),
])
def test_datamodule_validation(kwargs, message):
    with pytest.raises(ValueError, match=message):
        HDRVideoDataModule(**kwargs)
