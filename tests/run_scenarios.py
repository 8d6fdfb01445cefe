#!/usr/bin/env python3
"""The main job: braking scenarios end to end on vcan0, with absd, without it and the oracle.

Usage (from the repository root, where vcan0 exists; tests/main-job wraps it in tests/with-vcan):
    .venv/bin/python tests/run_scenarios.py [--all] [--plot] [--out out] [--scenario NAME ...]
    .venv/bin/python tests/run_scenarios.py --transport pipe [--all]    # on the host, no vcan0
    .venv/bin/python tests/run_scenarios.py --no-scenarios --r13h pipe   # UN R13-H table only

For each scenario (default: the paper's four; --all: every file in tests/scenarios/) the plant
runs once without ABS (no absd process: conventional braking), once as the oracle (same plant,
same driver ramp, every wheel held at its surface's peak slip, actuator bypassed: no bus) and
once against a freshly started `absd run --config tests/e2e/absd-test.toml` in lockstep mode
(with --transport pipe: `absd lockstep` with that config over a pipe, the same frames without a
bus, for hosts without SocketCAN; the no-ABS run then sends no frames at all).
It prints a markdown table whose headline is absd's stopping distance over the oracle's, with
the ratio to the physical limit v0^2/(2 g mu_peak) (uniform roads) beside it, lock time above
15 km/h, max yaw and lateral offset, and writes <out>/<scenario>-{absd,noabs,oracle}.{json,csv},
<out>/<scenario>.png (with --plot), <out>/<scenario>-report.html (vcan transport: absd report of
<out>/<scenario>-capture.log), <out>/summary.json and <out>/table.md. With --r13h pipe|vcan
it also prints the UN R13-H Annex 6 table (tests/matrix/r13h.py; written to <out>/r13h.md).
Exit status 0, or 69 when vcan0 or `absd run` (or the R13-H transport) is unavailable.
"""

from __future__ import annotations

