"""The timer-mode comparison repeated: its spread, against the plant's real-time figures.

    tests/with-vcan .venv/bin/python -m tests.e2e.timer_spread --runs 10 [--scenario split_mu ...]
        [--out out/timer-spread] [--table docs/results/timer-mode.md]

Per scenario (default: the main job's four paper scenarios) one lockstep run (absd in frame
mode, deterministic) and ``--runs`` timer-mode runs (tests/e2e/timer_mode.py); each timer run's
distance is compared with the lockstep one. Writes every run's figures to OUT/runs.json and, with
``--table``, a Markdown table of the distribution (min, median, max of the error; the plant's
pass rate, caught-up share and worst lag; absd's lateness) so that the table is the output of the
run that measured it (issue 23). Runs where the plant fed fewer than TIMER_MIN_RATE wheel-speed
frames per second are reported and left out of the distribution, as the test skips them.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests.e2e import timer_mode  # noqa: E402
from tests.plant import absd as absd_mod  # noqa: E402
from tests.plant import runner  # noqa: E402
from tests.plant.scenario import all_scenarios, load  # noqa: E402


def _start(trigger: str):
    return absd_mod.Absd(absd_mod.DEFAULT_CONFIG, absd_mod.absd_bin(), trigger=trigger)


def lockstep_distance(name: str) -> float:
    d = _start("frame")
    try:
        res = runner.run(load(name), "lockstep", channel="vcan0", daemon=True)
    finally:
        d.stop(timeout=2.0)
    return res.metrics["stop_distance_m"]


def table(by_name: dict[str, list[dict]], runs: int, cmd: str) -> str:
    rows = []
    for name, figs in by_name.items():
        fed = [f for f in figs if f["wheel_speeds_per_s"] >= timer_mode.TIMER_MIN_RATE]
        ok = [f for f in fed if not timer_mode.stalled(f)]
        stalled = ", ".join(f"{100 * f['rel_err']:+.2f} % ({f['max_ws_gap_ms']:.1f} ms)"
                            for f in fed if timer_mode.stalled(f)) or "none"
        if not ok:
            rows.append(f"| {name} | 0 of {len(figs)} | - | - | - | - | - | - | - | - | {stalled} |")
            continue
        err = sorted(100 * f["rel_err"] for f in ok)
        rate = [(f["plant_passes"] or f["plant_steps"]) / f["wall_s"] for f in ok]
        share = [100 * (f["catch_up_share"] or 0) for f in ok]
        lag = [f["max_lag_ms"] or 0.0 for f in ok]
        p99 = [f["absd_lateness_us"].get("p99", float("nan")) for f in ok]
        mx = [f["absd_lateness_us"].get("max", float("nan")) for f in ok]
        within = sum(1 for e in err if abs(e) <= 1.0)
        rows.append(
            f"| {name} | {len(ok)} of {len(figs)} | {err[0]:+.2f} / {statistics.median(err):+.2f} / {err[-1]:+.2f} "
            f"| {within} of {len(ok)} | {min(rate):.0f}-{max(rate):.0f} | {statistics.median(share):.1f} (max {max(share):.1f}) "
            f"| {max(lag):.0f} | {statistics.median(p99):.0f} | {max(mx):.0f} "
            f"| {sum(1 for f in ok if f.get('wheel_faults_mid_stop'))} of {len(ok)} | {stalled} |")
    head = (
        "<!-- written by tests/e2e/timer_spread.py; do not edit by hand -->\n"
        "# Timer mode against lockstep: spread over repeated runs\n\n"
        f"Command: `{cmd}` ({runs} timer-mode runs per scenario; {time.strftime('%Y-%m-%d')}, "
        f"{platform.machine()}, kernel {platform.release()}).\n\n"
        "Each run: absd with `trigger = \"timer\"` at 1 kHz against the realtime plant on vcan0 (plant time is the "
        "wall clock; a pass that comes late integrates the steps it missed), compared with the same stop in "
        "lockstep (`trigger = \"frame\"`). Error = timer distance / lockstep distance - 1. A wheel fault mid-stop is a wheel-speed input "
        "that faulted and came back while the plant kept sending (absd's log): a wheel without ABS on "
        "legitimate traffic. Runs whose plant fed "
        f"fewer than {timer_mode.TIMER_MIN_RATE:.0f} WHEEL_SPEEDS/s are not counted (the test skips them), nor are "
        f"runs in which the plant left WHEEL_SPEEDS out for the wheel-speed timeout "
        f"({timer_mode.WHEEL_TIMEOUT_MS:.0f} ms; the guest stalled, absd rightly timed the wheels out, the test "
        "repeats such a run): their error and longest gap are in the last column.\n\n"
        "| scenario | runs counted | error min / median / max (%) | within 1 % | plant passes/s | steps caught up, "
        "median % | worst plant lag (ms) | absd lateness p99, median of runs (us) | absd lateness max (us) "
        "| runs with a wheel fault mid-stop | runs with a plant stall (error, longest gap) |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|\n")
    return head + "\n".join(rows) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=10)
    p.add_argument("--scenario", action="append", help="scenario name (repeatable; default: the paper's four)")
    p.add_argument("--out", type=Path, default=ROOT / "out" / "timer-spread")
    p.add_argument("--table", type=Path, help="write the Markdown table here")
    a = p.parse_args(argv)
    why = absd_mod.ensure_vcan("vcan0")
    if why:
        print(f"timer_spread: no vcan0: {why}", file=sys.stderr)
        return 69
    if subprocess.run(["which", "candump"], capture_output=True).returncode != 0:
        print("timer_spread: candump (can-utils) not installed", file=sys.stderr)
        return 69
    names = a.scenario or [s.name for s in all_scenarios(paper_only=True)]
    a.out.mkdir(parents=True, exist_ok=True)
    by_name: dict[str, list[dict]] = {}
    for name in names:
        lock = lockstep_distance(name)
        by_name[name] = []
        for k in range(a.runs):
            run = timer_mode.run(name, _start, a.out / f"capture-{name}-{k}.log")
            fig = run.figures(lock)
            by_name[name].append(fig)
            print(f"run {k + 1}/{a.runs} " + timer_mode.describe(name, fig), flush=True)
    (a.out / "runs.json").write_text(json.dumps(by_name, indent=2) + "\n")
    cmd = "tests/with-vcan .venv/bin/python -m tests.e2e.timer_spread " + " ".join(argv or sys.argv[1:])
    text = table(by_name, a.runs, cmd.strip())
    print(text)
    if a.table:
        a.table.parent.mkdir(parents=True, exist_ok=True)
        a.table.write_text(text)
        print(f"written: {a.table}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
