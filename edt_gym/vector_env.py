"""Native vector environment: N copies of EDTDoublePendulum-v0 stepped by one call of the compiled kernel.

``gymnasium.make_vec("EDTDoublePendulum-v0", num_envs=N,
vectorization_mode="vector_entry_point", **kwargs)`` returns
:class:`EDTDoublePendulumVectorEnv`.  Physics, observation, cost and
termination of all N environments run in one call of
:func:`edt_gym.transition.transition_batch` (the plant integrated in SIMD blocks of
``edt_gym.physics.kernel.LANES`` environments, the blocks multi-threaded over the cores
from ``parallel_threshold`` environments on); every argument of the single
environment is accepted, or its :class:`edt_gym.config.EnvConfig` as ``config=`` (not both),
so every scenario of :mod:`edt_gym.scenarios` works (``config=scenarios.get(name).config``).

Seeding rule (the same as ``SyncVectorEnv``): ``reset(seed=s)`` seeds
environment i with ``s + i``; ``reset(seed=[s0, s1, ...])`` seeds each
explicitly.  Each environment owns a generator made exactly as the single
environment's ``reset(seed=...)`` makes it, and draws from it in the same
order (plant parameters, initial state, observation noise), so environment i
is bit-for-bit the single environment reset with its seed -- observations,
rewards, terminations and truncations, also across autoresets (later
episodes continue the environment's generator, as ``reset()`` without a seed
does in the single environment).

Autoreset: ``metadata["autoreset_mode"]`` is ``NEXT_STEP`` by default
(Gymnasium's convention: the step after an episode ends resets that
environment, ignoring its action, with reward 0); ``SAME_STEP`` (reset inside
the ending step, its last observation in ``info["final_obs"]``; the other
``info`` entries then describe the step taken, i.e. the final state) and
``DISABLED`` (an ended environment is frozen: not stepped, reward 0, until
``reset``) are available with ``autoreset_mode=``.

``info`` holds arrays over the environments: ``state`` (N, 8) ((N, 12) with ``out_of_plane``), ``currents``
(N, 2) A, ``t`` (N,) s, ``status`` (N,) (0 running, 1 tumbling, 2 crash,
3 escape, 4 diverged; names in :data:`edt_gym.transition.STATUS_NAMES`),
``action_clipped`` (N,), the reward's terms ``reward_angle``, ``reward_rate``,
``reward_current``, ``reward_termination`` (N,) (as in the single
environment; 0 for an environment that was not stepped), and ``reference``
(N, 4) for "track"; each with its Gymnasium ``_key`` mask.

Threads (numba, torch):

- The kernel runs multi-threaded from ``parallel_threshold`` (64) environments on, over
  numba's threads (``NUMBA_NUM_THREADS``, default: the number of cores).  ``num_threads="auto"``
  (the default) sets the count, per step, to the cores not taken by other busy processes
  (:class:`edt_gym.threads.ThreadPolicy`: ``/proc/stat`` every 0.2 s, a clock read per step otherwise): every
  core on an idle machine, one fewer per busy competitor, at least one.  A parallel loop over
  blocks waits for its slowest thread, so a thread sharing its core with a busy process used to
  stall all the others (0.41x the single-thread rate with one competitor on 2 cores).  An
  integer ``num_threads`` fixes the count.  The count is set with ``numba.set_num_threads``,
  which is per Python thread: other ``parallel=True`` numba code run from the same thread
  inherits it.
- Threading layer: numba's default (OpenMP where available) is the fastest for raw stepping;
  :func:`edt_gym.threads.prefer_sleeping_threads` (called by ``train.py`` and ``edt-eval`` before any kernel runs)
  switches to the workqueue layer, whose threads sleep between calls instead of spinning beside
  torch; ``NUMBA_THREADING_LAYER`` overrides both.  Launches of the parallel kernel are serialised
  by a lock, so vector environments may be stepped from several Python threads (the workqueue
  layer would otherwise abort the process); the serial kernel (``nogil``) runs concurrently.
- torch: ``train.py --torch-threads`` (default 1) sets ``torch.set_num_threads``; the learner
  and the kernel take turns in one process, so one torch thread leaves the cores to the kernel.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.error import ClosedEnvironmentError, ResetNeeded
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from edt_gym import transition as _task
from edt_gym.config import EnvConfig, packed_plant
from edt_gym.env import EDTDoublePendulumEnv, resolve_config
from edt_gym.episodes import draw_start
from edt_gym.observation import DecodedObservation, decode_observation
from edt_gym.physics.kernel import field_factor_rows
from edt_gym.physics.model import EDTModel
from edt_gym.physics.validation import action_array, seed_value
from edt_gym.threads import PARALLEL_LOCK, ThreadPolicy, prefer_sleeping_threads, set_thread_count

__all__ = ["EDTDoublePendulumVectorEnv", "RowSnapshot", "ThreadPolicy", "prefer_sleeping_threads"]


@dataclass(frozen=True)
class RowSnapshot:
    """One environment's whole state, taken by :meth:`EDTDoublePendulumVectorEnv.snapshot` (data, read-only).

    ``rows``: that row of every array of the compiled transition's state (:class:`edt_gym.transition.TransitionState`,
    plant state, reference, time, step count, packed parameters, last outputs; None for an empty array), ``done``:
    whether its episode has ended, ``params`` / ``field``: the episode's plant and field, ``rng``: a copy of its
    generator (the observation noise of later steps); ``config``: the environment's config (restore checks it).
    """

    config: EnvConfig
    rows: tuple[np.ndarray | None, ...]
    done: bool
    params: Any
    field: Any
    rng: np.random.Generator


class EDTDoublePendulumVectorEnv(gym.vector.VectorEnv):
    """N EDT environments in struct-of-arrays form (see the module docstring).

    Args:
        num_envs: number of environments N.
        autoreset_mode: ``AutoresetMode`` (or its value string); default ``NEXT_STEP``.
        parallel_threshold: from this many environments on, the kernel runs multi-threaded.
        num_threads: ``"auto"`` (default: adapted to the machine's load, see :class:`ThreadPolicy`)
            or a fixed thread count of the multi-threaded kernel.
        config: an :class:`edt_gym.config.EnvConfig` of every environment, or None: then ``**kwargs``
            are the single environment's arguments (validated once into ``self.config``); not both.
        render_mode: None or "rgb_array" (a tuple of frames, one per environment).
    """

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.NEXT_STEP}  # noqa: RUF012

    def __init__(
        self,
        num_envs: int = 1,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        parallel_threshold: int = 64,
        num_threads: int | str = "auto",
        config: EnvConfig | None = None,
        *,
        render_mode: str | None = None,
        **kwargs: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        try:
            autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(
                f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, got {autoreset_mode!r}"
            ) from None
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        cfg = resolve_config(config, kwargs, type(self).__name__)
        self.config = cfg
        self._config = cfg.transition_config()  # the compiled transition's constants
        self.num_envs = int(num_envs)
        self.metadata = {**self.metadata, "autoreset_mode": autoreset_mode}
        self.autoreset_mode = autoreset_mode
        self.render_mode = render_mode
        self.single_observation_space = gym.spaces.Box(self._config.low, self._config.high, dtype=np.float32)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.task, self.tracking, self.dt, self.max_current = cfg.task, cfg.tracking, cfg.dt, cfg.max_current
        self.max_episode_steps = cfg.max_episode_steps
        if isinstance(parallel_threshold, bool) or not isinstance(parallel_threshold, (int, np.integer)):
            raise TypeError(f"parallel_threshold must be an integer, got {type(parallel_threshold).__name__}")
        self.thread_policy = ThreadPolicy(num_threads)
        self._kernel = self._parallel_kernel if self.num_envs >= parallel_threshold else _task.transition_batch

        n = self.num_envs
        self._state = cfg.transition_state(n, self._config)
        st = self._state
        self._x, self._xm, self._t, self._steps, self._prm, self._obs = st.x, st.xm, st.t, st.steps, st.prm, st.obs
        self._currents, self._codes, self._clipped = st.currents, st.status, st.clipped
        self._params = [cfg.params] * n
        self._fields = [cfg.field] * n
        self._done = np.zeros(n, dtype=np.bool_)  # the episode ended at the last step
        self._rngs = [seeding.np_random(None)[0] for _ in range(n)]
        self._mask = np.ones(n, dtype=np.bool_)  # the `_key` masks of info: every env has every key
        self._all = np.ones(n, dtype=np.bool_)
        self._renderer = None
        self._was_reset = False  # step() before the first reset() is refused (gymnasium's ResetNeeded)

    # --------------------------------------------------------------- helpers
    @property
    def params(self) -> list:
        """The plant parameters of each environment's current episode."""
        return list(self._params)

    @property
    def state(self) -> np.ndarray:
        """A copy of the plant states (N, 8), or (N, 12) with ``out_of_plane``."""
        return self._x.copy()

    def decode_observation(self, obs: np.ndarray) -> DecodedObservation:
        """Physical states of a batch of observations (see :mod:`edt_gym.observation`)."""
        return decode_observation(obs, plant=self.config.plant)

    def _parallel_kernel(self, *args: Any) -> None:
        """:func:`edt_gym.transition.transition_batch_parallel` with the policy's thread count, one launch at a time."""
        n = self.thread_policy.count()
        with PARALLEL_LOCK:
            set_thread_count(n)
            _task.transition_batch_parallel(*args)

    def _reset_one(self, i: int, seed: int | None) -> None:
        rng = seeding.np_random(seed)[0] if seed is not None else self._rngs[i]
        params, field, x, xm = draw_start(rng, self.config)  # the single environment's draws, in its order
        self._rngs[i] = rng  # only once the draw succeeded
        if params is not self._params[i] or field is not self._fields[i]:
            self._params[i] = params
            self._fields[i] = field
            self._prm[i] = packed_plant(params, field, self.config.plant)
        self._x[i], self._xm[i] = x, xm
        self._t[i] = 0.0
        self._steps[i] = 0
        self._currents[i] = 0.0
        self._state.command[i] = 0.0
        self._state.power[i] = 0.0
        self._codes[i] = 0
        self._clipped[i] = False
        self._done[i] = False
        _task.observe_row(self._config, self._state, i)
        self._noise(i)

    def _noise(self, i: int) -> None:
        sigma, cfg = self.config.observation_noise, self._config
        if sigma > 0.0:
            _task.add_observation_noise(self._obs[i], self._rngs[i], sigma, cfg.low, cfg.high)

    def _infos(self) -> dict[str, Any]:
        m = self._mask
        info: dict[str, Any] = {
            "state": self._x.copy(),
            "_state": m,
            "currents": self._currents.copy(),
            "_currents": m,
            "t": self._t.copy(),
            "_t": m,
            "status": self._codes.copy(),
            "_status": m,
            "action_clipped": self._clipped.copy(),
            "_action_clipped": m,
        }
        terms = self._state.reward_terms.T.copy()  # one copy; each term a contiguous row of it
        for k, name in enumerate(_task.REWARD_TERMS):
            info[name] = terms[k]
            info[f"_{name}"] = m
        if self.tracking:
            info["reference"] = self._xm.copy()
            info["_reference"] = m
        c, st = self.config, self._state
        if c.circuit is not None:
            info["commanded_currents"], info["_commanded_currents"] = st.command.copy(), m
            info["supply_power"], info["_supply_power"] = st.power.copy(), m
            info["emf"], info["_emf"] = st.emf.copy(), m
            info["current_bounds"], info["_current_bounds"] = st.bounds.reshape(-1, 2, 2).copy(), m
        if c.field.kappa_varies or c.random_pole_phase:
            kappa = np.empty(self.num_envs)
            field_factor_rows(self._t, st.prm, kappa)
            info["field_factor"], info["_field_factor"] = kappa, m
        if c.plant.info is not None:  # the plant's own entries (e.g. a chain's min_tension, sag), per row
            for key, value in c.plant.info(self._x, self._currents, self._t, st.prm).items():
                info[key], info[f"_{key}"] = value, m
        return info

    def _check_open(self) -> None:
        if self.closed:
            raise ClosedEnvironmentError("EDTDoublePendulumVectorEnv: the environment is closed")

    # ------------------------------------------------------------------- API
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        """Reset all (or, with ``options={"reset_mask": mask}``, some) environments.

        ``seed``: None, a non-negative integer s (environment i gets s + i) or a sequence of N
        seeds (each None or a non-negative integer).  ``reset_mask``: a boolean numpy array of
        shape (N,).  Everything is validated before any environment is reset.
        """
        if seed is None:
            seeds: list[int | None] = [None] * self.num_envs
        elif isinstance(seed, (list, tuple, np.ndarray)):
            if len(seed) != self.num_envs:
                raise ValueError(f"seed must be an int or a list of {self.num_envs} seeds, got {len(seed)}")
            seeds = [seed_value(f"seed[{i}]", s) for i, s in enumerate(seed)]
        else:
            base = seed_value("seed", seed)
            seeds = [base + i for i in range(self.num_envs)]  # type: ignore[operator]
        mask = np.ones(self.num_envs, dtype=np.bool_)
        if options:
            unknown = set(options) - {"reset_mask"}
            if unknown:
                raise ValueError(f"reset options accepts only 'reset_mask', got {sorted(unknown)}")
            mask = options["reset_mask"]
            if not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_ and mask.shape == (self.num_envs,)):
                got = (
                    f"{mask.dtype} array of shape {mask.shape}" if isinstance(mask, np.ndarray) else type(mask).__name__
                )
                raise ValueError(
                    f"options['reset_mask'] must be a boolean numpy array of shape ({self.num_envs},), got {got}"
                )
        self._check_open()
        if not self._was_reset and not mask.all():
            raise ResetNeeded("EDTDoublePendulumVectorEnv: the first reset() must reset every environment")
        for i in np.nonzero(mask)[0]:
            self._reset_one(int(i), seeds[i])
        self._was_reset = True
        return self._obs.copy(), self._infos()

    def step(self, actions: np.ndarray):
        """One control interval of every environment with the normalised currents ``actions`` (N, 2).

        Raises ``gymnasium.error.ResetNeeded`` before the first :meth:`reset`,
        ``gymnasium.error.ClosedEnvironmentError`` after :meth:`close`, ``TypeError`` / ``ValueError``
        for non-numeric, wrongly shaped or non-finite actions (the state is left as it was).  Any real
        array is accepted (float32, strided, Fortran-order, read-only); it reaches the compiled
        transition as a C-contiguous float64 copy, so no layout compiles a second kernel.
        """
        self._check_open()
        if not self._was_reset:
            raise ResetNeeded("EDTDoublePendulumVectorEnv: call reset() before step()")
        a = action_array("actions", actions, (self.num_envs, 2))
        if not _task.actions_finite(a):
            raise ValueError("actions must be finite")
        mode = self.autoreset_mode
        if mode == AutoresetMode.SAME_STEP:
            active = self._all
        else:
            active = ~self._done  # NEXT_STEP: ended envs reset now; DISABLED: they stay frozen
        st = self._state
        self._kernel(self._config, st, a, active)
        rewards, terminated, truncated = st.reward.copy(), st.terminated.copy(), st.truncated.copy()
        if self.config.observation_noise > 0.0:
            for i in np.nonzero(active)[0]:
                self._noise(int(i))
        ended = terminated | truncated
        if mode == AutoresetMode.NEXT_STEP and not active.all():
            for i in np.nonzero(~active)[0]:
                self._reset_one(int(i), None)  # the environment reports its new episode in this step
        infos = self._infos()
        if mode == AutoresetMode.SAME_STEP and ended.any():
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in np.nonzero(ended)[0]:
                final_obs[i] = self._obs[i].copy()
                self._reset_one(int(i), None)
            infos["final_obs"] = final_obs
            infos["_final_obs"] = ended.copy()
        self._done = ended if mode != AutoresetMode.DISABLED else (self._done | ended)
        return self._obs.copy(), rewards, terminated, truncated, infos

    def snapshot(self, index: int) -> RowSnapshot:
        """Environment ``index``'s whole state (a copy): :meth:`restore` puts it into any rows of an env of this config.

        An environment restored from a snapshot steps on bit for bit as the one it was taken from (same actions:
        same observations, rewards, terminations; the trajectory reference shares episode prefixes with it).
        """
        self._check_open()
        if not self._was_reset:
            raise ResetNeeded("EDTDoublePendulumVectorEnv: call reset() before snapshot()")
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index < self.num_envs:
            raise ValueError(f"index must be an integer in [0, {self.num_envs}), got {index!r}")
        i = int(index)
        rows = tuple(a[i].copy() if len(a) == self.num_envs else None for a in self._state)
        return RowSnapshot(
            self.config, rows, bool(self._done[i]), self._params[i], self._fields[i], copy.deepcopy(self._rngs[i])
        )

    def restore(self, snapshot: RowSnapshot, mask: np.ndarray | None = None) -> None:
        """Put ``snapshot`` into every environment (or those of the boolean ``mask`` (N,)); ``ValueError`` for a
        snapshot of another config.  Each restored environment gets its own copy of the snapshot's generator."""
        self._check_open()
        if not isinstance(snapshot, RowSnapshot):
            raise TypeError(f"snapshot must be a RowSnapshot, got {type(snapshot).__name__}")
        if snapshot.config != self.config:
            raise ValueError("snapshot was taken from an environment of another config")
        if mask is None:
            mask = self._all
        elif not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_ and mask.shape == (self.num_envs,)):
            raise ValueError(f"mask must be a boolean numpy array of shape ({self.num_envs},)")
        for a, row in zip(self._state, snapshot.rows, strict=True):
            if row is not None:
                a[mask] = row
        self._done[mask] = snapshot.done
        for i in np.nonzero(mask)[0]:
            self._params[i], self._fields[i] = snapshot.params, snapshot.field
            self._rngs[i] = copy.deepcopy(snapshot.rng)
        self._was_reset = True

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render_mode is None: pass render_mode='rgb_array' to render")
            return None
        if self._renderer is None:
            from edt_gym.rendering import Renderer

            self._renderer = Renderer("rgb_array", EDTDoublePendulumEnv.metadata["render_fps"])
        frames = []
        plant = self.config.plant
        for i in range(self.num_envs):
            model = EDTModel(self._params[i])
            xm = self._xm[i] if self.tracking else None
            x, rolls = plant.planar_of(self._x[i], self._prm[i]), plant.rolls(self._x[i])
            joints = None if plant.shape is None else plant.shape(self._x[i], self._prm[i])
            frames.append(
                self._renderer.draw(model, x, self._currents[i], self.max_current, self._t[i], xm, rolls, joints)
            )
        return tuple(frames)

    def close_extras(self, **kwargs: Any) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
