"""Exposures of LDR frames: cycle specs (``--exposures=-2,1``) and sidecar files.

An exposure is an EV in stops relative to EV 0 (shared/DESIGN.md). A sequence's exposures
come from a *cycle*, repeated over the frames, or from a *sidecar* file that lists every
frame's EV or exposure time.

Cycle spec
----------
Numbers separated by commas (spaces allowed), e.g. ``-2,1`` (two exposures), ``-1.5,1.5``,
``-2,0,2`` (three); a leading ``=`` is ignored. Frame i gets ``cycle[(i + offset) % k]`` for
a cycle of k values, so ``offset`` says where in the cycle the first frame is. A cycle needs
at least two distinct finite values; an empty field (``-2,,1``, ``-2,1,``) is refused, and so
is an EV beyond :data:`MAX_ABS_EV` stops.

Sidecar file format
-------------------
A UTF-8 text file named ``exposures.txt`` or ``exposures.csv`` in the frames folder (for a
video ``clip.mp4``: ``clip.exposures.txt`` or ``clip.exposures.csv`` beside it, else
``exposures.txt`` or ``exposures.csv`` in the video's folder), or any file given explicitly.

- Blank lines are ignored; ``#`` starts a comment when it begins a line or follows a space
  or tab (``frame,ev  # stops``), so a frame name such as ``shot#1.png`` stays a name.
- The comment ``# reference_time: <seconds>`` sets the reference exposure time t_ref used to
  convert exposure times to EV; without it t_ref is the geometric mean of the distinct
  exposure times, which centres the exposures on EV 0 (1/400 s and 1/50 s give -1.5, +1.5).
- The first non-comment line may be a header: ``frame,ev`` or ``frame,exposure_time`` (for
  the one-column form: ``ev`` or ``exposure_time``). Without a header the values are EVs.
- Every other line is either ``<frame>,<value>``, where ``<frame>`` is the frame's file name
  (``0001.png``) or its stem (``0001``), in any order, or just ``<value>``, one line per
  frame in the frames' natural sort order. One file uses one of the two forms. A video's
  frames are named ``<videostem>_000000``, ``<videostem>_000001``, ... (counted from 0).
- Fields are separated by a comma; spaces around a field are ignored.
- A value is an EV in stops (``-2``, ``+1.5``, ``-1/3``) or, under the ``exposure_time``
  header, an exposure time in seconds (``0.01`` or ``1/100``), converted to
  EV = log2(t / t_ref). Values must be finite; exposure times must be positive; an EV
  (given or converted) beyond :data:`MAX_ABS_EV` stops is refused.
- Every frame has exactly one entry, no entry names a frame that is not there, and at least
  two distinct exposures appear.

Example (EVs)::

    # exposures of frames/ in stops
    frame,ev
    0001.png,-2
    0002.png,1
    0003.png,-2

Example (exposure times, one per frame in order)::

    # reference_time: 0.01
    exposure_time
    1/400
    1/50
    1/400
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence
from pathlib import Path

from hdrnet.io.errors import InputError, atomic_path
from hdrnet.photometry import ev_from_exposure_time

__all__ = [
    "MAX_ABS_EV",
    "SIDECAR_NAMES",
    "check_ev",
    "exposures_for_frames",
    "find_sidecar",
    "parse_exposure_cycle",
    "read_sidecar",
    "write_sidecar",
]

#: Sidecar file names looked for in a frames folder.
SIDECAR_NAMES = ("exposures.txt", "exposures.csv")

_HEADERS = {
    ("frame", "ev"): "ev",
    ("frame", "exposure_time"): "time",
    ("ev",): "ev",
    ("exposure_time",): "time",
}
_REFERENCE = re.compile(r"#\s*reference_time\s*[:=]\s*(.*?)\s*$", re.IGNORECASE)
_SHOWN = 5  # names listed in an error message before "..."
#: largest |EV| accepted anywhere: 64 stops is far beyond any camera (1/32000 s to 60 s is
#: 21 stops) and keeps 2^EV and 2^-EV normal float32 numbers, so HDR = f^-1(y) / 2^EV never
#: becomes inf or 0 (an EV of 1e308 turned every pixel into NaN)
MAX_ABS_EV = 64.0
# "#" that starts a comment: at the start of a line or after a space or tab
_COMMENT = re.compile(r"(?:^|[ \t])#")


def check_ev(value: float, source: str | os.PathLike[str], what: str) -> float:
    """``value`` as a float if it is a finite EV within :data:`MAX_ABS_EV`.

    Args:
        value: the EV.
        source: the option or file that carried it (starts the error message).
        what: how to name the value in the message, e.g. ``"exposure of frame 3"``.

    Raises:
        InputError: not finite, or beyond ±MAX_ABS_EV.
    """
    ev = float(value)
    if not math.isfinite(ev):
        raise InputError(source, f"{what} is {ev}, not a finite EV")
    if abs(ev) > MAX_ABS_EV:
        raise InputError(source, f"{what} is {ev:+g} EV, beyond ±{MAX_ABS_EV:g} stops")
    return ev


def _strip_comment(line: str) -> str:
    """A sidecar line without its trailing comment (``#`` at the start or after a blank)."""
    match = _COMMENT.search(line)
    return line if match is None else line[: match.start()]


def _number(token: str) -> float | None:
    """A float from ``"1.5"``, ``"+2"``, ``"1/400"``; None if it is not a number."""
    token = token.strip()
    if not token or "_" in token:
        return None
    try:
        if "/" in token:
            num, den = token.split("/", 1)
            d = float(den)
            return float(num) / d if d != 0 else None
        return float(token)
    except ValueError:
        return None


def _listing(items: Sequence[str]) -> str:
    shown = ", ".join(items[:_SHOWN])
    return shown + (f", ... ({len(items)} in all)" if len(items) > _SHOWN else "")


def parse_exposure_cycle(
    spec: str, *, source: str | os.PathLike[str] = "--exposures"
) -> list[float]:
    """Parse an exposure cycle spec such as ``"-2,1"`` or ``"-2,0,2"``.

    Args:
        spec: EVs separated by commas (and/or spaces); a leading ``=`` is ignored.
        source: what carried the spec (an option or the sequence's path), which starts the
            error message.

    Returns:
        The cycle's EVs in order, e.g. ``[-2.0, 1.0]``.

    Raises:
        InputError: empty spec or empty field, a value that is not a finite number or is
            beyond ±MAX_ABS_EV, or fewer than two distinct exposures.

    Example:
        >>> parse_exposure_cycle("-2,0,2")
        [-2.0, 0.0, 2.0]
    """
    text = str(spec).strip()
    if text.startswith("="):
        text = text[1:].strip()
    if not text:
        raise InputError(source, f"exposure cycle {spec!r} is empty; give EVs such as '-2,1'")
    fields = text.split(",")
    if any(not f.strip() for f in fields):
        raise InputError(source, f"exposure cycle {spec!r} has an empty value; give EVs "
                                 "separated by single commas such as '-2,1'")
    tokens = [t for f in fields for t in f.split()]
    cycle = []
    for token in tokens:
        value = _number(token)
        if value is None:
            raise InputError(source, f"exposure cycle {spec!r}: {token!r} is not a number")
        if not math.isfinite(value):
            raise InputError(source, f"exposure cycle {spec!r}: {token!r} is not finite")
        cycle.append(check_ev(value, source, f"exposure cycle {spec!r}: {token!r}"))
    if len(set(cycle)) < 2:
        raise InputError(source, f"exposure cycle {spec!r} holds one exposure; "
                                 "give at least two distinct EVs such as '-2,1'")
    return cycle


def exposures_for_frames(cycle: Sequence[float], n_frames: int, offset: int = 0) -> list[float]:
    """Repeat an exposure cycle over ``n_frames`` frames.

    Args:
        cycle: the cycle's EVs, k >= 1 values.
        n_frames: number of frames (>= 0).
        offset: index into the cycle of the first frame's exposure (any integer, taken
            modulo k).

    Returns:
        ``[cycle[(i + offset) % k] for i in range(n_frames)]``.

    Example:
        >>> exposures_for_frames([-2.0, 1.0], 5, offset=1)
        [1.0, -2.0, 1.0, -2.0, 1.0]
    """
    values = [float(v) for v in cycle]
    if not values:
        raise ValueError("an exposure cycle needs at least one value")
    if n_frames < 0:
        raise ValueError(f"n_frames must be >= 0, got {n_frames}")
    k = len(values)
    return [values[(i + int(offset)) % k] for i in range(int(n_frames))]


def find_sidecar(path: str | os.PathLike[str]) -> Path | None:
    """The sidecar of a frames folder or video file, or None if there is none.

    A folder's sidecar is ``exposures.txt`` or ``exposures.csv`` inside it; a video
    ``clip.mp4``'s is ``clip.exposures.txt`` or ``clip.exposures.csv`` beside it, else
    ``exposures.txt`` or ``exposures.csv`` in its folder.

    Raises:
        InputError: both a ``.txt`` and a ``.csv`` sidecar exist at the same place.
    """
    path = Path(path)
    if path.is_dir():
        groups = [[path / n for n in SIDECAR_NAMES]]
    else:
        groups = [
            [path.with_name(f"{path.stem}.exposures{ext}") for ext in (".txt", ".csv")],
            [path.parent / n for n in SIDECAR_NAMES],
        ]
    for group in groups:
        found = [p for p in group if p.is_file()]
        if len(found) > 1:
            raise InputError(found[1], f"both {found[0].name} and {found[1].name} exist; "
                                       "keep one exposure sidecar")
        if found:
            return found[0]
    return None


def _frame_index(frame_names: Sequence[str]) -> tuple[dict[str, int], dict[str, int]]:
    """Maps from a frame's name and stem (exact, and case-folded) to its index.

    A key shared by two frames maps to -1 (ambiguous).
    """
    exact: dict[str, int] = {}
    folded: dict[str, int] = {}

    def add(table: dict[str, int], key: str, i: int) -> None:
        table[key] = i if table.get(key, i) == i else -1

    for i, name in enumerate(frame_names):
        stem = os.path.splitext(name)[0]
        for key in {name, stem} - {""}:
            add(exact, key, i)
            add(folded, key.casefold(), i)
    return exact, folded


def read_sidecar(path: str | os.PathLike[str], frame_names: Sequence[str]) -> list[float]:
    """Read a sidecar file (format in the module docstring) into one EV per frame.

    Args:
        path: the sidecar file.
        frame_names: the frames' file names (or stems), in the sequence's order.

    Returns:
        ``len(frame_names)`` EVs, in the order of ``frame_names``.

    Raises:
        InputError: naming ``path`` (and the line where relevant) for a missing or
            unreadable file, a malformed line, a non-numeric or non-finite value, a
            non-positive exposure time, an unknown or repeated frame, missing frames, a
            value count that differs from the frame count, or fewer than two distinct
            exposures.
    """
    path = Path(path)
    names = [str(n) for n in frame_names]
    if not names:
        raise ValueError("read_sidecar needs at least one frame name")
    if not path.exists():
        raise InputError(path, "no such exposure sidecar file")
    if path.is_dir():
        raise InputError(path, "is a folder, not an exposure sidecar file")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(path, "is not a UTF-8 text file") from None
    except OSError as exc:
        raise InputError(path, f"cannot read ({exc.strerror or exc})") from None

    unit: str | None = None  # "ev" or "time", from the header
    reference: float | None = None
    entries: list[tuple[int, str | None, float]] = []  # (line number, frame or None, value)
    first_data = True
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line:
            continue
        if not line.startswith("#"):
            line = _strip_comment(line).strip()  # "frame,ev  # stops" is a header
            if not line:
                continue
        if line.startswith("#"):
            match = _REFERENCE.match(line)
            if match:
                value = _number(match.group(1))
                if value is None or not math.isfinite(value) or value <= 0:
                    raise InputError(path, f"line {lineno}: reference_time {match.group(1)!r} "
                                           "is not a positive number of seconds")
                reference = value
            continue
        fields = [f.strip() for f in line.split(",")]
        if first_data:
            first_data = False
            header = _HEADERS.get(tuple(f.lower() for f in fields))
            if header is not None:
                unit = header
                continue
        if len(fields) > 2:
            raise InputError(path, f"line {lineno}: expected '<frame>,<value>' or '<value>', "
                                   f"found {len(fields)} fields")
        name, token = (None, fields[0]) if len(fields) == 1 else (fields[0], fields[1])
        if name == "":
            raise InputError(path, f"line {lineno}: the frame name is empty")
        value = _number(token)
        if value is None:
            hint = ""
            if not entries and any(_number(f) is None for f in fields):
                hint = " (a header line must be 'frame,ev' or 'frame,exposure_time')"
            raise InputError(path, f"line {lineno}: {token!r} is not a number{hint}")
        if not math.isfinite(value):
            raise InputError(path, f"line {lineno}: {token!r} is not a finite value")
        if unit == "time" and value <= 0:
            raise InputError(path, f"line {lineno}: exposure time {token!r} is not positive")
        entries.append((lineno, name, value))

    if not entries:
        raise InputError(path, "lists no exposures")
    if reference is not None and unit != "time":
        raise InputError(path, "reference_time applies only to exposure times "
                               "(header 'frame,exposure_time')")
    named = [e for e in entries if e[1] is not None]
    if named and len(named) != len(entries):
        first_named = entries[0][1] is not None
        odd = next(e for e in entries if (e[1] is not None) != first_named)
        raise InputError(path, f"line {odd[0]}: mixes '<frame>,<value>' and '<value>' lines; "
                               "use one form for every frame")
    n = len(names)
    values: list[float | None]
    if not named:
        if len(entries) < n:
            raise InputError(path, f"lists {len(entries)} exposures for {n} frames; "
                                   f"missing entries for {_listing(names[len(entries):])}")
        if len(entries) > n:
            raise InputError(path, f"lists {len(entries)} exposures for {n} frames "
                                   f"(line {entries[n][0]} onwards has no frame)")
        values = [e[2] for e in entries]
    else:
        exact, folded = _frame_index(names)
        values = [None] * n
        where: dict[int, int] = {}
        unknown: list[str] = []
        for lineno, name, value in named:
            assert name is not None
            i = exact.get(name, -1)
            if i < 0:
                i = folded.get(name.casefold(), -1)
            if i < 0:
                unknown.append(f"{name!r} (line {lineno})")
                continue
            if i in where:
                raise InputError(path, f"line {lineno}: frame {names[i]} is listed twice "
                                       f"(also on line {where[i]})")
            values[i] = value
            where[i] = lineno
        if unknown:
            raise InputError(path, f"lists frames that are not in the sequence: "
                                   f"{_listing(unknown)}")
        missing = [names[i] for i in range(n) if values[i] is None]
        if missing:
            raise InputError(path, f"has no entry for {len(missing)} of {n} frames: "
                                   f"{_listing(missing)}")

    numbers = [float(v) for v in values if v is not None]
    if unit == "time":
        try:
            evs = [float(v) for v in ev_from_exposure_time(numbers, reference).tolist()]
        except ValueError as exc:
            raise InputError(path, f"cannot convert exposure times to EV ({exc})") from None
    else:
        evs = numbers
    for i, ev in enumerate(evs):
        check_ev(ev, path, f"the exposure of frame {names[i]}")
    if len(set(evs)) < 2:
        what = f"{numbers[0]:g} s" if unit == "time" else f"{evs[0]:+g} EV"
        raise InputError(path, f"lists only one exposure ({what}); hdrnet needs at least two "
                               "distinct exposures")
    return evs


def write_sidecar(
    path: str | os.PathLike[str], names: Sequence[str], evs: Sequence[float]
) -> Path:
    """Write a ``frame,ev`` sidecar atomically (temp file in the same folder, then rename).

    Args:
        path: destination, e.g. ``frames/exposures.csv``; its folder is created if needed.
        names: one frame name (file name or stem) per frame.
        evs: one EV per frame, finite.

    Returns:
        The written path.

    Raises:
        InputError: lengths differ, a name cannot be written (empty, has a comma or line
            break, starts with ``#``, has a ``#`` after a space, or has surrounding spaces),
            an EV is not finite, or the file cannot be written.
    """
    path = Path(path)
    names = [str(n) for n in names]
    values = [float(v) for v in evs]
    if len(names) != len(values):
        raise InputError(path, f"{len(names)} frame names but {len(values)} exposures")
    if not names:
        raise InputError(path, "no frames to write")
    for name in names:
        if (not name or name != name.strip() or name.startswith("#")
                or _COMMENT.search(name) or any(c in name for c in ",\r\n")):
            raise InputError(path, f"frame name {name!r} cannot be written to a sidecar")
    for name, value in zip(names, values):
        if not math.isfinite(value):
            raise InputError(path, f"exposure of frame {name} is {value}, not a finite EV")
    lines = ["# hdrnet exposures: EV in stops per frame", "frame,ev"]
    lines += [f"{name},{value!r}" for name, value in zip(names, values)]
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