import argparse
import json
import platform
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
    out = ["| scenario | v0 (km/h) | oracle (m) | absd (m) | **absd / oracle** | ideal (m) | absd / ideal | "
           "no ABS (m) | no ABS / oracle | "
           "lock > 15 km/h, s (absd / no ABS) | max yaw, deg (absd / no ABS) | max lateral, m (absd / no ABS) |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for scn, a, n, o in rows:
        am, nm = (a.metrics if a else {}), n.metrics
        out.append(
            f"| {scn.name} | {scn.v0_mps * 3.6:.0f} | {_f(o.metrics.get('stop_distance_m'), '%.2f')} | "
            f"{_f(am.get('stop_distance_m'), '%.2f')} | **{_f(am.get('ratio_to_oracle'), '%.3f')}** | "
            f"{_f(nm.get('ideal_distance_m'), '%.2f')} | {_f(am.get('ratio_to_ideal'), '%.3f')} | "
            f"{_f(nm.get('stop_distance_m'), '%.2f')} | {_f(nm.get('ratio_to_oracle'), '%.3f')} | "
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
    ap.add_argument("--transport", choices=("vcan", "pipe"), default="vcan",
                    help="how absd is reached: vcan0 (absd run) or the lockstep pipe (absd lockstep)")
    ap.add_argument("--no-absd", action="store_true", help="only the runs without ABS (and the oracle)")
    ap.add_argument("--no-scenarios", action="store_true", help="no scenario runs (with --r13h: only that table)")
    ap.add_argument("--r13h", choices=("off", "pipe", "vcan"), default="off",
                    help="also the UN R13-H Annex 6 table, with absd over this transport")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes for the R13-H figures (pipe)")
    ap.add_argument("--md", type=Path,
                    help="also write the tables, with this command and the date, to this Markdown file")
    a = ap.parse_args(argv)
    a.cmd = ".venv/bin/python tests/run_scenarios.py " + " ".join(sys.argv[1:] if argv is None else argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    if a.no_scenarios:
        return r13h_table(a, out) if a.r13h != "off" else 0
    from tests.matrix import transport as tr

    why = absd_mod.ensure_vcan(a.channel) if a.transport == "vcan" else None
    if why:
        print(f"run_scenarios: {why}", file=sys.stderr)
        return 69
    if not a.no_absd:
        why = absd_mod.run_is_implemented(absd_mod.absd_bin()) if a.transport == "vcan" else tr.available("pipe")
        if why:
            print(f"run_scenarios: {why}", file=sys.stderr)
            return 69
    if a.scenario:
        scns = [scenario.load(n) for n in a.scenario]
    else:
        scns = scenario.all_scenarios(paper_only=not a.all)
    rows = []
    summary = {}
    for scn in scns:
        t0 = time.monotonic()
        if a.transport == "vcan":
            n = runner.run(scenario.load(scn.source), "lockstep", channel=a.channel, daemon=False)
        else:
            n = runner.run_lockstep(scenario.load(scn.source), None, daemon=False)
        o = runner.run_oracle(scenario.load(scn.source))
        metrics.write(o, out, "oracle")
        metrics.with_oracle(n.metrics, o.metrics)
        metrics.write(n, out, "noabs")
        res = None
        if not a.no_absd and a.transport == "pipe":
            res = tr.run_absd(scenario.load(scn.source), absd_mod.DEFAULT_CONFIG, "pipe")
        elif not a.no_absd:
            with reported(a.channel, out / f"{scn.name}-capture.log", out / f"{scn.name}-report.html",
                          absd_mod.absd_bin(), absd_mod.DEFAULT_CONFIG), absd_mod.Absd() as d:
                res = runner.run(scenario.load(scn.source), "lockstep", channel=a.channel, daemon=True)
                rc = d.stop(timeout=2.0)  # frame mode with no frames: handback would wait ~10 s
            res.metrics["absd_exit_status"] = rc
        if res is not None:
            metrics.with_oracle(res.metrics, o.metrics)
            metrics.write(res, out, "absd")
        if a.plot:
            from tests.plant import plot

            plot.figure(res or n, out / f"{scn.name}.png", baseline=n if res else None)
        rows.append((scn, res, n, o))
        summary[scn.name] = {"absd": res.metrics if res else None, "noabs": n.metrics, "oracle": o.metrics}
        am = res.metrics if res else {}
        print(f"{scn.name}: absd {_f(am.get('stop_distance_m'), '%.2f')} m, oracle "
              f"{o.metrics['stop_distance_m']:.2f} m, no ABS {n.metrics['stop_distance_m']:.2f} m, "
              f"silent={am.get('daemon_silent')} ({time.monotonic() - t0:.0f} s)", file=sys.stderr, flush=True)
    md = table(rows)
    (out / "table.md").write_text(md + "\n")
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
    print(md)
    where = "lockstep over vcan0 (absd run)" if a.transport == "vcan" else "lockstep over the pipe (absd lockstep)"
    _write_md(a, "# Braking scenarios: absd against the oracle and no ABS\n\n"
              f"{len(rows)} scenarios, {where}, absd with `tests/e2e/absd-test.toml`; oracle: the same car "
              "with every wheel held at its surface's peak slip.\n\n" + md + "\n")
    return r13h_table(a, out) if a.r13h != "off" else 0


def _write_md(a, text: str, append: bool = False) -> None:
    """--md: the tables as the command that measured them wrote them (docs/results.md links here)."""
    if a.md is None:
        return
    a.md.parent.mkdir(parents=True, exist_ok=True)
    if not append:
        text = (f"<!-- written by tests/run_scenarios.py --md; do not edit by hand -->\n"
                f"Command: `{a.cmd.strip()}` ({time.strftime('%Y-%m-%d')}, {platform.machine()}, "
                f"kernel {platform.release()}).\n\n" + text)
    with open(a.md, "a" if append else "w") as f:
        f.write(text)


def r13h_table(a, out: Path) -> int:
    """The UN R13-H Annex 6 table (tests/matrix/r13h.py) printed and written to <out>/r13h.md."""
    from tests.matrix import r13h
    from tests.matrix import transport as tr

    why = tr.available(a.r13h)
    if why:
        print(f"run_scenarios: R13-H over {a.r13h}: {why}", file=sys.stderr)
        return 69
    t0 = time.monotonic()
    rows = r13h.run(transport=a.r13h, jobs=a.jobs)
    md = (f"UN R13-H Annex 6 (tests/matrix/r13h.py, absd over {a.r13h}, hydraulics {r13h.HYD}, "
          f"{time.monotonic() - t0:.0f} s):\n\n" + r13h.table(rows))
    (out / "r13h.md").write_text(md + "\n")
    (out / "r13h.json").write_text(json.dumps(rows, indent=1, default=float) + "\n")
    print("\n" + md)
    _write_md(a, "\n## " + md + "\n", append=not a.no_scenarios)
    return 0


if __name__ == "__main__":
    sys.exit(main())
