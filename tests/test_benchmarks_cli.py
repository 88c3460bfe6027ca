"""The benchmarks refuse bad arguments and unusable output paths in one line (exit 2) before any work.

Each case runs a benchmark as a user does (``python benchmarks/NAME.py ...``, one as ``python -m``) and must
stop in its argument check: exit status 2, one line on stderr naming the problem, no traceback, no file
written.  A case that got past the check would start the benchmark's work and run into the timeout.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TIMEOUT = 60  # s; the checks take an interpreter start and the imports, the work takes minutes

# (id, command after the interpreter ({tmp}: the test's folder), words of the error line)
CASES = [
    ("bench_env rounds 0", ["benchmarks/bench_env.py", "--rounds", "0"], "--rounds"),
    ("compare ref unknown", ["benchmarks/compare_revisions.py", "--ref", "no-such-commit"], "--ref"),
    ("compare repeats 0", ["benchmarks/compare_revisions.py", "--ref", "HEAD", "--repeats", "0"], "--repeats"),
    (
        "compare out exists",
        ["benchmarks/compare_revisions.py", "--ref", "HEAD", "--out", "{tmp}/exists.json"],
        "--overwrite",
    ),
    ("bench_env steps -1", ["benchmarks/bench_env.py", "--steps", "-1"], "--steps"),
    ("bench_env -m", ["-m", "benchmarks.bench_env", "--steps", "x"], "--steps"),
    ("conditioning step 0", ["benchmarks/conditioning.py", "--step-deg", "0"], "--step-deg"),
    ("conditioning step tiny", ["benchmarks/conditioning.py", "--step-deg", "0.001"], "--step-deg"),
    ("power_drift seed -1", ["benchmarks/power_drift.py", "--first-seed", "-1"], "--first-seed"),
    ("bench_training timesteps 0", ["benchmarks/bench_training.py", "--timesteps", "0"], "--timesteps"),
    ("bench_training n-envs 0", ["benchmarks/bench_training.py", "--n-envs", "64", "0"], "--n-envs"),
    ("bench_training scenario", ["benchmarks/bench_training.py", "--scenario", "bogus"], "--scenario"),
    ("bench_vector seconds inf", ["benchmarks/bench_vector.py", "--seconds", "inf"], "--seconds"),
    ("bench_vector async-max", ["benchmarks/bench_vector.py", "--async-max", "100000"], "--async-max"),
    (
        "bench_vector two modes",
        ["benchmarks/bench_vector.py", "--out-of-plane", "--contention"],
        "--contention: not allowed with argument --out-of-plane",
    ),
    ("bench_env out-of-plane rounds 0", ["benchmarks/bench_env.py", "--out-of-plane", "--rounds", "0"], "--rounds"),
    ("bench_mppi seed -1", ["benchmarks/bench_mppi.py", "--seed", "-1", "--episodes", "1"], "--seed"),
    ("bench_mppi json folder", ["benchmarks/bench_mppi.py", "--json", "{tmp}/missing/x.json"], "does not exist"),
    ("bench_mppi json exists", ["benchmarks/bench_mppi.py", "--json", "{tmp}/exists.json"], "--overwrite"),
    ("shipped out folder", ["benchmarks/shipped_agents.py", "--out", "{tmp}/missing/x.json"], "does not exist"),
    (
        "shipped models missing",
        ["benchmarks/shipped_agents.py", "--models", "{tmp}/nonexistent", "--out", "{tmp}/new.json"],
        "--models",
    ),
    (
        "shipped models empty",
        ["benchmarks/shipped_agents.py", "--models", "{tmp}/empty", "--out", "{tmp}/new.json"],
        "no shipped residual model",
    ),
    (
        "shipped out a directory",
        ["benchmarks/shipped_agents.py", "--out", "{tmp}/adir.json", "--overwrite"],
        "is a directory",
    ),
    ("shipped out in /dev", ["benchmarks/shipped_agents.py", "--out", "/dev/edt-gym-bench-test.json"], "'/dev'"),
    ("realistic_agents out folder", ["benchmarks/realistic_agents.py", "--out", "{tmp}/missing/x.json"], "exist"),
    (
        "realistic_agents models missing",
        ["benchmarks/realistic_agents.py", "--models", "{tmp}/nonexistent", "--out", "{tmp}/new.json"],
        "--models",
    ),
    ("baselines out folder", ["benchmarks/realistic_baselines.py", "--out", "{tmp}/missing/x.json"], "exist"),
    ("baselines out exists", ["benchmarks/realistic_baselines.py", "--out", "{tmp}/exists.json"], "--overwrite"),
    (
        "baselines mppi episodes",
        ["benchmarks/realistic_baselines.py", "--episodes", "2", "--mppi-episodes", "5", "--out", "{tmp}/new.json"],
        "--mppi-episodes",
    ),
    ("e4 length out exists", ["benchmarks/e4_episode_length.py", "--out", "{tmp}/exists.json"], "--overwrite"),
    ("e4 length scenario planar", ["benchmarks/e4_episode_length.py", "--scenario", "saturated"], "--scenario"),
    ("e4 length policy", ["benchmarks/e4_episode_length.py", "--policy", "bogus"], "--policy"),
    (
        "e4 length mppi on planar",
        ["benchmarks/e4_episode_length.py", "--policy", "model-following", "--out", "{tmp}/new.json"],
        "needs task 'track'",
    ),
    ("trajopt out exists", ["benchmarks/trajopt_reference.py", "--out", "{tmp}/exists.json"], "--overwrite"),
    ("trajopt noisy", ["benchmarks/trajopt_reference.py", "--scenario", "noisy", "--out", "{tmp}/n.json"], "noise"),
    (
        "trajopt not held out",
        ["benchmarks/trajopt_reference.py", "--first-seed", "50000", "--out", "{tmp}/n.json"],
        "held-out",
    ),
    (
        "trajopt agent missing",
        ["benchmarks/trajopt_reference.py", "--agent", "{tmp}/nope.zip", "--out", "{tmp}/n.json"],
        "--agent",
    ),
    ("decision out exists", ["benchmarks/decision_cost.py", "--out", "{tmp}/exists.json"], "--overwrite"),
    ("decision rounds", ["benchmarks/decision_cost.py", "--rounds", "0"], "--rounds"),
    ("decision not held out", ["benchmarks/decision_cost.py", "--seed", "50000"], "held-out"),
    (
        "decision agent elsewhere",
        ["benchmarks/decision_cost.py", "--scenario", "coarse", "--agent", "models/sac-saturated.zip"],
        "not on one of --scenario",
    ),
    ("decision torch threads", ["benchmarks/decision_cost.py", "--torch-threads", "100000"], "--torch-threads"),
    ("bench_training torch threads", ["benchmarks/bench_training.py", "--torch-threads", "100000"], "--torch-threads"),
    (
        "bench_mppi base of another task",
        ["benchmarks/bench_mppi.py", "--scenario", "saturated", "--base", "model-following"],
        "needs task 'track'",
    ),
    ("bench_mppi samples 1", ["benchmarks/bench_mppi.py", "--scenario", "saturated", "--samples", "1"], "samples"),
    ("power_drift law of another task", ["benchmarks/power_drift.py", "--policy", "model-following"], "--policy"),
    ("orbit out exists", ["benchmarks/realistic_orbit.py", "--out", "{tmp}/exists.png"], "--overwrite"),
    ("orbit json exists", ["benchmarks/realistic_orbit.py", "--out", "{tmp}/exists.png"], "--overwrite"),
    ("orbit out folder", ["benchmarks/realistic_orbit.py", "--out", "{tmp}/missing/x.png"], "does not exist"),
    (
        "orbit density a folder",
        ["benchmarks/realistic_orbit.py", "--out", "{tmp}/new.png", "--density", "{tmp}/adir.json"],
        "--density",
    ),
    (
        "orbit inclination",
        ["benchmarks/realistic_orbit.py", "--out", "{tmp}/new.png", "--inclination-deg", "400"],
        "--inclination-deg",
    ),
]


def _snapshot(folder: Path) -> dict[str, bytes | None]:
    return {str(p): (p.read_bytes() if p.is_file() else None) for p in sorted(folder.rglob("*"))}


def _run(args: list[str]) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=TIMEOUT)


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_a_bad_argument_is_refused_in_one_line_before_any_work(case, tmp_path):
    name, command, words = case
    (tmp_path / "exists.json").write_text("{}")
    (tmp_path / "exists.png").write_bytes(b"someone's figure")
    if name == "orbit json exists":  # the figure is free, the JSON beside it is not
        (tmp_path / "exists.png").unlink()
    (tmp_path / "adir.json").mkdir()
    (tmp_path / "empty").mkdir()
    before = _snapshot(tmp_path)
    dev = Path("/dev/edt-gym-bench-test.json")
    try:
        proc = _run([arg.replace("{tmp}", str(tmp_path)) for arg in command])
    finally:
        written = dev.is_file()
        if written:
            dev.unlink()
    assert not written, f"wrote {dev}"
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr[-2000:]
    assert "error:" in proc.stderr and words in proc.stderr, proc.stderr
    assert _snapshot(tmp_path) == before  # nothing written, nothing replaced


def test_good_arguments_pass_the_checks():
    proc = _run(["benchmarks/conditioning.py", "--step-deg", "90"])  # a 4 x 4 grid: instant
    assert proc.returncode == 0, proc.stderr
    assert len(proc.stdout.splitlines()) == 6  # the header and the five orbit radii


@pytest.mark.slow
def test_bench_env_out_of_plane_times_both_models_in_the_same_rounds():
    """``bench_env.py --out-of-plane``: each round has both models' rates and the cost ratio, then the medians."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run(
        [sys.executable, "benchmarks/bench_env.py", "--out-of-plane", "--rounds", "3", "--steps", "300"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = proc.stdout.splitlines()
    rounds = [line for line in lines if line.startswith("round ")]
    assert len(rounds) == 3 and all("out_of_plane" in r and "cost ratio" in r for r in rounds)
    planar = [float(r.split("EDTDoublePendulum-v0")[1].split()[0]) for r in rounds]
    oop = [float(r.split("out_of_plane")[1].split()[0]) for r in rounds]
    ratios = [float(r.split("cost ratio")[1].split()[0]) for r in rounds]
    for p, o, c in zip(planar, oop, ratios, strict=True):
        assert p > 0 and o > 0 and abs(c - p / o) <= 0.01 + 0.01 * c  # printed to 2 decimals from unrounded rates
    summary = [line for line in lines if line.startswith("median: out_of_plane=True")]
    assert len(summary) == 1 and "cost ratio of a 3-D env-step to a planar one" in summary[0]
    assert lines[-3].startswith("median: EDTDoublePendulum-v0")  # the planar summary lines kept, before it


@pytest.mark.slow
def test_decision_cost_times_every_policy_in_the_same_rounds(tmp_path):
    """``decision_cost.py``: the law, MPPI and an agent per round; MPPI's own fraction is 1, the others below."""
    out = tmp_path / "cost.json"
    proc = subprocess.run(
        [sys.executable, "benchmarks/decision_cost.py", "--scenario", "saturated", "--rounds", "2",
         "--agent", "models/sac-saturated.zip", "--out", str(out)],
        cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    data = json.loads(out.read_text())
    rows = data["results"]["saturated"]["policies"]
    assert list(rows) == ["decoupling", "mppi", "sac-saturated"]
    assert rows["mppi"]["fraction_of_mppi"] == 1.0
    # one warm-up round and two timed rounds, in blocks of 5 (MPPI) or 200 decisions
    assert rows["mppi"]["decisions"] == 15 and rows["sac-saturated"]["decisions"] == 600
    for row in rows.values():
        assert 0 < row["min_us"] <= row["median_us"] <= row["max_us"]
        assert row["fraction_of_mppi"] == pytest.approx(row["median_us"] / rows["mppi"]["median_us"])
    assert rows["sac-saturated"]["fraction_of_mppi"] < 1  # a network decides faster than a 7680-row planner
    assert data["meta"]["threads"]["torch"] == 1 and data["meta"]["rounds"] == 2
    assert "| saturated | mppi |" in proc.stdout
