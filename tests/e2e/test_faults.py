"""Fault tests on vcan0 against the real absd, lockstep, wet cobblestone from 10 m/s (a ~2.7 s
stop: short in a TCG guest). Each injects one fault at 1.0 s after brake onset (0.5 s for the
CRC test) and checks what the plant and absd's status pages show.
"""

from __future__ import annotations

import math
import re
import subprocess
import signal
import time
import tomllib

import pytest

from tests.plant import runner
from tests.plant.absd import DEFAULT_CONFIG
from tests.plant.scenario import load
from tests.plant.car_dynamics import WHEELS

T_FAULT = 1.0
CONTROLLING, DEGRADED = 1, 2


def _col(res, name):
    return res.column(name)


def _after(res, name, t):
    return [(tt, x) for tt, x in zip(_col(res, "t"), _col(res, name)) if tt >= t]


def _wheel_timeout_s() -> float:
    """[supervisor] wheel_speed_timeout_periods x [loop] period_ms of the test config."""
    cfg = tomllib.loads(DEFAULT_CONFIG.read_text())
    periods = cfg["supervisor"]["wheel_speed_timeout_periods"]
    return periods * cfg["loop"].get("period_ms", 1.0) / 1000.0


def test_one_wheel_speed_lost(start_absd):
    scn = load("wet_cobblestone")
    scn.faults.wheel_sna, scn.faults.wheel_sna_after_s = 0, T_FAULT  # FL becomes SNA
    start_absd("frame")
    res = runner.run(scn, "lockstep", daemon=True)
    m = res.metrics
    assert not m["daemon_silent"] and m["stopped"]
    limit = T_FAULT + _wheel_timeout_s() + 0.010 + 0.002  # + one status period + a step
    deg = [t for t, s in _after(res, "state_FL", T_FAULT) if s == DEGRADED]
    assert deg, "FL never reported DEGRADED"
    assert deg[0] <= limit, f"FL degraded at {deg[0]:.3f} s, limit {limit:.3f} s"
    flt = [t for t, s in _after(res, "flt_wss_FL", T_FAULT) if s == 1]
    assert flt and flt[0] <= limit
    # the degraded wheel gets the driver's pressure; the others stay under control
    late = [r for r in res.rows if deg[0] + 0.02 <= r[0] and math.hypot(r[4], r[5]) > 15 / 3.6]
    ci = {c: i for i, c in enumerate(res.columns)}
    assert late, "no samples above 15 km/h after the fault"
    left = []
    for r in late:
        assert r[ci["p_cmd_FL"]] == pytest.approx(r[ci["mc_bar"]], abs=0.11)
        left += [(w, r[0], r[ci[f"p_cmd_{w}"]]) for w in WHEELS[1:] if r[ci[f"state_{w}"]] != CONTROLLING]
    for w in WHEELS[1:]:
        assert m["lock_time_s"][w] == 0.0, f"{w} locked {m['lock_time_s'][w]} s above 15 km/h"
    # Until 2026-12-25 RR got the driver's 150 bar for one step at 1.400 s here (and every coarse
    # half-cycle below 15 km/h): the adaptive reference's step, fed forward, asked for more than
    # the driver, and the actuator-aware law passed the driver through (control::two_time_scale).
    # The law still passes the driver's pressure through for a few steps in the middle of an ABS
    # cycle: RL and RR at 1.048 s for 3 and 2 steps (a build at the rate limit after a step of the
    # adaptive reference; issue 17). The command's ABS flag is 0 there, and so is WHL_STATE in a
    # status page built in those steps. Whether one is depends on the page's phase, which follows
    # the guest's clock (it failed this check in CI on 2026-12-25, RL "left CONTROLLING at
    # 1.051 s"), so that must not decide the test. The flags come with every command: the runs
    # without one are bounded, and a status row may say INACTIVE only after a page built in one.
    max_run = 4  # steps; 3 measured (the e2e stop over the pipe with 1 ms status pages)
    for w in WHEELS[1:]:
        run = longest = 0
        for r in late:
            run = 0 if r[ci[f"abs_{w}"]] else run + 1
            longest = max(longest, run)
        assert longest <= max_run, f"{w}: {longest} commands in a row without its ABS flag"
    page_s = 0.012  # a status period (10 ms) + a step either side
    off = {w: [r[0] for r in res.rows if not r[ci[f"abs_{w}"]]] for w in WHEELS[1:]}
    unexplained = [(w, t, p) for w, t, p in left if not any(t - page_s <= t0 <= t for t0 in off[w])]
    assert not unexplained, f"{unexplained[0][0]} left CONTROLLING at {unexplained[0][1]:.3f} s " \
                            f"({len(unexplained)} rows, commanded {unexplained[0][2]:.1f} bar) " \
                            "with its ABS flag on"


