"""Tests of hdrnet.io: EXR, LDR frames, sequences (folders and video), exposures, sidecars."""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import imageio.v3 as iio
import imageio_ffmpeg
import numpy as np
import OpenEXR
import pytest
import tifffile
import torch
from PIL import Image as PIL_Image

import hdrnet
from hdrnet.io import (
    InputError,
    LDRSequence,
    exposures_for_frames,
    find_sidecar,
    list_frames,
    parse_exposure_cycle,
    probe_ldr,
    read_exr,
    read_ldr,
    read_sidecar,
    write_exr,
    write_ldr,
    write_sidecar,
)
from hdrnet.io import exr as exr_module

H, W = 12, 16


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)


def _hdr(rng: np.random.Generator, h: int = H, w: int = W) -> np.ndarray:
    """(h, w, 3) float32 HDR test image spanning several stops."""
    return (rng.random((h, w, 3)) * 2.0 ** rng.integers(-4, 8, (h, w, 1))).astype(np.float32)


def _codes(rng: np.random.Generator, bits: int, h: int = H, w: int = W) -> np.ndarray:
    """(h, w, 3) float32 code values exactly representable at ``bits`` bits."""
    maxv = 2**bits - 1
    return (rng.integers(0, maxv + 1, (h, w, 3)) / maxv).astype(np.float32)


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if ".tmp-" in p.name)


def _write_frames(folder: Path, n: int, rng: np.random.Generator, ext: str = ".png") -> None:
    for i in range(n):
        write_ldr(folder / f"frame{i + 1}{ext}", _codes(rng, 8))


# ============================================================================ errors
def test_input_error_message_and_pickle() -> None:
    err = InputError("frames/0003.png", "frame is 640x480 but the sequence is 1280x720")
    assert str(err) == "frames/0003.png: frame is 640x480 but the sequence is 1280x720"
    assert isinstance(err, ValueError)
    back = pickle.loads(pickle.dumps(err))
    assert str(back) == str(err) and back.path == "frames/0003.png"


# ============================================================================ EXR
@pytest.mark.parametrize("half", [True, False])
def test_exr_round_trip_with_attributes(tmp_path: Path, rng: np.random.Generator,
                                        half: bool) -> None:
    img = _hdr(rng)
    img[0, 0] = -0.5  # negatives are written as they are
    attrs = {"ev": -2.0, "exposure_time": 0.01, "frame_index": 3, "source_file": "x.png"}
    path = write_exr(tmp_path / "out" / "a.exr", img, half=half, attributes=attrs)
    assert path == tmp_path / "out" / "a.exr"
    back, meta = read_exr(path)
    assert back.shape == (H, W, 3) and back.dtype == np.float32
    if half:
        np.testing.assert_allclose(back, img, rtol=2**-10, atol=1e-7)
        np.testing.assert_array_equal(back, img.astype(np.float16).astype(np.float32))
    else:
        np.testing.assert_array_equal(back, img)
    assert meta["ev"] == -2.0
    assert meta["exposure_time"] == pytest.approx(0.01, rel=1e-6)
    assert meta["frame_index"] == 3
    assert meta["source_file"] == "x.png"
    assert meta["hdrnet_version"] == hdrnet.__version__
    assert "channels" not in meta and "dataWindow" not in meta
    pixel_type = OpenEXR.File(str(path), separate_channels=True).channels()["R"].pixels.dtype
    assert pixel_type == (np.float16 if half else np.float32)
    assert _leftovers(path.parent) == []


@pytest.mark.parametrize("compression", ["none", "zip", "piz", "dwaa"])
def test_exr_compressions(tmp_path: Path, rng: np.random.Generator, compression: str) -> None:
    img = _hdr(rng, 32, 32)
    path = write_exr(tmp_path / f"{compression}.exr", img, compression=compression)
    back, _ = read_exr(path)
    expected = img.astype(np.float16).astype(np.float32)
    if compression == "dwaa":  # lossy
        np.testing.assert_allclose(back, expected, rtol=0.1, atol=0.05)
    else:
        np.testing.assert_array_equal(back, expected)
    header = OpenEXR.File(str(path), header_only=True).header()
    assert header["compression"] == exr_module.COMPRESSIONS[compression]
    with pytest.raises(InputError, match="x.exr: unknown EXR compression"):
        write_exr(tmp_path / "x.exr", img, compression="jpeg")


def test_exr_non_contiguous_inputs(tmp_path: Path, rng: np.random.Generator) -> None:
    base = _hdr(rng, W, H)  # (W, H, 3)
    transposed = base.transpose(1, 0, 2)  # (H, W, 3) view, not C-contiguous
    assert not transposed.flags.c_contiguous
    back, _ = read_exr(write_exr(tmp_path / "t.exr", transposed, half=False))
    np.testing.assert_array_equal(back, transposed)

    strided = _hdr(rng, 2 * H, 3 * W)[::2, ::3]
    back, _ = read_exr(write_exr(tmp_path / "s.exr", strided, half=False))
    np.testing.assert_array_equal(back, strided)

    tensor = torch.from_numpy(_hdr(rng)).double().permute(2, 0, 1)  # (3, H, W), strided
    assert not tensor.is_contiguous()
    back, _ = read_exr(write_exr(tmp_path / "torch.exr", tensor, half=False))
    np.testing.assert_allclose(back, tensor.permute(1, 2, 0).numpy(), rtol=1e-7)

    with pytest.raises(InputError, match="hwc.exr: .*expected \\(3, H, W\\)"):
        write_exr(tmp_path / "hwc.exr", torch.rand(H, W, 3))
    with pytest.raises(InputError, match="chw.exr: .*expected \\(H, W, 3\\)"):
        write_exr(tmp_path / "chw.exr", np.zeros((3, H, W), np.float32))


