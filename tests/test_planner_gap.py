"""benchmarks/planner_gap.py: rows from sweep summaries, the reference, shares of the way and decision costs."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from edt_lab.sweep.stats import aggregate

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
import planner_gap  # noqa: E402

BOOT = {"n_resamples": 200, "seed": 0}
N, SAME = 6, 3  # held-out episodes per seed, MPPI's episodes (the first 3)


def _policy(kind: str, per_seed: list[list[float]], runs: int) -> dict:
    metrics = {m: aggregate(per_seed if m == "return" else [[0.01] * len(s) for s in per_seed], **BOOT)
               for m in ("return", "final_error", "success", "current_sq_integral")}  # fmt: skip
    first = [s[:SAME] for s in per_seed]
    return {
        "kind": kind,
        "runs": [f"r{k}" for k in range(runs)],
        "seeds": len(per_seed),
        "episodes": len(per_seed[0]),
        "train_wall_time_s": 10.0 if runs else None,
        "metrics": metrics,
        "on_mppi_episodes": {
            "episodes": SAME,
            "metrics": {
                "return": aggregate(first, **BOOT),
                "final_error": aggregate([[0.01] * SAME for _ in first], **BOOT),
                "success": aggregate([[1.0] * SAME for _ in first], **BOOT),
            },
        },
    }


LAW = [-100.0, -200.0, -300.0, -400.0, -500.0, -600.0]
MPPI = [-50.0, -100.0, -150.0]
SAC = [[-60.0, -110.0, -140.0, -1.0, -1.0, -1.0], [-40.0, -90.0, -160.0, -2.0, -2.0, -2.0]]
REF = [-20.0, -40.0, -60.0]


def _files(tmp_path: Path, law_on_ref=LAW[:SAME], ref_seeds=(90000, 90002)) -> dict[str, Path]:
    summary = {
        "config": {"algo": "sac", "test_seeds": [90000, 90000 + N - 1], "timesteps": None, "hyperparams": []},
        "scenarios": {
            "saturated": {
                "task": "stabilize",
                "policies": {
                    "decoupling": _policy("base", [LAW], 0),
                    "mppi": _policy("mppi", [MPPI], 0),
                    "sac": _policy("rl", SAC, 2),
                },
            }
        },
    }
    trajopt = {
        "meta": {"seeds": list(ref_seeds)},
        "results": {
            "saturated": {
                "policies": {"decoupling": {"returns": list(law_on_ref)}, "reference": {"returns": REF}},
                "reference_wall_time_s": 5.0,
                "reference_env_steps": 1e6,
            }
        },
    }
    cost = {
        "results": {
            "saturated": {
                "policies": {
                    "decoupling": {"median_us": 40.0, "fraction_of_mppi": 0.004, "algo": None},
                    "mppi": {"median_us": 1e4, "fraction_of_mppi": 1.0, "algo": None},
                    "sac-saturated": {"median_us": 90.0, "fraction_of_mppi": 0.009, "algo": "sac"},
                }
            }
        }
    }
    cost["results"]["saturated"]["policies"]["sac-saturated"] |= {"residual": "none", "net_arch": [256, 256]}
    paths = {"sweep": tmp_path / "summary.json", "trajopt": tmp_path / "t.json", "cost": tmp_path / "c.json"}
    for key, data in (("sweep", summary), ("trajopt", trajopt), ("cost", cost)):
        paths[key].write_text(json.dumps(data))
    return paths


def _argv(p: dict[str, Path], out: Path) -> list[str]:
    return ["--scenario", "saturated", "--sweep", str(p["sweep"]), "--trajopt", str(p["trajopt"]),
            "--decision-cost", str(p["cost"]), "--out", str(out)]  # fmt: skip


def test_rows_shares_and_decision_costs(tmp_path):
    p = _files(tmp_path)
    assert planner_gap.main(_argv(p, tmp_path / "gap.json")) == 0
    rows = json.loads((tmp_path / "gap.json").read_text())["results"]["saturated"]["rows"]
    assert list(rows) == ["decoupling", "mppi", "sac", "reference"]
    law, ref = np.mean(LAW[:SAME]), np.mean(REF)
    assert rows["decoupling"]["share_of_way"] == pytest.approx(0.0)
    assert rows["reference"]["share_of_way"] == pytest.approx(1.0)
    assert rows["mppi"]["share_of_way"] == pytest.approx((np.mean(MPPI) - law) / (ref - law))
    sac_same = np.mean([s[:SAME] for s in SAC])  # the SAC seeds on MPPI's episodes only, not on all six
    assert rows["sac"]["share_of_way"] == pytest.approx((sac_same - law) / (ref - law))
    assert rows["sac"]["decision"]["median_us"] == 90.0 and rows["mppi"]["decision"]["fraction_of_mppi"] == 1.0
    assert rows["sac"]["env_steps"] == 100000  # the SAC recipe's n_timesteps (the summary's timesteps: None)
    md = (tmp_path / "gap.md").read_text()
    assert "| sac | 2 |" in md and "90 (0.009)" in md and "| reference | — |" in md


def test_refuses_a_reference_of_other_episodes_or_another_law(tmp_path, capsys):
    p = _files(tmp_path, ref_seeds=(90000, 90019))
    with pytest.raises(SystemExit) as e:
        planner_gap.main(_argv(p, tmp_path / "a.json"))
    assert e.value.code == 2 and "not MPPI's 90000..90002" in capsys.readouterr().err
    p = _files(tmp_path, law_on_ref=[-1.0, -2.0, -3.0])
    with pytest.raises(SystemExit) as e:
        planner_gap.main(_argv(p, tmp_path / "b.json"))
    assert e.value.code == 2 and "other episodes or another environment" in capsys.readouterr().err
    assert not (tmp_path / "a.json").exists() and not (tmp_path / "b.json").exists()


def test_existing_output_is_not_replaced_and_the_error_is_one_line(tmp_path):
    p = _files(tmp_path)
    (tmp_path / "gap.json").write_text("someone's results")
    proc = subprocess.run(
        [sys.executable, "benchmarks/planner_gap.py", *_argv(p, tmp_path / "gap.json")],
        cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "--overwrite" in proc.stderr
    assert (tmp_path / "gap.json").read_text() == "someone's results"


def test_runs_rows_fly_the_held_out_episodes_of_the_sweeps(tmp_path):
    """--runs: a bundle (or run folder) per training seed, flown on the summaries' held-out episodes, cached."""
    from edt_gym import scenarios
    from edt_lab.agents.bundle import load_agent
    from edt_lab.evaluation import evaluate_batched

    p = _files(tmp_path)
    argv = [*_argv(p, tmp_path / "gap.json"), "--runs", "shipped SAC=models/sac-saturated.zip"]
    argv += ["--work", str(tmp_path / "work")]
    assert planner_gap.main(argv) == 0
    row = json.loads((tmp_path / "gap.json").read_text())["results"]["saturated"]["rows"]["shipped SAC"]
    _, results = evaluate_batched(
        scenarios.get("saturated").env_kwargs(), load_agent(ROOT / "models/sac-saturated.zip"), N, 90000
    )
    returns = [r.ret for r in results]
    assert row["seeds"] == 1 and row["all"]["return"]["mean"] == pytest.approx(np.mean(returns), rel=1e-12)
    assert row["same"]["return"]["mean"] == pytest.approx(np.mean(returns[:SAME]), rel=1e-12)
    assert row["algo"] == "sac" and row["decision"]["median_us"] == 90.0  # matched by algorithm, base, network
    assert len(list((tmp_path / "work").rglob("*.json"))) == 1  # its held-out evaluation, cached


