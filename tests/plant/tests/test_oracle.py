"""The oracle: every wheel at its surface's peak slip, actuator bypassed (issue 8, item 1)."""

import dataclasses

import pytest

from tests.plant import runner
from tests.plant.road import Road
from tests.plant.scenario import Scenario
from tests.plant.tyre import surface
from tests.plant.car_dynamics import G
from tests.plant.car_catalogue import DATA_SHEETS

SUBSTEP = 0.0005  # 1 ms plant step, 2 substeps


def _scn(sheet: str, surf: str, v0_kmh: float, ramp_s: float, road: Road | None = None) -> Scenario:
    d = DATA_SHEETS[sheet]
    s = Scenario(name=f"{sheet}-{surf}", road=road or Road("uniform", surface(surf)), v0_mps=v0_kmh / 3.6,
                 vehicle=dataclasses.replace(d.vehicle), t_max_s=40.0)
    s.driver.ramp_s = ramp_s
    s.driver.mc_max_bar = d.mc_max_bar
    return s


def oracle_bound(s: Scenario) -> float:
    """Upper bound of (oracle distance - v0^2/(2 g mu*)) / ideal with an instant pedal.

    Once every wheel holds the peak slip the tyre forces add up to mu* sum(Fz) = mu* m g (load
    transfer moves load between wheels but not its sum), so the car decelerates at exactly
    mu* g; what remains is (1) the spin-down: with the driver's torque Tmax the wheel reaches
    the peak slip lam* within t_spin <= J lam* v0/R / (Tmax - R mu* Fz_max) (net torque is
    smallest at the peak force, Fz_max: the largest load the wheel can carry at mu* g), during
    which the tyre gives mu(lam)/mu* of the peak with lam rising at least linearly, costing at
    most v0 t_spin (1 - mean of mu(x lam*)/mu* over x in [0, 1]) of distance; (2) the body's
    explicit Euler step, which sums the speed at the start of each substep: at most v0 h / 2;
    (3) below v_eps the slip denominator is floored, the last v_eps lam* of speed is not held
    at the peak: at most (v_eps)^2 / (2 g mu*) of distance.
    """
    v = s.vehicle
    c = s.road.base
    lam, mu = c.peak()
    v0 = s.v0_mps
    dl = v.mass_kg * mu * G * v.cg_height_m / v.wheelbase_m / 2.0
    f, _, r, _ = v.static_loads()
    spin = 0.0
    for fz, gain in ((f + dl, v.brake_gain_front_nm_per_bar), (r, v.brake_gain_rear_nm_per_bar)):
        net = gain * s.driver.mc_max_bar - v.wheel_radius_m * mu * fz
        assert net > 0, "the driver cannot reach the peak: the bound does not apply"
        spin = max(spin, v.wheel_inertia_kgm2 * lam * v0 / v.wheel_radius_m / net)
    n = 200
    mean = sum(c.mu((i + 0.5) / n * lam) for i in range(n)) / n / mu
    extra = v0 * spin * (1.0 - mean) + v0 * SUBSTEP / 2 + v.v_eps_mps ** 2 / (2 * G * mu)
    return extra / (v0 * v0 / (2 * G * mu))


CASES = [("hatchback", "dry_asphalt", 100), ("hatchback", "snow", 50), ("suv", "mf_dry", 90),
         ("suv", "mf_wet", 70), ("van", "mf_gravel", 60), ("van", "cobblestone_wet", 60)]


@pytest.mark.parametrize("sheet,surf,v0", CASES)
def test_oracle_with_instant_pedal_reaches_the_physical_limit(sheet, surf, v0):
    s = _scn(sheet, surf, v0, 0.0)
    m = runner.run_oracle(s).metrics
    bound = oracle_bound(s)
    assert bound < 0.01  # the derivation leaves a tolerance below 1 %
    assert 1.0 <= m["ratio_to_ideal"] <= 1.0 + bound, (m["ratio_to_ideal"], bound)
    assert m["lock_time_max_s"] == 0.0


@pytest.mark.parametrize("sheet,surf,v0", CASES[:4])
def test_oracle_beats_no_abs_and_every_fixed_slip(sheet, surf, v0):
    ramp = DATA_SHEETS[sheet].ramp_s
    oracle = runner.run_oracle(_scn(sheet, surf, v0, ramp)).metrics["stop_distance_m"]
    noabs = runner.run_lockstep(_scn(sheet, surf, v0, ramp), None, daemon=False).metrics["stop_distance_m"]
    assert oracle < noabs
    lam = surface(surf).peak()[0]
    for slip in (0.5 * lam, 0.8 * lam, 0.95 * lam, 1.05 * lam, 1.25 * lam, 0.15, 0.3):
        fixed = runner.run_oracle(_scn(sheet, surf, v0, ramp), slip).metrics["stop_distance_m"]
        assert oracle <= fixed + 1e-9, (slip, oracle, fixed)


def test_oracle_holds_the_peak_slip_of_the_surface_under_each_wheel():
    road = Road("split", surface("mf_dry"), surface("mf_gravel"))
    res = runner.run_oracle(_scn("suv", "split", 60, 0.15, road))
    rows = [r for r in res.rows if 0.3 < r[res.columns.index("t")] < 1.0]  # before the car yaws across the line
    for w, want in (("FL", surface("mf_dry").peak()[0]), ("FR", surface("mf_gravel").peak()[0])):
        i = res.columns.index(f"slip_{w}")
        mean = sum(r[i] for r in rows) / len(rows)
        assert mean == pytest.approx(want, abs=0.001), w


def test_a_wheel_the_driver_cannot_bring_to_the_peak_gets_the_driver_torque():
    s = _scn("hatchback", "dry_asphalt", 80, 0.2)
    s.driver.mc_max_bar = 30.0  # the front needs ~90 bar for the peak, the rear ~32
    res = runner.run_oracle(s)
    c = res.columns
    row = [r for r in res.rows if r[c.index("t")] > 0.5][0]
    assert row[c.index("p_FL")] == pytest.approx(30.0)  # equivalent pressure = driver's
    assert row[c.index("slip_FL")] < 0.1
    with pytest.raises(ValueError, match="daemon=False"):
        runner.run_lockstep(s, None, daemon=True, hold="oracle")


def test_cli_runs_the_oracle_and_rejects_a_bad_slip(capsys):
    from tests.plant import cli

    assert cli.main(["run", "wet_cobblestone", "--oracle"]) == 0
    assert '"ratio_to_ideal": 1.01' in capsys.readouterr().out  # the 0.2 s pedal ramp: ~1.5 %
    assert cli.main(["run", "wet_cobblestone", "--hold-slip", "1.5"]) == 64
