"""Physical parameters of the double-pendulum electrodynamic tether (SI units).

Defaults are the paper's (Engineering Note, "Nonlinear Control of a Double
Pendulum Electrodynamic Tether System"; ``../shared/MODEL.md``, table
"System and parameters").  Everything in code is SI: kg, m, s, A, T.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

__all__ = ["PAPER_PARAMS", "EDTParams"]


@dataclass(frozen=True)
class EDTParams:
    """Physical parameters (frozen; SI units).

    Attributes:
        m0: mother-satellite mass, kg (paper: 100 000 kg).
        m1: subsatellite-1 mass, kg (paper: 50 kg).
        m2: subsatellite-2 mass, kg (paper: 50 kg).
        l1: tether-1 length (satellite 0 to 1), m (paper: 50 km).
        l2: tether-2 length (satellite 1 to 2), m (paper: 50 km).
        mu: Earth's gravitational parameter, m^3/s^2.
        mu_m: Earth's magnetic dipole moment, T m^3 (paper: 8.1e6 T km^3).
        earth_radius: Earth's radius, m (only for crash detection).

    Raises:
        ValueError: a field that is not a finite positive number, naming it.
    """

    m0: float = 100_000.0  # kg
    m1: float = 50.0  # kg
    m2: float = 50.0  # kg
    l1: float = 50_000.0  # m
    l2: float = 50_000.0  # m
    mu: float = 3.986004418e14  # m^3 / s^2
    mu_m: float = 8.1e15  # T m^3
    earth_radius: float = 6_378_137.0  # m

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise TypeError(f"EDTParams.{f.name} must be a real number, got {type(value).__name__}")
            if not math.isfinite(float(value)) or float(value) <= 0.0:
                raise ValueError(f"EDTParams.{f.name} must be finite and positive, got {value!r}")
            object.__setattr__(self, f.name, float(value))

    @property
    def total_mass(self) -> float:
        """M = m0 + m1 + m2, kg."""
        return self.m0 + self.m1 + self.m2

    def as_array(self) -> np.ndarray:
        """Packed float64 vector (m0, m1, m2, l1, l2, mu, mu_m, earth_radius) for the kernel."""
        return np.array(
            [self.m0, self.m1, self.m2, self.l1, self.l2, self.mu, self.mu_m, self.earth_radius],
            dtype=np.float64,
        )

    def to_dict(self) -> dict[str, float]:
        """Plain dict of the fields (for configs and JSON)."""
        return asdict(self)

    def replace(self, **changes: float) -> EDTParams:
        """A copy with some fields changed (unknown names raise ``TypeError``)."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise TypeError(f"EDTParams has no field(s) {sorted(unknown)}")
        return EDTParams(**{**asdict(self), **changes})


PAPER_PARAMS = EDTParams()
