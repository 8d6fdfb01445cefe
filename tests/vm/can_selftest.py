"""python-can and raw AF_CAN checks on vcan0, run by tests/vm/selftest (in the guest or on a host
with vcan). Prints PASS/FAIL lines and round-trip figures; exit status 1 if a check failed.

Why these figures: the plant and the end-to-end suite talk to absd through python-can in the
guest, whose CPU is emulated (TCG). The per-frame round trip bounds how fast a lockstep run can
go, and the test-environment sheet quotes ~3.9 ms for the python-can ping-pong and ~55 us for a
raw socket pair, so a large deviation here means the guest or host changed.
"""

import socket
import statistics
import struct
import sys
import threading
import time

import can

IFACE = sys.argv[1] if len(sys.argv) > 1 else "vcan0"
N = int(sys.argv[2]) if len(sys.argv) > 2 else 300
failed = 0


def report(ok, what):
    global failed
    print(f"selftest: {'PASS' if ok else 'FAIL'} {what}", flush=True)
    if not ok:
        failed += 1


def figures(label, samples_s):
    us = sorted(x * 1e6 for x in samples_s)
    p99 = us[min(len(us) - 1, int(0.99 * len(us)))]
    print(
        f"selftest: {label}: n={len(us)} mean {statistics.fmean(us) / 1000:.3f} ms, "
        f"median {statistics.median(us) / 1000:.3f} ms, p99 {p99 / 1000:.3f} ms, "
        f"max {us[-1] / 1000:.3f} ms",
        flush=True,
    )


def python_can_send_receive():
    with can.Bus(interface="socketcan", channel=IFACE) as a, can.Bus(
        interface="socketcan", channel=IFACE
    ) as b:
        sent = can.Message(arbitration_id=0x123, data=bytes([0xDE, 0xAD, 0xBE, 0xEF]), is_extended_id=False)
        a.send(sent)
        got = b.recv(timeout=2.0)
        report(
            got is not None and got.arbitration_id == 0x123 and bytes(got.data) == sent.data
            and not got.is_extended_id,
            f"python-can socketcan: bus B received 123#DEADBEEF sent by bus A on {IFACE}",
        )
        own = a.recv(timeout=0.2)
        report(own is None, "python-can socketcan: the sender does not receive its own frame")


def python_can_ping_pong():
    """Bus B echoes every 0x200 frame as 0x201 from a thread; bus A times send -> echo."""
    with can.Bus(interface="socketcan", channel=IFACE, can_filters=[{"can_id": 0x201, "can_mask": 0x7FF}]) as a, \
            can.Bus(interface="socketcan", channel=IFACE, can_filters=[{"can_id": 0x200, "can_mask": 0x7FF}]) as b:
        stop = threading.Event()

        def echo():
            while not stop.is_set():
                m = b.recv(timeout=0.1)
                if m is not None:
                    b.send(can.Message(arbitration_id=0x201, data=m.data, is_extended_id=False))

        t = threading.Thread(target=echo, daemon=True)
        t.start()
        rtt, bad = [], 0
        for i in range(N):
            payload = struct.pack("<I", i)
            t0 = time.perf_counter()
            a.send(can.Message(arbitration_id=0x200, data=payload, is_extended_id=False))
            m = a.recv(timeout=2.0)
            t1 = time.perf_counter()
            if m is None or bytes(m.data) != payload:
                bad += 1
                continue
            rtt.append(t1 - t0)
        stop.set()
        t.join(1.0)
        report(bad == 0 and len(rtt) == N, f"python-can ping-pong: {len(rtt)}/{N} echoes matched")
        if rtt:
            figures("python-can ping-pong round trip (sheet: ~3.9 ms)", rtt)


def raw_socket_pair():
    """Two raw AF_CAN sockets, no python-can: send on one, receive on the other."""
    fmt = "=IB3x8s"
    s1 = socket.socket(socket.PF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    s2 = socket.socket(socket.PF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    s1.bind((IFACE,))
    s2.bind((IFACE,))
    s2.settimeout(2.0)
    pair, ok = [], True
    for i in range(N):
        frame = struct.pack(fmt, 0x300, 4, struct.pack("<I", i).ljust(8, b"\0"))
        t0 = time.perf_counter()
        s1.send(frame)
        got = s2.recv(16)
        pair.append(time.perf_counter() - t0)
        ok &= got == frame
    s1.close()
    s2.close()
    report(ok, f"raw AF_CAN: {N} frames sent on one socket arrived intact on the other")
    figures("raw AF_CAN send+receive (sheet: ~55 us)", pair)


python_can_send_receive()
python_can_ping_pong()
raw_socket_pair()
sys.exit(1 if failed else 0)
