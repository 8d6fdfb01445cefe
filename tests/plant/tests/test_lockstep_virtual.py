"""The bus side against the Python stand-in on python-can's in-process virtual interface."""

import itertools
import math

import can
import cantools
import pytest

from tests.plant import codec as cc
from tests.plant import runner
from tests.plant.scenario import load
from tests.plant.standin import StandIn

_chan = itertools.count()


@pytest.fixture
def buses():
    ch = f"plant-test-{next(_chan)}"
    opened = []

    def make():
        b = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
        opened.append(b)
        return b

    yield make
    for b in opened:
        b.shutdown()


def _with_standin(buses, scn, wait_after_miss_s=0.005, **kw):
    sd = StandIn(buses(), **kw)
    sd.start()
    try:
        return runner.run_lockstep(scn, buses(), daemon=True, wait_after_miss_s=wait_after_miss_s), sd
    finally:
        sd.stop()


def test_pass_through_matches_no_daemon(buses):
    scn = load("wet_cobblestone")
    scn.driver.ramp_s = 0.0  # driver pressure constant: the stand-in's command equals it exactly
    res, sd = _with_standin(buses, scn)
    ref = runner.run_lockstep(scn, None, daemon=False)
    assert res.metrics["stop_distance_m"] == pytest.approx(ref.metrics["stop_distance_m"], abs=1e-9)
    assert res.metrics["daemon_silent"] is False
    assert res.metrics["commands"] == len(res.rows) == sd.steps
    assert res.metrics["commands_rejected"] == 0
    assert res.metrics["status_frames"] == 3 * math.ceil(len(res.rows) / 10)
    assert res.metrics["status_rejected"] == 0


def test_frame_order_and_sensor_values(buses):
    scn = load("high_mu")
    scn.t_max_s = 0.0
    mon = buses()
    runner.run_lockstep(scn, buses(), daemon=False)  # preroll only: 100 steps
    got = []
    while (m := mon.recv(0)) is not None:
        got.append(m)
    ids = [m.arbitration_id for m in got]
    expect = []
    for k in range(101):
        expect += ([0xB0, 0xC0] if k % 10 == 0 else []) + [0xA0]
    assert ids == expect
    db = cantools.database.load_file(str(cc.DBC_PATH))
    ws = [db.decode_message(0xA0, m.data) for m in got if m.arbitration_id == 0xA0]
    assert [w["WHL_SPD_ALIVE"] for w in ws[:18]] == [k % 16 for k in range(18)]
    assert ws[0]["WHL_SPD_FL"] == pytest.approx(round(100 / 3.6 / 0.31 / 0.01) * 0.01)
    vm = db.decode_message(0xB0, got[0].data)
    assert vm["VEH_SPD_REF"] == pytest.approx(100 / 3.6, abs=0.001)
    drv = db.decode_message(0xC0, got[1].data, decode_choices=False)
    assert drv["DRV_MC_PRESSURE"] == 0.0 and drv["DRV_BRAKE_PEDAL"] == 0


def test_silent_daemon_detected_and_fallback(buses):
    scn = load("wet_cobblestone")
    res, _ = _with_standin(buses, scn, silent_after=150, wait_after_miss_s=0.0005)  # 150 answers, then none
    m = res.metrics
    assert m["daemon_silent"] is True
    assert m["commands"] == 150
    assert m["first_miss_t_s"] == pytest.approx(150 * 0.001 - 0.1)  # step 151, t = 0.05 s
    fb = res.column("fallback")
    first = fb.index(1, 1)  # index 0 is before any command
    assert first == 150 + 20  # command of step 150 valid for 20 ms, then the driver
    assert m["stopped"] is True


def test_bad_commands_count_as_none(buses):
    scn = load("wet_cobblestone")
    scn.t_max_s = 0.3
    res, _ = _with_standin(buses, scn, corrupt_every=7, repeat_counter_at=52)
    m = res.metrics
    n = len(res.rows)
    assert m["commands_rejected"] == n // 7 + 1  # every 7th CRC broken, one repeated counter
    assert m["commands"] == n - m["commands_rejected"]
    assert m["daemon_silent"] is False  # a bad command is an answer, just not a valid one
    assert max(res.column("fallback")[1:]) == 0  # isolated losses stay inside the 20 ms window


