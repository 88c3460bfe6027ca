"""Record the paper defaults' exact outputs into ``tests/data/golden_defaults.npz``.

Run once at a commit whose outputs are the reference (it was run at fc04c49, before the seams
refactoring); ``tests/test_bitwise_defaults.py`` then compares every later commit with
``np.array_equal``.  Do not regenerate it to make that test pass: a difference means the defaults
changed.

    python tests/make_golden.py [--out tests/data/golden_defaults.npz]
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np

GOLDEN = pathlib.Path(__file__).with_name("data") / "golden_defaults.npz"
N_STEPS = 50
N_VECTOR = 11
SEED = 1234


def _actions(n_rows: int, seed: int) -> np.ndarray:
    """A fixed action sequence (N_STEPS, n_rows, 2), partly outside [-1, 1] (clipping)."""
    return np.random.default_rng(seed).uniform(-1.2, 1.2, (N_STEPS, n_rows, 2))


def _env_rollout(task: str) -> dict[str, np.ndarray]:
    from edt_gym.env import EDTDoublePendulumEnv

    env = EDTDoublePendulumEnv(task=task)
    obs, _ = env.reset(seed=SEED)
    out = {"obs": [obs], "reward": [], "terminated": [], "truncated": [], "state": [env.state]}
    for a in _actions(1, SEED)[:, 0]:
        obs, r, term, trunc, _ = env.step(a)
        if term or trunc:
            obs, _ = env.reset()
        out["obs"].append(obs)
        out["reward"].append(r)
        out["terminated"].append(term)
        out["truncated"].append(trunc)
        out["state"].append(env.state)
    return {k: np.array(v) for k, v in out.items()}


def _terminal_rollout() -> dict[str, np.ndarray]:
    """A stabilize episode started near the tumbling bound and pushed over it: the terminal lump."""
    from edt_gym.env import EDTDoublePendulumEnv

    env = EDTDoublePendulumEnv(task="stabilize")
    x0 = [6.6e6, 0.0, np.pi + 1.5, 0.0, 0.0, 1.28994e-3, 2e-4, 0.0]
    obs, _ = env.reset(seed=SEED, options={"state": x0})
    out = {"obs": [obs], "reward": [], "terminated": []}
    for _ in range(N_STEPS):
        obs, r, term, trunc, _ = env.step(np.array([1.0, -1.0]))
        out["obs"].append(obs)
        out["reward"].append(r)
        out["terminated"].append(term)
        if term or trunc:
            break
    return {k: np.array(v) for k, v in out.items()}


def _vector_rollout(task: str) -> dict[str, np.ndarray]:
    from edt_gym.vector_env import EDTDoublePendulumVectorEnv

    env = EDTDoublePendulumVectorEnv(N_VECTOR, task=task)
    obs, _ = env.reset(seed=SEED)
    out = {"obs": [obs], "reward": [], "terminated": [], "truncated": [], "state": [env.state]}
    for a in _actions(N_VECTOR, SEED + 1):
        obs, r, term, trunc, _ = env.step(a)
        out["obs"].append(obs)
        out["reward"].append(r)
        out["terminated"].append(term)
        out["truncated"].append(trunc)
        out["state"].append(env.state)
    return {k: np.array(v) for k, v in out.items()}


def _random_states(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Plant states (n, 8), currents (n, 2) A and reference states (n, 4) near the paper's operating region."""
    rng = np.random.default_rng(seed)
    x = np.column_stack(
        [
            rng.uniform(6.6e6, 9.9e6, n),
            rng.uniform(-np.pi, np.pi, n),
            rng.uniform(0.0, 2.0 * np.pi, n),
            rng.uniform(-np.pi, np.pi, n),
            rng.uniform(-2e3, 2e3, n),
            rng.uniform(5e-4, 1.5e-3, n),
            rng.uniform(-1e-3, 1e-3, n),
            rng.uniform(-1e-3, 1e-3, n),
        ]
    )
    u = rng.uniform(-10.0, 10.0, (n, 2))
    xm = np.column_stack([rng.uniform(0.0, 2 * np.pi, n), rng.uniform(-1, 1, n), rng.uniform(-1e-3, 1e-3, (n, 2))])
    return x, u, xm


def _model() -> dict[str, np.ndarray]:
    from edt_gym.physics.model import EDTModel

    model = EDTModel()
    x, u, xm = _random_states(64, SEED + 2)
    f, g = model.affine(x)
    fm, gm = model.reference_affine(xm, np.linspace(0.0, 7000.0, 64))
    return {"x": x, "u": u, "xm": xm, "f": f, "g": g, "rhs": model.rhs(x, u), "fm": fm, "gm": gm}


def _simulations() -> dict[str, np.ndarray]:
    from baselines.decoupling import DecouplingController
    from baselines.model_following import ModelFollowingController
    from edt_gym.physics.model import EDTModel
    from edt_gym.physics.simulate import simulate
    from edt_gym.transition import paper_initial_state

    model = EDTModel()
    out = {}
    x0, _ = paper_initial_state(False)
    dec = DecouplingController()
    s = simulate(model, x0, 600.0, lambda t, x: dec.currents(x), step=2.0, sample_interval=20.0)
    out.update({"dec_t": s.t, "dec_x": s.x, "dec_u": s.u})
    x0, xm0 = paper_initial_state(True)
    mf = ModelFollowingController()
    s = simulate(model, x0, 600.0, lambda t, x, xm: mf.currents(x, xm), xm0=xm0, step=2.0, sample_interval=20.0)
    out.update({"mf_t": s.t, "mf_x": s.x, "mf_u": s.u, "mf_xm": s.xm})
    return out


def golden_arrays() -> dict[str, np.ndarray]:
    """Every recorded array, by name (``<group>_<key>``)."""
    arrays: dict[str, np.ndarray] = {}
    for task in ("stabilize", "track"):
        arrays.update({f"env_{task}_{k}": v for k, v in _env_rollout(task).items()})
        arrays.update({f"vec_{task}_{k}": v for k, v in _vector_rollout(task).items()})
    arrays.update({f"term_{k}": v for k, v in _terminal_rollout().items()})
    arrays.update({f"model_{k}": v for k, v in _model().items()})
    arrays.update({f"sim_{k}": v for k, v in _simulations().items()})
    return arrays


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=pathlib.Path, default=GOLDEN)
    args = parser.parse_args()
    if args.out.exists():
        raise SystemExit(f"error: {args.out} exists; remove it explicitly to re-record the reference")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.out, **golden_arrays())
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
