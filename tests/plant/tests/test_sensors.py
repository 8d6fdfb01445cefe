"""The wheel-speed sensors (tests/plant/sensors.py): tone-ring edges, pitch errors, hold, decay,
dropout, and the frame rate; every expected value derived here from the ring's geometry."""

import math
import random

import can
import cantools
import pytest

from tests.plant import codec as cc
from tests.plant import runner
from tests.plant.scenario import ScenarioError, load, parse
from tests.plant.sensors import SensorParams, ToneRing, pitch_pattern

N = 48
NOMINAL = 2.0 * math.pi / N
H = 0.0005  # the plant's substep


def ring(omega0=50.0, rms=0.0, seed=1, dropout_s=0.060):
    return ToneRing(pitch_pattern(N, rms, random.Random(seed)), dropout_s, omega0, 0.0)


def run_const(r, omega, t_end, t0=0.0):
    """Advance r at constant speed from t0 to t_end in plant substeps; returns the end time."""
    n = round((t_end - t0) / H)
    for i in range(n):
        r.advance(t0 + (i + 1) * H, H, omega, omega)
    return t0 + n * H


def edge_readings(r, omega, n_edges):
    """The reading right after each of the next n_edges edges at constant speed."""
    out, t = [], 0.0
    while len(out) < n_edges:
        before = r.edges
        r.advance(t + H, H, omega, omega)
        t += H
        if r.edges > before:
            assert r.edges == before + 1  # one edge per substep at this speed
            out.append(r.value(r.t_edge))
    return out


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_pitch_pattern_closes_the_ring_with_exactly_the_stated_rms(seed):
    p = pitch_pattern(N, 0.003, random.Random(seed))
    e = [x / NOMINAL - 1.0 for x in p]
    assert sum(p) == pytest.approx(2.0 * math.pi, abs=1e-12)
    assert sum(e) / N == pytest.approx(0.0, abs=1e-15)
    assert math.sqrt(sum(x * x for x in e) / N) == pytest.approx(0.003, rel=1e-12)
    assert p == pitch_pattern(N, 0.003, random.Random(seed))  # fixed per seed
    assert p != pitch_pattern(N, 0.003, random.Random(seed + 100))
    assert pitch_pattern(N, 0.0, random.Random(seed)) == pytest.approx([NOMINAL] * N)


def test_edges_at_constant_speed_come_every_pitch_and_read_the_speed():
    omega = 50.0
    r = ring(omega)
    assert r.value(0.0) == pytest.approx(omega)  # a rolling car has a reading from the start
    t = run_const(r, omega, 0.1)
    n = math.floor(omega * t / NOMINAL + 1e-9)
    assert r.edges == n
    assert r.t_edge == pytest.approx(n * NOMINAL / omega, abs=1e-12)
    assert r.value(t) == pytest.approx(omega, rel=1e-9)


def test_edge_time_inside_the_substep_under_constant_deceleration():
    """w(t) = w0 - a t: the n-th edge is the root of w0 t - a t^2 / 2 = n pitch."""
    w0, a = 60.0, 150.0
    r = ring(w0)
    got, t = [], 0.0
    while t < 0.3:
        before = r.edges
        r.advance(t + H, H, w0 - a * t, w0 - a * (t + H))
        t += H
        if r.edges > before:
            got.append((r.t_edge, r.value(r.t_edge)))
    want = [(w0 - math.sqrt(w0 * w0 - 2.0 * a * n * NOMINAL)) / a for n in range(1, len(got) + 1)]
    assert len(got) > 80  # 11.25 rad in 0.3 s: 85 edges
    assert [g for g, _ in got] == pytest.approx(want, abs=1e-12)
    periods = [b - a_ for a_, b in zip([0.0] + want, want)]
    assert [v for _, v in got] == pytest.approx([NOMINAL / p for p in periods], rel=1e-9)


