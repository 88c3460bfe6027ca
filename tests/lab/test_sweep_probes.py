"""edt_lab.sweep.cli (sweep.py): the probe defects of issue 17 -- a stale evaluation cache after an edited run, bad
--hyperparams and unreachable --address caught before Ray starts, and bad or extreme arguments as one line and exit
status 2 with nothing overwritten.  No test here starts Ray: a guard fails the test if the sweep gets that far."""

import contextlib
import io
import json
import os
import shutil
import socket
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from edt_lab import seeds
from edt_lab.sweep import cli as sweep
from edt_lab.sweep import evaluate as sweep_eval
from edt_lab.sweep import runs as sweep_runs
from edt_lab.sweep import stats as sweep_stats

ROOT = Path(__file__).parents[2]
MODELS = ROOT / "models"
QUICK = ["--scenario", "nominal", "--residual", "none", "--seeds", "1", "--episodes", "2", "--no-mppi"]
QUICK += ["--bootstrap", "100"]


def run_main(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = sweep.main(argv)
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture
def no_ray(monkeypatch):
    """Fail the test if the sweep reaches training (Ray) at all."""

    def trials(*_a, **_k):
        raise AssertionError("the sweep started Ray: the bad input was not caught before")

    monkeypatch.setattr(sweep, "run_trials", trials)


def one_line_error(rc: int, err: str, message: str) -> None:
    assert rc == 2, err
    assert err.count("\n") == 1 and err.startswith("sweep.py: error:"), err
    assert message in err, err


def free_loopback_port() -> int:
    """A loopback TCP port nothing listens on (bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ------------------------------------------------------- (a) the evaluation cache
@pytest.fixture
def shipped_run(tmp_path):
    """A sweep folder whose run noisy-decoupling-ppo-s0 is the shipped residual agent, as train.py names it."""
    run = sweep_runs.Run("noisy", "decoupling", "ppo", 0)
    folder = tmp_path / "runs" / run.name
    folder.mkdir(parents=True)
    shutil.copy(MODELS / "residual-decoupling-noisy.zip", folder / "model.zip")
    shutil.copy(MODELS / "residual-decoupling-noisy_vecnormalize.npz", folder / "model_vecnormalize.npz")
    cfg = json.loads((MODELS / "residual-decoupling-noisy.json").read_text())
    (folder / "model.json").write_text(json.dumps({**cfg, "vecnormalize": "model_vecnormalize.npz"}))
    return tmp_path, run


def evaluate(out: Path, run, cache: Path) -> dict:
    from edt_gym import scenarios

    kwargs = scenarios.get(run.scenario).env_kwargs()
    key = {"episodes": 2, "test_seed": seeds.HELD_OUT_SEED}
    return sweep_eval.evaluate_run(out, run, cache, key, kwargs, 2, seeds.HELD_OUT_SEED)


def _edit_config(folder: Path, edit) -> None:
    cfg = json.loads((folder / "model.json").read_text())
    edit(cfg)
    (folder / "model.json").write_text(json.dumps(cfg))


def _scale_statistics(folder: Path) -> None:
    path = folder / "model_vecnormalize.npz"
    with np.load(path) as data:
        stats = dict(data)
    stats["var"] = stats["var"] * 4.0
    np.savez(path, **stats)


EDITS = {
    "residual_scale": lambda f: _edit_config(f, lambda c: c.update(residual_scale=0.25)),
    "vecnormalize": _scale_statistics,
}


@pytest.mark.parametrize("edit", list(EDITS))
def test_an_edited_run_is_evaluated_again_not_read_from_the_stale_cache(shipped_run, capsys, edit):
    out, run = shipped_run
    folder = out / "runs" / run.name
    cache = out / "eval" / "noisy" / f"{run.name}.json"
    before = evaluate(out, run, cache)
    mtime, size = (folder / "model.zip").stat().st_mtime_ns, (folder / "model.zip").stat().st_size
    EDITS[edit](folder)
    assert (folder / "model.zip").stat().st_mtime_ns == mtime and (folder / "model.zip").stat().st_size == size
    capsys.readouterr()
    after = evaluate(out, run, cache)
    notes = [ln for ln in capsys.readouterr().out.splitlines() if "stale" in ln]
    assert len(notes) == 1 and str(cache) in notes[0] and "evaluating again" in notes[0]
    fresh = evaluate(out, run, out / "fresh.json")  # no cache: the edited run's true result
    assert after == fresh
    assert after["return"] != before["return"]  # the edit matters, so a stale cache would have been caught
    # and the next call reuses the new result without a note
    capsys.readouterr()
    assert evaluate(out, run, cache) == fresh and "stale" not in capsys.readouterr().out


def test_an_edited_max_current_is_loaded_again_and_refused(shipped_run):
    """An edited ``env_kwargs`` contradicts the run's scenario label: loaded again (not the stale cache) and refused."""
    out, run = shipped_run
    folder = out / "runs" / run.name
    cache = out / "eval" / "noisy" / f"{run.name}.json"
    evaluate(out, run, cache)
    _edit_config(folder, lambda c: c["env_kwargs"].update(max_current=5.0))
    with pytest.raises(sweep_runs.SweepError, match="contradicts its 'env_kwargs'"):
        evaluate(out, run, cache)


def test_an_edited_net_arch_is_loaded_again_and_refused(shipped_run):
    out, run = shipped_run
    folder = out / "runs" / run.name
    cache = out / "eval" / "noisy" / f"{run.name}.json"
    evaluate(out, run, cache)
    _edit_config(folder, lambda c: c["policy"]["policy_kwargs"].update(net_arch=[32, 32]))
    with pytest.raises(sweep_runs.SweepError, match="cannot load"):
        evaluate(out, run, cache)  # the weights no longer fit the config


def test_the_evaluation_key_has_the_env_settings():
    from edt_gym import scenarios

    noisy = scenarios.get("noisy").env_kwargs()
    key = sweep_eval.eval_key(noisy, 2, test_seed=seeds.HELD_OUT_SEED)
    assert key == sweep_eval.eval_key(scenarios.get("noisy").env_kwargs(), 2, test_seed=seeds.HELD_OUT_SEED)
    assert key != sweep_eval.eval_key({**noisy, "observation_noise": 0.02}, 2, test_seed=seeds.HELD_OUT_SEED)
    realistic = scenarios.get("realistic").env_kwargs()  # dataclass values (Field, Circuit) by their fields
    assert sweep_eval.eval_key(realistic, 2) == sweep_eval.eval_key(scenarios.get("realistic").env_kwargs(), 2)
    field = realistic["field"]
    tilted = {**realistic, "field": type(field)(**{**field.__dict__, "tilt": field.tilt + 0.01})}
    assert sweep_eval.eval_key(realistic, 2) != sweep_eval.eval_key(tilted, 2)


# ---------------------------------------------- (b) --hyperparams, before Ray starts
@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("foo=1", "--hyperparams: unknown hyperparameter(s) ['foo'] for ppo"),
        ("n_steps=-5", "--hyperparams: hyperparameter n_steps must be a positive int, got -5"),
        ("gamma=abc", "--hyperparams: hyperparameter gamma must be a number in (0, 1], got 'abc'"),
        ("policy_kwargs={net_arch: bogus}", "--hyperparams: "),
    ],
)
def test_a_bad_hyperparameter_is_one_line_before_ray(tmp_path, no_ray, override, message):
    out = tmp_path / "sweep"
    rc, _, err = run_main([*QUICK, "--out", str(out), "--hyperparams", "n_epochs=1", override])
    one_line_error(rc, err, message)
    assert not out.exists()


