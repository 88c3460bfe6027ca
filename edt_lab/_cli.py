"""What the project's commands share: one-line user errors, exit statuses, ``KEY=VALUE`` options.

Every command (``edt-eval``, ``edt-train`` / ``train.py``, ``edt-sweep`` / ``sweep.py``) reports a user error as
one line ``PROG: error: MESSAGE`` on stderr with exit status :data:`EXIT_USAGE` (no traceback), and Ctrl-C
with :data:`EXIT_INTERRUPTED`: :func:`run_command` is that frame.  Their parsers are :class:`ArgumentParser`
(an argparse error is a :class:`UserError` too), and their ``KEY=VALUE`` options are read by
:func:`parse_key_values` (values are YAML, never evaluated: :func:`yaml_value`).  Their numeric arguments use
the argparse types :func:`positive_int`, :func:`nonnegative_int`, :func:`finite_float` and :func:`positive_float`
(the benchmarks' too, through ``benchmarks/_cli.py``).
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

__all__ = [
    "EXIT_INTERRUPTED",
    "EXIT_USAGE",
    "ArgumentParser",
    "UserError",
    "finite_float",
    "nonnegative_int",
    "parse_key_values",
    "positive_float",
    "positive_int",
    "print_error",
    "run_command",
    "yaml_value",
]

EXIT_USAGE = 2  # a user error (bad argument, unusable path), as argparse exits
EXIT_INTERRUPTED = 130  # the shell's code for SIGINT: a script can tell an interrupted run from a finished one
#: A string YAML 1.1 leaves unparsed although it is a number (``1e-4``: no dot before the exponent).
_NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?")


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


class UserError(Exception):
    """A user error, reported as one line ``PROG: error: MESSAGE`` with exit status 2."""


class ArgumentParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors raise :class:`UserError` (one line, no usage dump)."""

    def error(self, message: str) -> NoReturn:
        raise UserError(message)


def print_error(prog: str, message: str) -> None:
    """``PROG: error: MESSAGE`` on stderr."""
    print(f"{prog}: error: {message}", file=sys.stderr)


def run_command(
    prog: str,
    work: Callable[[], int],
    *,
    interrupted: str = "interrupted",
    catch_unexpected: bool = False,
) -> int:
    """``work()``'s exit status; a :class:`UserError` is one line and :data:`EXIT_USAGE`, Ctrl-C prints
    ``PROG: INTERRUPTED`` and returns :data:`EXIT_INTERRUPTED`.

    ``catch_unexpected``: any other exception is one line too (``PROG: error: Type: message (--debug shows the
    traceback)``) with status 1.
    """
    try:
        return work()
    except UserError as e:
        print_error(prog, str(e))
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{prog}: {interrupted}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as e:
        if not catch_unexpected:
            raise
        message = " ".join(str(e).split())
        print_error(prog, f"{type(e).__name__}: {message} (--debug shows the traceback)")
        return 1


def yaml_value(text: str) -> Any:
    """``text`` as a plain YAML value (``yaml.safe_load``: tags never run code); a string that is a number
    (YAML 1.1 reads ``1e-4`` as a string) as that float.  ``yaml.YAMLError`` if it is not YAML."""
    import yaml

    value = yaml.safe_load(text)
    if isinstance(value, str) and _NUMBER.fullmatch(value.strip()):
        value = float(value)
    return value


def parse_key_values(items: Sequence[str], flag: str) -> dict[str, Any]:
    """``KEY=VALUE`` strings of ``flag`` as ``{key: yaml_value(VALUE)}``; :class:`UserError` naming ``flag``."""
    import yaml

    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise UserError(f"{flag} takes KEY=VALUE, got {item!r}")
        try:
            out[key.strip()] = yaml_value(value)
        except yaml.YAMLError as e:
            raise UserError(f"{flag} {key.strip()}: not a YAML value: {str(e).splitlines()[0]}") from None
    return out