def test_sensor_faults_on_the_wire(buses):
    scn = load("wet_cobblestone")
    scn.faults.wheel_sna, scn.faults.wheel_sna_after_s = 1, 0.05
    scn.faults.sensors_stop_after_s = 0.2
    scn.faults.crc_corrupt_after_s, scn.faults.crc_corrupt_count = 0.0, 3
    mon = buses()
    runner.run_lockstep(scn, buses(), daemon=False)
    c = cc.Codec()
    db = c.db
    frames = []
    while (m := mon.recv(0)) is not None:
        frames.append(m)
    ws = [db.decode_message(0xA0, m.data, decode_choices=False) for m in frames if m.arbitration_id == 0xA0]
    assert len(ws) == 300  # 100 preroll + 200 steps until the sensors stop at t = 0.2 s
    assert all(w["WHL_SPD_FR"] == pytest.approx(327.67) for w in ws[150:])
    assert all(w["WHL_SPD_FR"] != pytest.approx(327.67) for w in ws[:150])
    bad = [m for m in frames if m.arbitration_id == 0xB0 and not c.crc_ok(0xB0, bytes(m.data))]
    assert len(bad) == 3
    good_c0 = [m for m in frames if m.arbitration_id == 0xC0 and c.crc_ok(0xC0, bytes(m.data))]
    assert len(good_c0) == 30


def test_realtime_smoke(buses):
    scn = load("wet_cobblestone")
    scn.t_max_s = 0.2
    sd = StandIn(buses())
    sd.start()
    try:
        res = runner.run_realtime(scn, buses(), daemon=True)
    finally:
        sd.stop()
    m = res.metrics
    assert m["commands"] >= len(res.rows) // 2
    assert m["cmd_mean_period_ms"] > 0.0 and m["cmd_max_gap_ms"] >= m["cmd_mean_period_ms"]


def test_realtime_drops_what_absd_sent_before_the_stop(buses):
    """absd runs before the plant's first frame: its earlier frames answer nothing and are dropped
    before the stop starts (drained in the first passes, they delayed the second WHEEL_SPEEDS)."""
    scn = load("wet_cobblestone")
    scn.t_max_s = 0.05
    absd_side, plant_bus = buses(), buses()
    for _ in range(300):
        absd_side.send(can.Message(arbitration_id=cc.ID_BRAKE_CMD, data=bytes(8), is_extended_id=False))
    res = runner.run_realtime(scn, plant_bus, daemon=True)
    assert res.stats["stale_frames_dropped"] == 300
    # none of them reached the plant: neither as a command nor as a rejected one
    assert res.stats["commands"] == 0 and res.stats["commands_rejected"] == 0


def test_the_plant_skips_a_controllers_error_frames(buses):
    """An error frame's class bits sit where an identifier would: CAN_ERR_RESTARTED is 0x100, the
    command's id. The plant's frame I/O must skip error frames (a real port sends them to every
    socket that asks, and python-can asks by default), not decode one as a command."""
    from tests.plant.bus import frame_io

    tx, rx = buses(), buses()
    io = frame_io(rx)
    tx.send(can.Message(arbitration_id=0x100, data=bytes(8), is_error_frame=True, is_extended_id=False))
    tx.send(can.Message(arbitration_id=cc.ID_BRAKE_CMD, data=bytes([1, 2, 3, 4, 5, 6, 7, 8]),
                        is_extended_id=False))
    fid, data, _ = io.recv(1.0)
    assert (fid, data) == (cc.ID_BRAKE_CMD, bytes([1, 2, 3, 4, 5, 6, 7, 8]))
    tx.send(can.Message(arbitration_id=0x040, data=bytes(8), is_error_frame=True, is_extended_id=False))
    assert io.recv(0.05) is None
