"""Bad and extreme inputs: numpy scalars, physical ranges, explicit reset states, stepping after the end."""

import itertools
import math
import time

import gymnasium as gym
import numpy as np
import pytest

from baselines.decoupling import DecouplingController
from edt_gym.env import EDTDoublePendulumEnv
from edt_gym.physics.params import EDTParams
from edt_gym.physics.validation import real, seed_value
from edt_gym.transition import TUMBLE_RATE, RandomRanges
from edt_gym.wrappers import ResidualWrapper

ENV_ID = "EDTDoublePendulum-v0"
F32 = np.float32


# ------------------------------------------------------------------ validation helper
def test_real_accepts_numpy_scalars_and_names_the_range():
    assert real("x", F32(0.5), gt=0.0) == 0.5
    assert real("x", np.int64(3), ge=0.0, le=3.0) == 3.0
    with pytest.raises(TypeError, match="x must be a real number"):
        real("x", True)
    with pytest.raises(TypeError, match="x must be a real number"):
        real("x", np.bool_(True))
    with pytest.raises(TypeError, match="x"):
        real("x", "1.0")
    with pytest.raises(ValueError, match=r"x must be a finite number in \(0, 600\] s"):
        real("x", 601.0, gt=0.0, le=600.0, unit="s")
    with pytest.raises(ValueError, match="x"):
        real("x", math.nan)


def test_real_admits_infinity_only_when_asked():
    assert real("i", math.inf, gt=0.0, finite=False) == math.inf
    with pytest.raises(ValueError, match=r"i must be a finite number in \(0, inf\)"):
        real("i", math.inf, gt=0.0)
    with pytest.raises(ValueError, match=r"i must be a number in \(0, inf\] A"):
        real("i", -math.inf, gt=0.0, unit="A", finite=False)
    with pytest.raises(ValueError, match="i must be a number"):
        real("i", math.nan, finite=False)


def test_seed_value():
    assert seed_value("seed", np.int64(4)) == 4 and seed_value("seed", None) is None
    with pytest.raises(TypeError, match="seed"):
        seed_value("seed", 1.0)
    with pytest.raises(ValueError, match="non-negative"):
        seed_value("seed", -5)


# --------------------------------------------------------------------- numpy scalars
def test_numpy_scalars_are_accepted_everywhere():
    ranges = RandomRanges(rate=F32(1e-4), theta1=F32(0.3), eccentricity=(F32(0.1), np.float64(0.2)))
    assert isinstance(ranges.rate, float) and ranges.eccentricity == (pytest.approx(0.1), 0.2)
    params = EDTParams(m1=F32(40.0), l1=np.int32(40_000))
    assert params.m1 == 40.0 and type(params.l1) is float
    env = EDTDoublePendulumEnv(
        observation_noise=F32(0.01),
        param_spread={"m1": F32(0.25)},
        random_ranges=ranges,
        params=params,
        dt=np.float64(60.0),
        max_current=F32(3.0),
        episode_orbits=np.int64(1),
        max_substep=F32(5.0),
    )
    assert env.observation_noise == pytest.approx(0.01) and env.param_spread == {"m1": 0.25}
    obs, _ = env.reset(seed=np.int64(3))
    assert np.isfinite(obs).all()
    wrapped = ResidualWrapper(gym.make(ENV_ID), DecouplingController(), scale=F32(0.5))
    assert wrapped.scale == 0.5


@pytest.mark.parametrize(
    ("kwargs", "exc"),
    [
        ({"observation_noise": True}, TypeError),
        ({"param_spread": {"m1": "0.1"}}, TypeError),
        ({"param_spread": {"m1": -0.1}}, ValueError),
        ({"param_spread": {"m1": np.float32(1.0)}}, ValueError),
    ],
)
def test_bad_numbers_still_rejected(kwargs, exc):
    with pytest.raises(exc, match=next(iter(kwargs))):
        EDTDoublePendulumEnv(**kwargs)


