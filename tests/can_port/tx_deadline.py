"""Stale commands on a port that cannot keep up (issue 18, item 2): absd builds before and after
the transmit gate, side by side, on can0 held back by a tc tbf qdisc.

    tests/vm/run-in-vm --can kvaser -- .venv/bin/python -m tests.can_port.tx_deadline \\
        --bin main=out/tx-deadline/absd-main --bin branch=target/release/absd --out out/tx-deadline

(tests/can_port/tx_deadline wraps it: builds, boots the guest, rewrites docs/can-port.md's block.)
Inside the Kvaser guest: for each binary, absd runs on can0 (frame trigger, tests/e2e's config),
the plant on can1 sends the inputs with the front-left wheel slipping 30 % under the driver's
100 bar, as the issue's figure was taken: one WHEEL_SPEEDS frame per step, the 10 ms messages every
10th, and after each wheel-speed frame it waits at most ``WAIT_S`` (3 ms) for a command. Phases:
  warm-up  (no qdisc): the commands must answer one wheel-speed frame each;
  tbf      a ``tc`` tbf qdisc on can0, ``rate 20kbit burst 16 latency 100ms``: a classic CAN
           frame is 16 bytes to the qdisc (struct can_frame), so 20 kbit/s is 156 frames/s;
  drained  the qdisc removed again.
Which wheel-speed frame a command answers: absd builds one command per step and its alive
counter (CMD_ALIVE, 4 bits) counts the built ones, also those it does not send; the plant anchors
the count on the last warm-up command (which answered the last warm-up frame) and follows the
counter's steps from there. A command received after the plant sent a later wheel-speed frame
than the one it answers "answered an earlier frame" (stale). absd's trigger_skipped must stay 0
for this mapping to hold; it is in the figures. Output: OUT/run.json and a Markdown table on
stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import select
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests.plant import absd as absd_mod  # noqa: E402

WAIT_S = 0.003
TBF = ["rate", "20kbit", "burst", "16", "latency", "100ms"]
R, V, DRIVER, SLIP = 0.31, 20.0, 100.0, 0.3
FMT = struct.Struct("=IB3x8s")
CMD_ID = 0x100


def crc8(data: bytes) -> int:
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def pack(d: bytearray, start: int, n: int, raw: int) -> None:
    for i in range(n):
        bit = start + i
        if (raw >> i) & 1:
            d[bit // 8] |= 1 << (bit % 8)
        else:
            d[bit // 8] &= ~(1 << (bit % 8)) & 0xFF


def unpack(d: bytes, start: int, n: int) -> int:
    return sum(((d[(start + i) // 8] >> ((start + i) % 8)) & 1) << i for i in range(n))


def protect(data_id: int, d: bytearray, counter_bit: int, counter: int) -> bytes:
    pack(d, counter_bit, 4, counter & 15)
    d[-1] = crc8(bytes([data_id]) + bytes(d[:-1]))
    return bytes(d)


def wheel_speeds(counter: int) -> bytes:
    d = bytearray(8)
    for k, w in enumerate((V * (1 - SLIP) / R, V / R, V / R, V / R)):
        pack(d, 15 * k, 15, round(w / 0.01))
    pack(d, 60, 4, counter & 15)
    return bytes(d)


def vehicle_motion(counter: int) -> bytes:
    d = bytearray(8)
    pack(d, 0, 16, round(V / 0.002))
    pack(d, 16, 12, round(-5.0 / 0.01) & 0xFFF)
    return protect(0xB0, d, 52, counter)


def driver_brake(counter: int) -> bytes:
    d = bytearray(4)
    pack(d, 0, 12, round(DRIVER / 0.1))
    pack(d, 12, 1, 1)
    return protect(0xC0, d, 16, counter)


class Plant:
    """The car on can1: raw socket, receives absd's commands only."""

    def __init__(self, iface: str):
        self.s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        self.s.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER, struct.pack("=II", CMD_ID, 0x7FF | 0xC0000000))
        self.s.bind((iface,))
        self.k = 0  # wheel-speed frames sent
        self.sent_at: list[float] = []  # monotonic send time of each wheel-speed frame

    def send(self, fid: int, data: bytes) -> None:
        self.s.send(FMT.pack(fid, len(data), data.ljust(8, b"\0")))

    def step(self) -> None:
        if self.k % 10 == 0:
            c = (self.k // 10) & 15
            self.send(0xB0, vehicle_motion(c))
            self.send(0xC0, driver_brake(c))
        self.sent_at.append(time.monotonic())
        self.send(0xA0, wheel_speeds(self.k & 15))
        self.k += 1

    def commands(self, until: float):
        """Commands received until `until` (monotonic), returns as soon as one came and none is
        waiting: [(received at, data)]."""
        out = []
        while True:
            left = until - time.monotonic()
            r, _, _ = select.select([self.s], [], [], max(0.0, left) if not out else 0)
            if not r:
                return out
            raw = self.s.recv(16)
            cid, dlc, data = FMT.unpack(raw)
            out.append((time.monotonic(), data[:dlc]))


def tc(*args: str, check: bool = True) -> str:
    r = subprocess.run(["tc", *args], capture_output=True, text=True)
    if check and r.returncode != 0:
        raise RuntimeError(f"tc {' '.join(args)}: exit {r.returncode}: {r.stderr.strip()}")
    return r.stdout


def load_tbf() -> None:
    """sch_tbf: the guest's minimal initramfs does not load it (tests/vm/init), and modprobe in
    the chroot sees the host's modules, not the guest kernel's: insmod it from the VM cache."""
    if Path("/sys/module/sch_tbf").exists():
        return
    cache = Path(os.environ.get("ABSD_VM_CACHE", ROOT / ".vm-cache"))
    ko = cache / "kernel" / "lib" / "modules" / os.uname().release / "kernel" / "net" / "sched" / "sch_tbf.ko"
    subprocess.run(["insmod", str(ko)], check=True)


def qdisc_figures(iface: str) -> dict:
    q = json.loads(tc("-j", "-s", "qdisc", "show", "dev", iface) or "[]")
    root = next((d for d in q if d.get("root")), q[0] if q else {})
    return {k: root.get(k) for k in ("kind", "drops", "overlimits", "requeues", "backlog", "qlen")}


def absd_counters(log: str) -> dict:
    """The final counter line and loop statistics of absd's log."""
    out = {}
    for line in log.splitlines():
        if "final:" in line and "commands sent" in line:
            for key, pat in (("steps", r"steps (\d+)"), ("trigger_skipped", r"trigger_skipped (\d+)"),
                             ("commands_sent", r"commands sent (\d+)"), ("withheld", r"withheld (\d+)"),
                             ("status_sent", r"status sent (\d+)"), ("tx_errors", r"tx_errors (\d+)")):
                m = re.search(pat, line)
                if m:
                    out[key] = int(m.group(1))
        m = re.search(r"final: transmit: commands sent \d+ dropped (\d+), status sent \d+ dropped (\d+), echoes lost (\d+)", line)
        if m:
            out.update(commands_dropped=int(m.group(1)), status_dropped=int(m.group(2)), echoes_lost=int(m.group(3)))
        m = re.search(r"trigger to command echo p50 ([\d.]+) us p99 ([\d.]+) us max ([\d.]+) us \((\d+) commands\)", line)
        if "final loop statistics" in line and m:
            out["echo_latency_us"] = {"p50": float(m.group(1)), "p99": float(m.group(2)),
                                      "max": float(m.group(3)), "n": int(m.group(4))}
    return out


def pct(xs: list[float], p: float) -> float | None:
    if not xs:
        return None
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(p * len(xs)))]


