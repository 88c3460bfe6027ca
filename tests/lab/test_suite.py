"""The benchmark suite: the shipped suite, its baselines, reference files, normalised scores and the runner."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from baselines.registry import make_policy
from edt_gym import scenarios
from edt_lab.evaluation.trajopt import optimise_episode
from edt_lab.seeds import VALIDATION_EPISODES, VALIDATION_SEED, is_held_out
from edt_lab.suite import Suite, SuiteScenario, candidate_laws, load_suite, parse_suite, suite_versions
from edt_lab.suite.benchmark import parse_methods, run_benchmark
from edt_lab.suite.reference import (
    ScenarioReference,
    load_references,
    policy_actions,
    replay_returns,
    save_references,
)

ROOT = Path(__file__).parents[2]


def test_the_shipped_suite_loads_and_every_id_makes_its_scenario():
    assert suite_versions() == (1,)
    suite = load_suite()
    assert suite.version == 1 and len(suite.scenarios) >= 10
    for s in suite.scenarios:
        assert gym.spec(s.env_id).kwargs == dict(scenarios.get(s.name).kwargs)
        assert is_held_out(s.first_seed, s.episodes) and s.episodes >= 20
        assert s.baseline in candidate_laws(s.config)


def test_each_baseline_is_the_best_law_on_the_validation_episodes():
    """The suite's baselines are benchmarks/suite_baselines.py's choices, made on validation seeds only."""
    record = json.loads((ROOT / "docs" / "results" / "suite-baselines.json").read_text())
    assert record["meta"]["seeds"] == [VALIDATION_SEED, VALIDATION_SEED + VALIDATION_EPISODES - 1]
    assert record["meta"]["suite"] == 1
    for s in load_suite().scenarios:
        laws = record["results"][s.name]["laws"]
        assert set(laws) == set(candidate_laws(s.config)), s.name
        assert s.baseline == record["results"][s.name]["best"] == max(laws, key=lambda n: laws[n]["mean_return"])


def _row(**changes):
    return {
        "name": "saturated",
        "env_id": "edt_gym/Saturated-v0",
        "tier": "saturation",
        "baseline": "decoupling",
        "first_seed": 90000,
        "episodes": 20,
    } | changes


@pytest.mark.parametrize(
    ("row", "needle"),
    [
        (_row(name="nope"), "unknown scenario"),
        (_row(env_id="edt_gym/Coarse-v0"), "env_id"),
        (_row(first_seed=50000), "held-out"),
        (_row(episodes=0), "episodes"),
        (_row(episodes=True), "episodes"),
        (_row(baseline="allocation-3d"), "baseline"),
        (_row(baseline="model-following"), "baseline"),
        ({k: v for k, v in _row().items() if k != "tier"}, "exactly the keys"),
        (_row(extra=1), "exactly the keys"),
        (_row(reference_iterations=0), "reference_iterations"),
        (_row(reference_iterations=2.5), "reference_iterations"),
    ],
)
def test_a_suite_file_with_a_bad_field_is_refused_naming_it(row, needle):
    with pytest.raises(ValueError, match=needle):
        parse_suite({"version": 1, "description": "x", "scenarios": [row]}, "suite test.json")


def test_a_scenarios_reference_iterations_are_optional_data():
    assert (
        parse_suite({"version": 1, "description": "x", "scenarios": [_row()]}, "t").scenarios[0].reference_iterations
        == 60
    )
    row = _row(reference_iterations=30)
    assert (
        parse_suite({"version": 1, "description": "x", "scenarios": [row]}, "t").scenarios[0].reference_iterations == 30
    )
    shipped = {s.name: s.reference_iterations for s in load_suite().scenarios}
    assert shipped["saturated"] == 60 and shipped["realistic-3d"] == 30


def test_mppi_baseline_plans_around_each_scenarios_baseline_law(monkeypatch):
    """The benchmark's two planners: "mppi" around the paper's law, "mppi-baseline" around the scenario's law."""
    import baselines.registry as registry
    import edt_lab.agents.agent  # noqa: F401  (imported first: it binds make_policy at import, the real one)
    import edt_lab.suite.benchmark as bench

    bases = []
    real = registry.make_policy
    monkeypatch.setattr(
        registry, "make_policy", lambda name, config, **kw: bases.append(kw.get("base")) or real("zero", config)
    )
    fake = {"returns": np.zeros(2), "final_errors": np.zeros(2), "successes": np.zeros(2)}
    monkeypatch.setattr(bench, "_episodes", lambda scenario, policy, n: {k: v[:n] for k, v in fake.items()})
    suite = load_suite().subset(["coarse"])
    out = run_benchmark(suite, parse_methods(["mppi", "mppi-baseline"]), None, mppi_episodes=2)
    assert bases == [None, "auto", "constrained-decoupling"]  # the baseline law itself, then the two planners
    rows = out["scenarios"]["coarse"]["policies"]
    assert "paper's law" in rows["mppi"]["note"] and "constrained-decoupling" in rows["mppi-baseline"]["note"]
    assert rows["mppi-baseline"]["episodes"] == 2


