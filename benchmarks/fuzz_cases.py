"""The case families of ``benchmarks/fuzz.py``: each builds one input from a random stream,
says whether it is valid (hdrnet's documented contract) and how to check an accepted result.

Each ``case_*`` returns ``(valid, call, names, check)``: ``call()`` runs the operation,
``names`` are the file or argument names a clean refusal must mention, and ``check(result)``
says whether an accepted result is right (``"same"`` where an invalid input was read exactly
as its intact original). The CLI family (``case_cli``) lives in ``fuzz.py`` itself.
"""

from __future__ import annotations

import os
import random
import struct
from pathlib import Path

import numpy as np
import torch

from hdrnet.inference import Reconstructor, load_model, save_weights
from hdrnet.io import (
    parse_exposure_cycle,
    read_exr,
    read_ldr,
    read_sidecar,
    write_exr,
    write_ldr,
)
from hdrnet.io.png import raw_png
from hdrnet.models import HDRNet
from hdrnet.photometry import get_response

#: the contract's EV bound (hdrnet.io.exposures.MAX_ABS_EV), restated so that this script
#: also runs against checkouts older than it
MAX_ABS_EV = 64.0
#: a tiny network (the test suite's sizes) so that valid API and CLI cases run in ms
TINY = dict(feature_channels=(8, 12, 16), fusion_channels=(16, 24), max_displacement=2,
            head_channels=(8, 12, 16), flow_scale=1)
#: frame size of generated clips: the network's minimum side
SIDE = 32
#: family -> share of the cases
WEIGHTS = {"cycle": 14, "sidecar": 14, "response": 10, "frame": 20, "exr": 8, "ckpt": 10,
           "api": 14, "cli": 10}


class Verdict(Exception):
    """Raised inside a case to give its outcome class."""

    def __init__(self, outcome: str, note: str = "") -> None:
        super().__init__(note)
        self.outcome, self.note = outcome, note


def case_cycle(rng: random.Random, work: Path):
    tokens = ["-2", "1", "0", "2", "+1.5", "-1/3", "1e308", "-1e308", "nan", "inf", "70",
              "-64", "abc", "1_0", "", " ", "0x10", "1/0", "3", "-2.0"]
    n = rng.randint(1, 4)
    fields = [rng.choice(tokens) for _ in range(n)]
    sep = rng.choice([",", ", ", " ,", ",,"])
    spec = sep.join(fields)
    if rng.random() < 0.15:
        spec = "=" + spec
    if rng.random() < 0.1:
        spec = spec + ","

    def expected():
        text = spec[1:] if spec.startswith("=") else spec
        parts = text.split(",")
        values = []
        for part in parts:
            toks = part.split()
            if not toks:
                return None
            for t in toks:
                try:
                    v = float(t.split("/")[0]) / float(t.split("/")[1]) if "/" in t else float(t)
                except (ValueError, ZeroDivisionError, IndexError):
                    return None
                if "_" in t or t.lower().startswith(("0x", "+0x", "-0x")):
                    return None
                if not np.isfinite(v) or abs(v) > MAX_ABS_EV:
                    return None
                values.append(v)
        return values if len(set(values)) >= 2 else None

    want = expected()
    return (want is not None, lambda: parse_exposure_cycle(spec), ("--exposures",),
            lambda got: [float(v) for v in got] == want)


