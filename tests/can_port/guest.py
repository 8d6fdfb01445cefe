"""The can-port run's guest half (tests/can_port/run starts it in the Kvaser guest).

    .venv/bin/python -m tests.can_port.guest --out out/can-port [--subset]

Inside ``tests/vm/run-in-vm --can kvaser`` (vcan0, and can0 + can1 on the kernel's sja1000 /
kvaser_pci driver, 500 kbit/s, restart-ms 100), two pytest sessions of the lockstep braking
scenarios of tests/e2e/test_braking.py (``SUBSET``, ``FULL``):
  1. ``vcan0``: absd and the plant on vcan0 (the default rig);
  2. ``can0``: absd on can0, the plant on can1 (ABSD_E2E_IFACE / ABSD_E2E_PLANT_IFACE,
     tests/e2e/ifaces.py); candump captures are taken on can0.
Before and after session 2 it reads the driver's figures of can0 and can1: ``ip -j -s -d link
show`` (can state, berr counters, restarts, bus errors, arbitration lost, error-warning /
-passive, bus-off; TX/RX packets, errors, drops) and ``tc -j -s qdisc show`` (the requeues of a
stopped queue: the driver's one TX buffer busy). Everything goes to OUT/run.json, each session's
figures (its summary.json) under OUT/vcan0 and OUT/can0. Exit status: 0 when both sessions
passed and every lockstep stopping distance (with absd and without) is the same on can0/can1 as
on vcan0 to the last digit (tests/can_port/table.py ``compare``), else 1.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests.can_port import table  # noqa: E402

BRAKING = "tests/e2e/test_braking.py"
#: --subset (tests/run-all), per session: the main job's first scenario in lockstep; on can0 also
#: a candump capture on absd's interface decoded by absd and cantools (on vcan0 the e2e suite
#: already runs it, and the subset's time is short).
SUBSET = {"vcan0": [f"{BRAKING}::test_scenario[high_mu]"],
          "can0": [f"{BRAKING}::test_scenario[high_mu]", f"{BRAKING}::test_candump_capture_decodes_the_same"]}
#: the whole run, the same in both sessions: every lockstep test of test_braking.py (every
#: scenario with and without absd, the oracle and mu-estimate checks, the capture); not the
#: timer-mode and realtime tests.
_FULL = [BRAKING, "-k", "not realtime and not timer_mode"]
FULL = {"vcan0": _FULL, "can0": _FULL}
#: (session, absd's interface, the plant's)
SESSIONS = (("vcan0", "vcan0", "vcan0"), ("can0", "can0", "can1"))
PORTS = ("can0", "can1")


def _json(cmd: list[str]):
    return json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)


def port_figures(iface: str) -> dict:
    """One CAN port's driver figures now: can state, berr counters, the can-dev error counters,
    the interface's packet counters, its qdisc's requeues and drops."""
    link = _json(["ip", "-j", "-s", "-d", "link", "show", "dev", iface])[0]
    info = link.get("linkinfo", {}).get("info_data", {})
    xs = link.get("linkinfo", {}).get("info_xstats", {})
    st = link.get("stats64", link.get("stats", {}))
    rx, tx = st.get("rx", {}), st.get("tx", {})
    q = _json(["tc", "-j", "-s", "qdisc", "show", "dev", iface])
    root = next((d for d in q if d.get("root")), q[0] if q else {})
    berr = info.get("berr_counter", {})
    return {
        "state": info.get("state"), "berr_tx": berr.get("tx"), "berr_rx": berr.get("rx"),
        "bitrate": info.get("bittiming", {}).get("bitrate"), "restart_ms": info.get("restart_ms"),
        "txqlen": link.get("txqlen"), "qdisc": root.get("kind"),
        "restarts": xs.get("restarts"), "bus_error": xs.get("bus_error"),
        "arbitration_lost": xs.get("arbitration_lost"), "error_warning": xs.get("error_warning"),
        "error_passive": xs.get("error_passive"), "bus_off": xs.get("bus_off"),
        "tx_packets": tx.get("packets"), "tx_errors": tx.get("errors"), "tx_dropped": tx.get("dropped"),
        "rx_packets": rx.get("packets"), "rx_errors": rx.get("errors"), "rx_dropped": rx.get("dropped"),
        "rx_over_errors": rx.get("over_errors"),
        "requeues": root.get("requeues"), "qdisc_drops": root.get("drops"),
        "qdisc_overlimits": root.get("overlimits"),
    }


def ports() -> dict:
    return {p: port_figures(p) for p in PORTS}


def session(name: str, absd_if: str, plant_if: str, selection: list[str], out: Path) -> dict:
    d = out / name
    d.mkdir(parents=True, exist_ok=True)
    (d / "summary.json").unlink(missing_ok=True)
    env = dict(os.environ, ABSD_E2E_IFACE=absd_if, ABSD_E2E_PLANT_IFACE=plant_if, ABSD_E2E_OUT=str(d),
               ABSD_E2E_SUMMARY="summary.json")
    print(f"\n==== can-port session {name}: absd on {absd_if}, plant on {plant_if}", flush=True)
    t0 = time.monotonic()
    rc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-s", "-rxX", "-p", "no:cacheprovider",
                         *selection], cwd=ROOT, env=env).returncode
    s = d / "summary.json"
    return {"absd_iface": absd_if, "plant_iface": plant_if, "rc": rc, "selection": selection,
            "guest_s": round(time.monotonic() - t0, 1),
            "summary": json.loads(s.read_text()) if s.exists() else {}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.can_port.guest", description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "can-port")
    ap.add_argument("--subset", action="store_true")
    a = ap.parse_args(argv)
    missing = [p for p in PORTS if not Path(f"/sys/class/net/{p}").exists()]
    if missing:
        print(f"can_port.guest: no {', '.join(missing)}: run in tests/vm/run-in-vm --can kvaser", file=sys.stderr)
        return 2
    a.out.mkdir(parents=True, exist_ok=True)
    selection = SUBSET if a.subset else FULL
    run = {"subset": a.subset, "kernel": platform.release(), "sessions": {},
           "ports": {}}
    for name, absd_if, plant_if in SESSIONS:
        if absd_if != "vcan0":
            run["ports"]["before"] = ports()
        run["sessions"][name] = session(name, absd_if, plant_if, selection[name], a.out)
        if absd_if != "vcan0":
            run["ports"]["after"] = ports()
    for p in PORTS:
        for when in ("before", "after"):
            print(f"{p} {when}: {json.dumps(run['ports'][when][p])}")
    for p in PORTS:
        print(subprocess.run(["ip", "-s", "-d", "link", "show", "dev", p], capture_output=True, text=True).stdout,
              subprocess.run(["tc", "-s", "qdisc", "show", "dev", p], capture_output=True, text=True).stdout)
    (a.out / "run.json").write_text(json.dumps(run, indent=2) + "\n")
    rows = table.compare(run)
    for r in rows:
        print(f"can-port: {r['scenario']}: absd vcan0 {r['vcan0_m']!r} m, can0 {r['can0_m']!r} m "
              f"({'equal' if r['equal'] else 'DIFFERENT'}); no ABS vcan0 {r['vcan0_noabs_m']!r} m, can1 "
              f"{r['can1_noabs_m']!r} m ({'equal' if r['noabs_equal'] else 'DIFFERENT'})")
    bad = [n for n, s in run["sessions"].items() if s["rc"] != 0]
    if bad:
        print(f"can-port: pytest failed in session(s) {', '.join(bad)}")
    if not rows:
        print("can-port: no scenario in both sessions' figures")
    unequal = [r["scenario"] for r in rows if not (r["equal"] and r["noabs_equal"])]
    if unequal:
        print(f"can-port: FINDING: lockstep distances differ between vcan0 and can0/can1: {', '.join(unequal)}")
    return 0 if rows and not bad and not unequal else 1


if __name__ == "__main__":
    sys.exit(main())