def test_exr_nan_refused_nothing_written(tmp_path: Path, rng: np.random.Generator) -> None:
    img = _hdr(rng)
    img[3, 4, 1] = np.nan
    with pytest.raises(InputError, match="nan.exr: image holds 1 NaN or infinite"):
        write_exr(tmp_path / "nan.exr", img)
    img[3, 4, 1] = np.inf
    with pytest.raises(InputError, match="nan.exr"):
        write_exr(tmp_path / "nan.exr", img)
    assert list(tmp_path.iterdir()) == []
    big = _hdr(rng)
    big[0, 0, 0] = 1e5
    with pytest.raises(InputError, match="big.exr: .*half-float range"):
        write_exr(tmp_path / "big.exr", big)
    write_exr(tmp_path / "big.exr", big, half=False)  # float32 holds it


def test_exr_atomic_on_failed_write(tmp_path: Path, rng: np.random.Generator,
                                    monkeypatch: pytest.MonkeyPatch) -> None:
    dest = tmp_path / "frame.exr"
    real_file = OpenEXR.File

    class FailingFile:
        """Writes half a file, then fails, like a full disk."""

        def __init__(self, *args: object) -> None:
            pass

        def write(self, name: str) -> None:
            Path(name).write_bytes(b"v/1\x01partial")
            raise RuntimeError("No space left on device")

    monkeypatch.setattr(exr_module.OpenEXR, "File", FailingFile)
    with pytest.raises(InputError, match="frame.exr: cannot write the EXR"):
        write_exr(dest, _hdr(rng))
    assert not dest.exists()
    assert _leftovers(tmp_path) == []

    monkeypatch.setattr(exr_module.OpenEXR, "File", real_file)
    write_exr(dest, np.ones((H, W, 3), np.float32))
    monkeypatch.setattr(exr_module.OpenEXR, "File", FailingFile)
    with pytest.raises(InputError, match="frame.exr: cannot write the EXR"):
        write_exr(dest, _hdr(rng))
    monkeypatch.setattr(exr_module.OpenEXR, "File", real_file)
    back, _ = read_exr(dest)  # the earlier file is intact
    np.testing.assert_array_equal(back, 1.0)
    assert _leftovers(tmp_path) == []


def test_exr_corrupt_truncated_missing(tmp_path: Path, rng: np.random.Generator) -> None:
    good = write_exr(tmp_path / "good.exr", _hdr(rng, 64, 64))
    data = good.read_bytes()
    (tmp_path / "cut.exr").write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="cut.exr: cannot read the EXR; the file is corrupt"):
        read_exr(tmp_path / "cut.exr")
    (tmp_path / "junk.exr").write_bytes(b"this is not an exr file at all")
    with pytest.raises(InputError, match="junk.exr: is not an OpenEXR file"):
        read_exr(tmp_path / "junk.exr")
    with pytest.raises(InputError, match="missing.exr: no such file"):
        read_exr(tmp_path / "missing.exr")


def test_exr_channel_layouts(tmp_path: Path, rng: np.random.Generator) -> None:
    y = rng.random((H, W)).astype(np.float32)
    OpenEXR.File({}, {"Y": y}).write(str(tmp_path / "y.exr"))
    back, _ = read_exr(tmp_path / "y.exr")
    np.testing.assert_array_equal(back, np.stack([y, y, y], -1))

    rgba = rng.random((H, W, 4)).astype(np.float32)
    OpenEXR.File({}, {"RGBA": rgba}).write(str(tmp_path / "rgba.exr"))
    back, _ = read_exr(tmp_path / "rgba.exr")
    np.testing.assert_array_equal(back, rgba[..., :3])

    OpenEXR.File({}, {"Z": y}).write(str(tmp_path / "depth.exr"))
    with pytest.raises(InputError, match="depth.exr: has no R, G, B \\(or Y\\) channels; found Z"):
        read_exr(tmp_path / "depth.exr")

    bad = rng.random((H, W, 3)).astype(np.float32)
    bad[1, 1, 2] = np.nan
    OpenEXR.File({}, {"RGB": bad}).write(str(tmp_path / "nan.exr"))
    with pytest.raises(InputError, match="nan.exr: holds 1 NaN or infinite values"):
        read_exr(tmp_path / "nan.exr")


# ============================================================================ LDR frames
@pytest.mark.parametrize(("ext", "bits"), [(".png", 8), (".png", 16), (".tif", 8),
                                           (".tiff", 16)])