def test_unknown_versions_and_subsets_are_refused():
    with pytest.raises(ValueError, match="unknown suite version"):
        load_suite(99)
    with pytest.raises(ValueError, match="not in suite v1"):
        load_suite().subset(["nominal"])
    assert load_suite().subset(["coarse", "saturated"]).names == ("saturated", "coarse")  # the suite's order


def _toy_reference(scenario: SuiteScenario) -> ScenarioReference:
    """A reference of a few L-BFGS-B iterations warm-started from the baseline law (float32 actions, replayed)."""
    law = make_policy(scenario.baseline, scenario.config)
    seeds = np.array(list(scenario.seeds), dtype=np.int64)
    starts = np.stack([policy_actions(scenario.config, s, law) for s in seeds])
    law_returns = replay_returns(scenario.config, seeds, starts)
    best = np.stack(
        [optimise_episode(scenario.config, int(s), a, iterations=2).actions for s, a in zip(seeds, starts, strict=True)]
    )
    actions = best.astype(np.float32).astype(np.float64)  # what the environment receives from a policy
    returns = replay_returns(scenario.config, seeds, actions)
    nan = np.full(len(seeds), np.nan)
    return ScenarioReference(scenario.name, seeds, actions, returns, law_returns, nan, nan)


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    """A two-scenario suite of two episodes each, with its reference file."""
    suite = Suite(
        1,
        "toy",
        (
            SuiteScenario("saturated", "edt_gym/Saturated-v0", "saturation", "decoupling", 90000, 2),
            SuiteScenario("coarse", "edt_gym/Coarse-v0", "coarse sampling", "decoupling", 90000, 2),
        ),
    )
    refs = {s.name: _toy_reference(s) for s in suite.scenarios}
    path = tmp_path_factory.mktemp("suite") / "refs.npz"
    save_references(path, 1, refs)
    return suite, path


@pytest.mark.slow  # the toy suite's reference (L-BFGS-B) and two benchmark runs: ~1-3 min
def test_a_reference_file_round_trips_and_is_data(toy):
    suite, path = toy
    refs = load_references(path, 1)
    assert set(refs) == {"saturated", "coarse"}
    for name, ref in refs.items():
        assert np.all(ref.returns > ref.law_returns)
        np.testing.assert_array_equal(replay_returns(suite.get(name).config, ref.seeds, ref.actions), ref.returns)
    with pytest.raises(ValueError, match="versions never mix"):
        load_references(path, 2)


@pytest.mark.slow  # the toy suite's reference (L-BFGS-B) and two benchmark runs: ~1-3 min
def test_a_tampered_reference_file_is_refused(toy, tmp_path):
    _, path = toy
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    bad = dict(arrays, **{"saturated.returns": arrays["saturated.law_returns"] - 1.0})
    np.savez(tmp_path / "below.npz", **bad)
    with pytest.raises(ValueError, match="beat the baseline law"):
        load_references(tmp_path / "below.npz", 1)
    np.savez(tmp_path / "mppi.npz", **dict(arrays, **{"coarse.mppi_returns": arrays["coarse.returns"] + 1.0}))
    with pytest.raises(ValueError, match="at least MPPI"):
        load_references(tmp_path / "mppi.npz", 1)
    np.savez(tmp_path / "base.npz", **dict(arrays, **{"coarse.mppi_base_returns": arrays["coarse.returns"] + 1.0}))
    with pytest.raises(ValueError, match=r"at least MPPI.*mppi_base_returns"):
        load_references(tmp_path / "base.npz", 1)
    np.savez(tmp_path / "obj.npz", **dict(arrays, **{"coarse.seeds": np.array([object()], dtype=object)}))
    with pytest.raises(ValueError, match="not a readable reference file"):
        load_references(tmp_path / "obj.npz", 1)  # an object array would need pickle: refused, nothing runs
    np.savez(tmp_path / "big.npz", **dict(arrays, **{"coarse.actions": 2.0 * arrays["coarse.actions"] + 3.0}))
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        load_references(tmp_path / "big.npz", 1)


