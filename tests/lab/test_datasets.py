"""The offline-RL datasets (edt_lab.datasets, benchmarks/build_datasets.py) in Minari's format.

Small datasets on ``coarse`` (125 steps an episode) under a temporary ``MINARI_DATASETS_PATH``: they load with
``minari.load_dataset``, each episode replayed through the environment from its seed with its recorded actions
gives its observations and rewards exactly, their ids, ``eval_env`` and reference scores are the suite's, and
the builder skips a complete dataset, rebuilds a partial one and refuses bad input in one line.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

minari = pytest.importorskip("minari")

from edt_gym import scenarios  # noqa: E402
from edt_lab import datasets  # noqa: E402
from edt_lab.seeds import HELD_OUT_SEED, VALIDATION_EPISODES, VALIDATION_SEED  # noqa: E402
from edt_lab.suite import SuiteScenario, load_suite  # noqa: E402
from edt_lab.suite.reference import ScenarioReference, policy_actions, replay_returns, save_references  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
BUILDER = ROOT / "benchmarks" / "build_datasets.py"


def _fake_reference(scenario: SuiteScenario, gain: float = 1.0) -> ScenarioReference:
    """A reference file's entry for ``scenario``: the baseline law's own actions and returns, the "reference"
    returns ``gain`` above the law's (data only: nothing here checks the reference's returns by replay)."""
    from baselines.registry import make_policy

    seeds = np.array(list(scenario.seeds), dtype=np.int64)
    actions = np.stack(
        [policy_actions(scenario.config, int(s), make_policy(scenario.baseline, scenario.config)) for s in seeds]
    )
    law = replay_returns(scenario.config, seeds, actions)
    return _reference(scenario.name, seeds, actions, law + gain, law)


def _reference(name, seeds, actions, returns, law_returns) -> ScenarioReference:
    """A ScenarioReference by keyword (with MPPI's returns not run, nan, where the class records them)."""
    fields = ScenarioReference.__dataclass_fields__
    extra = {k: np.full(len(seeds), np.nan) for k in ("mppi_returns", "mppi_base_returns") if k in fields}
    return ScenarioReference(name=name, seeds=seeds, actions=actions, returns=returns, law_returns=law_returns, **extra)


@pytest.fixture(scope="module")
def toy() -> tuple[SuiteScenario, ScenarioReference]:
    """``coarse`` with two held-out episodes, and a reference 1 above its law on each."""
    real = load_suite().get("coarse")
    scenario = SuiteScenario(real.name, real.env_id, real.tier, real.baseline, HELD_OUT_SEED, 2)
    return scenario, _fake_reference(scenario)


@pytest.fixture(scope="module")
def built(tmp_path_factory, toy):
    """A random (2 episodes) and a medium (1 episode) dataset of the toy scenario, built by the library."""
    scenario, reference = toy
    root = tmp_path_factory.mktemp("minari")
    scores = datasets.ref_scores(scenario, reference)
    for policy, episodes in (("random", 2), ("medium", 1)):
        status = datasets.build_dataset(
            scenario, policy, episodes, root, scores, reference=reference, models=ROOT / "models"
        )
        assert status == "built"
    return root, scores


def _load(root: Path, did: str, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return minari.load_dataset(did)


def test_ids_seeds_and_policies_are_as_documented():
    assert datasets.dataset_id("saturated", "expert") == "edt-gym/saturated/expert-v0"
    from minari.dataset.minari_dataset import parse_dataset_id

    assert parse_dataset_id(datasets.dataset_id("inclined-3d", "random")) == ("edt-gym/inclined-3d", "random", 0)
    with pytest.raises(ValueError, match="policy must be one of expert, medium, random"):
        datasets.dataset_id("saturated", "mppi")
    seeds = datasets.dataset_seeds(datasets.MAX_EPISODES)
    validation = range(VALIDATION_SEED, VALIDATION_SEED + VALIDATION_EPISODES)
    for s in load_suite().scenarios:  # never a held-out scoring seed nor a validation seed
        assert not set(seeds) & set(s.seeds) and not set(seeds) & set(validation)
    for bad in (0, -1, datasets.MAX_EPISODES + 1, 2.0, True):
        with pytest.raises(ValueError, match="episodes must be a whole number"):
            datasets.dataset_seeds(bad)
    for name, agent in datasets.MEDIUM_AGENTS.items():  # the shipped agent of each scenario
        assert datasets.medium_agent(name, ROOT / "models").name == agent
    with pytest.raises(ValueError, match="no shipped agent"):
        datasets.medium_agent("track-realistic-3d", ROOT / "models")


def test_the_reference_scores_are_the_law_and_the_reference_on_the_held_out_episodes(toy, built):
    scenario, reference = toy
    _, scores = built
    law = reference.law_returns  # the law's returns replayed, as the suite's reference file holds them
    assert scores.min_score == pytest.approx(float(np.mean(law)), rel=1e-12)
    assert scores.max_score == pytest.approx(float(np.mean(law)) + 1.0, rel=1e-12)
    assert scores.max_source == "reference" and scores.law == scenario.baseline == "constrained-decoupling"
    assert scores.seeds == (HELD_OUT_SEED, HELD_OUT_SEED + 1)
    stale = _reference(
        reference.name, reference.seeds, reference.actions, reference.returns + 1, reference.law_returns + 0.5
    )
    with pytest.raises(ValueError, match="stale reference file"):
        datasets.ref_scores(scenario, stale)
    with pytest.raises(ValueError, match="no headroom"):
        datasets.RefScores("coarse", "decoupling", (90000, 90019), -10.0, -10.0, "mppi", {"law": -10.0, "mppi": -10.0})
    with pytest.raises(ValueError, match=r"mppi_episodes must be a whole number in 1\.\.2"):
        datasets.ref_scores(scenario, None, mppi_episodes=3)


def test_a_built_dataset_loads_with_minari_and_holds_what_its_metadata_says(built, toy, monkeypatch):
    root, scores = built
    for policy, episodes in (("random", 2), ("medium", 1)):
        did = f"edt-gym/coarse/{policy}-v0"
        ds = _load(root, did, monkeypatch)
        meta = ds.storage.metadata
        assert ds.id == did and ds.total_episodes == episodes and ds.total_steps == 125 * episodes
        assert json.loads(meta["eval_env_spec"])["id"] == "edt_gym/Coarse-v0" == scenarios.ENV_IDS["coarse"]
        assert ds.recover_environment(eval_env=True).spec.id == "edt_gym/Coarse-v0"
        assert ds.env_spec.id == "edt_gym/Coarse-v0"
        assert meta["ref_min_score"] == scores.min_score and meta["ref_max_score"] == scores.max_score
        assert meta["author"] == {"edt-gym developers"} and meta["code_permalink"] == "benchmarks/build_datasets.py"
        assert meta["data_format"] == "arrow"
        text = meta["description"]
        assert f"seeds 10000-{10000 + episodes - 1}" in text and "held-out scoring seeds (90000-90001)" in text
        assert "ref_min_score" in text and "the suite's reference" in text and "constrained-decoupling" in text
        assert datasets.episode_seeds(ds) == list(range(10000, 10000 + episodes))
        assert minari.get_normalized_score(ds, np.array([scores.max_score]))[0] == pytest.approx(1.0)
    assert "'random'" in _load(root, "edt-gym/coarse/random-v0", monkeypatch).storage.metadata["algorithm_name"]
    assert (
        "residual-decoupling-coarse.zip"
        in _load(root, "edt-gym/coarse/medium-v0", monkeypatch).storage.metadata["algorithm_name"]
    )


def test_an_episode_replayed_from_its_seed_and_actions_gives_its_observations_and_rewards_exactly(built, monkeypatch):
    root, _ = built
    for policy in ("random", "medium"):
        ds = _load(root, f"edt-gym/coarse/{policy}-v0", monkeypatch)
        for episode, seed in zip(ds.iterate_episodes(), datasets.episode_seeds(ds), strict=True):
            assert episode.actions.dtype == np.float32 and np.all(np.abs(episode.actions) <= 1)
            assert episode.observations.shape == (126, 11) and episode.rewards.dtype == np.float64
            again = datasets.replay_episode("edt_gym/Coarse-v0", seed, episode.actions)
            for key in ("observations", "rewards", "terminations", "truncations"):
                assert np.array_equal(again[key], getattr(episode, key)), (policy, seed, key)
            assert episode.truncations[-1] and not episode.terminations.any()


def test_random_episodes_differ_and_a_dataset_is_the_same_when_rebuilt(built, toy, tmp_path, monkeypatch):
    root, scores = built
    scenario, reference = toy
    ds = _load(root, "edt-gym/coarse/random-v0", monkeypatch)
    a, b = list(ds.iterate_episodes())
    assert not np.array_equal(a.actions, b.actions)
    assert datasets.build_dataset(scenario, "random", 2, tmp_path, scores, reference=reference) == "built"
    again = list(_load(tmp_path, "edt-gym/coarse/random-v0", monkeypatch).iterate_episodes())
    assert all(np.array_equal(x.actions, y.actions) for x, y in zip(again, (a, b), strict=True))


def test_the_library_skips_a_complete_dataset_rebuilds_a_partial_one_and_never_replaces_another(toy, tmp_path):
    scenario, reference = toy
    scores = datasets.ref_scores(scenario, reference)
    calls = []

    def lazy():
        calls.append(1)
        return scores

    build = lambda n, **kw: datasets.build_dataset(scenario, "random", n, tmp_path, lazy, reference=reference, **kw)  # noqa: E731
    assert build(1) == "built" and len(calls) == 1
    record = tmp_path / "edt-gym" / "coarse" / "random-v0" / datasets.BUILD_RECORD
    stamp = record.stat().st_mtime_ns
    assert build(1) == "skipped" and len(calls) == 1 and record.stat().st_mtime_ns == stamp  # no work at all
    with pytest.raises(ValueError, match="built with other settings"):
        build(2)
    record.unlink()  # an interrupted build: the record is written last
    assert build(1) == "rebuilt"
    assert build(2, overwrite=True) == "rebuilt"
    assert json.loads(record.read_text())["episodes"] == 2


def _builder():
    spec = importlib.util.spec_from_file_location("build_datasets", BUILDER)
    module = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(BUILDER.parent))
    try:
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(BUILDER.parent))
    return module


