"""Shared test setup: headless pygame, the tests' helper modules on the path, and the quick loop by default.

`python -m pytest -q` runs the quick loop: the tests marked ``slow`` (end-to-end runs: train/sweep subprocesses,
shipped-model evaluations, long physics runs, the docs build) are deselected, and the summary says how many.
`python -m pytest -q --runslow` runs the whole suite.  A marker expression given with ``-m`` (``-m slow``,
``-m "not slow"``) is used as given, and a slow test named by its node id (``tests/x.py::test_y``) runs.
"""

import os
import sys
from pathlib import Path

import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
sys.path.insert(0, str(Path(__file__).parent))

#: how the whole suite is run (the README's "The two commands" and .ci/run say the same)
WHOLE_SUITE = "python -m pytest -q --runslow"
#: how many slow tests this session deselected
_SLOW_DESELECTED = pytest.StashKey[int]()


def pytest_addoption(parser: pytest.Parser) -> None:
    """Register ``--runslow``: also run the tests marked ``slow`` (the whole suite)."""
    parser.addoption(
        "--runslow",
        action="store_true",
        default=False,
        help="also run the tests marked slow (the whole suite; without it only the quick loop runs)",
    )


def _named_node_ids(config: pytest.Config) -> list[str]:
    """The node ids given on the command line (``path::name...``), relative to the rootdir, '/'-separated."""
    named = []
    for arg in config.args:
        if "::" not in arg:
            continue
        path, rest = arg.split("::", 1)
        try:
            relative = Path(path).resolve().relative_to(config.rootpath)
        except ValueError:
            continue
        named.append(f"{relative.as_posix()}::{rest}")
    return named


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Deselect the slow tests unless ``--runslow`` or ``-m`` was given or the test was named by its node id."""
    if config.getoption("--runslow") or config.getoption("markexpr", ""):
        return
    named = _named_node_ids(config)

    def wanted(item: pytest.Item) -> bool:
        if item.get_closest_marker("slow") is None:
            return True
        return any(item.nodeid == n or item.nodeid.startswith((n + "[", n + "::")) for n in named)

    keep = [item for item in items if wanted(item)]
    if len(keep) < len(items):
        deselected = [item for item in items if not wanted(item)]
        config.hook.pytest_deselected(items=deselected)
        items[:] = keep
        config.stash[_SLOW_DESELECTED] = len(deselected)


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter, exitstatus: int, config: pytest.Config) -> None:
    """Say how many slow tests the quick loop left out and the command that runs them too."""
    count = config.stash.get(_SLOW_DESELECTED, 0)
    if count:
        terminalreporter.write_line(
            f"quick loop: {count} slow test{'s' if count != 1 else ''} not run; the whole suite: {WHOLE_SUITE}"
        )