def test_runs_of_other_scenarios_are_not_a_row_and_a_pattern_matching_none_is_refused(tmp_path, capsys):
    p = _files(tmp_path)
    argv = [*_argv(p, tmp_path / "gap.json"), "--runs", "elsewhere=models/ppo-realistic.zip"]
    with pytest.raises(SystemExit) as e:
        planner_gap.main([*argv, "--work", str(tmp_path / "work")])
    assert e.value.code == 2 and "elsewhere=models/ppo-realistic.zip: no run folder" in capsys.readouterr().err
    assert not (tmp_path / "gap.json").exists()


# ---------------------------------------------------------------- the probe's rows (issue 27): inputs checked first


class WorkStarted(Exception):
    """Raised by the evaluation of a --runs row: a check after it comes too late."""


def _one_line(capsys, exc, *words: str) -> None:
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    assert all(w in err for w in words), err


@pytest.mark.parametrize("which", ["sweep", "sweep folder", "trajopt", "decision-cost", "hard link", "md"])
def test_an_output_that_is_an_input_is_refused_even_with_overwrite(tmp_path, capsys, which):
    p = _files(tmp_path)
    argv = _argv(p, tmp_path / "gap.json")
    target = {"trajopt": p["trajopt"], "decision-cost": p["cost"]}.get(which, p["sweep"])
    out = target
    if which == "sweep folder":  # --sweep DIR reads DIR/summary.json
        argv[argv.index("--sweep") + 1] = str(tmp_path)
    elif which == "hard link":
        out = tmp_path / "linked.json"
        os.link(target, out)
    elif which == "md":  # the tables beside --out: --out summary.json writes summary.md; a sweep there is read
        target = tmp_path / "gap.md"
        target.write_text(json.dumps(json.loads(p["sweep"].read_text())))
        argv[argv.index("--sweep") + 1] = str(target)
        out = tmp_path / "gap.json"
    before = target.read_bytes()
    argv[argv.index("--out") + 1] = str(out)
    with pytest.raises(SystemExit) as e:
        planner_gap.main([*argv, "--overwrite"])
    _one_line(capsys, e, "an input of this run")
    assert target.read_bytes() == before


