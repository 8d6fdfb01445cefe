"""The plant loop: one 1 ms step at a time, in lockstep with absd or on the wall clock.

Why the split between ``Plant`` and the loops: everything that decides what goes on the bus and
what a received frame does lives in ``Plant`` (pure, no I/O), so unit tests drive it frame by
frame without a bus; ``run_lockstep`` / ``run_realtime`` only move frames between a python-can
bus and ``Plant`` and keep the waiting rules of tests/BUS-CONTRACT.md. Any python-can interface
works: socketcan on vcan0 in the e2e suite, ``virtual`` (in-process) in the unit tests.
"""

from __future__ import annotations

import math
import random
import time
from dataclasses import dataclass, field

from . import codec as cc
from .bus import frame_io
from .brakes import Brakes
from .driver import Driver
from .scenario import Scenario
from .vehicle import WHEELS, Vehicle

DT = 0.001
V_STOP = 0.05  # m/s: the stop has ended

STATUS_SIGNALS = ("ABS_MODE", "CNT_RX_REJECTED", "CNT_OVERRUN", "FLT_SHUTDOWN", "FLT_RX_REJECT",
                  "FLT_REF_SPEED", "FLT_DRIVER_DEMAND")
COLUMNS = (
    ["t", "X", "Y", "psi_deg", "u", "v", "r", "ax", "ay", "distance", "mc_bar", "sw_deg",
     "fallback", "cmd_age_ms"]
    + [f"{q}_{w}" for q in ("omega", "slip", "p", "p_cmd", "abs", "fz", "mu_true",
                            "mu_est", "slip_est", "state", "flt_wss") for w in WHEELS]
    + [s.lower() for s in STATUS_SIGNALS]
)


@dataclass
class RunResult:
    scenario: Scenario
    mode: str
    daemon: bool
    rows: list[tuple] = field(default_factory=list)
    columns: tuple = tuple(COLUMNS)
    stats: dict = field(default_factory=dict)  # counters of the bus side
    metrics: dict = field(default_factory=dict)  # filled by metrics.compute
    hold: str | float | None = None  # the Plant's hold mode (oracle / fixed slip runs)

    def column(self, name: str) -> list[float]:
        i = self.columns.index(name)
        return [r[i] for r in self.rows]


#: Plant brake modes without absd: "driver" (conventional braking through the hydraulics),
#: "oracle" (every wheel held at the peak slip of the surface under it, actuator bypassed) or a
#: number (every wheel held at that slip, actuator bypassed: the fixed-slip reference runs).
BRAKE_MODES = ("driver", "oracle")