# --------------------------------------------------------------------- physical ranges
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"max_current": 2e5}, r"max_current must be a finite number in \(0, 100\] A"),
        ({"dt": 1e20}, r"dt must be a finite number in \(0, 600\] s"),
        ({"episode_orbits": 1e300}, "episode_orbits .* more than 10,000,000 steps"),
        ({"max_substep": 1e-9}, "max_substep .* more than 10,000 RK4 steps"),
        ({"max_substep": 20.0}, r"max_substep must be a finite number in \(0, 10\] s"),
        ({"param_spread": {"m0": 0.9}, "params": EDTParams(m0=1e7)}, r"param_spread\['m0'\].*outside its range"),
        ({"param_spread": {"m1": 0.6, "m2": 0.6}, "params": EDTParams(m2=500.0)}, "param_spread .*m2 / EDTParams.m1"),
    ],
)
def test_out_of_range_construction_fails_fast(kwargs, match):
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=match):
        EDTDoublePendulumEnv(**kwargs)
    assert time.perf_counter() - t0 < 1.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"rate": 0.5}, r"RandomRanges.rate .* \(10 n, the tumbling rate\)"),
        ({"theta2": 1e300}, "RandomRanges.theta2"),
        ({"reference_theta2": 1e300}, "RandomRanges.reference_theta2"),
        ({"reference_theta1": 1.6}, "RandomRanges.reference_theta1 .* tumbling"),
        ({"theta1": 1.6}, "RandomRanges.theta1"),
        ({"perigee_radius": 6.4e6}, "RandomRanges.perigee_radius"),
        ({"perigee_radius": 2e7}, "RandomRanges.perigee_radius"),
        ({"eccentricity": (0.1, 0.5)}, r"RandomRanges.eccentricity\[1\].*escape radius"),
        ({"eccentricity": (0.3, 0.2)}, "low <= high"),
        ({"true_anomaly": (0.0, 1e300)}, r"RandomRanges.true_anomaly\[1\]"),
    ],
)
def test_random_ranges_out_of_range(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RandomRanges(**kwargs)


def test_random_ranges_bad_types():
    with pytest.raises(TypeError, match=r"RandomRanges\.rate"):
        RandomRanges(rate="0.1")
    with pytest.raises(TypeError, match=r"RandomRanges\.eccentricity"):
        RandomRanges(eccentricity=0.2)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"m0": 1e30}, r"EDTParams.m0 must be a finite number in \[1, 1e\+07\]"),
        ({"m1": 1e-30}, "EDTParams.m1"),
        ({"l1": 1e7}, "EDTParams.l1"),
        ({"mu": 1.0}, "EDTParams.mu "),
        ({"mu_m": 1e20}, "EDTParams.mu_m"),
        ({"earth_radius": 1.0}, "EDTParams.earth_radius"),
        ({"m1": 50.0, "m2": 5000.0}, "m2 / EDTParams.m1"),
    ],
)
def test_extreme_params_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        EDTParams(**kwargs)


def test_paper_defaults_and_mismatch_extremes_stay_valid():
    p = EDTParams()
    assert p.as_array().tolist() == [100_000.0, 50.0, 50.0, 50_000.0, 50_000.0, 3.986004418e14, 8.1e15, 6_378_137.0]
    for m1, m2, l1 in itertools.product((35.0, 65.0), (35.0, 65.0), (47_500.0, 52_500.0)):
        EDTParams(m1=m1, m2=m2, l1=l1, l2=l1)
    EDTDoublePendulumEnv(param_spread={"m1": 0.3, "m2": 0.3, "l1": 0.05, "l2": 0.05})
    RandomRanges(theta1=0.5, theta2=0.5)  # the saturated scenario


@pytest.mark.parametrize("task", ["stabilize", "track"])
def test_edges_of_the_allowed_ranges_stay_finite(task):
    # the heaviest allowed actuation and stiffest allowed plant, the coarsest steps, the widest starts
    ranges = RandomRanges(rate=TUMBLE_RATE, theta1=1.57, theta2=math.pi, eccentricity=(0.42, 0.428))
    corners = itertools.product((50.0, 1e7), (50.0, 1e4), (1.0, 20.0), (1.0, 5e5))
    for m0, m1, ratio, length in corners:
        params = EDTParams(m0=m0, m1=m1, m2=min(1e7, m1 * ratio), l1=length, l2=length)
        env = EDTDoublePendulumEnv(task=task, params=params, max_current=100.0, dt=600.0, max_substep=10.0,
                                   random_ranges=ranges)  # fmt: skip
        env.reset(seed=0)
        for k in range(10):
            obs, reward, terminated, truncated, _ = env.step(np.array([1.0, -1.0]) * (-1) ** k)
            assert np.isfinite(obs).all() and math.isfinite(reward), (m0, m1, ratio, length, k)
            if terminated or truncated:
                break