@pytest.mark.slow  # the toy suite's reference (L-BFGS-B) and two benchmark runs: ~1-3 min
def test_the_normalised_score_is_0_for_the_baseline_and_1_for_the_reference_and_reruns_give_the_same_json(toy):
    suite, path = toy
    refs = load_references(path, 1)
    methods = parse_methods(["baseline", "reference", "zero", "models/residual-decoupling-saturated.zip"])
    first = run_benchmark(suite, methods, refs)
    for name in suite.names:
        rows = first["scenarios"][name]["policies"]
        assert rows["baseline"]["scores"] == [[0.0, 0.0]]
        np.testing.assert_allclose(rows["reference"]["scores"], [[1.0, 1.0]], rtol=0, atol=1e-12)
        assert all(v < 1.0 for v in rows["zero"]["scores"][0])
    assert "residual-decoupling-saturated" in first["scenarios"]["saturated"]["policies"]
    assert "residual-decoupling-saturated" not in first["scenarios"]["coarse"]["policies"]  # its own scenario only
    agg = first["aggregate"]["methods"]
    assert agg["baseline"]["iqm"] == 0.0 and agg["reference"]["iqm"] == pytest.approx(1.0, abs=1e-12)
    assert agg["reference"]["optimality_gap"] == pytest.approx(0.0, abs=1e-12)
    assert "residual-decoupling-saturated" in first["aggregate"]["not_aggregated"]
    again = run_benchmark(suite, methods, refs)
    assert json.dumps(again, sort_keys=True) == json.dumps(first, sort_keys=True)


@pytest.mark.slow  # the toy suite's reference and two benchmark runs, one in two spawned workers: ~1-2 min
def test_scenarios_in_worker_processes_give_the_same_results(toy):
    suite, path = toy
    refs = load_references(path, 1)
    methods = parse_methods(["baseline", "reference", "zero", "models/residual-decoupling-saturated.zip"])
    one = run_benchmark(suite, methods, refs)
    two = run_benchmark(suite, methods, refs, jobs=2)
    for name in one["scenarios"]:  # the first difference named, then the whole report
        for label, row in one["scenarios"][name]["policies"].items():
            assert two["scenarios"][name]["policies"][label] == row, (name, label)
    for key, value in one["aggregate"].items():
        assert two["aggregate"][key] == value, key
    assert json.dumps(two, sort_keys=True) == json.dumps(one, sort_keys=True)
    with pytest.raises(ValueError, match="jobs"):
        run_benchmark(suite, methods, refs, jobs=0)


@pytest.mark.slow  # the toy suite's reference (L-BFGS-B) and two benchmark runs: ~1-3 min
def test_a_stale_reference_file_is_refused(toy):
    suite, path = toy
    refs = load_references(path, 1)
    other = Suite(
        1, "toy", tuple(SuiteScenario(s.name, s.env_id, s.tier, s.baseline, 90000, 2) for s in suite.scenarios)
    )
    refs["coarse"] = ScenarioReference(
        "coarse",
        refs["coarse"].seeds,
        refs["coarse"].actions,
        refs["coarse"].returns,
        refs["coarse"].law_returns - 1.0,
        refs["coarse"].mppi_returns,
        refs["coarse"].mppi_base_returns,
    )
    with pytest.raises(ValueError, match="stale reference file"):
        run_benchmark(other, parse_methods(["baseline"]), refs)


@pytest.mark.parametrize(
    ("items", "needle"),
    [
        (["nope"], "not a law"),
        (["a=missing.zip"], "no model file"),
        (["bad label!=models/sac-saturated.zip"], "label"),
        (["decoupling", "decoupling"], "share the label"),
        ([""], "empty"),
    ],
)
def test_bad_policies_are_refused_before_any_episode(items, needle):
    with pytest.raises(ValueError, match=needle):
        parse_methods(items)


