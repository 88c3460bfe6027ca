"""Sweep train.py's recipe over scenarios x residual bases x training seeds on Ray Tune, then evaluate and aggregate.

The console script ``edt-sweep`` and ``python sweep.py`` (a thin script at the checkout's root) run :func:`main`:

    python sweep.py [--algo {sac,td3,ppo}] [--scenario NAME ...] [--residual {none,decoupling,model-following} ...]
                    [--seeds N] [--timesteps N] [--episodes N] [--out DIR] [--address ADDR]
                    [--hyperparams KEY=VALUE ...] [--eval-only] [--no-mppi] [--mppi-option KEY=VALUE ...]
                    [--mppi-episodes N] [--overwrite]

**Training.**  Every valid (scenario, residual, seed) triple is one Ray Tune trial (``ray.tune.Tuner`` over a
function trainable, ``tune.grid_search``, ``--cpus-per-trial`` CPUs each).  ``model-following`` needs a tracking
scenario (``track-*``); the other pairs are skipped with a note.  A trial runs ``python train.py ... --out
OUT/runs/<scenario>-<residual>-<algo>-s<seed> --no-progress --torch-threads C`` as a subprocess with
``NUMBA_NUM_THREADS = OMP_NUM_THREADS = MKL_NUM_THREADS = C`` (C = CPUs per trial, default 1), so each trial
writes train.py's usual run folder; its output goes to ``OUT/logs/<run>.log``.  Locally (default) Ray starts on
this machine's cores (``--cpus``), one trial per core; ``--address`` joins an existing Ray cluster (every node
needs this checkout at the same path and ``--out`` on a shared filesystem), which must answer within
``ADDRESS_TIMEOUT_S`` (:func:`check_address`).  Every argument, and train.py's own check of the recipe with
``--hyperparams`` (:func:`check_recipes`), is checked before Ray starts: a bad one is one line and exit status 2.

**Resuming.**  A run folder holding a complete run (``model.zip`` and ``model.json``, the config not
``"interrupted"``) is not trained again; a complete run whose config contradicts the sweep (algorithm, scenario,
base, seed, ``--timesteps``, a ``--hyperparams`` value) is an error, never silently reused.  An incomplete folder
(interrupted, or ``model.zip`` without its config) is **restarted from scratch**, not resumed: it is moved aside
to ``OUT/partial/<run>-<time>`` (nothing is deleted) and the trial trains into the fresh folder, so every run's
result depends only on its seed, whether or not the sweep was interrupted.  Ctrl-C stops the sweep (Ray ends
the running trials' train.py processes, whose folders are then incomplete); rerun the same command to continue.

**Seeds.**  Trial seed s trains on episode generators seeded with s + rank and train.py's evaluation callback
uses seeds from s + 1_000_000; model selection (validation) uses seeds from ``VALIDATION_SEED`` = 50000; the
held-out evaluation here uses ``--episodes`` seeds from ``--test-seed`` (default ``TEST_SEED`` = 90000), which
must lie in [90000, 1_000_000), so they are disjoint from all the others.

**Evaluation and aggregation.**  Each final model (``model.zip``, not the best-on-evaluation one) and the
baselines -- every residual base of :mod:`baselines.registry` valid for the scenario's task, on a realistic
scenario (one with a field or circuit, docs/model.md E1-E3) also the registry's laws for that plant (the
field-informed and constrained ones), and ``mppi`` if the registry has it (``--no-mppi`` skips it,
``--mppi-option`` sets its constructor options, ``--mppi-episodes`` evaluates it on the first N held-out
episodes only: it costs about 10^4 env-steps per decision) -- are rolled out on the same held-out episodes
with :func:`edt_lab.evaluation.evaluate_batched` (per-episode results cached in ``OUT/eval/``, keyed by the
episodes, the options, a digest of the scenario's env arguments and, for a run, the SHA-256 of its ``model.zip``,
``model.json`` and statistics file: an edited file is evaluated again, with a note).  The model to ship per
scenario and trained policy is chosen on 50 validation episodes from ``VALIDATION_SEED`` (:func:`select_models`:
the most of return, final error and success won against its base -- on a realistic scenario the best paper-based law on
validation -- then the return; ``selection`` in the summary).  Per scenario and policy, over all episodes x
training seeds: the mean, the interquartile mean (IQM, the 25 % trimmed mean of
rliable's ``metrics.aggregate_iqm``) and 95 % percentile-bootstrap confidence intervals of both, stratified by
training seed (``scipy.stats.bootstrap`` with one sample per seed: episodes are resampled within each seed), of
the return, the final angle error (rad), success (settled and not terminated; its mean is the success rate) and
the integral of I1^2 + I2^2 dt (A^2 s; metrics as in :mod:`edt_lab.evaluation`).  The CI is the uncertainty over
held-out initial conditions given the trained seeds; the spread between seeds is reported beside it as the
per-seed means.  Written to ``OUT/summary.json``, ``OUT/summary.md`` (Markdown table) and ``OUT/summary.png``;
a summary of a sweep with other settings (:data:`SUMMARY_SETTINGS`) is refused unless ``--overwrite``.

train.py (at the checkout's root, ``TRAIN_SCRIPT``) runs every trial as a subprocess; this process imports the
recipe check from :mod:`edt_lab.training.cli` (:func:`_train_module`).  The physics is only touched through
:mod:`baselines` and :mod:`edt_gym`.
"""

from __future__ import annotations

import argparse
import ctypes
import datetime as dt
import functools
import hashlib
import inspect
import json
import logging
import os
import platform
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

HERE = Path(__file__).resolve().parents[2]  # the checkout: train.py, hyperparams/ (trials run there)
TRAIN_SCRIPT = HERE / "train.py"
ALGOS = ("sac", "td3", "ppo")
RESIDUALS = ("none", "decoupling", "model-following")
DEFAULT_SCENARIOS = ("saturated", "mismatch", "noisy", "coarse", "track-saturated")
VALIDATION_SEED = 50_000  # model selection (validation) episodes start here
TEST_SEED = 90_000  # held-out test episodes start here
EVAL_CALLBACK_OFFSET = 1_000_000  # train.py's EvalCallback uses seed + 1_000_000, ...
METRICS = ("return", "final_error", "success", "current_sq_integral")
METRIC_TITLES = {
    "return": "return",
    "final_error": "final error [rad]",
    "success": "success rate",
    "current_sq_integral": "∫(I1² + I2²) dt [A² s]",
}
EVAL_CHUNK = 256  # episodes per batched rollout (bounded memory)
VALIDATION_EPISODES = 50  # model selection: seeds VALIDATION_SEED .. + 49
ADDRESS_TIMEOUT_S = 5.0  # --address must answer (TCP) within this; ray.init retries an unreachable one for minutes
MIN_BOOTSTRAP = 100  # resamples: a 95 % percentile interval from fewer is mostly the sample's extremes
RAY_CLIENT_PORT = 10001  # ray://HOST without a port
#: The summary's settings that must agree with an existing OUT/summary.json (else --overwrite).
SUMMARY_SETTINGS = ("algo", "scenarios", "residuals", "seeds", "timesteps", "hyperparams", "episodes", "test_seeds")
SUMMARY_SETTINGS += ("bootstrap", "mppi")


class SweepError(Exception):
    """A user error, reported as one line."""


