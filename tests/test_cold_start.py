"""benchmarks/cold_start.py: one-line argument errors, no silent overwrite, the first-use notice on a cold cache."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from edt_gym import _cache

ROOT = Path(__file__).parents[1]
SCRIPT = ROOT / "benchmarks" / "cold_start.py"


def _run(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout, check=False
    )


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--what", "paper,nothing"], "--what takes a comma-separated list of paper, tests"),
        (["--caches", "warm"], "--caches warm needs cold too"),
        (["--tests-args", '"-k x'], "--tests-args is not a valid shell-quoted argument list"),
        (["--timeout", "0"], "--timeout must be a positive number"),
        (["--ref", "no-such-ref-cold-start"], "--ref 'no-such-ref-cold-start' is not a commit"),
        (["--out", "/no/such/folder/r.json"], "does not exist or is not writable"),
        (["--no-such-option"], "unrecognized arguments: --no-such-option"),
    ],
)
def test_bad_arguments_are_one_line_errors_with_exit_2(args, needle):
    proc = _run(*args)
    assert proc.returncode == 2
    assert needle in proc.stderr and proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert proc.stdout == ""


def test_an_existing_out_file_is_refused_before_measuring(tmp_path):
    out = tmp_path / "r.json"
    out.write_text("earlier results")
    proc = _run("--out", str(out))
    assert proc.returncode == 2 and "exists; pass --overwrite" in proc.stderr
    assert out.read_text() == "earlier results"


@pytest.mark.slow
def test_a_cold_cache_shows_the_notice_and_a_warm_one_does_not(tmp_path):
    """A tiny test subset (two small kernels to compile, ~10 s of compile on 2 cores) cold then warm."""
    out = tmp_path / "r.json"
    subset = "tests/physics/test_kernel.py -k test_half_tether_integral_symmetric_segment_branch"
    proc = _run("--what", "tests", "--tests-args", subset, "--out", str(out), timeout=600)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(out.read_text())
    cold, warm = report["runs"]
    assert (cold["cache"], warm["cache"]) == ("cold", "warm")
    assert cold["returncode"] == warm["returncode"] == 0
    assert cold["notice"][0] == _cache.NOTICE_HEADER
    assert any(line.startswith("edt-gym:   kernel.half_tether_integral") for line in cold["notice"])
    assert warm["notice"] == []
    assert cold["cpu_s"] > 0 and cold["wall_s"] > 0
    assert {"cpu_model", "cores", "load_average"} <= set(report["machine"])
    assert _cache.NOTICE_HEADER in proc.stdout  # the report shows the notice it captured