def case_sidecar(rng: random.Random, work: Path):
    names = [f"f{i}.png" for i in range(rng.randint(2, 5))]
    evs = [rng.choice([-2.0, 1.0, 0.0, 2.0]) for _ in names]
    if len(set(evs)) < 2:
        evs[0], evs[1] = -2.0, 1.0
    named = rng.random() < 0.6
    lines = ["# exposures", "frame,ev" if named else "ev"] if rng.random() < 0.8 else []
    body = [f"{n},{e!r}" if named else f"{e!r}" for n, e in zip(names, evs)]
    if named:
        rng.shuffle(body)
    valid = True
    mutation = rng.choice(["none", "inline", "spaces", "blank", "stem", "dup", "drop", "unknown",
                           "nan", "big", "junk", "extra", "mix", "bytes", "same", "empty_name",
                           "header_comment"])
    if mutation == "inline":
        body = [b + "  # note" for b in body]
    elif mutation == "header_comment" and lines:
        lines[-1] += " # c"
    elif mutation == "spaces":
        body = [" " + b.replace(",", " , ") + " " for b in body]
    elif mutation == "blank":
        body.insert(1, "")
    elif mutation == "stem" and named:
        body = [b.replace(".png", "", 1) for b in body]
    elif mutation == "dup" and named:
        body.append(body[0])
        valid = False
    elif mutation == "drop":
        body.pop()
        valid = False
    elif mutation == "unknown" and named:
        body.append("zzz.png,1")
        valid = False
    elif mutation in ("nan", "big", "junk"):
        i = rng.randrange(len(body))
        value = {"nan": "nan", "big": "1e308", "junk": "abc"}[mutation]
        body[i] = (body[i].rsplit(",", 1)[0] + "," + value) if named else value
        valid = False
    elif mutation == "extra":
        body[0] += ",3"
        valid = False
    elif mutation == "mix" and named:
        body[0] = body[0].split(",", 1)[1]
        valid = False
    elif mutation == "same":
        body = [f"{n},1.0" if named else "1.0" for n in names]
        valid = False
    elif mutation == "empty_name" and named:
        body[0] = "," + body[0].split(",", 1)[1]
        valid = False
    path = work / "exposures.csv"
    data = "\n".join(lines + body) + "\n"
    raw = data.encode()
    if mutation == "bytes":
        raw = raw[:4] + b"\xff\xfe" + raw[4:]
        valid = False
    path.write_bytes(raw)
    return (valid, lambda: read_sidecar(path, names), (str(path),),
            lambda got: [float(v) for v in got] == evs)


def case_response(rng: random.Random, work: Path):
    kind = rng.choice(["gamma", "sigmoid", "named", "table", "junk"])
    if kind == "gamma":
        g = rng.choice([2.2, 1.8, 0.5, 9.0, 1e-300, 1e300, -1.0, 0.0, float("nan"),
                        float("inf"), 0.01, 20.0])
        spec, valid = f"gamma:{g}", 0.1 <= g <= 10.0
    elif kind == "sigmoid":
        n = rng.choice([0.9, 0.7, 1e-300, float("inf"), 5.0, -1.0, 20.0])
        s = rng.choice([0.6, 0.5, 1e-300, 1e300, 50.0, 0.0, float("nan")])
        spec, valid = f"sigmoid:{n},{s}", 0.1 <= n <= 10.0 and 0.01 <= s <= 100.0
    elif kind == "named":
        spec = rng.choice(["srgb", "linear", "gamma", "sigmoid", "SRGB", "srgb:2", "log", ""])
        valid = spec.lower() in ("srgb", "linear", "gamma", "sigmoid")
    elif kind == "table":
        shape = rng.choice(["ramp", "gamma", "constant", "codes255", "decreasing", "binary",
                            "narrow", "one"])
        xs = np.linspace(0, 1, 16)
        ys = {"ramp": xs, "gamma": xs ** (1 / 2.2), "constant": np.full(16, 0.5),
              "codes255": xs * 255, "decreasing": 1 - xs, "narrow": 0.4 + 0.05 * xs,
              "one": xs[:1], "binary": xs}[shape]
        path = work / "table.txt"
        if shape == "binary":
            path.write_bytes(b"\x89\xff\x00\x01" * 8)
        else:
            path.write_text("\n".join(f"{v:.6f}" for v in ys) + "\n")
        spec, valid = str(path), shape in ("ramp", "gamma")
    else:
        spec, valid = rng.choice(["gamma:abc", "sigmoid:1", "sigmoid:1,2,3", "gamma:2:2",
                                  "nosuch.txt", "gamma:-"]), False

    def check(resp):
        y = torch.linspace(0, 1, 33)
        x = resp.inverse(y)
        fine = bool(torch.isfinite(x).all()) and bool((x.diff() >= -1e-6).all())
        # a response must spread the codes: a curve that sends them all to ~one value is wrong
        return fine and float(x[-1] - x[0]) > 0.5
    return valid, lambda: get_response(spec), (spec or repr(spec),), check  # names the spec


