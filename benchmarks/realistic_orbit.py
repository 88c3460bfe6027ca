"""One orbit of the paper's decoupling scenario seen by the realistic model (docs/model.md E1-E3).

    python benchmarks/realistic_orbit.py [--out docs/results/realistic-orbit.png] [--overwrite] [--inclination-deg 30]
                                         [--pole-phase-deg 0] [--max-power 5000] [--density CSV]

The paper's closed loop (its plant, its decoupling law evaluated at every RK4
stage, Fig. 2's initial state) is simulated for one orbital period.  Along
that trajectory the script evaluates what the realistic model says: the field
factor kappa(t) of a tilted dipole (IGRF-14 tilt) for an orbit of the given
inclination, the motional EMF of each tether, the feasible current interval
of each tether (supplies of ``--max-power`` W each, E2, and the plasma-density
bound, E3) and the currents the paper's law asks for.  Writes the figure and,
next to it, a JSON file of the summary numbers (also printed); existing files are replaced only with
``--overwrite``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from baselines.decoupling import DecouplingController
from edt_gym.physics.circuit import CircuitModel, DensityProfile, load_electron_density
from edt_gym.physics.model import EDTModel
from edt_gym.physics.params import REFERENCE_TILT, Circuit, Field
from edt_gym.physics.simulate import simulate

try:  # python -m benchmarks.realistic_orbit
    from benchmarks import _cli
except ImportError:  # python benchmarks/realistic_orbit.py
    import _cli

PAPER_X0 = np.array([6.6e6, 0.0, math.pi, 0.2, 0.0, 1.28994e-3, 0.0, 0.0])
PERIOD = 7457.0  # s, the paper's orbit
MAX_CURRENT = 10.0  # A, the paper's limit


def setup(
    inclination_deg: float, pole_phase_deg: float, max_power: float, density: Path | None
) -> tuple[Field, Circuit, DensityProfile]:
    """The field, the circuit (power and plasma limits) and the density profile of the arguments.

    Raises:
        ValueError, TypeError: a value out of range (named); OSError: ``density`` cannot be read.
    """
    field = Field(
        inclination=math.radians(inclination_deg), tilt=REFERENCE_TILT, pole_phase=math.radians(pole_phase_deg)
    )
    return field, Circuit(max_power=max_power, plasma=True), load_electron_density(density)


def run(inclination_deg: float, pole_phase_deg: float, max_power: float, density: Path | None) -> dict:
    """Simulate and evaluate; returns the sampled series and the summary (plain python and numpy)."""
    field, circuit, profile = setup(inclination_deg, pole_phase_deg, max_power, density)
    model = EDTModel()
    law = DecouplingController(max_current=MAX_CURRENT)
    sim = simulate(model, PAPER_X0, PERIOD, lambda t, x: law.currents(x), step=1.0, sample_interval=10.0)
    full = CircuitModel(field=field, circuit=circuit, profile=profile)
    power_only = CircuitModel(field=field, circuit=Circuit(max_power=max_power))
    lo, hi, emf = full.bounds_and_emf(sim.x, sim.t, MAX_CURRENT)
    lo_p, hi_p = power_only.current_bounds(sim.x, sim.t, MAX_CURRENT)
    kappa = full.field_factor(sim.t)
    altitude = sim.x[:, 0] - model.params.earth_radius
    outside = (sim.u < lo - 1e-9) | (sim.u > hi + 1e-9)
    power = full.supply_power(sim.x, sim.t, sim.u)
    summary = {
        "inclination_deg": inclination_deg,
        "tilt_deg": math.degrees(REFERENCE_TILT),
        "pole_phase_deg": pole_phase_deg,
        "max_power_W": max_power,
        "kappa_range": [float(kappa.min()), float(kappa.max())],
        "emf_range_kV": [float(emf.min() / 1e3), float(emf.max() / 1e3)],
        "emf_at_start_kV": (emf[0] / 1e3).tolist(),
        "interval_at_start_A": [[float(lo[0, k]), float(hi[0, k])] for k in range(2)],
        "altitude_range_km": [float(altitude.min() / 1e3), float(altitude.max() / 1e3)],
        "paper_law_outside_interval_fraction": outside.mean(axis=0).tolist(),
        "paper_law_peak_supply_power_kW": (power.max(axis=0) / 1e3).tolist(),
    }
    return {
        "t": sim.t,
        "u": sim.u,
        "lo": lo,
        "hi": hi,
        "lo_p": lo_p,
        "hi_p": hi_p,
        "emf": emf,
        "kappa": kappa,
        "altitude": altitude,
        "summary": summary,
    }


def plot(data: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = data["t"] / PERIOD
    fig, axes = plt.subplots(4, 1, figsize=(8.0, 9.5), sharex=True, constrained_layout=True)
    s = data["summary"]
    axes[0].plot(t, data["kappa"], color="k")
    axes[0].set_ylabel("field factor κ(t)")
    axes[0].set_title(
        f"Paper's decoupling run (Fig. 2) under the realistic model: i = {s['inclination_deg']:.0f}°, "
        f"tilt {s['tilt_deg']:.1f}°, {s['max_power_W'] / 1e3:g} kW per tether",
        fontsize=10,
    )
    twin = axes[0].twinx()
    twin.plot(t, data["altitude"] / 1e3, color="tab:gray", lw=0.8, ls=":")
    twin.set_ylabel("altitude of C [km]", color="tab:gray")
    axes[1].plot(t, data["emf"][:, 0] / 1e3, label="tether 1")
    axes[1].plot(t, data["emf"][:, 1] / 1e3, label="tether 2", ls="--")
    axes[1].set_ylabel("motional EMF [kV]")
    axes[1].legend(loc="lower right", fontsize=8)
    for k in range(2):
        ax = axes[2 + k]
        ax.fill_between(t, data["lo"][:, k], data["hi"][:, k], color="tab:green", alpha=0.3, label="feasible (E2 + E3)")
        ax.plot(t, data["hi_p"][:, k], color="tab:green", lw=0.8, ls="--", label="power limit only (E2)")
        ax.plot(t, data["u"][:, k], color="tab:red", lw=1.0, label="paper law asks")
        ax.set_ylabel(f"I{k + 1} [A]")
        ax.set_ylim(-10.5, 10.5)
        frac = s["paper_law_outside_interval_fraction"][k]
        ax.text(0.99, 0.04, f"outside the interval {100 * frac:.0f} % of the time", transform=ax.transAxes,
                ha="right", fontsize=8)  # fmt: skip
    axes[2].legend(loc="upper right", fontsize=8)
    axes[3].set_xlabel("time [orbits of 7457 s]")
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = _cli.Parser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/results/realistic-orbit.png"), help="the figure (.png)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing figure and its JSON")
    parser.add_argument("--inclination-deg", type=_cli.finite_float, default=30.0)
    parser.add_argument("--pole-phase-deg", type=_cli.finite_float, default=0.0)
    parser.add_argument("--max-power", type=float, default=5000.0, help="W per tether (inf: unlimited)")
    parser.add_argument("--density", type=Path, default=None, help="electron-density CSV (default: the shipped one)")
    args = parser.parse_args(argv)
    _cli.check_output(parser, args.out, args.overwrite, suffix=".png")
    _cli.check_output(parser, args.out.with_suffix(".json"), args.overwrite, flag="--out's JSON")
    if args.density is not None:
        outputs = [("--out", args.out), ("--out's JSON", args.out.with_suffix(".json"))]
        _cli.check_not_inputs(parser, outputs, [("--density", args.density)])
    if not 0.0 <= args.inclination_deg <= 180.0:
        parser.error(f"--inclination-deg must be in [0, 180], got {args.inclination_deg:g}")
    try:
        setup(args.inclination_deg, args.pole_phase_deg, args.max_power, args.density)  # checked before the run
    except OSError as exc:
        parser.error(f"--density {str(args.density)!r}: {exc.strerror or exc}")
    except (ValueError, TypeError) as exc:
        parser.error(str(exc))
    data = run(args.inclination_deg, args.pole_phase_deg, args.max_power, args.density)
    plot(data, args.out)
    args.out.with_suffix(".json").write_text(json.dumps(data["summary"], indent=2) + "\n")
    print(json.dumps(data["summary"], indent=2))
    print(f"wrote {args.out} and {args.out.with_suffix('.json')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
