"""Benchmark loaders on fixtures the tests write in each dataset's documented layout:
DeepHDRVideo (real and synthetic, 2 and 3 exposures), Real-HDRV, EXR sequences; the Radiance
reader and OpenCV-compressed 16-bit TIFF."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from hdrnet.data.real import (
    BenchmarkWindows,
    deephdrvideo_clips,
    exr_clips,
    load_clips,
    realhdrv_clips,
)
from hdrnet.inference import window_indices
from hdrnet.io import InputError, read_hdr, read_ldr, write_exr, write_hdr

SIZE = 64
GAMMA = 2.2


def hdr_video(frames: int, seed: int = 0, peak: float = 0.45) -> np.ndarray:
    """A smooth pattern moving 1 px per frame with a bright blob of height ``peak``: (T, H, W, 3)."""
    g = torch.Generator().manual_seed(seed)
    base = torch.nn.functional.interpolate(torch.rand(1, 3, 10, 12, generator=g),
                                           size=(SIZE, SIZE + frames), mode="bicubic")
    base = (0.25 + 0.75 * base.clamp(0.0, 1.0)) ** 2  # channel ratios < 16: RGBE keeps them
    yy, xx = torch.meshgrid(torch.arange(SIZE), torch.arange(SIZE + frames), indexing="ij")
    blob = torch.exp(-((yy - 20.0) ** 2 + (xx - 30.0) ** 2) / 40.0) * peak
    scene = (0.5 * base + blob).permute(0, 2, 3, 1)[0].numpy()
    return np.stack([scene[:, i:i + SIZE] for i in range(frames)]).astype(np.float32)


def write_tif16(path: Path, codes: np.ndarray) -> None:
    """16-bit LZW TIFF through OpenCV (what most tools write)."""
    q = np.round(np.clip(codes, 0, 1) * 65535).astype(np.uint16)
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), q[..., ::-1].copy(), [cv2.IMWRITE_TIFF_COMPRESSION, 5])


def dhv_codes(hdr_d: np.ndarray, e: float, e_min: float) -> np.ndarray:
    """DeepHDRVideo's encoding: linear = code^2.2 / 2^(e - e_min) for HDR in darkest units."""
    return np.clip(hdr_d * 2.0 ** (e - e_min), 0, 1) ** (1 / GAMMA)


def write_dhv_scene(folder: Path, cycle: list[float], frames: int, dynamic: bool = False,
                    seed: int = 0) -> np.ndarray:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "Exposures.txt").write_text("".join(f"{e:.2f}\n" for e in cycle))
    video = hdr_video(frames, seed)
    lines = []
    for i in range(frames):
        write_tif16(folder / f"img_{i:02d}.tif", dhv_codes(video[i], cycle[i % len(cycle)],
                                                           min(cycle)))
        hdr = f"img_hdr_{frames // 2:02d}.hdr" if dynamic else f"img_hdr_{i:02d}.hdr"
        lines.append(f"img_{i:02d}.tif {hdr}\n")
        if not dynamic or i == frames // 2:
            write_hdr(folder / hdr, video[i])
    (folder / "img_hdr_list.txt").write_text("".join(lines))
    return video


def write_dhv_real(root: Path, cycle=(-3.0, 0.0), frames: int = 6) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    write_dhv_scene(root / "static_a", list(cycle), frames)
    write_dhv_scene(root / "dynamic_b", list(cycle), 2 * len(cycle) + 1, dynamic=True, seed=1)
    (root / "scene_all.txt").write_text("static_a\ndynamic_b\n")
    return root


def write_dhv_synthetic(root: Path, frames: int = 5) -> Path:
    for k, cycle in ((2, [-3.0, 0.0]), (3, [-2.0, 0.0, 2.0])):
        folder = root / "Images" / f"poker_{k}expo"
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "Exposures.txt").write_text("".join(f"{e}\n" for e in cycle))
        video = hdr_video(frames, seed=k)
        names = [f"{i:04d}" for i in range(frames)]
        (folder / "img_list.txt").write_text("".join(n + "\n" for n in names))
        for i, n in enumerate(names):
            write_tif16(folder / f"{n}.tif", dhv_codes(video[i], cycle[i % k], min(cycle)))
            write_hdr(folder / f"{n}.hdr", video[i])
        (root / f"scenes_{k}expo.txt").write_text(f"poker_{k}expo\n")
    return root


