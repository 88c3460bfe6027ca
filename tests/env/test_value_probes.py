"""Issue 27's probe rows "accepted values that fail or mislead later": each is refused at construction, naming the
argument, or works; messages stay one short line.  Each test fails on 46ce1fa (the value was accepted and failed
later, or the message named nothing / echoed the whole value)."""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import pytest

from baselines.registry import make_policy
from edt_gym import scenarios
from edt_gym.config import COST_CAP_RANGE, ERROR_SCALE_RANGE, MAX_CURRENT_COST_WEIGHT, EnvConfig
from edt_gym.env import EDTDoublePendulumEnv
from edt_gym.physics.model import MAX_TIME, EDTModel
from edt_gym.physics.params import MAX_FIELD_ANGLE, Field
from edt_gym.physics.simulate import simulate
from edt_gym.physics.validation import real, short_repr
from edt_lab._cli import UserError, json_loads, parse_key_values, positive_int

SCALES = ("angle_error_scale", "rate_error_scale", "roll_error_scale", "roll_rate_error_scale")
MAX_MESSAGE = 600  # characters: one line, whatever the size of the value


# ------------------------------------------------------------------ the reward's weights
@pytest.mark.parametrize("name", SCALES)
@pytest.mark.parametrize("value", [1e-200, 1e-160, 1e200, 1e300])
def test_reward_scales_that_divide_by_zero_or_overflow_are_refused(name, value):
    """1e-200 made the squared scale 0: ZeroDivisionError at the first step (1e200: inf / inf = NaN possible)."""
    with pytest.raises(ValueError, match=f"^{name} must be a finite number in \\[1e-06, 1e\\+06\\]"):
        EnvConfig(**{name: value})


@pytest.mark.parametrize(("name", "value"), [("current_cost_weight", 1e308), ("cost_cap", 1e308), ("cost_cap", 1e-320)])
def test_reward_weights_out_of_range_are_refused(name, value):
    """cost_cap = 1e308 at dt = 600 s made the termination's lump -inf; a weight of 1e308 an infinite term."""
    with pytest.raises(ValueError, match=f"^{name} must be a finite number in"):
        EnvConfig(**{name: value})


@pytest.mark.parametrize("corner", ["low", "high"])
def test_the_reward_is_finite_at_the_bounds(corner):
    lo, hi = ERROR_SCALE_RANGE
    scale = lo if corner == "low" else hi
    kwargs = {
        "angle_error_scale": scale,
        "rate_error_scale": scale,
        "current_cost_weight": MAX_CURRENT_COST_WEIGHT if corner == "high" else 0.0,
        "cost_cap": COST_CAP_RANGE[1] if corner == "high" else COST_CAP_RANGE[0],
        "dt": 600.0,
        "episode_orbits": 20.0,
    }
    env = EDTDoublePendulumEnv(**kwargs)
    env.reset(seed=1)
    total = 0.0
    for _ in range(30):
        _, reward, terminated, truncated, info = env.step(np.ones(2, dtype=np.float32))
        total += reward
        assert math.isfinite(reward) and all(math.isfinite(info[k]) for k in ("reward_angle", "reward_rate"))
        if terminated or truncated:
            break
    assert math.isfinite(total) and abs(total) < np.finfo(np.float32).max
    env.close()


# ------------------------------------------------------------------ field angles
@pytest.mark.parametrize("name", ["node", "perigee_argument", "pole_phase"])
def test_field_angles_beyond_100_turns_are_refused(name):
    with pytest.raises(ValueError, match=f"^Field.{name} must be in \\[-200 pi, 200 pi\\] rad"):
        Field(**{name: 1.7e308})
    assert getattr(Field(**{name: -MAX_FIELD_ANGLE}), name) == -MAX_FIELD_ANGLE


def test_field_angles_whose_difference_overflows_no_longer_reach_gym_make():
    """pole_phase = 1.7e308 and node = -1.7e308 made pole_phase - node inf: "math domain error" at gym.make."""
    with pytest.raises(ValueError, match=r"Field\.node"):
        EnvConfig(field=Field(inclination=0.5, tilt=0.2, node=-1.7e308, pole_phase=1.7e308))


