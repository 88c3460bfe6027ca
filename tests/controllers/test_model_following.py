"""Model-following decoupling control (paper Eqs. 11-26)."""

import gymnasium as gym
import numpy as np
import pytest
from test_decoupling import ENV_BOUND, second_order_free_response

import edt_gym  # noqa: F401
from baselines.model_following import PAPER_KD, PAPER_KP, ModelFollowingController
from baselines.policy import ZeroPolicy
from edt_gym.observation import decode_observation
from edt_gym.physics.model import wrap_angle
from edt_lab.evaluation import evaluate_policy_metrics, paper_claims, run_paper_scenario


@pytest.fixture(scope="module")
def ideal_run():
    return run_paper_scenario("model-following", orbits=3.0)


@pytest.mark.slow
def test_error_follows_closed_form(ideal_run):
    r = ideal_run
    e = wrap_angle(r.xm[:, :2] - r.x[:, 2:4])
    e0 = e[0]
    np.testing.assert_allclose(e0, [np.pi + 0.1 - 0.9 * np.pi, -0.2])
    closed = np.column_stack([second_order_free_response(r.t, e0[k], PAPER_KP, PAPER_KD) for k in range(2)])
    assert np.abs(e - closed).max() < 1e-6
    # the reference itself librates (the plant tracks a moving target)
    assert np.ptp(r.xm[:, 0]) > 0.15


def test_paper_claims_hold_as_measured_numbers(ideal_run):
    c = paper_claims("model-following", ideal_run.t, ideal_run.x, ideal_run.u, ideal_run.xm)
    assert 0.6 < c["error_settling_orbits"] < 1.5  # "converge in about one orbit"
    assert 5.0 < max(c["peak_I1"], c["peak_I2"]) < 11.0  # "currents of similar size"
    assert c["opposite_sign_fraction"] > 0.85


def test_reference_input_enters_through_qm():
    ctrl = ModelFollowingController(max_current=1e9, action_scale=10.0)
    x = np.array([6.6e6, 0, 0.9 * np.pi, 0.2, 0, 1.29e-3, 0, 0])
    xm = np.array([np.pi + 0.1, 0, 0, 0])
    um = np.array([1.5, -0.7])
    base = ctrl.unsaturated_currents(x, xm)
    with_um = ctrl.unsaturated_currents(x, xm, um=um)
    _, gp = ctrl.model.affine(x)
    _, gm = ctrl.model.reference_affine(xm)
    np.testing.assert_allclose(with_um - base, np.linalg.solve(gp[2:4], gm @ um), rtol=1e-9)


def test_predict_single_and_batched_equals_physical_api_on_decoded_states():
    env = gym.make("EDTDoublePendulum-v0", task="track")
    ctrl = ModelFollowingController()
    obs = np.stack([env.reset(seed=s)[0] for s in range(5)])
    actions, _ = ctrl.predict(obs)
    dec = decode_observation(obs)
    np.testing.assert_allclose(actions, ctrl.currents(dec.state, dec.reference) / 10.0, rtol=1e-6, atol=1e-7)
    for i in range(5):
        np.testing.assert_allclose(ctrl.predict(obs[i])[0], actions[i], rtol=1e-6, atol=1e-7)
    with pytest.raises(ValueError, match="track"):
        ctrl.predict(obs[0][:11])


@pytest.mark.slow
def test_sampled_data_in_env_tracks_from_random_starts_and_beats_zero():
    def factory():
        return gym.make("EDTDoublePendulum-v0", task="track")

    summary, results = evaluate_policy_metrics(factory, ModelFollowingController(), episodes=8, seed=2000)
    zero, _ = evaluate_policy_metrics(factory, ZeroPolicy(), episodes=8, seed=2000)
    assert all(r.final_error < ENV_BOUND and not r.terminated for r in results)
    assert summary["mean_return"] > zero["mean_return"]
