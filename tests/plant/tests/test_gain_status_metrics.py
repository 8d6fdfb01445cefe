"""Brake-gain error, status page 3 in the trace, and issue 17's metrics on hand-built traces."""

import math

import pytest

from tests.plant import codec as cc
from tests.plant import metrics
from tests.plant.runner import COLUMNS, Plant, RunResult
from tests.plant.scenario import ScenarioError, load, parse
from tests.plant.tests.test_crc_codec import dbc_with_page3
from tests.plant.car_dynamics import WHEELS

FACTORS = (1.0, 0.75, 1.25, 0.8)


def test_the_brakes_have_the_actual_gain_the_data_sheet_stays_what_absd_is_told():
    scn = load("high_mu")
    sheet = scn.vehicle.brake_gains()
    scn.vehicle.brake_gain_factor = FACTORS
    p = Plant(scn)
    while p.t < 0.3:
        p.advance()
    assert scn.vehicle.brake_gains() == sheet  # what tests/matrix/config.py writes for absd
    for i in range(4):
        assert p.brakes.pressure[i] > 10.0
        assert p.veh.tb[i] == pytest.approx(sheet[i] * FACTORS[i] * p.brakes.pressure[i], rel=1e-12)


def test_the_oracle_is_capped_at_the_drivers_torque_with_the_true_gain():
    scn = load("high_mu")
    scn.vehicle.brake_gain_factor = 0.1
    p = Plant(scn, hold="oracle")
    while p.t < 0.5:
        p.advance()
    R, fz = scn.vehicle.wheel_radius_m, p.veh.fz
    mu = scn.road.base.peak()[1]
    for i, g in enumerate(scn.vehicle.brake_gains()):
        cap = p.driver.master_cylinder(p.t) * g * 0.1
        assert mu * fz[i] * R > 1.5 * cap  # the peak needs more than the weak brake gives
        assert p.veh.tb[i] == pytest.approx(cap, rel=1e-12)


def test_gain_factor_in_a_scenario():
    base = 'v0_mps = 10.0\n[road]\nsurface = "snow"\n[vehicle]\n'
    assert parse(base + "brake_gain_factor = [1.0, 1.0, 0.8, 0.8]\n", "x.toml").vehicle.gain_factors() == [1.0, 1.0, 0.8, 0.8]
    assert parse(base + "brake_gain_factor = 1.25\n", "x.toml").vehicle.actual_brake_gains() == [25.0, 25.0, 15.0, 15.0]
    for bad in ("[1.0, 2.0]", "0.0", '"high"'):
        with pytest.raises(ScenarioError, match=r"\[vehicle\].brake_gain_factor"):
            parse(base + f"brake_gain_factor = {bad}\n", "x.toml")


def test_status_page3_reaches_the_trace(tmp_path):
    dbc = dbc_with_page3(tmp_path, True)
    p = Plant(load("high_mu"), codec=cc.Codec(dbc))
    p.advance()
    assert all(math.isnan(x) for x in (p.rows[-1][COLUMNS.index(f"gain_est_{w}")] for w in WHEELS))
    sent = dict(zip((f"GAIN_EST_{w}" for w in WHEELS), (0.75, 0.8, 1.25, 1.0)))
    p.on_frame(cc.ID_ABS_STATUS, cc.Codec(dbc).encode(cc.ID_ABS_STATUS, {"STATUS_PAGE": 3, **sent}))
    p.advance()
    assert [p.rows[-1][COLUMNS.index(f"gain_est_{w}")] for w in WHEELS] == pytest.approx([0.75, 0.8, 1.25, 1.0])


# ---- metrics on hand-built traces -----------------------------------------------------------