def run_one(name: str, binary: Path, steps: dict, iface: str, plant_iface: str) -> dict:
    tc("qdisc", "del", "dev", iface, "root", check=False)
    env = {"ABSD__CAN__IFACE": iface}
    a = absd_mod.Absd(absd_mod.DEFAULT_CONFIG, binary, trigger="frame", env=env)
    if not a.ready:
        raise RuntimeError(f"{name}: absd not ready:\n{a.log_text()}")
    plant = Plant(plant_iface)
    phases = {}
    anchor = None  # (step index, counter) of the last command mapped
    try:
        for phase, n, wait in (("warm-up", steps["warm-up"], 0.02), ("tbf", steps["tbf"], WAIT_S),
                               ("drained", steps["drained"], WAIT_S)):
            if phase == "tbf":
                tc("qdisc", "add", "dev", iface, "root", "tbf", *TBF)
            if phase == "drained":
                phases["tbf"]["qdisc"] = qdisc_figures(iface)
                tc("qdisc", "del", "dev", iface, "root")
            got = []  # (received at, wheel frame index when received, data)
            for _ in range(n):
                plant.step()
                k = plant.k - 1
                for at, data in plant.commands(time.monotonic() + wait):
                    got.append((at, k, data))
            if phase == "warm-up":
                # every warm-up window must hold exactly one command, and the last one answered
                # the last frame: the anchor of the counter's step count
                last = [g for g in got if g[1] == plant.k - 1]
                if len(last) != 1:
                    raise RuntimeError(f"{name}: warm-up's last window had {len(last)} commands")
                anchor = (plant.k - 1, unpack(last[0][2], 52, 4))
                phases[phase] = {"frames": n, "commands": len(got)}
                continue
            stale, fresh, ages, lat, ctl, answered = 0, 0, [], [], 0, set()
            for at, k, data in got:
                c = unpack(data, 52, 4)
                d = (c - anchor[1]) % 16 or 16
                s = anchor[0] + d
                anchor = (s, c)
                answered.add(s)
                t_s = plant.sent_at[s] if s < len(plant.sent_at) else float("nan")
                lat.append((at - t_s) * 1e3)
                if s < k:
                    stale += 1
                    ages.append((at - t_s) * 1e3)
                else:
                    fresh += 1
                bar0 = unpack(data, 0, 12) * 0.1
                if unpack(data, 48, 1) == 1 and bar0 < DRIVER - 0.5:
                    ctl += 1
            first_ctl = next((i for i, (at, k, data) in enumerate(got)
                              if unpack(data, 48, 1) == 1 and unpack(data, 0, 12) * 0.1 < DRIVER - 0.5), None)
            phases[phase] = {
                "frames": n, "commands": len(got), "in_time": fresh, "stale": stale,
                "stale_age_ms_max": round(max(ages), 1) if ages else 0.0,
                "latency_ms_p50": round(pct(lat, 0.5) or 0, 2), "latency_ms_p99": round(pct(lat, 0.99) or 0, 2),
                "latency_ms_max": round(max(lat), 1) if lat else 0.0,
                "controlling": ctl,
                "first_controlling_ms": None if first_ctl is None else round((got[first_ctl][0] - plant.sent_at[plant.k - n]) * 1e3, 1),
            }
    finally:
        tc("qdisc", "del", "dev", iface, "root", check=False)
        a.stop()
    return {"binary": str(binary), "phases": phases, "absd": absd_counters(a.log_text())}


