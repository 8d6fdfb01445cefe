"""`absd run`'s UDS server (issue 19, item 3 in the daemon) against udsoncan on vcan0, during a
lockstep stop with the plant: the live DIDs are the loop's values, the FL sensor's fault is read
back as a confirmed DTC with its freeze frame, an ECUReset while the car moves is refused
(conditionsNotCorrect), a clear is persisted, and an ECUReset at standstill is answered, after
which absd hands the brakes back and exits 75 (EX_TEMPFAIL: Restart=on-failure starts it again).
And the actuator test (RoutineControl 0xF001) as a workshop runs it, on a car at standstill: refused
in the default session and while locked, three pulses on one wheel and on no other, then aborted
when the driver brakes; the commands are the ones the plant received. And the README's udsoncan
session ("Diagnostics"), taken from README.md and run as a user runs it, against the same.

    tests/with-vcan .venv/bin/python -m pytest -q tests/uds
"""

import subprocess
import threading
import time
import tomllib

import pytest

from tests.uds.test_uds import ABSD, IFACE, ROOT, SECRET, UdsTester, nrc, version  # noqa: F401 (skips without vcan0)

udsoncan = pytest.importorskip("udsoncan")
from udsoncan.services import DiagnosticSessionControl, ECUReset  # noqa: E402

from tests.plant import runner  # noqa: E402
from tests.plant.absd import DEFAULT_CONFIG, Absd  # noqa: E402
from tests.plant.car_dynamics import WHEELS  # noqa: E402
from tests.plant.scenario import load  # noqa: E402

T_FAULT, T_READ = 1.0, 1.5
FL_SENSOR = 0x5011  # C1011-xx: every DTC of wheel-speed sensor FL
CONFIRMED = 0x08


def test_absd_run_serves_live_data_dtcs_clear_and_reset(tmp_path):
    env = {"STATE_DIRECTORY": str(tmp_path), "ABSD__UDS__ENABLED": "true",
           "ABSD__UDS__PHYSICAL_REQUEST_ID": str(0x7E0), "ABSD__UDS__RESPONSE_ID": str(0x7E8)}
    d = Absd(DEFAULT_CONFIG, ABSD, trigger="frame", env=env)
    assert d.ready, d.log_text()[-2000:]
    radius = tomllib.loads(DEFAULT_CONFIG.read_text())["wheels"]["fr"]["radius_m"]
    tester = UdsTester()
    seen = {}
    try:
        with tester.client() as c:
            def hook(plant):
                if "live" in seen or plant.t < T_READ:
                    return
                # The loop's values at this step (its last wheel-speed frame is this state, a
                # step older at most) and the plant's, side by side.
                v = c.read_data_by_identifier([0xFD00, 0xFD01, 0xF195]).service_data.values
                seen["live"] = (v[0xFD00], v[0xFD01][0], v[0xF195])
                seen["plant_mm_s"] = [w * radius * 1000 for w in plant.veh.omega]
                seen["moving_reset"] = nrc(c.ecu_reset, ECUReset.ResetType.softReset)

            scn = load("wet_cobblestone")
            scn.faults.wheel_sna, scn.faults.wheel_sna_after_s = 0, T_FAULT  # FL becomes SNA
            res = runner.run(scn, "lockstep", daemon=True, on_step=hook)
            assert res.metrics["stopped"] and not res.metrics["daemon_silent"]
            wheels, v_ref, ver = seen["live"]
            assert ver == version()
            assert wheels[0] == 0x7FFFFFFF, f"FL is SNA: not available, not {wheels[0]}"
            for k, w in enumerate(WHEELS[1:], start=1):
                assert wheels[k] == pytest.approx(seen["plant_mm_s"][k], rel=0.01), w
            assert 0 < v_ref < 10_000, f"reference speed {v_ref} mm/s below the 10 m/s start"
            assert seen["moving_reset"] == 0x22, "ECUReset while the car moves must be refused"
            confirmed = [x.id for x in c.get_dtc_by_status_mask(CONFIRMED).service_data.dtcs]
            fl = [x for x in confirmed if x >> 8 == FL_SENSOR]
            assert fl, f"no confirmed FL DTC: {[hex(x) for x in confirmed]}"
            snap = c.get_dtc_snapshot_by_dtc_number(fl[0], record_number=1)
            assert snap.service_data.dtcs[0].id == fl[0]
            c.clear_dtc(0xFFFFFF)
            assert c.get_number_of_dtc_by_status_mask(CONFIRMED).service_data.dtc_count == 0
            # The car has stopped: the reset is answered, then absd hands back and exits.
            c.ecu_reset(ECUReset.ResetType.softReset)
        rc = d.proc.wait(timeout=10)
    finally:
        tester.close()
        d.stop(timeout=2.0)
    log = d.log_text()
    assert rc == 75, f"exit status {rc}\n{log[-2000:]}"
    assert "ECUReset from a UDS tester" in log
    # The clear reached the file before the exit: no DTC failed since it.
    out = subprocess.run([str(ABSD), "dtc", "--state-dir", str(tmp_path)], capture_output=True,
                         text=True, timeout=30, check=True).stdout
    assert " (0x5011" not in out, out


