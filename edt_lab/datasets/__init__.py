"""Offline-RL datasets of the benchmark suite's scenarios in Minari's format (``minari.load_dataset``).

One dataset per scenario of the suite (:mod:`edt_lab.suite`) and policy, id ``edt-gym/<scenario>/<policy>-v0``
(:func:`dataset_id`):

==========  ===============================================================================================
``expert``  MPPI planned around the paper's law (``baselines.registry.make_policy("mppi", config)``, registry
            defaults, seeded with the episode's seed).  The suite's reference is an oracle of the held-out
            episodes only (open-loop currents of each of them): it cannot fly the training-range episodes a
            dataset holds, and replaying it would put the scoring episodes into the data.
``medium``  the shipped agent of the scenario (:data:`MEDIUM_AGENTS`: ``models/residual-<law>-<scenario>.zip``,
            :func:`edt_lab.agents.bundle.load_agent`, deterministic actions)
``random``  uniform random normalised currents (registry ``"random"``, seeded with the episode's seed)
==========  ===============================================================================================

Episode k of a dataset runs on the seed ``DATASET_SEED + k`` (:func:`dataset_seeds`: 10000 on, training-range
seeds, never the suite's held-out scoring seeds 90000 on nor the validation seeds 50000-50049 of model
selection), recorded by ``minari.DataCollector`` around ``gym.make(<the scenario's Gymnasium id>)``: the
observations, actions (float32 normalised currents), rewards, terminations and truncations are Minari's, and each
episode's seed is in its metadata (:func:`episode_seeds`), so that stepping its actions from that seed gives its
observations and rewards exactly (:func:`replay_episode`).  ``eval_env`` is the scenario's Gymnasium id; the
reference scores (:func:`ref_scores`, normalised returns ``minari.get_normalized_score``) are those of the suite:
``ref_min_score`` the scenario's baseline law's mean return on the held-out episodes, ``ref_max_score`` the
reference's there where the suite's reference file covers the scenario, else the best of MPPI's and the
shipped agent's there (:class:`RefScores`), the choice written in the dataset's description.

:func:`build_dataset` writes one dataset under a ``MINARI_DATASETS_PATH`` root, skips a complete one of the same
settings (a build record, :data:`BUILD_RECORD`, beside its ``data`` folder is written last), rebuilds a partial
one and refuses to replace one of other settings unless told to.  ``benchmarks/build_datasets.py`` is its
command line.
"""

from __future__ import annotations

import contextlib
import hashlib
import inspect
import json
import math
import os
import shutil
import warnings
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from edt_lab.agents.shipped import MODELS
from edt_lab.seeds import DATASET_SEED, DISTILL_SEED, HELD_OUT_SEED, VALIDATION_SEED
from edt_lab.suite import SuiteScenario
from edt_lab.suite.reference import ScenarioReference

__all__ = [
    "AUTHOR",
    "BUILD_RECORD",
    "CODE_PERMALINK",
    "DATASET_SEED",
    "DATASET_VERSION",
    "MAX_EPISODES",
    "MAX_REF_MPPI_EPISODES",
    "MEDIUM_AGENTS",
    "NAMESPACE",
    "POLICIES",
    "RefScores",
    "build_dataset",
    "build_key",
    "cached_ref_scores",
    "dataset_id",
    "dataset_seeds",
    "dataset_status",
    "episode_seeds",
    "medium_agent",
    "ref_scores",
    "replay_episode",
    "score_key",
]

