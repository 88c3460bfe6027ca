"""The probe's rows for the benchmark scripts (issue 27): inputs checked before any work, one-line errors,
an output never one of the run's inputs, caches keyed by every input, and no NaN in a result file.

Each test fails on the code before the fix (46ce1fa): a traceback, a stale or replaced file, a NaN, or work
done before the refusal.  They run in-process on a 15-step episode with a tiny MPPI (a few seconds).
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from edt_gym import scenarios

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
import decision_cost  # noqa: E402
import realistic_agents  # noqa: E402
import realistic_orbit  # noqa: E402
import shipped_agents  # noqa: E402
import trajopt_reference as trajopt  # noqa: E402

SHORT = scenarios.get("saturated").env_config(episode_orbits=0.06)  # 15 steps of 30 s


def _no_nan(text: str) -> dict:
    def refuse(constant: str) -> None:
        raise AssertionError(f"{constant} in a result file")

    return json.loads(text, parse_constant=refuse)


def _one_line_error(capsys, exc: pytest.ExceptionInfo, *words: str) -> str:
    err = capsys.readouterr().err
    assert exc.value.code == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err and "error:" in err, err
    for w in words:
        assert w in err, err
    return err


@pytest.fixture
def tiny(monkeypatch):
    """trajopt_reference on the 15-step episode with a 16 x 5 MPPI; ``calls`` lists the optimised seeds."""
    short = SimpleNamespace(get=lambda name: SimpleNamespace(config=SHORT), SCENARIOS=scenarios.SCENARIOS)
    monkeypatch.setattr(trajopt, "scenarios", short)  # the script's only: a bundle's loader sees the real ones
    real_make = trajopt.make_policy

    def make(name, config, **kw):
        return real_make(name, config, **({"samples": 16, "horizon": 5} if name == "mppi" else {}) | kw)

    monkeypatch.setattr(trajopt, "make_policy", make)
    calls: list[int] = []
    real_opt = trajopt.optimise_episode
    monkeypatch.setattr(trajopt, "optimise_episode", lambda *a, **k: calls.append(a[1]) or real_opt(*a, **k))
    return calls


def _trajopt_argv(tmp_path: Path, *extra: str) -> list[str]:
    return ["--scenario", "saturated", "--episodes", "1", "--iterations", "1", "--work", str(tmp_path / "work"),
            "--out", str(tmp_path / "ref.json"), *extra]  # fmt: skip


# ---------------------------------------------------------------- trajopt_reference: its cache


def test_trajopt_cache_key_holds_the_mppi_seed_and_the_scenario(tiny, tmp_path):
    """Another MPPI seed (or another configuration) is another episode result: computed, not the stale one reused,
    and the first one kept beside it."""
    mppi0 = trajopt.make_policy("mppi", SHORT, seed=0)
    mppi1 = trajopt.make_policy("mppi", SHORT, seed=1)
    trajopt.reference_episode("saturated", 90000, mppi0, 1, tmp_path)
    trajopt.reference_episode("saturated", 90000, mppi1, 1, tmp_path)
    assert tiny == [90000, 90000]  # the second MPPI seed computed again
    assert len(list((tmp_path / "saturated").glob("90000*.npz"))) == 2  # neither replaced
    trajopt.reference_episode("saturated", 90000, mppi0, 1, tmp_path)
    assert tiny == [90000, 90000]  # the first one resumed
    key0 = trajopt.episode_key(SHORT, 90000, mppi0, 1)
    other = trajopt.episode_key(SHORT.replace(episode_orbits=0.08), 90000, mppi0, 1)
    assert trajopt.cache_path(tmp_path, "s", key0) != trajopt.cache_path(tmp_path, "s", other)
    wider = trajopt.make_policy("mppi", SHORT, seed=0, samples=32)
    assert trajopt.episode_key(SHORT, 90000, wider, 1) != key0  # an MPPI option is part of the key


@pytest.mark.parametrize("damage", ["truncated", "keys missing", "nan", "not a zip"])
def test_trajopt_a_damaged_cache_is_one_line_naming_it_before_any_work(tiny, tmp_path, capsys, damage):
    assert trajopt.main(_trajopt_argv(tmp_path)) == 0
    (cached,) = list((tmp_path / "work").rglob("*.npz"))
    if damage == "truncated":
        cached.write_bytes(cached.read_bytes()[:200])
    elif damage == "keys missing":
        np.savez(cached.with_suffix(".x.npz"), iterations=1)
        cached.with_suffix(".x.npz").replace(cached)
    elif damage == "nan":
        with np.load(cached) as f:
            data = {k: f[k] for k in f.files}
        data["reference"] = np.array(np.nan)
        np.savez(cached.with_suffix(".x.npz"), **data)
        cached.with_suffix(".x.npz").replace(cached)
    else:
        cached.write_text("someone's notes")
    capsys.readouterr()
    del tiny[:]
    with pytest.raises(SystemExit) as e:
        trajopt.main(_trajopt_argv(tmp_path, "--overwrite"))
    _one_line_error(capsys, e, str(cached), "delete it")
    assert tiny == []  # refused before any episode


def test_trajopt_a_reference_below_the_law_is_null_with_a_note_never_nan(tiny, tmp_path, monkeypatch):
    monkeypatch.setattr(
        trajopt,
        "reference_episode",
        lambda *a: {"law": -100.0, "mppi": -300.0, "reference": -200.0, "wall_time": 1.0, "env_steps": 10.0},
    )
    assert trajopt.main(_trajopt_argv(tmp_path)) == 0
    res = _no_nan((tmp_path / "ref.json").read_text())["results"]["saturated"]
    for row in res["policies"].values():
        assert row["share_of_means"] is None and row["median_episode_share"] is None
        assert row["episodes_in_median_share"] == 0
    assert "below the decoupling law's" in res["share_note"]
    assert trajopt.share([1.0], [0.0], [0.0]) == (None, None, 0)
    assert trajopt.share([1.0, 3.0], [0.0, 0.0], [2.0, -1.0]) == (pytest.approx(4.0), 0.5, 1)


def _bundle(tmp_path: Path, name: str = "dagger-ppo-saturated", stats: bool = True) -> Path:
    for suffix in (".zip", ".json") + (("_vecnormalize.npz",) if stats else ()):
        shutil.copy(ROOT / "models" / f"{name}{suffix}", tmp_path / f"{name}{suffix}")
    return tmp_path / f"{name}.zip"


def test_trajopt_an_agent_missing_its_statistics_is_refused_before_the_reference(tiny, tmp_path, capsys):
    agent = _bundle(tmp_path, stats=False)
    with pytest.raises(SystemExit) as e:
        trajopt.main(_trajopt_argv(tmp_path, "--agent", str(agent)))
    _one_line_error(capsys, e, "--agent", "vecnormalize")
    assert tiny == [] and not (tmp_path / "work").exists()


@pytest.mark.parametrize("which", ["config", "zip", "stats", "symlink"])
def test_trajopt_out_is_never_an_agents_file(tiny, tmp_path, capsys, which):
    agent = _bundle(tmp_path)
    target = {
        "config": agent.with_suffix(".json"),
        "zip": agent,
        "stats": tmp_path / "dagger-ppo-saturated_vecnormalize.npz",
    }.get(which, agent.with_suffix(".json"))
    out = target
    if which == "symlink":
        out = tmp_path / "link.json"
        out.symlink_to(target)
    before = target.read_bytes()
    argv = _trajopt_argv(tmp_path, "--agent", str(agent), "--overwrite")
    argv[argv.index("--out") + 1] = str(out)
    with pytest.raises(SystemExit) as e:
        trajopt.main(argv)
    if which in ("zip", "stats"):  # refused by its suffix (.json), as before
        _one_line_error(capsys, e, "--out")
    else:
        _one_line_error(capsys, e, "--out", "an input of this run")
    assert target.read_bytes() == before and tiny == []


def test_trajopt_work_under_a_file_or_in_proc_is_refused_before_any_work(tiny, tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    for work, words in ((tmp_path / "afile" / "sub", "which is a file"), (Path("/proc/edt-work"), "'/proc'")):
        argv = _trajopt_argv(tmp_path)
        argv[argv.index("--work") + 1] = str(work)
        with pytest.raises(SystemExit) as e:
            trajopt.main(argv)
        _one_line_error(capsys, e, "--work", words)
    assert tiny == []


# ---------------------------------------------------------------- decision_cost


class WorkStarted(Exception):
    """Raised where a benchmark's work begins: a check that comes after it comes too late."""


