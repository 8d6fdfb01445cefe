"""Feeds absd's inputs on a SocketCAN interface with the Python standard library only (the
systemd guest runs it with Debian's python3, no venv): WHEEL_SPEEDS every 1 ms, VEHICLE_MOTION
and DRIVER_BRAKE every 10 ms, with alive counters and CRC-8 SAE J1850 as dbc/abs.dbc defines
them (the bit packing mirrors tests/support/mod.rs, independent of absd's codec).

    python3 feeder.py --seconds 5 --driver 100 --speed 20 --slip 0.5

--slip is the slip of all four wheels against --speed (0 = free rolling; 0.5 makes the ABS
intervene at any driver demand above a few bar). Prints the frames it sent."""

import argparse
import socket
import struct
import time


def crc8(data: bytes) -> int:
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def pack(d: bytearray, start: int, length: int, raw: int) -> None:
    for i in range(length):
        bit = start + i
        if (raw >> i) & 1:
            d[bit // 8] |= 1 << (bit % 8)
        else:
            d[bit // 8] &= ~(1 << (bit % 8)) & 0xFF


def protect(data_id: int, d: bytearray, counter_bit: int, counter: int) -> None:
    pack(d, counter_bit, 4, counter & 15)
    d[-1] = crc8(bytes([data_id]) + bytes(d[:-1]))


def wheel_speeds(omega: float, counter: int) -> bytes:
    d = bytearray(8)
    for k in range(4):
        pack(d, 15 * k, 15, round(omega / 0.01))
    pack(d, 60, 4, counter & 15)
    return bytes(d)


def vehicle_motion(v: float, ax: float, counter: int) -> bytes:
    d = bytearray(8)
    pack(d, 0, 16, round(v / 0.002))
    pack(d, 16, 12, round(ax / 0.01) & 0xFFF)
    protect(0xB0, d, 52, counter)
    return bytes(d)


def driver_brake(bar: float, counter: int) -> bytes:
    d = bytearray(4)
    pack(d, 0, 12, round(bar / 0.1))
    pack(d, 12, 1, 1 if bar > 0 else 0)
    protect(0xC0, d, 16, counter)
    return bytes(d)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--iface", default="vcan0")
    p.add_argument("--seconds", type=float, default=2.0)
    p.add_argument("--driver", type=float, default=50.0, help="master-cylinder pressure, bar")
    p.add_argument("--speed", type=float, default=20.0, help="ground speed, m/s")
    p.add_argument("--slip", type=float, default=0.0)
    a = p.parse_args()
    s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    s.bind((a.iface,))
    fmt = "=IB3x8s"
    omega = a.speed * (1.0 - a.slip) / 0.31
    # the 16 counter values of each message, computed once
    ws = [struct.pack(fmt, 0x0A0, 8, wheel_speeds(omega, c)) for c in range(16)]
    vm = [struct.pack(fmt, 0x0B0, 8, vehicle_motion(a.speed, -5.0 if a.slip > 0 else 0.0, c)) for c in range(16)]
    db = [struct.pack(fmt, 0x0C0, 4, driver_brake(a.driver, c).ljust(8, b"\0")) for c in range(16)]
    end = time.monotonic() + a.seconds
    k = 0
    next_t = time.monotonic()
    while time.monotonic() < end:
        if k % 10 == 0:
            s.send(vm[(k // 10) & 15])
            s.send(db[(k // 10) & 15])
        s.send(ws[k & 15])
        k += 1
        next_t += 0.001
        delay = next_t - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        elif delay < -0.05:
            next_t = time.monotonic()  # late: do not burst
    print(f"feeder: sent {k} WHEEL_SPEEDS frames in {a.seconds} s")


if __name__ == "__main__":
    main()