def table(res: dict) -> str:
    rows = ["| build | phase | wheel-speed frames | commands received | in time | answered an earlier frame "
            "| oldest of those (ms) | frame to command p50 / p99 / max (ms) | controlling FL |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, r in res["runs"].items():
        for phase in ("tbf", "drained"):
            p = r["phases"][phase]
            rows.append(f"| {name} | {phase} | {p['frames']} | {p['commands']} | {p['in_time']} | {p['stale']} "
                        f"| {p['stale_age_ms_max']} | {p['latency_ms_p50']} / {p['latency_ms_p99']} / {p['latency_ms_max']} "
                        f"| {p['controlling']} |")
    rows += ["", "| build | absd: steps | commands sent | dropped | status sent | status dropped | tx_errors "
             "| trigger_skipped | trigger to echo p50 / p99 / max (us) | tbf qdisc: drops / overlimits / requeues |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, r in res["runs"].items():
        a = r["absd"]
        e = a.get("echo_latency_us")
        q = r["phases"]["tbf"].get("qdisc", {})
        echo = "n/a (not measured)" if e is None else f"{e['p50']} / {e['p99']} / {e['max']}"
        rows.append(f"| {name} | {a.get('steps', '?')} | {a.get('commands_sent', '?')} | {a.get('commands_dropped', 'n/a')} "
                    f"| {a.get('status_sent', '?')} | {a.get('status_dropped', 'n/a')} | {a.get('tx_errors', '?')} "
                    f"| {a.get('trigger_skipped', '?')} | {echo} "
                    f"| {q.get('drops')} / {q.get('overlimits')} / {q.get('requeues')} |")
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", action="append", required=True, help="NAME=PATH, in the order to run")
    ap.add_argument("--out", default="out/tx-deadline")
    ap.add_argument("--iface", default="can0")
    ap.add_argument("--plant-iface", default="can1")
    ap.add_argument("--steps", type=int, default=3000, help="wheel-speed frames under the qdisc")
    ap.add_argument("--write", metavar="DOC", help="on the host: rewrite DOC's block tx-deadline from OUT/run.json")
    a = ap.parse_args(argv)
    out = Path(a.out)
    if a.write:
        from tests import doc_table
        res = json.loads((out / "run.json").read_text())
        doc_table.write(Path(a.write), "tx-deadline", "`tests/can_port/tx_deadline` (tests/can_port/tx_deadline.py, from OUT/run.json)",
                        f"{res['note']}\n\n{table(res)}")
        return 0
    out.mkdir(parents=True, exist_ok=True)
    steps = {"warm-up": 300, "tbf": a.steps, "drained": 500}
    load_tbf()
    res = {"tbf": " ".join(TBF), "wait_ms": WAIT_S * 1e3, "steps": steps, "runs": {}}
    res["note"] = (f"One guest run, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}: `tc qdisc add dev {a.iface} root tbf "
                   f"{' '.join(TBF)}` (156 frames/s), {steps['tbf']} wheel-speed frames with the qdisc, "
                   f"{steps['drained']} after it was removed, the plant waiting at most {WAIT_S * 1e3:.0f} ms for each "
                   f"step's command; builds: " + ", ".join(a.bin) + ".")
    for spec in a.bin:
        name, _, path = spec.partition("=")
        res["runs"][name] = run_one(name, Path(path).resolve(), steps, a.iface, a.plant_iface)
        print(f"tx_deadline: {name}: {json.dumps(res['runs'][name])}", flush=True)
    (out / "run.json").write_text(json.dumps(res, indent=1))
    print(table(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