def _sat(d: dict, **changes) -> dict:
    """The trajopt JSON ``d`` with its saturated entry's keys changed."""
    return {**d, "results": {"saturated": {**d["results"]["saturated"], **changes}}}


TRAJOPT_DAMAGE = {
    "a list": lambda d: [],
    "results a list": lambda d: {**d, "results": []},
    "no meta": lambda d: {"results": d["results"]},
    "seeds one number": lambda d: {**d, "meta": {"seeds": 90000}},
    "policies a list": lambda d: _sat(d, policies=[]),
    "returns a string": lambda d: _sat(d, policies={"decoupling": {"returns": "x"}, "reference": {"returns": REF}}),
    "wall time a string": lambda d: _sat(d, reference_wall_time_s="5 s"),
    "no law": lambda d: _sat(d, policies={"reference": {"returns": REF}}),
    "returns nan": lambda d: _sat(
        d, policies={"decoupling": {"returns": [float("nan")] * 3}, "reference": {"returns": REF}}
    ),
}
COST_DAMAGE = {
    "a list": lambda d: [1, 2],
    "results a string": lambda d: {"results": "x"},
    "policy a list": lambda d: {"results": {"saturated": {"policies": {"mppi": [1]}}}},
    "median a string": lambda d: {"results": {"saturated": {"policies": {"mppi": {"median_us": "fast"}}}}},
    "agent without residual": lambda d: {
        "results": {"saturated": {"policies": {"x": {"median_us": 1.0, "fraction_of_mppi": 0.1, "algo": "sac"}}}}
    },
}


