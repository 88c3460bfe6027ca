"""The sweep's grid and runs: which (scenario, residual, seed) runs there are, whether a run folder holds a
finished run of the recipe, and the Ray Tune trials that train the others with ``python -m edt_lab.training``.

A trial runs the training package's command in a subprocess of the Ray worker (a fresh interpreter per run:
its own torch threads and signal handling, and Ctrl-C saves an interrupted model as for any edt-train run),
with this package's source root on ``PYTHONPATH`` so that it runs the same ``edt_lab`` as the sweep.

A local Ray instance is sized to the machine: its object store (the trials pass a run name in and a wall time
out, nothing more) is :func:`object_store_bytes`, small and within the available memory and the address-space
limit (``ulimit -v``), where Ray's default (30 % of the memory) cannot be mapped and its workers die.  The sweep
stops with one line (:class:`TrialWatch`) when a Ray worker dies under a trial, or when trials wait and none
runs for :data:`STALL_TIMEOUT_S` (Ray cannot start its workers), instead of waiting silently; and it removes
its temporary Ray folder (``/tmp/ray-sweep-PID-*``) on exit, Ctrl-C and SIGTERM (and those of sweeps that were
killed, at the next start).
"""

from __future__ import annotations

import contextlib
import ctypes
import datetime as dt
import json
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from edt_lab._cli import UserError
from edt_lab._io import holds_files, pid_alive

__all__ = [
    "ADDRESS_TIMEOUT_S",
    "OBJECT_STORE_BYTES",
    "RAY_CLIENT_PORT",
    "RAY_INIT_TIMEOUT_S",
    "SOURCE_ROOT",
    "STALL_TIMEOUT_S",
    "TRAIN_MODULE",
    "Run",
    "SweepError",
    "SweepSettings",
    "TrialWatch",
    "build_grid",
    "check_address",
    "check_recipes",
    "object_store_bytes",
    "ray_init_kwargs",
    "remove_stale_temp_dirs",
    "run_state",
    "run_trials",
    "thread_env",
    "train_command",
    "worker_death",
]

#: The folder that holds the ``edt_lab`` package the sweep runs (the checkout, or site-packages): the trials
#: run there, with it on ``PYTHONPATH``.
SOURCE_ROOT = Path(__file__).resolve().parents[2]
TRAIN_MODULE = "edt_lab.training"  # a trial runs ``python -m edt_lab.training ...`` (edt-train)
ADDRESS_TIMEOUT_S = 5.0  # --address must answer (TCP) within this; ray.init retries an unreachable one for minutes
RAY_CLIENT_PORT = 10001  # ray://HOST without a port
#: A local Ray's object store (bytes) when memory allows: the sweep passes little data through it.
OBJECT_STORE_BYTES = 256 * 1024 * 1024
#: Ray's smallest object store (``ray_constants.OBJECT_STORE_MINIMUM_MEMORY_BYTES``, bytes).
RAY_MIN_OBJECT_STORE_BYTES = 75 * 1024 * 1024
#: Trials waiting (pending) while none runs for this long (s): Ray cannot start its workers; the sweep stops.
STALL_TIMEOUT_S = 240.0
#: A local ``ray.init`` must return within this (s); under a memory limit it can wait forever.
RAY_INIT_TIMEOUT_S = 180.0
TEMP_PREFIX = "ray-sweep-"  # the local Ray's temporary folder: /tmp/ray-sweep-PID-XXXX (short: socket paths)


class SweepError(UserError):
    """A user error of edt-sweep, reported as one line."""


