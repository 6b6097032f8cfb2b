"""Property-based fuzzing of the input layer (hypothesis, a bounded number of examples so the
file runs in well under 30 s; ``benchmarks/fuzz.py --cases N`` is the long form).

Every property is the same contract: a valid input gives the right answer; anything else is
refused with the documented exception on one line that names the file or the argument, and
leaves nothing behind."""

import math
import re
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import tiny_net
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hdrnet.inference import CheckpointError, Reconstructor, load_model, save_weights
from hdrnet.io import InputError, parse_exposure_cycle, read_exr, read_ldr, read_sidecar, write_exr
from hdrnet.io.exposures import MAX_ABS_EV
from hdrnet.io.png import raw_png
from hdrnet.photometry import GAMMA_LIMITS, SIGMOID_N_LIMITS, SIGMOID_SIGMA_LIMITS, get_response
from hdrnet.validation import MAX_SCALE

#: examples per property: 8 properties x 30 examples stay well inside 30 s on one core
EXAMPLES = 30
FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])


def _one_line(exc: BaseException, start: str) -> None:
    """The refusal is one line that starts by naming the file or argument (``start``)."""
    text = str(exc)
    assert "\n" not in text and "\r" not in text, text
    assert text.startswith(start), (start, text)


def _ev(token: str) -> float | None:
    """The documented EV syntax: a float or a fraction such as ``1/3``, no ``_``."""
    num, slash, den = token.partition("/")
    if "_" in token:
        return None
    try:
        return float(num) / float(den) if slash else float(token)
    except (ValueError, ZeroDivisionError):
        return None


def _expected_cycle(spec: str) -> list[float] | None:
    """The cycle a spec documents (EVs split by commas and/or spaces, an optional leading
    ``=``, finite and within ±MAX_ABS_EV, two distinct at least), None where it is invalid."""
    text = spec.strip()
    text = text[1:].strip() if text.startswith("=") else text
    fields = text.split(",")
    if not text or any(not f.strip() for f in fields):
        return None
    values = [_ev(t) for f in fields for t in f.split()]
    if any(v is None or not math.isfinite(v) or abs(v) > MAX_ABS_EV for v in values):
        return None
    return values if len(set(values)) >= 2 else None


# ----------------------------------------------------------------------------- exposure cycles
_token = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-100, 100).map(str),
    st.sampled_from(["", " ", "nan", "-inf", "1/3", "1/0", "abc", "1_0", "+2", "=1"]),
)


@FUZZ
@given(st.lists(_token, min_size=1, max_size=5), st.sampled_from([",", ", ", ",,", " "]))
def test_cycle_specs(tokens, sep):
    spec = sep.join(tokens)
    expected = _expected_cycle(spec)
    try:
        cycle = parse_exposure_cycle(spec)
    except InputError as exc:
        _one_line(exc, f"--exposures: exposure cycle {spec!r}")
        assert expected is None, (spec, str(exc))  # refused only when it is invalid
        return
    assert cycle == expected


# ----------------------------------------------------------------------------- sidecars
@FUZZ
@given(st.lists(st.sampled_from([-2.0, 1.0, 0.0]), min_size=2, max_size=5),
       st.booleans(), st.sampled_from(["", "  # c", " #x", "#tail"]),
       st.lists(st.text(min_size=0, max_size=12), max_size=3))
def test_sidecars(tmp_path_factory, evs, named, comment, junk_lines):
    folder = tmp_path_factory.mktemp("side")
    names = [f"f{i}.png" for i in range(len(evs))]
    body = [f"{n},{e!r}{comment}" if named else f"{e!r}{comment}" for n, e in zip(names, evs)]
    path = folder / "exposures.csv"
    path.write_text("\n".join(["frame,ev # header" if named else "ev", *body, *junk_lines])
                    + "\n", encoding="utf-8", errors="surrogatepass")
    try:
        got = read_sidecar(path, names)
    except InputError as exc:
        _one_line(exc, str(path))
        # refused only for a reason: a '#tail' glued to the value, one exposure, or junk
        assert comment == "#tail" or len(set(evs)) < 2 or any(j.strip() for j in junk_lines)
        return
    assert got == evs