@pytest.fixture(scope="module")
def suite_reference(tmp_path_factory) -> Path:
    """A reference file of the shipped suite covering ``coarse`` (its 20 held-out episodes; the law + 1)."""
    path = tmp_path_factory.mktemp("refs") / "refs.npz"
    save_references(path, 1, {"coarse": _fake_reference(load_suite().get("coarse"))})
    return path


def test_the_builder_writes_then_skips_a_complete_dataset(tmp_path, suite_reference, capsys, monkeypatch):
    main = _builder().main
    argv = ["--out", str(tmp_path), "--scenarios", "coarse", "--policies", "random", "--episodes", "1"]
    assert main([*argv, "--references", str(suite_reference)]) == 0
    assert "edt-gym/coarse/random-v0: built" in capsys.readouterr().out
    assert main([*argv, "--references", str(suite_reference)]) == 0
    assert "edt-gym/coarse/random-v0: skipped" in capsys.readouterr().out
    ds = _load(tmp_path, "edt-gym/coarse/random-v0", monkeypatch)
    law = load_suite().get("coarse")
    assert "held-out scoring seeds (90000-90019)" in ds.storage.metadata["description"]
    assert ds.storage.metadata["ref_max_score"] > ds.storage.metadata["ref_min_score"]
    assert law.baseline in ds.storage.metadata["description"]
    cached = list((tmp_path / ".edt-gym-ref-scores").glob("coarse-*.json"))
    assert len(cached) == 1  # the scenario's reference scores, kept for its other datasets
    with pytest.raises(SystemExit) as e:  # the same dataset with other settings, without --overwrite
        main(["--out", str(tmp_path), "--scenarios", "coarse", "--policies", "random", "--episodes", "2",
              "--references", str(suite_reference)])  # fmt: skip
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "built with other settings" in err


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--episodes", "0"], "--episodes"),
        (["--episodes", "1001"], "at most 1000"),
        (["--episodes", "9" * 30], "--episodes"),
        (["--scenarios", "nominal"], "invalid choice: 'nominal'"),
        (["--policies", "mppi"], "invalid choice: 'mppi'"),
        (["--ref-mppi-episodes", "21"], "at most 20"),
        (["--scenarios", "track-realistic-3d"], "no shipped agent"),
        (["--models", "{tmp}/none"], "--models"),
        (["--references", "{tmp}/none.npz"], "no reference file"),
        (["--references", "{tmp}/bad.npz"], "not a readable reference file"),
        (["--references", "{tmp}/bad.npz", "--no-references"], "exclude each other"),
        (["--out", "{tmp}/file"], "is not a folder"),
        (["--out", "/proc/datasets"], "system folder"),
    ],
)
def test_the_builder_refuses_bad_input_in_one_line(tmp_path, args, needle, capsys):
    (tmp_path / "file").write_text("x")
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    argv = ["--out", str(tmp_path / "out"), *[a.replace("{tmp}", str(tmp_path)) for a in args]]
    with pytest.raises(SystemExit) as e:
        _builder().main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("build_datasets.py: error:") and "\n" not in err and needle in err, err
    assert not (tmp_path / "out").exists()  # nothing written