def test_ldr_round_trip(tmp_path: Path, rng: np.random.Generator, ext: str, bits: int) -> None:
    img = _codes(rng, bits)
    path = write_ldr(tmp_path / "sub" / f"f{ext}", img, bits)
    back, got_bits = read_ldr(path)
    assert got_bits == bits and back.dtype == np.float32 and back.shape == (H, W, 3)
    np.testing.assert_allclose(back, img, atol=1e-7)
    assert probe_ldr(path) == (H, W, 3, bits)
    assert _leftovers(path.parent) == []


@pytest.mark.parametrize("bits", [8, 16])
def test_png_written_at_the_fast_zlib_level(tmp_path: Path, rng: np.random.Generator,
                                            bits: int) -> None:
    """Every PNG is written at zlib level PNG_LEVEL (1): the zlib header of its first IDAT
    chunk says so (FLEVEL 0, "fastest"; Pillow's default level 6 writes FLEVEL 2)."""
    from hdrnet.io.png import PNG_LEVEL

    assert PNG_LEVEL == 1
    data = write_ldr(tmp_path / "f.png", _codes(rng, bits), bits).read_bytes()
    at = data.index(b"IDAT") + 4
    cmf, flg = data[at], data[at + 1]
    assert cmf & 0x0F == 8 and (cmf * 256 + flg) % 31 == 0  # a deflate stream's header
    assert flg >> 6 == 0, f"FLEVEL {flg >> 6}"


def test_ldr_torch_and_non_contiguous(tmp_path: Path, rng: np.random.Generator) -> None:
    img = _codes(rng, 8, W, H).transpose(1, 0, 2)
    np.testing.assert_allclose(read_ldr(write_ldr(tmp_path / "a.png", img))[0], img, atol=1e-7)
    chw = torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1)
    np.testing.assert_allclose(read_ldr(write_ldr(tmp_path / "b.png", chw))[0], img, atol=1e-7)


def test_jpeg_round_trip(tmp_path: Path) -> None:
    y, x = np.mgrid[0:H, 0:W]
    img = np.stack([x / W, y / H, np.full((H, W), 0.5)], -1).astype(np.float32)
    path = write_ldr(tmp_path / "f.jpg", img)
    back, bits = read_ldr(path)
    assert bits == 8 and back.shape == (H, W, 3)
    assert np.abs(back - img).mean() < 0.02
    assert probe_ldr(path).bits == 8
    with pytest.raises(InputError, match="g.jpg: JPEG holds 8-bit codes only"):
        write_ldr(tmp_path / "g.jpg", img, bits=16)


def test_write_ldr_refuses_bad_values(tmp_path: Path, rng: np.random.Generator) -> None:
    img = _codes(rng, 8)
    img[0, 0, 0] = 1.5
    with pytest.raises(InputError, match="hot.png: code values span .* outside \\[0, 1\\]"):
        write_ldr(tmp_path / "hot.png", img)
    img[0, 0, 0] = np.nan
    with pytest.raises(InputError, match="nan.png: image holds 1 NaN"):
        write_ldr(tmp_path / "nan.png", img)
    with pytest.raises(InputError, match="f.bmp: unsupported image type"):
        write_ldr(tmp_path / "f.bmp", _codes(rng, 8))
    with pytest.raises(InputError, match="f.png: bit depth must be 8 or 16"):
        write_ldr(tmp_path / "f.png", _codes(rng, 8), bits=12)
    assert list(tmp_path.iterdir()) == []


def test_grey_and_alpha_frames(tmp_path: Path, rng: np.random.Generator) -> None:
    grey8 = rng.integers(0, 256, (H, W), dtype=np.uint8)
    rgba8 = rng.integers(0, 256, (H, W, 4), dtype=np.uint8)
    grey16 = rng.integers(0, 65536, (H, W), dtype=np.uint16)
    rgba16 = rng.integers(0, 65536, (H, W, 4), dtype=np.uint16)
    iio.imwrite(tmp_path / "g8.png", grey8)
    iio.imwrite(tmp_path / "rgba8.png", rgba8)
    iio.imwrite(tmp_path / "g16.png", grey16)
    tifffile.imwrite(tmp_path / "g16.tif", grey16)
    tifffile.imwrite(tmp_path / "rgba16.tif", rgba16, photometric="rgb",
                     extrasamples=["unassalpha"])
    cases = {
        "g8.png": (np.repeat(grey8[..., None], 3, -1), 8),
        "rgba8.png": (rgba8[..., :3], 8),
        "g16.png": (np.repeat(grey16[..., None], 3, -1), 16),
        "g16.tif": (np.repeat(grey16[..., None], 3, -1), 16),
        "rgba16.tif": (rgba16[..., :3], 16),
    }
    for name, (codes, bits) in cases.items():
        image, got = read_ldr(tmp_path / name)
        assert got == bits, name
        np.testing.assert_allclose(image, codes / (2**bits - 1), atol=1e-7, err_msg=name)


