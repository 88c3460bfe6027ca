"""train.py smoke runs (a few hundred steps) and the save -> edt-eval load round trip."""

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from baselines import DecouplingController
from baselines.agent import load_agent
from baselines.evaluate import evaluate_policy_metrics
from baselines.evaluate import main as edt_eval
from edt_gym import scenarios

ROOT = Path(__file__).parents[1]
FAST = ["eval_freq=150", "eval_episodes=1", "checkpoint_freq=150", "batch_size=32"]


def run_train(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(ROOT / "train.py"), "--no-progress", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=False,
        timeout=600,
    )


@pytest.fixture(scope="module")
def residual_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("residual")
    proc = run_train("--timesteps", "300", "--out", str(out), "--hyperparams", "warmup_steps=100", *FAST)
    assert proc.returncode == 0, proc.stderr
    return out


def test_residual_smoke_run_saves_model_config_and_logs(residual_run):
    out = residual_run
    for name in ("model.zip", "model.json", "best_model.zip", "best_model.json", "eval/evaluations.npz"):
        assert (out / name).is_file(), name
    assert list((out / "checkpoints").glob("model_*_steps.zip"))
    assert list((out / "tb").rglob("events.out.tfevents.*"))
    cfg = json.loads((out / "model.json").read_text())
    assert cfg["algo"] == "sac" and cfg["residual"] == "decoupling" and cfg["scenario"] == "saturated"
    assert cfg["env_kwargs"]["max_current"] == 3.0 and cfg["env_kwargs"]["random_ranges"]["theta1"] == 0.5
    assert cfg["timesteps"] == 300 and cfg["wall_time_s"] > 0
    assert cfg["hyperparams"]["warmup_steps"] == 100  # the command-line override reached the config


def test_edt_eval_loads_the_saved_agent(residual_run, tmp_path):
    report = tmp_path / "r.json"
    argv = [
        "env",
        "--scenario",
        "saturated",
        "--policy",
        "decoupling",
        "--policy",
        str(residual_run / "model.zip"),
        "--episodes",
        "2",
        "--seed",
        "123",
        "--json",
        str(report),
        "--quiet",
    ]
    assert edt_eval(argv) == 0
    data = json.loads(report.read_text())
    assert data["scenario"] == "saturated" and set(data["policies"]) == {"decoupling", str(residual_run / "model.zip")}
    # the loaded agent acts on raw observations: base + scale * residual, within [-1, 1]
    agent = load_agent(residual_run / "model.zip")
    obs, _ = scenarios.make("saturated").reset(seed=0)
    action, _ = agent.predict(obs)
    base, _ = DecouplingController(max_current=3.0).predict(obs)
    residual, _ = agent.model.predict(obs, deterministic=True)
    np.testing.assert_allclose(action, np.clip(base + 1.0 * residual, -1, 1), rtol=1e-6, atol=1e-7)


def test_untrained_residual_agent_is_exactly_the_base_controller(tmp_path):
    # learning_starts beyond the run: no gradient step, so the saved model is the zero-initialised one
    out = tmp_path / "untrained"
    proc = run_train(
        "--timesteps", "100", "--out", str(out), "--hyperparams", "warmup_steps=0", "learning_starts=100000", *FAST
    )
    assert proc.returncode == 0, proc.stderr
    agent = load_agent(out / "model.zip")

    def factory():
        return scenarios.make("saturated")

    _, agent_runs = evaluate_policy_metrics(factory, agent, episodes=1, seed=77)
    _, base_runs = evaluate_policy_metrics(factory, DecouplingController(max_current=3.0), episodes=1, seed=77)
    np.testing.assert_array_equal(agent_runs[0].trace["x"], base_runs[0].trace["x"])
    assert agent_runs[0].ret == base_runs[0].ret


@pytest.mark.parametrize(
    ("algo", "extra"),
    [
        (
            "ppo",
            ["n_steps=64", "n_epochs=1", "eval_freq=128", "eval_episodes=1", "checkpoint_freq=128", "batch_size=32"],
        ),
        ("td3", FAST),
    ],
)
def test_pure_rl_smoke_runs(algo, extra, tmp_path):
    out = tmp_path / algo
    proc = run_train(
        "--algo",
        algo,
        "--residual",
        "none",
        "--scenario",
        "nominal",
        "--timesteps",
        "256",
        "--out",
        str(out),
        "--normalize",
        "--hyperparams",
        *extra,
    )
    assert proc.returncode == 0, proc.stderr
    cfg = json.loads((out / "model.json").read_text())
    assert cfg["residual"] == "none" and cfg["vecnormalize"] == "vecnormalize.pkl"
    agent = load_agent(out / "model.zip")
    assert agent.obs_normalizer is not None
    env = gym.make("EDTDoublePendulum-v0")
    obs, _ = env.reset(seed=0)
    action, _ = agent.predict(obs)
    assert action.shape == (2,) and np.all(np.abs(action) <= 1)


def test_checkpoints_load_with_the_run_config(residual_run):
    ckpt = sorted((residual_run / "checkpoints").glob("model_*_steps.zip"))[-1]
    agent = load_agent(ckpt)
    assert agent.config["residual"] == "decoupling"
    obs, _ = scenarios.make("saturated").reset(seed=1)
    assert agent.predict(obs)[0].shape == (2,)


def test_resume_from_checkpoint(residual_run, tmp_path):
    ckpt = sorted((residual_run / "checkpoints").glob("model_*_steps.zip"))[-1]
    out = tmp_path / "resumed"
    proc = run_train("--resume", str(ckpt), "--timesteps", "150", "--out", str(out), "--hyperparams", *FAST)
    assert proc.returncode == 0, proc.stderr
    cfg = json.loads((out / "model.json").read_text())
    assert cfg["resumed_from"] == str(ckpt)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--scenario", "hard"], "unknown scenario"),
        (["--hyperparams", "lr=1"], "unknown hyperparameter"),
        (["--residual", "model-following"], "tracking scenario"),
        (["--algo", "dqn"], "invalid choice"),
        (["--hyperparams", "nonsense"], "KEY=VALUE"),
    ],
)
def test_bad_arguments_one_line(args, needle):
    proc = run_train(*args)
    assert proc.returncode == 2
    assert needle in proc.stderr and proc.stderr.count("\n") == 1


def test_native_vec_training_smoke_run(tmp_path):
    out = tmp_path / "native"
    proc = run_train(
        "--vec",
        "native",
        "--n-envs",
        "4",
        "--timesteps",
        "400",
        "--out",
        str(out),
        "--hyperparams",
        "warmup_steps=100",
        *FAST,
    )
    assert proc.returncode == 0, proc.stderr
    assert "not of the same type" not in proc.stderr  # train and eval envs share the wrapper stack
    cfg = json.loads((out / "model.json").read_text())
    assert cfg["vec"] == "native" and cfg["n_envs"] == 4
    evaluations = np.load(out / "eval" / "evaluations.npz")
    assert len(evaluations["timesteps"]) >= 1 and np.isfinite(evaluations["results"]).all()
    assert load_agent(out / "model.zip").predict(np.zeros(11, np.float32))[0].shape == (2,)
