"""The plant against the real absd over `absd lockstep` (tests/plant/pipe.py), no bus.

Needs the absd binary ($ABSD_BIN or target/release/absd; tests/run-all builds it first)."""

import pytest

from tests.plant import runner
from tests.plant.absd import absd_bin
from tests.plant.pipe import AbsdPipe, parse_log_line
from tests.plant.scenario import load

pytestmark = pytest.mark.skipif(not absd_bin().exists(), reason=f"no absd binary at {absd_bin()}")


def run_pipe(name):
    with AbsdPipe() as pipe:
        res = runner.run_lockstep(load(name), pipe, daemon=True)
    assert pipe.returncode == 0, pipe.log_text()
    return res, pipe


def test_absd_answers_every_step_and_brakes_better_than_no_abs():
    res, pipe = run_pipe("wet_cobblestone")
    st = res.stats
    steps = len(res.rows)
    assert st["missed_steps"] == 0
    assert st["commands"] == st["sensor_frames_sent"] - 2 * ((steps + 9) // 10)  # one per WHEEL_SPEEDS
    assert st["status_frames"] >= 3 * (steps // 10) - 3
    assert any(sum(r[res.columns.index(f"abs_{w}")] for r in res.rows) > 100 for w in ("FL", "FR"))
    noabs = runner.run_lockstep(load("wet_cobblestone"), None, daemon=False)
    assert res.metrics["stop_distance_m"] < 0.8 * noabs.metrics["stop_distance_m"]
    assert f"{steps} steps" in pipe.log_text()


def test_pipe_runs_are_deterministic():
    a, _ = run_pipe("opposite_mu")
    b, _ = run_pipe("opposite_mu")
    assert a.rows == b.rows


def test_log_line_parsing():
    assert parse_log_line(b"(0.001000) vcan0 100#0102") == (0x100, b"\x01\x02", 0.001)
    assert parse_log_line(b"garbage") is None