@pytest.fixture
def no_work(monkeypatch):
    """decision_cost's work (the episode's observations, torch's threads) raises :class:`WorkStarted`."""
    import torch

    def started(*a, **k):
        raise WorkStarted

    monkeypatch.setattr(decision_cost, "episode_observations", started)
    monkeypatch.setattr(torch, "set_num_threads", started)


@pytest.mark.parametrize("threads", ["100000", "0", str((__import__("os").cpu_count() or 1) + 1)])
def test_decision_cost_torch_threads_are_bounded_by_the_machine(no_work, capsys, threads):
    with pytest.raises(SystemExit) as e:
        decision_cost.main(["--torch-threads", threads])
    _one_line_error(capsys, e, "--torch-threads")


def test_decision_cost_thread_count_accepts_one_to_the_cpus():
    import os

    count = decision_cost._cli.thread_count
    assert count("1") == 1 and count(str(os.cpu_count())) == os.cpu_count()


def test_decision_cost_out_is_never_an_agents_file_and_agents_load_first(no_work, tmp_path, capsys):
    agent = _bundle(tmp_path)
    config = agent.with_suffix(".json")
    before = config.read_bytes()
    with pytest.raises(SystemExit) as e:
        decision_cost.main(["--scenario", "saturated", "--agent", str(agent), "--out", str(config), "--overwrite"])
    _one_line_error(capsys, e, "--out", "an input of this run")
    assert config.read_bytes() == before
    (tmp_path / "dagger-ppo-saturated_vecnormalize.npz").unlink()
    with pytest.raises(SystemExit) as e:  # a bundle without its statistics: refused before the first measurement
        decision_cost.main(["--scenario", "saturated", "--agent", str(agent)])
    _one_line_error(capsys, e, "--agent", "vecnormalize")


