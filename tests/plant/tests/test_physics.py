"""Tyre, brakes, driver and vehicle against hand computations and physics."""

import math

import pytest

from tests.plant.brakes import BrakeParams, Brakes
from tests.plant.driver import Driver, DriverParams
from tests.plant.road import Road
from tests.plant.runner import Plant, run_lockstep
from tests.plant.scenario import load
from tests.plant.tyre import SURFACES, contact_forces, surface
from tests.plant.car_dynamics import G, Vehicle, VehicleParams

# (slip at peak, peak mu) from the reference sheet's table
SHEET_PEAKS = {"dry_asphalt": (0.17, 1.17), "wet_asphalt": (0.13, 0.80), "dry_concrete": (0.16, 1.09),
               "cobblestone_dry": (0.40, 1.00), "cobblestone_wet": (0.14, 0.38), "snow": (0.06, 0.19)}


@pytest.mark.parametrize("name", sorted(SHEET_PEAKS))
def test_peaks_match_sheet(name):
    s, mu = surface(name).peak()
    assert s == pytest.approx(SHEET_PEAKS[name][0], abs=0.006)
    assert mu == pytest.approx(SHEET_PEAKS[name][1], abs=0.006)


def test_ice_is_flat():
    ice = surface("ice")
    assert ice.mu(0.02) == pytest.approx(0.05 * (1 - math.exp(-6.1278)), rel=1e-9)
    assert ice.peak()[1] == pytest.approx(0.05, abs=1e-6)


def test_scaled_peak_keeps_slip():
    c = surface("dry_asphalt", 0.85)
    s, mu = c.peak()
    assert mu == pytest.approx(0.85, abs=1e-9)
    assert s == pytest.approx(surface("dry_asphalt").peak()[0], abs=1e-9)
    with pytest.raises(ValueError, match="unknown surface"):
        surface("gravel")


def test_straight_braking_force_is_the_curve():
    c = surface("wet_asphalt")
    fx, fy, _, sx = contact_forces(c, 3000.0, 10.0, 0.0, 8.5, 0.3)
    assert sx == pytest.approx(0.15)
    assert fx == pytest.approx(-3000.0 * c.mu(0.15))
    assert fy == 0.0


def test_cornering_stiffness_at_small_slip_angle():
    c1, c2, c3 = SURFACES["dry_asphalt"]
    alpha = 0.002
    _, fy, _, _ = contact_forces(surface("dry_asphalt"), 3000.0, 20.0, 20.0 * math.tan(alpha), 20.0, 0.3)
    assert fy == pytest.approx(-(c1 * c2 - c3) * 3000.0 * math.tan(alpha), rel=0.03)


def test_locked_wheel_force_opposes_sliding():
    c = surface("dry_asphalt")
    vx, vy = 10.0, 5.0
    fx, fy, _, _ = contact_forces(c, 3000.0, vx, vy, 0.0, 0.3)
    assert math.hypot(fx, fy) == pytest.approx(c.mu(1.0) * 3000.0)
    assert fx / fy == pytest.approx(vx / vy)
    assert fx < 0 and fy < 0


def test_longitudinal_stiffness_matches_finite_difference():
    c = surface("snow")
    for wr in (9.9, 9.5, 8.0, 2.0):
        _, _, d, _ = contact_forces(c, 3000.0, 10.0, 0.3, wr, 0.3)
        h = 1e-6
        fp = contact_forces(c, 3000.0, 10.0, 0.3, wr + h, 0.3)[0]
        fm = contact_forces(c, 3000.0, 10.0, 0.3, wr - h, 0.3)[0]
        assert d == pytest.approx((fp - fm) / (2 * h), rel=1e-4, abs=1e-3)


def test_static_and_dynamic_loads():
    p = VehicleParams()
    s = p.static_loads()
    assert s[0] == pytest.approx(1230 * 9.81 * 1.5 / 2.6 / 2)  # 3480 N (tests/BUS-CONTRACT.md)
    assert s[2] == pytest.approx(1230 * 9.81 * 1.1 / 2.6 / 2)  # 2552 N
    v = Vehicle(p, Road("uniform", surface("dry_asphalt")), 10.0)
    v.ax_f, v.ay_f = -8.0, 2.0
    fz = v.normal_loads()
    dlong = 1230 * 8.0 * 0.55 / 2.6 / 2
    dlat_front = 1230 * (1.5 / 2.6) * 2.0 * 0.55 / 1.5
    assert fz[0] == pytest.approx(s[0] + dlong - dlat_front)  # front left: braking gains, left turn loses
    assert fz[1] == pytest.approx(s[1] + dlong + dlat_front)
    assert sum(fz) == pytest.approx(1230 * G)