@dataclass(frozen=True)
class SweepSettings:
    """A sweep's checked settings (built once by :func:`edt_lab.sweep.cli.settings_from_args`; never changed).

    ``scenarios``: the :class:`edt_gym.scenarios.Scenario` objects, in order, duplicates dropped; ``hyperparams``:
    the ``--hyperparams`` items as given (passed to the trials, recorded in the summary); ``recipes``: the checked
    hyperparameters per scenario name (:func:`check_recipes`: the recipe with ``--hyperparams``, as the trials'
    edt-train reads it); ``mppi_options``: the parsed ``--mppi-option`` items; the other fields are the flags.
    """

    algo: str
    scenarios: tuple[Any, ...]
    residuals: tuple[str, ...]
    seeds: int
    timesteps: int | None
    n_envs: int | None
    vec: str | None
    hyperparams: tuple[str, ...]
    recipes: dict[str, dict[str, Any]]
    episodes: int
    test_seed: int
    out: Path
    address: str | None
    cpus: int
    cpus_per_trial: int
    max_concurrent: int | None
    bootstrap: int
    overwrite: bool
    eval_only: bool
    no_mppi: bool
    mppi_episodes: int
    mppi_options: dict[str, Any]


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
    scenarios: Sequence[str], residuals: Sequence[str], algo: str, seeds: int, config_of: Callable[[str], Any]
) -> tuple[list[Run], list[str]]:
    """The valid runs of scenarios x residuals x seeds 0..seeds-1, and a note per skipped (scenario, residual)
    (:func:`baselines.registry.residual_base_mismatch` of the scenario's ``config_of(scenario)``)."""
    from baselines.registry import residual_base_mismatch

    runs, notes = [], []
    for scenario in scenarios:
        for residual in residuals:
            why = None if residual == "none" else residual_base_mismatch(residual, config_of(scenario))
            if why:
                notes.append(f"skipping {scenario} x {residual}: {why}")
                continue
            runs.extend(Run(scenario, residual, algo, s) for s in range(seeds))
    return runs, notes


def _agrees(stored: Any, want: Any) -> bool:
    """Whether a run's stored hyperparameter value is the requested one: equal, except that a requested mapping
    must agree on its own keys only (a resumed run stores its model's read-back ``policy_kwargs``, SB3's defaults
    beside them).  Both sides are parsed alike (:mod:`edt_lab.training.recipe`): ``3e-4`` is a float in both.
    """
    if isinstance(want, dict):
        return isinstance(stored, dict) and all(_agrees(stored.get(k), v) for k, v in want.items())
    return stored == want


def check_recipes(algo: str, scenarios: Sequence[str], hyperparams: Sequence[str]) -> dict[str, dict[str, Any]]:
    """edt-train's own check of each scenario's recipe, first as the YAML has it, then with ``--hyperparams``.

    Unknown keys and bad values (a negative ``n_steps``, a malformed ``policy_kwargs``) are a SweepError naming
    the culprit (``hyperparams/<algo>.yml`` or ``--hyperparams``), before Ray starts.  Returns the checked
    hyperparameters per scenario (:func:`edt_lab.training.recipe.load_hyperparams`: what the trials train with).
    """
    from edt_lab.training import recipe

    checked = {}
    for scenario in scenarios:
        for overrides, where in (([], f"hyperparams/{algo}.yml ({scenario})"), (list(hyperparams), "--hyperparams")):
            if where == "--hyperparams" and not overrides:
                continue
            try:
                hp = recipe.load_hyperparams(algo, scenario, overrides)
            except recipe.TrainError as e:
                raise SweepError(f"{where}: {e}") from None
            except (OSError, ValueError, TypeError, AttributeError, yaml.YAMLError) as e:
                raise SweepError(f"{where}: train.py cannot read the recipe: {str(e).splitlines()[0]}") from None
        checked[scenario] = hp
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
    (the run's checked recipe, :func:`check_recipes`).
    """
    if not folder.exists() or (folder.is_dir() and not holds_files(folder)):  # a killed run's lock file is no run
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
        if not _agrees(hp.get(key), json.loads(json.dumps(want, default=str))):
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


def train_command(run: Run, folder: Path, settings: SweepSettings) -> list[str]:
    """The edt-train command line of one trial (``python -m edt_lab.training``)."""
    cmd = [sys.executable, "-m", TRAIN_MODULE, "--algo", run.algo, "--scenario", run.scenario]
    cmd += ["--residual", run.residual, "--seed", str(run.seed), "--out", str(folder), "--no-progress"]
    cmd += ["--torch-threads", str(settings.cpus_per_trial)]
    if settings.timesteps is not None:
        cmd += ["--timesteps", str(settings.timesteps)]
    if settings.n_envs is not None:
        cmd += ["--n-envs", str(settings.n_envs)]
    if settings.vec is not None:
        cmd += ["--vec", settings.vec]
    if settings.hyperparams:
        cmd += ["--hyperparams", *settings.hyperparams]
    return cmd


def trial_env(cpus: int) -> dict[str, str]:
    """A trial's extra environment: :func:`thread_env` and ``PYTHONPATH`` led by :data:`SOURCE_ROOT` (the trial
    imports the ``edt_lab`` this sweep runs)."""
    path = os.pathsep.join(p for p in (str(SOURCE_ROOT), os.environ.get("PYTHONPATH")) if p)
    return {**thread_env(cpus), "PYTHONPATH": path}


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
    """Ray Tune function trainable: one edt-train run (``python -m edt_lab.training``) as a subprocess; reports
    its wall time.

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