# ----------------------------------------------------------------------------- responses
@FUZZ
@given(st.sampled_from(["gamma", "sigmoid", "srgb", "linear", "log"]),
       st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=3))
def test_response_specs(name, args):
    spec = name + (":" + ",".join(repr(a) for a in args) if args else "")
    if name == "gamma":
        valid = len(args) <= 1 and all(math.isfinite(a) and GAMMA_LIMITS[0] <= a
                                       <= GAMMA_LIMITS[1] for a in args)
    elif name == "sigmoid":
        valid = not args or (len(args) == 2 and all(math.isfinite(a) for a in args)
                             and SIGMOID_N_LIMITS[0] <= args[0] <= SIGMOID_N_LIMITS[1]
                             and SIGMOID_SIGMA_LIMITS[0] <= args[1] <= SIGMOID_SIGMA_LIMITS[1])
    else:
        valid = name in ("srgb", "linear") and not args
    try:
        response = get_response(spec)
    except ValueError as exc:
        assert not valid, (spec, str(exc))
        if name in ("gamma", "sigmoid"):  # parameters out of range or not two numbers
            _one_line(exc, f"bad response spec {spec!r}: ")
        elif Path(spec).suffix:  # "srgb:0.5" reads as the name of a table file: missing
            _one_line(exc, f"{spec}: cannot read response table (No such file")
        else:
            assert str(exc) == (f"unknown response {spec!r}: use linear, srgb, gamma[:γ], "
                                "sigmoid[:n,σ] or a table file")
        return
    assert valid, spec
    x = response.inverse(torch.linspace(0, 1, 65))
    assert torch.isfinite(x).all() and (x.diff() >= -1e-6).all()
    assert float(x[-1] - x[0]) > 0.5  # the codes are spread, not collapsed to one value


@FUZZ
@given(st.lists(st.floats(-2, 300, allow_nan=False), min_size=1, max_size=20))
def test_response_tables(tmp_path_factory, ys):
    path = tmp_path_factory.mktemp("table") / "curve.txt"
    path.write_text("\n".join(repr(y) for y in ys) + "\n")
    valid = (len(ys) >= 2 and min(ys) >= -1e-6 and max(ys) <= 1 + 1e-6
             and ys[-1] - ys[0] >= 0.5 and all(b >= a for a, b in zip(ys, ys[1:])))
    try:
        response = get_response(str(path))
    except ValueError as exc:
        _one_line(exc, f"{path}: ")
        assert not valid, (ys, str(exc))  # refused only when the table is not a response
        return
    assert valid, ys
    assert torch.isfinite(response.inverse(torch.linspace(0, 1, 9))).all()


# ----------------------------------------------------------------------------- frame files
_CODES = np.random.default_rng(0).integers(0, 256, (16, 16, 3), dtype=np.uint8)
_PNG = raw_png(_CODES)


@FUZZ
@given(st.sampled_from(["truncate", "flip", "junk", "none"]), st.integers(0, 10**6),
       st.binary(max_size=64))
def test_png_mutations(tmp_path_factory, mutation, where, junk):
    data = _PNG
    if mutation == "truncate":
        data = data[: where % len(data)]
    elif mutation == "flip":
        i = 8 + where % (len(data) - 8)
        data = data[:i] + bytes([data[i] ^ (1 + where % 255)]) + data[i + 1:]
    elif mutation == "junk":
        data = junk
    path = tmp_path_factory.mktemp("png") / "f.png"
    path.write_bytes(data)
    try:
        image, bits = read_ldr(path)
    except InputError as exc:
        _one_line(exc, str(path))
        assert mutation != "none"
        return
    # accepted: exactly the original pixels, never a silently different image
    assert bits == 8 and np.array_equal(np.round(image * 255).astype(np.uint8), _CODES)


# ----------------------------------------------------------------------------- EXR files
@FUZZ
@given(st.integers(0, 10**6), st.sampled_from(["piz", "zip", "none"]))
def test_exr_truncation(tmp_path_factory, where, compression):
    folder = tmp_path_factory.mktemp("exr")
    image = np.random.default_rng(1).random((16, 16, 3)).astype(np.float32)
    path = write_exr(folder / "f.exr", image, compression=compression)
    original = read_exr(path)[0]
    data = path.read_bytes()
    path.write_bytes(data[: where % len(data)])
    try:
        got, _ = read_exr(path)
    except InputError as exc:
        _one_line(exc, str(path))
        return
    assert np.array_equal(got, original)