def trace(n, t0=0.0, **cols):
    """n rows 1 ms apart from t = t0 + 0.001; cols: column -> value or list of n values; status
    columns NaN unless given."""
    ci = {c: i for i, c in enumerate(COLUMNS)}
    rows = []
    for k in range(n):
        r = [0.0] * len(COLUMNS)
        for w in WHEELS:
            for q in ("mu_est", "state", "flt_wss", "gain_est"):
                r[ci[f"{q}_{w}"]] = math.nan
        r[ci["t"]] = t0 + (k + 1) * 0.001
        for c, v in cols.items():
            r[ci[c]] = v[k] if isinstance(v, list) else v
        rows.append(tuple(r))
    return rows


def test_false_wheel_sensor_faults_count_only_healthy_sensors():
    n = 20
    rows = trace(n, flt_wss_FL=[1.0 if 3 <= k < 8 else 0.0 for k in range(n)],  # 5 false
                 flt_wss_FR=1.0, wss_fault_FR=[1 if k >= 17 else 0 for k in range(n)],  # 17 false
                 state_RL=[2.0 if k >= 16 else 1.0 for k in range(n)],  # 4 false (DEGRADED)
                 state_RR=2.0, wss_fault_RR=1)  # injected throughout: none
    m = metrics.false_wss(COLUMNS, rows)
    assert m["false_wss_faults"] == {"FL": 5, "FR": 17, "RL": 4, "RR": 0}
    assert m["false_wss_total"] == 26
    assert m["first_false_wss_t_s"] == pytest.approx(0.001)  # FR from the first row


def test_false_faults_are_judged_from_brake_onset_not_during_absds_start_up():
    scn = parse('v0_mps = 10.0\n[road]\nsurface = "snow"\n', "x.toml")
    rows = trace(30, t0=-0.0105, u=10.0, flt_wss_RR=1.0)  # 10 preroll rows, 20 after onset
    m = metrics.compute(RunResult(scn, "lockstep", True, rows))
    assert m["false_wss_faults"] == {"FL": 0, "FR": 0, "RL": 0, "RR": 20}
    assert m["first_false_wss_t_s"] == pytest.approx(0.0005)


def test_settled_mu_error_is_the_last_half_of_the_controlled_steps():
    n = 100
    est = [0.5 + 0.005 * k for k in range(n)]  # converging from below to 0.995
    rows = trace(n, state_FL=1.0, mu_est_FL=est, mu_peak_FL=1.0)
    m = metrics.mu_settled(COLUMNS, rows)
    want = sum(est[50:]) / 50
    assert set(m) == {"FL"}
    assert m["FL"]["mu_est"] == pytest.approx(want) and m["FL"]["from_t_s"] == pytest.approx(0.051)
    assert m["FL"]["rel_err"] == pytest.approx(want - 1.0)


def test_gain_calibration_time_is_when_the_estimate_stays_within_5_percent():
    vals = [1.0, 0.9, 0.78, 0.76, 0.8, 0.74, 0.76, 0.75]  # true 0.75: 0.8 is the last one out
    t = [0.1 * k for k in range(len(vals))]
    assert metrics.calibrated_at(t, vals, 0.75) == pytest.approx(0.5)
    assert metrics.calibrated_at(t, vals[:5], 0.75) is None
    n = 200
    g = [1.0 if k < 60 else 0.76 for k in range(n)]
    rows = trace(n, gain_est_FL=g, state_FL=1.0, mu_est_FL=[1.3 if k < 60 else 1.01 for k in range(n)],
                 mu_peak_FL=1.0)
    chk = metrics.gain_check(COLUMNS, rows, rows, [0.75, 1.0, 1.0, 1.0])
    assert set(chk) == {"FL"}  # the other wheels' page 3 never came
    fl = chk["FL"]
    assert (fl["true"], fl["final"]) == (0.75, 0.76)
    assert fl["calibrated_at_s"] == pytest.approx(0.061)
    assert fl["mu_calibrated"]["samples"] == n - 60
    assert fl["mu_calibrated"]["rel_err"] == pytest.approx(0.01)