def test_the_builder_refuses_bad_input_in_one_line_as_a_user_runs_it(tmp_path):
    run = subprocess.run(
        [sys.executable, str(BUILDER), "--out", str(tmp_path), "--episodes", "-3"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert run.returncode == 2 and run.stdout == ""
    assert run.stderr.count("\n") == 1 and "--episodes" in run.stderr and "Traceback" not in run.stderr


@pytest.mark.slow  # MPPI on two held-out and one dataset episode of coarse: ~1-2 min
def test_without_a_reference_the_max_score_is_the_best_of_mppi_and_the_agent_and_the_expert_replays_exactly(
    toy, tmp_path, monkeypatch
):
    scenario, reference = toy
    scores = datasets.ref_scores(scenario, None, models=ROOT / "models")
    assert scores.min_score == pytest.approx(float(np.mean(reference.law_returns)), rel=1e-12)  # the law, 2 episodes
    assert set(scores.candidates) == {"law", "mppi", "agent"} and scores.candidates["law"] == scores.min_score
    assert scores.max_source == max(("mppi", "agent"), key=scores.candidates.get)
    assert scores.max_score == scores.candidates[scores.max_source] > scores.min_score
    assert datasets.build_dataset(scenario, "expert", 1, tmp_path, scores) == "built"
    ds = _load(tmp_path, "edt-gym/coarse/expert-v0", monkeypatch)
    meta = ds.storage.metadata
    assert "MPPI" in meta["algorithm_name"] and "no reference file covered" in meta["description"]
    assert f"chosen: {scores.max_source}" in meta["description"]
    (episode,) = list(ds.iterate_episodes())
    again = datasets.replay_episode("edt_gym/Coarse-v0", 10000, episode.actions)
    assert np.array_equal(again["observations"], episode.observations)
    assert np.array_equal(again["rewards"], episode.rewards)


@pytest.mark.parametrize("name", list(scenarios.ENV_IDS))
def test_every_scenarios_gymnasium_spec_read_back_from_json_makes_the_scenario(name):
    """What a dataset stores (``EnvSpec.to_json``: the field, ranges, ... as JSON objects) makes the same env again:
    ``MinariDataset.recover_environment`` of ``saturated`` or the 3-D scenarios was a TypeError."""
    import gymnasium as gym
    from gymnasium.envs.registration import EnvSpec

    spec = EnvSpec.from_json(gym.spec(scenarios.ENV_IDS[name]).to_json())
    env = gym.make(spec)
    assert env.unwrapped.config == scenarios.get(name).config
    env.close()


def test_where_the_shipped_reference_file_covers_a_scenario_its_mean_is_the_max_score():
    from edt_lab.suite.reference import load_references

    path = ROOT / "edt_lab" / "suite" / "v1-references.npz"
    refs = load_references(path, 1) if path.is_file() else {}
    if "coarse" not in refs:
        pytest.skip("the shipped reference file does not cover coarse")
    scenario = load_suite().get("coarse")
    scores = datasets.ref_scores(scenario, refs["coarse"])
    assert scores.max_source == "reference" and scores.seeds == (90000, 90019)
    assert scores.min_score == pytest.approx(float(np.mean(refs["coarse"].law_returns)), rel=1e-9)
    assert scores.max_score == float(np.mean(refs["coarse"].returns))