# ----------------------------------------------------------------- statistics
def iqm(scores: Any) -> float:
    """Interquartile mean of all entries of ``scores`` (any shape): the 25 % trimmed mean.

    The definition of rliable's ``metrics.aggregate_iqm``: ``scipy.stats.trim_mean(scores, 0.25, axis=None)``,
    which cuts ``int(0.25 n)`` of the n sorted values from each end (IQM of 1..8 = mean of 3..6 = 4.5).
    """
    from scipy.stats import trim_mean

    x = np.asarray(scores, dtype=float).ravel()
    if x.size == 0:
        raise ValueError("scores must not be empty")
    if not np.all(np.isfinite(x)):
        raise ValueError("scores must be finite")
    return float(trim_mean(x, 0.25))


def _pooled(statistic: str) -> Callable[..., np.ndarray]:
    """A vectorised bootstrap statistic of the pooled strata (samples concatenated along the last axis)."""
    from scipy.stats import trim_mean

    def stat(*samples: np.ndarray, axis: int = -1) -> np.ndarray:
        pooled = np.concatenate(samples, axis=axis)
        if statistic == "iqm":
            return trim_mean(pooled, 0.25, axis=axis)
        return np.mean(pooled, axis=axis)

    return stat


def stratified_bootstrap_ci(
    strata: Sequence[Any], statistic: str = "iqm", *, confidence: float = 0.95, n_resamples: int = 2000, seed: int = 0
) -> tuple[float, float]:
    """Percentile-bootstrap CI of ``statistic`` ("iqm" or "mean") of the pooled ``strata``, resampled per stratum.

    ``strata``: one 1-D array of scores per stratum (here: the held-out episodes of one training seed), each of at
    least 2 entries.  Each bootstrap replicate resamples every stratum with replacement to its own size
    (``scipy.stats.bootstrap`` with one sample per stratum, ``paired=False``), pools them and takes the
    statistic; the interval holds the central ``confidence`` of the replicates.  Deterministic for ``seed``.
    Returns (low, high).
    """
    from scipy.stats import bootstrap

    if statistic not in ("iqm", "mean"):
        raise ValueError(f"statistic must be 'iqm' or 'mean', got {statistic!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if n_resamples < 1:
        raise ValueError(f"n_resamples must be positive, got {n_resamples}")
    data = tuple(np.asarray(s, dtype=float).ravel() for s in strata)
    if not data:
        raise ValueError("strata must not be empty")
    for k, s in enumerate(data):
        if s.size < 2:
            raise ValueError(f"stratum {k} has {s.size} score(s); the bootstrap needs at least 2 per stratum")
        if not np.all(np.isfinite(s)):
            raise ValueError(f"stratum {k} has non-finite scores")
    rng_arg = "rng" if "rng" in inspect.signature(bootstrap).parameters else "random_state"  # SciPy < 1.15
    res = bootstrap(
        data,
        _pooled(statistic),
        n_resamples=n_resamples,
        vectorized=True,
        paired=False,
        axis=-1,
        confidence_level=confidence,
        method="percentile",
        **{rng_arg: np.random.default_rng(seed)},
    )
    low, high = float(res.confidence_interval.low), float(res.confidence_interval.high)
    point = float(_pooled(statistic)(*data))
    # replicates of a constant stratum can differ from it by rounding only; keep the point inside its interval
    return min(low, point), max(high, point)


def aggregate(
    per_seed: Sequence[Any], *, confidence: float = 0.95, n_resamples: int = 2000, seed: int = 0
) -> dict[str, Any]:
    """Mean, IQM and their bootstrap CIs of one metric over all episodes x training seeds.

    ``per_seed``: one 1-D array of per-episode values per training seed (a baseline has one "seed").
    """
    pooled = np.concatenate([np.asarray(s, dtype=float).ravel() for s in per_seed])
    kw = {"confidence": confidence, "n_resamples": n_resamples, "seed": seed}
    return {
        "mean": float(pooled.mean()),
        "mean_ci": list(stratified_bootstrap_ci(per_seed, "mean", **kw)),
        "iqm": iqm(pooled),
        "iqm_ci": list(stratified_bootstrap_ci(per_seed, "iqm", **kw)),
        "std": float(pooled.std()),
        "per_seed_mean": [float(np.mean(s)) for s in per_seed],
        "n": int(pooled.size),
    }


# ----------------------------------------------------------------------- grid
@dataclass(frozen=True)
class Run:
    """One training run of the grid."""

    scenario: str
    residual: str
    algo: str
    seed: int

    @property
    def name(self) -> str:
        return f"{self.scenario}-{self.residual}-{self.algo}-s{self.seed}"

    @property
    def label(self) -> str:
        """The policy's name in the summary: the algorithm (pure RL) or ``algo+base`` (residual)."""
        return self.algo if self.residual == "none" else f"{self.algo}+{self.residual}"


def build_grid(
    scenarios: Sequence[str], residuals: Sequence[str], algo: str, seeds: int, task_of: Callable[[str], str]
) -> tuple[list[Run], list[str]]:
    """The valid runs of scenarios x residuals x seeds 0..seeds-1, and a note per skipped (scenario, residual)."""
    runs, notes = [], []
    for scenario in scenarios:
        for residual in residuals:
            if residual == "model-following" and task_of(scenario) != "track":
                notes.append(f"skipping {scenario} x model-following: that base needs a tracking scenario (track-*)")
                continue
            runs.extend(Run(scenario, residual, algo, s) for s in range(seeds))
    return runs, notes


def parse_overrides(items: Sequence[str], flag: str = "--hyperparams") -> dict[str, Any]:
    """``KEY=VALUE`` strings of ``flag`` -> {key: YAML value} (as train.py parses them; never evaluated)."""
    import yaml

    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise SweepError(f"{flag} takes KEY=VALUE, got {item!r}")
        try:
            out[key.strip()] = yaml.safe_load(value)
        except yaml.YAMLError:
            raise SweepError(f"{flag} {item!r}: the value is not valid YAML") from None
    return out


def _same_setting(stored: Any, want: Any) -> bool:
    """Whether a run's stored hyperparameter value agrees with a requested one.

    Numbers compare by value (YAML reads ``3e-4`` as a string, train.py may store it as a float); a requested
    mapping must agree on its own keys (train.py may store defaults beside them); lists element by element.
    """
    if isinstance(want, dict):
        return isinstance(stored, dict) and all(_same_setting(stored.get(k), v) for k, v in want.items())
    if isinstance(want, list):
        return (
            isinstance(stored, list)
            and len(stored) == len(want)
            and all(_same_setting(a, b) for a, b in zip(stored, want, strict=True))
        )
    if stored == want:
        return True
    if isinstance(want, bool) or isinstance(stored, bool):
        return False
    try:
        return float(stored) == float(want)
    except (TypeError, ValueError):
        return False


def recipe(algo: str, scenario: str, overrides: dict[str, Any]) -> dict[str, Any]:
    """The hyperparameters train.py will use: ``hyperparams/<algo>.yml``'s default <- scenario section <- overrides.

    train.py validates them; the sweep only compares them with a finished run's, so that an edited YAML file
    is not silently matched by a run trained with the old recipe.
    """
    table = yaml.safe_load((HERE / "hyperparams" / f"{algo}.yml").read_text()) or {}
    return {**(table.get("default") or {}), **(table.get(scenario) or {}), **overrides}


def _train_module() -> Any:
    """The training recipe's code (``load_hyperparams``, ``TrainError``): :mod:`edt_lab.training.cli`.

    Imported lazily (it pulls in SB3 and torch); only its recipe check is used here: the trials still run
    train.py as a subprocess.
    """
    from edt_lab.training import cli as training

    return training


def check_recipes(algo: str, scenarios: Sequence[str], hyperparams: Sequence[str]) -> list[dict[str, Any]]:
    """train.py's own check of each scenario's recipe, first as the YAML has it, then with ``--hyperparams``.

    Unknown keys and bad values (a negative ``n_steps``, a malformed ``policy_kwargs``) are a SweepError naming
    the culprit (``hyperparams/<algo>.yml`` or ``--hyperparams``), before Ray starts.  Returns the checked
    hyperparameters per scenario (train.py's parse: ``1e-4`` is a float).
    """
    train = _train_module()
    checked = []
    for scenario in scenarios:
        for overrides, where in (([], f"hyperparams/{algo}.yml ({scenario})"), (list(hyperparams), "--hyperparams")):
            if where == "--hyperparams" and not overrides:
                continue
            try:
                hp = train.load_hyperparams(algo, scenario, overrides)
            except train.TrainError as e:
                raise SweepError(f"{where}: {e}") from None
            except (OSError, ValueError, TypeError, AttributeError, yaml.YAMLError) as e:
                raise SweepError(f"{where}: train.py cannot read the recipe: {str(e).splitlines()[0]}") from None
        checked.append(hp)
    return checked


def check_address(address: str, timeout: float = ADDRESS_TIMEOUT_S) -> None:
    """Fail fast (SweepError) unless ``address`` names a Ray cluster that answers within ``timeout`` seconds.

    Accepted: ``local`` (Ray starts here, not checked), ``auto`` (resolved as ``ray.init`` resolves it:
    ``RAY_ADDRESS``, else the latest cluster started on this machine), ``HOST:PORT`` (the head's GCS) and
    ``ray://HOST[:PORT]`` (Ray Client, port 10001 by default).  The host must accept a TCP connection on the
    port within ``timeout`` s: ``ray.init`` itself keeps retrying an unreachable address for minutes.
    """
    if address == "local":
        return
    target = address
    if address == "auto":
        try:
            from ray._private.services import canonicalize_bootstrap_address
        except ImportError:  # no Ray, or its internals moved: ray.init reports it
            return
        try:
            target = canonicalize_bootstrap_address("auto")
        except (ConnectionError, ValueError) as e:
            raise SweepError(f"--address auto: {str(e).splitlines()[0]}") from None
        if target is None:
            return
    forms = "'auto', 'local', HOST:PORT or ray://HOST[:PORT]"
    rest = target.removeprefix("ray://")
    if "://" in rest or not rest or "/" in rest:
        raise SweepError(f"--address must be {forms}, got {address!r}")
    host, sep, port_text = rest.rpartition(":")
    if not sep:
        if not target.startswith("ray://"):
            raise SweepError(f"--address must be {forms}, got {address!r}")
        host, port_text = rest, str(RAY_CLIENT_PORT)
    host = host.removeprefix("[").removesuffix("]")
    if not host or not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise SweepError(f"--address must be {forms} with a port in 1..65535, got {address!r}")
    port = int(port_text)
    try:
        with socket.create_connection((host, port), timeout=timeout):
            pass
    except socket.gaierror as e:
        raise SweepError(f"--address {address}: cannot resolve host {host!r} ({e.strerror})") from None
    except TimeoutError:
        raise SweepError(f"--address {address}: nothing answered on {host}:{port} within {timeout:g} s") from None
    except OSError as e:
        raise SweepError(
            f"--address {address}: nothing answers on {host}:{port} ({e.strerror or e}); start the cluster "
            "(ray start --head) or leave out --address for a local Ray"
        ) from None


def run_state(folder: Path, run: Run, timesteps: int | None, hyperparams: dict[str, Any]) -> tuple[str, str]:
    """("complete" | "partial" | "missing", reason) of a run folder.

    SweepError if the folder holds a complete run that contradicts ``run``, ``timesteps`` or ``hyperparams``
    (the run's :func:`recipe`).
    """
    if not folder.exists() or (folder.is_dir() and not any(folder.iterdir())):
        return "missing", "no run yet"
    if not folder.is_dir():
        raise SweepError(f"run folder {str(folder)!r} is a file")
    model, config = folder / "model.zip", folder / "model.json"
    if not model.is_file() or not config.is_file():
        return "partial", "no model.zip with its model.json"
    try:
        cfg = json.loads(config.read_text())
    except (OSError, ValueError):
        return "partial", "model.json unreadable"
    if not isinstance(cfg, dict):
        return "partial", "model.json is not an object"
    if cfg.get("interrupted"):
        return "partial", "interrupted"
    if "wall_time_s" in cfg and cfg["wall_time_s"] is None:  # train.py's config written before training
        return "partial", "model.json written before training ended"
    expected: dict[str, Any] = {"algo": run.algo, "scenario": run.scenario, "residual": run.residual, "seed": run.seed}
    if timesteps is not None:
        expected["timesteps"] = timesteps
    for key, want in expected.items():
        if cfg.get(key) != want:
            raise SweepError(
                f"{folder} holds a finished run with {key}={cfg.get(key)!r}, the sweep asks {want!r}; use another --out"
            )
    hp = cfg.get("hyperparams") or {}
    for key, want in hyperparams.items():
        if not _same_setting(hp.get(key), json.loads(json.dumps(want, default=str))):
            raise SweepError(
                f"{folder} holds a finished run with {key}={hp.get(key)!r}, the recipe (hyperparams/{run.algo}.yml "
                f"+ --hyperparams) asks {want!r}; use another --out"
            )
    if not cfg.get("resumed_from"):  # a fresh run stores its recipe as given; a resumed one adds read-back values
        extra = sorted(set(hp) - set(hyperparams))
        if extra:
            raise SweepError(
                f"{folder} holds a finished run with {', '.join(f'{k}={hp[k]!r}' for k in extra)}, which the recipe "
                f"(hyperparams/{run.algo}.yml + --hyperparams) no longer has; use another --out"
            )
    return "complete", "complete"


def _state(out: Path, run: Run, args: argparse.Namespace) -> tuple[str, str]:
    return run_state(out / "runs" / run.name, run, args.timesteps, recipe(run.algo, run.scenario, args.overrides))


def train_command(run: Run, folder: Path, args: argparse.Namespace) -> list[str]:
    """The train.py command line of one trial."""
    cmd = [sys.executable, str(TRAIN_SCRIPT), "--algo", run.algo, "--scenario", run.scenario]
    cmd += ["--residual", run.residual, "--seed", str(run.seed), "--out", str(folder), "--no-progress"]
    cmd += ["--torch-threads", str(args.cpus_per_trial)]
    if args.timesteps is not None:
        cmd += ["--timesteps", str(args.timesteps)]
    if args.n_envs is not None:
        cmd += ["--n-envs", str(args.n_envs)]
    if args.vec is not None:
        cmd += ["--vec", args.vec]
    if args.hyperparams:
        cmd += ["--hyperparams", *args.hyperparams]
    return cmd


def thread_env(cpus: int) -> dict[str, str]:
    """Environment variables that bound a trial's numba, OpenMP and MKL threads to its CPUs."""
    n = str(cpus)
    return {"NUMBA_NUM_THREADS": n, "OMP_NUM_THREADS": n, "MKL_NUM_THREADS": n}


# ---------------------------------------------------------------------- trial
def _die_with_parent() -> None:  # pragma: no cover - runs in the forked child
    """Linux: the child gets SIGINT if the Ray worker dies (train.py then saves an interrupted model)."""
    try:
        ctypes.CDLL(None).prctl(1, int(signal.SIGINT))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _last_line(path: Path) -> str:
    try:
        lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1].strip() if lines else ""


