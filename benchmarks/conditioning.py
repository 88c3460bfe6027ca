"""Condition number of the decoupling matrix b(x) = g[2:4, :] over all tether angles.

    python benchmarks/conditioning.py [--step-deg 1]

Prints, for orbit radii from perigee to apogee of the paper's orbit, the
smallest, median and largest 2-norm condition number of b over a grid of
(theta1, theta2) in [0, 2 pi) x [-pi, pi), and where the largest occurs.
"""

from __future__ import annotations

import numpy as np

from edt_gym.physics.model import EDTModel

try:  # python -m benchmarks.conditioning
    from benchmarks import _cli
except ImportError:  # python benchmarks/conditioning.py
    import _cli

MIN_STEP_DEG = 0.25  # (360 / 0.25)^2 = 2.1e6 grid states: ~1.5 GB peak (0.5 deg: 0.4 GB measured)


def main() -> None:
    parser = _cli.Parser(description=__doc__.splitlines()[0])
    parser.add_argument("--step-deg", type=_cli.positive_float, default=1.0, help="grid spacing [deg]")
    args = parser.parse_args()
    if not MIN_STEP_DEG <= args.step_deg <= 360.0:  # a finer grid holds (360 / step)^2 states
        parser.error(f"--step-deg must be in [{MIN_STEP_DEG}, 360], got {args.step_deg:g}")
    model = EDTModel()
    grid = np.deg2rad(np.arange(0.0, 360.0, args.step_deg))
    th1, th2 = np.meshgrid(grid, grid - np.pi, indexing="ij")
    print(f"{'Rc [km]':>8} {'min':>7} {'median':>7} {'max':>7}  argmax (theta1, theta2) [deg]   cond at (pi, 0)")
    for rc in (6.6e6, 7.5e6, 8.25e6, 9.0e6, 9.9e6):
        x = np.zeros((th1.size, 8))
        x[:, 0] = rc
        x[:, 2] = th1.ravel()
        x[:, 3] = th2.ravel()
        x[:, 5] = np.sqrt(model.params.mu / rc**3)
        _, g = model.affine(x)
        cond = np.linalg.cond(g[:, 2:4, :])
        i = int(np.argmax(cond))
        target = np.linalg.cond(model.affine(np.array([rc, 0, np.pi, 0, 0, x[0, 5], 0, 0]))[1][2:4])
        print(
            f"{rc / 1e3:8.0f} {cond.min():7.2f} {np.median(cond):7.2f} {cond.max():7.2f}  "
            f"({np.rad2deg(x[i, 2]):6.1f}, {np.rad2deg(x[i, 3]):6.1f}){'':14} {target:.2f}"
        )


if __name__ == "__main__":
    main()
