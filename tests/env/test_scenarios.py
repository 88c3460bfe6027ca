"""Named scenarios: they build, carry their arguments, and mismatch draws are reproducible."""

from pathlib import Path

import numpy as np
import pytest

from edt_gym import scenarios


@pytest.mark.parametrize("name", list(scenarios.SCENARIOS))
def test_every_scenario_builds_and_steps(name):
    env = scenarios.make(name)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    obs, *_ = env.step(np.zeros(2, np.float32))
    assert np.isfinite(obs).all()
    assert env.unwrapped.task == scenarios.get(name).task == ("track" if name.startswith("track-") else "stabilize")
    assert env.unwrapped.max_current == scenarios.get(name).max_current  # read off the arguments, no env built


def test_scenario_arguments():
    sat = scenarios.make("saturated").unwrapped
    assert sat.max_current == 3.0
    assert sat.random_ranges.theta1 == 0.5 and sat.random_ranges.theta2 == 0.5
    for seed in range(20):
        sat.reset(seed=seed)
        x = sat.state
        assert abs(x[2] - np.pi) <= 0.5 and abs(x[3]) <= 0.5
    assert scenarios.make("coarse").unwrapped.dt == 120.0
    assert scenarios.make("noisy").unwrapped.observation_noise == 0.01
    assert scenarios.make("track-mismatch").unwrapped.param_spread == {"m1": 0.3, "m2": 0.3, "l1": 0.05, "l2": 0.05}
    assert scenarios.make("nominal", dt=60.0).unwrapped.dt == 60.0  # overrides


def test_mismatch_draws_are_reproducible_from_the_seed():
    a, b = scenarios.make("mismatch").unwrapped, scenarios.make("mismatch").unwrapped
    draws = []
    for seed in (3, 4, 3):
        a.reset(seed=seed)
        b.reset(seed=seed)
        assert a.params == b.params
        draws.append(a.params)
    assert draws[0] == draws[2] != draws[1]
    p = draws[1]
    assert 35.0 <= p.m1 <= 65.0 and 35.0 <= p.m2 <= 65.0
    assert 47_500.0 <= p.l1 <= 52_500.0 and p.m0 == 100_000.0


def test_noisy_observations_differ_from_the_state_but_are_seeded():
    env = scenarios.make("noisy")
    o1, i1 = env.reset(seed=1)
    clean = scenarios.make("nominal")
    o0, i0 = clean.reset(seed=1)
    np.testing.assert_array_equal(i1["state"], i0["state"])
    assert 0.001 < np.std(o1 - o0) < 0.05
    o2, _ = env.reset(seed=1)
    np.testing.assert_array_equal(o1, o2)


def test_unknown_scenario():
    with pytest.raises(ValueError, match="unknown scenario 'hard'"):
        scenarios.get("hard")


def test_docs_list_every_scenario_with_its_purpose():
    """docs/scenarios.md's table has a row for every scenario (the README links to it)."""
    page = (Path(__file__).parents[2] / "docs" / "scenarios.md").read_text()
    rows = {line.split("|")[1].strip() for line in page.splitlines() if line.startswith("| `")}
    for name in scenarios.SCENARIOS:
        assert f"`{name}`" in rows, name


# ------------------------------------------------------------------ one Gymnasium id per scenario
def test_every_scenario_has_its_own_versioned_id_in_gymnasiums_form():
    import gymnasium as gym

    assert len(set(scenarios.ENV_IDS.values())) == len(scenarios.SCENARIOS)
    for name, env_id in scenarios.ENV_IDS.items():
        namespace, rest = env_id.split("/")
        assert namespace == "edt_gym" and rest.endswith(f"-v{scenarios.SCENARIO_VERSION}"), env_id
        spec = gym.spec(env_id)  # registered by importing edt_gym
        assert spec.namespace == "edt_gym" and spec.version == scenarios.SCENARIO_VERSION
        assert spec.vector_entry_point is not None
        assert scenarios.get(name).env_id == env_id
    assert scenarios.ENV_IDS["track-realistic-3d"] == "edt_gym/TrackRealistic3D-v0"
    assert scenarios.ENV_IDS["saturated"] == "edt_gym/Saturated-v0"


@pytest.mark.parametrize("name", list(scenarios.SCENARIOS))
def test_the_id_makes_the_scenario_and_check_env_is_clean(name):
    """``gym.make(id)`` is ``scenarios.make(name)`` bit for bit (same config, same steps); Gymnasium's checker is
    silent on it (every warning an error)."""
    import warnings

    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    env_id = scenarios.ENV_IDS[name]
    env = gym.make(env_id)
    assert env.spec.id == env_id
    assert env.unwrapped.config == scenarios.get(name).config
    ref = scenarios.make(name)
    (o1, i1), (o2, i2) = env.reset(seed=7), ref.reset(seed=7)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(i1["state"], i2["state"])
    a = np.array([0.3, -0.2], np.float32)
    for _ in range(3):
        s1, s2 = env.step(a), ref.step(a)
        np.testing.assert_array_equal(s1[0], s2[0])
        assert s1[1:4] == s2[1:4]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(env_id).unwrapped, skip_render_check=True)


def test_an_id_takes_overrides_and_vectorises_natively():
    import gymnasium as gym

    from edt_gym.vector_env import EDTDoublePendulumVectorEnv

    env = gym.make("edt_gym/Saturated-v0", dt=60.0)
    assert env.unwrapped.dt == 60.0 and env.unwrapped.max_current == 3.0
    assert env.unwrapped.config == scenarios.get("saturated").env_config(dt=60.0)
    venv = gym.make_vec("edt_gym/Inclined3D-v0", num_envs=3, vectorization_mode="vector_entry_point")
    assert isinstance(venv, EDTDoublePendulumVectorEnv)
    assert venv.config == scenarios.get("inclined-3d").config
    venv.close()