def test_bad_channel_count_refused(tmp_path: Path, rng: np.random.Generator) -> None:
    two = rng.integers(0, 256, (H, W, 2), dtype=np.uint8)
    tifffile.imwrite(tmp_path / "two.tif", two, photometric="minisblack", planarconfig="contig")
    with pytest.raises(InputError, match="two.tif: has 2 channels"):
        read_ldr(tmp_path / "two.tif")
    with pytest.raises(InputError, match="two.tif: has 2 channels"):
        probe_ldr(tmp_path / "two.tif")
    tifffile.imwrite(tmp_path / "float.tif", rng.random((H, W, 3)).astype(np.float32),
                     photometric="rgb")
    with pytest.raises(InputError, match="float.tif: TIFF holds float32 samples"):
        read_ldr(tmp_path / "float.tif")


def test_tiff_layouts(tmp_path: Path, rng: np.random.Generator) -> None:
    codes16 = rng.integers(0, 65536, (H, W, 3), dtype=np.uint16)
    tifffile.imwrite(tmp_path / "planar.tif", np.moveaxis(codes16, -1, 0), photometric="rgb",
                     planarconfig="separate")
    image, bits = read_ldr(tmp_path / "planar.tif")
    assert bits == 16
    np.testing.assert_allclose(image, codes16 / 65535, atol=1e-7)
    grey = rng.integers(0, 256, (H, W), dtype=np.uint8)
    tifffile.imwrite(tmp_path / "white.tif", grey, photometric="miniswhite")
    np.testing.assert_allclose(read_ldr(tmp_path / "white.tif")[0][..., 0], (255 - grey) / 255,
                               atol=1e-7)
    codes8 = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    PIL_Image.fromarray(codes8).save(tmp_path / "lzw.tif", compression="tiff_lzw")
    np.testing.assert_allclose(read_ldr(tmp_path / "lzw.tif")[0], codes8 / 255, atol=1e-7)
    tifffile.imwrite(tmp_path / "pages.tif", np.stack([codes8, codes8]), photometric="rgb")
    with pytest.raises(InputError, match="pages.tif: TIFF holds 2 images"):
        read_ldr(tmp_path / "pages.tif")


def _exact(codes: np.ndarray, bits: int) -> np.ndarray:
    """The decoded value of integer codes by definition: v / (2**b - 1) in float32."""
    return codes.astype(np.float32) / np.float32(2**bits - 1)


def _bitwise_cases(folder: Path, rng: np.random.Generator) -> dict[str, tuple[np.ndarray, int]]:
    """Frames of known synthetic codes, written by hdrnet and by other encoders, at 8 and 16
    bits: name -> (the (H, W, 3) codes they hold, bits). JPEG's codes are Pillow's decoding of
    the written bytes (the decoder hdrnet has always used)."""
    import cv2

    c8 = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    c16 = rng.integers(0, 65536, (H, W, 3), dtype=np.uint16)
    cases: dict[str, tuple[np.ndarray, int]] = {}
    for bits, codes in ((8, c8), (16, c16)):
        for ext in (".png", ".tif"):
            write_ldr(folder / f"w{bits}{ext}", _exact(codes, bits), bits)
            cases[f"w{bits}{ext}"] = (codes, bits)
        cv2.imwrite(str(folder / f"cv{bits}.png"), codes[..., ::-1])  # OpenCV: BGR order
        cv2.imwrite(str(folder / f"lzw{bits}.tif"), codes[..., ::-1])  # OpenCV writes LZW
        tifffile.imwrite(folder / f"raw{bits}.tif", codes, photometric="rgb")
        cases.update({f"cv{bits}.png": (codes, bits), f"lzw{bits}.tif": (codes, bits),
                      f"raw{bits}.tif": (codes, bits)})
    PIL_Image.fromarray(c8).save(folder / "pil8.png")
    cases["pil8.png"] = (c8, 8)
    for name, sub in (("q444.jpg", 0), ("q420.jpg", 2)):
        PIL_Image.fromarray(c8).save(folder / name, quality=90, subsampling=sub)
        cases[name] = (np.asarray(PIL_Image.open(folder / name).convert("RGB")), 8)
    write_ldr(folder / "w8.jpg", _exact(c8, 8))
    cases["w8.jpg"] = (np.asarray(PIL_Image.open(folder / "w8.jpg").convert("RGB")), 8)
    return cases


def test_decoded_values_bitwise(tmp_path: Path, rng: np.random.Generator) -> None:
    """Every codec decodes to exactly v / (2**b - 1) of the codes the file holds."""
    for name, (codes, bits) in _bitwise_cases(tmp_path, rng).items():
        image, got = read_ldr(tmp_path / name)
        assert got == bits, name
        assert image.dtype == np.float32 and image.flags.c_contiguous, name
        assert image.tobytes() == _exact(codes, bits).tobytes(), name
        assert probe_ldr(tmp_path / name) == (H, W, 3, bits), name


def test_codec_registry() -> None:
    from hdrnet.io import codecs

    assert codecs.IMAGE_EXTENSIONS == (".png", ".tif", ".tiff", ".jpg", ".jpeg")
    assert [c.name for c in codecs.CODECS] == ["PNG", "TIFF", "JPEG"]
    assert codecs.codec_for("a/B.TIFF").name == "TIFF"
    assert codecs.codec_for("x.JPEG").write_bits == (8,)
    assert codecs.is_frame_file_name("f.Png") and not codecs.is_frame_file_name("f.bmp")
    with pytest.raises(InputError, match=r"^f\.bmp: unsupported image type '\.bmp'; use \.png, "
                                         r"\.tif, \.tiff, \.jpg, \.jpeg$"):
        codecs.codec_for("f.bmp")
    for codec in codecs.CODECS:  # each signature is the one its writer produces
        assert all(isinstance(m, bytes) and len(m) >= 3 for m in codec.magic), codec.name


