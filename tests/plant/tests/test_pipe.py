"""The plant over `absd lockstep`'s pipe (tests/plant/pipe.py): frame mode and timer-mode ticks.

The real absd ($ABSD_BIN or target/release/absd; tests/run-all builds it first) where it is
needed; the plant's side of the protocol, ticks included, against lockstep_stub.py (the same
lines, tests/plant/standin.py's pass-through answers), so it is tested whatever absd supports."""

import math
import sys
from pathlib import Path

import pytest

from tests.plant import runner
from tests.plant.absd import absd_bin
from tests.plant.pipe import AbsdPipe, config_trigger, format_log_line, parse_log_line, parse_tock, speaks_ticks
from tests.plant.scenario import load
from tests.plant.sensors import SensorParams

needs_absd = pytest.mark.skipif(not absd_bin().exists(), reason=f"no absd binary at {absd_bin()}")
STUB = [sys.executable, str(Path(__file__).with_name("lockstep_stub.py"))]


def run_pipe(name):
    with AbsdPipe() as pipe:
        res = runner.run_lockstep(load(name), pipe, daemon=True)
    assert pipe.returncode == 0, pipe.log_text()
    return res, pipe


@needs_absd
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


@needs_absd
def test_pipe_runs_are_deterministic():
    a, _ = run_pipe("opposite_mu")
    b, _ = run_pipe("opposite_mu")
    assert a.rows == b.rows


@needs_absd
def test_absd_in_timer_mode_answers_every_tick():
    why = speaks_ticks()
    if why:
        pytest.skip(why)
    scn = flat_pedal(rate=100)
    with AbsdPipe(trigger="timer") as pipe:
        res = runner.run_lockstep(scn, pipe)
    assert pipe.returncode == 0, pipe.log_text()
    assert res.stats["ticks"] == len(res.rows) and res.stats["missed_steps"] == 0


def test_log_lines_and_tocks_round_trip():
    assert parse_log_line(b"(0.001000) vcan0 100#0102") == (0x100, b"\x01\x02", 0.001)
    assert parse_log_line(format_log_line(12.345, "can1", 0x0A0, b"\xff\x00").strip()) == (0xA0, b"\xff\x00", 12.345)
    assert format_log_line(0.5, "vcan0", 0x18FF0001, b"") == b"(0.500000) vcan0 18FF0001#\n"
    assert parse_log_line(b"garbage") is None
    assert parse_tock(b"tock 0.010000") == 0.01
    assert parse_tock(b"(0.010000) vcan0 100#00") is None and parse_tock(b"tock x") is None


# ---- the plant's side against the stub --------------------------------------------------------

def stub_config(tmp_path, trigger):
    p = tmp_path / f"{trigger}.toml"
    p.write_text(f'[loop]\ntrigger = "{trigger}"\n')
    return p


def run_stub(tmp_path, trigger, scn, *knobs, **kw):
    with AbsdPipe(stub_config(tmp_path, trigger), command=STUB + list(knobs)) as pipe:
        res = runner.run_lockstep(scn, pipe, daemon=True, **kw)
    assert pipe.returncode == 0, pipe.log_text()
    return res, pipe


def flat_pedal(rate=1000):
    """wet_cobblestone with the full pedal at once: a pass-through command equals the driver's."""
    scn = load("wet_cobblestone")
    scn.driver.ramp_s = 0.0
    scn.sensor = SensorParams(rate_hz=rate)
    return scn


@pytest.mark.parametrize("trigger, rate", [("timer", 1000), ("timer", 100), ("timer", 50),
                                           ("frame", 100), ("frame", 50)])
def test_pass_through_over_the_pipe_brakes_as_without_abs(tmp_path, trigger, rate):
    """Every step is integrated (the frame variant's steps between two wheel-speed frames with
    the command the brakes hold), so a pass-through absd stops the car where the driver does."""
    scn = flat_pedal(rate)
    res, pipe = run_stub(tmp_path, trigger, scn)
    ref = runner.run_lockstep(flat_pedal(rate), None, daemon=False)
    steps, every = len(res.rows), 1000 // rate
    m, st = res.metrics, res.stats
    assert m["stop_distance_m"] == pytest.approx(ref.metrics["stop_distance_m"], abs=1e-9)
    assert m["daemon_silent"] is False and st["commands_rejected"] == 0
    answered = steps if trigger == "timer" else math.ceil(steps / every)  # absd's steps
    assert st["commands"] == answered
    assert st["status_frames"] == 3 * math.ceil(answered / 10)
    assert max(res.column("fallback")) == 0  # the held command never outlived the 20 ms window
    if trigger == "timer":
        assert (st["ticks"], st["ticks_without_command"]) == (steps, 0)
        assert f"{steps} ticks, 0 frames not stamped with their tick's time" in pipe.log_text()


def test_a_withheld_command_is_no_miss_and_the_brakes_hold_the_last(tmp_path):
    scn = flat_pedal(100)
    res, _ = run_stub(tmp_path, "timer", scn, "--withhold-every", "4")
    steps = len(res.rows)
    assert res.stats["ticks_without_command"] == steps // 4
    assert res.stats["commands"] == steps - steps // 4
    assert res.metrics["daemon_silent"] is False and max(res.column("fallback")) == 0


def test_a_silent_absd_in_timer_mode_is_missed_and_the_brakes_fall_back(tmp_path):
    scn = flat_pedal(100)
    res, _ = run_stub(tmp_path, "timer", scn, "--silent-after", "150", wait_first_s=0.1,
                      wait_after_miss_s=0.0005)
    m = res.metrics
    assert m["daemon_silent"] is True and m["commands"] == 150
    assert m["first_miss_t_s"] == pytest.approx(150 * 0.001 - scn.preroll_s)  # tick 151
    assert m["missed_steps"] == len(res.rows) - 150
    assert res.column("fallback").index(1) == 150 + 20  # the last command lasts 20 ms
    assert m["stopped"] is True


def test_a_late_answer_is_dropped_not_applied_to_the_next_tick(tmp_path):
    scn = flat_pedal(1000)
    scn.t_max_s = 0.2
    res, pipe = run_stub(tmp_path, "timer", scn, "--late-at", "50", "--late-s", "0.3",
                         wait_first_s=0.1, wait_after_miss_s=2.0)
    st = res.stats
    assert st["missed_steps"] == 1 and st["first_miss_t"] == pytest.approx(49 * 0.001 - scn.preroll_s)
    assert pipe.stale_frames == 1  # step 50's command (its status pages come at steps 41 and 51)
    assert st["commands"] == len(res.rows) - 1


def test_the_trigger_comes_from_the_config_or_is_given(tmp_path):
    assert config_trigger(stub_config(tmp_path, "frame")) == "frame"
    (tmp_path / "bare.toml").write_text("[can]\niface = \"vcan0\"\n")
    assert config_trigger(tmp_path / "bare.toml") == "timer"  # absd's default
    scn = flat_pedal(100)
    scn.t_max_s = 0.1
    with AbsdPipe(stub_config(tmp_path, "frame"), command=STUB, trigger="timer") as pipe:
        res = runner.run_lockstep(scn, pipe)
    assert pipe.trigger == "timer" and res.stats["ticks"] == len(res.rows)
    with pytest.raises(ValueError, match="needs a bus that carries ticks"):
        runner.run_lockstep(scn, None, daemon=True, trigger="timer")
