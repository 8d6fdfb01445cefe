"""The CI subset of the matrix (tests/matrix/cells.py CI) on the lockstep pipe: the issue's targets.

Every (cell, target) is a test. A target the current controller does not meet yet is marked
xfail(strict=True) with the figure measured when it was marked, so that the control work that
meets it turns the xfail into an XPASS failure, and the mark must then be removed; the targets
themselves are never loosened here (limits: tests/matrix/judge.py). Runs `absd lockstep` with
tests/e2e/absd-test.toml as the base config, two worker processes; about 15 s of wall time on a
quiet host.
"""

from __future__ import annotations

import pytest

from tests.matrix import cells, judge, run, transport

# (cell id, target) -> the figure measured and its cause, for targets absd is known to miss
# (tests/matrix/run --transport pipe --subset ci, base tests/e2e/absd-test.toml); strict, so a
# target that starts to pass fails until its mark is removed. Empty since the merged controller
# (per-wheel actuator models, adaptive search, yaw-moment control) met every CI target.
XFAIL: dict[tuple[str, str], str] = {}

_TARGETS = {"uniform": ("distance", "mu_hat"), "split": ("yaw", "lateral", "steering"), "jump": ("lock",)}


def _params():
    out = []
    for c in cells.CI:
        for t in _TARGETS[c.kind]:
            why = XFAIL.get((c.id, t))
            marks = [pytest.mark.xfail(strict=True, reason=f"measured {why}")] if why else []
            out.append(pytest.param(c.id, t, marks=marks, id=f"{c.id}:{t}"))
    return out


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