def test_all_sensor_frames_stop(start_absd, absd_binary, tmp_path):
    scn = load("wet_cobblestone")
    scn.faults.sensors_stop_after_s = T_FAULT
    d = start_absd("frame", env={"STATE_DIRECTORY": str(tmp_path)})
    res = runner.run(scn, "lockstep", daemon=True)
    m = res.metrics
    assert m["daemon_silent"] is True
    assert m["first_miss_t_s"] == pytest.approx(T_FAULT, abs=0.0015)
    lc = m["last_commands"][-1]
    assert lc[0] <= T_FAULT + 0.001, f"absd still commanded at {lc[0]} s after the sensors stopped"
    fb = _after(res, "fallback", T_FAULT + 0.022)
    assert fb and all(x == 1 for _, x in fb), "plant did not fall back to conventional braking"
    p = _after(res, "p_FL", T_FAULT + 0.2)
    mc = _after(res, "mc_bar", T_FAULT + 0.2)
    assert all(abs(a[1] - b[1]) < 0.5 for a, b in zip(p, mc)), "wheel pressure is not the driver's"
    assert m["stopped"]
    # Fault memory: no DTC. Every sender stopped together, so the bus carries no input frame and
    # no input's test runs (docs/diagnostics.md, "A silent bus judges no input": nine "lost"
    # DTCs would tell the workshop nothing true); up to the stop every input was healthy.
    assert d.stop(timeout=5.0) == 0, d.log_text()[-2000:]
    check_fault_memory(absd_binary, tmp_path, {}, "all sensor frames stopped")


def test_corrupted_crc_rejected_and_counted(start_absd, absd_binary, tmp_path):
    scn = load("wet_cobblestone")
    scn.faults.crc_corrupt_after_s, scn.faults.crc_corrupt_count = 0.5, 5
    d = start_absd("frame", env={"STATE_DIRECTORY": str(tmp_path)})
    wall = _WallClock()
    res = runner.run(scn, "lockstep", daemon=True, on_step=wall)
    m = res.metrics
    assert m["crc_corrupted_sent"] == 5
    # exactly the five corrupted frames: a frame rejected for its CRC still uses up its alive-counter
    # value (src/runtime/rx.rs), so the good frame after the burst is not a counter jump
    assert m["status_cnt_rx_rejected"] == 5, f"absd counted {m.get('status_cnt_rx_rejected')} rejections"
    rej = [x for t, x in _after(res, "flt_rx_reject", 0.5) if x == 1]
    assert rej, "FLT_RX_REJECT never set"
    assert not m["daemon_silent"] and m["lock_time_max_s"] == 0.0
    # Fault memory. A rejected frame has no DTC of its own (docs/diagnostics.md's table: the
    # message-level DTCs are a second sender, a sender change and a flood), but five VEHICLE_MOTION
    # frames in a row (50 ms of a 10 ms message) leave its two inputs, the reference speed and
    # the longitudinal acceleration, without a sample beyond their 30 ms timeout until
    # recovery_samples good ones came (FLT_REF_SPEED; ax has the same message, timeout and
    # recovery): a loss, C1021-87 and C1022-87, which counts only "once it has lasted a whole
    # report interval in which the bus carried other input frames" (100 ms of wall time, the
    # service's events drained every 20 ms). So: no DTC if the loss was at most 80 ms of wall
    # time, both if it was over 220 ms (confirmed over 420 ms: 3 reports), either in between.
    assert d.stop(timeout=5.0) == 0, d.log_text()[-2000:]
    lo, hi = wall.flagged_s("FLT_REF_SPEED", 0.5)
    lost = {n: FAILED_THIS_CYCLE | FAILED_SINCE_CLEAR | PENDING | (CONFIRMED if lo > 0.420 else 0)
            for n in (INPUT_BASE["reference_speed"] << 8 | LOST, INPUT_BASE["ax"] << 8 | LOST)}
    print(f"\nCRC: reference speed lost for {lo * 1e3:.0f}-{hi * 1e3:.0f} ms of wall time")
    _, dtcs = _read_dtcs(absd_binary, tmp_path)
    if hi <= 0.080 or (lo <= 0.220 and not dtcs):
        check_fault_memory(absd_binary, tmp_path, {}, "CRC corruption")
        return
    dtcs = check_fault_memory(absd_binary, tmp_path, lost, "CRC corruption")
    t_flag = next(t for t, x in _after(res, "flt_ref_speed", 0.5) if x == 1)
    for n, (_, speeds) in dtcs.items():  # the step that judged the timeout, before its status
        err, t, errs = freeze_frame_error(res, speeds, 0.5, t_flag)
        if not errs or err > 0.01:
            raise FreezeFrameMismatch(f"{dtc_text(n)}: freeze frame {speeds} against the plant: {errs} at {t}")