def train_trial(config: dict[str, Any], specs: dict[str, dict[str, Any]]) -> None:
    """Ray Tune function trainable: one train.py run as a subprocess; reports its wall time.

    ``config["run"]``: the run's name, a key of ``specs`` (command, folder, log file, cwd, extra environment).
    Raises RuntimeError (the trial fails) with train.py's last output line if it exits non-zero.
    """
    from ray import tune

    spec = specs[config["run"]]
    log = Path(spec["log"])
    log.parent.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, **spec["env"]}
    t0 = time.perf_counter()
    with log.open("w") as fh:
        proc = subprocess.Popen(
            spec["command"],
            stdout=fh,
            stderr=subprocess.STDOUT,
            cwd=spec["cwd"],
            env=env,
            preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
        )
        try:
            rc = proc.wait()
        finally:
            if proc.poll() is None:  # the trial was stopped: let train.py save an interrupted model
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=60)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
    if rc != 0:
        raise RuntimeError(f"train.py exited with {rc}: {_last_line(log)}")
    tune.report({"wall_s": time.perf_counter() - t0, "returncode": rc})


def _progress_callback(total: int, specs: dict[str, dict[str, Any]]):
    """A Tune callback printing one line per finished or failed trial."""
    from ray import tune

    class Progress(tune.Callback):
        def __init__(self) -> None:
            self.done = 0
            self.failed: list[str] = []

        def on_trial_complete(self, iteration, trials, trial, **info) -> None:
            self.done += 1
            wall = (trial.last_result or {}).get("wall_s")
            took = f" in {wall:.0f} s" if wall is not None else ""
            print(f"[{self.done}/{total}] {trial.config['run']}: trained{took}", flush=True)

        def on_trial_error(self, iteration, trials, trial, **info) -> None:
            self.done += 1
            name = trial.config["run"]
            self.failed.append(name)
            why = _last_line(Path(specs[name]["log"])) or "see the log"
            print(f"[{self.done}/{total}] {name}: FAILED ({why}); log {specs[name]['log']}", flush=True)

    return Progress()


