"""The CI subset of the matrix (tests/matrix/cells.py CI) on the lockstep pipe: the issue's targets.

Every (cell, target) is a test. A target the current controller does not meet yet is marked
xfail(strict=True) with the figure measured when it was marked, so that the control work that
meets it turns the xfail into an XPASS failure, and the mark must then be removed; the targets
themselves are never loosened here (limits: tests/matrix/judge.py). Runs `absd lockstep` with
tests/e2e/absd-test.toml as the base config, two worker processes; about 15 s of wall time on a
quiet host.

Issue 17's sweeps have their own CI cells (cells.SWEEP_CI: a few per sweep, gain cells with
their true-gain reference; about 10 s more), judged the same way (``SWEEP_XFAIL``). A cell absd
cannot run is a failed target (its config refused: the reason is the figure), except a
timer-mode cell on a binary that does not answer ticks yet, which is skipped. A cell that ran
but not clean (absd failed, went silent, or the car did not stop) is a failure unless listed in
``SWEEP_UNCLEAN`` with what was measured, and a listed cell that runs clean fails too.
"""

from __future__ import annotations

import pytest

from tests.matrix import cells, judge, run, transport
from tests.plant import pipe

# (cell id, target) -> the figure measured and its cause, for targets absd is known to miss
# (tests/matrix/run --transport pipe --subset ci, base tests/e2e/absd-test.toml); strict, so a
# target that starts to pass fails until its mark is removed. Empty since the merged controller
# (per-wheel actuator models, adaptive search, yaw-moment control) met every CI target.
XFAIL: dict[tuple[str, str], str] = {}

_TARGETS = judge.BASE_TARGETS  # the issue-8 targets of each road kind


def _target_params(pairs, known: dict) -> list:
    """One pytest param per (cell, target); a known miss is a strict xfail with its figure."""
    out = []
    for c, t in pairs:
        why = known.get((c.id, t))
        marks = [pytest.mark.xfail(strict=True, reason=f"measured {why}")] if why else []
        out.append(pytest.param(c.id, t, marks=marks, id=f"{c.id}:{t}"))
    return out


def _params():
    return _target_params([(c, t) for c in cells.CI for t in _TARGETS[c.kind]], XFAIL)


@pytest.fixture(scope="module")
def rows():
    why = transport.available("pipe")
    if why:
        pytest.skip(why)
    return {r["cell"]: r for r in run.run_matrix(list(cells.CI), "pipe", jobs=2)}


def test_every_cell_ran_clean(rows):
    bad = [f"{cid}: absd exit {r.get('A_exit_status')}, silent {r['A'].get('daemon_silent')}, "
           f"stopped {r['A'].get('stopped')}" for cid, r in rows.items()
           if r.get("A_exit_status") != 0 or r["A"].get("daemon_silent") or not r["A"].get("stopped")]
    assert not bad, "\n".join(bad)
    # the oracle is the reference: never beaten by the no-ABS run
    assert all(r["noabs"]["ratio_to_oracle"] > 1.0 for r in rows.values())


def test_xfail_marks_name_real_targets():
    for cid, t in XFAIL:
        c = next((c for c in cells.CI if c.id == cid), None)
        assert c is not None and t in _TARGETS[c.kind], (cid, t)


@pytest.mark.parametrize("cell,target", _params())
def test_target(rows, cell, target):
    r = rows[cell]
    c = next(c for c in cells.CI if c.id == cell)
    got = {t["target"]: t for t in judge.targets(c, r["A"])}
    assert target in got, f"{cell}: target {target} not judged (figures {r['A']})"
    assert got[target]["pass"], got[target]["text"]


# ---- issue 17's sweeps ------------------------------------------------------------------------