def write_realhdrv(root: Path, frames: int = 6, gap: float = 3.0, stacked: bool = False,
                   gt_frames=(1, 2, 3, 4), exposures: int = 2) -> Path:
    scene = root / "scene_01"
    video = hdr_video(frames, seed=5, peak=3.0)
    for i in range(frames):
        for k in (range(exposures) if stacked else (i % exposures,)):
            codes = np.clip(video[i] * 2.0 ** (k * gap), 0, 1) ** (1 / GAMMA)
            write_tif16(scene / f"Input_{k}" / f"frame_{i:02d}.tif", codes)
        if i in gt_frames:
            write_hdr(scene / "GT" / f"GT_frame_{i:02d}.hdr", video[i])
    return root


def write_exr_sequences(root: Path, frames: int = 5) -> Path:
    video = hdr_video(frames, seed=9) * 250.0  # arbitrary units
    for i in range(frames):
        write_exr(root / "seq_a" / f"f{i:03d}.exr", video[i], half=False)
    return root


# ----------------------------------------------------------------------------- I/O
def test_radiance_round_trip(tmp_path):
    img = hdr_video(1)[0]
    write_hdr(tmp_path / "a.hdr", img)
    back = read_hdr(tmp_path / "a.hdr")
    assert back.shape == img.shape and back.dtype == np.float32
    # RGBE: 8-bit mantissas under one exponent per pixel
    assert (np.abs(back - img) <= img.max(axis=2, keepdims=True) / 64).all()
    # OpenCV's own reader agrees (BGR order)
    cv = cv2.imread(str(tmp_path / "a.hdr"), cv2.IMREAD_ANYDEPTH | cv2.IMREAD_COLOR)
    np.testing.assert_array_equal(back, cv[..., ::-1])


