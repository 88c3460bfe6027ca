"""Held-out evaluation seeds, and the command line of the scripts that report shipped agents on them.

The project's episode seeds: training uses seed + rank (seeds 0-2 in the sweeps), model selection
50000-50049 (``sweep.py``'s validation), train.py's evaluation callback seed + 1_000_000; the held-out
episodes that results are reported on start at :data:`HELD_OUT_SEED` and stay below :data:`SEED_END`.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import platform
from pathlib import Path
from typing import Any

__all__ = ["HELD_OUT_SEED", "SEED_END", "add_arguments", "check_arguments", "write_results"]

HELD_OUT_SEED = 90_000  # first held-out episode seed
SEED_END = 1_000_000  # train.py's evaluation-callback seeds start here


def add_arguments(parser: argparse.ArgumentParser, models: Path, out: Path) -> None:
    """Add ``--episodes``, ``--first-seed``, ``--models`` (default ``models``), ``--out`` (default ``out``) and
    ``--overwrite``."""
    parser.add_argument("--episodes", type=int, default=100, help="held-out episodes")
    parser.add_argument("--first-seed", type=int, default=HELD_OUT_SEED, help="seed of the first episode")
    parser.add_argument("--models", type=Path, default=models, help="folder of the shipped models")
    parser.add_argument("--out", type=Path, default=out, help="JSON file to write")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out file")


def check_arguments(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``parser.error`` (one line, exit 2) unless the episodes are held out and ``--out`` may be written."""
    if args.out.exists() and not args.overwrite:
        parser.error(f"--out {str(args.out)!r} exists; pass --overwrite to replace it")
    if args.episodes < 1:
        parser.error("--episodes must be >= 1")
    if not HELD_OUT_SEED <= args.first_seed <= SEED_END - args.episodes:
        parser.error(
            f"--first-seed must keep the episodes in [{HELD_OUT_SEED}, {SEED_END}): lower seeds are training or "
            f"validation seeds, higher ones train.py's evaluation seeds; got {args.first_seed}"
        )
    if args.out.is_dir():
        parser.error(f"--out {str(args.out)!r} is a directory")


def write_results(args: argparse.Namespace, command: list[str], results: dict[str, Any]) -> None:
    """Write ``{"meta": {command, date, machine, episodes, seeds}, **results}`` to ``args.out`` and say so."""
    meta = {
        "command": " ".join(command),
        "date": f"{dt.datetime.now(dt.timezone.utc):%Y-%m-%dT%H:%M:%SZ}",
        "machine": f"{platform.machine()}, {platform.processor() or platform.platform()}",
        "episodes": args.episodes,
        "seeds": [args.first_seed, args.first_seed + args.episodes - 1],
    }
    args.out.write_text(json.dumps({"meta": meta, **results}, indent=2))
    print(f"wrote {args.out}")
