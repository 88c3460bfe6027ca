import math

import numpy as np
import pytest

from edt_gym.params import EDTParams


def test_paper_defaults():
    p = EDTParams()
    assert (p.m0, p.m1, p.m2) == (100_000.0, 50.0, 50.0)
    assert (p.l1, p.l2) == (50_000.0, 50_000.0)
    assert p.mu == 3.986004418e14
    assert p.mu_m == pytest.approx(8.1e6 * 1e9)  # 8.1e6 T km^3 in T m^3
    assert p.total_mass == 100_100.0
    np.testing.assert_array_equal(p.as_array()[:5], [100_000.0, 50.0, 50.0, 50_000.0, 50_000.0])


@pytest.mark.parametrize("field", ["m0", "m1", "m2", "l1", "l2", "mu", "mu_m", "earth_radius"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf])
def test_invalid_values_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        EDTParams(**{field: value})


def test_wrong_type_and_unknown_field():
    with pytest.raises(TypeError, match="m1"):
        EDTParams(m1="50")
    with pytest.raises(TypeError):
        EDTParams(m3=1.0)
    with pytest.raises(TypeError, match="m3"):
        EDTParams().replace(m3=1.0)


def test_frozen_and_replace():
    p = EDTParams()
    with pytest.raises(AttributeError):
        p.m1 = 1.0  # type: ignore[misc]
    q = p.replace(m1=65.0)
    assert q.m1 == 65.0 and p.m1 == 50.0 and q.m2 == p.m2