# ------------------------------------------------------------------ explicit reset states
PAPER_STATE = [6.6e6, 0.0, math.pi, 0.2, 0.0, 1.28994e-3, 0.0, 0.0]


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({0: 0.0}, "Rc = 0"),  # the state: Rc = 0 returned NaN with status "crash"
        ({0: 2e7}, "Rc"),
        ({0: 6.42e6}, "a satellite is below the Earth's radius"),  # C above, the lowest satellite below
        ({6: 0.5}, "tether rates"),
        ({7: -TUMBLE_RATE * 1.01}, "tether rates"),
        ({5: 2e-3}, "escape speed"),
        ({2: 1e300}, "angles"),
    ],
)
def test_reset_rejects_states_outside_the_model_and_changes_nothing(change, match):
    env = EDTDoublePendulumEnv()
    env.reset(seed=7)
    env.step(np.array([0.3, -0.2]))
    before, t, draws = env.state, env.t, env.np_random.bit_generator.state
    bad = list(PAPER_STATE)
    for k, v in change.items():
        bad[k] = v
    with pytest.raises(ValueError, match=r"options\['state'\].*" + match):
        env.reset(seed=99, options={"state": bad})
    np.testing.assert_array_equal(env.state, before)
    assert env.t == t and env.np_random.bit_generator.state == draws  # not reseeded
    env.reset(options={"state": PAPER_STATE})
    np.testing.assert_array_equal(env.state, PAPER_STATE)


def test_reset_rejects_a_reference_outside_the_model():
    env = EDTDoublePendulumEnv(task="track")
    with pytest.raises(ValueError, match=r"options\['reference'\]"):
        env.reset(options={"reference": [math.pi, 0.0, 1.0, 0.0]})


def test_reset_rejects_negative_and_float_seeds():
    env = EDTDoublePendulumEnv()
    env.reset(seed=1)
    draws = env.np_random.bit_generator.state
    with pytest.raises(ValueError, match="seed must be None or a non-negative integer"):
        env.reset(seed=-5)
    with pytest.raises(TypeError, match="seed"):
        env.reset(seed=1.5)
    assert env.np_random.bit_generator.state == draws


# ----------------------------------------------------------------- after the episode
def _run_to_end(env):
    while True:
        _, _, terminated, truncated, _ = env.step(np.array([1.0, 1.0]))
        if terminated or truncated:
            return terminated, truncated


@pytest.mark.parametrize("kind", ["terminated", "truncated"])
def test_step_after_the_end_raises_until_reset(kind):
    env = EDTDoublePendulumEnv(initial_state="paper", episode_orbits=0.05)
    if kind == "terminated":
        env.reset(options={"state": [6.6e6, 0.0, math.pi + 1.5, 0.0, 0.0, 1.28994e-3, 5e-3, 0.0]})
    else:
        env.reset()
    terminated, truncated = _run_to_end(env)
    assert (terminated, truncated) == ((True, False) if kind == "terminated" else (False, True))
    with pytest.raises(RuntimeError, match=r"episode has ended .* call reset\(\)"):
        env.step(np.zeros(2))  # before: a positive reward (the terminal lump changed sign)
    env.reset()
    assert np.isfinite(env.step(np.zeros(2))[1])


def test_vector_env_disabled_mode_keeps_ended_envs_at_reward_zero():
    v = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", autoreset_mode="Disabled",
                     episode_orbits=0.05)  # fmt: skip
    v.reset(seed=0)
    ended = np.zeros(2, dtype=bool)
    for _ in range(20):
        _, rewards, terminated, truncated, _ = v.step(np.ones((2, 2), dtype=np.float32))
        assert np.all(rewards[ended] == 0.0) and np.all(rewards <= 0.0)
        ended |= terminated | truncated
    assert ended.all()


# ---------------------------------------------------------------------- vector env
def _vec(n=3, **kwargs):
    return gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)


