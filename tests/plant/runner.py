"""The plant loop: one 1 ms step at a time, in lockstep with absd or on the wall clock.

Why the split between ``Plant`` and the loops: everything that decides what goes on the bus and
what a received frame does lives in ``Plant`` (pure, no I/O), so unit tests drive it frame by
frame without a bus; ``run_lockstep`` / ``run_realtime`` only move frames between a python-can
bus and ``Plant`` and keep the waiting rules of tests/BUS-CONTRACT.md. Any python-can interface
works: socketcan on vcan0 in the e2e suite, ``virtual`` (in-process) in the unit tests.
"""

from __future__ import annotations

import gc
import math
import random
import time
from dataclasses import dataclass, field

from . import codec as cc
from .bus import frame_io
from .brakes import Brakes
from .driver import Driver
from .scenario import Scenario
from .sensors import WheelSensors
from .car_dynamics import WHEELS, Vehicle

DT = 0.001
V_STOP = 0.05  # m/s: the stop has ended

STATUS_SIGNALS = ("ABS_MODE", "CNT_RX_REJECTED", "CNT_OVERRUN", "FLT_SHUTDOWN", "FLT_RX_REJECT",
                  "FLT_REF_SPEED", "FLT_DRIVER_DEMAND", "FLT_BUS")
