"""The long-form fuzz campaign of hdrnet's input layer (issue 11), in one process on one core.

    python benchmarks/fuzz.py --cases 10000 [--seed 0] [--kills 3] [--json out.json]

Cases are drawn from eight families: exposure cycle strings, exposure sidecars, response specs
and tables, LDR frame files (PNG 8/16-bit, JPEG, TIFF; truncated, bit-flipped, junk, bomb
headers, odd layouts), EXR files, checkpoint files (malformed dicts, tampered pickles, misfits,
NaN weights, truncation), API arguments of Reconstructor and its stream, and ``hdrnet
reconstruct`` runs in-process (bad options, bad folders, stale outputs). ``--kills N`` adds N
runs of ``hdrnet reconstruct`` in a subprocess killed with SIGKILL at a random moment and then
resumed; the result must equal an uninterrupted run bitwise, with nothing left behind.

Every case knows whether its input is valid (the documented contract) and, if so, what the
right answer is. Outcome classes:

- ``ok``: valid input, right answer (or invalid input read exactly as its intact original);
- ``clean_refusal``: invalid input refused with the documented exception (InputError /
  ValueError / CheckpointError; exit status 2 for the CLI), one line, no warnings, nothing on
  the native stderr;
- ``messy_refusal``: refused, but on several lines, with a warning or native stderr output,
  or not naming the file or argument;
- ``valid_refused``: valid input refused;
- ``traceback``: any other exception (TypeError, KeyError, RuntimeError, ...);
- ``silently_wrong``: invalid input accepted, or a wrong answer (e.g. NaN HDR, a shifted
  exposure, transposed frames);
- ``leftover``: a temp file left in an output folder.

The script uses only public functions that exist since hdrnet 0.1.0, so the same campaign
runs against an older checkout (``PYTHONPATH=<checkout> python benchmarks/fuzz.py``).
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import traceback
import warnings
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")
import torch  # noqa: E402

torch.set_num_threads(1)

from fuzz_cases import (  # noqa: E402 - beside this script
    SIDE,
    TINY,
    WEIGHTS,
    Verdict,
    case_api,
    case_ckpt,
    case_cycle,
    case_exr,
    case_frame,
    case_response,
    case_sidecar,
)

from hdrnet.inference import CheckpointError, save_weights  # noqa: E402
from hdrnet.io import InputError, read_exr, write_exr, write_ldr  # noqa: E402
from hdrnet.models import HDRNet  # noqa: E402

CLASSES = ("ok", "clean_refusal", "messy_refusal", "valid_refused", "traceback",
           "silently_wrong", "leftover")


# ----------------------------------------------------------------------------- harness
@contextlib.contextmanager
def captured_fd2():
    """Everything written to file descriptors 1 and 2 (Python's and native libraries')."""
    box = {"text": ""}
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 1)
        os.dup2(sink.fileno(), 2)
        try:
            yield box
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            for fd, dup in zip((1, 2), saved):
                os.dup2(dup, fd)
                os.close(dup)
            sink.seek(0)
            box["text"] = sink.read(20000).decode("utf-8", "replace")


def refusal(exc: BaseException, names: tuple[str, ...], noise: str, caught: list) -> str:
    """Classify a refusal: clean if one line, naming one of ``names`` (a name starting with
    ``^`` must start the message), with no noise."""
    text = str(exc)
    if "\n" in text.strip() or noise.strip() or caught:
        return "messy_refusal"
    if names and not any(n and (text.startswith(n[1:]) if n[0] == "^" else n in text)
                         for n in names):
        return "messy_refusal"
    return "clean_refusal"


def run_case(fn: Callable[[], tuple[bool, object, tuple[str, ...], Callable[[object], bool]]]
             ) -> tuple[str, str]:
    """Run one case. ``fn`` returns (valid, call, names, check) where ``call()`` is the
    operation and ``check(result)`` says whether an accepted result is right."""
    valid, call, names, check = fn()
    with warnings.catch_warnings(record=True) as caught, captured_fd2() as err:
        warnings.simplefilter("always")
        try:
            result = call()
            error = None
        except (InputError, CheckpointError, ValueError) as exc:
            error = exc
        except Verdict as v:
            return v.outcome, v.note
        except Exception as exc:  # noqa: BLE001 - the class being counted
            return "traceback", f"{type(exc).__name__}: {str(exc)[:200]}"
    caught = [w for w in caught if not issubclass(w.category, DeprecationWarning)]
    if error is not None:
        if valid:
            return "valid_refused", str(error)[:200]
        return refusal(error, names, err["text"], caught), str(error)[:200]
    try:
        right = check(result)
    except Verdict as v:
        return v.outcome, v.note
    if valid:
        return ("ok", "") if right else ("silently_wrong", "wrong answer to valid input")
    return ("ok", "invalid input read as its original") if right == "same" else (
        "silently_wrong", "invalid input accepted")


def _clip(folder: Path, frames: int = 4) -> list[float]:
    folder.mkdir(parents=True, exist_ok=True)
    g = np.random.default_rng(5)
    evs = [[-2.0, 1.0][i % 2] for i in range(frames)]
    for i in range(frames):
        write_ldr(folder / f"frame_{i:03d}.png", g.random((SIDE, SIDE, 3)).astype(np.float32))
    return evs


def case_cli(rng: random.Random, work: Path, weights: Path):
    from hdrnet.cli.reconstruct import main as reconstruct

    clip, out = work / "clip", work / "out"
    shutil.rmtree(clip, ignore_errors=True)
    shutil.rmtree(out, ignore_errors=True)
    evs = _clip(clip)
    args = [str(clip), "--exposures=-2,1", "--output", str(out), "--model", str(weights),
            "--quiet"]
    valid, argparse_error = True, False
    mutation = rng.choice(["none", "scale", "threads", "device", "exposures", "response",
                           "loop", "dangling", "devnull", "junk_frame", "newline", "nonutf8",
                           "junk_exr", "dir_exr", "stale", "other_exr", "model", "iend"])
    if mutation == "scale":
        args += ["--scale", rng.choice(["0", "-1", "3", "x"])]
        valid, argparse_error = False, True
    elif mutation == "threads":
        args += ["--threads", rng.choice(["0", "-1", "x"])]
        valid, argparse_error = False, True
    elif mutation == "device":
        args += ["--device", rng.choice(["nonsense", "cuda:abc", "mps", "meta"])]
        valid = False
    elif mutation == "exposures":
        args[1] = "--exposures=" + rng.choice(["-2,,1", "-2,1e308", "nan,1", "1", "-2,1,"])
        valid = False
    elif mutation == "response":
        args += ["--response", rng.choice(["gamma:1e-300", "sigmoid:inf,1", "nope", "gamma:0"])]
        valid = False
    elif mutation in ("loop", "dangling", "devnull"):
        target = clip / "frame_002.png"
        target.unlink()
        target.symlink_to({"loop": "frame_002.png", "dangling": "gone.png",
                           "devnull": "/dev/null"}[mutation])
        valid = False
    elif mutation == "junk_frame":
        (clip / "frame_001.png").write_bytes(b"\x89PNG\r\n\x1a\njunk")
        valid = False
    elif mutation == "iend":
        p = clip / "frame_001.png"
        p.write_bytes(p.read_bytes()[:-12])
        valid = False
    elif mutation == "newline":
        (clip / "frame_001.png").rename(clip / "frame_001\n.png")
        (clip / "frame_001\n.png").write_bytes(b"junk")
        valid = False
    elif mutation == "nonutf8":
        (clip / "frame_001.png").rename(clip / os.fsdecode(b"frame_001\xff.png"))
    elif mutation in ("junk_exr", "dir_exr", "stale", "other_exr"):
        out.mkdir()
        if mutation == "junk_exr":
            (out / "frame_001.exr").write_bytes(b"not an exr")
        elif mutation == "dir_exr":
            (out / "frame_001.exr").mkdir()
            valid = False
        elif mutation == "stale":
            (out / ".frame_003.exr.tmp-999999999-0a1b2c3d").write_bytes(b"torn")
        else:
            write_exr(out / "frame_001.exr", np.ones((SIDE, SIDE, 3), np.float32),
                      attributes={"ev": -2.0, "frame_index": 1})
            valid = False
    elif mutation == "model":
        bad = work / "bad.pt"
        torch.save(rng.choice([{"hdrnet": 1, "state_dict": {}}, [1], {"format": "x"}]), bad)
        args[5] = str(bad)
        valid = False

    def call():
        try:
            code = reconstruct(args)
        except SystemExit as exc:
            code = exc.code
        return code

    def check(code):
        temps = [p.name for p in out.iterdir() if ".tmp" in p.name] if out.is_dir() else []
        if temps:
            raise Verdict("leftover", f"{temps[0]}")
        if code != 0:
            raise Verdict("valid_refused" if valid else "clean_refusal", f"exit {code}")
        exrs = sorted(out.glob("*.exr"))
        if not valid:
            raise Verdict("silently_wrong", f"exit 0 with {len(exrs)} EXRs")
        try:
            got = [float(read_exr(p)[1].get("ev", "nan")) for p in exrs]
        except (InputError, OSError) as exc:
            raise Verdict("silently_wrong", f"exit 0 leaving an unreadable output: {exc}"
                          ) from None
        return len(got) == len(evs) and got == evs
    return valid, call, (), check, argparse_error


def run_cli_case(rng: random.Random, work: Path, weights: Path) -> tuple[str, str]:
    """CLI cases judge their stderr themselves: one line, or argparse's usage form."""
    valid, call, _, check, argparse_error = case_cli(rng, work, weights)
    with warnings.catch_warnings(record=True), captured_fd2() as err:
        warnings.simplefilter("always")
        try:
            code = call()
        except Exception as exc:  # noqa: BLE001
            return "traceback", f"{type(exc).__name__}: {str(exc)[:200]}"
    try:
        right = check(code)
    except Verdict as v:
        if v.outcome == "clean_refusal":
            lines = [ln for ln in err["text"].splitlines() if ln.strip()]
            if argparse_error:
                ok = code == 2 and lines and lines[-1].startswith("hdrnet reconstruct: error: ")
            else:
                ok = code == 2 and len(lines) == 1 and lines[0].startswith(
                    "hdrnet reconstruct: error: ")
            return ("clean_refusal" if ok else "messy_refusal"), err["text"][-200:]
        return v.outcome, v.note
    return ("ok", "") if right else ("silently_wrong", "wrong EVs or frame count")


