"""The benchmark suite: a versioned list of scenarios, each with its held-out episodes and its baseline law.

A suite is data (``edt_lab/suite/v<N>.json``, shipped with the package), read by :func:`load_suite`:

=================  ============================================================================================
``version``        the suite's version; results of two versions are never mixed (``edt-eval benchmark``)
``scenarios``      per scenario: ``name`` (:mod:`edt_gym.scenarios`), its Gymnasium ``env_id``, its ``tier``,
                   its held-out episodes (seeds ``first_seed`` .. ``first_seed + episodes - 1``, inside
                   :mod:`edt_lab.seeds`' held-out range) and its ``baseline``: the best law of the tier, chosen
                   on the validation episodes (``benchmarks/suite_baselines.py``), never on the held-out ones;
                   optionally ``reference_iterations`` (default 60), the L-BFGS-B iterations of its reference
                   search per episode (``benchmarks/suite_references.py``; 30 on the slowest, 3-D realistic ones)
=================  ============================================================================================

The normalised score of a policy's episode (:mod:`edt_lab.suite.score`) is ``(R - R_law) / (R_ref - R_law)``
with the baseline law's return ``R_law`` and the reference's ``R_ref`` on the same episode: 0 is the tier's
best law, 1 the reference (a trajectory optimisation with full knowledge of the episode).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cached_property
from importlib import resources
from typing import Any

from edt_gym import scenarios as _scenarios
from edt_gym.config import EnvConfig
from edt_lab.seeds import is_held_out

__all__ = [
    "SUITE_VERSION",
    "Suite",
    "SuiteScenario",
    "baselines_table",
    "candidate_laws",
    "load_suite",
    "suite_versions",
]

#: The current suite's version.
SUITE_VERSION = 1
_KEYS = {"name", "env_id", "tier", "baseline", "first_seed", "episodes"}
_OPTIONAL_KEYS = {"reference_iterations"}


def candidate_laws(config: EnvConfig) -> tuple[str, ...]:
    """The laws that compete for a scenario's baseline: the paper's laws for its task, the field-informed and
    constrained laws (docs/model.md E1-E3; on the paper's field they know the current box, e.g. ``saturated``'s
    3 A), and the 3-D allocation on the out-of-plane plant (E4)."""
    from baselines import registry

    names = registry.paper_based_names(config.task, realistic=True)
    return names + registry.plant_law_names(config.plant.name, config.task)


@dataclass(frozen=True)
class SuiteScenario:
    """One scenario of a suite: its name, id, tier, held-out episodes and baseline law (module docstring)."""

    name: str
    env_id: str
    tier: str
    baseline: str
    first_seed: int
    episodes: int
    #: L-BFGS-B iterations of the scenario's reference search per episode (benchmarks/suite_references.py).
    reference_iterations: int = 60

    @cached_property
    def config(self) -> EnvConfig:
        """The scenario's environment configuration (:attr:`edt_gym.scenarios.Scenario.config`)."""
        return _scenarios.get(self.name).config

    @property
    def seeds(self) -> range:
        """The held-out episode seeds."""
        return range(self.first_seed, self.first_seed + self.episodes)


@dataclass(frozen=True)
class Suite:
    """A versioned tuple of :class:`SuiteScenario` (module docstring)."""

    version: int
    description: str
    scenarios: tuple[SuiteScenario, ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.scenarios)

    def get(self, name: str) -> SuiteScenario:
        """The scenario ``name`` of the suite; ``ValueError`` listing the suite's names otherwise."""
        for s in self.scenarios:
            if s.name == name:
                return s
        raise ValueError(f"scenario {name!r} is not in suite v{self.version}; choose from {', '.join(self.names)}")

    def subset(self, names: list[str] | tuple[str, ...]) -> Suite:
        """The suite restricted to ``names`` (in the suite's order; each must be in the suite)."""
        wanted = [self.get(n).name for n in names]
        return Suite(self.version, self.description, tuple(s for s in self.scenarios if s.name in wanted))


def suite_versions() -> tuple[int, ...]:
    """The suite versions shipped with the package."""
    found = []
    for entry in resources.files(__package__).iterdir():
        stem = entry.name.removesuffix(".json")
        if entry.name.endswith(".json") and stem.startswith("v") and stem[1:].isdigit():
            found.append(int(stem[1:]))
    return tuple(sorted(found))