class _WallClock:
    """on_step hook: the wall time (time.monotonic) at which each plant step began, with the
    status flags the plant had then."""

    def __init__(self):
        self.steps: list[tuple[float, float, dict]] = []

    def __call__(self, plant):
        self.steps.append((plant.t, time.monotonic(), dict(plant.status)))

    def flagged_s(self, flag: str, t_from: float) -> tuple[float, float]:
        """How long, in wall time, absd's status had `flag` set from plant time t_from on: the
        shortest and the longest the state can have lasted. The plant sees the state through
        status frames sent every 10 ms of loop time (a step each plant ms): it began within
        11 ms before the first step that shows it, and ended after 11 ms before the last one,
        and before the next step that does not."""
        st = [(t, w, s.get(flag)) for t, w, s in self.steps if t >= t_from]
        on = [i for i, (_, _, f) in enumerate(st) if f == 1]
        assert on, f"{flag} never set after {t_from} s"
        i, j = on[0], on[-1]
        assert on == list(range(i, j + 1)), f"{flag} set more than once"

        def wall_at(t):
            return next((w for tt, w, _ in st if tt >= t - 1e-9), st[-1][1])

        lo = wall_at(st[j][0] - 0.011) - st[i][1]
        hi = st[min(j + 1, len(st) - 1)][1] - wall_at(st[i][0] - 0.011)
        return max(lo, 0.0), hi


def _signal_at(d, sig, t_sig):
    sent = []

    def hook(plant):
        if not sent and plant.t >= t_sig:
            d.signal(sig)
            sent.append(plant.t)

    return hook, sent


def test_sigterm_hands_back_to_driver(start_absd, absd_binary, tmp_path):
    scn = load("wet_cobblestone")
    d = start_absd("frame", env={"STATE_DIRECTORY": str(tmp_path)})
    hook, sent = _signal_at(d, signal.SIGTERM, T_FAULT)
    res = runner.run(scn, "lockstep", daemon=True, on_step=hook)
    rc = d.wait(10)
    m = res.metrics
    assert sent and m["stopped"]
    assert rc == 0, f"absd exit status {rc} after SIGTERM\n{d.log_text()[-2000:]}"
    t, p, flags, mc = m["last_commands"][-1]
    assert t >= T_FAULT
    assert p == pytest.approx([mc] * 4, abs=0.11), f"last command {p} vs driver {mc} bar"
    assert flags == [0, 0, 0, 0]
    assert m["daemon_silent"] is True  # gone afterwards: the plant's fallback brakes
    # Fault memory: no DTC. A stop is no fault, and every input was healthy up to it; the memory
    # is complete (absd exited: the writer wrote what was pending).
    check_fault_memory(absd_binary, tmp_path, {}, "SIGTERM")