#: Minari namespace of the datasets: ids ``edt-gym/<scenario>/<policy>-v<DATASET_VERSION>``.
NAMESPACE = "edt-gym"
#: Version of the datasets' ids; a change of what a dataset holds makes a new one.
DATASET_VERSION = 0
#: The policies a dataset is recorded with (module docstring).
POLICIES = ("expert", "medium", "random")
#: Most episodes of one dataset: its seeds stay below the distillation's (:data:`edt_lab.seeds.DISTILL_SEED`).
MAX_EPISODES = 1_000
#: Most held-out episodes MPPI flies for ``ref_max_score`` where no reference covers a scenario (the suite's 20).
MAX_REF_MPPI_EPISODES = 20
#: The builder, as the datasets' ``code_permalink`` (its path in the repository).
CODE_PERMALINK = "benchmarks/build_datasets.py"
AUTHOR = "edt-gym developers"
#: The build record, written beside a dataset's ``data`` folder once the dataset is complete.
BUILD_RECORD = "edt-gym-build.json"
#: Minari's storage format of the datasets (pyarrow; Minari's default, HDF5, needs h5py).
DATA_FORMAT = "arrow"
#: The shipped agent of each scenario (in :data:`edt_lab.agents.shipped.MODELS`), the ``medium`` policy: the
#: residual agent the docs name.
MEDIUM_AGENTS = {
    "saturated": "residual-decoupling-saturated.zip",
    "mismatch": "residual-decoupling-mismatch.zip",
    "noisy": "residual-decoupling-noisy.zip",
    "coarse": "residual-decoupling-coarse.zip",
    "realistic": "residual-decoupling-realistic.zip",
    "track-saturated": "residual-model-following-track-saturated.zip",
    "track-realistic": "residual-model-following-track-realistic.zip",
    "inclined-3d": "residual-allocation-3d-inclined-3d.zip",
    "realistic-3d": "residual-allocation-3d-realistic-3d.zip",
}

assert DATASET_SEED + MAX_EPISODES <= min(DISTILL_SEED, VALIDATION_SEED, HELD_OUT_SEED)


def dataset_id(scenario: str, policy: str) -> str:
    """The Minari id of the dataset of ``policy`` on ``scenario``: ``edt-gym/<scenario>/<policy>-v0``."""
    if policy not in POLICIES:
        raise ValueError(f"policy must be one of {', '.join(POLICIES)}, got {str(policy)[:60]!r}")
    return f"{NAMESPACE}/{scenario}/{policy}-v{DATASET_VERSION}"


def _check_episodes(episodes: Any) -> int:
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or not 1 <= episodes <= MAX_EPISODES:
        raise ValueError(f"episodes must be a whole number in 1..{MAX_EPISODES}, got {episodes!r}")
    return int(episodes)


def dataset_seeds(episodes: int) -> range:
    """The seeds of a dataset's ``episodes`` episodes: ``DATASET_SEED`` on (training-range seeds)."""
    return range(DATASET_SEED, DATASET_SEED + _check_episodes(episodes))


def medium_agent(scenario: str, models: str | Path = MODELS) -> Path:
    """The shipped agent bundle of ``scenario`` in the folder ``models`` (``ValueError`` if the scenario has none,
    the file is missing, or its config names another scenario)."""
    from edt_lab.agents.schema import config_path, read_config

    if scenario not in MEDIUM_AGENTS:
        raise ValueError(
            f"scenario {scenario!r} has no shipped agent for the medium policy (those with one: "
            f"{', '.join(MEDIUM_AGENTS)})"
        )
    path = Path(models) / MEDIUM_AGENTS[scenario]
    if not path.is_file():
        raise ValueError(f"no model file {str(path)!r} (the medium policy of {scenario!r}; --models names the folder)")
    trained = read_config(config_path(path)).get("scenario")
    if trained != scenario:
        raise ValueError(f"model {str(path)!r} was trained on {trained!r}, not on {scenario!r}")
    return path


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(2**20), b""):
            h.update(block)
    return h.hexdigest()


