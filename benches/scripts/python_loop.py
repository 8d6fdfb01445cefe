#!/usr/bin/env python3
"""The control step of benches/step.rs in Python, for the speed comparison.

Same work per step, with the tools a Python implementation would use:
cantools decodes the WHEEL_SPEEDS frame held in a python-can Message (no
bus), the alive counter and the SNA/range checks are applied, the reference
speed is taken from the ground speed (with the wheel maximum as fallback),
four two-time-scale controllers run (eq. 8, 9, 11 of the paper, clamped to
[0, driver torque]), and cantools encodes BRAKE_PRESSURE_CMD with counter
and CRC-8 SAE J1850 into a new Message. Every 10th step VEHICLE_MOTION and
DRIVER_BRAKE are decoded and CRC-checked and the three ABS_STATUS pages
encoded. The Python reference-speed step is simpler than absd's observer
and the controllers omit the actuator model, so the ratio favours Python.

Usage: python_loop.py dbc/abs.dbc [steps] [rounds]; prints
`python step median_us X min_us Y` (thread CPU time per step).
"""
import statistics
import sys
import time

import can
import cantools

R, J, FZ, TPB = 0.31, 0.6, [3480.0, 3480.0, 2552.0, 2552.0], [20.0, 20.0, 12.0, 12.0]
K1, EPS, LREF, DT = 300.0, 0.003, 0.15, 0.001
WHEELS = ["FL", "FR", "RL", "RR"]


def crc8(data):
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def protect(db_msg, values, data_id):
    data = bytearray(db_msg.encode(values))
    data[-1] = crc8(bytes([data_id]) + bytes(data[:-1]))
    return data


class Controller:
    def __init__(self, fz):
        self.fz = fz
        self.lhat = None

    def step(self, omega, v, driver_torque):
        if v < 0.3:
            return driver_torque, 0.0
        lam = (v - omega * R) / v
        if self.lhat is None:
            self.lhat = lam
        tb_nom = (v * J / R) * (0.0 - K1 * (lam - LREF))
        dhat = -(v * J / (R * EPS)) * (self.lhat - lam)
        tb = min(max(tb_nom - dhat, 0.0), driver_torque)
        self.lhat += DT / EPS * (-(self.lhat - lam) + EPS * R / (v * J) * tb)
        mu = v * J / (R * R * self.fz * EPS) * (self.lhat - lam)
        return tb, mu