COLUMNS = (
    ["t", "X", "Y", "psi_deg", "u", "v", "r", "ax", "ay", "distance", "mc_bar", "sw_deg",
     "fallback", "cmd_age_ms"]
    + [f"{q}_{w}" for q in ("omega", "slip", "p", "p_cmd", "abs", "fz", "mu_true", "mu_peak",
                            "wss", "wss_fault", "mu_est", "slip_est", "state", "flt_wss",
                            "gain_est") for w in WHEELS]
    + [s.lower() for s in STATUS_SIGNALS]
)
#: Per-wheel status signals in the trace (columns mu_est, slip_est, state, flt_wss, gain_est);
#: GAIN_EST_* is ABS_STATUS page 3 (NaN while absd does not send it).
STATUS_WHEEL_PREFIXES = ("MU_EST_", "SLIP_", "WHL_STATE_", "FLT_WSS_", "GAIN_EST_")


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
    the driver's torque (master-cylinder pressure times the wheel's actual brake gain, no lag:
    the same true gains the hydraulics brake with, vehicle.VehicleParams.actual_brake_gains).
    Trace columns beyond the physics: ``wss_<w>`` the reading the last WHEEL_SPEEDS carried,
    ``wss_fault_<w>`` 1 while a sensor fault is injected on that wheel (SNA, or all sensor
    frames stopped), ``mu_peak_<w>`` the peak mu of the surface under the wheel.
    """

    def __init__(self, scn: Scenario, codec: cc.Codec | None = None, hold: str | float | None = None):
        if hold is not None and hold != "oracle" and not (isinstance(hold, float) and 0.0 < hold <= 1.0):
            raise ValueError(f"hold must be None, 'oracle' or a slip in (0, 1], not {hold!r}")
        self.hold = hold
        self.scn = scn
        self.codec = codec or cc.Codec()
        self.veh = Vehicle(scn.vehicle, scn.road, scn.v0_mps)
        self.sensors = WheelSensors(scn.sensor, scn.seed, self.veh.omega, -scn.preroll_s)
        if self.sensors.rings is not None:
            self.veh.substep_hook = self.sensors.substep
        self.wss = [math.nan] * 4  # the readings of the last WHEEL_SPEEDS sent (none yet)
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
        # Frame loss on its own generator, so that a loss run's sensors and noise are the
        # run's without loss; the stall's window of steps and the frames it holds back.
        self.loss_rng = random.Random(scn.seed * 7919 + 1)
        ks = at(f.stall_after_s)
        self.stall = None if ks is None else range(ks, ks + max(1, round(f.stall_ms * 1e-3 / DT)))
        self.held: list[tuple[int, bytes]] = []
        self.steer = 0.0
        self.last_cmd: list[float] | None = None
        self.last_flags = [0, 0, 0, 0]
        self.status = {}  # latest decoded value of every status signal
        self.rows: list[tuple] = []
        self.crc_corrupted = 0
        self.st = dict(commands=0, commands_rejected=0, status_frames=0, status_rejected=0,
                       missed_steps=0, first_miss_t=None, sensor_frames_sent=0, cmd_times=[],
                       last_commands=[], frames_lost=0, frames_stalled=0)

    @property
    def t(self) -> float:
        """Plant time since brake onset (negative during the preroll)."""
        return (self.k - self.k0) * DT

    def done(self) -> bool:
        t = self.t
        return t > self.scn.t_max_s or (t > 0.0 and self.veh.speed() < V_STOP)

    def sensor_frames(self, slow: bool | None = None) -> list[tuple[int, bytes]]:
        """Frames to send before step k: VEHICLE_MOTION and DRIVER_BRAKE first when slow
        (default: every 10th step), then WHEEL_SPEEDS when due (every step at the default
        1000 Hz; sensors.SensorParams.rate_hz). A vehicle codec sends its car's own frames
        (ideal sensor, every step)."""
        t, f, c, v = self.t, self.scn.faults, self.codec, self.veh
        if self.k_stop is not None and self.k >= self.k_stop:
            return []
        if hasattr(c, "sensor_frames"):  # a vehicle's own frames (opendbc_codec.py)
            out = c.sensor_frames(self)
            self.wss = list(v.omega)
            self.st["sensor_frames_sent"] += len(out)
            return out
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
        if self.sensors.due(self.k):
            sna = tuple(f.wheel_sna == i and self.k >= self.k_sna for i in range(4))
            out.append((cc.ID_WHEEL_SPEEDS, c.wheel_speeds(self._readings(), sna)))
        out = self._gateway(out)
        self.st["sensor_frames_sent"] += len(out)
        return out

    def _gateway(self, out: list) -> list:
        """What a busy or stalled gateway passes on of this step's frames: each lost with
        probability faults.loss (the frame is built, so its alive counter moves on, as a lost
        frame's does); during the stall none, then all it held back at once, before this step's."""
        f = self.scn.faults
        if f.loss > 0.0:
            kept = [fr for fr in out if self.loss_rng.random() >= f.loss]
            self.st["frames_lost"] += len(out) - len(kept)
            out = kept
        if self.stall is not None:
            if self.k in self.stall:
                self.held += out
                self.st["frames_stalled"] += len(out)
                return []
            if self.held:
                out, self.held = self.held + out, []
        return out

    def _readings(self) -> list[float]:
        """The wheel speeds the next WHEEL_SPEEDS carries (the ideal sensor's with its noise)."""
        om = self.sensors.read(self.t, self.veh.omega)
        if self.scn.noise_radps > 0.0 and self.sensors.rings is None:
            g, s = self.rng.gauss, self.scn.noise_radps
            om = [w + g(0.0, s) for w in om]
        self.wss = om
        return om

    def sensor_faults(self) -> list[int]:
        """1 per wheel whose sensor has a fault injected at this step (SNA, or all stopped)."""
        f = self.scn.faults
        stopped = self.k_stop is not None and self.k >= self.k_stop
        return [int(stopped or (f.wheel_sna == i and self.k >= self.k_sna)) for i in range(4)]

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
            gains = v.gains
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
        row += [c.peak()[1] for c in v.curves]
        row += self.wss
        row += self.sensor_faults()
        for pre in STATUS_WHEEL_PREFIXES:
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
                 hold: str | float | None = None, codec=None, trigger: str | None = None,
                 wait_start_s: float = 5.0) -> RunResult:
    """Lockstep (tests/BUS-CONTRACT.md): send the step's sensor frames, wait for absd, integrate.

    trigger says how absd steps and so what the plant waits for: "frame" (absd runs one control
    step per WHEEL_SPEEDS frame: ``_FrameWait``) or "timer" (the plant is absd's clock: a tick
    after every step's frames, answered by a tock: ``_TickWait``; needs a bus that carries
    ticks, pipe.AbsdPipe). None: the bus's own ``trigger`` (AbsdPipe reads its config's), else
    "frame". Every frame sent is stamped with the plant time k x 1 ms when the bus takes stamps
    (``advance_time``, the pipe). Waiting: wait_start_s for absd's very first answer (it covers
    the peer's start-up), then wait_first_s per step, wait_after_miss_s per step after a step
    went unanswered, until absd answers again (a miss is counted per such step).
    bus may be None with daemon=False (a pure run with no frames at all). on_step(plant) is
    called before every step (fault tests use it to signal absd at a chosen plant time).
    hold: see Plant (the oracle and fixed-slip runs; only without absd).
    """
    if hold is not None and daemon:
        raise ValueError("a hold mode (oracle, fixed slip) bypasses the actuator: daemon=False")
    plant = Plant(scn, codec, hold=hold)
    io = frame_io(bus) if bus is not None else None
    trigger = trigger or getattr(io, "trigger", None) or "frame"
    if trigger not in TRIGGERS:
        raise ValueError(f"unknown trigger {trigger!r} ({', '.join(TRIGGERS)})")
    wait = TRIGGERS[trigger](plant, io, (wait_start_s, wait_first_s, wait_after_miss_s)) if daemon else None
    stamp = getattr(io, "advance_time", None)
    while not plant.done():
        if on_step is not None:
            on_step(plant)
        sent_ws = False
        if io is not None:
            if stamp is not None:
                stamp(plant.k * DT)
            for fid, data in plant.sensor_frames():
                io.send(fid, data)
                sent_ws = sent_ws or fid == plant.codec.ID_WHEEL_SPEEDS
        if wait is not None:
            wait.step(sent_ws)
        elif io is not None:  # without absd: conventional braking, commands are not applied
            _drain(plant, io, apply_commands=False)
        plant.advance()
    if wait is not None:
        wait.finish()
    return _result(plant, "lockstep", daemon)


def _drain(plant: Plant, io, apply_commands: bool = True) -> None:
    """Take every frame absd has sent so far, without waiting."""
    while (msg := io.recv(0)) is not None:
        if msg[0] == cc.ID_BRAKE_CMD and not apply_commands:
            plant.st["ignored_commands"] = plant.st.get("ignored_commands", 0) + 1
        else:
            plant.on_frame(*msg)


class _Wait:
    """What both triggers share: the wait per step (the first answer may take the peer's start-up;
    after a miss only the short wait until absd answers again)."""

    def __init__(self, plant: Plant, io, waits: tuple[float, float, float]):
        self.plant, self.io = plant, io
        self.start, self.first, self.after_miss = waits
        self.short = False
        self.answered_once = False

    def _timeout(self) -> float:
        return self.after_miss if self.short else (self.first if self.answered_once else self.start)

    def _answered(self) -> int:
        return self.plant.st["commands"] + self.plant.st["commands_rejected"]

    def _outcome(self, missed: bool) -> None:
        self.short = missed
        self.answered_once = self.answered_once or not missed
        if missed:
            self.plant.miss()


class _FrameWait(_Wait):
    """trigger = "frame": one command per WHEEL_SPEEDS frame sent, counted.

    The plant counts the WHEEL_SPEEDS frames it sent and the command frames it received (valid
    or not) and waits until the two agree, so a late answer is never taken for the next step's:
    after a timeout it forgives the missing answer (counts a miss) and waits only
    wait_after_miss_s per step until absd answers again, then the full wait_first_s again. A
    step where no WHEEL_SPEEDS is due (a car slower than the plant: rate_hz < 1000) runs no absd
    step: the plant only takes what absd has sent and integrates with the command the brakes
    hold. A step where one was due but none went out (the sensors stopped) waits and is a miss.
    """

    def __init__(self, plant: Plant, io, waits: tuple[float, float, float]):
        super().__init__(plant, io, waits)
        self.expected = 0

    def step(self, sent_ws: bool) -> None:
        plant = self.plant
        if not sent_ws and not plant.sensors.due(plant.k):
            _drain(plant, self.io)
            return
        self.expected += sent_ws
        before = self._answered()
        deadline = time.monotonic() + (self.after_miss if not sent_ws else self._timeout())
        while not sent_ws or self._answered() < self.expected:
            rem = deadline - time.monotonic()
            if rem <= 0:
                break
            msg = self.io.recv(rem)
            if msg is None:
                break
            plant.on_frame(*msg)
        got = self._answered()
        self.expected = min(self.expected, got)  # forgive an answer that did not come
        self._outcome(got == before)

    def finish(self) -> None:
        """Status pages sent after the last command."""
        end = time.monotonic() + 0.02
        while (msg := self.io.recv(max(0.0, end - time.monotonic()))) is not None:
            self.plant.on_frame(*msg)


class _TickWait(_Wait):
    """trigger = "timer": the plant is absd's clock (pipe.AbsdPipe.tick).

    After the step's sensor frames the plant writes ``tick <t>`` (t = k x 1 ms) and waits for
    ``tock <t>``, applying what absd sent for that step (the command if it has one, then the
    status pages). A step without a command is counted (``ticks_without_command``), not a miss:
    absd may withhold it, and the brakes then hold the last one until their fallback. A tick
    not answered within the wait is a miss; frames stamped with an older tick (absd's late
    answer) are dropped and counted (``stale_frames``, in AbsdPipe.tick).
    """

    def __init__(self, plant: Plant, io, waits: tuple[float, float, float]):
        if not hasattr(io, "tick"):
            raise ValueError("trigger 'timer' needs a bus that carries ticks (tests/plant/pipe.py AbsdPipe)")
        super().__init__(plant, io, waits)
        plant.st.update(ticks=0, ticks_without_command=0)

    def step(self, sent_ws: bool) -> None:
        plant, st = self.plant, self.plant.st
        before = self._answered()
        frames = self.io.tick(plant.k * DT, self._timeout())
        st["ticks"] += 1
        self._outcome(frames is None)
        for msg in frames or ():
            plant.on_frame(*msg)
        if frames is not None and self._answered() == before:
            st["ticks_without_command"] += 1

    def finish(self) -> None:
        pass


#: How absd steps (its config's [loop] trigger) -> what the lockstep plant waits for.
TRIGGERS = {"frame": _FrameWait, "timer": _TickWait}


#: Realtime: a plant that falls further behind the wall clock than this integrates the steps it
#: missed at once (the brakes hold the last command meanwhile, as a real one does) and counts the
#: lag, so plant time stays wall time (tests/BUS-CONTRACT.md, "Realtime").
REALTIME_LAG_REPORT_S = 0.002


def run_realtime(scn: Scenario, bus, daemon: bool = True, on_step=None) -> RunResult:
    """Realtime: plant time is the wall clock (time.monotonic).

    Each pass integrates every 1 ms step that has come due since the last pass, with the command
    state the brakes hold, then sends the sensor frames of the state reached: WHEEL_SPEEDS every
    pass, VEHICLE_MOTION and DRIVER_BRAKE whenever a 10 ms boundary was crossed. Then it waits
    for the next 1 ms boundary, applying every frame absd sends meanwhile. When Python cannot keep
    1 kHz (a TCG guest, a loaded host) a pass covers several steps: absd then sees that wheel
    sample held for longer, exactly as it would from a slower sensor, but the physics never runs
    slower than absd's clock. (An earlier version stretched plant time instead: at 950 passes/s
    absd's 1 kHz loop and the plant's time base drifted apart by 5 %, which moved the split-mu stop
    by up to 1.8 %; issue 23.) The run's stats say how real-time the plant was: ``passes``,
    ``catch_up_steps`` (steps integrated without frames of their own), ``max_lag_ms``, and
    ``stale_frames_dropped`` (absd's frames from before the stop, see ``_run_realtime``).
    """
    plant = Plant(scn)
    io = frame_io(bus)  # receive timestamps are read times; the e2e suite times absd with candump
    st = plant.st
    st.update(passes=0, catch_up_steps=0, max_lag_ms=0.0, lagging_passes=0)
    # No garbage collection during the stop: with the heap of a long test session (every earlier
    # run's rows kept) a full collection paused the plant for 5-6 ms in the QEMU guest, every
    # ~0.7 s, and a car does not stop sending its wheel speeds for that long (absd's wheel-speed
    # timeout in the test config is 5 ms). The run's own garbage is collected afterwards.
    gc_was_on = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        return _run_realtime(plant, io, daemon, on_step)
    finally:
        if gc_was_on:
            gc.enable()


def _run_realtime(plant: Plant, io, daemon: bool, on_step) -> RunResult:
    scn, st = plant.scn, plant.st
    # What absd sent before the stop (it runs before the plant's first frame, e.g. its status
    # frames) answers no wheel speed of this run: dropped. Drained in the first passes instead,
    # the backlog held the second WHEEL_SPEEDS back by 4-9 ms in the QEMU guest (issue 23), longer
    # than absd's wheel-speed timeout, and a car's bus has no such gap.
    stale = 0
    while stale < 100_000 and io.recv(0.0) is not None:
        stale += 1
    st["stale_frames_dropped"] = stale
    t0 = time.monotonic()
    last_slow = -1
    while not plant.done():
        if on_step is not None:
            on_step(plant)
        # Integrate up to now: the steps whose start has passed, beyond the one this pass sends for.
        due = int((time.monotonic() - t0) / DT)
        lag = due - plant.k
        if lag > 0:
            st["catch_up_steps"] += lag
            st["max_lag_ms"] = max(st["max_lag_ms"], lag * DT * 1000.0)
            if lag * DT > REALTIME_LAG_REPORT_S:
                st["lagging_passes"] += 1
            for _ in range(lag):
                if plant.done():
                    break
                _fallback_check(plant, daemon, scn)
                plant.advance()
            if plant.done():
                break
        slow = plant.k // 10 != last_slow
        if slow:
            last_slow = plant.k // 10
        for fid, data in plant.sensor_frames(slow):
            io.send(fid, data)
        st["passes"] += 1
        nxt = t0 + (plant.k + 1) * DT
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
        _fallback_check(plant, daemon, scn)
        plant.advance()
    return _result(plant, "realtime", daemon)


def _fallback_check(plant: Plant, daemon: bool, scn: Scenario) -> None:
    """Realtime: a miss is a step without a valid command for longer than the fallback window."""
    if daemon and plant.brakes.since_valid_s > scn.brakes.fallback_after_s:
        plant.miss()


def open_bus(interface: str = "socketcan", channel: str = "vcan0"):
    """A python-can bus that receives only absd's frames (kernel filters on socketcan)."""
    import can

    filters = [{"can_id": cc.ID_BRAKE_CMD, "can_mask": 0x7FF, "extended": False},
               {"can_id": cc.ID_ABS_STATUS, "can_mask": 0x7FF, "extended": False}]
    return can.Bus(interface=interface, channel=channel, can_filters=filters,
                   receive_own_messages=False)


def run(scn: Scenario, mode: str = "lockstep", interface: str = "socketcan", channel: str = "vcan0",
        daemon: bool = True, on_step=None, bus=None, codec=None) -> RunResult:
    """Open a bus (unless given), run the scenario in the mode, close the bus."""
    if mode not in ("lockstep", "realtime"):
        raise ValueError(f"unknown mode {mode!r} (lockstep, realtime)")
    own = bus is None
    if own:
        bus = open_bus(interface, channel)
    try:
        if mode == "lockstep":
            return run_lockstep(scn, bus, daemon, on_step, codec=codec)
        return run_realtime(scn, bus, daemon, on_step)
    finally:
        if own:
            bus.shutdown()


def run_oracle(scn: Scenario, slip: float | None = None) -> RunResult:
    """The oracle (slip None: every wheel at its surface's peak slip) or a fixed-slip run; no bus."""
    return run_lockstep(scn, None, daemon=False, hold="oracle" if slip is None else float(slip))