def test_written_files_start_with_their_codec_magic(tmp_path: Path, rng: np.random.Generator
                                                    ) -> None:
    from hdrnet.io import codecs

    for ext, bits in ((".png", 8), (".png", 16), (".tif", 8), (".tif", 16), (".jpg", 8)):
        path = write_ldr(tmp_path / f"f{bits}{ext}", _codes(rng, bits), bits)
        head = path.read_bytes()[:8]
        assert any(head.startswith(m) for m in codecs.codec_for(path).magic), path.name


def test_corrupt_frames_refused(tmp_path: Path, rng: np.random.Generator) -> None:
    for name, bits in [("c8.png", 8), ("c16.png", 16), ("c.tif", 16), ("c.jpg", 8)]:
        path = write_ldr(tmp_path / name, _codes(rng, bits, 64, 64), bits)
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
        with pytest.raises(InputError, match=f"{name}: .*corrupt or truncated"):
            read_ldr(path)
    (tmp_path / "junk.png").write_bytes(b"not a png at all")
    with pytest.raises(InputError, match="junk.png: is not a PNG file"):
        read_ldr(tmp_path / "junk.png")
    with pytest.raises(InputError, match="nope.png: no such file"):
        read_ldr(tmp_path / "nope.png")


def test_misnamed_frames_name_their_real_format(tmp_path: Path, rng: np.random.Generator
                                                ) -> None:
    """A JPEG saved as .png (or any codec's file under another's extension) is refused before
    any decoder runs, with the format its bytes are and the extension to give it."""
    jpeg = write_ldr(tmp_path / "a.jpg", _codes(rng, 8, 32, 32), 8)
    tiff = write_ldr(tmp_path / "b.tif", _codes(rng, 16, 32, 32), 16)
    png = write_ldr(tmp_path / "c.png", _codes(rng, 8, 32, 32), 8)
    for src, name, real, ext in [(jpeg, "a.png", "JPEG", ".jpg"), (tiff, "b.jpg", "TIFF", ".tif"),
                                 (png, "c.tiff", "PNG", ".png")]:
        (tmp_path / name).write_bytes(src.read_bytes())
        with pytest.raises(InputError, match=rf"{name}: is not a .* file: its content is {real} "
                                             rf"\(rename it to \{ext}\)"):
            read_ldr(tmp_path / name)
        with pytest.raises(InputError, match=f"{name}: is not a"):
            probe_ldr(tmp_path / name)


def test_list_frames_natural_order(tmp_path: Path, rng: np.random.Generator) -> None:
    for name in ["frame10.png", "frame2.PNG", "frame1.png", "frame3.tiff", ".hidden.png",
                 "exposures.txt", "notes.md"]:
        (tmp_path / name).write_bytes(b"")
    (tmp_path / "sub.png").mkdir()
    names = [p.name for p in list_frames(tmp_path)]
    assert names == ["frame1.png", "frame2.PNG", "frame3.tiff", "frame10.png"]
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputError, match="empty: holds no frames"):
        list_frames(empty)
    with pytest.raises(InputError, match="absent: no such folder"):
        list_frames(tmp_path / "absent")


# ============================================================================ sequences
def test_folder_sequence(tmp_path: Path, rng: np.random.Generator) -> None:
    images = [_codes(rng, 8) for _ in range(5)]
    for i, img in enumerate(images):
        write_ldr(tmp_path / f"f{i + 1}.png", img)
    seq = LDRSequence(tmp_path, exposures="-2,1")
    assert len(seq) == 5 and seq.size == (H, W) and seq.bits == 8 and not seq.is_video
    assert seq.names == ["f1", "f2", "f3", "f4", "f5"]
    assert [p.name for p in seq.paths] == [f"f{i}.png" for i in range(1, 6)]
    assert seq.exposures == [-2.0, 1.0, -2.0, 1.0, -2.0]
    np.testing.assert_allclose(seq[3], images[3], atol=1e-7)
    np.testing.assert_allclose(seq[-1], images[4], atol=1e-7)
    frame = seq[3]
    frame[...] = 0.0  # the caller's copy; the cache is unaffected
    np.testing.assert_allclose(seq[3], images[3], atol=1e-7)
    for got, want in zip(seq.iter_frames(), images, strict=True):
        np.testing.assert_allclose(got, want, atol=1e-7)
    assert len(list(seq.iter_frames(2, 4))) == 2
    with pytest.raises(IndexError, match="^frame 5 is out of range for 5 frames$"):
        seq[5]
    seq.validate(decode=True)


def test_sequence_size_mismatch_names_file(tmp_path: Path, rng: np.random.Generator) -> None:
    _write_frames(tmp_path, 3, rng)
    write_ldr(tmp_path / "frame4.png", _codes(rng, 8, H + 2, W))
    with pytest.raises(InputError) as info:
        LDRSequence(tmp_path, exposures="-2,1")
    assert str(info.value) == (f"{tmp_path / 'frame4.png'}: frame is {W}x{H + 2} "
                               f"but the sequence is {W}x{H}")