RID_ACTUATOR_TEST = 0xF001
TEST_BAR = 20.0  # [uds] actuator_test_bar's default


def test_the_actuator_test_pulses_one_wheel_at_standstill_and_the_pedal_aborts_it(tmp_path):
    key = tmp_path / "uds.key"
    key.write_text(SECRET.hex() + "\n")
    key.chmod(0o600)
    env = {"STATE_DIRECTORY": str(tmp_path), "ABSD__UDS__ENABLED": "true",
           "ABSD__UDS__PHYSICAL_REQUEST_ID": str(0x7E0), "ABSD__UDS__RESPONSE_ID": str(0x7E8),
           "ABSD__UDS__SECURITY_KEY_FILE": str(key)}
    d = Absd(DEFAULT_CONFIG, ABSD, trigger="frame", env=env)
    assert d.ready, d.log_text()[-2000:]
    tester = UdsTester()
    seen = {"cmds": [], "starts": {}}
    try:
        with tester.client() as c:
            def hook(plant):
                k = plant.k
                if plant.last_cmd is not None:
                    seen["cmds"].append((k, list(plant.last_cmd), list(plant.last_flags)))
                if k == 100:
                    # A new user's mistakes first: the default session, then locked.
                    seen["default"] = nrc(c.start_routine, RID_ACTUATOR_TEST, b"\x00")
                    c.change_session(DiagnosticSessionControl.Session.extendedDiagnosticSession)
                    seen["locked"] = nrc(c.start_routine, RID_ACTUATOR_TEST, b"\x00")
                    c.unlock_security_access(1)
                    seen["bad_wheel"] = nrc(c.start_routine, RID_ACTUATOR_TEST, b"\x04")
                    c.start_routine(RID_ACTUATOR_TEST, b"\x00")  # FL
                    seen["starts"]["fl"] = k
                elif k == 1800:
                    r = c.get_routine_result(RID_ACTUATOR_TEST).service_data.routine_status_record
                    seen["fl_result"] = bytes(r)
                    c.start_routine(RID_ACTUATOR_TEST, b"\x03")  # RR, until the driver brakes
                    seen["starts"]["rr"] = k
                elif k % 500 == 0:
                    c.tester_present()  # S3 is 5 s; a slow guest's lockstep runs longer

            scn = load("high_mu")
            scn.v0_mps, scn.preroll_s = 0.0, 2.4  # at standstill; the pedal at t = 0 (k 2400)
            res = runner.run(scn, "lockstep", daemon=True, on_step=hook)
            assert not res.metrics["daemon_silent"]
            rr_result = bytes(c.get_routine_result(RID_ACTUATOR_TEST).service_data.routine_status_record)
    finally:
        tester.close()
        d.stop(timeout=2.0)
    log = d.log_text()
    assert (seen["default"], seen["locked"], seen["bad_wheel"]) == (0x7F, 0x33, 0x31)
    # state 2 completed, no abort reason, wheel 0 (FL), 3 pulses
    assert seen["fl_result"] == bytes([2, 0, 0, 3]), seen["fl_result"].hex()
    # state 3 aborted, reason 4 (the driver brakes), wheel 3 (RR)
    assert rr_result[:3] == bytes([3, 4, 3]), rr_result.hex()
    # The commands the plant got (each step's is the answer to the step before).
    fl_on = [k for k, p, _ in seen["cmds"] if p[0] == TEST_BAR]
    assert len(fl_on) == 750, f"FL at {TEST_BAR} bar for {len(fl_on)} steps, not 3 x 250"
    assert fl_on[0] - seen["starts"]["fl"] <= 2 and fl_on[-1] - fl_on[0] == 1249
    for k, p, flags in seen["cmds"]:
        testing_rr = seen["starts"]["rr"] < k <= 2400
        assert p[1] == 0.0 and p[2] == 0.0, (k, p)
        assert p[3] in (0.0, TEST_BAR) if testing_rr else p[3] == 0.0, (k, p)
        assert flags[1] == 0 and flags[2] == 0, (k, flags)
    assert any(p[3] == TEST_BAR for k, p, _ in seen["cmds"]), "the RR test never pulsed"
    # The pedal comes at k 2400 (t = 0) mid-pulse, and the run ends there: the last two commands
    # the plant received answer k 2399 (pulsing) and k 2400 (the driver's 0 bar, no flag).
    (t1, p1, f1, _), (t2, p2, f2, mc2) = res.stats["last_commands"][-2:]
    assert (t1, p1[3], f1[3]) == (-0.001, TEST_BAR, 1), res.stats["last_commands"][-2:]
    assert (t2, p2[3], f2[3]) == (0.0, mc2, 0), res.stats["last_commands"][-2:]
    assert "UDS actuator test on fl completed (3 pulses)" in log, log[-3000:]
    assert "UDS actuator test on rr aborted" in log and "the driver brakes" in log, log[-3000:]