def test_sigkill_plant_falls_back(start_absd, absd_binary, tmp_path):
    scn = load("wet_cobblestone")
    d = start_absd("frame", env={"STATE_DIRECTORY": str(tmp_path)})
    hook, sent = _signal_at(d, signal.SIGKILL, T_FAULT)
    res = runner.run(scn, "lockstep", daemon=True, on_step=hook)
    m = res.metrics
    assert sent and m["daemon_silent"] is True
    assert m["first_miss_t_s"] >= T_FAULT
    fb = _after(res, "fallback", m["first_miss_t_s"] + 0.022)
    assert fb and all(x == 1 for _, x in fb)
    assert m["stopped"], "the stop did not end after absd was killed"
    # Fault memory: no DTC. Nothing was faulted before the kill, and whatever the writer had
    # written by then is a whole file (it loads: `absd dtc` exits 0).
    assert d.wait(5) == -signal.SIGKILL
    check_fault_memory(absd_binary, tmp_path, {}, "SIGKILL", ran=False)


def test_controller_error_frames_are_reported_and_absd_keeps_controlling(start_absd, absd_binary, tmp_path):
    """A real controller's error frames (vcan has no controller: sent here from a raw socket, as
    python-can sends ``is_error_frame`` messages): error-passive at 1.0 s, bus-off at 1.2 s, the
    restart at 1.5 s. absd holds FLT_BUS in its status while error-passive or bus-off, clears it
    after the restart, logs each state once, and controls throughout: its commands, and so the
    stop, are those of the same run without error frames to the last digit (lockstep). The fault
    memory keeps the bus-off (U0001-88): failed this cycle, passed again after the restart."""
    import can

    from tests.e2e import ifaces

    plan = [(1.0, 0x004, bytes([0, 0x20, 0, 0, 0, 0, 0, 0])),  # controller: TX passive
            (1.2, 0x040, bytes(8)),  # bus-off
            (1.5, 0x100, bytes(8))]  # restarted
    errbus = can.Bus(interface="socketcan", channel=ifaces.ABSD, receive_own_messages=False)
    sent = []

    def hook(plant):
        while len(sent) < len(plan) and plant.t >= plan[len(sent)][0]:
            _, cls, data = plan[len(sent)]
            errbus.send(can.Message(arbitration_id=cls, data=data, is_error_frame=True, is_extended_id=False))
            sent.append(plant.t)

    d = start_absd("frame", env={"STATE_DIRECTORY": str(tmp_path)})
    try:
        res = runner.run(load("wet_cobblestone"), "lockstep", daemon=True, on_step=hook)
    finally:
        errbus.shutdown()
    d.stop(timeout=2.0)  # not waiting out the hand-back (see test_braking.run_pair)
    log = d.log_text()
    start_absd("frame")
    plain = runner.run(load("wet_cobblestone"), "lockstep", daemon=True)
    m = res.metrics
    assert len(sent) == 3 and not m["daemon_silent"] and m["stopped"]
    assert m["stop_distance_m"] == plain.metrics["stop_distance_m"], \
        f"error frames changed the stop: {m['stop_distance_m']} m against {plain.metrics['stop_distance_m']} m"
    flt = [(t, x) for t, x in zip(_col(res, "t"), _col(res, "flt_bus")) if not math.isnan(x)]  # NaN: no status yet
    before = [x for t, x in flt if t < 1.0]
    assert before and all(x == 0 for x in before), "FLT_BUS before any error frame"
    # a few steps of slack after each frame: in lockstep it reaches absd's receive thread
    # beside the plant's frames, and the status comes every 10 ms
    held = [x for t, x in flt if 1.03 <= t < 1.5]
    assert held and all(x == 1 for x in held), "FLT_BUS not held while error-passive, then bus-off"
    after = [x for t, x in flt if t >= 1.55]
    assert after and all(x == 0 for x in after), "FLT_BUS not cleared after the restart"
    abs_after = [r for r in res.rows if r[0] >= 1.5]
    ci = {c: i for i, c in enumerate(res.columns)}
    assert any(r[ci[f"abs_{w}"]] == 1 for r in abs_after for w in WHEELS), "no ABS after the restart"
    for text in ("CAN controller error-passive", "CAN controller bus-off", "back to error-active"):
        assert text in log, f"absd's log does not say {text!r}\n{log[-2000:]}"
    _, dtcs = _read_dtcs(absd_binary, tmp_path)
    status, _ = dtcs.get(0xC00188, (0, []))
    assert status & FAILED_THIS_CYCLE and not status & 0x01, f"U0001-88: status {status:02X}"


