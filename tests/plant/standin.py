"""A tiny Python stand-in for absd, for testing the plant's bus side without the real daemon.

It is a test double, not a controller whose results mean anything: in ``pass`` mode it answers
every WHEEL_SPEEDS with a valid BRAKE_PRESSURE_CMD at the driver's master-cylinder pressure (so a
correct lockstep run with it must match a --no-daemon run), and sends the three ABS_STATUS pages
every 10th step. Knobs make it misbehave the ways the fault tests need: go silent after n steps,
corrupt the CRC or repeat the alive counter of chosen commands. ``take`` / ``answer`` are one
step without the bus (tests/plant/tests/lockstep_stub.py speaks absd lockstep's pipe protocol
with them). ``slip`` mode is a crude per-wheel slip regulator on the ground speed, only used to
exercise the lane-keeping driver and the metrics while absd is not available.
"""

from __future__ import annotations

import threading

from . import codec as cc
from .car_dynamics import WHEELS


class StandIn(threading.Thread):
    def __init__(self, bus, mode: str = "pass", silent_after: int | None = None,
                 corrupt_every: int = 0, repeat_counter_at: int | None = None,
                 wheel_radius: float = 0.31, slip_ref: float = 0.12):
        super().__init__(daemon=True)
        self.bus = bus
        self.mode = mode
        self.codec = cc.Codec()
        self.silent_after = silent_after
        self.corrupt_every = corrupt_every
        self.repeat_counter_at = repeat_counter_at
        self.R = wheel_radius
        self.slip_ref = slip_ref
        self.mc = 0.0
        self.v = 0.0
        self.p = [0.0] * 4
        self.om = [0.0] * 4  # the latest WHEEL_SPEEDS
        self.steps = 0
        self.stop_flag = threading.Event()

    def stop(self) -> None:
        self.stop_flag.set()
        self.join(timeout=2.0)

    def run(self) -> None:
        import can

        while not self.stop_flag.is_set():
            msg = self.bus.recv(0.05)
            if msg is None or not self.take(msg.arbitration_id, bytes(msg.data)):
                continue
            for fid, d in self.answer():
                self.bus.send(can.Message(arbitration_id=fid, data=d, is_extended_id=False))

    def take(self, fid: int, data: bytes) -> bool:
        """Update from one received frame; True for a WHEEL_SPEEDS frame (frame mode's trigger)."""
        if fid == cc.ID_DRIVER_BRAKE and self.codec.crc_ok(fid, data):
            self.mc = self.codec.msgs[fid].decode(data)["DRV_MC_PRESSURE"]
        elif fid == cc.ID_VEHICLE_MOTION and self.codec.crc_ok(fid, data):
            self.v = self.codec.msgs[fid].decode(data)["VEH_SPD_REF"]
        elif fid == cc.ID_WHEEL_SPEEDS:
            w = self.codec.msgs[fid].decode(data, decode_choices=False)
            self.om = [w[f"WHL_SPD_{x}"] for x in WHEELS]
            return True
        return False

    def answer(self) -> list[tuple[int, bytes]]:
        """One step's frames on the latest inputs: the command, then every 10th step the three
        status pages; nothing once silent."""
        self.steps += 1
        if self.silent_after is not None and self.steps > self.silent_after:
            return []
        om = self.om
        p = self._pressures(om)
        vals = {f"CMD_P_{x}": min(p[i], 409.5) for i, x in enumerate(WHEELS)}
        vals.update({f"CMD_ABS_{x}": int(p[i] < self.mc - 0.05) for i, x in enumerate(WHEELS)})
        corrupt = self.corrupt_every and self.steps % self.corrupt_every == 0
        if self.repeat_counter_at == self.steps:  # send the same counter again
            self.codec.tx_counter[cc.ID_BRAKE_CMD] = (self.codec.tx_counter.get(cc.ID_BRAKE_CMD, 0) - 1) % 16
        out = [(cc.ID_BRAKE_CMD, self.codec.encode(cc.ID_BRAKE_CMD, vals, bool(corrupt)))]
        if self.steps % 10 == 1:
            out += [(cc.ID_ABS_STATUS, d) for d in self._status(om)]
        return out

    def _slips(self, om):
        v = max(self.v, 0.1)
        return [(v - w * self.R) / v for w in om]

    def _pressures(self, om):
        if self.mode == "pass" or self.v < 1.0:
            self.p = [self.mc] * 4
            return self.p
        for i, s in enumerate(self._slips(om)):
            self.p[i] = min(self.mc, max(0.0, self.p[i] + 400.0 * (self.slip_ref - s) * 0.1))
        return self.p

    def _status(self, om):
        sl = self._slips(om)
        st = {"STATUS_PAGE": 0, "ABS_MODE": 1 if self.mode == "slip" else 0,
              "FLT_WSS_FL": 0, "FLT_WSS_FR": 0, "FLT_WSS_RL": 0, "FLT_WSS_RR": 0,
              "FLT_REF_SPEED": 0, "FLT_DRIVER_DEMAND": 0, "FLT_BUS": 0, "FLT_OVERRUN": 0,
              "FLT_RX_REJECT": 0, "FLT_SHUTDOWN": 0, "CNT_OVERRUN": 0, "CNT_RX_REJECTED": 0,
              "FLT_RX_INTEGRITY": 0, "FLT_RX_AUTH": 0, "CNT_RX_INTEGRITY": 0}
        st.update({f"WHL_STATE_{x}": 1 if self.mode == "slip" else 0 for x in WHEELS})
        slip = {"STATUS_PAGE": 1}
        slip.update({f"SLIP_{x}": max(-2.0, min(2.0, sl[i])) for i, x in enumerate(WHEELS)})
        mu = {"STATUS_PAGE": 2}
        mu.update({f"MU_EST_{x}": 0.5 for x in WHEELS})
        return [self.codec.encode(cc.ID_ABS_STATUS, d) for d in (st, slip, mu)]