class Plant:
    """Vehicle + brakes + driver + sensors for one scenario, advanced one step at a time.

    hold: None (the brakes follow absd's commands or the driver through the hydraulics),
    "oracle" or a slip value: the actuator is bypassed and every wheel gets, each substep, the
    torque that holds it at the peak slip of its surface (or at the given slip), never more than
    the driver's torque (master-cylinder pressure times the wheel's brake gain, no lag).
    """

    def __init__(self, scn: Scenario, codec: cc.Codec | None = None, hold: str | float | None = None):
        if hold is not None and hold != "oracle" and not (isinstance(hold, float) and 0.0 < hold <= 1.0):
            raise ValueError(f"hold must be None, 'oracle' or a slip in (0, 1], not {hold!r}")
        self.hold = hold
        self.scn = scn
        self.codec = codec or cc.Codec()
        self.veh = Vehicle(scn.vehicle, scn.road, scn.v0_mps)
        self.brakes = Brakes(scn.brakes)
        self.driver = Driver(scn.driver, scn.vehicle.steering_ratio)
        self.rng = random.Random(scn.seed)
        self.k = 0
        self.k0 = round(scn.preroll_s / DT)  # step index of brake onset
        f = scn.faults
        at = lambda s: None if s is None else self.k0 + round(s / DT)  # noqa: E731
        self.k_sna = at(f.wheel_sna_after_s) if f.wheel_sna is not None else None
        self.k_stop = at(f.sensors_stop_after_s)
        self.k_crc = at(f.crc_corrupt_after_s)
        self.steer = 0.0
        self.last_cmd: list[float] | None = None
        self.last_flags = [0, 0, 0, 0]
        self.status = {}  # latest decoded value of every status signal
        self.rows: list[tuple] = []
        self.crc_corrupted = 0
        self.st = dict(commands=0, commands_rejected=0, status_frames=0, status_rejected=0,
                       missed_steps=0, first_miss_t=None, sensor_frames_sent=0, cmd_times=[],
                       last_commands=[])

    @property
    def t(self) -> float:
        """Plant time since brake onset (negative during the preroll)."""
        return (self.k - self.k0) * DT

    def done(self) -> bool:
        t = self.t
        return t > self.scn.t_max_s or (t > 0.0 and self.veh.speed() < V_STOP)

    def sensor_frames(self, slow: bool | None = None) -> list[tuple[int, bytes]]:
        """Frames to send before step k: VEHICLE_MOTION and DRIVER_BRAKE first when slow
        (default: every 10th step), then WHEEL_SPEEDS."""
        t, f, c, v = self.t, self.scn.faults, self.codec, self.veh
        if self.k_stop is not None and self.k >= self.k_stop:
            return []
        out = []
        if slow if slow is not None else self.k % 10 == 0:
            corrupt = (self.k_crc is not None and self.k >= self.k_crc
                       and self.crc_corrupted < f.crc_corrupt_count)
            cm = corrupt and f.crc_corrupt_message == "VEHICLE_MOTION"
            cd = corrupt and f.crc_corrupt_message == "DRIVER_BRAKE"
            if corrupt:
                self.crc_corrupted += 1
            out.append((cc.ID_VEHICLE_MOTION, c.vehicle_motion(max(v.u, 0.0), v.ax, v.ay, v.r, cm)))
            out.append((cc.ID_DRIVER_BRAKE, c.driver_brake(self.driver.master_cylinder(t), self.driver.pedal(t), cd)))
        om = v.omega
        if self.scn.noise_radps > 0.0:
            g, s = self.rng.gauss, self.scn.noise_radps
            om = [w + g(0.0, s) for w in om]
        sna = tuple(f.wheel_sna == i and self.k >= self.k_sna for i in range(4))
        out.append((cc.ID_WHEEL_SPEEDS, c.wheel_speeds(om, sna)))
        self.st["sensor_frames_sent"] += len(out)
        return out

    def on_frame(self, frame_id: int, data: bytes, timestamp: float | None = None) -> bool:
        """Handle one received frame; True if it was a BRAKE_PRESSURE_CMD (valid or not)."""
        if frame_id == cc.ID_BRAKE_CMD:
            d = self.codec.decode_command(bytes(data))
            if d is None:
                self.st["commands_rejected"] += 1
            else:
                p, flags, _ = d
                self.brakes.on_command(p)
                self.last_cmd, self.last_flags = p, flags
                self.st["commands"] += 1
                if timestamp is not None:
                    self.st["cmd_times"].append(timestamp)
                lc = self.st["last_commands"]
                lc.append((round(self.t, 4), p, flags, self.driver.master_cylinder(self.t)))
                if len(lc) > 20:
                    del lc[0]
            return True
        if frame_id == cc.ID_ABS_STATUS:
            d = self.codec.decode_status(bytes(data))
            if d is None:
                self.st["status_rejected"] += 1
            else:
                self.st["status_frames"] += 1
                self.status.update(d)
        return False

    def miss(self) -> None:
        self.st["missed_steps"] += 1
        if self.st["first_miss_t"] is None:
            self.st["first_miss_t"] = round(self.t, 4)

    def advance(self) -> None:
        """Integrate one step with the current command state and record a trace row."""
        t = self.t
        v, dr = self.veh, self.driver
        mc = dr.master_cylinder(t)
        self.steer = dr.steer(v.Y, v.psi, v.u, v.r, DT)
        age = self.brakes.since_valid_s
        if self.hold is None:
            pr = self.brakes.step(mc, DT)
            v.step(pr, self.steer, t, DT)
        else:
            gains = self.scn.vehicle.brake_gains()
            v.step(None, self.steer, t, DT, hold=(None if self.hold == "oracle" else self.hold,
                                                  [g * mc for g in gains]))
            pr = [tb / g for tb, g in zip(v.tb, gains)]  # equivalent pressure, for the trace
        st = self.status
        cmd = self.last_cmd or (0.0, 0.0, 0.0, 0.0)
        row = [t + DT, v.X, v.Y, math.degrees(v.psi), v.u, v.v, v.r, v.ax, v.ay, v.distance, mc,
               dr.sw_deg, int(self.brakes.fallback), age * 1000.0 if age != math.inf else -1.0]
        row += v.omega
        row += v.slip
        row += pr
        row += cmd
        row += self.last_flags
        row += v.fz
        row += v.mu_true
        for pre in ("MU_EST_", "SLIP_", "WHL_STATE_", "FLT_WSS_"):
            row += [st.get(pre + w, math.nan) for w in WHEELS]
        row += [st.get(s, math.nan) for s in STATUS_SIGNALS]
        self.rows.append(tuple(row))
        self.k += 1


