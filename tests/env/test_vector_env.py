"""The native vector environment: registration, spaces, bit-for-bit equivalence with the single env, autoreset."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import edt_gym
from edt_gym import scenarios
from edt_gym.vector_env import EDTDoublePendulumVectorEnv

ENV_ID = "EDTDoublePendulum-v0"


def test_make_vec_returns_the_native_vector_env():
    v = gym.make_vec(ENV_ID, num_envs=5, vectorization_mode="vector_entry_point", task="track", dt=60.0)
    assert isinstance(v, EDTDoublePendulumVectorEnv)
    single = gym.make(ENV_ID, task="track")
    assert v.single_observation_space == single.observation_space
    assert v.single_action_space == single.action_space
    assert v.observation_space.shape == (5, 21) and v.action_space.shape == (5, 2)
    assert v.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert v.dt == 60.0 and v.num_envs == 5
    obs, info = v.reset(seed=0)
    assert v.observation_space.contains(obs)
    assert info["state"].shape == (5, 8) and info["_state"].all()


def _compare_with_single(n, kwargs, n_steps, seed, parallel_threshold):
    """Step a vector env and n single envs with the same random actions; compare bit for bit.

    Returns the number of autoresets and the vector env's last ``info`` (shared by test_realistic and
    test_out_of_plane_env: one copy of the comparison)."""
    threads = {"num_threads": 2} if parallel_threshold <= n else {}  # threaded: 2 threads however busy the machine
    v = EDTDoublePendulumVectorEnv(n, parallel_threshold=parallel_threshold, **threads, **kwargs)
    singles = [gym.make(ENV_ID, **kwargs) for _ in range(n)]
    obs, _ = v.reset(seed=seed)
    for i, s in enumerate(singles):
        o, _ = s.reset(seed=seed + i)
        np.testing.assert_array_equal(o, obs[i])
    rng = np.random.default_rng(seed)
    pending = [False] * n
    resets = 0
    for _ in range(n_steps):
        a = rng.uniform(-1.2, 1.2, (n, 2)).astype(np.float32)
        obs, rew, term, trunc, info = v.step(a)
        for i, s in enumerate(singles):
            if pending[i]:  # NEXT_STEP autoreset: this step resets env i, its action is ignored
                o, _ = s.reset()
                r, te, tr = 0.0, False, False
                pending[i] = False
                resets += 1
            else:
                o, r, te, tr, sinfo = s.step(a[i])
                pending[i] = te or tr
                np.testing.assert_array_equal(sinfo["state"], info["state"][i])
            np.testing.assert_array_equal(o, obs[i])
            assert r == rew[i] and te == term[i] and tr == trunc[i]
    return resets, info


@pytest.mark.parametrize("parallel_threshold", [10**9, 1])  # serial and multi-threaded kernels
@pytest.mark.parametrize("scenario", ["nominal", "track-mismatch", "noisy", "track-saturated"])
def test_bit_for_bit_equivalence_with_the_single_env_including_autoreset(scenario, parallel_threshold):
    # 11 environments: one full SIMD block of kernel.LANES and three rows integrated one at a time
    assert edt_gym.physics.kernel.LANES == 8
    kwargs = scenarios.get(scenario).env_kwargs(episode_orbits=0.2)
    resets, _ = _compare_with_single(11, kwargs, 200, seed=17, parallel_threshold=parallel_threshold)
    assert resets >= 11  # every environment went through at least one autoreset


def test_terminations_match_too():
    # starts near the tumbling bound: random currents make some episodes terminate early
    ranges = edt_gym.transition.RandomRanges(theta1=1.5, theta2=1.5, rate=8e-4)
    kwargs = {"random_ranges": ranges, "episode_orbits": 0.5}
    v = EDTDoublePendulumVectorEnv(8, **kwargs)
    v.reset(seed=3)
    seen = False
    rng = np.random.default_rng(0)
    for _ in range(150):
        _, _, term, _, _ = v.step(rng.uniform(-1, 1, (8, 2)))
        seen |= term.any()
    assert seen
    _compare_with_single(8, kwargs, 150, seed=3, parallel_threshold=10**9)


def test_same_step_autoreset_reports_final_obs():
    v = EDTDoublePendulumVectorEnv(2, autoreset_mode="SameStep", episode_orbits=0.05)
    s = gym.make(ENV_ID, episode_orbits=0.05)
    v.reset(seed=5)
    s.reset(seed=5)
    a = np.zeros((2, 2), np.float32)
    for _ in range(v.max_episode_steps):
        obs, _, _, trunc, info = v.step(a)
        so, *_ = s.step(a[0])
    assert trunc.all()
    np.testing.assert_array_equal(info["final_obs"][0], so)
    np.testing.assert_array_equal(obs[0], s.reset()[0])  # already the next episode


def test_disabled_autoreset_freezes_ended_envs():
    v = EDTDoublePendulumVectorEnv(2, autoreset_mode=AutoresetMode.DISABLED, episode_orbits=0.05)
    v.reset(seed=0)
    a = np.zeros((2, 2), np.float32)
    for _ in range(v.max_episode_steps):
        v.step(a)
    frozen = v.state
    _, rew, term, trunc, _ = v.step(a)
    np.testing.assert_array_equal(v.state, frozen)
    assert (rew == 0).all() and not term.any() and not trunc.any()


@pytest.mark.parametrize("bad", [np.full((3, 2), np.nan), np.zeros((2, 2)), np.zeros(6)])
def test_bad_actions_rejected_and_state_intact(bad):
    v = EDTDoublePendulumVectorEnv(3)
    v.reset(seed=0)
    v.step(np.zeros((3, 2)))
    before = v.state
    with pytest.raises(ValueError, match="actions"):
        v.step(bad)
    np.testing.assert_array_equal(v.state, before)


def test_partial_reset_and_seed_list():
    v = EDTDoublePendulumVectorEnv(3)
    obs, _ = v.reset(seed=[7, 8, 9])
    single = gym.make(ENV_ID)
    np.testing.assert_array_equal(obs[1], single.reset(seed=8)[0])
    v.step(np.zeros((3, 2)))
    obs2, _ = v.reset(seed=[None, 20, None], options={"reset_mask": np.array([False, True, False])})
    np.testing.assert_array_equal(obs2[1], single.reset(seed=20)[0])
    assert not np.array_equal(obs2[0], obs[0])  # env 0 was not reset: it moved on
    with pytest.raises(ValueError, match="seed"):
        v.reset(seed=[1, 2])


def test_bad_construction():
    with pytest.raises(ValueError, match="num_envs"):
        EDTDoublePendulumVectorEnv(0)
    with pytest.raises(ValueError, match="dt"):
        EDTDoublePendulumVectorEnv(2, dt=-1.0)
    with pytest.raises(TypeError):
        EDTDoublePendulumVectorEnv(2, gains=3)
    with pytest.raises(ValueError, match="autoreset_mode"):
        EDTDoublePendulumVectorEnv(2, autoreset_mode="sometimes")


def test_render_rgb_array_gives_one_frame_per_env():
    v = EDTDoublePendulumVectorEnv(2, render_mode="rgb_array")
    v.reset(seed=0)
    frames = v.render()
    assert len(frames) == 2 and frames[0].shape == (420, 720, 3)
    v.close()


@pytest.mark.parametrize("prefer", [False, True])
def test_prefer_sleeping_threads_selects_the_workqueue_layer(prefer):
    # OpenMP's spinning workers slowed training beside torch 5x; see edt_gym/vector_env.py
    import os
    import subprocess
    import sys

    code = (
        "import numpy as np, numba, edt_gym.vector_env as ve\n"
        + ("ve.prefer_sleeping_threads()\n" if prefer else "")
        + "v = ve.EDTDoublePendulumVectorEnv(20, parallel_threshold=1); v.reset(seed=0); v.step(np.zeros((20, 2)))\n"
        "print(numba.threading_layer())\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_THREADING_LAYER"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert (out.stdout.strip() == "workqueue") == prefer


# ------------------------------------------------------ reward terms and divergence (seams)
TERMS = ("reward_angle", "reward_rate", "reward_current", "reward_termination")


@pytest.mark.parametrize("task", ["stabilize", "track"])
def test_vector_reward_terms_equal_the_single_envs(task):
    kwargs = {"task": task, "cost_cap": 3.0, "current_cost_weight": 0.5}
    n = 9
    v = EDTDoublePendulumVectorEnv(n, **kwargs)
    singles = [gym.make(ENV_ID, **kwargs) for _ in range(n)]
    v.reset(seed=5)
    for i, s in enumerate(singles):
        s.reset(seed=5 + i)
    actions = np.random.default_rng(5).uniform(-1, 1, (n, 2)).astype(np.float32)
    _, rewards, _, _, info = v.step(actions)
    for name in TERMS:
        assert info[name].shape == (n,) and info[f"_{name}"].all()
    np.testing.assert_allclose(sum(info[k] for k in TERMS), rewards, rtol=1e-12)
    for i, s in enumerate(singles):
        _, r, _, _, si = s.step(actions[i])
        assert r == rewards[i]
        for name in TERMS:
            assert si[name] == info[name][i]


def test_vector_env_reports_divergence_with_finite_outputs():
    n = 10
    v = EDTDoublePendulumVectorEnv(n, initial_state="paper", autoreset_mode="Disabled")
    obs, info = v.reset(seed=0)
    v._config = v._config._replace(max_current=2e5)  # past the validated range (max_current <= 100 A)
    diverged = np.zeros(n, dtype=np.bool_)
    for _ in range(v.max_episode_steps):
        before = v.state
        obs, rewards, terminated, _, info = v.step(np.tile([1.0, 1.0], (n, 1)))
        assert np.isfinite(obs).all() and np.isfinite(rewards).all() and np.isfinite(info["state"]).all()
        now = info["status"] == 4
        np.testing.assert_array_equal(info["state"][now & ~diverged], before[now & ~diverged])
        assert terminated[now & ~diverged].all()
        diverged |= now
        if diverged.all():
            break
    assert diverged.all() and v.observation_space.contains(obs)


def test_any_real_action_layout_reuses_the_one_compiled_kernel():
    """float32, Fortran-order, strided and read-only actions give the same steps and no new kernel signature.

    (Before, each such layout compiled a second copy of the transition on first use: minutes.)
    """
    from edt_gym import transition as task

    ref, v = EDTDoublePendulumVectorEnv(4), EDTDoublePendulumVectorEnv(4)
    ref.reset(seed=5)
    v.reset(seed=5)
    rng = np.random.default_rng(1)
    ref.step(np.zeros((4, 2)))
    v.step(np.zeros((4, 2)))
    compiled = len(task._entries("planar").serial.signatures)
    wide = rng.uniform(-1, 1, (4, 4))
    readonly = rng.uniform(-1, 1, (4, 2))
    readonly.flags.writeable = False
    layouts = [
        rng.uniform(-1, 1, (4, 2)).astype(np.float32),
        np.asfortranarray(rng.uniform(-1, 1, (4, 2))),
        wide[:, ::2],
        readonly,
        rng.integers(-1, 2, (4, 2)),
    ]
    for a in layouts:
        r_ref = ref.step(np.array(a, dtype=np.float64, order="C"))
        r_v = v.step(a)
        for x, y in zip(r_ref[:4], r_v[:4], strict=True):
            np.testing.assert_array_equal(x, y)
    assert len(task._entries("planar").serial.signatures) == compiled


def test_step_before_reset_and_after_close_are_refused():
    from gymnasium.error import ClosedEnvironmentError, ResetNeeded

    v = EDTDoublePendulumVectorEnv(2)
    with pytest.raises(ResetNeeded):
        v.step(np.zeros((2, 2)))
    with pytest.raises(ResetNeeded):  # a partial first reset would leave an environment without a state
        v.reset(seed=0, options={"reset_mask": np.array([True, False])})
    v.reset(seed=0)
    v.step(np.zeros((2, 2)))
    v.close()
    with pytest.raises(ClosedEnvironmentError):
        v.step(np.zeros((2, 2)))
    with pytest.raises(ClosedEnvironmentError):
        v.reset(seed=0)


@pytest.mark.parametrize("bad", [np.array([["a", "b"], ["c", "d"]]), np.array([[True, False], [False, True]])])
def test_non_numeric_actions_are_a_type_error_naming_them(bad):
    v = EDTDoublePendulumVectorEnv(2)
    v.reset(seed=0)
    before = v.state
    with pytest.raises(TypeError, match="actions"):
        v.step(bad)
    np.testing.assert_array_equal(v.state, before)


@pytest.mark.parametrize("name", ["noisy", "realistic"])
def test_a_restored_row_steps_on_bit_for_bit_as_the_one_it_was_taken_from(name):
    """snapshot/restore: plant, time, circuit outputs and the noise generator all carried over."""
    config = scenarios.get(name).config
    a = EDTDoublePendulumVectorEnv(2, config=config)
    a.reset(seed=[7, 8])
    rng = np.random.default_rng(0)
    for _ in range(3):
        a.step(rng.uniform(-0.1, 0.1, (2, 2)))
    snap = a.snapshot(1)
    b = EDTDoublePendulumVectorEnv(3, config=config)
    b.reset(seed=[1, 2, 3])
    b.restore(snap, mask=np.array([True, False, True]))
    moved = 0
    for _ in range(4):
        act = rng.uniform(-0.1, 0.1, 2)
        oa, ra, ta, ua, ia = a.step(np.stack([act, act]))
        ob, rb, tb, ub, ib = b.step(np.stack([act, act, act]))
        for row in (0, 2):
            assert np.array_equal(ob[row], oa[1]) and rb[row] == ra[1] and tb[row] == ta[1] and ub[row] == ua[1]
            assert np.array_equal(ib["state"][row], ia["state"][1])
        moved += not np.array_equal(ob[1], oa[1])
    assert moved == 4  # the row left out kept its own episode
    assert b.params[0] is a.params[1]


def test_snapshot_and_restore_refuse_bad_input():
    env = EDTDoublePendulumVectorEnv(2)
    with pytest.raises(gym.error.ResetNeeded):
        env.snapshot(0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="index"):
        env.snapshot(2)
    with pytest.raises(TypeError, match="snapshot"):
        env.restore("row")
    with pytest.raises(ValueError, match="another config"):
        env.restore(_snap(scenarios.get("saturated").config))
    with pytest.raises(ValueError, match="mask"):
        env.restore(env.snapshot(0), mask=np.ones(3, dtype=bool))


def _snap(config):
    env = EDTDoublePendulumVectorEnv(1, config=config)
    env.reset(seed=0)
    return env.snapshot(0)