def test_the_docs_table_of_baselines_is_generated_from_the_record():
    from edt_lab.suite import baselines_table

    record = json.loads((ROOT / "docs" / "results" / "suite-baselines.json").read_text())
    page = (ROOT / "docs" / "benchmark.md").read_text()
    start = page.index("<!-- suite-baselines:")
    block = page[page.index("\n", start) + 1 : page.index("<!-- /suite-baselines -->")].strip()
    assert block == baselines_table(load_suite(), record)


@pytest.mark.slow  # every law of each scenario's tier on its 20 episodes, two replays each: ~3 min
def test_the_shipped_reference_file_covers_the_suite_and_beats_every_law_and_both_planners():
    """It covers every scenario of the suite on its 20+ held-out episodes; on each episode the reference's return
    is at least every law of the tier (run here), MPPI around the paper's law and MPPI around the baseline law;
    its baseline returns are the law's own on those episodes; its actions replayed give its returns exactly."""
    from edt_lab.evaluation.rollout import evaluate_batched
    from edt_lab.suite import candidate_laws
    from edt_lab.suite.cli import default_references

    suite = load_suite()
    path = default_references(suite.version)
    assert path is not None, "edt_lab/suite/v1-references.npz is not shipped"
    refs = load_references(path, suite.version)
    assert set(refs) == set(suite.names)
    for name, ref in refs.items():
        scenario = suite.get(name)
        assert list(ref.seeds) == list(scenario.seeds) and len(ref.seeds) >= 20, name
        for planner in (ref.mppi_returns, ref.mppi_base_returns):
            assert np.all(np.isfinite(planner)) and np.all(ref.returns >= planner), name
        for law in candidate_laws(scenario.config):
            _, results = evaluate_batched(
                {"config": scenario.config}, make_policy(law, scenario.config), len(ref.seeds), scenario.first_seed
            )
            returns = np.array([r.ret for r in results])
            assert np.all(ref.returns >= returns), (name, law, float(np.min(ref.returns - returns)))
            if law == scenario.baseline:
                np.testing.assert_allclose(returns, ref.law_returns, rtol=1e-9)
        np.testing.assert_array_equal(replay_returns(scenario.config, ref.seeds[:2], ref.actions[:2]), ref.returns[:2])


def test_the_plots_draw_the_aggregates_they_are_given(tmp_path):
    """The interval plot draws aggregate()'s figures (no second bootstrap); both PNGs are written."""
    from edt_lab.suite.score import aggregate, plot_aggregates

    rng = np.random.default_rng(0)
    scores = {"a": rng.normal(0.5, 0.2, (20, 3)), "b": rng.normal(0.1, 0.2, (20, 3))}
    paths = plot_aggregates(scores, aggregate(scores, reps=200), tmp_path / "b.png", reps=200)
    assert [p.name for p in paths] == ["b.png", "b-intervals.png"] and all(p.stat().st_size > 1000 for p in paths)
    with pytest.raises(KeyError):
        plot_aggregates(scores, {"a": aggregate(scores, reps=200)["a"]}, tmp_path / "c.png", reps=200)


def test_the_aggregates_take_mppis_fewer_episodes_and_an_agent_per_scenario_over_its_own():
    from edt_lab.suite.benchmark import _aggregate

    rng = np.random.default_rng(0)

    def row(n):
        return {"episodes": n, "scores": [list(rng.uniform(-1, 1, n))]}

    blocks = {
        name: {"reference": True, "seeds": [90000, 90019],
               "policies": {"law": row(20), "mppi": row(5), "odd": row(20 if name == "a" else 5),
                            **({"agent": row(20)} if name != "c" else {})}}
        for name in ("a", "b", "c")
    }  # fmt: skip
    blocks["d"] = {"reference": False, "seeds": [90000, 90019], "policies": {"law": {"episodes": 20}}}
    agg = _aggregate(blocks)
    assert agg["scenarios"] == ["a", "b", "c"]
    assert set(agg["methods"]) == {"law", "mppi"}
    assert agg["methods"]["law"]["episodes"] == 20 and agg["methods"]["mppi"]["episodes"] == 5
    assert agg["partial"]["agent"]["scenarios"] == ["a", "b"] and agg["partial"]["agent"]["episodes"] == 20
    assert "odd" not in agg["methods"] and "odd" not in agg["partial"] and "odd" in agg["not_aggregated"]
