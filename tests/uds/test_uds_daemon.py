"""`absd run`'s UDS server (issue 19, item 3 in the daemon) against udsoncan on vcan0, during a
lockstep stop with the plant: the live DIDs are the loop's values, the FL sensor's fault is read
back as a confirmed DTC with its freeze frame, an ECUReset while the car moves is refused
(conditionsNotCorrect), a clear is persisted, and an ECUReset at standstill is answered, after
which absd hands the brakes back and exits 75 (EX_TEMPFAIL: Restart=on-failure starts it again).

    tests/with-vcan .venv/bin/python -m pytest -q tests/uds
"""

import subprocess
import tomllib

import pytest

from tests.uds.test_uds import ABSD, UdsTester, nrc, version  # noqa: F401 (skips without vcan0)

udsoncan = pytest.importorskip("udsoncan")
from udsoncan.services import ECUReset  # noqa: E402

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