DTC_LINE = re.compile(r"^(C|U)(\d{4})-([0-9A-F]{2}) \(0x([0-9A-F]{6})\) .*: status 0x([0-9A-F]{2})")
# v_ref prints as "?" (no unit) where unknown
FREEZE = re.compile(r"freeze frame: v_ref (\S+?)(?: m/s)?, wheels \[([^\]]*)\]")


def _absd_dtc(absd_binary, state_dir, *args: str) -> str:
    return subprocess.run([str(absd_binary), "dtc", "--state-dir", str(state_dir), *args], capture_output=True,
                          text=True, timeout=30, check=True).stdout


def _read_dtcs(absd_binary, state_dir, *args: str, out: str | None = None) \
        -> tuple[int, dict[int, tuple[int, list[float]]]]:
    """`absd dtc --state-dir` as a workshop runs it: (operation cycle, {DTC number: (status,
    the freeze frame's four rim speeds in m/s, NaN where unknown)}). args: e.g. "--all" (every
    DTC the memory supports, with its status); out: that command's output, already read."""
    out = _absd_dtc(absd_binary, state_dir, *args) if out is None else out
    lines = out.splitlines()
    cycle = int(lines[0].removeprefix("operation cycle "))
    dtcs, last = {}, None
    for line in lines[1:]:
        if m := DTC_LINE.match(line):
            last = int(m.group(4), 16)
            dtcs[last] = (int(m.group(5), 16), [])
        elif (m := FREEZE.search(line)) and last is not None:
            speeds = [float("nan") if x.strip() == "?" else float(x) for x in m.group(2).split(",")]
            dtcs[last] = (dtcs[last][0], speeds)
    return cycle, dtcs


CONFIRMED, FAILED_THIS_CYCLE = 0x08, 0x02
# the other ISO 14229-1 status bits (docs/diagnostics.md, "The status byte")
TEST_FAILED, PENDING, FAILED_SINCE_CLEAR, NOT_COMPLETED_THIS_CYCLE = 0x01, 0x04, 0x20, 0x40
STATUS_NAMES = ((TEST_FAILED, "testFailed"), (FAILED_THIS_CYCLE, "testFailedThisOperationCycle"),
                (PENDING, "pendingDTC"), (CONFIRMED, "confirmedDTC"), (FAILED_SINCE_CLEAR, "testFailedSinceLastClear"))

# docs/diagnostics.md, "The DTCs": the base code of each input, by role, and the failure-type
# bytes (FTB) of the faults these suites inject. A DTC's number is base << 8 | FTB.
INPUT_BASE = {"wheel_speed.fl": 0x5011, "wheel_speed.fr": 0x5012, "wheel_speed.rl": 0x5013,
              "wheel_speed.rr": 0x5014, "reference_speed": 0x5021, "ax": 0x5022, "yaw_rate": 0x5023,
              "driver.pressure": 0x5031, "driver.pedal": 0x5032}
LOST, INTEGRITY, RATE = 0x87, 0x82, 0x8F  # missing message; second sender / sender change; flood