def test_sequence_bit_depth_mismatch_names_file(tmp_path: Path,
                                                rng: np.random.Generator) -> None:
    _write_frames(tmp_path, 2, rng)
    write_ldr(tmp_path / "frame3.png", _codes(rng, 16), bits=16)
    with pytest.raises(InputError, match="frame3.png: frame is 16-bit but the sequence is 8-bit"):
        LDRSequence(tmp_path, exposures="-2,1")


def test_sequence_corrupt_frame_on_access(tmp_path: Path, rng: np.random.Generator) -> None:
    _write_frames(tmp_path, 3, rng)
    path = tmp_path / "frame2.png"
    data = path.read_bytes()
    path.write_bytes(data[:60])  # header intact, pixels cut: refused on opening
    with pytest.raises(InputError, match="frame2.png: PNG is corrupt or truncated: its end"):
        LDRSequence(tmp_path, exposures="-2,1")
    # header and end intact, pixel data damaged: found when the frame is decoded
    path.write_bytes(data[:60] + bytes(len(data) - 72) + data[-12:])
    seq = LDRSequence(tmp_path, exposures="-2,1")
    with pytest.raises(InputError, match="frame2.png: cannot decode the PNG"):
        seq[1]
    with pytest.raises(InputError, match="frame2.png"):
        seq.validate(decode=True)


def test_sequence_rejects_other_inputs(tmp_path: Path, rng: np.random.Generator) -> None:
    with pytest.raises(InputError, match="nothing: no such file or folder"):
        LDRSequence(tmp_path / "nothing", exposures="-2,1")
    single = write_ldr(tmp_path / "one.png", _codes(rng, 8))
    with pytest.raises(InputError, match="one.png: is a single image"):
        LDRSequence(single, exposures="-2,1")
    frames = tmp_path / "frames"
    frames.mkdir()
    _write_frames(frames, 2, rng)
    write_ldr(frames / "frame2.tif", _codes(rng, 8))
    with pytest.raises(InputError, match="frame2.tif: has the same name as frame2.png"):
        LDRSequence(frames, exposures="-2,1")


# ============================================================================ exposures
def test_exposure_cycle_with_offset(tmp_path: Path, rng: np.random.Generator) -> None:
    assert parse_exposure_cycle("-2,1") == [-2.0, 1.0]
    assert parse_exposure_cycle("=-1.5, +1.5") == [-1.5, 1.5]
    assert parse_exposure_cycle("-2,0,2") == [-2.0, 0.0, 2.0]
    assert exposures_for_frames([-2.0, 0.0, 2.0], 5, offset=1) == [0.0, 2.0, -2.0, 0.0, 2.0]
    assert exposures_for_frames([-2.0, 1.0], 3, offset=-1) == [1.0, -2.0, 1.0]
    _write_frames(tmp_path, 4, rng)
    seq = LDRSequence(tmp_path, exposures="-2,0,2", exposure_offset=2)
    assert seq.exposures == [2.0, -2.0, 0.0, 2.0]
    assert LDRSequence(tmp_path, exposures=[0.5, -1, 0.5, -1]).exposures == [0.5, -1.0, 0.5, -1.0]


@pytest.mark.parametrize(("spec", "problem"), [
    ("-2,x", "'x' is not a number"),
    ("-2,nan", "'nan' is not finite"),
    ("1", "holds one exposure"),
    ("1,1", "holds one exposure"),
    ("", "is empty"),
])
def test_exposure_cycle_errors(spec: str, problem: str) -> None:
    with pytest.raises(InputError, match=f"^--exposures: exposure cycle .*{problem}"):
        parse_exposure_cycle(spec)


def test_sequence_exposure_errors_name_folder(tmp_path: Path, rng: np.random.Generator) -> None:
    _write_frames(tmp_path, 4, rng)
    folder = str(tmp_path)
    with pytest.raises(InputError, match=f"^{folder}: no exposures given"):
        LDRSequence(tmp_path)
    with pytest.raises(InputError, match=f"^{folder}: 2 exposures given for 4 frames"):
        LDRSequence(tmp_path, exposures=[-2.0, 1.0])
    with pytest.raises(InputError, match=f"^{folder}: exposure cycle '-2,y'"):
        LDRSequence(tmp_path, exposures="-2,y")
    with pytest.raises(InputError, match=f"^{folder}: .*cover only one exposure"):
        LDRSequence(tmp_path, exposures=[1.0] * 4)
    with pytest.raises(InputError, match=f"^{folder}: exposure_offset applies only"):
        LDRSequence(tmp_path, exposures=[-2.0, 1.0, -2.0, 1.0], exposure_offset=1)


