"""``edt-eval benchmark``: every policy over the suite's held-out episodes, scored against the law and the reference.

Per scenario of the suite (:mod:`edt_lab.suite`) and per policy: the return, final error and success of each
held-out episode, their IQM and mean with 95 % stratified-bootstrap CIs, and the normalised score
``(R - R_law) / (R_ref - R_law)`` of each episode (:mod:`edt_lab.suite.score`) where the suite's reference file
covers the scenario; over the suite, rliable's aggregates (IQM, mean, optimality gap, probability of improvement
over the baseline law) of the policies that fly every scored scenario, and its plots; a policy that flies only
some of them (an agent per scenario, not every scenario having one) gets the same aggregates over its own
scenarios, listed with them (``aggregate["partial"]``).  A policy is

- a law of :mod:`baselines.registry` (``decoupling``, ``allocation-3d``, ...), or ``baseline``: each scenario's
  own baseline law (its normalised score is 0 by construction, a check of the reference file);
- ``mppi``: MPPI planned around the paper's law, on the first ``mppi_episodes`` episodes (recorded);
- ``mppi-baseline``: MPPI planned around each scenario's baseline law, on as many episodes;
- ``reference``: the reference's own actions replayed open loop (score 1 by construction);
- agent bundles (``train.py``'s ``NAME.zip`` + ``NAME.json``) or shipped agents by name
  (:mod:`edt_lab.agents.shipped`): ``LABEL=A.zip,B.zip`` for several training seeds of one method, a ``{scenario}``
  in a path or a name for one bundle per scenario (``models/residual-decoupling-{scenario}.zip``,
  ``residual-decoupling-{scenario}``); each bundle flies the scenario its config names.

Everything is deterministic: the same policies give the same JSON (no dates or timings in it; those go to the
Markdown report).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from edt_lab.evaluation.stats import iqm, stratified_bootstrap_ci
from edt_lab.suite import Suite, SuiteScenario
from edt_lab.suite.reference import ScenarioReference
from edt_lab.suite.score import aggregate, normalised_scores

__all__ = ["Method", "ReplayPolicy", "parse_methods", "run_benchmark"]

_LABEL = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]{0,63}$")


class ReplayPolicy:
    """The reference's open-loop actions (E, T, 2) of E consecutive episodes, replayed row k = episode k."""

    def __init__(self, actions: np.ndarray) -> None:
        self.actions = np.asarray(actions, dtype=np.float32)
        self.max_batch = len(self.actions)  # one rollout of all the episodes: row k is episode k
        self.k = 0

    def reset(self) -> None:
        self.k = 0

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        n = len(observation)
        if n != len(self.actions):
            raise ValueError(f"the replay holds {len(self.actions)} episodes, the rollout has {n}")
        a = self.actions[:, min(self.k, self.actions.shape[1] - 1)]
        self.k += 1
        return a, state


@dataclass(frozen=True)
class Method:
    """One benchmarked policy: its label, kind ("law", "baseline", "mppi", "reference", "agents") and bundles."""

    label: str
    kind: str
    law: str | None = None
    bundles: tuple[str, ...] = field(default_factory=tuple)  # paths, "{scenario}" expanded per scenario


