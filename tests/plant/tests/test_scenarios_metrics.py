"""Scenario files load strictly; metrics against hand-built traces."""

import math

import pytest

from tests.plant import metrics
from tests.plant.runner import COLUMNS, RunResult
from tests.plant.scenario import ScenarioError, all_scenarios, parse
from tests.plant.car_dynamics import G

MIN = 'v0_mps = 10.0\n[road]\nsurface = "snow"\n'


def test_all_scenarios_load():
    names = {s.name for s in all_scenarios()}
    assert {"wet_cobblestone", "opposite_mu", "high_mu", "split_mu", "wet_asphalt", "snow", "ice",
            "low_to_high", "high_to_low", "checkerboard"} <= names
    assert {s.name for s in all_scenarios(paper_only=True)} == {"wet_cobblestone", "opposite_mu", "high_mu", "split_mu"}


@pytest.mark.parametrize("text, match", [
    (MIN + "surfce = 1\n", r"x.toml: \[road\]: unknown key 'surfce'"),
    ('v0_mps = 10.0\n[road]\nsurface = "gravel"\n', "unknown surface 'gravel'"),
    ('[road]\nsurface = "snow"\n', "exactly one of 'v0_mps' or 'v0_kmh'"),
    (MIN + "[driver]\nsteering = \"wild\"\n", r"\[driver\]: steering must be"),
    (MIN + "[vehicle]\nmass = 3\n", r"\[vehicle\]: unknown key 'mass'"),
    ('v0_mps = "fast"\n[road]\nsurface = "snow"\n', "v0_mps: expected a number"),
    ('v0_mps = 10.0\n[road]\nkind = "time_jumps"\nsurface = "snow"\n', "needs \\[\\[road.jumps\\]\\]"),
    ("v0_mps = = 1\n", r"x.toml: .*line 1"),
])
def test_bad_scenarios_name_file_and_key(text, match):
    with pytest.raises(ScenarioError, match=match):
        parse(text, "x.toml")


def _synthetic(decel=5.0, v0=20.0):
    """A constant-deceleration straight stop with FL locked (slip 1) above 10 m/s."""
    scn = parse(f'v0_mps = {v0}\n[road]\nsurface = "wet_asphalt"\n', "syn.toml")
    scn.driver.ramp_s = 0.0
    ci = {c: i for i, c in enumerate(COLUMNS)}
    rows = []
    dt = 0.001
    t, u, d = -0.1, v0, 0.0
    while True:
        row = [0.0] * len(COLUMNS)
        row[ci["t"]], row[ci["u"]], row[ci["distance"]] = t, u, d
        row[ci["slip_FL"]] = 1.0 if u > 10.0 else 0.1
        row[ci["slip_FR"]] = row[ci["slip_RL"]] = row[ci["slip_RR"]] = 0.15
        for w in ("FL", "FR", "RL", "RR"):
            row[ci[f"mu_est_{w}"]] = math.nan
        row[ci["cnt_rx_rejected"]] = math.nan
        rows.append(tuple(row))
        if u <= 0.0:
            break
        a = decel if t >= 0 else 0.0
        d += u * dt - 0.5 * a * dt * dt if u > a * dt else u * u / (2 * a)
        u = max(0.0, u - a * dt)
        t += dt
    return RunResult(scn, "lockstep", False, rows)


def test_metrics_of_a_constant_deceleration_stop():
    res = _synthetic()
    m = metrics.compute(res)
    assert m["stop_distance_m"] == pytest.approx(20.0 ** 2 / 10.0, abs=0.03)
    assert m["stop_time_s"] == pytest.approx(4.0, abs=0.002)
    assert m["mfdd_mps2"] == pytest.approx(5.0, rel=1e-3)
    assert m["ideal_distance_m"] == pytest.approx(400 / (2 * G * 0.8007), rel=1e-3)
    assert m["lock_time_s"]["FL"] == pytest.approx((20.0 - 10.0) / 5.0, abs=0.002)
    assert m["lock_time_s"]["FR"] == 0.0
    # slip error: FR/RL/RR at 0.15 -> 0; FL 0.85 while locked, 0.05 below 10 m/s (above 15 km/h)
    n_lock = 2.0 / 0.001
    n_all = (20.0 - 15 / 3.6) / 5.0 / 0.001
    assert m["mean_slip_error"] == pytest.approx((0.85 * n_lock + 0.05 * (n_all - n_lock)) / (4 * n_all), rel=0.01)
