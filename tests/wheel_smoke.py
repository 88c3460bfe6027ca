"""The installed package's Gymnasium ids (run by .ci/wheel-smoke in a fresh venv outside the checkout; not a pytest
module): every suite id made with ``gym.make``, ``check_env`` clean on each (its warnings are errors), and the
scenario route ``scenarios.make`` giving the same first observation."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
from gymnasium.utils.env_checker import check_env

import edt_gym  # noqa: F401  (registers the ids)
from edt_gym import scenarios
from edt_lab.suite import load_suite


def main() -> None:
    suite = load_suite()
    for sc in suite.scenarios:
        env = gym.make(sc.env_id)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(env.unwrapped, skip_render_check=True)
        obs, _ = env.reset(seed=sc.first_seed)
        other = scenarios.make(sc.name)
        obs2, _ = other.reset(seed=sc.first_seed)
        assert np.array_equal(obs, obs2), sc.name
        print(f"{sc.env_id}: made, check_env clean")
        env.close()
        other.close()


if __name__ == "__main__":
    main()
