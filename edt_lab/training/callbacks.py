"""The SB3 callbacks of a training run: evaluation with the project's metrics, best model and checkpoints, each
saved as a run bundle (:func:`edt_lab.agents.bundle.save_bundle`)."""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

from edt_lab.agents.bundle import save_bundle

__all__ = ["CheckpointWithConfig", "EvalWithMetrics", "SaveBestCallback"]


class SaveBestCallback(BaseCallback):
    """``callback_on_new_best`` of the EvalCallback: saves ``best_model.zip`` with its config (and statistics)."""

    def __init__(self, folder: Path, config: dict[str, Any]) -> None:
        super().__init__()
        self.folder = folder
        self.config = config

    def _on_step(self) -> bool:
        best = float(self.parent.best_mean_reward) if self.parent is not None else None
        save_bundle(self.model, self.folder, "best_model", self.config, best_mean_reward=best, interrupted=False)
        return True


class CheckpointWithConfig(BaseCallback):
    """Every ``save_freq`` calls: ``checkpoints/model_<N>_steps.zip`` with its own config (and statistics)."""

    def __init__(self, save_freq: int, folder: Path, config: dict[str, Any]) -> None:
        super().__init__()
        self.save_freq = save_freq
        self.folder = folder
        self.config = config

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            save_bundle(self.model, self.folder, f"model_{self.num_timesteps}_steps", self.config, interrupted=False)
        return True


class EvalWithMetrics(EvalCallback):
    """SB3's :class:`EvalCallback` plus each episode's final angle error and success, one printed line per
    evaluation (unless ``quiet``) and a last evaluation after training (:meth:`evaluate_last`).

    The final angle error (rad) is :func:`edt_lab.evaluation.metrics.angle_errors`' norm at the episode's last step
    (``info["state"]``, and ``info["reference"]`` when tracking; nan where the environment does not report
    it); success: not terminated and final error <= :data:`edt_lab.evaluation.metrics.SETTLE_TOL`.  Both go into
    ``evaluations.npz`` (``final_errors``, ``successes``, shape (evaluations, episodes)) and TensorBoard
    (``eval/final_angle_error``, ``eval/success_rate``).
    """

    def __init__(self, eval_env, *, task: str, quiet: bool, **kwargs: Any) -> None:
        super().__init__(eval_env, **kwargs)
        self.task = task
        self.quiet = quiet
        self.evaluations_final_errors: list[list[float]] = []
        self._final_errors: list[float] = []
        self._mark = (0.0, 0)  # (wall clock s, num_timesteps) at the end of the previous evaluation

    def continue_run(self, npz: Path, best_mean_reward: float | None) -> str | None:
        """Continue an earlier run's ``evaluations.npz`` and best mean return (a resume in the run's folder).

        A file of another layout (other episode count, or written before ``final_errors``) is moved aside
        to ``evaluations_until_<N>.npz``; returns a note saying so, else None.
        """
        if best_mean_reward is not None and math.isfinite(best_mean_reward):
            self.best_mean_reward = float(best_mean_reward)
        if not npz.is_file():
            return None
        try:
            with np.load(npz, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
        except (OSError, ValueError) as e:
            arrays = {"error": str(e)}
        results = arrays.get("results")
        if (
            results is not None
            and results.ndim == 2
            and results.shape[1] == self.n_eval_episodes
            and "final_errors" in arrays
            and "timesteps" in arrays
            and "ep_lengths" in arrays
        ):
            self.evaluations_timesteps = [int(t) for t in arrays["timesteps"]]
            self.evaluations_results = results.tolist()
            self.evaluations_length = arrays["ep_lengths"].tolist()
            self.evaluations_final_errors = arrays["final_errors"].tolist()
            if "successes" in arrays:
                self.evaluations_successes = arrays["successes"].astype(bool).tolist()
            return None
        steps = arrays.get("timesteps")
        last = int(steps[-1]) if steps is not None and steps.size else 0
        aside = npz.with_name(f"evaluations_until_{last}.npz")
        os.replace(npz, aside)
        return f"kept the earlier evaluations (another layout) as {aside}"

    def _on_training_start(self) -> None:
        self._mark = (time.perf_counter(), int(self.model.num_timesteps))

    def _log_success_callback(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        super()._log_success_callback(locals_, globals_)
        if not locals_["done"]:
            return
        from edt_lab.evaluation.metrics import SETTLE_TOL, angle_errors

        info = locals_["info"]
        state, ref = info.get("state"), info.get("reference")
        if state is None or (self.task == "track" and ref is None):
            self._final_errors.append(math.nan)  # e.g. EDTVecEnv does not pass the reference of a track episode
            return
        xm = None if ref is None else np.asarray(ref, dtype=np.float64)[None]
        err = float(np.linalg.norm(angle_errors(self.task, np.asarray(state, dtype=np.float64)[None], xm)))
        self._final_errors.append(err)
        self._is_success_buffer.append(info.get("termination") is None and err <= SETTLE_TOL)
        self.logger.record_mean("eval/final_angle_error", err)

    def _on_step(self) -> bool:
        if not (self.eval_freq > 0 and self.n_calls % self.eval_freq == 0):
            return True
        started = time.perf_counter()
        rate = (self.num_timesteps - self._mark[1]) / max(started - self._mark[0], 1e-9)
        self._final_errors = []
        before = len(self.evaluations_timesteps)
        go_on = super()._on_step()
        if len(self.evaluations_timesteps) > before:
            self.evaluations_final_errors.append(self._final_errors)
            self._save()
            if not self.quiet:
                print(self.line(rate), flush=True)
        self._mark = (time.perf_counter(), int(self.num_timesteps))
        return go_on

    def _save(self) -> None:
        """``evaluations.npz`` with SB3's arrays and ``final_errors`` (tmp file + ``os.replace``)."""
        extra = {"successes": self.evaluations_successes} if self.evaluations_successes else {}
        target = Path(f"{self.log_path}.npz")
        tmp = target.with_name(f".{target.name}.tmp")
        with tmp.open("wb") as f:
            np.savez(
                f,
                timesteps=self.evaluations_timesteps,
                results=self.evaluations_results,
                ep_lengths=self.evaluations_length,
                final_errors=self.evaluations_final_errors,
                **extra,
            )
        os.replace(tmp, target)

    def line(self, rate: float) -> str:
        """The printed summary of the last evaluation."""
        returns = np.asarray(self.evaluations_results[-1], dtype=np.float64)
        errors = np.asarray(self._final_errors, dtype=np.float64)
        if errors.size and np.isfinite(errors).all():
            quality = (
                f"final angle error {errors.mean():.4f} rad, success {100 * np.mean(self._is_success_buffer):.0f} %"
            )
        else:
            quality = "final angle error n/a, success n/a"
        return (
            f"eval at {self.num_timesteps} steps: return {returns.mean():.1f} +/- {returns.std():.1f} "
            f"({returns.size} episode{'' if returns.size == 1 else 's'}), {quality}, {rate:.0f} env-steps/s"
        )

    def evaluate_last(self) -> None:
        """After ``learn``: one more evaluation on the final step unless the last one fell there."""
        self.num_timesteps = int(self.model.num_timesteps)
        if self.n_calls > 0 and (
            not self.evaluations_timesteps or self.evaluations_timesteps[-1] != self.num_timesteps
        ):
            every = self.eval_freq
            self.eval_freq = self.n_calls  # due now: one last evaluation on the final step
            try:
                self._on_step()
            finally:
                self.eval_freq = every