def run_trials(pending: list[Run], args: argparse.Namespace, out: Path) -> list[str]:
    """Train ``pending`` on Ray Tune; the names of the failed runs.

    KeyboardInterrupt if the sweep was interrupted (Ray kills the running trials' train.py processes; their
    folders are incomplete and are restarted by the next call).
    """
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")  # no live tables: one line per trial instead
    import ray
    import ray.cloudpickle
    import ray.exceptions
    from ray import tune

    specs = {
        run.name: {
            "command": train_command(run, out / "runs" / run.name, args),
            "log": str(out / "logs" / f"{run.name}.log"),
            "cwd": str(HERE),
            "env": thread_env(args.cpus_per_trial),
        }
        for run in pending
    }
    owner = not ray.is_initialized()
    temp_dir = None
    if owner:
        quiet = {"log_to_driver": False, "logging_level": "ERROR"}
        try:
            if args.address:
                ray.init(address=args.address, **quiet)
            else:
                temp_dir = tempfile.mkdtemp(prefix="ray-sweep-", dir="/tmp")  # short: Ray's socket paths are limited
                # a local instance talks over the loopback interface only
                ray.init(
                    num_cpus=args.cpus,
                    include_dashboard=False,
                    _temp_dir=temp_dir,
                    _node_ip_address="127.0.0.1",
                    **quiet,
                )
        except (ConnectionError, TimeoutError, RuntimeError, ValueError, ray.exceptions.RayError) as e:
            if temp_dir is not None:
                shutil.rmtree(temp_dir, ignore_errors=True)
            where = f"--address {args.address}" if args.address else "local Ray"
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise SweepError(f"{where}: ray.init failed: {first}") from None
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # workers need not import this file
    progress = _progress_callback(len(pending), specs)
    try:
        tuner = tune.Tuner(
            tune.with_resources(tune.with_parameters(train_trial, specs=specs), {"cpu": args.cpus_per_trial}),
            param_space={"run": tune.grid_search([run.name for run in pending])},
            tune_config=tune.TuneConfig(
                max_concurrent_trials=args.max_concurrent,
                trial_name_creator=lambda t: t.config["run"],
                trial_dirname_creator=lambda t: t.config["run"],
            ),
            run_config=tune.RunConfig(
                name=f"tune-{dt.datetime.now(dt.timezone.utc):%Y%m%dT%H%M%S}",
                storage_path=str(out / "tune"),
                verbose=0,
                callbacks=[progress],
                failure_config=tune.FailureConfig(max_failures=0),
            ),
        )
        tune_log = logging.getLogger("ray.tune")  # failures are one line each from Progress, not Ray's tracebacks
        level = tune_log.level
        tune_log.setLevel(logging.CRITICAL)
        try:
            tuner.fit()
        finally:
            tune_log.setLevel(level)
    finally:
        ray.cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
        if owner:
            ray.shutdown()
            if temp_dir is not None:
                shutil.rmtree(temp_dir, ignore_errors=True)
    if progress.done < len(pending):  # Tune stops on Ctrl-C (SIGINT) and returns: the rest did not finish
        raise KeyboardInterrupt
    return progress.failed


# ----------------------------------------------------------------- evaluation
def _episode_values(results: list[Any]) -> dict[str, list[float]]:
    """Per-episode metrics of :class:`edt_lab.evaluation.EpisodeMetrics` results."""
    return {
        "return": [float(r.ret) for r in results],
        "final_error": [float(r.final_error) for r in results],
        "success": [float(r.success) for r in results],
        "current_sq_integral": [float(r.current_sq_integral) for r in results],
    }


