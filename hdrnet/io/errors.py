"""The error raised for bad input files, and the failure-safe (atomic) way every writer in
:mod:`hdrnet.io` puts a file in place.

Every problem with a user's file is reported as an :class:`InputError` whose message starts
with the offending path, then ``": "``, then the problem in plain words, e.g.::

    frames/0003.png: frame is 640x480 but the sequence is 1280x720

Library exceptions (OpenEXR, imageio, tifffile, ffmpeg) are caught at the boundary and
re-raised as :class:`InputError` ``from None``, so no raw traceback reaches the user.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Iterator
from pathlib import Path

__all__ = ["InputError", "atomic_path"]


class InputError(ValueError):
    """Bad user input: a missing, unreadable, corrupt or inconsistent file or value.

    The message is always ``"<path>: <problem>"``.

    Args:
        path: the offending file or folder (or, for a value given on the command line, the
            option that carried it, e.g. ``"--exposures"``).
        problem: what is wrong, in plain words, without the path.

    Attributes:
        path: ``path`` as a string.
        problem: ``problem``.

    Example:
        >>> str(InputError("frames/0003.png", "frame is 640x480 but the sequence is 1280x720"))
        'frames/0003.png: frame is 640x480 but the sequence is 1280x720'
    """

    def __init__(self, path: str | os.PathLike[str], problem: str) -> None:
        self.path = os.fspath(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")

    def __reduce__(self) -> tuple[type[InputError], tuple[str, str]]:
        # keeps the two-argument constructor picklable (multiprocessing workers)
        return type(self), (self.path, self.problem)


def _temp_name(path: Path) -> Path:
    """A hidden temp file beside ``path``: ``.<name>.tmp-<pid>-<random>``."""
    return path.with_name(f".{path.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Write a file atomically: yield a temp path in the destination's folder, then rename.

    The caller writes the complete file to the yielded path; when the ``with`` block ends
    without an exception the temp file replaces ``path`` with :func:`os.replace` (atomic on
    POSIX and Windows within one file system). On any failure, ``KeyboardInterrupt``
    included, the temp file is removed and the destination is left as it was: never a
    partial file. The parent folder is created if needed.

    The temp file's name does not end with the destination's extension, so writers that
    pick a format from the file name must be told the format explicitly.

    Args:
        path: the destination file.

    Yields:
        The temp file path to write to.

    Raises:
        InputError: the destination is a folder, its folder cannot be created, or writing
            or moving the file fails with an ``OSError`` (no space, no permission, ...).
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(path, "is a folder, not a file")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(path, f"cannot create its folder ({exc.strerror or exc})") from None
    tmp = _temp_name(path)
    try:
        try:
            yield tmp
            os.replace(tmp, path)
        except OSError as exc:
            raise InputError(path, f"cannot write the file ({exc.strerror or exc})") from None
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink()