# ------------------------------------------------------------------ EDTModel's float arguments
@pytest.mark.parametrize("out_of_plane", [False, True])
@pytest.mark.parametrize("t", [1e308, -1e300, 2 * MAX_TIME, math.nan])
def test_model_times_beyond_the_range_are_refused(out_of_plane, t):
    """t = 1e308 returned NaN bounds and EMFs silently on the 3-D plant."""
    model = EDTModel(field=scenarios.INCLINED_FIELD, out_of_plane=out_of_plane)
    x = np.zeros(model.state_size)
    x[0], x[2] = 7.0e6, math.pi
    for call in (lambda: model.current_bounds(x, t, 10.0), lambda: model.emf(x, t), lambda: model.affine(x, t)):
        with pytest.raises(ValueError, match=r"^t must be finite and within \+-1e\+12 s"):
            call()
    with pytest.raises(ValueError, match=r"^t must be finite"):
        model.field_factor(t)
    lo, hi = model.current_bounds(x, MAX_TIME, 10.0)
    assert np.isfinite(model.emf(x, MAX_TIME)).all() and np.isfinite(lo).all() and np.isfinite(hi).all()


def test_model_states_must_be_finite_and_results_are_never_nan():
    model = EDTModel()
    x = np.array([7.0e6, 0.0, math.pi, 0.0, 0.0, 1e-3, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"^x must be finite"):
        model.affine(np.where(np.arange(8) == 3, np.nan, x))
    with pytest.raises(ValueError, match=r"^EDTModel\.affine: the arguments give a non-finite result"):
        model.affine(np.where(np.arange(8) == 0, 0.0, x))  # Rc = 0
    with pytest.raises(ValueError, match="reference_radius must be a finite number"):
        EDTModel(reference_radius=1e308)


# ------------------------------------------------------------------ simulate()
def test_simulate_runs_the_out_of_plane_model():
    model = EDTModel(out_of_plane=True)
    x0 = np.zeros(12)
    x0[0], x0[2], x0[5] = 7.0e6, math.pi, math.sqrt(model.params.mu / 7.0e6**3)
    res = simulate(model, x0, 60.0, lambda t, x: np.zeros(2), step=10.0, sample_interval=30.0)
    assert res.x.shape == (3, 12) and np.isfinite(res.x).all()


def test_simulate_errors_are_one_short_line():
    """A 3-D state in a planar call dumped the whole array (and the 3-D model was refused)."""
    with pytest.raises(ValueError) as err:
        simulate(EDTModel(), np.zeros(5000), 10.0, lambda t, x: np.zeros(2))
    assert str(err.value) == "x0 must be a finite vector of shape (8,), got shape (5000,)"
    with pytest.raises(ValueError, match="more than 10,000,000"):
        simulate(EDTModel(), np.zeros(8), 1e11, lambda t, x: np.zeros(2), step=1.0)


# ------------------------------------------------------------------ laws' options
@pytest.mark.parametrize(
    ("name", "scenario", "option", "value"),
    [
        ("allocation-3d", "inclined-3d", "roll_weight", 1e308),
        ("allocation-3d", "inclined-3d", "roll_kp", 1e200),
        ("allocation-3d", "inclined-3d", "cond_limit", 1e300),
        ("constrained-decoupling", "realistic", "kp", 1e200),
        ("constrained-model-following", "track-realistic", "kd", 1e308),
    ],
)
def test_law_options_that_give_non_finite_actions_are_refused(name, scenario, option, value):
    """--policy-option allocation-3d.roll_weight=1e308 was accepted, then "actions must be finite" (exit 1)."""
    with pytest.raises(ValueError, match=f"^{option} must be"):
        make_policy(name, scenarios.get(scenario).config, **{option: value})


@pytest.mark.parametrize(
    ("name", "scenario"), [("allocation-3d", "inclined-3d"), ("constrained-decoupling", "realistic")]
)
def test_laws_at_their_largest_options_act_finitely_on_any_observation(name, scenario):
    from baselines.out_of_plane import MAX_ROLL_WEIGHT
    from baselines.policy import MAX_COND_LIMIT, MAX_GAIN

    config = scenarios.get(scenario).config
    options = {"kp": MAX_GAIN, "kd": MAX_GAIN, "cond_limit": MAX_COND_LIMIT}
    if name == "allocation-3d":
        options.update(roll_kp=MAX_GAIN, roll_kd=MAX_GAIN, roll_weight=MAX_ROLL_WEIGHT)
    policy = make_policy(name, config, **options)
    env = EDTDoublePendulumEnv(**config.to_kwargs())
    rng = np.random.default_rng(0)
    observations = []
    for seed in range(4):  # reachable observations: random starts and random currents
        obs, _ = env.reset(seed=seed)
        for _ in range(25):
            observations.append(obs)
            obs, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
            if terminated or truncated:
                break
    env.close()
    action, _ = policy.predict(np.stack(observations), deterministic=True)
    assert np.isfinite(action).all()


# ------------------------------------------------------------------ JSON integers, bounded messages
def test_json_integer_too_long_names_its_key_and_the_file():
    text = '{"env_kwargs": {"params": {"m0": ' + "9" * 5000 + "}}}"
    with pytest.raises(ValueError) as err:
        json_loads(text, "config 'm.json'")
    assert str(err.value) == "config 'm.json': key 'env_kwargs.params.m0' is an integer of 5,000 digits, at most 100"
    assert json_loads('{"a": [1, -2, 3.5]}', "x") == {"a": [1, -2, 3.5]}


def test_from_json_of_an_integer_beyond_floats_names_the_key():
    """10**400 raised OverflowError ("int too large to convert to float") without a key."""
    for data in ({"dt": 10**400}, {"params": {"m0": 10**400}}, {"random_ranges": {"perigee_radius": 10**400}}):
        with pytest.raises(ValueError) as err:
            EnvConfig.from_json(data, where="m.json: env_kwargs")
        message = str(err.value)
        key = next(iter(data)) if "dt" in data else next(iter(next(iter(data.values()))))
        assert message.startswith("m.json: env_kwargs") and key in message and len(message) < MAX_MESSAGE


def test_read_config_names_the_file_and_key_of_a_long_integer(tmp_path):
    from edt_lab.agents.bundle import read_config

    cfg = tmp_path / "m.json"
    cfg.write_text('{"algo": "ppo", "total_timesteps": ' + "1" * 5000 + "}")
    with pytest.raises(ValueError, match=r"m.json'?: key 'total_timesteps' is an integer of 5,000 digits"):
        read_config(cfg)


@pytest.mark.parametrize(
    "value",
    [10**5000, "x" * 10**6, list(range(10**5)), np.zeros(10**5), {"k" * 10**5: 1}],
    ids=lambda v: type(v).__name__,
)
def test_messages_never_echo_a_huge_value(value):
    assert len(short_repr(value)) < 160
    with pytest.raises((TypeError, ValueError)) as err:
        real("dt", value, gt=0.0)
    assert len(str(err.value)) < MAX_MESSAGE
    with pytest.raises((TypeError, ValueError)) as err:
        EnvConfig(task=value)
    assert len(str(err.value)) < MAX_MESSAGE
    with pytest.raises(ValueError) as err:
        EnvConfig.from_json({"dt": value} if not isinstance(value, dict) else value, where="env_kwargs")
    assert len(str(err.value)) < MAX_MESSAGE


def test_numeric_arguments_and_options_refuse_huge_integers_in_one_line():
    for text in ("9" * 5000, "1" + "0" * 30):
        with pytest.raises(argparse.ArgumentTypeError) as err:
            positive_int(text)
        assert len(str(err.value)) < 120
    for item in ("n=" + "9" * 5000, "net_arch=[64, " + "9" * 30 + "]", "a=" + "1" * 25):
        with pytest.raises(UserError) as err:
            parse_key_values([item], "--hyperparams")
        assert len(str(err.value)) < MAX_MESSAGE and "--hyperparams" in str(err.value)
    assert parse_key_values(["n_steps=1024", "lr=1e-4"], "--hyperparams") == {"n_steps": 1024, "lr": 1e-4}
    assert json.loads(json.dumps(parse_key_values(["net_arch=[64, 64]"], "--x"))) == {"net_arch": [64, 64]}
