"""The benchmarks' shared command line: one-line errors (exit status 2) for bad arguments, checked before any work.

Each benchmark builds its parser with :class:`Parser`, declares its numbers with the argparse types below
(``type=positive_int``, ...) and checks each file it will write with :func:`check_output` before it starts,
so that a bad value or an unusable path never costs a run and never ends in a traceback.  Import it as

    try:  # python -m benchmarks.NAME
        from benchmarks import _cli
    except ImportError:  # python benchmarks/NAME.py (the script's folder is on sys.path)
        import _cli
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import NoReturn

from edt_lab.agents.ship import check_destination

__all__ = [
    "Parser",
    "check_output",
    "fail",
    "finite_float",
    "nonnegative_int",
    "positive_float",
    "positive_int",
]


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line on stderr, ``PROG: error: MESSAGE``, and exit status 2.

    (argparse's own ``error`` prints the usage first: several lines for a long command line.)
    """

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())}\n")


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None


def _float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    return value


def nonnegative_int(text: str) -> int:
    """argparse type: an integer >= 0 (an episode seed, a count that may be zero)."""
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {value}")
    return value


def finite_float(text: str) -> float:
    """argparse type: a finite number."""
    return _float(text)


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    value = _float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {value:g}")
    return value


def check_output(
    parser: argparse.ArgumentParser, path: str | Path, overwrite: bool, flag: str = "--out", suffix: str | None = None
) -> Path:
    """``path`` if a result file may be written there, else ``parser.error`` (one line, exit 2) naming ``flag``.

    Refused: a wrong ``suffix`` (e.g. ``".json"``), a directory, an existing file unless ``overwrite``, a
    missing or unwritable folder, a system folder (``/dev``, ``/proc``, ``/sys``); see
    :func:`edt_lab.agents.ship.check_destination`.
    """
    path = Path(path)
    if suffix is not None and path.suffix != suffix:
        parser.error(f"{flag} must end in {suffix}, got {str(path)!r}")
    try:
        return check_destination(path, overwrite, what=flag)
    except ValueError as e:
        parser.error(str(e))


def fail(prog: str, message: str) -> NoReturn:
    """Print ``PROG: error: MESSAGE`` as one line on stderr and exit with status 2."""
    print(f"{prog}: error: {' '.join(str(message).split())}", file=sys.stderr)
    raise SystemExit(2)
