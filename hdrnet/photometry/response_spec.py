"""Responses from short specs (``srgb``, ``gamma:2.4``, ``sigmoid:0.9,0.6``) or table files."""

from __future__ import annotations

from pathlib import Path

import torch

from hdrnet.photometry.responses import (
    GammaResponse,
    LinearResponse,
    Response,
    SigmoidResponse,
    SRGBResponse,
    TabulatedResponse,
)


def load_response_table(path: str | Path) -> TabulatedResponse:
    """Load a tabulated response from a text/CSV file.

    Format: one ``x y`` pair per line (comma, tab or space separated), linear exposure x and
    code value y, both in [0, 1]; lines starting with ``#`` are comments. A single column is
    read as y at evenly spaced x from 0 to 1 (e.g. a 256- or 1024-entry curve).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"{path}: response table is not a UTF-8 text file") from None
    except OSError as exc:
        raise ValueError(f"{path}: cannot read response table ({exc.strerror or exc})") from None
    rows = []
    for lineno, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.replace(",", " ").replace("\t", " ").split()
        try:
            rows.append([float(p) for p in parts])
        except ValueError:
            raise ValueError(f"{path}:{lineno}: not a number in {line[:80]!r}") from None
    if not rows:
        raise ValueError(f"{path}: response table is empty")
    widths = {len(r) for r in rows}
    if widths == {1}:
        ys = [r[0] for r in rows]
        xs = torch.linspace(0.0, 1.0, len(ys), dtype=torch.float64)
    elif widths == {2}:
        xs = [r[0] for r in rows]
        ys = [r[1] for r in rows]
    else:
        raise ValueError(f"{path}: response table must have one or two columns on every line")
    try:
        return TabulatedResponse(xs, ys)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def get_response(spec: str | Response) -> Response:
    """A response from a short spec.

    ``linear``, ``srgb``, ``gamma`` / ``gamma:2.4``, ``sigmoid`` / ``sigmoid:0.9,0.6`` (n, σ),
    or a path to a table file (see :func:`load_response_table`).
    """
    if isinstance(spec, Response):
        return spec
    name, _, arg = str(spec).partition(":")
    key = name.strip().lower()
    try:
        if key == "linear" and not arg:
            return LinearResponse()
        if key == "srgb" and not arg:
            return SRGBResponse()
        if key == "gamma":
            return GammaResponse(float(arg)) if arg else GammaResponse()
        if key == "sigmoid":
            if not arg:
                return SigmoidResponse()
            n, sigma = (float(v) for v in arg.split(","))
            return SigmoidResponse(n, sigma)
    except ValueError as exc:
        raise ValueError(f"bad response spec {spec!r}: {exc}") from None
    path = Path(str(spec))
    if str(spec) and (path.suffix or path.exists()):  # "" would be Path("."), a folder
        return load_response_table(path)
    raise ValueError(
        f"unknown response {spec!r}: use linear, srgb, gamma[:γ], sigmoid[:n,σ] or a table file"
    )