def parse_methods(items: Sequence[str]) -> list[Method]:
    """``--policy`` values -> methods (``ValueError`` naming the value: unknown law, bad label, missing file)."""
    from baselines.registry import POLICIES
    from edt_lab.agents.shipped import resolve_agent

    out: list[Method] = []
    for item in items:
        if not isinstance(item, str) or not item.strip():
            raise ValueError(f"--policy: an empty value {item!r}")
        label, _, spec = item.partition("=") if "=" in item else ("", "", item)
        if item in ("baseline", "reference", "mppi", "mppi-baseline"):
            out.append(Method(item, item))
            continue
        if item in POLICIES:
            out.append(Method(item, "law", law=item))
            continue
        paths = tuple(resolve_agent(p) for p in spec.split(",") if p)
        if not paths or not all(p.endswith(".zip") for p in paths):
            raise ValueError(
                f"--policy {item[:80]!r}: not a law ({', '.join(POLICIES)}), baseline, mppi, mppi-baseline, reference, "
                "a shipped agent (edt-eval agents) nor agent bundles (NAME.zip, LABEL=A.zip,B.zip)"
            )
        label = label or Path(paths[0]).stem.replace("{scenario}", "").strip("-_") or "agent"
        if not _LABEL.match(label):
            raise ValueError(f"--policy {item[:80]!r}: a label is 1-64 letters, digits and _.+- ({label[:80]!r})")
        for p in paths:
            if "{scenario}" not in p and not Path(p).is_file():
                raise ValueError(f"--policy {item[:80]!r}: no model file {p[:200]!r}")
        out.append(Method(label, "agents", bundles=paths))
    labels = [m.label for m in out]
    if len(set(labels)) != len(labels):
        raise ValueError(f"--policy: two policies share the label {next(x for x in labels if labels.count(x) > 1)!r}")
    return out


def _bundles_for(method: Method, scenario: SuiteScenario) -> list[Path]:
    """The bundles of ``method`` that fly ``scenario`` (their config's scenario), "{scenario}" expanded."""
    from edt_lab.agents.schema import config_path, read_config

    found = []
    for p in method.bundles:
        path = Path(p.replace("{scenario}", scenario.name))
        if "{scenario}" in p and not path.is_file():
            continue
        if read_config(config_path(path)).get("scenario") == scenario.name:
            found.append(path)
    return found


def _episodes(scenario: SuiteScenario, policy: Any, episodes: int) -> dict[str, np.ndarray]:
    from edt_lab.evaluation.rollout import evaluate_batched

    _, results = evaluate_batched(
        {"config": scenario.config}, policy, episodes, scenario.first_seed, chunk=episodes, keep_results=True
    )
    return {
        "returns": np.array([r.ret for r in results]),
        "final_errors": np.array([r.final_error for r in results]),
        "successes": np.array([r.success for r in results], dtype=float),
    }


def _ci(strata: list[np.ndarray], statistic: str) -> list[float] | None:
    if all(len(s) >= 2 for s in strata):
        return [float(v) for v in stratified_bootstrap_ci(strata, statistic)]
    return None


def _row(runs: list[dict[str, np.ndarray]], scores: list[np.ndarray] | None) -> dict[str, Any]:
    """One policy on one scenario: figures over its runs (training seeds) x episodes."""
    returns = [r["returns"] for r in runs]
    errors = [r["final_errors"] for r in runs]
    row: dict[str, Any] = {
        "runs": len(runs),
        "episodes": len(runs[0]["returns"]),
        "return_mean": float(np.mean(np.concatenate(returns))),
        "return_iqm": iqm(np.concatenate(returns)),
        "return_iqm_ci": _ci(returns, "iqm"),
        "final_error_mean": float(np.mean(np.concatenate(errors))),
        "final_error_iqm": iqm(np.concatenate(errors)),
        "final_error_iqm_ci": _ci(errors, "iqm"),
        "success_rate": float(np.mean(np.concatenate([r["successes"] for r in runs]))),
        "returns": [[float(v) for v in r] for r in returns],
        "final_errors": [[float(v) for v in e] for e in errors],
    }
    if scores is not None:
        row["score_mean"] = float(np.mean(np.concatenate(scores)))
        row["score_iqm"] = iqm(np.concatenate(scores))
        row["score_iqm_ci"] = _ci(scores, "iqm")
        row["scores"] = [[float(v) for v in s] for s in scores]
    return row