def test_the_yaml_recipe_is_named_when_it_is_the_culprit(tmp_path, monkeypatch, no_ray):
    from edt_lab.training import recipe

    fake = tmp_path / "hyperparams"
    fake.mkdir()
    (fake / "ppo.yml").write_text("default: {n_steps: 0, residual_scale: 0.5}\n")
    monkeypatch.setattr(recipe, "RECIPES", fake)  # the recipe the training check reads
    with pytest.raises(sweep_runs.SweepError, match=r"hyperparams/ppo.yml \(nominal\): hyperparameter n_steps"):
        sweep_runs.check_recipes("ppo", ["nominal"], [])


def test_good_hyperparameters_pass_train_pys_check():
    (hp,) = sweep_runs.check_recipes("ppo", ["noisy"], ["n_steps=16", "learning_rate=1e-4"]).values()
    assert hp["n_steps"] == 16 and hp["learning_rate"] == 1e-4 and hp["residual_cost"] == 5.0


def test_seeds_that_reach_the_validation_seeds_through_the_recipes_envs_are_refused(tmp_path, no_ray):
    # ppo.yml trains on 256 envs: trial seed s uses episode seeds s .. s + 255
    out = tmp_path / "sweep"
    argv = [*QUICK, "--out", str(out)]
    argv[argv.index("--seeds") + 1] = str(seeds.VALIDATION_SEED - 100)
    rc, _, err = run_main(argv)
    one_line_error(rc, err, "with 256 envs per run would reach the validation seeds")
    assert not out.exists()