# ----------------------------------------------------------------------------- checkpoints
_PLAIN = st.recursive(st.none() | st.booleans() | st.integers(-3, 10**6) | st.text(max_size=5),
                      lambda c: st.lists(c, max_size=3) | st.dictionaries(
                          st.text(max_size=8), c, max_size=3), max_leaves=8)


@FUZZ
@given(st.dictionaries(st.sampled_from(["format", "net_config", "state_dict", "hdrnet",
                                        "meta", "global_step"]), _PLAIN, max_size=4),
       st.booleans(), st.booleans())
def test_checkpoint_dicts(tmp_path_factory, payload, with_format, with_config):
    folder = tmp_path_factory.mktemp("ckpt")
    good = torch.load(save_weights(tiny_net(), folder / "good.pt"), weights_only=True)
    if with_format:
        payload["format"] = "hdrnet-weights-v1"
    if with_config:
        payload["net_config"] = {**good["net_config"], **(
            payload["net_config"] if isinstance(payload.get("net_config"), dict) else {})}
    path = folder / "c.pt"
    torch.save(payload, path)
    with pytest.raises(CheckpointError) as err:  # no real weights: never a loadable model
        load_model(path)
    _one_line(err.value, str(path))


# ----------------------------------------------------------------------------- API arguments
_NET = tiny_net()
#: how every documented refusal of Reconstructor(scale=...) and its stream() starts
_STREAM_REFUSAL = re.compile(
    r"scale must be a power of two from 1 to \d+"
    r"|frames: (frame \d+ |an array of frames has 4 dimensions)|frames holds no frames$"
    r"|exposures: |exposures hold non-finite values$|only: "
    r"|the model is for 2 exposures but the clip has \d+ distinct exposures"
    r"|frame \d+: exposure \S+ breaks the 2-exposure cycle"
)


@FUZZ
@given(st.sampled_from([(3, 32, 40, 3), (3, 3, 32, 40), (3, 32, 40, 4), (3, 3, 32, 3),
                        (3, 8, 8, 3), (32, 40, 3), (0, 32, 40, 3)]),
       st.lists(st.one_of(st.floats(), st.sampled_from([-2.0, 1.0])), min_size=0, max_size=4),
       st.one_of(st.none(), st.lists(st.integers(-2, 5), max_size=3)),
       st.one_of(st.none(), st.integers(-1, 8), st.just((1, 2)), st.just(3)))
def test_stream_arguments(one_thread, shape, exposures, only, scale):
    frames = torch.rand(shape) if len(shape) == 4 and shape[1] == 3 else np.random.rand(
        *shape).astype(np.float32)
    t = shape[0]
    valid = (
        shape in ((3, 32, 40, 3), (3, 3, 32, 40))  # (T, H, W, 3) or (T, 3, H, W), >= 32 px
        # one finite EV per frame, two distinct ones, alternating
        and len(exposures) == t and len(set(exposures)) == 2
        and all(math.isfinite(e) and abs(e) <= MAX_ABS_EV for e in exposures)
        and all(exposures[i] == exposures[i - 2] for i in range(2, t))
        and (only is None or all(0 <= i < t for i in only))
        and (scale is None or scale == (1, 2) or (isinstance(scale, int) and 1 <= scale
                                                  <= MAX_SCALE and not scale & (scale - 1)))
    )
    try:
        rec = Reconstructor(_NET, scale=scale)
        out = list(rec.stream(frames, exposures, "srgb", only=only))
    except ValueError as exc:
        text = str(exc)
        assert "\n" not in text
        assert _STREAM_REFUSAL.match(text), text  # names the argument at fault
        assert not valid, text
        return
    assert valid
    assert [i for i, _ in out] == (sorted(set(only)) if only is not None else list(range(t)))
    assert all(torch.isfinite(h).all() and h.shape[0] == 3 for _, h in out)

