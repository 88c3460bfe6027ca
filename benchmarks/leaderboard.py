"""Write the leaderboard page's and the README's generated tables from the committed benchmark reports.

    python benchmarks/leaderboard.py          # docs/leaderboard.md and README.md, between their markers
    python benchmarks/leaderboard.py --check  # exit 1 if either is not what the reports give

The reports are ``docs/results/leaderboard/NAME.json`` + ``NAME.md`` (``edt-eval benchmark``'s ``benchmark.json``
and ``benchmark.md`` of one run, renamed); :mod:`edt_lab.suite.leaderboard` builds the tables.
"""

from __future__ import annotations

import sys
from pathlib import Path

try:  # python -m benchmarks.leaderboard
    from benchmarks import _cli
except ImportError:  # python benchmarks/leaderboard.py
    import _cli

from edt_lab.suite.leaderboard import generated_pages

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    parser = _cli.Parser(prog="leaderboard.py", description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare instead of writing")
    args = parser.parse_args(argv)
    try:
        pages = generated_pages(ROOT)
    except (OSError, ValueError, KeyError) as e:
        parser.error(str(e))
    stale = [p for p, text in pages.items() if p.read_text(encoding="utf-8") != text]
    if args.check:
        for p in stale:
            print(f"{p.relative_to(ROOT)}: not what the reports give (run benchmarks/leaderboard.py)", file=sys.stderr)
        return 1 if stale else 0
    for p in stale:
        p.write_text(pages[p], encoding="utf-8")
        print(f"wrote {p.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
