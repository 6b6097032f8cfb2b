"""The parser every ``hdrnet`` command builds its options with: :class:`jsonargparse.ArgumentParser`
(what LightningCLI uses) with argparse's help and error lines, and negative numbers as values.

Option values that start with ``-``: a number or a comma-separated list of numbers
(``--exposures -2,1``, ``--exposure-offset -1``) is taken as the option's value; anything else
that starts with ``-`` must be joined to its option with ``=`` (``--response=-x``), as in
argparse. ``--exposures=-2,1`` always works.
"""

from __future__ import annotations

import argparse
import re
import sys
from typing import NoReturn

from jsonargparse import ArgumentParser, DefaultHelpFormatter

__all__ = ["NEGATIVE_VALUES", "VALUES_RULE", "CommandParser", "integer", "positive_int",
           "power_of_two", "real"]

#: what counts as a value, not an option, though it starts with ``-``: numbers and comma-separated
#: lists of them (argparse itself takes only a single number such as ``-2`` or ``-.5``)
NEGATIVE_VALUES = re.compile(r"^-\.?\d[\d.,eE+\-]*$")
#: the help's last line in the commands that take such values
VALUES_RULE = ("A value that starts with '-' is read as one where it is a number or a list of "
               "numbers (--exposures -2,1); otherwise join it with '=' (--exposures=-2,1 always "
               "works).")
_REQUIRED = "the following arguments are required: "


class _Help(DefaultHelpFormatter):
    """Help lines exactly as written (argparse's), without jsonargparse's type/default notes."""

    def _get_help_string(self, action: argparse.Action) -> str:
        return action.help or ""


class _RawHelp(argparse.RawDescriptionHelpFormatter, _Help):
    """... and the description kept as laid out (a docstring with a usage block)."""


class CommandParser(ArgumentParser):
    """A jsonargparse parser with argparse's help text and ``<prog>: error: <message>`` lines.

    Args:
        prog: the command as the user types it, e.g. ``"hdrnet reconstruct"``.
        description: the help's description.
        epilog: the help's last paragraph (e.g. :data:`VALUES_RULE`).
        raw_description: keep the description's line breaks.
        one_line_errors: a usage error is one line, ``<prog>: error: <message> (see --help)``,
            without the usage text (``hdrnet synth``); otherwise the usage, then that line
            without the hint.

    Errors exit with status 2 (``SystemExit``), as argparse's do.
    """

    def __init__(self, prog: str, description: str | None = None, *, epilog: str | None = None,
                 raw_description: bool = False, one_line_errors: bool = False) -> None:
        super().__init__(prog=prog, description=description, epilog=epilog,
                         formatter_class=_RawHelp if raw_description else _Help)
        self.one_line_errors = one_line_errors
        # the pattern argparse tells a negative number from an option by (it has no public
        # setting); its own accepts only a single number, so "-2,1" would read as an option
        self._negative_number_matcher = NEGATIVE_VALUES

    def error(self, message: str, ex: Exception | None = None) -> NoReturn:
        if not self.exit_on_error:
            super().error(message, ex)
        message = self._option_names(message)
        if self.one_line_errors:
            self.exit(2, f"{self.prog}: error: {message} (see --help)\n")
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}\n")

    def _option_names(self, message: str) -> str:
        """jsonargparse names a missing option by its key (``output``): name it as typed
        (``--output/-o``), as argparse does."""
        if not message.startswith(_REQUIRED):
            return message
        spelled = {a.dest: "/".join(a.option_strings) or a.dest for a in self._actions}
        keys = message[len(_REQUIRED):].split(", ")
        return _REQUIRED + ", ".join(spelled.get(k, k) for k in keys)


def integer(text: str) -> int:
    """A whole number, with argparse's message for anything else."""
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid int value: {text!r}") from None


def real(text: str) -> float:
    """A number, with argparse's message for anything else."""
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid float value: {text!r}") from None


def positive_int(text: str) -> int:
    """A whole number >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be 1 or more, got {value}")
    return value


def power_of_two(text: str) -> int:
    """1, 2, 4, 8, ..."""
    value = positive_int(text)
    if value & (value - 1):
        raise argparse.ArgumentTypeError(f"must be a power of two (1, 2, 4, 8, ...), got {value}")
    return value