# ============================================================================ sidecars
def test_sidecar_evs(tmp_path: Path, rng: np.random.Generator) -> None:
    _write_frames(tmp_path, 4, rng)
    (tmp_path / "exposures.csv").write_text(
        "# EV per frame\nframe,ev\nframe3.png,-2\nframe1,+1.5\n\nframe2.png, -1/2\nframe4,0\n"
    )
    assert find_sidecar(tmp_path) == tmp_path / "exposures.csv"
    seq = LDRSequence(tmp_path)
    assert seq.exposures == [1.5, -0.5, -2.0, 0.0]
    other = tmp_path / "elsewhere.txt"
    write_sidecar(other, seq.names, [-2.0, 1.0, -2.0, 1.0])
    assert LDRSequence(tmp_path, exposures=other).exposures == [-2.0, 1.0, -2.0, 1.0]
    assert LDRSequence(tmp_path, exposures=str(other)).exposures == [-2.0, 1.0, -2.0, 1.0]
    assert read_sidecar(other, [f"frame{i}.png" for i in range(1, 5)]) == [-2.0, 1.0, -2.0, 1.0]
    assert _leftovers(tmp_path) == []


def test_sidecar_exposure_times(tmp_path: Path) -> None:
    names = ["a.png", "b.png", "c.png", "d.png"]
    path = tmp_path / "exposures.txt"
    path.write_text("exposure_time\n1/400\n0.02\n0.0025\n1/50\n")
    assert read_sidecar(path, names) == pytest.approx([-1.5, 1.5, -1.5, 1.5], abs=1e-6)
    path.write_text("# reference_time: 0.0025\nframe,exposure_time\na,0.0025\nb,0.02\n"
                    "c,0.0025\nd,0.02\n")
    assert read_sidecar(path, names) == pytest.approx([0.0, 3.0, 0.0, 3.0], abs=1e-6)
    path.write_text("frame,exposure_time\na,0.01\nb,0\nc,0.01\nd,0.02\n")
    with pytest.raises(InputError, match="exposures.txt: line 3: exposure time '0' is not "
                                         "positive"):
        read_sidecar(path, names)


def test_sidecar_missing_and_unknown_frames(tmp_path: Path) -> None:
    names = [f"{i:04d}.png" for i in range(1, 9)]
    path = tmp_path / "exposures.csv"
    path.write_text("frame,ev\n0001.png,-2\n0002.png,1\n0003,-2\n")
    with pytest.raises(InputError) as info:
        read_sidecar(path, names)
    message = str(info.value)
    assert message.startswith(f"{path}: has no entry for 5 of 8 frames: 0004.png, 0005.png")
    assert "(5 in all)" not in message and "0008.png" in message
    path.write_text("-2\n1\n-2\n")
    with pytest.raises(InputError, match="exposures.csv: lists 3 exposures for 8 frames; "
                                         "missing entries for 0004.png"):
        read_sidecar(path, names)
    path.write_text("frame,ev\n" + "".join(f"{n},-2\n" for n in names) + "0009.png,1\n")
    with pytest.raises(InputError, match="exposures.csv: lists frames that are not in the "
                                         "sequence: '0009.png' \\(line 10\\)"):
        read_sidecar(path, names)
    path.write_text("0001.png,-2\n0001,1\n")
    with pytest.raises(InputError, match="exposures.csv: line 2: frame 0001.png is listed "
                                         "twice"):
        read_sidecar(path, names)


@pytest.mark.parametrize(("text", "problem"), [
    ("frame,ev\na,-2\nb,nan\n", "line 3: 'nan' is not a finite value"),
    ("-2\ninf\n", "line 2: 'inf' is not a finite value"),
    ("frame,ev\na,-2\nb,bright\n", "line 3: 'bright' is not a number"),
    ("frame,stops\na,-2\nb,1\n", "line 1: 'stops' is not a number \\(a header line"),
    ("frame,ev\na,1\nb,1\n", "lists only one exposure \\(\\+1 EV\\)"),
    ("exposure_time\n0.01\n0.01\n", "lists only one exposure \\(0.01 s\\)"),
    ("a,-2\n1\n", "line 2: mixes"),
    ("a,-2,3\nb,1\n", "line 1: expected '<frame>,<value>' or '<value>', found 3 fields"),
    ("# only a comment\n", "lists no exposures"),
    ("# reference_time: 0.01\n-2\n1\n", "reference_time applies only to exposure times"),
])
def test_sidecar_bad_values(tmp_path: Path, text: str, problem: str) -> None:
    path = tmp_path / "exposures.txt"
    path.write_text(text)
    with pytest.raises(InputError, match=f"^{path}: {problem}"):
        read_sidecar(path, ["a.png", "b.png"])


def test_sidecar_file_errors(tmp_path: Path, rng: np.random.Generator) -> None:
    with pytest.raises(InputError, match="gone.txt: no such exposure sidecar file"):
        read_sidecar(tmp_path / "gone.txt", ["a"])
    _write_frames(tmp_path, 2, rng)
    (tmp_path / "exposures.txt").write_text("-2\n1\n")
    (tmp_path / "exposures.csv").write_text("-2\n1\n")
    with pytest.raises(InputError, match="exposures.csv: both exposures.txt and exposures.csv"):
        LDRSequence(tmp_path)
    with pytest.raises(InputError, match="x.csv: frame name 'a,b' cannot be written"):
        write_sidecar(tmp_path / "x.csv", ["a,b"], [1.0])