def _digest(settings: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(settings, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _mppi_defaults() -> dict[str, Any]:
    """MPPI's default settings (a change of them changes the expert and the MPPI reference score)."""
    from baselines.mppi import MPPIPolicy

    return {k: repr(p.default) for k, p in inspect.signature(MPPIPolicy).parameters.items() if p.default is not p.empty}


def _versions() -> dict[str, str]:
    import importlib.metadata

    return {p: importlib.metadata.version(p) for p in ("edt-gym", "minari")}


# --- the reference scores -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RefScores:
    """A scenario's reference scores (module docstring) and where they come from.

    ``min_score``: the baseline law ``law``'s mean return on the held-out episodes ``seeds`` (first, last);
    ``max_score``: by ``max_source``, the suite's reference's mean return on the same episodes ("reference"), or,
    where no reference covers the scenario, the best of MPPI's ("mppi") and the shipped agent's ("agent", the
    medium policy, where the scenario has one) there; ``candidates`` their mean returns (and the law's).  A max not
    above the min (no candidate beats the law: no headroom to normalise) is refused.
    """

    scenario: str
    law: str
    seeds: tuple[int, int]
    min_score: float
    max_score: float
    max_source: str
    candidates: dict[str, float] | None = None

    def __post_init__(self) -> None:
        if self.max_source not in ("reference", "mppi", "agent"):
            raise ValueError(f"max_source must be reference, mppi or agent, got {self.max_source!r}")
        for key in ("min_score", "max_score"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{key} must be a finite number, got {v!r}")
        if not self.max_score > self.min_score:
            raise ValueError(
                f"{self.scenario}: ref_max_score {self.max_score:.6g} is not above ref_min_score {self.min_score:.6g} "
                f"(no headroom over the baseline law: normalised scores would divide by zero; {self.candidates})"
            )

    def sentence(self) -> str:
        """What the two scores are, for a dataset's description."""
        first, last = self.seeds
        text = (
            f"ref_min_score = {self.min_score:.10g}: the suite's baseline law of the scenario ({self.law}), its mean "
            f"return on the suite's held-out episodes {first}-{last}. ref_max_score = {self.max_score:.10g}: "
        )
        if self.max_source == "reference":
            return text + (
                "the suite's reference (an oracle open-loop current sequence per episode, "
                "edt_lab.suite.reference), its mean return on the same held-out episodes."
            )
        means = ", ".join(f"{k} {v:.10g}" for k, v in (self.candidates or {}).items())
        return text + (
            "no reference file covered this scenario, so the best of MPPI (registry defaults, seed 0) and the "
            f"shipped agent (the medium policy) on the same episodes, their mean returns there ({means}); "
            f"chosen: {self.max_source}."
        )

    def to_json(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_json(cls, data: Any, where: str) -> RefScores:
        """From :meth:`to_json`'s form; ``ValueError`` naming ``where``."""
        keys = set(cls.__dataclass_fields__)
        if not isinstance(data, dict) or set(data) != keys:
            raise ValueError(f"{where}: reference scores must have exactly the keys {', '.join(sorted(keys))}")
        seeds = data["seeds"]
        if not (isinstance(seeds, list) and len(seeds) == 2 and all(isinstance(s, int) for s in seeds)):
            raise ValueError(f"{where}: seeds must be [first, last]")
        try:
            return cls(**{**data, "seeds": (seeds[0], seeds[1])})
        except (TypeError, ValueError) as e:
            raise ValueError(f"{where}: {e}") from None


def _reference_digest(reference: ScenarioReference | None) -> str | None:
    if reference is None:
        return None
    h = hashlib.sha256()
    for f in fields(reference):  # every array of the reference (its episodes, actions and returns)
        value = getattr(reference, f.name)
        if isinstance(value, np.ndarray):
            h.update(f.name.encode() + np.ascontiguousarray(value).tobytes())
    return h.hexdigest()[:16]


def _check_mppi_episodes(mppi_episodes: Any, scenario: SuiteScenario) -> int:
    top = min(MAX_REF_MPPI_EPISODES, scenario.episodes)
    if mppi_episodes is None:
        return top
    if isinstance(mppi_episodes, bool) or not isinstance(mppi_episodes, (int, np.integer)) or not 1 <= mppi_episodes:
        raise ValueError(f"mppi_episodes must be a whole number in 1..{top}, got {mppi_episodes!r}")
    if mppi_episodes > top:
        raise ValueError(f"mppi_episodes must be a whole number in 1..{top}, got {mppi_episodes!r}")
    return int(mppi_episodes)


def _candidate_agent(scenario: SuiteScenario, models: str | Path) -> Path | None:
    return medium_agent(scenario.name, models) if scenario.name in MEDIUM_AGENTS else None


def score_key(
    scenario: SuiteScenario,
    reference: ScenarioReference | None,
    mppi_episodes: int | None = None,
    models: str | Path = MODELS,
) -> str:
    """Digest of everything :func:`ref_scores` depends on (no episode is run)."""
    n = None if reference is not None else _check_mppi_episodes(mppi_episodes, scenario)
    agent = None if reference is not None else _candidate_agent(scenario, models)
    return _digest(
        {
            "scenario": scenario.name,
            "config": scenario.config.to_json(),
            "baseline": scenario.baseline,
            "seeds": [scenario.first_seed, scenario.episodes],
            "reference": _reference_digest(reference),
            "mppi": None if n is None else {"episodes": n, "defaults": _mppi_defaults()},
            "agent": None if agent is None else _sha256(agent),
            "versions": _versions(),
        }
    )


def _returns(scenario: SuiteScenario, policy: Any, episodes: int) -> np.ndarray:
    from edt_lab.evaluation.rollout import evaluate_batched

    _, results = evaluate_batched(
        {"config": scenario.config}, policy, episodes, scenario.first_seed, chunk=episodes, keep_results=True
    )
    return np.array([r.ret for r in results], dtype=np.float64)


def ref_scores(
    scenario: SuiteScenario,
    reference: ScenarioReference | None,
    *,
    mppi_episodes: int | None = None,
    models: str | Path = MODELS,
    progress: Callable[[str], None] | None = None,
) -> RefScores:
    """The reference scores of ``scenario`` (:class:`RefScores`): the baseline law on its held-out episodes and
    ``reference`` there (the suite's reference of the scenario, its law returns checked against a fresh run of
    the law); without one, the law, MPPI and the shipped agent of ``models`` on the first ``mppi_episodes`` of
    them (1-20, None: all; MPPI ~25 s an episode of ``coarse``, 0.5-3 min of the others on the 2-core machine)."""
    from baselines.registry import make_policy

    say = progress or (lambda text: None)
    if reference is not None and reference.name != scenario.name:
        raise ValueError(f"the reference of {reference.name!r} is not scenario {scenario.name!r}'s")
    n = scenario.episodes if reference is not None else _check_mppi_episodes(mppi_episodes, scenario)
    agent = None if reference is not None else _candidate_agent(scenario, models)
    say(f"{scenario.name}: {scenario.baseline} (baseline) on {n} held-out episodes")
    law = _returns(scenario, make_policy(scenario.baseline, scenario.config), n)
    seeds = (scenario.first_seed, scenario.first_seed + n - 1)
    low = float(np.mean(law))
    if reference is not None:
        best = float(np.mean(reference.check_law_returns(scenario.seeds, law, scenario.baseline)))
        return RefScores(scenario.name, scenario.baseline, seeds, low, best, "reference")
    candidates = {"law": low}
    if agent is not None:
        from edt_lab.agents.agent import load_agent

        say(f"{scenario.name}: the shipped agent {agent.name} on {n} held-out episodes")
        candidates["agent"] = float(np.mean(_returns(scenario, load_agent(agent), n)))
    say(f"{scenario.name}: MPPI on {n} held-out episodes")
    candidates["mppi"] = float(np.mean(_returns(scenario, make_policy("mppi", scenario.config, seed=0), n)))
    source = max(("mppi", "agent"), key=lambda k: candidates.get(k, -math.inf))
    return RefScores(scenario.name, scenario.baseline, seeds, low, candidates[source], source, candidates)


#: The folder of a root's cached reference scores (hidden: Minari lists no dataset there).
REF_SCORES_DIR = ".edt-gym-ref-scores"


def cached_ref_scores(
    root: str | Path,
    scenario: SuiteScenario,
    reference: ScenarioReference | None,
    *,
    mppi_episodes: int | None = None,
    models: str | Path = MODELS,
    progress: Callable[[str], None] | None = None,
) -> RefScores:
    """:func:`ref_scores`, kept in ``root/.edt-gym-ref-scores/<scenario>-<score_key>.json`` (data) so that the
    datasets of one scenario, and a resumed build, run the law, MPPI and the agent once; a file that cannot be
    read is recomputed."""
    key = score_key(scenario, reference, mppi_episodes, models)
    path = Path(root) / REF_SCORES_DIR / f"{scenario.name}-{key}.json"
    if path.is_file() and path.stat().st_size < 2**16:
        try:
            scores = RefScores.from_json(json.loads(path.read_text()), str(path))
            if scores.scenario == scenario.name:
                return scores
        except (OSError, ValueError, RecursionError):
            pass
    scores = ref_scores(scenario, reference, mppi_episodes=mppi_episodes, models=models, progress=progress)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(scores.to_json(), indent=2) + "\n")
    tmp.replace(path)
    return scores


# --- recording ------------------------------------------------------------------------------------------------


@contextlib.contextmanager
def _datasets_path(root: Path) -> Iterator[None]:
    """``MINARI_DATASETS_PATH`` set to ``root`` inside the block (Minari reads it on every call)."""
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def _policy_text(scenario: SuiteScenario, policy: str, agent: Path | None) -> tuple[str, str]:
    """(``algorithm_name``, the description's sentence) of ``policy``."""
    if policy == "expert":
        return (
            "MPPI (baselines.mppi.MPPIPolicy, registry defaults, seeded with the episode's seed)",
            "expert: MPPI planned around the paper's law on the nominal model (baselines.registry "
            "make_policy('mppi', config), registry defaults, seeded with each episode's seed). The suite's "
            "reference is not used: it holds open-loop currents of the held-out episodes only.",
        )
    if policy == "medium":
        name = agent.name if agent is not None else "?"
        return (
            f"shipped agent models/{name} (edt_lab.agents.bundle.load_agent, deterministic actions)",
            f"medium: the shipped agent models/{name} (a residual PPO agent on a law, "
            "edt_lab.agents.bundle.load_agent), its deterministic actions.",
        )
    return (
        "uniform random normalised currents (baselines registry 'random', seeded with the episode's seed)",
        "random: uniform random normalised currents in [-1, 1] (baselines registry 'random', seeded with each "
        "episode's seed).",
    )


def _make_policy(scenario: SuiteScenario, policy: str, seed: int, agent: Any) -> Any:
    from baselines.registry import make_policy

    if policy == "expert":
        return make_policy("mppi", scenario.config, seed=seed)
    if policy == "random":
        return make_policy("random", scenario.config, seed=seed)
    return agent


def _record(
    collector: Any, scenario: SuiteScenario, policy: str, seeds: range, agent: Any, say: Callable[[str], None]
) -> None:
    """Fly ``policy`` on each episode of ``seeds`` through the ``minari.DataCollector`` ``collector``."""
    steps = scenario.config.max_episode_steps
    for k, seed in enumerate(seeds):
        pol = _make_policy(scenario, policy, seed, agent)
        if hasattr(pol, "reset"):
            pol.reset()
        obs, _ = collector.reset(seed=int(seed))
        state = None
        for t in range(steps):
            action, state = pol.predict(obs, state=state, episode_start=np.array([t == 0]), deterministic=True)
            a = np.clip(np.asarray(action, dtype=np.float32).reshape(2), -1.0, 1.0)
            obs, _, terminated, truncated, _ = collector.step(a)
            if terminated or truncated:
                break
        else:
            raise RuntimeError(f"{scenario.name}: episode {seed} did not end after its {steps} steps")
        if (k + 1) % max(1, len(seeds) // 10) == 0 or k + 1 == len(seeds):
            say(f"{dataset_id(scenario.name, policy)}: {k + 1}/{len(seeds)} episodes")


def description(scenario: SuiteScenario, policy: str, episodes: int, scores: RefScores, agent: Path | None) -> str:
    """The dataset's description: what it holds, its seeds, its policy and its reference scores."""
    seeds = dataset_seeds(episodes)
    return (
        f"{scenario.name} ({scenario.env_id}, the suite's tier '{scenario.tier}'), {episodes} episodes of seeds "
        f"{seeds[0]}-{seeds[-1]}: training-range seeds (edt_lab.datasets.DATASET_SEED), never the suite's held-out "
        f"scoring seeds ({scenario.first_seed}-{scenario.first_seed + scenario.episodes - 1}) nor the validation "
        f"seeds of model selection ({VALIDATION_SEED}-{VALIDATION_SEED + 49}). Policy: "
        f"{_policy_text(scenario, policy, agent)[1]} Recorded by minari.DataCollector around "
        f"gym.make('{scenario.env_id}'): observations, actions (float32 normalised currents), rewards, "
        "terminations and truncations as the environment gives them; each episode's seed is in its metadata, and "
        "its actions stepped from that seed give its observations and rewards exactly. "
        f"{scores.sentence()} Built by {CODE_PERMALINK} (edt_lab.datasets)."
    )


def episode_seeds(dataset: Any) -> list[int]:
    """The reset seed of each episode of the Minari ``dataset`` (from its episode metadata)."""
    meta = dataset.storage.get_episode_metadata(dataset.episode_indices)
    return [int(m["seed"]) for m in meta]


def replay_episode(env_id: str, seed: int, actions: np.ndarray) -> dict[str, np.ndarray]:
    """``actions`` (T, 2) stepped through ``gym.make(env_id)`` reset with ``seed``: its ``observations`` (T + 1,
    obs_dim), ``rewards``, ``terminations`` and ``truncations`` (T,), as a dataset's episode holds them."""
    import gymnasium as gym

    env = gym.make(env_id)
    try:
        obs, _ = env.reset(seed=int(seed))
        out: dict[str, list] = {"observations": [obs], "rewards": [], "terminations": [], "truncations": []}
        for a in np.asarray(actions):
            obs, r, terminated, truncated, _ = env.step(a)
            out["observations"].append(obs)
            out["rewards"].append(r)
            out["terminations"].append(terminated)
            out["truncations"].append(truncated)
    finally:
        env.close()
    return {k: np.asarray(v) for k, v in out.items()}


# --- building -------------------------------------------------------------------------------------------------


def build_key(scenario: SuiteScenario, policy: str, episodes: int, agent: Path | None) -> str:
    """Digest of everything a dataset's episodes depend on (``agent``: the medium policy's bundle, else None)."""
    return _digest(
        {
            "dataset": dataset_id(scenario.name, policy),
            "config": scenario.config.to_json(),
            "seeds": [DATASET_SEED, episodes],
            "agent": _sha256(agent) if agent is not None else None,
            "mppi": _mppi_defaults() if policy == "expert" else None,
            "format": DATA_FORMAT,
            "versions": _versions(),
        }
    )


def _dataset_dir(root: Path, did: str) -> Path:
    path = Path(root) / did
    for parent in [path, *path.parents]:
        if parent == Path(root):
            break
        if parent.is_symlink():
            raise ValueError(f"dataset folder {str(path)!r}: {str(parent)!r} is a symbolic link; refused")
    return path


def dataset_status(root: str | Path, did: str, build_key: str, key_of_scores: str) -> str:
    """``"missing"``, ``"complete"`` (built with these keys: skip it), ``"other"`` (complete, other settings) or
    ``"partial"`` (a folder without a readable build record: an interrupted build) of the dataset ``did``."""
    path = _dataset_dir(Path(root), did)
    if not path.exists():
        return "missing"
    try:
        record = json.loads((path / BUILD_RECORD).read_text())
        complete = isinstance(record, dict) and record.get("dataset_id") == did and (path / "data").is_dir()
    except (OSError, ValueError, RecursionError):
        complete = False
    if not complete:
        return "partial"
    same = record.get("build_key") == build_key and record.get("score_key") == key_of_scores
    return "complete" if same else "other"


def build_dataset(
    scenario: SuiteScenario,
    policy: str,
    episodes: int,
    root: str | Path,
    scores: RefScores | Callable[[], RefScores],
    *,
    reference: ScenarioReference | None = None,
    mppi_episodes: int | None = None,
    models: str | Path = MODELS,
    overwrite: bool = False,
    progress: Callable[[str], None] | None = None,
) -> str:
    """Write the dataset of ``policy`` on ``scenario`` (``episodes`` episodes) under the Minari root ``root``;
    returns ``"skipped"`` (complete, same settings), ``"built"`` or ``"rebuilt"`` (a partial one, or, with
    ``overwrite``, one of other settings).

    ``scores``: the scenario's :class:`RefScores`, or a function that returns them (called only if the dataset
    is built); ``reference`` and ``mppi_episodes`` are what they were made from (:func:`score_key`).
    ``ValueError`` before any episode for a bad argument, a missing agent or a dataset of other settings without
    ``overwrite``.
    """
    import gymnasium as gym

    say = progress or (lambda text: None)
    did = dataset_id(scenario.name, policy)
    episodes = _check_episodes(episodes)
    root = Path(root)
    agent_path = medium_agent(scenario.name, models) if policy == "medium" else None
    key = build_key(scenario, policy, episodes, agent_path)
    skey = score_key(scenario, reference, mppi_episodes, models)
    status = dataset_status(root, did, key, skey)
    if status == "complete":
        say(f"{did}: complete, skipped")
        return "skipped"
    if status == "other" and not overwrite:
        raise ValueError(
            f"dataset {did} in {str(root)!r} was built with other settings (episodes, agent, reference scores or "
            "versions); pass overwrite (--overwrite) to rebuild it"
        )
    agent = None
    if agent_path is not None:
        from edt_lab.agents.agent import load_agent

        agent = load_agent(agent_path)
    if callable(scores):
        scores = scores()
    if scores.scenario != scenario.name:
        raise ValueError(f"the reference scores are scenario {scores.scenario!r}'s, not {scenario.name!r}'s")
    path = _dataset_dir(root, did)
    if path.exists():
        say(f"{did}: {'a partial dataset' if status == 'partial' else 'other settings'}, rebuilt")
        shutil.rmtree(path)
    algorithm, _ = _policy_text(scenario, policy, agent_path)
    import minari

    root.mkdir(parents=True, exist_ok=True)
    with _datasets_path(root), warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"`author_email` is set to None", category=UserWarning)
        collector = minari.DataCollector(gym.make(scenario.env_id), data_format=DATA_FORMAT)
        try:
            _record(collector, scenario, policy, dataset_seeds(episodes), agent, say)
            dataset = collector.create_dataset(
                dataset_id=did,
                eval_env=scenario.env_id,
                algorithm_name=algorithm,
                author=AUTHOR,
                code_permalink=CODE_PERMALINK,
                ref_min_score=scores.min_score,
                ref_max_score=scores.max_score,
                description=description(scenario, policy, episodes, scores, agent_path),
                requirements=[f"edt-gym=={_versions()['edt-gym']}", f"minari=={_versions()['minari']}"],
            )
        finally:
            collector.close()
    if dataset.total_episodes != episodes:
        raise RuntimeError(f"{did}: {dataset.total_episodes} episodes written, not {episodes}")
    record = {
        "dataset_id": did,
        "build_key": key,
        "score_key": skey,
        "episodes": episodes,
        "seeds": [DATASET_SEED, DATASET_SEED + episodes - 1],
        "ref_scores": scores.to_json(),
    }
    tmp = path / (BUILD_RECORD + ".tmp")
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    tmp.replace(path / BUILD_RECORD)
    say(f"{did}: {episodes} episodes written")
    return "built" if status == "missing" else "rebuilt"
