"""Hydraulics (dead time, per-axle figures, presets) and the vehicles' data sheets."""

import math

import pytest

from tests.plant.brakes import HYDRAULICS, BrakeParams, Brakes
from tests.plant.scenario import ScenarioError, parse
from tests.plant.car_dynamics import G
from tests.plant.car_catalogue import DATA_SHEETS


def _step_response(p: BrakeParams, n: int, cmd=100.0):
    b = Brakes(p)
    out = []
    for _ in range(n):
        b.on_command([cmd] * 4)
        out.append(list(b.step(150.0, 0.001)))
    return out


def _command_step(dead_time_s: float) -> list[float]:
    """Front-left pressure over 5 steps after the command jumps from 0 to 100 bar (no lag)."""
    b = Brakes(BrakeParams(lag_s=0.0, dead_time_s=dead_time_s, build_rate_bar_s=1e9, dump_rate_bar_s=1e9))
    b.on_command([0.0] * 4)
    b.step(150.0, 0.001)  # history: 0 bar
    r = []
    for _ in range(5):
        b.on_command([100.0] * 4)
        r.append(b.step(150.0, 0.001)[0])
    return r


def test_dead_time_delays_the_response_by_whole_and_fractional_steps():
    assert _command_step(0.0) == [100.0] * 5  # no dead time, no lag: immediate
    assert _command_step(0.003) == [0.0, 0.0, 0.0, 100.0, 100.0]  # 3 ms later
    assert _command_step(0.0025) == pytest.approx([0.0, 0.0, 50.0, 100.0, 100.0])  # 2.5 ms: interpolated


def test_per_axle_figures_and_rate_limits_in_bar_per_s():
    p = BrakeParams(lag_s=[0.0, 0.0], build_rate_bar_s=[1500.0, 500.0], dump_rate_bar_s=2500.0)
    r = _step_response(p, 1)[0]
    assert r == pytest.approx([1.5, 1.5, 0.5, 0.5])  # bar per 1 ms step, whatever the gain
    b = Brakes(p)
    b.pressure = [100.0] * 4
    b.on_command([0.0] * 4)
    assert b.step(150.0, 0.001) == pytest.approx([97.5] * 4)
    p = BrakeParams(lag_s=[0.010, 0.020], build_rate_bar_s=1e9, dump_rate_bar_s=1e9)
    r = _step_response(p, 20)
    assert r[9][0] == pytest.approx(100 * (1 - math.exp(-1.0)))  # front: one time constant
    assert r[19][2] == pytest.approx(100 * (1 - math.exp(-1.0)))  # rear: one time constant
    with pytest.raises(ValueError, match="front, rear"):
        BrakeParams(lag_s=[0.01, 0.01, 0.01])
    with pytest.raises(ValueError, match="dead_time_s"):
        BrakeParams(dead_time_s=-0.001)


def test_hydraulics_presets_are_the_issue_figures():
    assert HYDRAULICS["10ms"].lag_s == (0.010, 0.010) and HYDRAULICS["10ms"].dead_time_s == (0.0, 0.0)
    h = HYDRAULICS["15+3ms"]
    assert (h.lag_s[0], h.dead_time_s[0], h.build_rate_bar_s[0], h.dump_rate_bar_s[0]) == (0.015, 0.003, 1500.0, 2500.0)
    h = HYDRAULICS["25+5ms"]
    assert (h.lag_s[1], h.dead_time_s[1]) == (0.025, 0.005)
    s = parse('v0_kmh = 50\n[road]\nsurface = "snow"\n[brakes]\npreset = "25+5ms"\nlag_s = [0.02, 0.03]\n', "x.toml")
    assert s.brakes.lag_s == (0.02, 0.03) and s.brakes.dead_time_s == (0.005, 0.005)
    with pytest.raises(ScenarioError, match="unknown hydraulics"):
        parse('v0_kmh = 50\n[road]\nsurface = "snow"\n[brakes]\npreset = "9ms"\n', "x.toml")


def test_vehicle_presets_from_a_scenario():
    s = parse('v0_kmh = 50\n[road]\nsurface = "snow"\n[vehicle]\npreset = "suv"\nmass_kg = 1900\n', "x.toml")
    assert s.vehicle.wheel_radius_m == 0.35 and s.vehicle.mass_kg == 1900.0
    with pytest.raises(ScenarioError, match="unknown vehicle"):
        parse('v0_kmh = 50\n[road]\nsurface = "snow"\n[vehicle]\npreset = "truck"\n', "x.toml")


def test_suv_is_the_issues_car_and_every_sheet_can_lock_its_wheels():
    v = DATA_SHEETS["suv"].vehicle
    assert (v.mass_kg, v.wheel_radius_m, v.cg_height_m, v.wheelbase_m) == (1850.0, 0.35, 0.65, 2.85)
    assert DATA_SHEETS["suv"].ramp_s == 0.15  # 150 bar in 0.15 s
    for d in DATA_SHEETS.values():
        loads = d.static_loads()
        assert sum(loads) == pytest.approx(d.vehicle.mass_kg * G)
        # on the highest-friction surface the driver's 150 bar locks both axles (an ABS has
        # something to do), with the front locking at a pressure the driver reaches
        f, r = d.lock_pressures(1.17)
        assert f < 0.8 * d.mc_max_bar and r < 0.8 * d.mc_max_bar
    van = DATA_SHEETS["van"].static_loads()
    assert van[2] > van[0]  # the loaded van is rear-heavy, unlike both cars