# ============================================================================ video
def _write_video(path: Path, frames: list[np.ndarray], fps: float = 10.0) -> None:
    writer = imageio_ffmpeg.write_frames(
        str(path), (frames[0].shape[1], frames[0].shape[0]), fps=fps, codec="libx264",
        pix_fmt_out="yuv420p", quality=None, output_params=["-crf", "0"],
        ffmpeg_log_level="error",
    )
    writer.send(None)
    for frame in frames:
        writer.send(np.ascontiguousarray(frame))
    writer.close()


def test_video_round_trip(tmp_path: Path) -> None:
    y, x = np.mgrid[0:48, 0:64]
    base = np.stack([x * 2, y * 3, np.full_like(x, 60)], -1)
    frames = [np.clip(base + 25 * i, 0, 255).astype(np.uint8) for i in range(6)]
    video = tmp_path / "clip.mp4"
    _write_video(video, frames)
    (tmp_path / "clip.exposures.txt").write_text("-2\n1\n-2\n1\n-2\n1\n")

    with LDRSequence(video, cache_size=2) as seq:
        assert seq.is_video and len(seq) == 6 and seq.size == (48, 64) and seq.bits == 8
        assert seq.fps == pytest.approx(10.0)
        assert seq.names == [f"clip_{i:06d}" for i in range(6)]
        assert seq.exposures == [-2.0, 1.0, -2.0, 1.0, -2.0, 1.0]
        expected = [f.astype(np.float32) / 255 for f in frames]
        decoded = list(seq.iter_frames())
        assert len(decoded) == 6
        for got, want in zip(decoded, expected, strict=True):
            assert got.shape == (48, 64, 3) and got.dtype == np.float32
            assert np.abs(got - want).mean() < 3 / 255
        # random access: forward, backward past the cache (decoder restart), from the end
        for i in [4, 1, 5, 0, -1, 2]:
            np.testing.assert_array_equal(seq[i], decoded[i])
        clone = pickle.loads(pickle.dumps(seq))
        np.testing.assert_array_equal(clone[3], decoded[3])
        clone.close()

    assert LDRSequence(video, exposures="-1,1", exposure_offset=1).exposures[:2] == [1.0, -1.0]


def test_video_read_to_its_end_leaves_no_open_pipe(tmp_path: Path) -> None:
    """Reading a video to its last frame, then closing it, leaves no ffmpeg pipe for the
    garbage collector (a ResourceWarning that `hdrnet reconstruct` would print)."""
    import gc
    import warnings

    frames = [np.full((16, 32, 3), 40 * i, np.uint8) for i in range(4)]
    video = tmp_path / "clip.mp4"
    _write_video(video, frames)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        seq = LDRSequence(video, exposures="-2,1", cache_size=1)
        assert len(list(seq.iter_frames())) == 4  # to the end: ffmpeg has exited
        seq[3]
        seq.close()
        del seq
        gc.collect()
    leaks = [str(w.message) for w in caught if issubclass(w.category, ResourceWarning)]
    assert leaks == []


def test_video_high_bit_depth(tmp_path: Path) -> None:
    y, x = np.mgrid[0:48, 0:64]
    base = np.stack([x * 900, y * 1200, np.full_like(x, 20000)], -1)
    frames = [np.clip(base + 4000 * i, 0, 65535).astype("<u2") for i in range(3)]
    video = tmp_path / "deep.mkv"
    writer = imageio_ffmpeg.write_frames(
        str(video), (64, 48), fps=10, codec="libx264", pix_fmt_in="rgb48le",
        pix_fmt_out="yuv420p10le", quality=None, output_params=["-crf", "0"],
        ffmpeg_log_level="error",
    )
    writer.send(None)
    for frame in frames:
        writer.send(np.ascontiguousarray(frame))
    writer.close()
    seq = LDRSequence(video, exposures="-2,1")
    assert seq.bits == 16 and len(seq) == 3
    for got, want in zip(seq.iter_frames(), frames, strict=True):
        assert np.abs(got - want / 65535).mean() < 0.01
        assert len(np.unique(got)) > 256  # more than 8 bits came through


def test_video_corrupt(tmp_path: Path) -> None:
    bad = tmp_path / "broken.mp4"
    bad.write_bytes(os.urandom(2048))
    with pytest.raises(InputError, match="broken.mp4: cannot read the video"):
        LDRSequence(bad, exposures="-2,1")
    with pytest.raises(InputError, match="notes.txt: is neither a folder of frames nor a video"):
        (tmp_path / "notes.txt").write_text("hi")
        LDRSequence(tmp_path / "notes.txt", exposures="-2,1")


def test_bigtiff_and_empty_frames(tmp_path: Path, rng: np.random.Generator) -> None:
    codes = rng.integers(0, 65536, (8, 8, 3)).astype(np.uint16)
    tifffile.imwrite(tmp_path / "big.tif", codes, bigtiff=True, photometric="rgb")
    image, bits = read_ldr(tmp_path / "big.tif")
    assert bits == 16 and np.array_equal(np.rint(image * 65535).astype(np.uint16), codes)
    (tmp_path / "empty.png").write_bytes(b"")
    with pytest.raises(InputError, match="empty.png: file is empty"):
        read_ldr(tmp_path / "empty.png")
