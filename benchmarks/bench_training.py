"""Wall-clock time of the same training run with the native vector env and with DummyVecEnv.

Runs ``train.py`` twice, one after the other, with identical arguments except
``--vec`` (``native`` vs ``dummy``), and prints each run's training wall time
(``wall_time_s`` in its config, the time inside ``model.learn``) and the ratio.

    python benchmarks/bench_training.py [--algo ppo] [--n-envs 32] [--timesteps 200000] [--scenario nominal]
                                        [--torch-threads 2] [--hyperparams KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algo", default="ppo")
    parser.add_argument("--n-envs", type=int, default=32)
    parser.add_argument("--timesteps", type=int, default=200_000)
    parser.add_argument("--scenario", default="nominal")
    parser.add_argument("--residual", default="none")
    parser.add_argument("--torch-threads", type=int, default=2)
    parser.add_argument("--hyperparams", nargs="*", default=[], metavar="KEY=VALUE", help="passed to train.py")
    args = parser.parse_args()
    walls = {}
    with tempfile.TemporaryDirectory() as tmp:
        for vec in ("native", "dummy"):
            out = Path(tmp) / vec
            cmd = [
                sys.executable, str(ROOT / "train.py"), "--algo", args.algo, "--scenario", args.scenario,
                "--residual", args.residual, "--n-envs", str(args.n_envs), "--timesteps", str(args.timesteps),
                "--vec", vec, "--out", str(out), "--no-progress", "--torch-threads", str(args.torch_threads),
                "--hyperparams", "eval_freq=1000000000", "checkpoint_freq=1000000000", *args.hyperparams,
            ]  # fmt: skip
            print(" ".join(cmd[1:]))
            subprocess.run(cmd, check=True)
            walls[vec] = json.loads((out / "model.json").read_text())["wall_time_s"]
            print(f"--vec {vec}: {walls[vec]:.1f} s")
    print(
        f"{args.algo}, {args.n_envs} envs, {args.timesteps} steps: native {walls['native']:.1f} s, "
        f"dummy {walls['dummy']:.1f} s, speed-up {walls['dummy'] / walls['native']:.2f}x"
    )


if __name__ == "__main__":
    main()