@pytest.mark.parametrize(
    "flag, damage", [("--trajopt", k) for k in TRAJOPT_DAMAGE] + [("--decision-cost", k) for k in COST_DAMAGE]
)
def test_a_wrong_shaped_json_is_one_line_naming_it_before_any_evaluation(tmp_path, capsys, monkeypatch, flag, damage):
    monkeypatch.setattr(planner_gap, "evaluate_cached", lambda *a, **k: (_ for _ in ()).throw(WorkStarted()))
    p = _files(tmp_path)
    path = p["trajopt"] if flag == "--trajopt" else p["cost"]
    fix = (TRAJOPT_DAMAGE if flag == "--trajopt" else COST_DAMAGE)[damage]
    path.write_text(json.dumps(fix(json.loads(path.read_text()))))
    argv = [*_argv(p, tmp_path / "gap.json"), "--runs", "shipped SAC=models/sac-saturated.zip"]
    with pytest.raises(SystemExit) as e:
        planner_gap.main([*argv, "--work", str(tmp_path / "work")])
    _one_line(capsys, e, flag, str(path))
    assert not (tmp_path / "gap.json").exists()


@pytest.mark.parametrize("damage", ["truncated", "a list", "scenarios a list", "no metrics", "deep"])
def test_a_wrong_shaped_sweep_summary_is_one_line_naming_it(tmp_path, capsys, damage):
    p = _files(tmp_path)
    data = json.loads(p["sweep"].read_text())
    text = {
        "truncated": json.dumps(data)[:100],
        "a list": "[]",
        "scenarios a list": json.dumps({**data, "scenarios": []}),
        "no metrics": json.dumps(data).replace('"metrics"', '"metric"'),
        "deep": "[" * 100000 + "]" * 100000,
    }[damage]
    p["sweep"].write_text(text)
    with pytest.raises(SystemExit) as e:
        planner_gap.main(_argv(p, tmp_path / "gap.json"))
    _one_line(capsys, e, "--sweep", str(p["sweep"]))


def test_a_misfit_reference_is_refused_before_the_runs_are_evaluated(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(planner_gap, "evaluate_cached", lambda *a, **k: (_ for _ in ()).throw(WorkStarted()))
    p = _files(tmp_path, law_on_ref=[-1.0, -2.0, -3.0])
    argv = [*_argv(p, tmp_path / "gap.json"), "--runs", "shipped SAC=models/sac-saturated.zip"]
    with pytest.raises(SystemExit) as e:
        planner_gap.main([*argv, "--work", str(tmp_path / "work")])
    _one_line(capsys, e, "other episodes or another environment")


@pytest.mark.parametrize("where", ["a file", "under a file", "in /proc", "holds --out"])
def test_an_unusable_work_folder_is_refused_before_any_evaluation(tmp_path, capsys, monkeypatch, where):
    monkeypatch.setattr(planner_gap, "evaluate_cached", lambda *a, **k: (_ for _ in ()).throw(WorkStarted()))
    p = _files(tmp_path)
    (tmp_path / "afile").write_text("x")
    work = {
        "a file": tmp_path / "afile",
        "under a file": tmp_path / "afile" / "cache",
        "in /proc": Path("/proc/edt-planner-gap"),
        "holds --out": tmp_path,
    }[where]
    argv = [*_argv(p, tmp_path / "gap.json"), "--runs", "shipped SAC=models/sac-saturated.zip"]
    with pytest.raises(SystemExit) as e:
        planner_gap.main([*argv, "--work", str(work)])
    _one_line(capsys, e, "--work")


def test_a_run_that_cannot_be_loaded_is_refused_before_any_evaluation(tmp_path, capsys, monkeypatch):
    import shutil

    monkeypatch.setattr(planner_gap, "evaluate_cached", lambda *a, **k: (_ for _ in ()).throw(WorkStarted()))
    p = _files(tmp_path)
    for suffix in (".zip", ".json"):  # a bundle without the statistics file its config names
        shutil.copy(ROOT / "models" / f"dagger-ppo-saturated{suffix}", tmp_path / f"dagger-ppo-saturated{suffix}")
    argv = [*_argv(p, tmp_path / "gap.json"), "--runs", "shipped SAC=models/sac-saturated.zip"]
    argv += [f"broken={tmp_path}/dagger-ppo-saturated.zip", "--work", str(tmp_path / "work")]
    with pytest.raises(SystemExit) as e:
        planner_gap.main(argv)
    _one_line(capsys, e, "--runs broken", "vecnormalize")
