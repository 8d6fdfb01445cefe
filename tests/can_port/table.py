"""docs/can-port.md's tables, written from a tests/can_port/run run's JSON.

    .venv/bin/python -m tests.can_port.table --out out/can-port [--subset] --write docs/can-port.md

tests/can_port/run leaves OUT/run.json (the guest's: both sessions' e2e figures, the driver's
figures of can0 and can1 before and after the can0 session; tests/can_port/guest.py) and
OUT/host.json (the host's wall time of the run and the commit). This prints the tables, or with
``--write`` replaces the block ``can-port`` (the whole run) or, with ``--subset``,
``can-port-subset`` (tests/run-all's step) between its markers (tests/doc_table.py). A run without
both sessions' figures, without a scenario in both, or without the driver's figures is an error,
and the file is then left as it was. A distance that differs is shown as "no" (it is a finding,
and the run failed); the table is still written.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests import doc_table  # noqa: E402

CMD = "`tests/can_port/run{}` (tests/can_port/table.py, from OUT/run.json)"
PORT_ROWS = (
    ("can state", "state"), ("berr counter tx / rx", ("berr_tx", "berr_rx")),
    ("restarts / bus errors / arbitration lost", ("restarts", "bus_error", "arbitration_lost")),
    ("error-warning / error-passive / bus-off", ("error_warning", "error_passive", "bus_off")),
    ("TX frames / errors / dropped", ("tx_packets", "tx_errors", "tx_dropped")),
    ("RX frames / errors / dropped / overruns", ("rx_packets", "rx_errors", "rx_dropped", "rx_over_errors")),
    ("qdisc requeues / drops", ("requeues", "qdisc_drops")),
)


def compare(run: dict) -> list[dict]:
    """One row per scenario that both sessions braked with absd (test_scenario's figures): its
    distances on vcan0 and on can0/can1, with absd and without, and whether each pair is equal
    to the last digit (the JSON's repr of the double: lockstep makes the run deterministic)."""
    s = run["sessions"]
    a, b = s["vcan0"]["summary"], s["can0"]["summary"]
    rows = []
    for name in sorted(set(a) & set(b)):
        ra, rb = a[name], b[name]
        if "absd" not in ra or "absd" not in rb:
            continue
        d = lambda r, k: r[k]["stop_distance_m"]  # noqa: E731
        bus = lambda r, k: r.get("bus", {}).get(k)  # noqa: E731
        rows.append({
            "scenario": name,
            "vcan0_m": d(ra, "absd"), "can0_m": d(rb, "absd"), "equal": d(ra, "absd") == d(rb, "absd"),
            "vcan0_noabs_m": d(ra, "noabs"), "can1_noabs_m": d(rb, "noabs"),
            "noabs_equal": d(ra, "noabs") == d(rb, "noabs"),
            "commands": (bus(ra, "commands"), bus(rb, "commands")),
            "missed_steps": (bus(ra, "missed_steps"), bus(rb, "missed_steps")),
            "tx_errors": (bus(ra, "absd_tx_errors"), bus(rb, "absd_tx_errors")),
        })
    return rows


def _m(x) -> str:
    """A distance as the run's JSON holds it (Python's shortest round-trip form of the double)."""
    return "–" if x is None else repr(x)


def _pair(p) -> str:
    return " / ".join("–" if x is None else str(x) for x in p)


def _delta(before, after) -> str:
    if isinstance(before, int) and isinstance(after, int) and not isinstance(before, bool):
        return f"{after - before}" if before == 0 else f"+{after - before} ({before} → {after})"
    return str(after) if before == after else f"{before} → {after}"


def _clock(host: dict) -> str:
    vt = host.get("virtual_time")
    if vt is None:
        return ""
    return " (guest on virtual time, -icount)" if vt else " (guest on the host's clock, --host-time)"


def render(run: dict, host: dict) -> str:
    """The two tables and the source line (KeyError / ValueError say what the run lacks)."""
    for k in ("vcan0", "can0"):
        if k not in run.get("sessions", {}):
            raise KeyError(f"run.json has no {k} session")
    for k in ("before", "after"):
        if k not in run.get("ports", {}):
            raise KeyError(f"run.json has no driver figures {k} the can0 session")
    rows = compare(run)
    if not rows:
        raise ValueError("no scenario braked with absd in both sessions")
    s = run["sessions"]
    out = ["| scenario (lockstep) | absd on vcan0 | absd on can0, plant on can1 | equal | no ABS on vcan0 "
           "| no ABS, plant on can1 | equal | commands vcan0 / can0 | absd tx_errors vcan0 / can0 |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['scenario']} | {_m(r['vcan0_m'])} m | {_m(r['can0_m'])} m | {'yes' if r['equal'] else '**no**'} "
                   f"| {_m(r['vcan0_noabs_m'])} m | {_m(r['can1_noabs_m'])} m | "
                   f"{'yes' if r['noabs_equal'] else '**no**'} | {_pair(r['commands'])} | {_pair(r['tx_errors'])} |")
    pb, pa = run["ports"]["before"], run["ports"]["after"]
    ports = sorted(pa)
    out += ["", "| driver (sja1000 / kvaser_pci), over the can0 session | " + " | ".join(ports) + " |",
            "|---|" + "---|" * len(ports)]
    for label, keys in PORT_ROWS:
        if isinstance(keys, str):
            cells = [_delta(pb[p][keys], pa[p][keys]) for p in ports]
        else:
            cells = [" / ".join(_delta(pb[p][k], pa[p][k]) for k in keys) for p in ports]
        out.append(f"| {label} | " + " | ".join(cells) + " |")
    cfg = pa[ports[0]]
    sess = "; ".join(f"{n}: pytest exit {v['rc']}, {v['guest_s']:.0f} s of guest time" for n, v in s.items())
    wall = host.get("wall_s")
    out += ["", f"Distances in metres, every digit the run's JSON holds; \"equal\" compares them to the last digit. "
                f"Ports at {cfg['bitrate']} bit/s, restart-ms {cfg['restart_ms']}, txqueuelen {cfg['txqlen']}, "
                f"qdisc {cfg['qdisc']}; a count shown as +N rose by N over the session. "
                f"Run: `{'tests/can_port/run --subset' if run.get('subset') else 'tests/can_port/run'}` "
                f"at {host.get('commit', '?')} ({host.get('date', '?')}), kernel {run.get('kernel', '?')}, "
                f"{'?' if wall is None else f'{wall:.0f}'} s on the host{_clock(host)}; {sess}."]
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.can_port.table", description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "can-port")
    ap.add_argument("--subset", action="store_true", help="write the block can-port-subset")
    ap.add_argument("--write", type=Path, help="replace the block in this Markdown file")
    a = ap.parse_args(argv)

    def load() -> str:
        run = json.loads((a.out / "run.json").read_text())
        if bool(run.get("subset")) != a.subset:
            raise ValueError(f"{a.out / 'run.json'} is {'a subset' if run.get('subset') else 'a whole'} run")
        host = json.loads((a.out / "host.json").read_text()) if (a.out / "host.json").exists() else {}
        return render(run, host)

    name = "can-port-subset" if a.subset else "can-port"
    return doc_table.run("tests.can_port.table", a.write, name, CMD.format(" --subset" if a.subset else ""), load)


if __name__ == "__main__":
    sys.exit(main())