def _available_memory() -> int | None:
    """The memory available to new processes (bytes; ``MemAvailable`` of /proc/meminfo), None if unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _address_space_limit() -> int | None:
    """The soft ``RLIMIT_AS`` (``ulimit -v``, bytes), None if unlimited or unknown."""
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    except (ImportError, OSError, ValueError):
        return None
    return None if soft == resource.RLIM_INFINITY or soft < 0 else int(soft)


def object_store_bytes(available: int | None = None, address_space: int | None = None) -> int:
    """The object store of a local Ray (bytes): :data:`OBJECT_STORE_BYTES`, at most a tenth of the ``available``
    memory and a sixteenth of the ``address_space`` limit (every Ray worker maps the whole store).

    ``available`` / ``address_space`` default to this machine's (:func:`_available_memory`, ``RLIMIT_AS``).
    SweepError (one line) if that leaves less than Ray's minimum (:data:`RAY_MIN_OBJECT_STORE_BYTES`).
    """
    available = _available_memory() if available is None else available
    address_space = _address_space_limit() if address_space is None else address_space
    size = OBJECT_STORE_BYTES
    if available:
        size = min(size, available // 10)
    if address_space:
        size = min(size, address_space // 16)
    if size < RAY_MIN_OBJECT_STORE_BYTES:
        mib = 1024 * 1024
        parts = [f"{available / mib:,.0f} MiB available" if available else None]
        parts.append(f"an address-space limit (ulimit -v) of {address_space / mib:,.0f} MiB" if address_space else None)
        raise SweepError(
            f"too little memory for a local Ray ({', '.join(p for p in parts if p)}): its object store needs "
            f"{RAY_MIN_OBJECT_STORE_BYTES // mib} MiB, at most a tenth of the memory and a sixteenth of the limit"
        )
    return int(size)


class TrialWatch:
    """What the sweep knows of its trials while Tune runs them, and whether it must stop (:meth:`check`).

    Fed by the Tune callback (:meth:`started`, :meth:`finished`, :meth:`failed`); read by a Tune stopper every
    step of Tune's loop.  Fatal (``fatal`` set, the sweep stops with that one line): a trial's Ray worker died
    (an error that is not train.py's own exit status), or trials pending while none runs for ``stall_s``
    seconds (Ray cannot start its workers: memory, a lost node, a cluster without the CPUs).
    """

    def __init__(self, total: int, stall_s: float = STALL_TIMEOUT_S, clock: Callable[[], float] = time.monotonic):
        self.total, self.stall_s, self.clock = total, stall_s, clock
        self.running: set[str] = set()
        self.trained: list[str] = []
        self.failed_runs: list[str] = []
        self.fatal: str | None = None
        self.last_change = clock()

    @property
    def ended(self) -> int:
        """Trials that ended (trained or failed)."""
        return len(self.trained) + len(self.failed_runs)

    def started(self, name: str) -> None:
        self.running.add(name)
        self.last_change = self.clock()

    def finished(self, name: str) -> None:
        self.running.discard(name)
        self.trained.append(name)
        self.last_change = self.clock()

    def failed(self, name: str, worker_died: str | None = None) -> None:
        """Trial ``name`` failed; ``worker_died``: the description of its Ray worker's death, if it was that."""
        self.running.discard(name)
        self.failed_runs.append(name)
        self.last_change = self.clock()
        if worker_died and self.fatal is None:
            self.fatal = (
                f"the Ray worker of trial {name} died ({worker_died}); stopping the sweep -- under a memory limit "
                "(ulimit -v) give the trials more memory or fewer at once (--max-concurrent)"
            )

    def check(self) -> str | None:
        """The fatal reason to stop now, or None."""
        if self.fatal is None and not self.running and self.ended < self.total:
            waited = self.clock() - self.last_change
            if waited > self.stall_s:
                self.fatal = (
                    f"no trial ran for {waited:.0f} s while {self.total - self.ended} waited: Ray could not start "
                    "its workers (too little memory, ulimit -v?, or a cluster without free CPUs); stopping the sweep"
                )
        return self.fatal


def worker_death(error: BaseException | str | None) -> str | None:
    """A one-line description if ``error`` (a failed trial's exception, or the text Tune wrote of it) is its Ray
    worker's death rather than train.py's exit status (which :func:`train_trial` raises as
    ``RuntimeError("train.py exited ...")``), else None.  An unknown error (None) counts as the worker's."""
    if error is None:
        return "the trial ended without a result or an error from train.py"
    if isinstance(error, str):
        if "train.py exited with" in error:
            return None
        lines = [ln.strip() for ln in error.splitlines() if ln.strip() and not ln.startswith("Failure #")]
        text = " ".join(" ".join(lines).split())
        return text[:200] or "an error without a message"
    cause: BaseException = error
    as_cause = getattr(error, "as_instanceof_cause", None)
    if callable(as_cause):
        with contextlib.suppress(Exception):
            cause = as_cause()
    if "train.py exited with" in str(cause):
        return None
    text = " ".join(str(cause).split())
    return f"{type(cause).__name__}: {text[:200]}" if text else type(cause).__name__


def _trial_error(trial: Any) -> BaseException | str | None:
    """A failed Tune trial's error: the exception Tune pickled, else the text it wrote (both in the trial's local
    folder, written before the callbacks run), else None."""
    import ray.cloudpickle

    for attr in ("pickled_error_file", "error_file"):
        path = getattr(trial, attr, None)
        if not path or not Path(path).is_file():
            continue
        try:
            if attr == "pickled_error_file":
                with open(path, "rb") as fh:
                    return ray.cloudpickle.load(fh)  # Tune's own file of this run, not a user's
            return Path(path).read_text(errors="replace")
        except Exception:  # unreadable: try the next form
            continue
    try:
        return trial.get_pickled_error() or trial.get_error()
    except Exception:
        return None


def _progress_callback(total: int, specs: dict[str, dict[str, Any]], watch: TrialWatch):
    """A Tune callback printing one line per finished or failed trial, and feeding ``watch``."""
    from ray import tune

    class Progress(tune.Callback):
        def on_trial_start(self, iteration, trials, trial, **info) -> None:
            watch.started(trial.config["run"])

        def on_trial_complete(self, iteration, trials, trial, **info) -> None:
            wall = (trial.last_result or {}).get("wall_s")
            if wall is None:  # stopped (the sweep ends), not trained
                watch.running.discard(trial.config["run"])
                return
            watch.finished(trial.config["run"])
            print(f"[{watch.ended}/{total}] {trial.config['run']}: trained in {wall:.0f} s", flush=True)

        def on_trial_error(self, iteration, trials, trial, **info) -> None:
            name = trial.config["run"]
            died = worker_death(_trial_error(trial))
            watch.failed(name, died)
            why = died or _last_line(Path(specs[name]["log"])) or "see the log"
            print(f"[{watch.ended}/{total}] {name}: FAILED ({why}); log {specs[name]['log']}", flush=True)

    return Progress()


def _stopper(watch: TrialWatch):
    """A Tune stopper that ends the whole experiment once ``watch`` is fatal (checked every step of Tune's loop)."""
    from ray import tune

    class Watchdog(tune.Stopper):
        def __call__(self, trial_id, result) -> bool:
            return False

        def stop_all(self) -> bool:
            return watch.check() is not None

    return Watchdog()


def remove_stale_temp_dirs(root: Path = Path("/tmp")) -> list[Path]:
    """Remove the temporary Ray folders (``ray-sweep-PID-*``) of sweeps whose process is gone (killed);
    returns them."""
    removed = []
    for folder in root.glob(f"{TEMP_PREFIX}*"):
        pid_text = folder.name[len(TEMP_PREFIX) :].split("-", 1)[0]
        if not pid_text.isdigit() or pid_alive(int(pid_text)) or not folder.is_dir() or folder.is_symlink():
            continue
        try:
            if folder.stat().st_uid != os.getuid():
                continue
        except OSError:
            continue
        shutil.rmtree(folder, ignore_errors=True)
        removed.append(folder)
    return removed


@contextlib.contextmanager
def _sigterm_as_sigint():
    """While the block runs (in the main thread), SIGTERM acts as Ctrl-C: Tune stops the trials and every
    ``finally`` runs (the temporary Ray folder is removed) instead of the process dying at once."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def as_sigint(signum, frame) -> None:
        handler = signal.getsignal(signal.SIGINT)  # Tune's own while it runs (it stops the trials), else Ctrl-C's
        if callable(handler):
            handler(signal.SIGINT, frame)
        else:
            raise KeyboardInterrupt

    previous = signal.getsignal(signal.SIGTERM)
    signal.signal(signal.SIGTERM, as_sigint)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def _deadline(seconds: float):
    """Interrupt the main thread (a real SIGINT, which also wakes a blocking call) if the block runs longer than
    ``seconds``; yields a dict whose ``"expired"`` says whether it did."""
    import threading

    state = {"expired": False}
    main = threading.main_thread().ident
    # Ctrl-C's own handler while the block runs: a SIGINT handler that does not raise (ignored, or another
    # library's left in place in this process) would let the block run on past its deadline.
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.getsignal(signal.SIGINT) if in_main else None
    if in_main:
        signal.signal(signal.SIGINT, signal.default_int_handler)

    def expire() -> None:
        state["expired"] = True
        signal.pthread_kill(main, signal.SIGINT)

    timer = threading.Timer(seconds, expire)
    timer.daemon = True
    timer.start()
    try:
        yield state
    finally:
        timer.cancel()
        if in_main and previous is not None:
            signal.signal(signal.SIGINT, previous)


def ray_init_kwargs(settings: SweepSettings, temp_dir: str | None) -> dict[str, Any]:
    """The keyword arguments of ``ray.init`` for the sweep: a cluster's address, or a local instance on
    ``settings.cpus`` CPUs over the loopback interface, in ``temp_dir``, with :func:`object_store_bytes`."""
    quiet = {"log_to_driver": False, "logging_level": "ERROR"}
    if settings.address:
        return {"address": settings.address, **quiet}
    return {
        "num_cpus": settings.cpus,
        "include_dashboard": False,
        "object_store_memory": object_store_bytes(),
        "_temp_dir": temp_dir,
        "_node_ip_address": "127.0.0.1",
        **quiet,
    }


def run_trials(pending: list[Run], settings: SweepSettings, out: Path) -> list[str]:
    """Train ``pending`` on Ray Tune; the names of the failed runs.

    KeyboardInterrupt if the sweep was interrupted (Ctrl-C or SIGTERM: Ray stops the running trials' train.py
    processes; their folders are incomplete and are restarted by the next call); SweepError (one line) if a
    Ray worker died or Ray could not start its workers (:class:`TrialWatch`), or a local Ray did not start
    within :data:`RAY_INIT_TIMEOUT_S`.  The local Ray's temporary folder is removed in every case.
    """
    return _run_trials(pending, settings, out)


def _run_trials(pending: list[Run], settings: SweepSettings, out: Path) -> list[str]:
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")  # no live tables: one line per trial instead
    import ray
    import ray.exceptions

    specs = {
        run.name: {
            "command": train_command(run, out / "runs" / run.name, settings),
            "log": str(out / "logs" / f"{run.name}.log"),
            "cwd": str(SOURCE_ROOT),
            "env": trial_env(settings.cpus_per_trial),
        }
        for run in pending
    }
    owner = not ray.is_initialized()
    temp_dir = None
    try:
        if owner:
            if not settings.address:
                remove_stale_temp_dirs()
                temp_dir = tempfile.mkdtemp(prefix=f"{TEMP_PREFIX}{os.getpid()}-", dir="/tmp")
            kwargs = ray_init_kwargs(settings, temp_dir)
            where = f"--address {settings.address}" if settings.address else "local Ray"
            try:
                with _sigterm_as_sigint(), _deadline(RAY_INIT_TIMEOUT_S) as deadline:
                    ray.init(**kwargs)
            except KeyboardInterrupt:
                if deadline["expired"]:
                    raise SweepError(
                        f"{where} did not start within {RAY_INIT_TIMEOUT_S:g} s (too little memory, ulimit -v?)"
                    ) from None
                raise
            except (ConnectionError, TimeoutError, RuntimeError, ValueError, ray.exceptions.RayError) as e:
                first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
                raise SweepError(f"{where}: ray.init failed: {first}") from None
        with _sigterm_as_sigint():  # again: ray.init replaced the process's SIGTERM handler with its own (abort)
            return _tune(pending, settings, out, specs)
    finally:
        if owner:
            with contextlib.suppress(Exception):
                ray.shutdown()
        if temp_dir is not None:
            shutil.rmtree(temp_dir, ignore_errors=True)


def _tune(pending: list[Run], settings: SweepSettings, out: Path, specs: dict[str, dict[str, Any]]) -> list[str]:
    import ray.cloudpickle
    from ray import tune

    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # workers need not import this file
    watch = TrialWatch(len(pending))
    try:
        tuner = tune.Tuner(
            tune.with_resources(tune.with_parameters(train_trial, specs=specs), {"cpu": settings.cpus_per_trial}),
            param_space={"run": tune.grid_search([run.name for run in pending])},
            tune_config=tune.TuneConfig(
                max_concurrent_trials=settings.max_concurrent,
                trial_name_creator=lambda t: t.config["run"],
                trial_dirname_creator=lambda t: t.config["run"],
            ),
            run_config=tune.RunConfig(
                name=f"tune-{dt.datetime.now(dt.timezone.utc):%Y%m%dT%H%M%S}",
                storage_path=str(out / "tune"),
                verbose=0,
                callbacks=[_progress_callback(len(pending), specs, watch)],
                stop=_stopper(watch),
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
    if watch.fatal is not None:
        raise SweepError(watch.fatal)
    if watch.ended < len(pending):  # Tune stops on Ctrl-C (SIGINT) and returns: the rest did not finish
        raise KeyboardInterrupt
    return watch.failed_runs
