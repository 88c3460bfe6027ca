"""The shipped electron-density profile (extension E3, docs/model.md): it parses, is physically shaped, and
carries its provenance (edt_gym/physics/data/README.md)."""

import csv
import math
from importlib import resources

import numpy as np
import pytest

DATA = resources.files("edt_gym.physics") / "data"


@pytest.fixture(scope="module")
def profile() -> tuple[np.ndarray, np.ndarray]:
    """(altitude [km], electron density [m^-3]), each of shape (rows,)."""
    with (DATA / "electron_density.csv").open(newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["altitude_km", "electron_density_m3"]
    assert all(len(row) == 2 for row in rows[1:])
    values = np.array([[float(a), float(n)] for a, n in rows[1:]])
    return values[:, 0], values[:, 1]


def test_altitudes_strictly_increasing_and_cover_the_orbits(profile):
    altitude, _ = profile
    assert np.all(np.isfinite(altitude))
    assert np.all(np.diff(altitude) > 0)
    # perigee 222 km with tether 2's midpoint ~75 km lower; apogee of the e = 0.25 random starts ~4620 km
    assert altitude[0] <= 150.0
    assert altitude[-1] >= 4700.0


def test_density_positive_finite_with_f2_peak(profile):
    altitude, density = profile
    assert np.all(np.isfinite(density))
    assert np.all(density > 0)
    peak = int(np.argmax(density))
    assert 200.0 <= altitude[peak] <= 500.0
    # a plausible F2 peak (1e11..1e13 m^-3) and a topside that only falls above it
    assert 1e11 < density[peak] < 1e13
    assert np.all(np.diff(density[peak:]) < 0)
    # orders of magnitude between the perigee region and the apogee region
    ratio = np.interp(3500.0, altitude, np.log(density)) - np.interp(400.0, altitude, np.log(density))
    assert ratio < math.log(1e-2)


def test_provenance_is_documented():
    text = (DATA / "README.md").read_text(encoding="utf-8")
    for needle in ("PyIRI 0.1.7", "F10.7 = 120 sfu", "11° N, 0° E", "20 March 2020", "12:00 local time", "doi:"):
        assert needle in text, needle
