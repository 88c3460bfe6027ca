"""The trajectory-optimisation reference: the env's own returns, never worse than its start, resumable."""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from edt_gym import scenarios
from edt_lab.evaluation.trajopt import EpisodeReturns, check_deterministic, optimise_episode

SHORT = scenarios.get("saturated").env_config(episode_orbits=0.06)  # 15 steps of 30 s


def _env_return(config, seed, actions):
    env = gym.make("EDTDoublePendulum-v0", config=config)
    env.reset(seed=seed)
    ret = 0.0
    for a in actions:
        _, r, terminated, truncated, _ = env.step(a.astype(np.float32))
        ret += r
        if terminated or truncated:
            break
    return ret


def test_batched_returns_equal_the_single_env_stepped_one_by_one():
    rng = np.random.default_rng(0)
    steps = SHORT.max_episode_steps
    batch = rng.uniform(-1, 1, (5, steps, 2)).astype(np.float32).astype(np.float64)
    rets = EpisodeReturns(SHORT, 90000, rows=2)(batch)  # three chunks of rows
    assert rets.shape == (5,)
    for k in range(5):
        assert rets[k] == _env_return(SHORT, 90000, batch[k])


@pytest.mark.parametrize("name", ["saturated", "realistic", "inclined-3d"])
def test_perturbed_returns_from_shared_prefixes_equal_whole_rollouts_bit_for_bit(name):
    """The gradient's 1 + 2 T returns stepped from snapshots == every sequence stepped from the start."""
    config = scenarios.get(name).env_config(episode_orbits=0.06)
    steps = config.max_episode_steps
    rng = np.random.default_rng(1)
    x = rng.uniform(-0.05, 0.05, (steps, 2))  # inside the realistic circuit's bounds
    h = np.where(x.ravel() + 1e-4 <= 1.0, 1e-4, -1e-4)
    objective = EpisodeReturns(config, 90002, rows=7, oracle=True)
    batch = np.repeat(x.ravel()[None], x.size + 1, axis=0)
    batch[np.arange(1, x.size + 1), np.arange(x.size)] += h
    whole = objective(batch.reshape(-1, steps, 2))
    for group in (2, 6, 64):  # one step per group, groups across steps, one group
        assert np.array_equal(objective.perturbed(x, h, group=group), whole)
    assert len(set(whole.tolist())) > 5  # the perturbations change the returns (the circuit bounds clip many)
    with pytest.raises(ValueError, match="group"):
        objective.perturbed(x, h, group=3)
    with pytest.raises(ValueError, match="h must have shape"):
        objective.perturbed(x, h[:-1])


def test_optimisation_improves_a_poor_start_and_never_returns_less_than_it():
    steps = SHORT.max_episode_steps
    start = np.zeros((steps, 2))
    res = optimise_episode(SHORT, 90001, start, iterations=8)
    assert res.start_return == pytest.approx(_env_return(SHORT, 90001, start.astype(np.float32)), abs=0)
    assert res.ret > res.start_return + 1.0  # zero current is far from the best 15-step sequence
    assert np.all(np.abs(res.actions) <= 1.0)
    assert res.ret == EpisodeReturns(SHORT, 90001)(res.actions)[0]  # the return of the sequence it reports
    assert optimise_episode(SHORT, 90001, start, iterations=0).ret == res.start_return


def test_bad_arguments_and_random_plants_are_refused():
    with pytest.raises(ValueError, match="observation_noise"):
        check_deterministic(scenarios.get("noisy").config)
    with pytest.raises(ValueError, match="param_spread"):
        EpisodeReturns(scenarios.get("mismatch").config, 0)
    with pytest.raises(ValueError, match="start must have shape"):
        optimise_episode(SHORT, 0, np.zeros((3, 2)))
    with pytest.raises(ValueError, match="iterations"):
        optimise_episode(SHORT, 0, np.zeros((SHORT.max_episode_steps, 2)), iterations=-1)


def test_reference_script_resumes_without_recomputing(tmp_path, monkeypatch):
    import benchmarks.trajopt_reference as script

    monkeypatch.setattr(script.scenarios, "get", lambda name: type("S", (), {"config": SHORT})())
    calls = []
    real = script.optimise_episode
    monkeypatch.setattr(script, "optimise_episode", lambda *a, **k: calls.append(a[1]) or real(*a, **k))
    mppi = script.make_policy("mppi", SHORT, seed=90000, samples=16, horizon=5)
    first = script.reference_episode("saturated", 90000, mppi, 2, tmp_path)
    again = script.reference_episode("saturated", 90000, mppi, 2, tmp_path)
    assert first == again and calls == [90000]
    (cached,) = Path(tmp_path, "saturated").iterdir()
    assert cached == script.cache_path(tmp_path, "saturated", script.episode_key(SHORT, 90000, mppi, 2))
    with np.load(cached, allow_pickle=False) as f:
        assert f["reference_actions"].shape == (SHORT.max_episode_steps, 2)
        assert float(f["reference"]) >= float(f["mppi"])