def test_readings_carry_the_tooth_pattern_every_revolution():
    omega, rms = 40.0, 0.003
    r = ring(omega, rms, seed=7)
    got = edge_readings(r, omega, 2 * N)
    # the edge that ends tooth j gives omega x nominal / pitch_j; tooth 0 passes first
    want = [omega * NOMINAL / p for p in r.pitch]
    assert got[:N] == pytest.approx(want, rel=1e-9)
    assert got[N:] == pytest.approx(got[:N], rel=1e-9)  # the same pattern every revolution
    rel = [g / omega - 1.0 for g in got[:N]]
    # reading/omega - 1 = -e / (1 + e) with RMS(e) = rms, and |e| <= sqrt(N) rms for any pattern
    # of that RMS: so RMS(reading error) = rms within a factor 1 / (1 -+ sqrt(N) rms)
    emax = math.sqrt(N) * rms
    assert math.sqrt(sum(x * x for x in rel) / N) == pytest.approx(rms, rel=emax / (1.0 - emax))


def test_hold_then_decay_then_dropout_when_the_wheel_locks():
    omega = 20.0
    r = ring(omega)
    t_lock = run_const(r, omega, 0.05)
    for i in range(400):  # locked for 0.2 s
        r.advance(t_lock + (i + 1) * H, H, 0.0, 0.0)
    te, period = r.t_edge, NOMINAL / omega
    assert te <= t_lock and r.period == pytest.approx(period, rel=1e-9)
    ts = [te + k * 0.0005 for k in range(1, 200)]
    held = [t for t in ts if t - te <= period]
    decaying = [t for t in ts if period < t - te <= 0.060]
    dropped = [t for t in ts if t - te > 0.060]
    assert held and decaying and dropped
    assert all(r.value(t) == pytest.approx(omega, rel=1e-9) for t in held)
    vals = [r.value(t) for t in decaying]
    assert vals == pytest.approx([NOMINAL / (t - te) for t in decaying], rel=1e-12)
    assert all(b < a < omega for a, b in zip(vals, vals[1:]))  # an upper bound that falls
    assert all(r.value(t) == 0.0 for t in dropped)


def test_below_the_minimum_edge_rate_the_sensor_reads_zero_even_at_an_edge():
    slow = NOMINAL / 0.080  # an edge every 80 ms: below one per 60 ms
    r = ring(slow)
    run_const(r, slow, 0.5)
    assert r.edges >= 5 and r.value(r.t_edge) == 0.0
    ok = NOMINAL / 0.050  # every 50 ms: still a reading
    r = ring(ok)
    run_const(r, ok, 0.5)
    assert r.value(r.t_edge) == pytest.approx(ok, rel=1e-9)


def test_sensor_table_parses_and_rejects_what_no_sensor_does():
    base = 'v0_mps = 10.0\n[road]\nsurface = "snow"\n[sensors]\n'
    s = parse(base + 'model = "tone_ring"\nrate_hz = 100\nteeth = 60\n', "x.toml")
    assert (s.sensor.model, s.sensor.rate_hz, s.sensor.teeth, s.sensor.every_steps) == ("tone_ring", 100, 60, 10)
    assert parse(base, "x.toml").sensor == SensorParams()
    for bad, match in (("rate_hz = 300\n", r"x.toml: \[sensors\].rate_hz: 300"),
                       ('model = "hall"\n', r"\[sensors\].model"),
                       ("teeth = 2\n", r"\[sensors\].teeth"),
                       ('model = "tone_ring"\nnoise_radps = 0.1\n', "only the ideal sensor"),
                       ("tooth = 48\n", "unknown key 'tooth'")):
        with pytest.raises(ScenarioError, match=match):
            parse(base + bad, "x.toml")


def run_on_the_wire(scn):
    """A no-ABS run whose frames go out on a virtual bus; (result, frames seen on the bus)."""
    ch = f"sensors-{id(scn)}"
    mon = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    tx = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    try:
        res = runner.run_lockstep(scn, tx, daemon=False)
        got = []
        while (m := mon.recv(0)) is not None:
            got.append(m)
    finally:
        mon.shutdown()
        tx.shutdown()
    return res, got