def _result(plant: Plant, mode: str, daemon: bool) -> RunResult:
    from . import metrics

    res = RunResult(plant.scn, mode, daemon, plant.rows, stats=plant.st, hold=plant.hold)
    res.stats["crc_corrupted_sent"] = plant.crc_corrupted
    metrics.compute(res)
    return res


def run_lockstep(scn: Scenario, bus, daemon: bool = True, on_step=None,
                 wait_first_s: float = 0.5, wait_after_miss_s: float = 0.005,
                 hold: str | float | None = None) -> RunResult:
    """Lockstep (tests/BUS-CONTRACT.md): send sensors, wait for one command, integrate, repeat.

    The plant counts the WHEEL_SPEEDS frames it sent and the command frames it received (valid
    or not) and waits until the two agree, so a late answer is never taken for the next step's:
    after a timeout it forgives the missing answer (counts a miss) and waits only
    wait_after_miss_s per step until absd answers again, then the full wait_first_s again.
    bus may be None with daemon=False (a pure run with no frames at all). on_step(plant) is
    called before every step (fault tests use it to signal absd at a chosen plant time).
    hold: see Plant (the oracle and fixed-slip runs; only without absd).
    """
    if hold is not None and daemon:
        raise ValueError("a hold mode (oracle, fixed slip) bypasses the actuator: daemon=False")
    plant = Plant(scn, hold=hold)
    io = frame_io(bus) if bus is not None else None
    st = plant.st
    expected = 0
    short = False
    while not plant.done():
        if on_step is not None:
            on_step(plant)
        sent_ws = False
        if io is not None:
            for fid, data in plant.sensor_frames():
                io.send(fid, data)
                sent_ws = sent_ws or fid == cc.ID_WHEEL_SPEEDS
        if daemon:
            expected += sent_ws
            before = st["commands"] + st["commands_rejected"]
            deadline = time.monotonic() + (wait_after_miss_s if short or not sent_ws else wait_first_s)
            while not sent_ws or st["commands"] + st["commands_rejected"] < expected:
                rem = deadline - time.monotonic()
                if rem <= 0:
                    break
                msg = io.recv(rem)
                if msg is None:
                    break
                plant.on_frame(*msg)
            got = st["commands"] + st["commands_rejected"]
            expected = min(expected, got)  # forgive an answer that did not come
            short = got == before
            if short:
                plant.miss()
        elif io is not None:  # without absd: conventional braking, commands are not applied
            while (msg := io.recv(0)) is not None:
                if msg[0] == cc.ID_BRAKE_CMD:
                    st["ignored_commands"] = st.get("ignored_commands", 0) + 1
                else:
                    plant.on_frame(*msg)
        plant.advance()
    if io is not None and daemon:  # status pages sent after the last command
        end = time.monotonic() + 0.02
        while (msg := io.recv(max(0.0, end - time.monotonic()))) is not None:
            plant.on_frame(*msg)
    return _result(plant, "lockstep", daemon)