def case_frame(rng: random.Random, work: Path):
    codes = np.random.default_rng(rng.randrange(2**32)).integers(0, 256, (SIDE, SIDE, 3),
                                                                  dtype=np.uint8)
    kind = rng.choice(["png8", "png16", "jpg", "tif8", "tif16", "handpng"])
    ext = {"png8": ".png", "png16": ".png", "jpg": ".jpg", "tif8": ".tif", "tif16": ".tif",
           "handpng": ".png"}[kind]
    path = work / f"frame{ext}"
    bits = 16 if kind.endswith("16") else 8
    image = codes.astype(np.float32) / 255.0
    if kind == "handpng":
        path.write_bytes(raw_png(codes))
    else:
        write_ldr(path, image, bits=bits)
    original = read_ldr(path)[0]
    data = path.read_bytes()
    mutation = rng.choice(["none", "truncate", "flip", "junk", "empty", "bomb", "iend",
                           "rename", "zero_tail"])
    valid = mutation == "none"
    if mutation == "truncate":
        data = data[: rng.randrange(1, len(data))]
    elif mutation in ("flip", "zero_tail") and ext == ".jpg":
        mutation, valid = "none", True  # JPEG has no checksum: damage there is undetectable
    elif mutation == "flip" and ext == ".png":
        i = rng.randrange(8, len(data))
        data = data[:i] + bytes([data[i] ^ (1 << rng.randrange(8))]) + data[i + 1:]
    elif mutation == "flip":
        mutation, valid = "none", True
    elif mutation == "junk":
        data = bytes(rng.randrange(256) for _ in range(rng.randint(0, 300)))
    elif mutation == "empty":
        data = b""
    elif mutation == "bomb":
        big = rng.choice([12000, 20000, 65000])
        data = raw_png(codes).replace(struct.pack(">II", SIDE, SIDE), struct.pack(
            ">II", big, big), 1)
        path = work / "frame.png"
    elif mutation == "iend":
        if ext != ".png":
            mutation, valid = "none", True
        else:
            data = data[:-12]
    elif mutation == "zero_tail":
        cut = rng.randint(16, max(17, len(data) // 3))
        data = data[:-cut] + bytes(cut)
    elif mutation == "rename":  # mislabelled: may be refused, or read exactly as it is
        path = path.with_suffix(".png" if ext != ".png" else ".jpg")
        valid = False
    for p in work.iterdir():
        if p.is_file():
            p.unlink()
    path.write_bytes(data)

    def check(got):
        image_read = got[0]
        same = image_read.shape == original.shape and np.array_equal(image_read, original)
        if valid:
            return same
        return "same" if same else False
    return valid, lambda: read_ldr(path), (str(path),), check


def case_exr(rng: random.Random, work: Path):
    image = np.random.default_rng(rng.randrange(2**32)).random((SIDE, SIDE, 3)).astype(
        np.float32) * 4
    path = work / "hdr.exr"
    write_exr(path, image, half=rng.random() < 0.5,
              compression=rng.choice(["piz", "zip", "none"]), attributes={"ev": 1.0})
    original = read_exr(path)[0]
    data = path.read_bytes()
    mutation = rng.choice(["none", "truncate", "junk", "magic_only", "nan"])
    valid = mutation == "none"
    if mutation == "truncate":
        data = data[: rng.randrange(1, len(data))]
    elif mutation == "junk":
        data = b"v/1\x01" + bytes(rng.randrange(256) for _ in range(rng.randint(0, 200)))
    elif mutation == "magic_only":
        data = data[:4]
    if mutation == "nan":
        import OpenEXR
        bad = image.copy()
        bad[0, 0, 0] = np.nan
        OpenEXR.File({"type": OpenEXR.scanlineimage}, {"RGB": bad}).write(str(path))
    else:
        path.write_bytes(data)

    def check(got):
        same = np.array_equal(got[0], original)
        return same if valid else ("same" if same else False)
    return valid, lambda: read_exr(path), (str(path),), check


class _Payload:
    marker = ""

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def case_ckpt(rng: random.Random, work: Path, tiny: HDRNet):
    good_path = work / "good.pt"
    if not good_path.exists():
        save_weights(tiny, good_path)
    good = torch.load(good_path, weights_only=True)
    path = work / "ckpt.pt"
    marker = work / "pwned"
    mutation = rng.choice(["none", "lightning", "int_meta", "no_config", "list", "none_obj",
                           "bad_exposures", "unknown_key", "misfit", "nan", "not_tensors",
                           "tamper", "truncate", "junk", "config_str", "huge"])
    valid = mutation in ("none", "lightning")
    cfg = good["net_config"]
    payloads = {
        "none": good,
        "lightning": {"hdrnet": {"net_config": cfg}, "state_dict": {
            "net." + k: v for k, v in good["state_dict"].items()}, "global_step": 3},
        "int_meta": {"hdrnet": 1, "state_dict": {}},
        "no_config": {"format": "hdrnet-weights-v1", "state_dict": good["state_dict"]},
        "list": [1, 2, 3], "none_obj": None,
        "bad_exposures": {**good, "net_config": {**cfg, "num_exposures": 9}},
        "unknown_key": {**good, "net_config": {**cfg, "evil": 1}},
        "misfit": {**good, "net_config": {**cfg, "feature_channels": [16, 32, 48]}},
        "nan": {**good, "state_dict": {k: v * float("nan") if v.is_floating_point() else v
                                       for k, v in good["state_dict"].items()}},
        "not_tensors": {**good, "state_dict": {"a": 1}},
        "config_str": {**good, "net_config": "num_exposures=2"},
        "huge": {**good, "net_config": {**cfg, "feature_channels": [10**6, 10**6, 10**6]}},
    }
    if mutation == "tamper":
        payload = _Payload()
        payload.marker = str(marker)
        torch.save({"format": "hdrnet-weights-v1", "net_config": payload}, path)
    elif mutation == "truncate":
        raw = good_path.read_bytes()
        path.write_bytes(raw[: rng.randrange(1, len(raw))])
    elif mutation == "junk":
        path.write_bytes(bytes(rng.randrange(256) for _ in range(rng.randint(0, 500))))
    else:
        torch.save(payloads[mutation], path)

    def call():
        net = load_model(path)
        if marker.exists():
            marker.unlink()
            raise Verdict("silently_wrong", "a tampered checkpoint's payload ran")
        return net

    def check(net):
        return all(torch.equal(a, b) for a, b in zip(net.state_dict().values(),
                                                     tiny.state_dict().values()))
    return valid, call, (str(path),), check


#: the argument each invalid mutation of case_api breaks (the others break ``frames``)
_API_ARGUMENT = {"only_bad": "only", "nan_ev": "exposures", "big_ev": "exposures",
                 "str_ev": "exposures", "few_ev": "exposures", "scale0": "scale",
                 "scale_bad": "scale", "threads0": "threads", "device": "device",
                 "model_int": "model", "length_bad": "length"}


def case_api(rng: random.Random, work: Path, tiny: HDRNet):
    t = rng.randint(2, 4)
    g = np.random.default_rng(rng.randrange(2**32))
    frames: object = g.random((t, SIDE, SIDE + 8, 3)).astype(np.float32)
    exposures: object = [[-2.0, 1.0][i % 2] for i in range(t)]
    kwargs: dict = {}
    init: dict = {}
    valid = True
    mutation = rng.choice(["none", "tensor", "uint8", "list", "func", "channels4", "channels1",
                           "ambiguous", "sizes", "generator", "only_bad", "only_ok", "nan_ev",
                           "big_ev", "str_ev", "few_ev", "path", "scale0", "scale_bad",
                           "threads0", "device", "model_int", "codes255", "nan_frame",
                           "small", "bool", "length_bad", "scale_ok", "one_frame"])
    arr = frames
    if mutation == "tensor":
        frames = torch.from_numpy(arr).permute(0, 3, 1, 2).contiguous()
    elif mutation == "uint8":
        frames = (arr * 255).astype(np.uint8)
    elif mutation == "list":
        frames = list(arr)
    elif mutation == "func":
        frames, kwargs["length"] = (lambda i: arr[i]), t
    elif mutation == "channels4":
        frames, valid = g.random((t, SIDE, SIDE, 4)).astype(np.float32), False
    elif mutation == "channels1":
        frames, valid = g.random((t, SIDE, SIDE, 1)).astype(np.float32), False
    elif mutation == "ambiguous":
        frames, valid = g.random((t, 3, SIDE, 3)).astype(np.float32), False
    elif mutation == "sizes":
        frames, valid = [arr[0]] + [a[: SIDE - 0, :SIDE] for a in arr[1:]], False
    elif mutation == "generator":
        frames, kwargs["length"], valid = (a for a in arr), t, False
    elif mutation == "only_bad":
        kwargs["only"], valid = [rng.choice([t, 99, -1])], False
    elif mutation == "only_ok":
        kwargs["only"] = [t - 1]
    elif mutation == "nan_ev":
        exposures, valid = [float("nan")] + exposures[1:], False
    elif mutation == "big_ev":
        exposures, valid = [rng.choice([1e308, -1e308, 1e5])] + exposures[1:], False
    elif mutation == "str_ev":
        exposures, valid = ["a"] * t, False
    elif mutation == "few_ev":
        exposures, valid = exposures[:-1], False
    elif mutation == "path":
        frames, valid = str(work), False
    elif mutation == "scale0":
        init["scale"], valid = rng.choice([0, -1]), False
    elif mutation == "scale_bad":
        init["scale"], valid = rng.choice([3, (1, 0), "2", 1000]), False
    elif mutation == "scale_ok":
        init["scale"] = rng.choice([1, 2, (1, 2)])
    elif mutation == "threads0":
        init["threads"], valid = rng.choice([0, -1]), False
    elif mutation == "device":
        init["device"], valid = rng.choice(["nonsense", "cuda:abc", "mps", "meta", "cuda:99"]), False
    elif mutation == "model_int":
        init["model"], valid = rng.choice([123, 1.5, ["a"]]), False
    elif mutation == "codes255":
        frames, valid = arr * 255, False
    elif mutation == "nan_frame":
        bad = arr.copy()
        bad[0, 0, 0, 0] = np.nan
        frames, valid = bad, False
    elif mutation == "small":
        frames, valid = g.random((t, 8, 8, 3)).astype(np.float32), False
    elif mutation == "bool":
        frames, valid = arr > 0.5, False
    elif mutation == "length_bad":
        kwargs["length"], valid = t + 3, False
    elif mutation == "one_frame":
        frames, valid = arr[0], False
    init.setdefault("model", tiny)
    # the refusal must start by naming the argument the mutation broke
    names = (f"^{_API_ARGUMENT.get(mutation, 'frames')}",)
    want = list(range(t)) if "only" not in kwargs or not valid else kwargs["only"]

    def call():
        rec = Reconstructor(**init)
        return list(rec.stream(frames, exposures, "srgb", **kwargs))

    def check(out):
        idx = [i for i, _ in out]
        if idx != want:
            return False
        return all(h.shape == (3, SIDE, SIDE + 8) and bool(torch.isfinite(h).all())
                   for _, h in out)
    return valid, call, names, check
