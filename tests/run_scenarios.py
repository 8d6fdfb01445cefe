#!/usr/bin/env python3
"""The main job: braking scenarios end to end on vcan0, with absd and without it.

Usage (from the repository root, where vcan0 exists; tests/main-job wraps it in tests/with-vcan):
    .venv/bin/python tests/run_scenarios.py [--all] [--plot] [--out out] [--scenario NAME ...]

For each scenario (default: the paper's four; --all: every file in tests/scenarios/) the plant
runs once without ABS (no absd process: conventional braking) and once against a freshly
started `absd run --config tests/e2e/absd-test.toml` in lockstep mode. It prints a markdown
table (stopping distance, ratio to the ideal v0^2/(2 g mu_peak) on uniform roads, lock time
above 15 km/h, max yaw) and writes <out>/<scenario>-{absd,noabs}.{json,csv}, <out>/<scenario>.png
(with --plot), <out>/<scenario>-report.html (absd report of <out>/<scenario>-capture.log),
<out>/summary.json and <out>/table.md. Exit status 0, or 69 when vcan0 or
`absd run` is unavailable.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests.plant import absd as absd_mod  # noqa: E402
from tests.plant import metrics, runner, scenario  # noqa: E402
from tests.report.capture import reported  # noqa: E402  (absd report per scenario)


def _f(x, fmt):
    return fmt % x if isinstance(x, (int, float)) else "–"


def table(rows: list[tuple]) -> str:
    out = ["| scenario | v0 (km/h) | ideal (m) | absd (m) | ratio | no ABS (m) | ratio | "
           "lock > 15 km/h, s (absd / no ABS) | max yaw, deg (absd / no ABS) | max lateral, m (absd / no ABS) |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for scn, a, n in rows:
        am, nm = (a.metrics if a else {}), n.metrics
        out.append(
            f"| {scn.name} | {scn.v0_mps * 3.6:.0f} | {_f(nm.get('ideal_distance_m'), '%.2f')} | "
            f"{_f(am.get('stop_distance_m'), '%.2f')} | {_f(am.get('ratio_to_ideal'), '%.3f')} | "
            f"{_f(nm.get('stop_distance_m'), '%.2f')} | {_f(nm.get('ratio_to_ideal'), '%.3f')} | "
            f"{_f(am.get('lock_time_max_s'), '%.3f')} / {_f(nm.get('lock_time_max_s'), '%.2f')} | "
            f"{_f(am.get('max_yaw_deg'), '%.1f')} / {_f(nm.get('max_yaw_deg'), '%.1f')} | "
            f"{_f(am.get('max_lateral_m'), '%.2f')} / {_f(nm.get('max_lateral_m'), '%.2f')} |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--all", action="store_true", help="every scenario, not just the paper's four")
    ap.add_argument("--scenario", action="append", default=[], help="run only this one (repeatable)")
    ap.add_argument("--plot", action="store_true", help="write a PNG per scenario")
    ap.add_argument("--out", default="out", help="output directory (default out)")
    ap.add_argument("--channel", default="vcan0")
    ap.add_argument("--no-absd", action="store_true", help="only the runs without ABS")
    a = ap.parse_args(argv)
    why = absd_mod.ensure_vcan(a.channel)
    if why:
        print(f"run_scenarios: {why}", file=sys.stderr)
        return 69
    if not a.no_absd:
        why = absd_mod.run_is_implemented(absd_mod.absd_bin())
        if why:
            print(f"run_scenarios: {why}", file=sys.stderr)
            return 69
    if a.scenario:
        scns = [scenario.load(n) for n in a.scenario]
    else:
        scns = scenario.all_scenarios(paper_only=not a.all)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    summary = {}
    for scn in scns:
        t0 = time.monotonic()
        n = runner.run(scenario.load(scn.source), "lockstep", channel=a.channel, daemon=False)
        metrics.write(n, out, "noabs")
        res = None
        if not a.no_absd:
            with reported(a.channel, out / f"{scn.name}-capture.log", out / f"{scn.name}-report.html",
                          absd_mod.absd_bin(), absd_mod.DEFAULT_CONFIG), absd_mod.Absd() as d:
                res = runner.run(scenario.load(scn.source), "lockstep", channel=a.channel, daemon=True)
                rc = d.stop(timeout=2.0)  # frame mode with no frames: handback would wait ~10 s
            res.metrics["absd_exit_status"] = rc
            metrics.write(res, out, "absd")
        if a.plot:
            from tests.plant import plot

            plot.figure(res or n, out / f"{scn.name}.png", baseline=n if res else None)
        rows.append((scn, res, n))
        summary[scn.name] = {"absd": res.metrics if res else None, "noabs": n.metrics}
        am = res.metrics if res else {}
        print(f"{scn.name}: absd {_f(am.get('stop_distance_m'), '%.2f')} m, no ABS "
              f"{n.metrics['stop_distance_m']:.2f} m, silent={am.get('daemon_silent')} "
              f"({time.monotonic() - t0:.0f} s)", file=sys.stderr, flush=True)
    md = table(rows)
    (out / "table.md").write_text(md + "\n")
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
