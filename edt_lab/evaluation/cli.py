"""edt-eval: reproduce the paper's simulations and compare policies on the environment.

    edt-eval paper [--out DIR] [--orbits 3] [--overwrite]
    edt-eval env [--task {stabilize,track} | --scenario NAME] --policy NAME [--policy NAME ...]
                 [--policy-option NAME.KEY=VALUE ...] --episodes N --seed S [--json FILE] [--out DIR]

A policy NAME is one of :data:`baselines.registry.POLICIES` or the path of a model saved by ``train.py``
(``*.zip`` with its ``.json`` config beside it).  A trained model is evaluated on the environment of its
config unless ``--scenario``/``--task`` say otherwise (then a warning is printed and recorded in the JSON);
a scenario whose observations differ from the model's (the realistic plant adds the current bounds and the
field phase) is refused.  Model files are loaded as data within the bounds of :mod:`edt_lab.agents.bundle`.
Every output path is checked (and the ``--out`` folder created) before any simulation: not empty, not a
directory, not under a file, in a folder where a file can really be created, and not the same file as another
output of the command; existing result files are never overwritten without ``--overwrite``.  On the realistic
plant (a field or a circuit, docs/model.md E1-E3) the "environment:" line names the field and the circuit,
the table adds the supplies' energy and the figure draws each step's feasible currents.  Errors are one line
(``--debug`` shows the traceback).  Metrics: :mod:`edt_lab.evaluation.metrics`.  Also
``python -m edt_lab.evaluation``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines.registry import POLICIES, get_policy_spec, make_policy, policy_options
from edt_gym.config import EnvConfig
from edt_lab._cli import ArgumentParser, UserError, echo, json_loads, parse_key_values, run_command
from edt_lab.evaluation.metrics import INTERVAL_KEYS, SUMMARY_KEYS
from edt_lab.evaluation.paper import (
    MAX_ORBITS,
    PAPER_COLUMNS,
    PAPER_KINDS,
    REFERENCE_COLUMNS,
    paper_claims,
    run_paper_sampled,
    run_paper_scenario,
    write_csv,
)
from edt_lab.evaluation.rollout import MAX_EPISODES, evaluate_batched, evaluate_policy_metrics

__all__ = ["CLIError", "build_parser", "command_env", "command_paper", "main", "plant_name", "resolve_environment"]

MAX_SEED = 2**62
#: The table's column of the energy the supplies delivered (only with a circuit, docs/model.md E2).
SUPPLY_ENERGY_COLUMN = "supply energy [J]"
ROLL_COLUMN = "final roll [rad]"  # the out-of-plane plant's rolls at the last step (part of the final error)
#: A chain plant's columns (docs/model.md E5): the episodes' mean peak sag, their mean and overall smallest tension.
CHAIN_COLUMNS = ("peak sag [km] mean", "min tension [N] mean", "min tension [N] lowest")
#: Environment arguments shown on the "environment:" line.
KEY_KWARGS = ("task", "max_current", "dt", "episode_orbits", "initial_state", "observation_noise", "param_spread")


class CLIError(UserError):
    """A user error of edt-eval, reported as one line."""


# ------------------------------------------------------------------ outputs
def _check_name(value: str | Path, what: str) -> Path:
    """A path given on the command line: not empty (``Path("")`` would silently mean the current folder)."""
    if not str(value).strip():
        raise CLIError(f"{what}: empty path; give a file or folder name")
    return Path(value)


def _file_ancestor(path: Path) -> Path | None:
    """The nearest existing ancestor of ``path`` that is not a directory (``path`` would lie under a file)."""
    for parent in path.absolute().parents:
        if parent.exists():
            return None if parent.is_dir() else parent
    return None


def _probe_writable(folder: Path, what: str, path: Path) -> None:
    """Create and remove an anonymous file in ``folder`` (``os.access`` says yes to root on /proc, for one)."""
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as e:
        raise CLIError(f"cannot write {what} {str(path)!r} in {str(folder)!r}: {e.strerror or e}") from None


def prepare_dir(value: str | Path, what: str) -> Path:
    """Create directory ``value`` (and parents) and check that files can be written in it; CLIError otherwise."""
    path = _check_name(value, what)
    if path.exists() and not path.is_dir():
        raise CLIError(f"{what} {str(path)!r} exists and is not a directory")
    blocker = _file_ancestor(path)
    if blocker is not None:
        raise CLIError(f"{what} {str(path)!r} lies under {str(blocker)!r}, which is a file, not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as e:
        raise CLIError(f"cannot create directory {str(path)!r} ({what}): {e.strerror or e}") from None
    return path


def check_new_file(path: str | Path, what: str, overwrite: bool) -> Path:
    """A file about to be written: named, its folder existing and writable (checked by creating a file there),
    not a directory, not under a file, and not existing unless ``overwrite`` (another run's results are never
    replaced silently); an existing one must be a regular file (a FIFO or device would block or vanish)."""
    path = _check_name(path, what)
    if path.is_dir():
        raise CLIError(f"{what} {str(path)!r} is a directory; give a file name")
    blocker = _file_ancestor(path)
    if blocker is not None:
        raise CLIError(f"{what} {str(path)!r} lies under {str(blocker)!r}, which is a file, not a directory")
    if path.is_symlink() and not path.exists():
        raise CLIError(f"{what} {str(path)!r} is a symlink to a missing file; give the target's name")
    parent = path.absolute().parent
    if not parent.is_dir():
        raise CLIError(f"cannot write {what} {str(path)!r}: directory {str(parent)!r} does not exist")
    _probe_writable(parent, what, path)
    if path.exists():
        if not overwrite:
            raise CLIError(f"{what} {str(path)!r} exists; pass --overwrite to replace it")
        if not path.is_file():
            raise CLIError(f"{what} {str(path)!r} exists and is not a regular file")
    return path


def check_distinct(outputs: Sequence[tuple[str, Path]], inputs: Sequence[tuple[str, Path]] = ()) -> None:
    """No two outputs of one command are the same file (one would overwrite the other), and no output is one of
    its ``inputs`` (a model being evaluated, even with ``--overwrite``); ``(what, path)`` pairs."""
    seen: dict[str, str] = {}
    for what, path in inputs:
        seen[os.path.normcase(str(path.resolve()))] = f"{what} {str(path)!r}, an input of this run"
    for what, path in outputs:
        key = os.path.normcase(str(path.resolve()))
        if key in seen:
            raise CLIError(f"{what} {str(path)!r} is the same file as {seen[key]}; give them different names")
        seen[key] = f"{what} {str(path)!r}"


# --------------------------------------------------------------------- paper
def _fmt(v: float | None, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "—"
    return f"{v:.{digits}g}"


def _with_ci(value: float | None, ci: list[float] | None, spec: str) -> str:
    """``value [low, high]`` (``spec``: a format of the three numbers); "—" for a missing value, no interval
    when it is missing (fewer than 2 episodes)."""
    if value is None:
        return "—"
    if ci is None:
        return f"{value:{spec}}"
    return f"{value:{spec}} [{ci[0]:{spec}}, {ci[1]:{spec}}]"


def paper_outputs(out: Path) -> list[Path]:
    """The files ``edt-eval paper`` writes into ``out``."""
    files = [out / f"paper-{kind}.{ext}" for kind in PAPER_KINDS for ext in ("csv", "png")]
    return [*files, out / "paper-claims.json"]


def command_paper(out: Path, orbits: float, console, overwrite: bool = False) -> dict[str, Any]:
    """Both paper scenarios, continuous-time and sampled; CSVs, figures and the claims table."""
    from rich.markup import escape
    from rich.table import Table

    from edt_lab.evaluation.figures import paper_figure

    out = prepare_dir(out, "--out")
    for path in paper_outputs(out):
        check_new_file(path, "output file", overwrite)
    check_distinct([("output file", path) for path in paper_outputs(out)])
    results: dict[str, Any] = {}
    sampled: dict[str, Any] = {}
    for kind in PAPER_KINDS:
        with console.status(f"[bold]simulating {kind} ({orbits:g} orbits)…"):
            cont = run_paper_scenario(kind, orbits)
            saturated = run_paper_scenario(kind, orbits, max_current=10.0)
            sampled = run_paper_sampled(kind, orbits)
        cols = np.column_stack([cont.t, cont.x, cont.u] + ([cont.xm] if cont.xm is not None else []))
        names = PAPER_COLUMNS + (REFERENCE_COLUMNS if cont.xm is not None else [])
        write_csv(out / f"paper-{kind}.csv", names, cols)
        paper_figure(kind, out / f"paper-{kind}.png", cont, sampled)
        results[kind] = {
            "continuous": paper_claims(kind, cont.t, cont.x, cont.u, cont.xm),
            "continuous_saturated_10A": paper_claims(kind, saturated.t, saturated.x, saturated.u, saturated.xm),
            "sampled": paper_claims(kind, sampled["t"], sampled["x"], sampled["u"], sampled["xm"]),
        }

    d, m = results["decoupling"], results["model-following"]
    rows = [
        ("θ1 does not move from π (decoupling)", "max |θ1 − π| [rad]", "theta1_max_deviation", d),
        ("θ2 settles to 0 in about one orbit", "2 % settling time [orbits]", "theta2_settling_orbits", d),
        ("", "final |θ2| [rad]", "theta2_final", d),
        ("currents stay near or below 10 A", "peak |I1| [A]", "peak_I1", d),
        ("", "peak |I2| [A]", "peak_I2", d),
        ("currents keep oscillating (elliptic orbit)", "RMS current, last orbit [A]", "late_current_rms", d),
        ("I1, I2 of opposite signs almost always", "fraction of time", "opposite_sign_fraction", d),
        ("MF: errors converge in about one orbit", "2 % settling time [orbits]", "error_settling_orbits", m),
        ("", "final |e| [rad]", "error_final", m),
        ("MF: currents of similar size", "peak |I1| [A]", "peak_I1", m),
        ("", "peak |I2| [A]", "peak_I2", m),
        ("MF: opposite signs almost always", "fraction of time", "opposite_sign_fraction", m),
    ]
    table = Table(title=f"Paper claims vs measured ({orbits:g} orbits)")
    table.add_column("paper reports")
    table.add_column("measured figure")
    table.add_column("continuous (ideal)", justify="right")
    table.add_column("continuous, 10 A sat.", justify="right")
    table.add_column(f"env, dt = {sampled['dt']:g} s", justify="right")
    for claim, figure, key, res in rows:
        table.add_row(
            escape(claim),
            escape(figure),
            _fmt(res["continuous"][key]),
            _fmt(res["continuous_saturated_10A"][key]),
            _fmt(res["sampled"][key]),
        )
    console.print(table)
    console.print(
        "continuous (ideal): the law evaluated at every RK4 stage, unsaturated, as in the paper; "
        "10 A sat.: the same, currents clipped at 10 A; env: the environment's sampled-data loop "
        "(current held over each step, clipped at 10 A)."
    )
    (out / "paper-claims.json").write_text(json.dumps(results, indent=2))
    console.print(escape(f"wrote {', '.join(str(p) for p in paper_outputs(out))}"), soft_wrap=True)
    return results


# ------------------------------------------------------------------- env
def env_kwargs_from_config(config: dict[str, Any], source: str) -> dict[str, Any]:
    """Keyword arguments of ``EDTDoublePendulum-v0`` from a saved config's ``env_kwargs`` (JSON values).

    ``source``: the config file, named in the ``CLIError`` of a malformed entry.
    """
    from edt_lab.agents.schema import env_kwargs_from_json

    try:
        return env_kwargs_from_json(config, f"config of {source}")
    except ValueError as e:
        raise CLIError(str(e)) from None


def _probe(env_kwargs: dict[str, Any], source: str) -> dict[str, Any]:
    """The resolved config of the environment of ``env_kwargs``, with its observation layout
    (:class:`edt_gym.config.ObservationLayout`) under ``"observation_layout"`` (not an environment argument:
    popped by the caller before comparing configs)."""

    try:
        config = EnvConfig(**env_kwargs)
    except (TypeError, ValueError) as e:
        raise CLIError(f"{source}: invalid environment arguments: {e}") from None
    cfg = config.to_json()
    cfg["observation_layout"] = config.observation_layout
    cfg["plant"] = config.plant.name  # the plant the arguments chose (edt_gym.plants), and its docs/model.md sections
    cfg["plant_extensions"] = list(config.plant.extensions)
    return cfg


def plant_name(cfg: dict[str, Any]) -> str:
    """The plant of a resolved config (:func:`resolve_environment`): "planar" (the paper's in-plane libration),
    "out-of-plane" (the 3-D tethers, docs/model.md E4), ... (the plant table, edt_gym.plants)."""
    return str(cfg["plant"])


def _field_text(cfg: dict[str, Any]) -> str | None:
    """The field of a resolved config as the banner names it (angles in degrees), None for the paper's field
    (an aligned dipole normal to an equatorial orbit: kappa = 1)."""
    field = cfg.get("field") or {}
    tilt, inclination = (float(field.get(k, 0.0)) for k in ("tilt", "inclination"))
    if tilt == 0.0 and inclination == 0.0 and not cfg.get("random_pole_phase"):
        return None
    angles = ", ".join(
        f"{k}={math.degrees(float(field.get(k, 0.0))):.4g} deg" for k in ("inclination", "node", "perigee_argument")
    )
    if tilt == 0.0:  # the pole on the Earth's axis: its phase does not matter
        return f"field: aligned dipole (on the Earth's axis), {angles}, tilt=0 deg"
    pole = (
        "random per episode"
        if cfg.get("random_pole_phase")
        else f"{math.degrees(float(field.get('pole_phase', 0.0))):.4g} deg"
    )
    return f"field: tilted dipole, {angles}, tilt={math.degrees(tilt):.4g} deg, pole_phase {pole}"


def _describe(cfg: dict[str, Any]) -> str:
    """The "environment:" line's arguments, then the plant: planar or out-of-plane (docs/model.md E4), with the
    extensions of docs/model.md it uses, the field's actual geometry (E1; angles in degrees) and the circuit
    (E2, E3; power in W, resistivity in Ohm m, cross-section in m^2)."""
    parts = []
    for key in KEY_KWARGS:
        v = cfg[key]
        unit = {"max_current": " A", "dt": " s"}.get(key, "")
        parts.append(f"{key}={v:g}{unit}" if isinstance(v, float) else f"{key}={v}")
    text = ", ".join(parts)
    field, circuit = _field_text(cfg), cfg.get("circuit")
    extensions = [
        *(["E1"] if field is not None else []),
        *(["E2", "E3"] if circuit is not None and circuit.get("plasma") else ["E2"] if circuit is not None else []),
        *cfg["plant_extensions"],
    ]
    if not extensions:
        return f"{text}; plant: planar, the paper's model"
    extra = [f"plant: {plant_name(cfg)} (docs/model.md {', '.join(extensions)})"]
    extra.append(field if field is not None else "field: the paper's (aligned dipole, equatorial orbit)")
    if circuit is not None:
        power = circuit["max_power"]
        extra.append(
            f"circuit: max_power={'unlimited' if power is None or power == math.inf else f'{power:g} W'}, "
            f"resistivity={circuit['resistivity']:g} Ohm m, area={circuit['area']:g} m^2, "
            f"corotation={circuit['corotation']}, plasma bound={circuit['plasma']}"
        )
    else:
        extra.append("circuit: none (ideal current sources)")
    return f"{text}; " + "; ".join(extra)


def _differences(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    """Keys whose values differ, those of ``a`` first (a key missing on one side has its default there)."""
    keys = list(a) + [k for k in b if k not in a]
    return [k for k in keys if a.get(k) != b.get(k)]


#: Environment arguments named, not shown with their values, in a cross-scenario warning (mappings).
_NAMED_ONLY = ("params", "random_ranges", "param_spread", "field", "circuit")


def _change(key: str, model: dict[str, Any], evaluated: dict[str, Any]) -> str:
    if key in _NAMED_ONLY:
        return key
    return f"{key} {model.get(key, 'default')} -> {evaluated.get(key, 'default')}"


def resolve_environment(
    scenario: str | None, task: str | None, models: dict[str, dict[str, Any]]
) -> tuple[str, dict[str, Any], dict[str, Any], list[str]]:
    """The environment of an ``env`` run: (name, gymnasium kwargs, resolved JSON config, warnings).

    ``models``: model path -> its saved config.  Without ``--scenario``/``--task`` the models' environment
    is used (all models must share it); an explicit choice that differs from a model's config is kept and
    produces a warning; a task that differs from a model's task is an error (its observations differ).
    """
    from edt_gym import scenarios

    warnings: list[str] = []
    model_envs: dict[str, tuple[str, dict[str, Any], dict[str, Any]]] = {}
    for path, config in models.items():
        try:
            raw = config["env_kwargs"]
        except (KeyError, TypeError):
            raise CLIError(f"config of model {path!r} has no 'env_kwargs'") from None
        kwargs = env_kwargs_from_config(raw, f"model {path!r}")
        name = config.get("scenario") or raw.get("scenario") or kwargs.get("task", "stabilize")
        model_envs[path] = (str(name), kwargs, _probe(kwargs, f"config of model {path!r}"))
    layouts = {path: env[2].pop("observation_layout") for path, env in model_envs.items()}

    if scenario is not None:
        try:
            sc = scenarios.get(scenario)
        except ValueError as e:
            raise CLIError(str(e)) from None
        if task is not None and task != sc.task:
            raise CLIError(f"--task {task} contradicts --scenario {scenario} (task {sc.task})")
        name, kwargs = scenario, sc.env_kwargs()
        resolved = _probe(kwargs, f"scenario {scenario!r}")
    elif model_envs and (task is None or all(env[2]["task"] == task for env in model_envs.values())):
        distinct = {json.dumps(env[2], sort_keys=True) for env in model_envs.values()}
        if len(distinct) > 1:
            listing = "; ".join(f"{p}: {env[0]}" for p, env in model_envs.items())
            raise CLIError(f"the models were trained on different environments ({listing}); choose one with --scenario")
        name, kwargs, resolved = next(iter(model_envs.values()))
    else:
        task = task or "stabilize"
        name, kwargs = task, {"task": task}
        resolved = _probe(kwargs, f"task {task!r}")
    resolved = dict(resolved)
    layout = resolved.pop("observation_layout", None)

    for path, (m_name, _, m_cfg) in model_envs.items():
        if m_cfg["task"] != resolved["task"]:
            raise CLIError(
                f"model {path!r} was trained for task {m_cfg['task']!r}, not {resolved['task']!r} "
                "(its observations differ)"
            )
        if layout is not None and layouts[path] != layout:  # the layout, not only the length (issue 27)
            raise CLIError(
                f"model {path!r} was trained on {m_name!r}, which observes {layouts[path]}; {name!r} gives "
                f"{layout}: it cannot be evaluated there"
            )
        diff = _differences(m_cfg, resolved)
        if diff:
            warnings.append(
                f"model {path!r} was trained on {m_name!r}, evaluated on {name!r}: "
                + ", ".join(_change(k, m_cfg, resolved) for k in diff)
            )
    return name, kwargs, resolved, warnings


def parse_policy_options(items: Sequence[str], policies: Sequence[str]) -> dict[str, dict[str, Any]]:
    """``NAME.KEY=VALUE`` items (VALUE parsed as YAML, never evaluated) -> {NAME: {KEY: value}}.

    The values go through :func:`edt_lab._cli.parse_key_values` (YAML, integers within +-2**63); every message
    echoes an item cut to a short line; the option's range is the law's constructor's to check.
    """
    out: dict[str, dict[str, Any]] = {}
    for item in items:
        head, sep, _ = item.partition("=")
        name, dot, key = head.rpartition(".")
        if not sep or not dot or not name or not key:
            raise CLIError(f"--policy-option {echo(item)}: expected NAME.KEY=VALUE, e.g. decoupling.kp=3e-6")
        if name not in policies:
            raise CLIError(f"--policy-option {echo(item)}: policy {echo(name)} is not among the --policy given")
        if name not in POLICIES:
            raise CLIError(f"--policy-option {echo(item)}: a trained model takes no options")
        options = policy_options(name)
        if key not in options:
            listing = ", ".join(options) or "none"
            raise CLIError(f"policy {name!r} has no option {echo(key)}; its options: {listing}")
        value = parse_key_values([item], "--policy-option")[head]
        default = options[key]
        if isinstance(value, float) and value.is_integer() and type(default) is int:
            value = int(value)  # samples=1e4 for an integer option: the whole number it writes
        out.setdefault(name, {})[key] = value
    return out


def _check_config_json(model: str) -> None:
    """The model's config must be a JSON object (named in the error if not), before loading any weights."""
    from edt_lab.agents import schema

    config = schema.config_path(model)
    if not config.is_file():
        return  # load_agent reports the missing config
    try:
        size = config.stat().st_size
        if size > schema.MAX_CONFIG_BYTES:
            raise CLIError(
                f"config {str(config)!r} of model {model!r} has {size:,} bytes, more than {schema.MAX_CONFIG_BYTES:,}"
            )
        data = json_loads(config.read_text(), f"config {str(config)!r} of model {model!r}")
    except ValueError as e:  # json_loads: an integer too long for a number, its key and the file named
        if not isinstance(e, json.JSONDecodeError):
            raise CLIError(str(e)) from None
        raise CLIError(f"config {str(config)!r} of model {model!r} is not valid JSON: {e}") from None
    except (OSError, UnicodeDecodeError, RecursionError) as e:
        why = "nested too deeply" if isinstance(e, RecursionError) else str(e)
        raise CLIError(f"config {str(config)!r} of model {model!r} is not valid JSON: {why}") from None
    if not isinstance(data, dict):
        raise CLIError(f"config {str(config)!r} of model {model!r} is not a JSON object")


def _model_files(name: str, agent: Any) -> list[tuple[str, Path]]:
    """The files a loaded model was read from: its zip, its config and its normalisation statistics."""
    from edt_lab.agents.schema import config_path
    from edt_lab.agents.shipped import resolve_agent

    path = Path(resolve_agent(name))
    files = [("model", path), ("config", config_path(path))]
    stats = agent.config.get("vecnormalize")
    if isinstance(stats, str) and stats:
        files.append(("normalisation file", path.parent / stats))
    return files


def _policy_path(name: str) -> str:
    """The model file a --policy that is no law names: a ``.zip`` path, or a shipped agent's bundle."""
    from edt_lab.agents.shipped import resolve_agent

    path = resolve_agent(name)
    if not path.endswith(".zip"):
        raise CLIError(
            f"unknown policy {name!r}; choose from {', '.join(POLICIES)}, a shipped agent (edt-eval agents) "
            "or a model .zip"
        )
    return path


def _load_models(names: Sequence[str]) -> dict[str, Any]:
    from edt_lab.agents.agent import load_agent

    agents = {}
    for name in names:
        if name in POLICIES:
            continue
        path = _policy_path(name)
        if not Path(path).is_file():
            raise CLIError(f"no model file {name!r}")
        _check_config_json(path)
        try:
            agent = load_agent(path)
        except (ValueError, KeyError, TypeError, OSError, OverflowError) as e:
            raise CLIError(f"cannot load model {name!r}: {type(e).__name__}: {e}") from None
        if not isinstance(getattr(agent, "config", None), dict):
            raise CLIError(f"model {name!r}: its config is not an object")
        agents[name] = agent
    return agents


def command_env(args, console) -> dict[str, Any]:
    """Evaluate every ``--policy`` on one environment; table, optional JSON report and figure."""
    from rich.markup import escape
    from rich.table import Table

    from edt_lab.evaluation.figures import episode_figure

    for name in args.policy:
        if name not in POLICIES:
            _policy_path(name)
    if len(set(args.policy)) != len(args.policy):
        raise CLIError("a --policy is given twice")
    options = parse_policy_options(args.policy_option, args.policy)
    report_file = None
    if args.json is not None:  # its folder is created like --out's (and edt-eval paper's --out)
        parent = _check_name(args.json, "--json file").absolute().parent
        if not parent.exists():
            prepare_dir(parent, "folder of the --json file")
        report_file = check_new_file(args.json, "--json file", args.overwrite)
    out = prepare_dir(args.out, "--out") if args.out is not None else None

    agents = _load_models(args.policy)
    where, env_kwargs, resolved, warnings = resolve_environment(
        args.scenario, args.task, {p: a.config for p, a in agents.items()}
    )
    figure = out / f"env-{where}.png" if out is not None else None
    if figure is not None:
        check_new_file(figure, "figure", args.overwrite)
    outputs = [("--json file", report_file), ("figure", figure)]
    inputs = [(what, path) for name, agent in agents.items() for what, path in _model_files(name, agent)]
    check_distinct([(what, path) for what, path in outputs if path is not None], inputs)
    task = resolved["task"]
    config = EnvConfig(**env_kwargs)  # valid: resolve_environment probed it
    policies = {}
    for name in args.policy:
        if name in agents:
            policies[name] = agents[name]
            continue
        spec = get_policy_spec(name)
        if spec.needs_reference and task != "track":
            raise CLIError(f"policy {name!r} needs --task track (it follows the reference model)")
        try:
            opts = options.get(name, {})
            policies[name] = make_policy(name, config, seed=args.seed, **opts)
        except (TypeError, ValueError, OverflowError) as e:
            raise CLIError(f"policy {name!r}: {e}") from None

    # soft_wrap: these lines name paths and are grepped; the console must not break them at its width
    console.print(escape(f"environment: {where!r} ({_describe(resolved)})"), highlight=False, soft_wrap=True)
    for w in warnings:
        console.print(escape(f"warning: {w}"), highlight=False, style="yellow", soft_wrap=True)
    report: dict[str, Any] = {
        "task": task,
        "scenario": where,
        "episodes": args.episodes,
        "seed": args.seed,
        "plant": plant_name(resolved),
        "env_kwargs": resolved,
        "warnings": warnings,
        "policy_options": options,
        "units": {**SUMMARY_KEYS, **INTERVAL_KEYS},
        "policies": {},
    }
    firsts = {}
    for name, policy in policies.items():  # names may be paths: keep them as given
        if args.sequential:
            import gymnasium as gym

            def factory():
                return gym.make("EDTDoublePendulum-v0", **env_kwargs)

            evaluate, source = evaluate_policy_metrics, factory
        else:
            evaluate, source = evaluate_batched, env_kwargs
        summary, results = evaluate(
            source,
            policy,
            args.episodes,
            args.seed,
            progress=not args.quiet,
            label=name,
            keep_results=False,
            intervals=True,
        )
        report["policies"][name] = summary
        firsts[name] = results[0].trace
    table = Table(title=f"{where}: {args.episodes} episodes, seeds {args.seed}…{args.seed + args.episodes - 1}")
    circuit = resolved.get("circuit") is not None  # the supplies' energy is a figure of the realistic plant
    columns = [
        "policy",
        "return mean ± std",
        "return IQM [95% CI]",
        "final error [rad] mean ± std",
        "final error IQM [95% CI]",
        "settling [s]",
        "peak |I| [A]",
        "∫I² dt [A²s]",
    ]
    columns += [SUPPLY_ENERGY_COLUMN] if circuit else []
    rolls = bool(resolved.get("out_of_plane"))  # docs/model.md E4: the rolls the paper's laws cannot see
    columns += [ROLL_COLUMN] if rolls else []
    # docs/model.md E5: a chain plant's peak sag and smallest tension (its angle errors are the chords')
    chain = all(s.get("mean_peak_sag") is not None for s in report["policies"].values())
    columns += list(CHAIN_COLUMNS) if chain else []
    for col in (*columns, "success"):
        table.add_column(escape(col), justify="right" if col != "policy" else "left")
    for name, s in report["policies"].items():
        cells = [
            escape(name),
            f"{s['mean_return']:.1f} ± {s['std_return']:.1f}",
            _with_ci(s["iqm_return"], s["iqm_return_ci"], ".0f"),
            f"{_fmt(s['mean_final_error'])} ± {_fmt(s['std_final_error'])}",
            _with_ci(s["iqm_final_error"], s["iqm_final_error_ci"], ".3g"),
            _fmt(s["mean_settling_time"], 4),
            _fmt(s["mean_peak_current"]),
            _fmt(s["mean_current_sq_integral"]),
        ]
        cells += [_fmt(s.get("mean_supply_energy"))] if circuit else []
        cells += [_fmt(s.get("mean_final_roll_error"))] if rolls else []
        if chain:
            cells += [_fmt(s["mean_peak_sag"] / 1e3), _fmt(s["mean_min_tension"]), _fmt(s["min_tension"])]
        table.add_row(*cells, f"{100 * s['success_rate']:.0f} %")
    console.print(table)
    resamples = {s["bootstrap_resamples"] for s in report["policies"].values()}
    console.print(
        f"IQM: mean of the middle 50 % of the episodes; CI: 95 % percentile bootstrap over the episodes "
        f"({', '.join(map(str, sorted(resamples)))} resamples); final error: pitch"
        + (" and roll" if rolls else "")
        + " angle errors' norm at the last step"
        + (" (of the tethers' chords)" if chain else ""),
        highlight=False,
        soft_wrap=True,
    )
    if report_file is not None:
        report_file.write_text(json.dumps(report, indent=2))
        console.print(escape(f"wrote {report_file}"), soft_wrap=True)
    if figure is not None:
        episode_figure(task, where, figure, firsts)
        console.print(escape(f"wrote {figure}"), soft_wrap=True)
    return report


# ------------------------------------------------------------------- parser
class _Formatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Defaults in the help (except empty ones: None, False, []), epilogs kept as written."""

    def _get_help_string(self, action: argparse.Action) -> str:
        if action.default is None or action.default is False or action.default == []:
            return action.help or ""
        return super()._get_help_string(action)


def _bounded_int(low: int, high: int):
    def parse(value: str) -> int:
        try:
            n = int(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {value!r}") from None
        if not low <= n <= high:
            raise argparse.ArgumentTypeError(f"must be in [{low}, {high}], got {n}")
        return n

    return parse


def _orbits(value: str) -> float:
    try:
        v = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {value!r}") from None
    if not (math.isfinite(v) and 0 < v <= MAX_ORBITS):
        raise argparse.ArgumentTypeError(f"must be in (0, {MAX_ORBITS:g}], got {value}")
    return v


def _policy_epilog() -> str:
    from edt_gym import scenarios

    pol = "\n".join(f"  {n:<16} {s.description}" for n, s in POLICIES.items())
    scen = "\n".join(f"  {n:<16} {s.purpose}" for n, s in scenarios.SCENARIOS.items())
    units = ", ".join(f"{k} [{u}]" for k, u in {**SUMMARY_KEYS, **INTERVAL_KEYS}.items())
    return (
        f"policies (or a model .zip saved by train.py):\n{pol}\n\nscenarios:\n{scen}\n\n"
        f"JSON summary keys per policy: {units}"
    )


def command_agents(console) -> None:
    """``edt-eval agents``: the shipped agents' table (read from their configs as data)."""
    from rich.table import Table

    from edt_lab.agents.schema import config_path, read_config
    from edt_lab.agents.shipped import MODELS, shipped_agents

    table = Table("name", "scenario", "algorithm", "base law", "timesteps", title=f"shipped agents ({MODELS})")
    for name in shipped_agents():
        cfg = read_config(config_path(MODELS / f"{name}.zip"))
        table.add_row(
            name, str(cfg.get("scenario")), str(cfg.get("algo")), str(cfg.get("residual") or "-"),
            f"{cfg.get('timesteps_done') or cfg.get('timesteps') or 0:,}",
        )  # fmt: skip
    console.print(table)


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(
        prog="edt-eval",
        description="Reproduce the paper and compare policies on EDTDoublePendulum-v0.",
        formatter_class=_Formatter,
    )
    debug = {"action": "store_true", "default": argparse.SUPPRESS, "help": "show the traceback of an error"}
    parser.add_argument("--debug", **debug)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=ArgumentParser)
    p = sub.add_parser(
        "paper",
        help="the paper's two simulations (continuous-time and sampled-data)",
        description="Both paper scenarios (Figs. 2 and 3): CSVs, figures, paper-claims.json and the claims table.",
        formatter_class=_Formatter,
    )
    p.add_argument("--out", default="out/paper", help="output directory (created)")
    p.add_argument("--orbits", type=_orbits, default=3.0, help=f"simulated orbits of 7457 s, at most {MAX_ORBITS:g}")
    p.add_argument("--overwrite", action="store_true", help="replace result files of an earlier run")
    p.add_argument("--debug", **debug)
    e = sub.add_parser(
        "env",
        help="roll policies out on the environment",
        description="Roll policies out on the same episodes (seeds S, S+1, ...) and compare their metrics.",
        epilog=_policy_epilog(),
        formatter_class=_Formatter,
    )
    e.add_argument("--task", choices=("stabilize", "track"), help="default: the models' task, else stabilize")
    e.add_argument("--scenario", help="a named scenario (sets the task and the env arguments; list below)")
    e.add_argument(
        "--policy", action="append", required=True, help="a policy name (list below) or a model .zip; repeatable"
    )
    e.add_argument(
        "--policy-option",
        action="append",
        default=[],
        metavar="NAME.KEY=VALUE",
        help="an option of a named policy's constructor (VALUE parsed as YAML), e.g. decoupling.kp=3e-6; repeatable",
    )
    e.add_argument(
        "--episodes", type=_bounded_int(1, MAX_EPISODES), default=10, help=f"episodes per policy (<= {MAX_EPISODES})"
    )
    e.add_argument(
        "--seed", type=_bounded_int(0, MAX_SEED), default=0, help="seed of the first episode (S, S+1, ... for the rest)"
    )
    e.add_argument("--json", help="write the report as JSON to this file (its folder created)")
    e.add_argument("--out", help="directory for the figure of each policy's first episode, env-NAME.png (created)")
    e.add_argument("--overwrite", action="store_true", help="replace an existing --json file or figure")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.add_argument(
        "--sequential",
        action="store_true",
        help="episodes one by one through gymnasium.make (default: batched rollouts of the native vector env)",
    )
    e.add_argument("--debug", **debug)
    a = sub.add_parser(
        "agents",
        help="list the shipped agents (a --policy takes their names)",
        description="The agents shipped with the package: name, scenario, algorithm, base law, training steps.",
        formatter_class=_Formatter,
    )
    a.add_argument("--debug", **debug)
    from edt_lab.suite.cli import add_benchmark_parser

    add_benchmark_parser(sub, _Formatter, debug)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``edt-eval`` with ``argv`` (default ``sys.argv[1:]``); 0 on success, 2 on a user error, 1 otherwise."""
    from rich.console import Console

    argv = list(sys.argv[1:] if argv is None else argv)
    console = Console() if sys.stdout.isatty() else Console(width=250)  # a file: the table unwrapped

    def work() -> int:
        args = build_parser().parse_args(argv)
        from edt_gym.vector_env import prefer_sleeping_threads

        prefer_sleeping_threads()  # trained agents run torch in this process
        if args.command == "paper":
            command_paper(args.out, args.orbits, console, overwrite=args.overwrite)
        elif args.command == "agents":
            command_agents(console)
        elif args.command == "benchmark":
            from edt_lab.suite.cli import command_benchmark

            command_benchmark(args, argv)
        else:
            command_env(args, console)
        return 0

    return run_command("edt-eval", work, catch_unexpected="--debug" not in argv)


if __name__ == "__main__":
    sys.exit(main())
