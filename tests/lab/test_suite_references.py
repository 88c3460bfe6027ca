"""benchmarks/suite_references.py: the suite's reference job (both planners and every law, resumable, files of an
earlier version's steps completed, processes sharing the work)."""

import numpy as np
import pytest

from edt_lab.suite import Suite, SuiteScenario, load_suite
from edt_lab.suite.reference import load_references

pytestmark = pytest.mark.slow  # L-BFGS-B and MPPI (small) on two coarse episodes, three runs: ~1 min


@pytest.fixture
def script(monkeypatch):
    import benchmarks.suite_references as script

    coarse = load_suite().get("coarse")
    toy = Suite(1, "toy", (SuiteScenario(coarse.name, coarse.env_id, coarse.tier, coarse.baseline, 90000, 2),))
    monkeypatch.setattr(script, "load_suite", lambda: toy)
    real = script.make_policy

    def small(name, config, **kw):  # a quick MPPI: the job's logic, not the planner's quality, is tested
        return real(name, config, **({"samples": 16, "horizon": 5} if name == "mppi" else {}), **kw)

    monkeypatch.setattr(script, "make_policy", small)
    return script


def _arrays(path):
    with np.load(path, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def test_the_job_runs_both_planners_resumes_and_upgrades_a_first_step_file(script, tmp_path, monkeypatch):
    work, out = tmp_path / "work", tmp_path / "refs.npz"
    argv = ["--work", str(work), "--out", str(out), "--iterations", "1"]
    assert script.main(argv) == 0
    ref = load_references(out, 1)["coarse"]
    assert list(ref.seeds) == [90000, 90001]
    with np.load(work / "coarse" / "90000.npz") as f:  # the third step flew every other law of the tier
        assert np.isfinite(float(f["laws_ret"])) and float(f["ret"]) >= float(f["laws_ret"])
    assert np.all(np.isfinite(ref.mppi_base_returns)) and np.all(ref.returns >= ref.mppi_base_returns)
    assert not np.array_equal(ref.mppi_returns, ref.mppi_base_returns)  # coarse's baseline is not the paper law
    first = _arrays(out)

    def refuse(*args, **kwargs):
        raise AssertionError("an episode was computed again")

    with monkeypatch.context() as m:
        m.setattr(script, "first_step", refuse)
        m.setattr(script, "second_step", refuse)
        m.setattr(script, "third_step", refuse)
        assert script.main(argv) == 0  # everything done: nothing runs
    assert all(np.array_equal(first[k], v) for k, v in _arrays(out).items())

    # an episode file of the first step only (as the job wrote before the later steps): only those run
    path = work / "coarse" / "90001.npz"
    row = {k: v for k, v in _arrays(path).items() if k not in ("mppi_base_ret", "laws_ret")}
    row["key"] = np.str_(script.episode_key(script.load_suite().get("coarse"), 1, True, step=1))
    np.savez(path, **row)
    upgraded = []
    second, third = script.second_step, script.third_step
    with monkeypatch.context() as m:
        m.setattr(script, "first_step", refuse)
        m.setattr(script, "second_step", lambda sc, seed, *a, **k: upgraded.append(2) or second(sc, seed, *a, **k))
        m.setattr(script, "third_step", lambda sc, seed, *a, **k: upgraded.append(3) or third(sc, seed, *a, **k))
        assert script.main(argv) == 0
    assert upgraded == [2, 3]
    assert all(np.array_equal(first[k], v) for k, v in _arrays(out).items())  # the same as computed in one go


def test_an_episode_claimed_by_a_live_process_is_left_to_it_and_a_dead_claim_is_taken(script, tmp_path, capsys):
    """Several processes of the job on one scenario: each computes only what no living other has claimed."""
    import os

    work, out = tmp_path / "work", tmp_path / "refs.npz"
    folder = work / "coarse"
    folder.mkdir(parents=True)
    (folder / "90001.claim").write_text(str(os.getppid()))  # a living process (pytest's parent) holds 90001
    argv = ["--work", str(work), "--out", str(out), "--iterations", "1"]
    assert script.main(argv) == 0
    assert (folder / "90000.npz").is_file() and not (folder / "90001.npz").exists()
    assert not out.exists()  # the scenario is not complete: not written
    assert "1 episodes in other processes' hands" in capsys.readouterr().err
    assert not (folder / "90000.claim").exists()  # its own claim removed
    (folder / "90001.claim").write_text("999999999")  # a process that is gone
    assert script.main(argv) == 0
    assert list(load_references(out, 1)["coarse"].seeds) == [90000, 90001]
    assert not (folder / "90001.claim").exists()