def main():
    db = cantools.database.load_file(sys.argv[1])
    steps = int(sys.argv[2]) if len(sys.argv) > 2 else 20000
    rounds = int(sys.argv[3]) if len(sys.argv) > 3 else 5
    ws_m, vm_m, db_m = (db.get_message_by_name(n) for n in ("WHEEL_SPEEDS", "VEHICLE_MOTION", "DRIVER_BRAKE"))
    cmd_m, st_m = db.get_message_by_name("BRAKE_PRESSURE_CMD"), db.get_message_by_name("ABS_STATUS")
    v0 = 25.0
    w = [v0 * (1 - s) / R for s in (0.02, 0.03, 0.30, 0.31)]
    ws = [can.Message(arbitration_id=0xA0, is_extended_id=False,
                      data=ws_m.encode({**{f"WHL_SPD_{n}": w[k] for k, n in enumerate(WHEELS)}, "WHL_SPD_ALIVE": c}))
          for c in range(16)]
    slow = [(can.Message(arbitration_id=0xB0, is_extended_id=False, data=protect(vm_m, {
                "VEH_SPD_REF": v0, "VEH_ACC_LONG": -6.0, "VEH_ACC_LAT": 0, "VEH_YAW_RATE": 0,
                "VEH_MOTION_ALIVE": c, "VEH_MOTION_CRC": 0}, 0xB0)),
             can.Message(arbitration_id=0xC0, is_extended_id=False, data=protect(db_m, {
                "DRV_MC_PRESSURE": 120.0, "DRV_BRAKE_PEDAL": 1, "DRV_BRAKE_ALIVE": c, "DRV_BRAKE_CRC": 0}, 0xC0)))
            for c in range(16)]
    ctrls = [Controller(fz) for fz in FZ]
    state = {"last_alive": None, "ground": None, "driver": None, "cnt": 0, "scnt": 0, "sent": 0}

    def step(i):
        if i % 10 == 0:
            for msg, did in zip(slow[(i // 10) % 16], (0xB0, 0xC0)):
                if crc8(bytes([did]) + bytes(msg.data[:-1])) != msg.data[-1]:
                    continue
                d = db.decode_message(msg.arbitration_id, msg.data)
                if did == 0xB0:
                    state["ground"] = d["VEH_SPD_REF"] if 0 <= d["VEH_SPD_REF"] <= 100 else None
                else:
                    state["driver"] = d["DRV_MC_PRESSURE"]
        msg = ws[i % 16]
        d = db.decode_message(msg.arbitration_id, msg.data)
        alive = d["WHL_SPD_ALIVE"]
        last = state["last_alive"]
        state["last_alive"] = alive
        if last is not None and alive != (last + 1) % 16:
            return
        omega = [d[f"WHL_SPD_{n}"] for n in WHEELS]
        valid = [0 <= o <= 327.66 for o in omega]
        v = state["ground"] if state["ground"] is not None else max(o * R for o, ok in zip(omega, valid) if ok)
        p_drv = state["driver"]
        out = {}
        mus = []
        for k, n in enumerate(WHEELS):
            if valid[k]:
                tb, mu = ctrls[k].step(omega[k], v, p_drv * TPB[k])
                p = min(tb / TPB[k], p_drv)
            else:
                p, mu = p_drv, 0.0
            mus.append(mu)
            out[f"CMD_P_{n}"] = round(p, 1)
            out[f"CMD_ABS_{n}"] = int(p < p_drv)
        out["CMD_ALIVE"] = state["cnt"]
        out["CMD_CRC"] = 0
        state["cnt"] = (state["cnt"] + 1) % 16
        frames = [can.Message(arbitration_id=0x100, is_extended_id=False, data=protect(cmd_m, out, 0x10))]
        if i % 10 == 0:
            pages = [{"STATUS_PAGE": 0, "ABS_MODE": 1, **{f"WHL_STATE_{n}": 1 for n in WHEELS},
                      **{f"FLT_WSS_{n}": 0 for n in WHEELS}, "FLT_REF_SPEED": 0, "FLT_DRIVER_DEMAND": 0,
                      "FLT_BUS": 0, "FLT_OVERRUN": 0, "FLT_RX_REJECT": 0, "FLT_SHUTDOWN": 0,
                      "CNT_OVERRUN": 0, "CNT_RX_REJECTED": 0, "FLT_RX_INTEGRITY": 0,
                      "FLT_RX_AUTH": 0, "CNT_RX_INTEGRITY": 0},
                     {"STATUS_PAGE": 1, **{f"SLIP_{n}": 0.1 for n in WHEELS}},
                     {"STATUS_PAGE": 2, **{f"MU_EST_{n}": min(max(mus[k], 0.0), 4.0) for k, n in enumerate(WHEELS)}}]
            for p in pages:
                p.update({"STATUS_ALIVE": state["scnt"], "STATUS_CRC": 0})
                state["scnt"] = (state["scnt"] + 1) % 16
                frames.append(can.Message(arbitration_id=0x110, is_extended_id=False,
                                          data=protect(st_m, p, 0x11)))
        state["sent"] += len(frames)

    for i in range(2000):
        step(i)
    per = []
    base = 2000
    # Thread CPU time, not wall time: the hosts are shared and noisy.
    for _ in range(rounds):
        t = time.thread_time()
        for i in range(base, base + steps):
            step(i)
        base += steps
        per.append((time.thread_time() - t) / steps * 1e6)
    assert state["sent"] > 0
    print(f"python step median_us {statistics.median(per):.1f} min_us {min(per):.1f} "
          f"({rounds} rounds of {steps}; cantools {cantools.__version__}, python-can {can.__version__})")


if __name__ == "__main__":
    main()
