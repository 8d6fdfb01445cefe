"""The UN R13-H Annex 6 method of tests/matrix/r13h.py on the plant alone (no absd)."""

import pytest

from tests.matrix import r13h
from tests.plant.runner import COLUMNS
from tests.plant.tyre import surface
from tests.plant.car_catalogue import DATA_SHEETS


def _rows(speeds, dt=0.1):
    iu, it = COLUMNS.index("u"), COLUMNS.index("t")
    out = []
    for k, v in enumerate(speeds):
        r = [0.0] * len(COLUMNS)
        r[iu], r[it] = v, k * dt
        out.append(r)
    return out


def test_time_between_interpolates_the_crossings():
    rows = _rows([12.0, 11.0, 10.0, 9.0, 8.0, 7.0, 6.0, 5.0])  # 1 m/s per 0.1 s
    assert r13h.time_between(rows, list(COLUMNS), 40 / 3.6, 20 / 3.6) == pytest.approx((40 - 20) / 3.6 * 0.1)
    assert r13h.time_between(rows, list(COLUMNS), 50 / 3.6, 20 / 3.6) is None  # never at 50 km/h


def test_k_m_of_equal_axles_is_that_k():
    assert r13h.k_m("suv", 0.7, 0.7, 0.6) == pytest.approx(0.7)


@pytest.mark.parametrize("axle", ["front", "rear"])
def test_k_is_the_axles_friction_just_below_the_peak(axle):
    c = surface("dry_asphalt", 0.8)
    k = r13h.measure_k("hatchback", c, axle)
    # a constant pressure cannot hold a wheel past the peak (it locks), so k sits just below it
    assert 0.95 * 0.8 <= k.k <= 0.8
    # the locking pressure agrees with the data sheet's hand estimate at that deceleration
    sheet = DATA_SHEETS["hatchback"].vehicle
    m = sheet.mass_kg
    z = k.z_m
    dl = m * 9.81 * z * sheet.cg_height_m / sheet.wheelbase_m / 2.0
    fz = sheet.static_loads()[0] + dl if axle == "front" else sheet.static_loads()[2] - dl
    gain = sheet.brake_gain_front_nm_per_bar if axle == "front" else sheet.brake_gain_rear_nm_per_bar
    assert k.p_lock_bar == pytest.approx(0.8 * fz * sheet.wheel_radius_m / gain, rel=0.05)
    # every run that counts is slower than the best one, and locked runs do not count
    assert all(t is None for _, t, lk in k.runs if lk)


def test_jump_distance_puts_the_passage_at_the_speed_asked_for():
    # at a constant 0.5 g after a 0.2 s ramp (half of it at no deceleration)
    d = r13h.jump_distance(60.0, 50.0, 0.5, 0.2)
    v0 = 60 / 3.6
    assert d == pytest.approx(v0 * 0.1 + (v0 ** 2 - (50 / 3.6) ** 2) / (2 * 0.5 * 9.81))