def readme_session() -> str:
    """The python block of README.md's "Diagnostics" section."""
    text = (ROOT / "README.md").read_text()
    section = text.split("\n## Diagnostics\n", 1)[1].split("\n## ", 1)[0]
    return section.split("```python\n", 1)[1].split("```", 1)[0]


def test_the_readme_session_runs_against_absd_run(tmp_path):
    key = tmp_path / "uds.key"
    key.write_text(SECRET.hex() + "\n")
    key.chmod(0o600)
    code = readme_session()
    for old, new in (('channel="can0"', f'channel="{IFACE}"'), ('"/etc/absd/uds.key"', repr(str(key)))):
        assert old in code, f"the README's session no longer has {old}"
        code = code.replace(old, new)
    env = {"STATE_DIRECTORY": str(tmp_path), "ABSD__UDS__ENABLED": "true",
           "ABSD__UDS__PHYSICAL_REQUEST_ID": str(0x7E0), "ABSD__UDS__RESPONSE_ID": str(0x7E8),
           "ABSD__UDS__SECURITY_KEY_FILE": str(key)}
    d = Absd(DEFAULT_CONFIG, ABSD, trigger="frame", env=env)
    assert d.ready, d.log_text()[-2000:]
    # The block runs as a script of its own, on a thread of this process (a new interpreter's
    # imports alone take tens of seconds in a TCG guest); only its print is caught.
    lines: list[str] = []
    failure: list[BaseException] = []

    def session():
        try:
            exec(compile(code, "README.md (Diagnostics)", "exec"),
                 {"__name__": "__main__", "print": lambda *a: lines.append(" ".join(map(str, a)))})
        except BaseException as e:  # noqa: BLE001 (re-raised below)
            failure.append(e)

    user = threading.Thread(target=session, daemon=True)
    fl = []
    try:
        def hook(plant):
            # A car standing at a workshop: the plant keeps about real time (the user's session
            # runs on the wall clock) and the run ends once the session has.
            if plant.k == 100:
                user.start()  # the car has stood for 0.1 s: absd has its values
            if plant.k < 100 or user.is_alive():
                time.sleep(0.001)
            elif plant.scn.t_max_s > 0:
                plant.scn.t_max_s = float("-inf")  # plant.done(): t > t_max_s, t < 0 in the preroll
            if plant.last_cmd is not None:
                fl.append(plant.last_cmd[0])

        scn = load("high_mu")
        scn.v0_mps, scn.preroll_s = 0.0, 120.0  # at standstill, at most 2 min (the script's)
        res = runner.run(scn, "lockstep", daemon=True, on_step=hook)
        assert res.stats["missed_steps"] == 0, "absd left steps unanswered"
        user.join(timeout=60)
    finally:
        d.stop(timeout=2.0)
    if failure:
        raise failure[0]
    assert not user.is_alive(), f"the README session did not end: {lines}"
    assert lines[0] == f"absd {version()}", lines
    assert not any(x.startswith("DTC ") for x in lines), f"a fresh memory has no confirmed DTC: {lines}"
    assert lines[-1] == "actuator test completed reason 0 pulses 3", lines
    assert fl.count(TEST_BAR) == 750, f"FL at {TEST_BAR} bar for {fl.count(TEST_BAR)} steps"