class FaultMemoryMismatch(AssertionError):
    """The fault memory does not hold what docs/diagnostics.md gives for the injected fault (the
    DTCs, or a status bit): its own type, so that an xfail can name exactly this failure."""


class FreezeFrameMismatch(AssertionError):
    """A DTC's freeze frame does not show the plant's wheel speeds (within 1 %)."""


def dtc_text(n: int) -> str:
    """0x501187 -> "C1011-87" (SAE J2012: the system from the top two bits)."""
    base = n >> 8
    return f"{'PCBU'[base >> 14]}{(base >> 12) & 3}{base & 0xFFF:03X}-{n & 0xFF:02X}"


def _status_text(s: int) -> str:
    return f"0x{s:02X} ({', '.join(name for bit, name in STATUS_NAMES if s & bit) or 'no failure bit'})"


def input_roles(message: str | None = None) -> list[str]:
    """The inputs of the test config (absd-test.toml), by role, in INPUT_BASE's order; with
    message: only those that message carries."""
    inputs = tomllib.loads(DEFAULT_CONFIG.read_text())["inputs"]
    out = []
    for role in INPUT_BASE:
        sig = inputs
        for part in role.split("."):
            sig = sig.get(part, {}) if isinstance(sig, dict) else {}
        if sig and (message is None or sig.get("message") == message):
            out.append(role)
    return out


def dtcs_of(message: str, ftb: int) -> list[int]:
    """The DTC of failure type ftb of every input the message carries: a compromised message
    gives each of its inputs its own integrity or rate DTC (docs/diagnostics.md)."""
    return [INPUT_BASE[r] << 8 | ftb for r in input_roles(message)]


def check_fault_memory(absd_binary, state_dir, expected: dict[int, int], what: str, ran: bool = True):
    """The fault memory absd left in state_dir (read after absd stopped) holds exactly the
    expected DTCs, {number: status bits that must be set}: `absd dtc` lists a DTC when it failed
    since the last clear, so every other DTC, of a healthy input or of a fault not injected, must
    be absent. It is this run's (operation cycle 1) and, with `ran`, its tests ran: the Lost test
    of every configured input completed this cycle (not 0x40), so an empty memory is one whose
    inputs were judged healthy, not one nobody wrote (ran=False after a SIGKILL: the writer may
    not have written the first report's passes yet). Returns {number: (status, freeze-frame
    speeds)}."""
    out = _absd_dtc(absd_binary, state_dir)
    print(f"\n{what}: absd dtc --state-dir {state_dir}\n{out}")
    cycle, dtcs = _read_dtcs(absd_binary, state_dir, out=out)
    assert cycle == 1, f"{what}: operation cycle {cycle}"
    names = lambda ns: ", ".join(dtc_text(n) for n in sorted(ns)) or "none"  # noqa: E731
    if set(dtcs) != set(expected):
        raise FaultMemoryMismatch(
            f"{what}: the fault memory holds {names(dtcs)}; docs/diagnostics.md gives {names(expected)} "
            f"(not expected: {names(set(dtcs) - set(expected))}; missing: {names(set(expected) - set(dtcs))})")
    for n, bits in expected.items():
        status = dtcs[n][0]
        if status & bits != bits:
            raise FaultMemoryMismatch(
                f"{what}: {dtc_text(n)} status {_status_text(status)} lacks {_status_text(bits & ~status)}")
    _, every = _read_dtcs(absd_binary, state_dir, "--all")
    for role in input_roles() if ran else ():
        n = INPUT_BASE[role] << 8 | LOST
        status = every[n][0]
        assert not status & NOT_COMPLETED_THIS_CYCLE, f"{what}: {dtc_text(n)} ({role}) never tested: {status:02X}"
    return dtcs


