"""The attacker of the hostile-bus tests (tests/e2e/test_hostile.py).

Three kinds of attack on absd's input identifiers, all during a lockstep ABS stop:

- ``Flood``: random payloads at the guest's maximum rate on 0x0A0, 0x0B0 and 0x0C0, one
  ``cangen -g 0`` per identifier (can-utils, installed with the test VM; a separate process per
  identifier so that the three compete for the CPU as three ECUs would for the bus). The frame
  count comes from the interface's tx statistics.
- in-plant spoofers (``lone_spoofer``, ``second_sender``): hooks that change what the plant sends
  from a given plant time on, so the attack stays in lockstep and is reproducible. A lone spoofer
  replaces the wheel-speed sensor (its own alive-counter sequence, the front-left wheel reported
  locked, the other wheels as the sensor would report them); a second sender adds its own
  WHEEL_SPEEDS frame to every step beside the legitimate one.
- ``Replay``: records authentic frames of one identifier with a raw CAN socket and sends them
  again later (the SecOC tests: a recorded MAC must not be accepted twice).

``Recorder`` wraps the plant's brake model to see every valid command absd sends (not only the
last one of a step) with the master-cylinder pressure and the true slip at that moment.

Also a command line: ``python -m tests.e2e.attacker flood vcan0 SECONDS``.
"""

from __future__ import annotations

import shutil
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

from tests.plant import codec as cc

FLOOD_IDS = ((cc.ID_WHEEL_SPEEDS, 8), (cc.ID_VEHICLE_MOTION, 8), (cc.ID_DRIVER_BRAKE, 4))


def tx_packets(channel: str) -> int:
    return int(Path(f"/sys/class/net/{channel}/statistics/tx_packets").read_text())


class Flood:
    """cangen at full rate with random payloads on each identifier, until stop()."""

    def __init__(self, channel: str = "vcan0", ids=FLOOD_IDS):
        self.channel, self.ids = channel, ids
        self.procs: list[subprocess.Popen] = []
        self.t0 = self.t1 = None
        self.tx0 = self.tx1 = 0

    @staticmethod
    def available() -> bool:
        return shutil.which("cangen") is not None

    def start(self) -> None:
        self.tx0, self.t0 = tx_packets(self.channel), time.monotonic()
        for fid, n in self.ids:
            # -i: ignore ENOBUFS (a full queue is the point), -g 0: no gap, -D r: random data
            self.procs.append(subprocess.Popen(
                ["cangen", self.channel, "-g", "0", "-i", "-I", f"{fid:03X}", "-L", str(n), "-D", "r"],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))

    def stop(self) -> None:
        for p in self.procs:
            p.terminate()
        for p in self.procs:
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
        self.t1, self.tx1 = time.monotonic(), tx_packets(self.channel)
        self.procs = []

    @property
    def frames(self) -> int:
        """Frames sent on the interface while the flood ran (the plant's and absd's are a few %)."""
        return self.tx1 - self.tx0

    @property
    def rate(self) -> float:
        return self.frames / max(1e-9, (self.t1 or time.monotonic()) - (self.t0 or 0.0))


class Recorder:
    """on_step hook: records every valid command (t, pressures, mc, true slips) and status flags."""

    def __init__(self):
        self.commands: list[tuple[float, list[float], float, list[float]]] = []
        self.wall: list[float] = []  # time.monotonic() of each command, beside it
        self.integrity: list[tuple[float, int]] = []
        self._plant = None

    def __call__(self, plant) -> None:
        if self._plant is not plant:
            self._plant = plant
            orig = plant.brakes.on_command

            def on_command(p, _orig=orig, _plant=plant):
                self.commands.append((_plant.t, list(p), _plant.driver.master_cylinder(_plant.t),
                                      list(_plant.veh.slip)))
                self.wall.append(time.monotonic())
                return _orig(p)

            plant.brakes.on_command = on_command
        f = plant.status.get("FLT_RX_INTEGRITY")
        if f is not None:
            self.integrity.append((plant.t, int(f)))

    def above_mc(self, t_from: float, tol: float = 0.11) -> int:
        return sum(1 for t, p, mc, _ in self.commands if t >= t_from and any(x > mc + tol for x in p))

    def pressure_at(self, t: float) -> list[float] | None:
        """The last command received at plant time <= t (None before the first)."""
        import bisect
        if not hasattr(self, "_ts"):
            self._ts = [c[0] for c in self.commands]
        i = bisect.bisect_right(self._ts, t + 1e-9)
        return self.commands[i - 1][1] if i else None

    def released_below(self, ref: "Recorder", t_from: float, margin: float = 1.0) -> int:
        """Commands after t_from that brake a wheel less than both the driver and the attack-free
        run (`ref`, same lockstep stop) at the same plant time: only forged data explains those.
        (Both runs are identical up to the attack; after it absd may only brake more: degraded
        wheels get the driver's pressure, a silent absd leaves conventional braking.)"""
        n = 0
        for t, p, mc, _ in self.commands:
            if t < t_from:
                continue
            r = ref.pressure_at(t) or [mc] * 4
            n += any(x < min(mc, y) - margin for x, y in zip(p, r))
        return n

    def last_intervention(self, t_from: float, margin: float = 0.11) -> float | None:
        """Plant time of the last command after t_from with any wheel below the driver's pressure."""
        ts = [t for t, p, mc, _ in self.commands if t >= t_from and any(x < mc - margin for x in p)]
        return max(ts) if ts else None