def _whole(value: Any, key: str, where: str, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"{where}: {key} must be a whole number >= {low}, got {value!r}")
    return value


def parse_suite(data: Any, where: str) -> Suite:
    """A :class:`Suite` from its JSON form, every field checked (``ValueError`` naming ``where`` and the key)."""
    if not isinstance(data, dict) or set(data) != {"version", "description", "scenarios"}:
        raise ValueError(f"{where}: a suite is an object with the keys version, description, scenarios")
    version = _whole(data["version"], "version", where, 1)
    if not isinstance(data["description"], str):
        raise ValueError(f"{where}: description must be a string")
    rows = data["scenarios"]
    if not isinstance(rows, list) or not rows:
        raise ValueError(f"{where}: scenarios must be a non-empty list")
    out: list[SuiteScenario] = []
    for k, row in enumerate(rows):
        at = f"{where}: scenarios[{k}]"
        if not isinstance(row, dict) or not _KEYS <= set(row) <= _KEYS | _OPTIONAL_KEYS:
            raise ValueError(
                f"{at} must have exactly the keys {', '.join(sorted(_KEYS))} (and optionally "
                f"{', '.join(sorted(_OPTIONAL_KEYS))})"
            )
        name = row["name"]
        if name not in _scenarios.SCENARIOS:
            raise ValueError(f"{at}: unknown scenario {name!r}")
        if row["env_id"] != _scenarios.ENV_IDS[name]:
            raise ValueError(f"{at}: env_id {row['env_id']!r} is not scenario {name!r}'s ({_scenarios.ENV_IDS[name]})")
        if not isinstance(row["tier"], str) or not row["tier"]:
            raise ValueError(f"{at}: tier must be a non-empty string")
        first, episodes = _whole(row["first_seed"], "first_seed", at, 0), _whole(row["episodes"], "episodes", at, 1)
        if not is_held_out(first, episodes):
            raise ValueError(f"{at}: seeds {first}..{first + episodes - 1} are not all held-out seeds")
        iterations = _whole(row.get("reference_iterations", 60), "reference_iterations", at, 1)
        scenario = SuiteScenario(name, row["env_id"], row["tier"], row["baseline"], first, episodes, iterations)
        if row["baseline"] not in candidate_laws(scenario.config):
            raise ValueError(f"{at}: baseline {row['baseline']!r} is not a law of this scenario")
        out.append(scenario)
    if len({s.name for s in out}) != len(out):
        raise ValueError(f"{where}: a scenario is listed twice")
    return Suite(version, data["description"], tuple(out))


def load_suite(version: int = SUITE_VERSION) -> Suite:
    """The suite ``version`` shipped with the package (``ValueError`` naming the versions there are)."""
    if isinstance(version, bool) or not isinstance(version, int) or version not in suite_versions():
        raise ValueError(f"unknown suite version {version!r}; the package has {list(suite_versions())}")
    name = f"v{version}.json"
    data = json.loads(resources.files(__package__).joinpath(name).read_text(encoding="utf-8"))
    suite = parse_suite(data, f"suite {name}")
    if suite.version != version:
        raise ValueError(f"suite {name} says version {suite.version}")
    return suite


def baselines_table(suite: Suite, record: dict[str, Any]) -> str:
    """The Markdown table of the suite's scenarios and baselines from ``benchmarks/suite_baselines.py``'s record
    (``docs/results/suite-baselines.json``): the chosen law's and the other candidates' mean validation returns."""
    lines = [
        "| scenario | Gymnasium id | tier | baseline | its validation return | the other laws |",
        "|---|---|---|---|---:|---|",
    ]
    for s in suite.scenarios:
        laws = record["results"][s.name]["laws"]
        others = ", ".join(f"{n} {v['mean_return']:.0f}" for n, v in laws.items() if n != s.baseline)
        lines.append(
            f"| `{s.name}` | `{s.env_id}` | {s.tier} | **{s.baseline}** | {laws[s.baseline]['mean_return']:.0f} "
            f"| {others} |"
        )
    return "\n".join(lines)