def freeze_frame_error(res, speeds: list[float], t0: float, t1: float, wheels=range(4)):
    """The freeze frame's known rim speeds (of `wheels`) against the plant's (omega x radius) in
    the rows between the fault's start t0 and the moment absd reported it t1 (the freeze frame is
    the step that judged the fault, in between): (the worst relative error at the row that fits
    best, that row's time, {wheel: its relative error there}); (None, None, {}) when no speed
    is known."""
    cfg = tomllib.loads(DEFAULT_CONFIG.read_text())["wheels"]
    ci = {c: i for i, c in enumerate(res.columns)}
    known = [k for k in wheels if math.isfinite(speeds[k])]
    window = [r for r in res.rows if t0 <= r[0] <= t1]
    assert window, f"no plant rows between {t0:.3f} s and {t1:.3f} s"
    if not known:
        return None, None, {}

    def err(r, k):
        truth = r[ci[f"omega_{WHEELS[k]}"]] * cfg[WHEELS[k].lower()]["radius_m"]
        return abs(speeds[k] - truth) / truth if truth else (0.0 if speeds[k] == 0.0 else math.inf)

    best = min(window, key=lambda r: max(err(r, k) for k in known))
    errs = {WHEELS[k]: err(best, k) for k in known}
    return max(errs.values()), best[0], errs


def test_a_sensor_fault_is_kept_in_the_fault_memory_with_its_freeze_frame(start_absd, absd_binary, tmp_path):
    """Issue 19: absd under a StateDirectory (systemd's $STATE_DIRECTORY) keeps the FL sensor's
    fault as a confirmed DTC, with a freeze frame whose other wheel speeds are within 1 % of the
    plant's at that moment; after a restart (the next operation cycle) the DTC is still there,
    confirmed, no longer failed this cycle."""
    scn = load("wet_cobblestone")
    scn.faults.wheel_sna, scn.faults.wheel_sna_after_s = 0, T_FAULT  # FL becomes SNA
    d = start_absd("frame", env={"STATE_DIRECTORY": str(tmp_path)})
    res = runner.run(scn, "lockstep", daemon=True)
    assert d.stop(timeout=5.0) == 0, d.log_text()[-2000:]
    assert "fault memory " + str(tmp_path / "faults.json") in d.log_text()
    cycle, dtcs = _read_dtcs(absd_binary, tmp_path)
    assert cycle == 1
    fl = {n: v for n, v in dtcs.items() if n >> 8 == 0x5011}  # C1011-xx: wheel-speed sensor FL
    assert fl, f"no DTC of the FL sensor: {sorted(hex(n) for n in dtcs)}"
    others = [hex(n) for n in dtcs if n >> 8 in (0x5012, 0x5013, 0x5014)]
    assert not others, f"DTCs of healthy wheels: {others}"
    number, (status, speeds) = next(iter(fl.items()))
    assert status & CONFIRMED and status & FAILED_THIS_CYCLE, f"{number:06X}: status {status:02X}"
    # The freeze frame is the step that judged FL faulted: between the fault and the first status
    # that says so. The other wheels' rim speeds against the plant's (omega x radius) there.
    radius = tomllib.loads(DEFAULT_CONFIG.read_text())["wheels"]["fr"]["radius_m"]
    t_deg = next(t for t, s in _after(res, "state_FL", T_FAULT) if s == DEGRADED)
    window = [r for r in res.rows if T_FAULT <= r[0] <= t_deg]
    ci = {c: i for i, c in enumerate(res.columns)}

    def worst(r):
        return max(abs(speeds[k] - r[ci[f"omega_{w}"]] * radius) / (r[ci[f"omega_{w}"]] * radius)
                   for k, w in enumerate(WHEELS) if k > 0)

    best = min(window, key=worst)
    assert worst(best) <= 0.01, f"freeze frame {speeds} against the plant at {best[0]:.3f} s: {worst(best):.2%}"

    start_absd("frame", env={"STATE_DIRECTORY": str(tmp_path)}).stop(timeout=5.0)
    cycle, again = _read_dtcs(absd_binary, tmp_path)
    assert cycle == 2
    status2, speeds2 = again[number]
    assert status2 & CONFIRMED and not status2 & FAILED_THIS_CYCLE, f"{number:06X}: status {status2:02X}"
    assert list(map(str, speeds2)) == list(map(str, speeds)), "the freeze frame changed across the restart"