def run_benchmark(
    suite: Suite,
    methods: Sequence[Method],
    references: dict[str, ScenarioReference] | None,
    *,
    mppi_episodes: int = 5,
    progress: Any = None,
    jobs: int = 1,
) -> dict[str, Any]:
    """The benchmark's results (module docstring) as a JSON-ready dict; ``progress(text)`` is told each step.

    ``jobs``: scenarios run in this many worker processes at once (each scenario's results do not depend on where
    it ran: the same dict for any ``jobs``); their progress goes to stderr when ``progress`` is given.
    """
    from edt_lab.agents.agent import load_agent

    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be a positive integer, got {jobs!r}")
    say = progress or (lambda text: None)
    references = references or {}
    loaded: dict[str, dict[str, list[tuple[Path, Any]]]] = {}  # every bundle loaded (checked) before any episode
    for method in methods:
        if method.kind == "agents":
            loaded[method.label] = {}
            for scenario in suite.scenarios:
                paths = _bundles_for(method, scenario)
                if paths:
                    loaded[method.label][scenario.name] = [(p, load_agent(p)) for p in paths]
            if not loaded[method.label]:
                raise ValueError(f"--policy {method.label!r}: no bundle flies a scenario of this suite run")
    out: dict[str, Any] = {"suite": suite.version, "scenarios": {}, "aggregate": {}}
    if jobs == 1 or len(suite.scenarios) == 1:
        for scenario in suite.scenarios:
            agents = {label: by.get(scenario.name, []) for label, by in loaded.items()}
            ref = references.get(scenario.name)
            out["scenarios"][scenario.name] = _scenario_block(scenario, methods, ref, mppi_episodes, agents, say)
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        context = multiprocessing.get_context("spawn")  # not fork: numba's and torch's threads are running
        with ProcessPoolExecutor(min(jobs, len(suite.scenarios)), mp_context=context) as pool:
            futures = [
                pool.submit(
                    _scenario_job,
                    replace(scenario),  # without its cached config: the worker builds it
                    list(methods),
                    references.get(scenario.name),
                    mppi_episodes,
                    {label: [p for p, _ in by.get(scenario.name, [])] for label, by in loaded.items()},
                    progress is not None,
                )
                for scenario in suite.scenarios
            ]
            for scenario, future in zip(suite.scenarios, futures, strict=True):
                out["scenarios"][scenario.name] = future.result()
    out["aggregate"] = _aggregate(out["scenarios"])
    return out


def _scenario_job(
    scenario: SuiteScenario,
    methods: list[Method],
    ref: ScenarioReference | None,
    mppi_episodes: int,
    bundles: dict[str, list[Path]],
    verbose: bool,
) -> dict[str, Any]:
    """One scenario's block in a worker process (:func:`run_benchmark` with ``jobs`` > 1)."""
    import sys

    import torch

    from edt_lab.agents.agent import load_agent

    torch.set_num_threads(1)  # the agents' forward passes are small; the cores are the kernel's

    def say(text: str) -> None:
        if verbose:
            print(f"edt-eval benchmark: {text}", file=sys.stderr, flush=True)

    agents = {label: [(p, load_agent(p)) for p in paths] for label, paths in bundles.items()}
    return _scenario_block(scenario, methods, ref, mppi_episodes, agents, say)


