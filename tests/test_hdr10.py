"""HDR10 video out: PQ and BT.2020 maths, the written file's colour metadata, one decoded frame
against the EXR within 10-bit quantisation, the SDR preview, EXR chromaticities, relative
``source_file`` and frame rates."""

import subprocess

import numpy as np
import pytest
from conftest import make_clip

from hdrnet.cli.reconstruct import main as reconstruct
from hdrnet.io import read_exr
from hdrnet.io.exr import REC709_CHROMATICITIES
from hdrnet.io.video_out import (
    DEFAULT_NITS,
    REC709_TO_REC2020,
    content_light_levels,
    decode_frame_yuv10,
    ffmpeg_exe,
    hdr_to_pq,
    pq_decode,
    pq_encode,
    pq_to_ycbcr420,
    probe_video,
    sdr_path,
    sdr_tone_map,
    write_hdr10_video,
    ycbcr420_to_pq,
)

#: half a 10-bit limited-range code step, in PQ signal units, for luma (876 steps) and chroma
#: (896 steps): the rounding error of one sample
Y_STEP, C_STEP = 0.5 / 876.0, 0.5 / 896.0
#: the worst R'G'B' error after Y'CbCr rounding: a luma half step plus the largest chroma
#: coefficient of the BT.2020 inverse matrix (B' = Y' + 1.8814 Cb) times a chroma half step
RGB_TOLERANCE = Y_STEP + 2.0 * (1.0 - 0.0593) * C_STEP