def kill_trial(rng: random.Random, work: Path, weights: Path) -> tuple[str, str]:
    """SIGKILL a reconstruct subprocess at a random moment, resume; compare with a clean run."""
    from hdrnet.cli.reconstruct import main as reconstruct

    clip, out, ref = work / "kclip", work / "kout", work / "kref"
    for p in (clip, out, ref):
        shutil.rmtree(p, ignore_errors=True)
    _clip(clip, frames=12)
    base = [str(clip), "--exposures=-2,1", "--model", str(weights), "--quiet", "--threads", "1"]
    with captured_fd2():
        assert reconstruct(base + ["--output", str(ref)]) == 0
    proc = subprocess.Popen([sys.executable, "-m", "hdrnet.cli", "reconstruct", *base,
                             "--output", str(out)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    # kill mid-run: once the first file (a temp or an EXR) appears, after a random delay
    deadline = time.monotonic() + 120
    while proc.poll() is None and time.monotonic() < deadline and not (
            out.is_dir() and any(out.iterdir())):
        time.sleep(0.005)
    time.sleep(rng.uniform(0.0, 0.3))
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    with captured_fd2():
        code = reconstruct(base + ["--output", str(out)])
    if code != 0:
        return "valid_refused", f"resume exit {code}"
    names = sorted(p.name for p in out.iterdir())
    if names != sorted(p.name for p in ref.iterdir()):
        return "leftover", f"{set(names) ^ {p.name for p in ref.iterdir()}}"
    for p in sorted(ref.glob("*.exr")):
        if not np.array_equal(read_exr(p)[0], read_exr(out / p.name)[0]):
            return "silently_wrong", f"{p.name} differs from an uninterrupted run"
    return "ok", ""


# ----------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cases", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--kills", type=int, default=0, help="SIGKILL-and-resume trials")
    p.add_argument("--json", default=None, help="also write the counts here")
    p.add_argument("--examples", type=int, default=2, help="notes shown per failing class")
    p.add_argument("--max-memory-gb", type=float, default=8.0,
                   help="address-space limit of this process: a case that tries to allocate "
                        "more fails inside the process instead of waking the OOM killer")
    args = p.parse_args(argv)
    import resource

    limit = int(args.max_memory_gb * 2**30)
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    rng = random.Random(args.seed)
    torch.manual_seed(0)
    pristine = HDRNet(num_exposures=2, **TINY).eval()
    root = Path(tempfile.mkdtemp(prefix="hdrnet-fuzz-"))
    weights = save_weights(pristine, root / "tiny.pt")
    families = list(WEIGHTS)
    counts: dict[str, Counter] = {f: Counter() for f in families + ["kill"]}
    notes: dict[str, list[str]] = {c: [] for c in CLASSES}
    start = time.perf_counter()
    try:
        for _ in range(args.cases):
            family = rng.choices(families, weights=[WEIGHTS[f] for f in families])[0]
            work = root / "w"
            shutil.rmtree(work, ignore_errors=True)
            work.mkdir()
            case_rng = random.Random(rng.randrange(2**63))
            tiny = copy.deepcopy(pristine)  # a case that damages its network harms no other
            try:
                if family == "cli":
                    outcome, note = run_cli_case(case_rng, work, weights)
                else:
                    maker = {"cycle": case_cycle, "sidecar": case_sidecar,
                             "response": case_response, "frame": case_frame, "exr": case_exr,
                             "ckpt": lambda r, w, net=tiny: case_ckpt(r, w, net),
                             "api": lambda r, w, net=tiny: case_api(r, w, net)}[family]
                    outcome, note = run_case(lambda: maker(case_rng, work))  # noqa: B023
            except Exception:  # noqa: BLE001 - a harness failure is reported, not hidden
                outcome, note = "traceback", "harness: " + traceback.format_exc(limit=2)[-300:]
            counts[family][outcome] += 1
            if outcome not in ("ok", "clean_refusal") and len(notes[outcome]) < args.examples * 8:
                notes[outcome].append(f"{family}: {note}".replace("\n", " ")[:240])
        for _ in range(args.kills):
            outcome, note = kill_trial(rng, root, weights)
            counts["kill"][outcome] += 1
            if outcome != "ok":
                notes[outcome].append(f"kill: {note}"[:240])
    finally:
        shutil.rmtree(root, ignore_errors=True)
    elapsed = time.perf_counter() - start
    total = Counter()
    for c in counts.values():
        total.update(c)
    print(f"{args.cases} cases + {args.kills} kill trials in {elapsed:.0f} s "
          f"({args.cases / max(elapsed, 1e-9):.1f} cases/s, 1 thread), seed {args.seed}")
    print("family    " + " ".join(f"{c:>14}" for c in CLASSES))
    for family, c in counts.items():
        if sum(c.values()):
            print(f"{family:<9} " + " ".join(f"{c[k]:>14}" for k in CLASSES))
    print(f"{'total':<9} " + " ".join(f"{total[k]:>14}" for k in CLASSES))
    for outcome in CLASSES[2:]:
        for note in notes[outcome][: args.examples * 4]:
            print(f"  [{outcome}] {note}")
    if args.json:
        Path(args.json).write_text(json.dumps({
            "cases": args.cases, "kills": args.kills, "seed": args.seed, "seconds": elapsed,
            "total": dict(total), "by_family": {f: dict(c) for f, c in counts.items()}},
            indent=1))
    failures = sum(total[k] for k in CLASSES[2:])
    return 0 if failures == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
