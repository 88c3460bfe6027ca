"""Decoupling control (paper Eqs. 6-10)."""

import math

import gymnasium as gym
import numpy as np
import pytest

import edt_gym  # noqa: F401
from baselines.decoupling import PAPER_KD, PAPER_KP, DecouplingController
from baselines.policy import ZeroPolicy, solve_decoupling
from edt_gym.observation import decode_observation
from edt_lab.evaluation import evaluate_policy_metrics, paper_claims, run_paper_scenario

ENV_BOUND = 0.01  # rad: final angle error of every sampled-data episode (README, "Baselines")


def second_order_free_response(t, y0, kp, kd):
    """Closed form of y'' + kd y' + kp y = 0, y(0) = y0, y'(0) = 0 (underdamped: kd^2 < 4 kp)."""
    s = -kd / 2
    wd = math.sqrt(kp - kd**2 / 4)
    return y0 * np.exp(s * t) * (np.cos(wd * t) - s / wd * np.sin(wd * t))


@pytest.fixture(scope="module")
def ideal_run():
    return run_paper_scenario("decoupling", orbits=3.0)


@pytest.mark.slow
def test_continuous_time_theta1_stays_at_pi_and_theta2_follows_closed_form(ideal_run):
    r = ideal_run
    assert r.t[-1] >= 3 * 7457.0
    assert np.abs(r.x[:, 2] - np.pi).max() < 1e-9
    closed = second_order_free_response(r.t, 0.2, PAPER_KP, PAPER_KD)
    assert np.abs(r.x[:, 3] - closed).max() < 1e-6
    # theta2 actually moved through the transient (the comparison is not vacuous)
    assert r.x[:, 3].min() < -0.01


def test_paper_claims_hold_as_measured_numbers(ideal_run):
    c = paper_claims("decoupling", ideal_run.t, ideal_run.x, ideal_run.u, None)
    assert 9.0 < max(c["peak_I1"], c["peak_I2"]) < 11.0  # "near or below 10 A"
    assert c["opposite_sign_fraction"] > 0.9  # "almost always opposite"
    assert 0.5 < c["theta2_settling_orbits"] < 1.5  # "settles in about one orbit"
    assert c["late_current_rms"] > 0.5  # keeps oscillating after convergence (elliptic orbit)
    assert c["theta1_max_deviation"] < 1e-9


def test_saturation_limits_the_command():
    ctrl = DecouplingController(max_current=3.0)
    rng = np.random.default_rng(0)
    x = np.tile([6.6e6, 0, np.pi, 0.2, 0, 1.29e-3, 0, 0], (50, 1))
    x[:, 2] += rng.uniform(-0.8, 0.8, 50)
    x[:, 3] += rng.uniform(-0.8, 0.8, 50)
    u = ctrl.currents(x)
    assert np.abs(u).max() <= 3.0
    assert np.abs(ctrl.unsaturated_currents(x)).max() > 3.0


def test_predict_single_and_batched_equals_physical_api_on_decoded_states():
    env = gym.make("EDTDoublePendulum-v0", max_current=5.0)
    ctrl = DecouplingController(max_current=5.0)
    obs = np.stack([env.reset(seed=s)[0] for s in range(6)])
    actions, state = ctrl.predict(obs)
    assert state is None and actions.shape == (6, 2) and actions.dtype == np.float32
    expected = ctrl.currents(decode_observation(obs).state) / 5.0
    np.testing.assert_allclose(actions, expected, rtol=1e-6, atol=1e-7)
    for i in range(6):
        single, _ = ctrl.predict(obs[i])
        assert single.shape == (2,)
        np.testing.assert_allclose(single, actions[i], rtol=1e-6, atol=1e-7)


@pytest.mark.slow
def test_sampled_data_in_env_stabilises_random_starts_and_beats_zero():
    def factory():
        return gym.make("EDTDoublePendulum-v0", task="stabilize")

    summary, results = evaluate_policy_metrics(factory, DecouplingController(), episodes=8, seed=1000)
    zero, _ = evaluate_policy_metrics(factory, ZeroPolicy(), episodes=8, seed=1000)
    assert all(r.final_error < ENV_BOUND and not r.terminated for r in results)
    assert summary["mean_return"] > zero["mean_return"]
    assert summary["success_rate"] == 1.0


def test_singular_matrix_falls_back_to_least_squares():
    b = np.array([[[1.0, 2.0], [2.0, 4.0]], [[2.0, 0.0], [0.0, 1.0]]])
    rhs = np.array([[1.0, 2.0], [2.0, 3.0]])
    u, n_bad = solve_decoupling(b, rhs, cond_limit=1e6)
    assert n_bad == 1
    np.testing.assert_allclose(u[1], [1.0, 3.0])
    np.testing.assert_allclose(b[0] @ u[0], rhs[0], atol=1e-12)  # consistent system: exact least squares
    np.testing.assert_allclose(u[0], np.linalg.pinv(b[0]) @ rhs[0])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"kp": -1.0}, "kp"),
        ({"kd": (1.0, 2.0, 3.0)}, "kd"),
        ({"max_current": 0.0}, "max_current"),
        ({"max_current": math.inf}, "action_scale"),
        ({"cond_limit": 0.5}, "cond_limit"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DecouplingController(**kwargs)


def test_numpy_scalars_are_accepted_and_a_non_number_current_is_a_type_error():
    a = DecouplingController(max_current=np.float32(3.0), kp=np.float64(1.0))
    b = DecouplingController(max_current=3.0, kp=1.0)
    assert a.max_current == 3.0 and type(a.max_current) is float
    x = np.array([1.0, 0.0, np.pi + 0.2, 0.1, 0.0, 0.0, 1e-4, 0.0])
    np.testing.assert_array_equal(a.currents(x), b.currents(x))
    for bad in ("3", None, True):
        with pytest.raises(TypeError, match="max_current"):
            DecouplingController(max_current=bad)
    with pytest.raises(TypeError, match="action_scale"):
        DecouplingController(max_current=3.0, action_scale="3")


def test_the_paper_law_of_each_task():
    from baselines.registry import POLICIES, paper_law_name

    assert paper_law_name("stabilize") == "decoupling" and paper_law_name("track") == "model-following"
    assert POLICIES[paper_law_name("track")].needs_reference and not POLICIES["decoupling"].needs_reference
    with pytest.raises(ValueError, match="task must be"):
        paper_law_name("hover")