def _blocky_hdr(h: int = 48, w: int = 64, seed: int = 0) -> np.ndarray:
    """HDR that is constant over 2x2 blocks, so 4:2:0 chroma subsampling loses nothing."""
    rng = np.random.default_rng(seed)
    small = rng.random((h // 2, w // 2, 3)) ** 3 * 8.0
    return small.repeat(2, 0).repeat(2, 1).astype(np.float32)


def test_pq_matches_st2084_reference_points():
    # ST 2084 / BT.2100 reference values: 100 cd/m² -> 0.5081, 1000 -> 0.7518, 10000 -> 1
    np.testing.assert_allclose(pq_encode(np.array([100.0, 1000.0, 10000.0])),
                               [0.50808, 0.75183, 1.0], atol=5e-5)
    x = np.linspace(0.0, 1.0, 101)
    np.testing.assert_allclose(pq_encode(pq_decode(x)), x, atol=1e-6)
    assert pq_encode(np.array([20000.0]))[0] == pytest.approx(1.0)  # clipped at the peak


def test_rec709_to_rec2020_keeps_white_and_grey():
    np.testing.assert_allclose(REC709_TO_REC2020.sum(1), 1.0, atol=1e-6)
    grey = np.full((2, 2, 3), 0.18, np.float32)
    np.testing.assert_allclose(hdr_to_pq(grey, 100.0), pq_encode(np.full((2, 2, 3), 18.0)),
                               atol=1e-9)
    # pure Rec.709 red sits inside BT.2020: some green and blue in the wider primaries
    red = np.zeros((2, 2, 3))
    red[..., 0] = 1.0
    lin = pq_decode(hdr_to_pq(red, 100.0))[0, 0] / 100.0
    np.testing.assert_allclose(lin, REC709_TO_REC2020[:, 0], rtol=1e-5)


def test_ycbcr_round_trip_within_10_bit_rounding():
    pq = hdr_to_pq(_blocky_hdr())
    back = ycbcr420_to_pq(pq_to_ycbcr420(pq), *pq.shape[:2])
    err = np.abs(back - pq).max()
    assert 0 < err <= RGB_TOLERANCE + 1e-9


def test_hdr10_file_metadata_and_lossless_decode(tmp_path):
    frames = [_blocky_hdr(seed=s) * (1 + 0.5 * s) for s in range(3)]
    cll, fall = content_light_levels(frames)
    assert cll == int(np.ceil(np.max(np.stack(frames) @ REC709_TO_REC2020.T) * DEFAULT_NITS))
    path = write_hdr10_video(iter(frames), tmp_path / "v.mp4", (48, 64), 24.0, cll, fall,
                             lossless=True)
    info = probe_video(path)
    assert (info["codec"], info["profile"], info["pix_fmt"]) == ("hevc", "Main 10",
                                                                 "yuv420p10le")
    assert (info["color_range"], info["colorspace"], info["color_primaries"],
            info["color_trc"]) == ("tv", "bt2020nc", "bt2020", "smpte2084")
    assert (info["width"], info["height"], info["fps"]) == (64, 48, 24.0)
    assert (info["max_cll"], info["max_fall"], info["master_max_nits"]) == (cll, fall, cll)
    back = ycbcr420_to_pq(decode_frame_yuv10(path, 1, 48, 64), 48, 64)
    assert np.abs(back - hdr_to_pq(frames[1])).max() <= RGB_TOLERANCE + 1e-9
    # ffmpeg's own Y'CbCr -> RGB (nearest chroma) agrees: the matrix and range tags are right
    # (measured 0.0041: swscale's fixed-point maths and chroma siting on top of the rounding)
    raw = subprocess.run([ffmpeg_exe(), "-loglevel", "error", "-i", str(path), "-frames:v", "1",
                          "-sws_flags", "neighbor+accurate_rnd+full_chroma_int", "-f",
                          "rawvideo", "-pix_fmt", "rgb48le", "-"], capture_output=True).stdout
    rgb = np.frombuffer(raw, "<u2").reshape(48, 64, 3) / 65535.0
    assert np.abs(rgb - hdr_to_pq(frames[0])).max() < 0.006


def test_sdr_tone_curve():
    hdr = np.zeros((1, 4, 3), np.float32)
    hdr[0, :, :] = np.array([0.0, 0.18, 1.0, 4.0])[:, None]
    out = sdr_tone_map(hdr, white=4.0)
    assert out[0, 0].tolist() == [0, 0, 0] and out[0, 3].tolist() == [255, 255, 255]
    assert 100 < out[0, 1, 0] < out[0, 2, 0] < 255  # monotone, mid grey mid-scale
    colour = np.array([[[2.0, 1.0, 0.5]]], np.float32)
    c = sdr_tone_map(colour, white=16.0).astype(float)
    assert c[0, 0, 0] > c[0, 0, 1] > c[0, 0, 2]  # hue order kept


def test_reconstruct_video_exr_attributes_and_fps(tmp_path, tiny_weights, one_thread):
    clip = tmp_path / "clip"
    make_clip(clip, frames=4)
    out, video = tmp_path / "out", tmp_path / "v" / "hdr.mp4"
    args = [str(clip), "--exposures=-2,1", "--output", str(out), "--model", str(tiny_weights),
            "--quiet", "--preview", "--video", str(video), "--fps", "24", "--video-lossless"]
    assert reconstruct(args) == 0
    exr, attrs = read_exr(out / "frame_002.exr")
    assert attrs["source_file"] == "frame_002.png"
    np.testing.assert_allclose(attrs["chromaticities"], REC709_CHROMATICITIES, atol=1e-6)
    info = probe_video(video)
    assert (info["color_trc"], info["color_primaries"], info["pix_fmt"]) == (
        "smpte2084", "bt2020", "yuv420p10le")
    assert info["fps"] == 24.0 and probe_video(out / "preview.mp4")["fps"] == 24.0
    sdr = probe_video(sdr_path(video))
    assert (sdr["codec"], sdr["color_trc"], sdr["fps"]) == ("h264", "iec61966-2-1", 24.0)
    # frame 2 decoded: every luma and chroma sample within half a 10-bit step of the EXR's
    codes = np.frombuffer(decode_frame_yuv10(video, 2, 48, 64), "<u2").astype(float)
    want = np.frombuffer(pq_to_ycbcr420(hdr_to_pq(exr)), "<u2").astype(float)
    pq = hdr_to_pq(exr)
    luma = 64 + 876 * (0.2627 * pq[..., 0] + 0.6780 * pq[..., 1] + 0.0593 * pq[..., 2])
    assert np.abs(codes[:48 * 64] - luma.ravel()).max() <= 0.5 + 1e-6
    assert np.abs(codes - want).max() == 0


def test_video_options_refused_up_front(tmp_path, clip_dir, tiny_weights, capsys):
    base = [str(clip_dir), "--exposures=-2,1", "--output", str(tmp_path / "o"), "--model",
            str(tiny_weights), "--quiet"]
    assert reconstruct(base + ["--video", str(tmp_path / "x.avi")]) == 2
    assert capsys.readouterr().err.strip() == (
        f"hdrnet reconstruct: error: {tmp_path / 'x.avi'}: video must end in .mp4, .mov, .mkv")
    assert reconstruct(base + ["--video", str(tmp_path / "x.mp4"), "--nits", "-5"]) == 2
    assert capsys.readouterr().err.strip() == (
        "hdrnet reconstruct: error: --nits must be a positive number of cd/m² per EV-0 unit, "
        "got -5.0")
    assert not (tmp_path / "o").exists() or not list((tmp_path / "o").glob("*.exr"))


def test_preview_keeps_the_input_videos_frame_rate(tmp_path, tiny_weights, one_thread):
    import imageio_ffmpeg

    from hdrnet.io import read_ldr

    clip = tmp_path / "clip"
    make_clip(clip, frames=4)
    video = tmp_path / "in.mp4"
    writer = imageio_ffmpeg.write_frames(str(video), (64, 48), fps=10, codec="libx264",
                                         pix_fmt_out="yuv444p", macro_block_size=1,
                                         output_params=["-qp", "0"])
    writer.send(None)
    for p in sorted(clip.glob("*.png")):
        writer.send(np.ascontiguousarray(np.round(read_ldr(p)[0] * 255).astype(np.uint8)))
    writer.close()
    out = tmp_path / "out"
    assert reconstruct([str(video), "--exposures=-2,1", "--output", str(out), "--model",
                        str(tiny_weights), "--quiet", "--preview"]) == 0
    assert probe_video(out / "preview.mp4")["fps"] == 10.0
    _, attrs = read_exr(out / "in_000001.exr")
    assert attrs["source_file"] == "in.mp4"


def test_odd_sizes_and_matroska(tmp_path):
    from hdrnet.io import write_exr
    from hdrnet.io.video_out import write_videos_from_exrs

    rng = np.random.default_rng(3)
    exrs = [write_exr(tmp_path / f"{i}.exr", rng.random((47, 63, 3)).astype(np.float32) * 4)
            for i in range(3)]
    hdr10, sdr = write_videos_from_exrs(exrs, tmp_path / "v.mkv", 25.0, white=4.0)
    a, b = probe_video(hdr10), probe_video(sdr)
    assert (a["width"], a["height"], a["color_trc"], a["fps"]) == (64, 48, "smpte2084", 25.0)
    assert (b["color_primaries"], b["color_trc"], b["colorspace"]) == ("bt709", "iec61966-2-1",
                                                                       "bt709")