def _write_json(path: Path, data: Any) -> None:
    """Write JSON atomically (temporary file + os.replace); SweepError naming the path if it cannot."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_text(json.dumps(data, indent=2))
        os.replace(tmp, path)
    except OSError as e:
        raise SweepError(f"cannot write {path}: {e.strerror or e}") from None


def _jsonable(value: Any) -> Any:
    """``json.dumps`` default: a dataclass (e.g. the scenario's ``Field``) as its type and fields, else repr."""
    if is_dataclass(value) and not isinstance(value, type):
        return {"type": type(value).__name__, **asdict(value)}
    return repr(value)


def settings_digest(value: Any) -> str:
    """SHA-256 of ``value`` as canonical JSON (sorted keys; dataclasses by their fields)."""
    text = json.dumps(value, sort_keys=True, default=_jsonable, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def file_digest(path: Path) -> str | None:
    """SHA-256 of the file's bytes (None if it is missing or unreadable)."""
    h = hashlib.sha256()
    try:
        with path.open("rb") as fh:
            for block in iter(functools.partial(fh.read, 1 << 20), b""):
                h.update(block)
    except OSError:
        return None
    return h.hexdigest()


def eval_key(env_kwargs: dict[str, Any], episodes: int, **settings: Any) -> dict[str, Any]:
    """The cache key of an evaluation: the episodes and seeds (``settings``) and a digest of the env's arguments."""
    return {"episodes": episodes, **settings, "env_sha256": settings_digest(env_kwargs)}


def run_inputs(folder: Path) -> dict[str, str | None]:
    """SHA-256 of everything a run's evaluation reads: ``model.zip``, ``model.json`` and the statistics file it
    names (``vecnormalize``; None without one), so an edited config or file is evaluated again."""
    from edt_lab.agents.bundle import resolve_inside

    config = folder / "model.json"
    stats = None
    try:
        name = json.loads(config.read_text()).get("vecnormalize")
        if name is not None:
            stats = resolve_inside(folder, name, "vecnormalize", config)
    except (OSError, ValueError, AttributeError):  # load_agent reports a bad config (the key has its digest)
        pass
    return {
        "model_sha256": file_digest(folder / "model.zip"),
        "config_sha256": file_digest(config),
        "vecnormalize_sha256": file_digest(stats) if stats is not None else None,
    }


def evaluate_cached(
    cache: Path, key: dict[str, Any], make: Callable[[], Any], env_kwargs: dict[str, Any], episodes: int, seed: int
) -> dict[str, list[float]]:
    """Per-episode metrics of the policy ``make()`` on episodes seed.., reused from ``cache`` if its key matches.

    A cache whose key differs (an edited model, config or statistics file, other episodes or env settings) is
    evaluated again, with a one-line note naming what changed.
    """
    from edt_lab.evaluation import evaluate_batched

    key = json.loads(json.dumps(key, default=_jsonable))  # as stored: tuples -> lists
    if cache.exists():
        try:
            data = json.loads(cache.read_text())
            old = data.get("key")
            if old == key:
                return data["episodes"]
            changed = sorted(k for k in {*old, *key} if old.get(k) != key.get(k))
            why = f"{', '.join(changed)} changed"
        except (OSError, ValueError, AttributeError, TypeError):
            why = "unreadable"
        print(f"note: cached evaluation {cache} is stale ({why}); evaluating again", flush=True)
    policy = make()
    values: dict[str, list[float]] = {m: [] for m in METRICS}
    for start in range(0, episodes, EVAL_CHUNK):
        n = min(EVAL_CHUNK, episodes - start)
        _, results = evaluate_batched(env_kwargs, policy, n, seed + start)
        for m, v in _episode_values(results).items():
            values[m].extend(v)
    for m, v in values.items():
        if not np.all(np.isfinite(v)):
            raise SweepError(f"evaluation of {cache.stem} gave non-finite {m}")
    _write_json(cache, {"key": key, "episodes": values})
    return values


def baseline_names(task: str, include_mppi: bool, realistic: bool = False) -> list[str]:
    """The registry's residual bases valid for ``task``, with ``realistic`` (a scenario with a field or circuit,
    docs/model.md E1-E3) also its laws for the realistic plant, plus "mppi" if registered and wanted."""
    from baselines.registry import POLICIES, paper_based_names

    names = list(paper_based_names(task, realistic))
    if include_mppi and "mppi" in POLICIES:
        names.append("mppi")
    return names


def _make_baseline(
    name: str, env_kwargs: dict[str, Any], max_current: float, task: str, seed: int, options: dict[str, Any]
):
    """The registry's policy ``name`` for the env of ``env_kwargs``; bad ``options`` are a SweepError."""
    from baselines.registry import get_policy_spec, make_policy

    options = dict(options)
    if "env_kwargs" in inspect.signature(get_policy_spec(name).factory).parameters:
        options["env_kwargs"] = dict(env_kwargs)  # e.g. MPPI plans with the evaluated env's settings
    try:
        return make_policy(name, max_current, task=task, seed=seed, **options)
    except (TypeError, ValueError) as e:
        raise SweepError(f"policy {name!r}: {e}") from None


def _load_run_agent(model: Path, run: Run) -> Any:
    """The agent of ``model`` (data only), checked to be the run's scenario (SweepError otherwise)."""
    from edt_lab.agents.bundle import load_agent

    try:
        agent = load_agent(model)
    except ValueError as e:
        raise SweepError(f"cannot load {model}: {e}") from None
    if agent.config.get("scenario") != run.scenario:
        raise SweepError(f"{model} was trained on {agent.config.get('scenario')!r}, not {run.scenario!r}")
    return agent


def evaluate_run(
    out: Path, run: Run, cache: Path, key: dict[str, Any], env_kwargs: dict[str, Any], episodes: int, seed: int
) -> dict[str, list[float]]:
    """:func:`evaluate_cached` of the run's final model; the cache key adds :func:`run_inputs` (the digests of
    its model, config and statistics files)."""
    model = out / "runs" / run.name / "model.zip"
    return evaluate_cached(
        cache,
        {**key, **run_inputs(model.parent)},
        functools.partial(_load_run_agent, model, run),
        env_kwargs,
        episodes,
        seed,
    )


def evaluate_sweep(complete: list[Run], args: argparse.Namespace, out: Path) -> dict[str, dict[str, Any]]:
    """Evaluate the baselines and every complete run on the held-out episodes.

    Returns {scenario: {"task", "policies": {label: {"kind", "runs": [run names], "per_seed": {metric: [one list
    of per-episode values per training seed]}, "wall": [training wall time per run, s]}}}}.
    """
    from edt_gym import scenarios
    from edt_gym.vector_env import prefer_sleeping_threads

    prefer_sleeping_threads()  # torch runs in this process
    table: dict[str, dict[str, Any]] = {}
    for name in args.scenario:
        scenario = scenarios.get(name)
        env_kwargs = scenario.env_kwargs()
        max_current = scenario.max_current
        policies: dict[str, Any] = {}
        held_out = eval_key(env_kwargs, args.episodes, test_seed=args.test_seed)
        realistic = env_kwargs.get("field") is not None or env_kwargs.get("circuit") is not None
        for base in baseline_names(scenario.task, not args.no_mppi, realistic):
            t0 = time.perf_counter()
            options = args.mppi_options if base == "mppi" else {}
            episodes = args.mppi_episodes if base == "mppi" else args.episodes  # the planner is costly
            values = evaluate_cached(
                out / "eval" / name / f"{base}.json",
                eval_key(env_kwargs, episodes, test_seed=args.test_seed, policy=base, options=options),
                functools.partial(
                    _make_baseline, base, env_kwargs, max_current, scenario.task, args.test_seed, options
                ),
                env_kwargs,
                episodes,
                args.test_seed,
            )
            kind = "mppi" if base == "mppi" else "base"
            policies[base] = {
                "kind": kind,
                "runs": [],
                "episodes": episodes,
                "per_seed": {m: [values[m]] for m in METRICS},
                "wall": [],
            }
            print(f"evaluated {name} / {base} ({time.perf_counter() - t0:.0f} s)", flush=True)
        for run in (r for r in complete if r.scenario == name):
            cfg = json.loads((out / "runs" / run.name / "model.json").read_text())
            values = evaluate_run(
                out, run, out / "eval" / name / f"{run.name}.json", held_out, env_kwargs, args.episodes, args.test_seed
            )
            entry = policies.setdefault(
                run.label,
                {"kind": "rl" if run.residual == "none" else "residual", "runs": [], "per_seed": {}, "wall": []},
            )
            entry["runs"].append(run.name)
            entry["wall"].append(cfg.get("wall_time_s"))
            for m in METRICS:
                entry["per_seed"].setdefault(m, []).append(values[m])
            print(f"evaluated {name} / {run.name}", flush=True)
        table[name] = {"task": scenario.task, "policies": policies}
    return table


def _reference_base(run: Run, task: str) -> str:
    """The paper law a run is measured against: its own residual base, or the task's law for pure RL."""
    if run.residual != "none":
        return run.residual
    return "model-following" if task == "track" else "decoupling"


def _validation_means(
    folder: Path, env_kwargs: dict[str, Any], max_current: float, task: str, base: str
) -> dict[str, float]:
    """Mean metrics of the baseline ``base`` on the validation episodes (cached in ``folder``)."""
    values = evaluate_cached(
        folder / f"{base}.json",
        eval_key(env_kwargs, VALIDATION_EPISODES, validation_seed=VALIDATION_SEED, policy=base),
        functools.partial(_make_baseline, base, env_kwargs, max_current, task, VALIDATION_SEED, {}),
        env_kwargs,
        VALIDATION_EPISODES,
        VALIDATION_SEED,
    )
    return {m: float(np.mean(v)) for m, v in values.items()}


def best_base(names: list[str], validate: Callable[[str], dict[str, float]]) -> str:
    """The name in ``names`` whose validation means (``validate(name)``) have the highest return (first on ties)."""
    return max(names, key=lambda n: (validate(n)["return"], -names.index(n)))


def _wins(agent: dict[str, float], base: dict[str, float]) -> int:
    """How many of the issue's three criteria (return, final error, success rate) ``agent`` wins over ``base``."""
    return (
        int(agent["return"] > base["return"])
        + int(agent["final_error"] < base["final_error"])
        + int(agent["success"] > base["success"])
    )


def choose_run(group: list[Run], wins: dict[str, int], validation: dict[str, dict[str, float]]) -> Run:
    """The run of ``group`` with the most criteria won, ties broken by the higher mean validation return."""
    return max(group, key=lambda r: (wins[r.name], validation[r.name]["return"]))


def select_models(complete: list[Run], args: argparse.Namespace, out: Path) -> dict[str, dict[str, Any]]:
    """Per scenario and trained policy, the training seed to ship, chosen on the validation episodes only.

    Every complete run and its reference base (:func:`_reference_base`) are evaluated on
    ``VALIDATION_EPISODES`` episodes from ``VALIDATION_SEED`` (disjoint from training and from the held-out
    test seeds; cached in ``OUT/eval/<scenario>/validation/``).  The chosen run wins the most of return,
    final error and success rate against the base on these episodes, ties broken by mean return.  On a
    realistic scenario the base is the best paper-based law on these episodes (:func:`best_base` over the
    scenario's paper-based baselines, :func:`baseline_names`), as the shipped agent must beat it.

    Returns {scenario: {label: {"chosen": run name, "base": name, "base_validation": means,
    "validation": {run name: means}, "wins": {run name: n}}}}.
    """
    from edt_gym import scenarios

    chosen: dict[str, dict[str, Any]] = {}
    for name in args.scenario:
        runs = [r for r in complete if r.scenario == name]
        if not runs:
            continue
        scenario = scenarios.get(name)
        env_kwargs = scenario.env_kwargs()
        max_current = scenario.max_current
        folder = out / "eval" / name / "validation"
        realistic = env_kwargs.get("field") is not None or env_kwargs.get("circuit") is not None
        validate = functools.partial(_validation_means, folder, env_kwargs, max_current, scenario.task)
        key = eval_key(env_kwargs, VALIDATION_EPISODES, validation_seed=VALIDATION_SEED)
        groups: dict[str, list[Run]] = {}
        for run in runs:
            groups.setdefault(run.label, []).append(run)
        for label, group in groups.items():
            base = _reference_base(group[0], scenario.task)
            if realistic:  # measured against the best paper-based law on validation, e.g. the constrained one
                base = best_base(baseline_names(scenario.task, False, realistic=True), validate)
            base_means = validate(base)
            validation, wins = {}, {}
            for run in group:
                values = evaluate_run(
                    out, run, folder / f"{run.name}.json", key, env_kwargs, VALIDATION_EPISODES, VALIDATION_SEED
                )
                validation[run.name] = {m: float(np.mean(v)) for m, v in values.items()}
                wins[run.name] = _wins(validation[run.name], base_means)
            best = choose_run(group, wins, validation)
            chosen.setdefault(name, {})[label] = {
                "chosen": best.name,
                "seed": best.seed,
                "base": base,
                "base_validation": base_means,
                "validation": validation,
                "wins": wins,
            }
            print(f"selected {name} / {label}: {best.name} (wins {wins[best.name]}/3 against {base} on validation)")
    return chosen


def summarise(table: dict[str, dict[str, Any]], args: argparse.Namespace) -> dict[str, Any]:
    """The JSON summary: per scenario and policy, :func:`aggregate` of every metric."""
    settings = summary_settings(args)
    boot = {k: v for k, v in settings["bootstrap"].items() if k != "method"}
    out: dict[str, Any] = {}
    for name, sc in table.items():
        policies = {}
        order = {"base": 0, "mppi": 1, "rl": 2, "residual": 3}
        for label, p in sorted(sc["policies"].items(), key=lambda item: order[item[1]["kind"]]):
            walls = [w for w in p["wall"] if w is not None]
            policies[label] = {
                "kind": p["kind"],
                "runs": p["runs"],
                "seeds": len(p["per_seed"]["return"]),
                "episodes": p.get("episodes", args.episodes),
                "train_wall_time_s": float(np.mean(walls)) if walls else None,
                "metrics": {m: aggregate(p["per_seed"][m], **boot) for m in METRICS},
            }
        fewer = [p.get("episodes", args.episodes) for p in sc["policies"].values() if p["kind"] == "mppi"]
        if fewer and fewer[0] < args.episodes:  # the costly planner ran on the first n episodes only
            n = fewer[0]
            for label, p in sc["policies"].items():
                policies[label]["on_mppi_episodes"] = {
                    "episodes": n,
                    **{
                        m: float(np.mean([v[:n] for v in p["per_seed"][m]]))
                        for m in ("return", "final_error", "success")
                    },
                }
        out[name] = {"task": sc["task"], "policies": policies}
    return {
        "config": {
            **settings,
            "iqm": "25 % trimmed mean over all episodes x seeds (rliable's aggregate_iqm)",
            "command": " ".join(sys.argv),
            "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
            "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}",
        },
        "scenarios": out,
    }


def _ci_text(stats: dict[str, Any], which: str, digits: int = 4, percent: bool = False) -> str:
    f = 100.0 if percent else 1.0
    v, (lo, hi) = stats[which] * f, (stats[f"{which}_ci"][0] * f, stats[f"{which}_ci"][1] * f)
    unit = " %" if percent else ""
    return f"{v:.{digits}g} [{lo:.{digits}g}, {hi:.{digits}g}]{unit}"


def summary_markdown(summary: dict[str, Any]) -> str:
    """The summary as Markdown: one table per scenario."""
    c = summary["config"]
    lines = [
        f"# Sweep summary ({c['algo']}, {c['date']})",
        "",
        f"Held-out episodes: seeds {c['test_seeds'][0]}..{c['test_seeds'][1]} ({c['episodes']} per policy and seed). "
        "Values: IQM (25 % trimmed mean over all episodes x training seeds) or mean, with 95 % percentile-bootstrap "
        "CIs stratified by training seed. Per-seed means show the spread between training seeds.",
        "",
        f"Command: `{c['command']}`",
    ]
    for name, sc in summary["scenarios"].items():
        lines += [
            "",
            f"## {name} ({sc['task']})",
            "",
            "| policy | seeds | return IQM [95 % CI] | return mean [95 % CI] | return per seed | final error IQM [rad] "
            "| success rate | ∫I² dt IQM [A² s] | train time / run |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for label, p in sc["policies"].items():
            m = p["metrics"]
            shown = label if p["episodes"] == c["episodes"] else f"{label} (first {p['episodes']} episodes)"
            wall = p["train_wall_time_s"]
            trained = p["kind"] in ("rl", "residual")
            per_seed = ", ".join(f"{v:.4g}" for v in m["return"]["per_seed_mean"]) if trained else "—"
            lines.append(
                f"| {shown} | {p['seeds'] if p['runs'] else '—'} | {_ci_text(m['return'], 'iqm')} "
                f"| {_ci_text(m['return'], 'mean')} | {per_seed} | {_ci_text(m['final_error'], 'iqm', 3)} "
                f"| {_ci_text(m['success'], 'mean', 3, percent=True)} | {_ci_text(m['current_sq_integral'], 'iqm', 3)} "
                f"| {f'{wall:.0f} s' if wall is not None else '—'} |"
            )
        same = {label: p["on_mppi_episodes"] for label, p in sc["policies"].items() if "on_mppi_episodes" in p}
        if same:
            n = next(iter(same.values()))["episodes"]
            lines += ["", f"On MPPI's episodes (the first {n} of each seed's), means: return / final error / success:"]
            lines += [
                f"- {label}: {v['return']:.4g} / {v['final_error']:.3g} rad / {100 * v['success']:.0f} %"
                for label, v in same.items()
            ]
        picks = summary.get("selection", {}).get(name, {})
        if picks:
            lines += [
                "",
                f"Selected on validation seeds {VALIDATION_SEED}..{VALIDATION_SEED + VALIDATION_EPISODES - 1}:",
            ]
            for label, pick in picks.items():
                v, b = pick["validation"][pick["chosen"]], pick["base_validation"]
                lines.append(
                    f"- {label}: `{pick['chosen']}`, wins {pick['wins'][pick['chosen']]}/3 against {pick['base']} "
                    f"(return {v['return']:.4g} vs {b['return']:.4g}, final error {v['final_error']:.3g} vs "
                    f"{b['final_error']:.3g} rad, success {100 * v['success']:.0f} vs {100 * b['success']:.0f} %)"
                )
    return "\n".join(lines) + "\n"


def summary_figure(summary: dict[str, Any], path: Path) -> None:
    """Per scenario (rows) and metric (columns): each policy's IQM (success: mean) with its 95 % CI as error bar."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = {"base": "0.55", "mppi": "C4", "rl": "C0", "residual": "C1"}
    scen = summary["scenarios"]
    c_episodes = summary["config"]["episodes"]
    most = max(len(sc["policies"]) for sc in scen.values())
    width = max(4.2, 0.5 * most)  # per panel: room for the tick labels of many policies
    fig, axes = plt.subplots(
        len(scen), len(METRICS), figsize=(width * len(METRICS), 3.3 * len(scen)), squeeze=False, constrained_layout=True
    )
    for row, (name, sc) in enumerate(scen.items()):
        labels = list(sc["policies"])
        for col, metric in enumerate(METRICS):
            ax = axes[row, col]
            which = "mean" if metric == "success" else "iqm"
            vals = np.array([sc["policies"][lb]["metrics"][metric][which] for lb in labels])
            cis = np.array([sc["policies"][lb]["metrics"][metric][f"{which}_ci"] for lb in labels]).reshape(-1, 2)
            yerr = np.stack([vals - cis[:, 0], cis[:, 1] - vals]).clip(min=0.0)
            kinds = [sc["policies"][lb]["kind"] for lb in labels]
            ax.bar(range(len(labels)), vals, yerr=yerr, capsize=4, color=[colours[k] for k in kinds])
            ticks = [
                lb if sc["policies"][lb]["episodes"] == c_episodes else f"{lb} (first {sc['policies'][lb]['episodes']})"
                for lb in labels
            ]
            ax.set_xticks(range(len(labels)), ticks, rotation=35, ha="right", rotation_mode="anchor", fontsize=8)
            ax.set_title(f"{name}: {METRIC_TITLES[metric]} ({'mean' if which == 'mean' else 'IQM'})", fontsize=9)
            ax.grid(axis="y", alpha=0.3)
    fig.suptitle(
        "Held-out evaluation, 95 % bootstrap CIs (grey: paper-based laws, purple: MPPI, blue: RL, orange: residual)"
    )
    fig.savefig(path, dpi=100)
    plt.close(fig)


# ------------------------------------------------------------------------ CLI
def _positive_int(value: str) -> int:
    try:
        n = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {value!r}") from None
    if n <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {n}")
    return n


def build_parser() -> argparse.ArgumentParser:
    class Parser(argparse.ArgumentParser):
        def error(self, message: str) -> None:
            raise SweepError(message)

    p = Parser(
        description="Sweep train.py over scenarios x residual bases x seeds on Ray Tune; evaluate and aggregate.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--algo", choices=ALGOS, default="ppo")
    p.add_argument("--scenario", nargs="+", default=list(DEFAULT_SCENARIOS), help="scenarios of edt_gym.scenarios")
    p.add_argument("--residual", nargs="+", choices=RESIDUALS, default=list(RESIDUALS), help="residual bases")
    p.add_argument("--seeds", type=_positive_int, default=3, help="training seeds per pair: 0 .. N-1")
    p.add_argument("--timesteps", type=_positive_int, help="steps per run (default: the YAML's n_timesteps)")
    p.add_argument("--n-envs", type=_positive_int, help="train.py --n-envs (default: train.py's)")
    p.add_argument("--vec", choices=("dummy", "subproc", "native"), help="train.py --vec (default: train.py's)")
    p.add_argument("--hyperparams", nargs="*", default=[], metavar="KEY=VALUE", help="passed to train.py")
    p.add_argument("--episodes", type=_positive_int, default=100, help="held-out evaluation episodes (>= 2)")
    p.add_argument("--test-seed", type=int, default=TEST_SEED, help="first held-out episode seed")
    p.add_argument("--out", type=Path, default=Path("runs/sweep"), help="sweep folder")
    p.add_argument(
        "--address",
        help=f"an existing Ray cluster ('auto', HOST:PORT or ray://HOST:10001; it must answer within "
        f"{ADDRESS_TIMEOUT_S:g} s); default: local",
    )
    p.add_argument("--cpus", type=_positive_int, default=os.cpu_count() or 1, help="CPUs of the local Ray instance")
    p.add_argument("--cpus-per-trial", type=_positive_int, default=1, help="CPUs (and numba/torch threads) per trial")
    p.add_argument("--max-concurrent", type=_positive_int, help="at most this many trials at once (default: by CPUs)")
    p.add_argument(
        "--bootstrap", type=_positive_int, default=2000, help=f"bootstrap resamples per CI (>= {MIN_BOOTSTRAP})"
    )
    p.add_argument(
        "--overwrite", action="store_true", help="replace OUT/summary.* written by a sweep with other settings"
    )
    p.add_argument("--eval-only", action="store_true", help="train nothing: evaluate and aggregate the finished runs")
    p.add_argument("--no-mppi", action="store_true", help="do not evaluate the MPPI planner (if registered)")
    p.add_argument(
        "--mppi-episodes",
        type=_positive_int,
        help="held-out episodes for MPPI: the first N of --episodes' seeds (default: all; MPPI costs ~1e4 "
        "env-steps per decision)",
    )
    p.add_argument(
        "--mppi-option", nargs="*", default=[], metavar="KEY=VALUE", help="MPPI constructor options (YAML values)"
    )
    return p


def validate(args: argparse.Namespace) -> list[Run]:
    """Check every argument before any work; the runs of the grid (SweepError otherwise)."""
    from edt_gym import scenarios

    for name in args.scenario:
        try:
            scenarios.get(name)
        except ValueError as e:
            raise SweepError(str(e)) from None
    args.scenario = list(dict.fromkeys(args.scenario))
    args.residual = list(dict.fromkeys(args.residual))
    if not str(args.out).strip() or args.out == Path():
        raise SweepError("--out must name the sweep folder, got an empty path")  # Path("") is the current folder
    if args.address is not None and not args.address.strip():
        raise SweepError("--address is empty; leave it out for a local Ray")
    if args.bootstrap < MIN_BOOTSTRAP:
        raise SweepError(
            f"--bootstrap must be at least {MIN_BOOTSTRAP} resamples for a 95 % interval, got {args.bootstrap}"
        )
    if args.episodes < 2:
        raise SweepError(f"--episodes must be at least 2 (the bootstrap resamples episodes), got {args.episodes}")
    end = args.test_seed + args.episodes
    if args.test_seed < TEST_SEED or end > EVAL_CALLBACK_OFFSET:
        raise SweepError(
            f"--test-seed {args.test_seed} with --episodes {args.episodes} must stay in [{TEST_SEED}, "
            f"{EVAL_CALLBACK_OFFSET}): seeds below are training/validation seeds, above train.py's evaluation seeds"
        )
    if args.out.exists() and not args.out.is_dir():
        raise SweepError(f"--out {str(args.out)!r} is a file")
    if args.cpus_per_trial > args.cpus and not args.address:
        raise SweepError(f"--cpus-per-trial {args.cpus_per_trial} exceeds --cpus {args.cpus}")
    if args.mppi_episodes is None:
        args.mppi_episodes = args.episodes
    if not 2 <= args.mppi_episodes <= args.episodes:
        raise SweepError(f"--mppi-episodes must be in [2, --episodes = {args.episodes}], got {args.mppi_episodes}")
    args.overrides = parse_overrides(args.hyperparams)
    if not TRAIN_SCRIPT.is_file():
        raise SweepError(
            f"no train.py at {TRAIN_SCRIPT}: sweeps run from a checkout (pip install -e . there; or python sweep.py)"
        )
    recipes = check_recipes(args.algo, args.scenario, args.hyperparams)  # train.py's check, before Ray starts
    n_envs = args.n_envs or max(int(hp.get("n_envs", 1)) for hp in recipes)
    if args.seeds + n_envs > VALIDATION_SEED:  # trial seed s trains on seeds s .. s + n_envs - 1
        raise SweepError(
            f"--seeds {args.seeds} with {n_envs} envs per run would reach the validation seeds from {VALIDATION_SEED}"
        )
    args.mppi_options = parse_overrides(args.mppi_option, "--mppi-option")
    if args.mppi_options and not args.no_mppi:
        from baselines.registry import POLICIES

        if "mppi" not in POLICIES:
            raise SweepError("--mppi-option given, but baselines.registry has no 'mppi' policy")
        first = scenarios.get(args.scenario[0])
        _make_baseline("mppi", first.env_kwargs(), first.max_current, first.task, args.test_seed, args.mppi_options)
    runs, notes = build_grid(args.scenario, args.residual, args.algo, args.seeds, lambda s: scenarios.get(s).task)
    for note in notes:
        print(f"note: {note}")
    if not runs:
        raise SweepError("no valid (scenario, residual) pair: model-following needs a tracking scenario (track-*)")
    if args.address is not None and not args.eval_only:
        check_address(args.address)
    return runs


def summary_settings(args: argparse.Namespace) -> dict[str, Any]:
    """The settings a summary's numbers depend on (``config`` keys :data:`SUMMARY_SETTINGS` of summary.json)."""
    return {
        "algo": args.algo,
        "scenarios": list(args.scenario),
        "residuals": list(args.residual),
        "seeds": args.seeds,
        "timesteps": args.timesteps,
        "hyperparams": list(args.hyperparams),
        "episodes": args.episodes,
        "test_seeds": [args.test_seed, args.test_seed + args.episodes - 1],
        "bootstrap": {
            "confidence": 0.95,
            "n_resamples": args.bootstrap,
            "seed": 0,
            "method": "percentile, stratified by training seed (episodes resampled within each seed)",
        },
        "mppi": None if args.no_mppi else {"episodes": args.mppi_episodes, "options": args.mppi_options},
    }


def check_summary(out: Path, args: argparse.Namespace) -> None:
    """SweepError unless ``out`` has no summary, or one of a sweep with the same settings, or ``--overwrite``.

    A rerun of the same command refreshes its summary; another sweep's summary is not replaced silently.
    """
    path = out / "summary.json"
    if args.overwrite or not (path.exists() or path.is_symlink()):
        return
    try:
        old = json.loads(path.read_text())["config"]
        old = {k: old[k] for k in SUMMARY_SETTINGS if k in old}
    except (OSError, ValueError, KeyError, TypeError):
        raise SweepError(f"{path} is not a readable sweep summary; use another --out or --overwrite") from None
    new = json.loads(json.dumps(summary_settings(args), default=_jsonable))
    changed = [k for k in SUMMARY_SETTINGS if k in old and old[k] != new[k]]
    if changed:
        k = changed[0]
        raise SweepError(
            f"{path} is the summary of a sweep with other settings ({', '.join(changed)}: {k} was {old[k]!r}, "
            f"now {new[k]!r}); use another --out or --overwrite to replace it"
        )


def sweep(args: argparse.Namespace) -> int:
    """Train what is missing, evaluate, aggregate; 0 if every run of the grid is complete, else 1."""
    runs = validate(args)
    out = args.out.resolve()
    try:
        (out / "runs").mkdir(parents=True, exist_ok=True)
    except OSError as e:
        where = f" ({e.filename})" if e.filename and Path(e.filename) != out else ""
        raise SweepError(f"cannot create --out {str(args.out)!r}{where}: {e.strerror}") from None
    if not os.access(out, os.W_OK):
        raise SweepError(f"--out {str(args.out)!r} is not writable")
    states = {run: _state(out, run, args) for run in runs}
    check_summary(out, args)  # before anything is trained, moved or written
    complete = [r for r in runs if states[r][0] == "complete"]
    pending = [r for r in runs if states[r][0] != "complete"]
    where = args.address or f"local Ray, {args.cpus} CPUs, {args.cpus_per_trial} per trial"
    print(f"sweep: {len(runs)} runs, {len(complete)} complete (not rerun), {len(pending)} to train ({where}) -> {out}")
    failed: list[str] = []
    if args.eval_only:
        for run in pending:
            print(f"note: {run.name} is not complete ({states[run][1]}); left out of the summary")
    elif pending:
        stamp = f"{dt.datetime.now(dt.timezone.utc):%Y%m%dT%H%M%S}"
        for run in pending:
            state, why = states[run]
            if state == "partial":
                aside = out / "partial" / f"{run.name}-{stamp}"
                aside.parent.mkdir(parents=True, exist_ok=True)
                shutil.move(str(out / "runs" / run.name), str(aside))
                print(f"note: {run.name} was incomplete ({why}); moved to {aside} and restarted")
        failed = run_trials(pending, args, out)
        states = {run: _state(out, run, args) for run in runs}
        complete = [r for r in runs if states[r][0] == "complete"]
    table = evaluate_sweep(complete, args, out)
    summary = summarise(table, args)
    summary["config"]["missing_runs"] = [r.name for r in runs if r not in complete]
    summary["selection"] = select_models(complete, args, out)
    _write_json(out / "summary.json", summary)
    try:
        (out / "summary.md").write_text(summary_markdown(summary))
        summary_figure(summary, out / "summary.png")
    except OSError as e:
        raise SweepError(f"cannot write the summary in {out}: {e.strerror or e}") from None
    print(f"wrote {out / 'summary.json'}, summary.md, summary.png")
    if failed or len(complete) < len(runs):
        print(f"sweep: {len(runs) - len(complete)} run(s) not complete: {', '.join(summary['config']['missing_runs'])}")
        return 1
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    try:
        return sweep(build_parser().parse_args(argv))
    except SweepError as e:
        print(f"sweep.py: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("sweep.py: interrupted; rerun the same command to continue (finished runs are kept)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