def test_brake_lag_rate_limits_and_min():
    b = Brakes(BrakeParams(lag_s=0.01, build_rate_bar_s=1e9, dump_rate_bar_s=1e9))
    b.on_command([100.0] * 4)
    for _ in range(10):
        b.step(150.0, 0.001)
        b.since_valid_s = 0.0
    assert b.pressure[0] == pytest.approx(100.0 * (1 - math.exp(-1.0)))  # one time constant
    b = Brakes(BrakeParams())
    b.on_command([200.0, 50.0, 0.0, 100.0])
    p = b.step(100.0, 0.001)
    assert p == pytest.approx([1.0, 1.0, 0.0, 1.0])  # build limited to 1000 bar/s
    assert b.targets(100.0) == [100.0, 50.0, 0.0, 100.0]  # min(command, master cylinder)
    b.pressure = [100.0] * 4
    b.on_command([0.0] * 4)
    assert b.step(100.0, 0.001)[0] == pytest.approx(98.5)  # dump limited to 1500 bar/s


def test_fallback_after_20ms_without_command():
    b = Brakes(BrakeParams())
    b.on_command([10.0] * 4)
    seen = []
    for _ in range(25):
        seen.append(b.targets(150.0)[0])
        b.step(150.0, 0.001)
    assert seen[:21] == [10.0] * 21  # ages 0..20 ms: command still valid
    assert seen[21:] == [150.0] * 4  # older than 20 ms: the driver's pressure
    assert Brakes(BrakeParams()).targets(80.0) == [80.0] * 4  # never commanded: driver


def test_driver_ramp_and_lane_keeper_sign():
    d = Driver(DriverParams(), 16.0)
    assert d.master_cylinder(-0.01) == 0.0
    assert d.master_cylinder(0.1) == pytest.approx(75.0)
    assert d.master_cylinder(0.5) == 150.0
    lk = Driver(DriverParams(steering="lane_keeping"), 16.0)
    for _ in range(200):
        delta = lk.steer(0.5, 0.0, 15.0, 0.0, 0.001)  # car left of the centre line
    assert delta < 0 and lk.sw_deg < 0  # steers right


def test_free_rolling_keeps_speed():
    v = Vehicle(VehicleParams(), Road("uniform", surface("dry_asphalt")), 20.0)
    for k in range(1000):
        v.step([0.0] * 4, 0.0, k * 0.001, 0.001)
    assert v.u == pytest.approx(20.0, abs=1e-9)
    assert v.distance == pytest.approx(20.0, abs=1e-6)
    assert v.omega[0] * 0.31 == pytest.approx(20.0, abs=1e-9)


def _noabs(name, **driver):
    s = load(name)
    for k, val in driver.items():
        setattr(s.driver, k, val)
    return run_lockstep(s, None, daemon=False).metrics


def test_locked_stop_is_sliding_friction_distance():
    # ramp 0: wheels lock at once; deceleration g * mu(1) of wet cobblestone
    m = _noabs("wet_cobblestone", ramp_s=0.0)
    mu_lock = surface("cobblestone_wet").mu(1.0)
    hand = 10.0 ** 2 / (2 * G * mu_lock)
    assert m["stop_distance_m"] == pytest.approx(hand, rel=0.01)
    assert m["lock_time_max_s"] > 1.0
    assert m["max_yaw_deg"] == 0.0 and m["max_lateral_m"] == 0.0  # symmetric car stays straight


def test_locked_on_ice_reaches_the_ideal():
    m = _noabs("ice")  # flat curve: locked friction equals peak friction
    assert m["ratio_to_ideal"] == pytest.approx(1.0, abs=0.01)


def test_split_mu_without_abs_spins():
    m = _noabs("split_mu")
    assert m["max_yaw_deg"] > 90.0  # paper: heading reversed


def test_plant_step_counts_and_preroll():
    p = Plant(load("wet_cobblestone"))
    assert p.t == pytest.approx(-0.1)
    n = 0
    while p.t < 0:
        p.advance()
        n += 1
    assert n == 100
    assert p.veh.distance == pytest.approx(1.0, abs=1e-9)  # 0.1 s at 10 m/s, no braking