def lone_spoofer(t_from: float, fl_radps: float = 0.0, counter_jump: int = 8, has_key: bool = True):
    """on_step hook: from plant time t_from the plant's WHEEL_SPEEDS come from a spoofer with its
    own counter sequence (the sensor's + counter_jump) and the front-left wheel at fl_radps.
    has_key=False (SecOC runs): the spoofer cannot compute MACs."""
    state = {"on": False}

    def hook(plant):
        if state["on"] or plant.t < t_from:
            return
        state["on"] = True
        c = plant.codec
        c.tx_counter[cc.ID_WHEEL_SPEEDS] = (c.tx_counter[cc.ID_WHEEL_SPEEDS] + counter_jump) % 16
        orig = c.wheel_speeds

        def forged(omegas, sna=(False,) * 4, _orig=orig, _c=c):
            f = _orig([fl_radps] + list(omegas[1:]), sna)
            return f if has_key else keyless(f, _c, cc.ID_WHEEL_SPEEDS)

        c.wheel_speeds = forged

    return hook


def second_sender(t_from: float, fl_radps: float = 0.0, counter_jump: int = 8, has_key: bool = True,
                  replay=None):
    """on_step hook: from t_from every step also carries a spoofer's WHEEL_SPEEDS (own sequence,
    front-left locked), sent right after the sensor's; has_key=False: without valid MACs.
    replay (a Replay that recorded authentic frames): one recorded frame replayed per step too."""
    state = {"on": False, "counter": 0}

    def hook(plant):
        if state["on"] or plant.t < t_from:
            return
        state["on"] = True
        state["counter"] = (plant.codec.tx_counter[cc.ID_WHEEL_SPEEDS] + counter_jump) % 16
        orig = plant.sensor_frames

        def frames(slow=None, _orig=orig, _plant=plant):
            out = _orig(slow)
            if any(fid == cc.ID_WHEEL_SPEEDS for fid, _ in out):
                c = _plant.codec
                legit = c.tx_counter[cc.ID_WHEEL_SPEEDS]
                c.tx_counter[cc.ID_WHEEL_SPEEDS] = state["counter"]
                fv = dict(c.tx_fv) if c.secoc else None
                f = c.wheel_speeds([fl_radps] + list(_plant.veh.omega[1:]))
                if fv is not None:
                    c.tx_fv.update(fv)  # the spoofer's frame is not the sensor's: its counter stays
                out.append((cc.ID_WHEEL_SPEEDS, f if has_key else keyless(f, c, cc.ID_WHEEL_SPEEDS)))
                state["counter"] = c.tx_counter[cc.ID_WHEEL_SPEEDS]
                c.tx_counter[cc.ID_WHEEL_SPEEDS] = legit
                if replay is not None and replay.frames:
                    replay.send(replay.frames[replay.sent % len(replay.frames)])
            return out

        plant.sensor_frames = frames

    return hook


CAN_FRAME = struct.Struct("=IB3x8s")
CANFD_FRAME = struct.Struct("=IBBBB64s")


class Replay:
    """Records frames of one identifier (raw socket, own thread), sends them again on demand."""

    def __init__(self, channel: str, frame_id: int, fd: bool = False):
        self.s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        if fd:
            self.s.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FD_FRAMES, 1)
        self.s.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER, struct.pack("=II", frame_id, 0x7FF))
        self.s.bind((channel,))
        self.s.settimeout(0.05)
        self.frames: list[bytes] = []
        self.sent = 0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._rx, daemon=True)

    def record(self) -> None:
        self._t.start()

    def _rx(self) -> None:
        while not self._stop.is_set():
            try:
                self.frames.append(self.s.recv(CANFD_FRAME.size))
            except (socket.timeout, OSError):
                continue

    def stop_recording(self) -> None:
        self._stop.set()
        self._t.join(2)

    def send(self, raw: bytes) -> None:
        self.s.send(raw)
        self.sent += 1

    def close(self) -> None:
        self._stop.set()
        self.s.close()


def main(argv: list[str]) -> int:
    if len(argv) != 4 or argv[1] != "flood":
        print("usage: python -m tests.e2e.attacker flood CHANNEL SECONDS", file=sys.stderr)
        return 64
    f = Flood(argv[2])
    f.start()
    time.sleep(float(argv[3]))
    f.stop()
    print(f"{f.frames} frames in {argv[3]} s: {f.rate:.0f} frames/s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))


def keyless(frame: bytes, codec, frame_id: int) -> bytes:
    """What an attacker without the key makes of a frame: the MAC field inverted (any value it
    picks is as good: without the key it matches with probability 2^-bits)."""
    from tests.plant import secoc as sec

    spec = codec.secoc[frame_id]
    d = bytearray(frame)
    sec._set(d, spec.mac.start, spec.mac.length, ~sec._get(d, spec.mac.start, spec.mac.length))
    return bytes(d)