# ------------------------------------------------------ (c) --address fails fast
def test_an_unreachable_address_fails_fast_before_ray(tmp_path, no_ray):
    out = tmp_path / "sweep"
    address = f"127.0.0.1:{free_loopback_port()}"
    t0 = time.perf_counter()
    rc, _, err = run_main([*QUICK, "--out", str(out), "--address", address])
    assert time.perf_counter() - t0 < sweep_runs.ADDRESS_TIMEOUT_S + 5
    one_line_error(rc, err, f"--address {address}: nothing answers on 127.0.0.1:")
    assert not out.exists()


@pytest.mark.parametrize(
    ("address", "message"),
    [
        ("127.0.0.1", "--address must be"),
        ("127.0.0.1:notaport", "with a port in 1..65535"),
        ("127.0.0.1:70000", "with a port in 1..65535"),
        ("http://127.0.0.1:8265", "--address must be"),
        ("", "--address is empty"),
    ],
)
def test_a_malformed_address_is_one_line(tmp_path, no_ray, address, message):
    out = tmp_path / "sweep"
    rc, _, err = run_main([*QUICK, "--out", str(out), "--address", address])
    one_line_error(rc, err, message)
    assert not out.exists()


def test_an_address_that_answers_passes_the_check():
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen(4)
        port = server.getsockname()[1]
        sweep_runs.check_address(f"127.0.0.1:{port}", timeout=2.0)
        sweep_runs.check_address(f"ray://127.0.0.1:{port}", timeout=2.0)
    sweep_runs.check_address("local")
    with pytest.raises(sweep_runs.SweepError, match="nothing answers"):
        sweep_runs.check_address(f"ray://127.0.0.1:{port}", timeout=2.0)  # closed now


def test_a_failing_ray_init_is_one_line(tmp_path, monkeypatch):
    ray = pytest.importorskip("ray", reason="the sweep extra (pip install -e '.[sweep]') is not installed")

    def refuse(*_a, **_k):
        raise ConnectionError("Token authentication is enabled on this client, but it has no token\nmore")

    monkeypatch.setenv("RAY_AIR_NEW_OUTPUT", "0")
    monkeypatch.setattr(ray, "init", refuse)
    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    out = tmp_path / "sweep"
    with socket.socket() as server:  # the address answers, but Ray refuses it
        server.bind(("127.0.0.1", 0))
        server.listen(4)
        address = f"127.0.0.1:{server.getsockname()[1]}"
        rc, _, err = run_main([*QUICK, "--out", str(out), "--address", address])
    one_line_error(rc, err, f"--address {address}: ray.init failed: Token authentication is enabled")


# ------------------------------------------------- (d) bad or extreme arguments
def test_an_empty_out_is_refused_not_the_current_folder(tmp_path, monkeypatch, no_ray):
    monkeypatch.chdir(tmp_path)
    rc, _, err = run_main([*QUICK, "--out", ""])
    one_line_error(rc, err, "--out must name the sweep folder")
    assert list(tmp_path.iterdir()) == []


