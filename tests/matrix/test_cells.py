"""Issue 17's sweeps (tests/matrix/cells.py) and their targets (tests/matrix/judge.py), no absd."""

import math

import pytest

from tests.matrix import cells, judge
from tests.matrix.cells import BASE, Cell, Variant
from tests.plant import runner


def test_each_sweep_is_the_base_cars_over_its_roads_times_its_variants():
    for name, sw in cells.SWEEPS.items():
        got = sw.cells()
        roads = cells.SWEEP_ROADS if sw.sweep_roads else cells.ROADS
        n_roads = sum(1 for f in cells.FAMILIES for r in roads[f] if r.kind in sw.kinds)
        assert len(got) == len(cells.DATA_SHEETS) * len(cells.HYDRAULICS) * n_roads * len(sw.variants), name
        assert len({c.id for c in got}) == len(got)  # every cell has its own id
        assert {c.kind for c in got} == set(sw.kinds)
    assert {c.variant for c in cells.SWEEPS["rate"].cells()} == {
        Variant(1000, "timer"), Variant(100, "timer"), Variant(50, "timer"), Variant(100, "frame"), Variant(50, "frame")}


def test_a_variant_reaches_the_plant_and_the_id():
    c = Cell("suv", "mf", "15+3ms", "mf_wet", Variant(100, "timer", "tone_ring", 0.75))
    scn = c.scenario()
    assert c.id == "suv/mf/15+3ms/mf_wet@timer-100Hz+tone_ring+gain0.75"
    assert (scn.sensor.rate_hz, scn.sensor.model) == (100, "tone_ring")
    assert scn.vehicle.gain_factors() == [0.75] * 4
    assert scn.vehicle.brake_gains() == [28.0, 28.0, 12.0, 12.0]  # the data sheet, for absd
    assert Cell("suv", "mf", "15+3ms", "mf_wet").scenario().sensor == type(scn.sensor)()
    assert c.variant.reference == Variant(100, "timer", "tone_ring", 1.0)
    n = Cell("suv", "mf", "15+3ms", "mf_wet", Variant(noise_radps=0.05))
    assert (n.id, n.scenario().noise_radps, n.scenario().sensor.model) == (
        "suv/mf/15+3ms/mf_wet@noise0.05", 0.05, "ideal")
    assert Cell("suv", "mf", "15+3ms", "mf_wet").scenario().noise_radps == 0.0


def test_select_adds_the_reference_of_every_gain_cell_once():
    sel = cells.select("ci", sweeps=("gain", "base"))
    ids = [c.id for c in sel]
    assert len(ids) == len(set(ids))
    for c in sel:
        if c.variant.gain != 1.0:
            assert c.with_variant(c.variant.reference) in sel
    with pytest.raises(ValueError, match="unknown sweep 'speed'|unknown sweep speed"):
        cells.select(sweeps=("speed",))
    assert cells.select("ci", roads=["checker dry/snow 5m"], sweeps=("checkerboard",)) == cells.SWEEP_CI["checkerboard"]


def test_checkerboard_patches_alternate_along_and_across_the_lane():
    c = cells.SWEEP_CI["checkerboard"][0]
    a, b, length, width = c.spec.surfaces
    road = c.spec.build()
    pk = {road.curve_at(1.0, 0.5, 0.0).peak()[1], road.curve_at(1.0, -0.5, 0.0).peak()[1]}
    assert len(pk) == 2  # left and right of the lane centre differ
    for x in (0.5, length + 0.5, 2 * length + 0.5):
        for y in (0.75, -0.75, width + 0.75):
            parity = (math.floor(x / length) + math.floor(y / width)) % 2
            assert road.curve_at(x, y, 0.0).name == (a if parity == 0 else b), (x, y)
    # in a stop, each front wheel changes surface at every patch boundary its contact crosses
    res = runner.run_oracle(c.scenario())
    col = {n: res.column(n) for n in ("X", "Y", "psi_deg", "mu_peak_FL", "mu_peak_FR")}
    fx = c.scenario().vehicle.cg_to_front_m
    checked = 0
    for X, Y, psi, fl, fr in zip(*col.values()):
        xc = X + fx  # the front contact patches, the car nearly straight in the lane
        if abs(Y) < 0.3 and abs(psi) < 2.0 and abs(xc / length - round(xc / length)) * length > 0.1:
            want_a = math.floor(xc / length) % 2 == 0
            assert (fl == road.base.peak()[1]) == want_a and fl != fr
            checked += 1
    assert checked > 1000


def test_distance_limits_relax_with_the_variant_never_tighten():
    u10, u25 = Cell("hatchback", "burckhardt", "10ms", "dry_asphalt"), Cell("van", "burckhardt", "25+5ms", "snow")
    jump = Cell("hatchback", "burckhardt", "10ms", "dry>cobble_wet")
    assert judge.distance_limit(u10) == judge.DIST_LIMIT["10ms"]
    assert judge.distance_limit(u10.with_variant(Variant(100, "timer"))) == judge.RATE_DIST_LIMIT[100]
    assert judge.distance_limit(u10.with_variant(Variant(50, "frame"))) == judge.RATE_DIST_LIMIT[50]
    assert judge.distance_limit(u10.with_variant(Variant(sensor="tone_ring"))) == judge.TONE_RING_DIST_LIMIT
    assert judge.distance_limit(u25.with_variant(Variant(sensor="tone_ring"))) == judge.DIST_LIMIT["25+5ms"]
    assert judge.distance_limit(jump) == judge.ROAD_DIST_LIMIT["jump"]
    assert judge.distance_limit(jump.with_variant(Variant(50, "timer"))) == judge.RATE_DIST_LIMIT[50]
    assert "false_wss" not in judge.applicable(u10) and "false_wss" in judge.applicable(jump.with_variant(Variant(100, "timer")))


def _gain_targets(a, ref):
    c = Cell("hatchback", "burckhardt", "10ms", "dry_asphalt", Variant(gain=0.75))
    return {t["target"]: t for t in judge.targets(c, a, ref=ref)}


def test_gain_cells_are_judged_against_the_true_gain_cell_and_the_calibrated_estimate():
    ref = {"distance_m": 40.0}
    cal = {w: 0.4 for w in judge.WHEELS}
    good = {"distance_m": 40.0 * 1.0099, "stopped": True, "ratio_to_oracle": 1.01, "false_wss_total": 0,
            "mu_calibrated_err": {w: 0.049 for w in judge.WHEELS}, "gain_calibrated_at_s": cal}
    t = _gain_targets(good, ref)
    assert t["gain_distance"]["pass"] and t["gain_mu"]["pass"] and t["false_wss"]["pass"]
    assert "calibrated by 0.40 s" in t["gain_mu"]["text"]
    bad = dict(good, distance_m=40.0 * 0.9899, mu_calibrated_err={"FL": 0.01, "FR": 0.01, "RL": 0.01},
               gain_calibrated_at_s=dict(cal, RR=None), false_wss_total=3)
    t = _gain_targets(bad, ref)
    assert not t["gain_distance"]["pass"] and not t["gain_mu"]["pass"] and not t["false_wss"]["pass"]
    assert "1 wheel(s) never within 5 %" in t["gain_mu"]["text"]
    t = _gain_targets(dict(good, mu_calibrated_err={}, gain_calibrated_at_s={}), None)
    assert "no status page 3" in t["gain_mu"]["text"] and t["gain_distance"]["value"] is None
    assert BASE.tag == "" and judge.applicable(Cell("hatchback", "burckhardt", "10ms", "dry_asphalt")) == ("distance", "mu_hat")