# ---------------------------------------------------------------- the other benchmarks that read files


@pytest.mark.parametrize(
    "script, bundle",
    [(shipped_agents, "residual-decoupling-saturated"), (realistic_agents, "ppo-realistic")],
    ids=["shipped_agents", "realistic_agents"],
)
def test_held_out_reports_never_write_over_a_models_config(tmp_path, capsys, monkeypatch, script, bundle):
    monkeypatch.setattr(script, "compare", lambda *a, **k: (_ for _ in ()).throw(WorkStarted()))
    models = tmp_path / "models"
    models.mkdir()
    config = _bundle(models, bundle).with_suffix(".json")
    before = config.read_bytes()
    with pytest.raises(SystemExit) as e:
        script.main(["--models", str(models), "--out", str(config), "--overwrite", "--episodes", "1"])
    _one_line_error(capsys, e, "--out", "an input of this run")
    assert config.read_bytes() == before


def test_realistic_orbit_never_writes_over_its_density_table(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(realistic_orbit, "run", lambda *a, **k: (_ for _ in ()).throw(WorkStarted()))
    table = tmp_path / "orbit.json"  # a density table named like the figure's JSON
    shutil.copy(ROOT / "edt_gym" / "physics" / "data" / "electron_density.csv", table)
    before = table.read_bytes()
    with pytest.raises(SystemExit) as e:
        realistic_orbit.main(["--out", str(tmp_path / "orbit.png"), "--density", str(table), "--overwrite"])
    _one_line_error(capsys, e, "--out's JSON", "an input of this run")
    assert table.read_bytes() == before