def _scenario_block(
    scenario: SuiteScenario,
    methods: Sequence[Method],
    ref: ScenarioReference | None,
    mppi_episodes: int,
    agents_of: dict[str, list[tuple[Path, Any]]],
    say: Any,
) -> dict[str, Any]:
    """Every method on one scenario: the block of the results' ``scenarios`` (``agents_of``: label -> its bundles
    that fly the scenario, loaded)."""
    from baselines.registry import make_policy
    from edt_lab.suite import candidate_laws

    say(f"{scenario.name}: {scenario.baseline} (baseline)")
    law = _episodes(scenario, make_policy(scenario.baseline, scenario.config), scenario.episodes)
    ref_returns = None
    if ref is not None:
        ref_returns = ref.check_law_returns(scenario.seeds, law["returns"], scenario.baseline)
    block: dict[str, Any] = {
        "env_id": scenario.env_id,
        "baseline": scenario.baseline,
        "seeds": [scenario.first_seed, scenario.first_seed + scenario.episodes - 1],
        "reference": ref is not None,
        "policies": {},
    }
    for method in methods:
        episodes = scenario.episodes
        if method.kind in ("law", "baseline"):
            name = scenario.baseline if method.kind == "baseline" else method.law
            if name not in (*candidate_laws(scenario.config), "zero", "random"):
                continue  # a law of another plant or task
            runs = [law] if name == scenario.baseline else None
            if runs is None:
                say(f"{scenario.name}: {method.label}")
                runs = [_episodes(scenario, make_policy(name, scenario.config, seed=0), episodes)]
        elif method.kind in ("mppi", "mppi-baseline"):
            episodes = min(mppi_episodes, scenario.episodes)
            base = scenario.baseline if method.kind == "mppi-baseline" else "auto"
            say(f"{scenario.name}: {method.label} ({episodes} episodes)")
            runs = [_episodes(scenario, make_policy("mppi", scenario.config, seed=0, base=base), episodes)]
        elif method.kind == "reference":
            if ref is None:
                continue
            say(f"{scenario.name}: reference (replayed)")
            runs = [_episodes(scenario, ReplayPolicy(ref.actions[ref.index(scenario.seeds)]), episodes)]
        else:
            agents = agents_of.get(method.label, [])
            if not agents:
                continue
            runs = []
            for path, agent in agents:
                say(f"{scenario.name}: {method.label} ({path.name})")
                runs.append(_episodes(scenario, agent, episodes))
        scores = None
        if ref_returns is not None:
            n = len(runs[0]["returns"])
            scores = [normalised_scores(r["returns"], law["returns"][:n], ref_returns[:n]) for r in runs]
        row = _row(runs, scores)
        if method.kind == "mppi":
            row["note"] = f"MPPI on the first {episodes} episodes, planned around the paper's law"
        elif method.kind == "mppi-baseline":
            row["note"] = f"MPPI on the first {episodes} episodes, planned around {scenario.baseline}"
        block["policies"][method.label] = row
    return block


def _aggregate(blocks: dict[str, Any]) -> dict[str, Any]:
    """rliable's aggregates per method over the scenarios with a reference: in ``methods`` those that fly every
    one of them on the same number of runs x episodes (MPPI on its first ``mppi_episodes``, the others on all),
    in ``partial`` the others over the scenarios they fly; ``episodes`` is each method's runs x episodes per
    scenario (the rows of its score matrix)."""
    scored = [name for name, b in blocks.items() if b["reference"]]
    if not scored:
        return {"scenarios": [], "methods": {}, "note": "no reference covers these scenarios: no normalised scores"}
    labels: list[str] = []
    for b in (blocks[n] for n in scored):
        labels += [m for m in b["policies"] if m not in labels]
    matrices, partial_matrices, flown = {}, {}, {}
    for m in labels:
        names, cols = [], []
        for name in scored:
            row = blocks[name]["policies"].get(m)
            if row is not None and "scores" in row:
                names.append(name)
                cols.append(np.array(row["scores"]).reshape(-1))
        if not cols or len({len(c) for c in cols}) != 1:
            continue  # another run count somewhere: no one matrix
        if names == scored:
            matrices[m] = np.stack(cols, axis=1)
        else:
            partial_matrices[m], flown[m] = np.stack(cols, axis=1), names
    result: dict[str, Any] = {"scenarios": scored, "methods": {}}
    if matrices:
        result["methods"] = {m: {"episodes": len(matrices[m]), **v} for m, v in aggregate(matrices).items()}
    left = [m for m in labels if m not in matrices]
    if left:
        result["not_aggregated"] = {m: "not on every scored scenario (or another run count)" for m in left}
    if partial_matrices:  # the same aggregates over the scenarios the method does fly (an agent per scenario)
        result["partial"] = {
            m: {"scenarios": flown[m], "episodes": len(partial_matrices[m]), **aggregate({m: partial_matrices[m]})[m]}
            for m in partial_matrices
        }
    return result