# Measured 2026-12-22 with this tree's target/release/absd: tests/matrix/run --transport pipe
# --jobs 2 --sweep rate|sensor|gain|checkerboard (the full sweeps, docs/results/matrix-*.md; the
# CI cells are among them and the pipe is deterministic). Causes in the closing note of issue 17.
_REFUSED = "not run: absd refuses the config, k1*period_s = 3 must be < 2 (k1 300 at a 10 ms period)"
SWEEP_XFAIL: dict[tuple[str, str], str] = {
    ("hatchback/burckhardt/10ms/dry_asphalt@timer-100Hz", "mu_hat"): "5.2 %",
    ("suv/mf/15+3ms/mf_wet@timer-50Hz", "distance"): "1.118 (limit 1.08)",
    ("hatchback/burckhardt/10ms/dry_asphalt@frame-100Hz", "distance"): _REFUSED,
    ("hatchback/burckhardt/10ms/dry_asphalt@frame-100Hz", "mu_hat"): _REFUSED,
    ("hatchback/burckhardt/10ms/dry_asphalt@frame-100Hz", "false_wss"): _REFUSED,
    ("hatchback/burckhardt/10ms/dry_asphalt@tone_ring", "distance"): "1.056 (limit 1.03)",
    ("hatchback/burckhardt/10ms/dry_asphalt@tone_ring", "mu_hat"): "6.8 %",
    ("suv/mf/15+3ms/mf_wet@tone_ring", "distance"): "1.175 (limit 1.03)",
    ("suv/mf/15+3ms/mf_wet@tone_ring", "mu_hat"): "22.6 %",
    ("suv/mf/15+3ms/mf_wet@tone_ring+held_on_repeat", "distance"): "1.139 (limit 1.03)",
    ("suv/mf/15+3ms/mf_wet@tone_ring+held_on_repeat", "mu_hat"): "14.5 %",
    ("hatchback/burckhardt/10ms/dry>cobble_wet@tone_ring", "distance"): "1.145 (limit 1.04)",
    ("suv/mf/15+3ms/mf_wet@gain0.75", "gain_distance"): "1.0174 of the true-gain cell (limit 1 %)",
    ("suv/mf/15+3ms/mf_wet@gain0.75", "distance"): "1.036 (limit 1.03)",
    ("hatchback/burckhardt/10ms/checker dry/snow 5m", "distance"): "1.338 (limit 1.05)",
}
# Sweep cells absd is known not to run clean (exit 0, never silent, stopped by t_max), measured
# as above: none since off_below_mps 1.0 (the tone-ring cell that crept at 0.5 m/s to t_max now
# stops). The test fails for any unclean cell, and for a listed one that runs clean.
SWEEP_UNCLEAN: dict[str, str] = {}
SWEEP_CELLS = [c for name in cells.SWEEPS for c in cells.SWEEP_CI[name]]


def _sweep_params():
    return _target_params([(c, t) for c in SWEEP_CELLS for t in judge.applicable(c)], SWEEP_XFAIL)


@pytest.fixture(scope="module")
def sweep_rows():
    why = transport.available("pipe")
    if why:
        pytest.skip(why)
    sel = cells.select("ci", sweeps=tuple(cells.SWEEPS))
    return {r["cell"]: r for r in run.run_matrix(sel, "pipe", jobs=2)}


def test_sweep_xfail_marks_name_real_targets():
    for cid, t in SWEEP_XFAIL:
        c = next((c for c in SWEEP_CELLS if c.id == cid), None)
        assert c is not None and t in judge.applicable(c), (cid, t)
    assert set(SWEEP_UNCLEAN) <= {c.id for c in SWEEP_CELLS}


def test_every_sweep_cell_that_ran_ran_clean_but_the_known_ones(sweep_rows):
    bad = {cid: f"absd exit {r.get('A_exit_status')}, silent {r['A'].get('daemon_silent')}, "
                f"stopped {r['A'].get('stopped')}" for cid, r in sweep_rows.items()
           if "A" in r and (r.get("A_exit_status") != 0 or r["A"].get("daemon_silent") or not r["A"].get("stopped"))}
    new = {c: why for c, why in bad.items() if c not in SWEEP_UNCLEAN}
    assert not new, "\n".join(f"{c}: {why}" for c, why in new.items())
    fixed = set(SWEEP_UNCLEAN) - set(bad)
    assert not fixed, f"now clean, remove from SWEEP_UNCLEAN: {', '.join(sorted(fixed))}"


@pytest.mark.parametrize("cell,target", _sweep_params())
def test_sweep_target(sweep_rows, cell, target):
    r = sweep_rows[cell]
    not_run = r.get("A_not_run")
    if not_run and not_run == pipe.speaks_ticks():
        pytest.skip(not_run)
    assert not not_run, f"not run: {not_run}"
    got = {t["target"]: t for t in r.get("targets", [])}
    assert target in got, f"{cell}: target {target} not judged (figures {r['A']})"
    assert got[target]["pass"], got[target]["text"]
