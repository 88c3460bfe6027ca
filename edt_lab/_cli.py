"""What the project's commands share: one-line user errors, exit statuses, ``KEY=VALUE`` options.

Every command (``edt-eval``, ``edt-train`` / ``train.py``, ``edt-sweep`` / ``sweep.py``) reports a user error as
one line ``PROG: error: MESSAGE`` on stderr with exit status :data:`EXIT_USAGE` (no traceback), and Ctrl-C
with :data:`EXIT_INTERRUPTED`: :func:`run_command` is that frame.  Their parsers are :class:`ArgumentParser`
(an argparse error is a :class:`UserError` too), and their ``KEY=VALUE`` options are read by
:func:`parse_key_values` (values are YAML, never evaluated: :func:`yaml_value`).  Their numeric arguments use
the argparse types :func:`positive_int`, :func:`nonnegative_int`, :func:`finite_float` and :func:`positive_float`
(the benchmarks' too, through ``benchmarks/_cli.py``).  Every JSON file a user gives (a model config, a bundle, a
result file) is parsed by :func:`json_loads`: an integer too long for a number names its key and the file.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

__all__ = [
    "EXIT_INTERRUPTED",
    "EXIT_USAGE",
    "MAX_INT",
    "MAX_JSON_INT_DIGITS",
    "ArgumentParser",
    "UserError",
    "finite_float",
    "json_loads",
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
#: Largest integer of a command-line argument or a ``KEY=VALUE`` option: 2**63 - 1 (numpy's int64; every count,
#: seed and size of the project is far below it).
MAX_INT = 2**63 - 1
#: Longest integer of a JSON file (decimal digits): no count, seed or size has more; a longer one is refused by
#: :func:`json_loads` naming its key (Python refuses to read one of more than 4300 digits at all).
MAX_JSON_INT_DIGITS = 100
#: Longest text of an argument echoed in a message (characters).
_MAX_ECHO = 60


def echo(text: str) -> str:
    """``repr(text)``, cut to :data:`_MAX_ECHO` characters (a message is one short line)."""
    return repr(text) if len(text) <= _MAX_ECHO else f"{text[:_MAX_ECHO]!r}... ({len(text):,} characters)"


def _int(text: str) -> int:
    digits = text.strip().lstrip("+-")
    if len(digits) > 19 and digits.isdigit():  # beyond 2**63 (and int() refuses more than 4300 digits)
        raise argparse.ArgumentTypeError(f"must be an integer of at most {MAX_INT:,}, got {len(digits):,} digits")
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {echo(text)}") from None
    if abs(value) > MAX_INT:
        raise argparse.ArgumentTypeError(f"must be an integer of at most {MAX_INT:,} in magnitude, got {value}")
    return value


def _float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {echo(text)}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {echo(text)}")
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
    """``KEY=VALUE`` strings of ``flag`` as ``{key: yaml_value(VALUE)}``; :class:`UserError` naming ``flag`` (and the
    key) for a missing ``=``, a value that is not YAML, or an integer beyond +-:data:`MAX_INT` anywhere in it."""
    import yaml

    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise UserError(f"{flag} takes KEY=VALUE, got {echo(item)}")
        name = key.strip()
        try:
            parsed = yaml_value(value)
        except yaml.YAMLError as e:
            raise UserError(f"{flag} {echo(name)}: not a YAML value: {str(e).splitlines()[0][:200]}") from None
        except ValueError:  # an integer beyond Python's 4300 digits
            raise UserError(f"{flag} {echo(name)}: an integer of more than 4300 digits") from None
        where = _huge_int(parsed, MAX_INT)
        if where is not None:
            raise UserError(f"{flag} {echo(name + where)}: an integer beyond +-{MAX_INT:,} (2**63 - 1)")
        out[name] = parsed
    return out


def _huge_int(value: Any, limit: int) -> str | None:
    """The path (``""``, ``"[3]"``, ``".key"``) of the first int beyond +-``limit`` inside lists and dicts, or None."""
    stack: list[tuple[str, Any]] = [("", value)]
    while stack:
        path, v = stack.pop()
        if isinstance(v, int) and not isinstance(v, bool) and abs(v) > limit:
            return path
        if isinstance(v, dict):
            stack.extend((f"{path}.{k}", item) for k, item in reversed(list(v.items())))
        elif isinstance(v, list):
            stack.extend((f"{path}[{i}]", item) for i, item in reversed(list(enumerate(v))))
    return None


class _LongInteger:
    """A JSON integer of more than :data:`MAX_JSON_INT_DIGITS` digits, kept as its size until its key is known."""

    __slots__ = ("digits",)

    def __init__(self, digits: int) -> None:
        self.digits = digits


def _parse_int(text: str) -> int | _LongInteger:
    digits = len(text.lstrip("-"))
    return _LongInteger(digits) if digits > MAX_JSON_INT_DIGITS else int(text)


def json_loads(text: str | bytes, source: str) -> Any:
    """``json.loads(text)`` (data only: nothing is run), except that an integer of more than
    :data:`MAX_JSON_INT_DIGITS` digits is a ``ValueError`` naming ``source`` (the file) and the integer's key
    (``config 'm.json': key 'env_kwargs.dt' is an integer of 5,000 digits, at most 100``) instead of an
    ``OverflowError`` later or Python's "Exceeds the limit (4300 digits)" without a name.

    Other defects raise as ``json.loads`` does (``json.JSONDecodeError``, ``RecursionError``): the callers name
    the file for them.
    """
    data = json.loads(text, parse_int=_parse_int)
    stack: list[tuple[str, Any]] = [("", data)]
    while stack:
        path, v = stack.pop()
        if isinstance(v, _LongInteger):
            key = f"key {path.lstrip('.')!r}" if path else "the value"
            raise ValueError(f"{source}: {key} is an integer of {v.digits:,} digits, at most {MAX_JSON_INT_DIGITS}")
        if isinstance(v, dict):
            stack.extend((f"{path}.{k}", item) for k, item in reversed(list(v.items())))
        elif isinstance(v, list):
            stack.extend((f"{path}[{i}]", item) for i, item in reversed(list(enumerate(v))))
    return data