def test_radiance_bad_files(tmp_path):
    (tmp_path / "x.hdr").write_bytes(b"not radiance")
    with pytest.raises(InputError, match="x.hdr: is not a Radiance"):
        read_hdr(tmp_path / "x.hdr")
    (tmp_path / "t.hdr").write_bytes(b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 8 +X 8\n\x02")
    with pytest.raises(InputError, match="t.hdr: cannot decode"):
        read_hdr(tmp_path / "t.hdr")
    with pytest.raises(InputError, match="n.hdr: image holds negative values, which RGBE "
                                         "cannot store$"):
        write_hdr(tmp_path / "n.hdr", -np.ones((4, 4, 3), np.float32))
    assert not (tmp_path / "n.hdr").exists()


def test_lzw_16bit_tiff_reads_at_16_bits(tmp_path):
    codes = np.random.default_rng(0).random((SIZE, SIZE, 3))
    write_tif16(tmp_path / "a.tif", codes)
    img, bits = read_ldr(tmp_path / "a.tif")
    assert bits == 16
    np.testing.assert_array_equal(np.round(img * 65535), np.round(codes * 65535))


# ----------------------------------------------------------------------------- DeepHDRVideo
def test_deephdrvideo_real_round_trip(tmp_path):
    root = write_dhv_real(tmp_path / "dhv")
    clips = deephdrvideo_clips(root)
    static, dynamic = clips
    assert static.names == [f"img_{i:02d}" for i in range(6)]
    assert static.evs == [-3.0, 0.0] * 3 and static.scored == list(range(6))
    assert static.hdr_scale == 2.0 ** -3
    # dynamic: every frame points at the centre HDR; only the centre frame is scored
    assert dynamic.scored == [2] and dynamic.unscored == 4
    ds = BenchmarkWindows(clips)
    assert len(ds) == 7
    s = ds[0]  # frame 0: a clip end
    assert s["frame"] == "img_00" and not bool(s["full_window"])
    assert s["ev"].tolist() == [0.0, -3.0, 0.0]  # window_indices(0, 6, 2) = [1, 0, 1]
    assert window_indices(0, 6, 2) == [1, 0, 1]
    assert s["exposure_type"] == "low" and ds[1]["exposure_type"] == "high"
    assert bool(ds[1]["full_window"])
    np.testing.assert_array_equal(s["gt"].permute(1, 2, 0).numpy(),
                                  read_hdr(root / "static_a" / "img_hdr_00.hdr"))
    # units: the network's EV-0 units times hdr_scale are the dataset's units
    torch.testing.assert_close(s["hdr"] * s["hdr_scale"].float(), s["gt"])
    ref = s["lin"][1] * 2.0 ** -float(s["ev"][1]) * float(s["hdr_scale"])  # lin / 2^EV, EV-0
    well = (s["ldr"][1] > 0.1) & (s["ldr"][1] < 0.9)
    rel = ((ref - s["gt"]).abs() / s["gt"].amax(0, keepdim=True))[well]  # RGBE's error scale
    assert well.sum() > 1000 and float(rel.max()) < 0.02  # RGBE + 16-bit rounding


def test_deephdrvideo_list_variants(tmp_path):
    """Trailing slashes in scene lists and frame names without .tif are read the same."""
    root = write_dhv_real(tmp_path / "dhv")
    (root / "scene_all.txt").write_text("# scenes\nstatic_a/\n\ndynamic_b\n")
    pairs = root / "static_a" / "img_hdr_list.txt"
    pairs.write_text(pairs.read_text().replace(".tif ", " "))
    static, dynamic = deephdrvideo_clips(root)
    assert static.scene == "static_a" and len(static) == 6 and static.scored == list(range(6))
    assert static.frame_paths[0].name == "img_00.tif"


def test_deephdrvideo_three_exposures_and_interior(tmp_path):
    root = write_dhv_real(tmp_path / "dhv3", cycle=(-2.0, 0.0, 2.0), frames=6)
    clips = deephdrvideo_clips(root)
    assert clips[0].num_exposures == 3 and clips[0].hdr_scale == 0.25
    ds = BenchmarkWindows(clips)
    s = ds[0]
    assert s["ldr"].shape == (5, 3, SIZE, SIZE)
    assert s["ev"].tolist() == [0.0, 2.0, -2.0, 0.0, 2.0]  # window_indices(0, 6, 3)
    assert [ds[j]["exposure_type"] for j in range(3)] == ["low", "mid", "high"]
    inner = BenchmarkWindows(clips, interior_only=True)
    # static: frames 2, 3 (K-1 <= n <= T-K); dynamic (7 frames): its centre, frame 3
    assert [n for _, n in inner.items] == [2, 3, 3]


def test_deephdrvideo_synthetic_both_lists(tmp_path):
    root = write_dhv_synthetic(tmp_path / "syn")
    both = deephdrvideo_clips(root)
    assert [c.num_exposures for c in both] == [2, 3]
    three = deephdrvideo_clips(root, num_exposures=3)
    assert len(three) == 1 and three[0].scene == "poker_3expo" and three[0].scored == [0, 1, 2, 3, 4]
    s = BenchmarkWindows(three)[2]
    assert s["ev"].tolist() == [-2.0, 0.0, 2.0, -2.0, 0.0] and bool(s["full_window"])


def test_deephdrvideo_partial_layouts_are_one_line(tmp_path):
    root = write_dhv_real(tmp_path / "dhv")
    (root / "static_a" / "img_03.tif").unlink()
    with pytest.raises(InputError, match=r"img_03.tif: missing \(listed in .*img_hdr_list.txt"):
        deephdrvideo_clips(root)
    root = write_dhv_real(tmp_path / "dhv2")
    (root / "dynamic_b" / "Exposures.txt").unlink()
    with pytest.raises(InputError, match=r"dynamic_b/Exposures.txt: no such file"):
        deephdrvideo_clips(root)
    root = write_dhv_real(tmp_path / "dhv3")
    (root / "static_a" / "img_hdr_02.hdr").write_bytes(b"#?RADIANCE\ngarbage")
    ds = BenchmarkWindows(deephdrvideo_clips(root))
    with pytest.raises(InputError, match=r"img_hdr_02.hdr: cannot decode"):
        ds[2]
    root = write_dhv_real(tmp_path / "dhv4")
    (root / "static_a" / "Exposures.txt").write_text("-2\n0\n2\n4\n")
    with pytest.raises(InputError, match=r"Exposures.txt: scene 'static_a' has 4 distinct "
                                         r"exposures .* take 2 or 3"):
        deephdrvideo_clips(root)
    with pytest.raises(InputError, match="is not a DeepHDRVideo root"):
        deephdrvideo_clips(tmp_path)
    syn = write_dhv_synthetic(tmp_path / "syn")
    (syn / "scenes_3expo.txt").unlink()
    with pytest.raises(InputError, match=r"scenes_3expo.txt: no such file"):
        deephdrvideo_clips(syn, num_exposures=3)


# ----------------------------------------------------------------------------- Real-HDRV
@pytest.mark.parametrize("stacked", [False, True])
def test_realhdrv_round_trip(tmp_path, stacked):
    root = write_realhdrv(tmp_path / "rh", stacked=stacked)
    (clip,) = realhdrv_clips(root)
    assert clip.names == [f"frame_{i:02d}" for i in range(6)]
    assert clip.evs == [0.0, 3.0] * 3 and clip.scored == [1, 2, 3, 4] and clip.unscored == 2
    assert clip.frame_paths[1].parent.name == "Input_1"
    s = BenchmarkWindows([clip])[0]
    assert s["frame"] == "frame_01" and s["exposure_type"] == "high"
    ref = s["lin"][1] * 2.0 ** -float(s["ev"][1])
    well = (s["ldr"][1] > 0.1) & (s["ldr"][1] < 0.9)
    assert float(((ref - s["gt"]).abs() / s["gt"].amax(0, keepdim=True))[well].max()) < 0.02
    (clip2,) = realhdrv_clips(root, ev_gap=2.0)
    assert clip2.evs[:2] == [0.0, 2.0]


def test_realhdrv_three_exposures(tmp_path):
    root = write_realhdrv(tmp_path / "rh3", frames=7, gap=2.0, exposures=3, gt_frames=(0, 3, 6))
    (clip,) = realhdrv_clips(root, ev_gap=2.0)
    assert clip.evs == [0.0, 2.0, 4.0, 0.0, 2.0, 4.0, 0.0] and clip.scored == [0, 3, 6]
    ds = BenchmarkWindows([clip])
    first, mid, last = (ds[j] for j in range(3))
    assert first["ev"].tolist() == [2.0, 4.0, 0.0, 2.0, 4.0]  # window_indices(0, 7, 3)
    assert not bool(first["full_window"]) and bool(mid["full_window"])
    assert not bool(last["full_window"]) and last["frame"] == "frame_06"
    assert [s["exposure_type"] for s in (first, mid, last)] == ["low"] * 3


def test_realhdrv_partial_layouts(tmp_path):
    with pytest.raises(InputError, match="holds no Real-HDRV scene"):
        realhdrv_clips(tmp_path)
    root = write_realhdrv(tmp_path / "rh", gt_frames=())
    with pytest.raises(InputError, match=r"scene_01/GT: no such folder"):
        realhdrv_clips(root)


# ----------------------------------------------------------------------------- EXR
def test_exr_sequences_reexposed(tmp_path):
    root = write_exr_sequences(tmp_path / "exr")
    (clip,) = exr_clips(root, exposures=(-2.0, 1.0), response="srgb")
    assert clip.scene == "seq_a" and clip.scored == [0, 1, 2, 3, 4]
    s = BenchmarkWindows([clip])[2]
    np.testing.assert_allclose(s["gt"].permute(1, 2, 0).numpy(),
                               np.maximum(hdr_video(5, seed=9)[2] * 250.0, 0), rtol=1e-6)
    # the darkest exposure saturates at its saturation point: EV-0 HDR is scaled into range
    assert s["ldr"].min() >= 0 and s["ldr"].max() <= 1
    torch.testing.assert_close(s["hdr"] * float(s["hdr_scale"]), s["gt"], rtol=1e-5, atol=1e-5)
    (clip3,) = load_clips(str(root), "exr", exposures=[-2.0, 0.0, 2.0])
    assert clip3.num_exposures == 3
    with pytest.raises(InputError, match=r"--exposures"):
        exr_clips(root, exposures=(1.0, 1.0))