@pytest.mark.parametrize("rate, every", [(100, 10), (50, 20)])
def test_wheel_speeds_at_the_car_rate_carry_the_latest_reading(rate, every):
    scn = load("high_mu")
    scn.t_max_s = 0.1
    scn.sensor = SensorParams(rate_hz=rate)
    res, got = run_on_the_wire(scn)
    steps = len(res.rows)
    expect = []
    for k in range(steps):
        expect += ([0xB0, 0xC0] if k % 10 == 0 else []) + ([0xA0] if k % every == 0 else [])
    assert [m.arbitration_id for m in got] == expect
    db = cantools.database.load_file(str(cc.DBC_PATH))
    sent = [db.decode_message(0xA0, m.data)["WHL_SPD_FL"] for m in got if m.arbitration_id == 0xA0]
    wss, omega = res.column("wss_FL"), res.column("omega_FL")
    for j, v in enumerate(sent):
        k = j * every  # the trace row of step k holds what step k sent, until the next frame
        assert v == pytest.approx(round(wss[k] / 0.01) * 0.01, abs=1e-9)
        assert wss[k:k + every] == [wss[k]] * len(wss[k:k + every])
        assert wss[k] == (omega[k - 1] if k else scn.v0_mps / scn.vehicle.wheel_radius_m)


def test_tone_ring_in_the_plant_reads_the_rolling_wheel_and_drops_out_when_it_locks():
    scn = load("ice")  # no ABS on ice: the wheels lock
    scn.sensor = SensorParams(model="tone_ring")
    res, _ = run_on_the_wire(scn)
    t, om, wss = res.column("t"), res.column("omega_FL"), res.column("wss_FL")
    steady = [w / o - 1.0 for ti, w, o in zip(t, wss, om) if ti < -0.01]
    emax = math.sqrt(N) * 0.003  # no tooth of a ring with that RMS is further off (see above)
    assert 0.0 < max(abs(x) for x in steady) <= emax / (1.0 - emax)  # the pitch errors, no more
    lock = next(i for i, o in enumerate(om) if o == 0.0)
    assert all(w == 0.0 for ti, w in zip(t, wss) if ti >= t[lock] + 0.060 + 0.001)
    assert wss[lock - 1] > 0.0


def _frames_over(scn, steps):
    """(step, frame id) of every frame the plant sends over `steps` steps from brake onset."""
    p = runner.Plant(scn)
    p.k = p.k0
    out = []
    for _ in range(steps):
        out += [(p.k - p.k0, fid) for fid, _ in p.sensor_frames()]
        p.k += 1
    return p, out


def test_frame_loss_drops_that_share_of_every_input_message_and_the_counters_move_on():
    scn = load("high_mu")
    scn.faults.loss = 0.05
    p, out = _frames_over(scn, 4000)
    _, full = _frames_over(load("high_mu"), 4000)
    assert len(full) == 4000 + 2 * 400 and p.st["frames_lost"] == len(full) - len(out)
    for fid in (cc.ID_WHEEL_SPEEDS, cc.ID_VEHICLE_MOTION, cc.ID_DRIVER_BRAKE):
        n, m = sum(f == fid for _, f in full), sum(f == fid for _, f in out)
        assert 0.03 < 1 - m / n < 0.07, f"{fid:#x}: {1 - m / n:.3f} lost"
    # a lost frame still used its counter value: the next one skips it, as on a real bus
    p = runner.Plant(load("high_mu"))
    p.scn.faults.loss, p.k = 1.0, p.k0
    assert p.sensor_frames() == []
    p.scn.faults.loss = 0.0
    p.k += 1
    (fid, data), = p.sensor_frames()
    q = runner.Plant(load("high_mu"))
    q.k = q.k0 + 1
    q.sensor_frames()  # step 0's frames built...
    q.k = q.k0 + 1
    assert (fid, data) == q.sensor_frames()[-1]  # ...so step 1's frame is the same bytes


def test_a_stall_holds_every_frame_back_then_sends_them_at_once_in_order():
    scn = load("high_mu")
    scn.faults.stall_after_s, scn.faults.stall_ms = 0.1, 50.0
    p, out = _frames_over(scn, 300)
    _, full = _frames_over(load("high_mu"), 300)
    assert [f for _, f in out] == [f for _, f in full], "frames lost or reordered by the stall"
    at = [k for k, _ in out]
    assert not any(100 <= k < 150 for k in at)
    # the 50 held WHEEL_SPEEDS and 5 x 2 slow ones, then step 150's own three (a 10 ms step)
    assert at.count(150) == 50 + 2 * 5 + 3
    assert p.st["frames_stalled"] == 60
    with pytest.raises(ScenarioError, match="stall"):
        parse("v0_mps = 10.0\n[road]\nkind = 'uniform'\nsurface = 'dry_asphalt'\n[faults]\nstall = {after_s = 1.0}\n", "t")