def test_too_few_bootstrap_resamples_are_refused(tmp_path, no_ray):
    out = tmp_path / "sweep"
    argv = [*QUICK, "--out", str(out)]
    argv[argv.index("--bootstrap") + 1] = "1"
    rc, _, err = run_main(argv)
    one_line_error(rc, err, f"--bootstrap must be at least {sweep_stats.MIN_BOOTSTRAP}")
    assert not out.exists()


def _summary(out: Path, **config) -> str:
    text = json.dumps({"config": {"algo": "ppo", "scenarios": ["nominal"], "episodes": 100, **config}})
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(text)
    return text


def test_another_sweeps_summary_is_not_overwritten(tmp_path, no_ray):
    out = tmp_path / "sweep"
    text = _summary(out)
    rc, _, err = run_main([*QUICK, "--out", str(out), "--eval-only"])
    one_line_error(rc, err, "is the summary of a sweep with other settings (episodes: episodes was 100, now 2)")
    assert (out / "summary.json").read_text() == text and not (out / "summary.md").exists()
    (out / "summary.json").write_text("not json")
    rc, _, err = run_main([*QUICK, "--out", str(out), "--eval-only"])
    one_line_error(rc, err, "is not a readable sweep summary")
    assert (out / "summary.json").read_text() == "not json"


def test_overwrite_replaces_another_sweeps_summary(tmp_path, no_ray):
    out = tmp_path / "sweep"
    _summary(out)
    rc, _, err = run_main([*QUICK, "--out", str(out), "--eval-only", "--overwrite"])
    assert rc == 1, err  # the run is missing (eval-only): the baselines are summarised
    assert json.loads((out / "summary.json").read_text())["config"]["episodes"] == 2
    # the same settings again: refreshed without --overwrite
    rc, _, err = run_main([*QUICK, "--out", str(out), "--eval-only"])
    assert rc == 1 and err == ""


def test_runs_that_is_a_file_is_named(tmp_path, no_ray):
    out = tmp_path / "sweep"
    out.mkdir()
    (out / "runs").write_text("x")
    rc, _, err = run_main([*QUICK, "--out", str(out)])
    one_line_error(rc, err, f"({out / 'runs'}): File exists")
    assert (out / "runs").read_text() == "x"


def test_an_unwritable_cache_file_is_one_line(tmp_path, no_ray):
    out = tmp_path / "sweep"
    (out / "eval" / "nominal" / "decoupling.json").mkdir(parents=True)  # a folder where a cache file goes
    rc, _, err = run_main([*QUICK, "--out", str(out), "--eval-only"])
    one_line_error(rc, err, "cannot write")
    assert not (out / "summary.json").exists()


def test_sweep_py_is_a_thin_script_running_the_same_main(tmp_path):
    import subprocess

    out = tmp_path / "sweep"
    proc = subprocess.run(
        [sys.executable, str(ROOT / "sweep.py"), "--scenario", "bogus", "--out", str(out)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    one_line_error(proc.returncode, proc.stderr, "unknown scenario 'bogus'")
    assert not out.exists()
    assert "from edt_lab.sweep.cli import main" in (ROOT / "sweep.py").read_text()


def test_trials_run_the_training_package_not_a_script(tmp_path, monkeypatch, no_ray):
    """A trial runs ``python -m edt_lab.training`` with this edt_lab on PYTHONPATH (was: ``python train.py`` by
    path, refused with "no train.py at" outside a checkout, e.g. edt-sweep from a non-editable install)."""
    monkeypatch.chdir(tmp_path)  # no train.py here, nor on sys.path's first entry
    out = tmp_path / "sweep"
    settings, grid = sweep.settings_from_args(sweep.build_parser().parse_args([*QUICK, "--out", str(out)]))
    cmd = sweep_runs.train_command(grid[0], out / "runs" / grid[0].name, settings)
    assert cmd[:3] == [sys.executable, "-m", "edt_lab.training"] and not any(c.endswith("train.py") for c in cmd)
    env = sweep_runs.trial_env(1)
    assert env["PYTHONPATH"].split(os.pathsep)[0] == str(ROOT) and env["NUMBA_NUM_THREADS"] == "1"
    import edt_lab

    assert Path(edt_lab.__file__).resolve().parents[1] == sweep_runs.SOURCE_ROOT
    assert not out.exists()  # checking the settings writes nothing