@pytest.mark.parametrize(
    "mask",
    [
        np.array([0, 2, 1]),
        np.array([1.0, 0.0, 1.0]),
        [True, False, True],
        np.ones(4, dtype=bool),
        np.ones((3, 1), bool),
    ],
)
def test_reset_mask_must_be_a_boolean_array_of_shape_n(mask):
    v = _vec()
    v.reset(seed=0)
    before = v.unwrapped.state
    with pytest.raises(ValueError, match=r"reset_mask'\] must be a boolean numpy array of shape \(3,\)"):
        v.reset(options={"reset_mask": mask})
    np.testing.assert_array_equal(v.unwrapped.state, before)


@pytest.mark.parametrize(
    ("seed", "exc", "match"),
    [
        ([0, 1, 2.5], TypeError, r"seed\[2\]"),
        ([0, 1, -3], ValueError, r"seed\[2\] must be None or a non-negative integer"),
        ([0, 1], ValueError, "list of 3 seeds"),
        (1.0, TypeError, "seed must be None or a non-negative integer, got float"),
        (-5, ValueError, "seed must be None or a non-negative integer"),
        ("7", TypeError, "seed"),
    ],
)
def test_seeds_validated_whole_before_any_reset(seed, exc, match):
    v = _vec()
    v.reset(seed=0)
    v.step(np.zeros((3, 2)))
    before = v.unwrapped.state
    draws = [rng.bit_generator.state for rng in v.unwrapped._rngs]
    with pytest.raises(exc, match=match):
        v.reset(seed=seed)
    np.testing.assert_array_equal(v.unwrapped.state, before)  # environment 0 was not reset either
    assert [rng.bit_generator.state for rng in v.unwrapped._rngs] == draws


def test_numpy_integer_seeds_work_like_ints():
    a, b = _vec(), _vec()
    oa, _ = a.reset(seed=np.int64(5))
    ob, _ = b.reset(seed=[5, np.int32(6), 7])
    np.testing.assert_array_equal(oa, ob)


THREADS_SCRIPT = """
import threading
import numpy as np
from edt_gym.vector_env import EDTDoublePendulumVectorEnv
envs = [EDTDoublePendulumVectorEnv(16, parallel_threshold=1) for _ in range(2)]
outs = [[], []]
def run(env, out):
    env.reset(seed=0)
    for _ in range(200):
        obs = env.step(np.full((16, 2), 0.5))[0]
    out.append(obs)
ts = [threading.Thread(target=run, args=(e, o)) for e, o in zip(envs, outs)]
[t.start() for t in ts]
[t.join() for t in ts]
assert np.array_equal(outs[0][0], outs[1][0])
print("ok")
"""


@pytest.mark.slow
@pytest.mark.parametrize("layer", ["workqueue", "default"])
def test_two_vector_envs_stepped_from_two_threads_do_not_abort(layer):
    import os
    import subprocess
    import sys

    env = {**os.environ, "NUMBA_THREADING_LAYER": layer}
    # before the lock, the workqueue layer aborted the process ("Concurrent access has been detected")
    out = subprocess.run([sys.executable, "-c", THREADS_SCRIPT], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]


def test_thread_policy_fixed_counts_are_validated():
    from edt_gym.vector_env import ThreadPolicy

    with pytest.raises(ValueError, match="num_threads"):
        _vec(num_threads=0)
    with pytest.raises(TypeError, match="num_threads"):
        _vec(num_threads=1.5)
    assert ThreadPolicy(1).count() == 1


def test_thread_policy_auto_leaves_busy_cores_to_other_processes():
    from edt_gym.vector_env import ThreadPolicy

    policy = ThreadPolicy("auto", interval=0.0)
    policy._cpus, policy.max_threads = ["cpu0 ", "cpu1 "], 2
    samples = iter([
        (1.0, 2.0, 1.5),  # over 1 s: 2 CPU-s busy, 1.5 of them ours -> others 0.5 core -> 2 threads
        (2.0, 4.0, 2.2),  # 2 busy, 0.7 ours (two threads sharing with one spinning competitor) -> 1 thread
        (3.0, 6.0, 3.2),  # 2 busy, 1.0 ours -> others 1.0 -> 1 thread
        (4.0, 7.0, 4.1),  # 1 busy, 0.9 ours -> the competitor left -> 2 threads
    ])  # fmt: skip
    policy._sample = (0.0, 0.0, 0.0)
    policy._read = lambda: next(samples)
    assert [policy.count() for _ in range(4)] == [2, 1, 1, 2]