def run_realtime(scn: Scenario, bus, daemon: bool = True, on_step=None) -> RunResult:
    """Realtime: sensor frames on a wall-clock 1 ms schedule, latest valid command applied.

    If Python cannot hold 1 kHz (in a TCG guest it cannot), plant time stretches behind wall
    time rather than skipping steps, and the 10 ms frames go out by wall time (whenever 10 ms
    have passed since the last ones) so that absd's wall-clock freshness checks of the driver's
    demand still pass; use this mode for liveness, not control quality.
    """
    plant = Plant(scn)
    io = frame_io(bus)  # receive timestamps are read times; the e2e suite times absd with candump
    nxt = time.monotonic()
    last_slow = -1.0
    while not plant.done():
        if on_step is not None:
            on_step(plant)
        now = time.monotonic()
        slow = now - last_slow >= 0.010 - 1e-4
        if slow:
            last_slow = now
        for fid, data in plant.sensor_frames(slow):
            io.send(fid, data)
        before = plant.st["commands"] + plant.st["commands_rejected"]
        nxt += DT
        drained = 0
        while drained < 64:  # bounded: absd's frames must not starve the 1 ms schedule
            rem = nxt - time.monotonic()
            msg = io.recv(rem if rem > 0 else 0.0)
            if msg is None:
                break
            if daemon or msg[0] != cc.ID_BRAKE_CMD:
                plant.on_frame(*msg)
            if rem <= 0:
                drained += 1
        if (daemon and plant.st["commands"] + plant.st["commands_rejected"] == before
                and plant.brakes.since_valid_s > scn.brakes.fallback_after_s):
            plant.miss()  # realtime: a miss is a command gap longer than the fallback window
        plant.advance()
        if time.monotonic() - nxt > 0.05:
            nxt = time.monotonic()  # fell behind: do not try to catch up in a burst
    return _result(plant, "realtime", daemon)


def open_bus(interface: str = "socketcan", channel: str = "vcan0"):
    """A python-can bus that receives only absd's frames (kernel filters on socketcan)."""
    import can

    filters = [{"can_id": cc.ID_BRAKE_CMD, "can_mask": 0x7FF, "extended": False},
               {"can_id": cc.ID_ABS_STATUS, "can_mask": 0x7FF, "extended": False}]
    return can.Bus(interface=interface, channel=channel, can_filters=filters,
                   receive_own_messages=False)


def run(scn: Scenario, mode: str = "lockstep", interface: str = "socketcan", channel: str = "vcan0",
        daemon: bool = True, on_step=None, bus=None) -> RunResult:
    """Open a bus (unless given), run the scenario in the mode, close the bus."""
    if mode not in ("lockstep", "realtime"):
        raise ValueError(f"unknown mode {mode!r} (lockstep, realtime)")
    own = bus is None
    if own:
        bus = open_bus(interface, channel)
    try:
        if mode == "lockstep":
            return run_lockstep(scn, bus, daemon, on_step)
        return run_realtime(scn, bus, daemon, on_step)
    finally:
        if own:
            bus.shutdown()


def run_oracle(scn: Scenario, slip: float | None = None) -> RunResult:
    """The oracle (slip None: every wheel at its surface's peak slip) or a fixed-slip run; no bus."""
    return run_lockstep(scn, None, daemon=False, hold="oracle" if slip is None else float(slip))
