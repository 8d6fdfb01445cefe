"""Frame loss and a gateway stall (issue 18, item 5): what absd does when input frames go missing.

    .venv/bin/python -m tests.matrix.frame_loss [--scenarios high_mu,...] [--json F] [--write F]

Each of the main job's scenarios runs against absd over the lockstep pipe (``absd lockstep``,
tests/plant/pipe.py) in timer mode at 1 kHz, as a car runs it (the test config,
tests/e2e/absd-test.toml, with ``trigger = "timer"``), once per case:

- ``none``: every frame arrives;
- ``loss 1 %``, ``5 %``, ``20 %``: each input frame (WHEEL_SPEEDS, VEHICLE_MOTION, DRIVER_BRAKE)
  lost with that probability, independently (the plant's ``faults.loss``: the frame is built and
  dropped, so its alive counter moves on as a lost frame's does);
- ``stall 100 ms``: from 1.0 s after brake onset no input frame for 100 ms, then all of them at
  once (``faults.stall``: a gateway whose queue stalled; over the pipe they arrive with one stamp).

For each: the commands the plant received, how long the brakes were on the plant's fallback
(no valid command for 20 ms: conventional braking), the wheel-seconds absd reported a wheel
DEGRADED (driver pressure on that wheel), whether absd judged an input message compromised
(its log), and the stopping distance against the case without loss. The table is written by this
command (``--write``, between its ``table:frame-loss`` markers, tests/doc_table.py) from the run's
figures.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests import doc_table  # noqa: E402
from tests.plant import runner  # noqa: E402
from tests.plant.absd import DEFAULT_CONFIG  # noqa: E402
from tests.plant.car_dynamics import WHEELS  # noqa: E402
from tests.plant.scenario import load  # noqa: E402

SCENARIOS = ("high_mu", "opposite_mu", "split_mu", "wet_cobblestone")
CASES = (("none", {}), ("loss 1 %", {"loss": 0.01}), ("loss 5 %", {"loss": 0.05}),
         ("loss 20 %", {"loss": 0.20}), ("stall 100 ms", {"stall_after_s": 1.0, "stall_ms": 100.0}))
DEGRADED = 2
NAME = "frame-loss"
COMMAND = "python -m tests.matrix.frame_loss --write docs/results/frame-loss.md"


def figures(res, log: str) -> dict:
    """The case's figures from a run and absd's log."""
    ci = {c: i for i, c in enumerate(res.columns)}
    braking = [r for r in res.rows if r[0] >= 0.0]
    dt = runner.DT
    compromised = sorted(set(re.findall(r"(\w[\w ]*): not trusted, its message shows ([^;]+);", log)))
    return {
        "distance_m": res.metrics["stop_distance_m"],
        "commands": res.metrics.get("commands"),
        "frames_lost": res.stats.get("frames_lost", 0),
        "frames_stalled": res.stats.get("frames_stalled", 0),
        "fallback_s": round(sum(dt for r in braking if r[ci["fallback"]] == 1), 4),
        "degraded_wheel_s": round(sum(dt for r in braking for w in WHEELS
                                      if r[ci[f"state_{w}"]] == DEGRADED), 4),
        "compromised": [f"{a}: {b}" for a, b in compromised],
        "lock_time_max_s": res.metrics.get("lock_time_max_s"),
    }


def run_case(name: str, faults: dict) -> dict:
    from tests.plant.pipe import AbsdPipe

    scn = load(name)
    scn.faults = replace(scn.faults, **faults)
    p = AbsdPipe(DEFAULT_CONFIG, trigger="timer")
    try:
        res = runner.run_lockstep(scn, p, daemon=True)
        log = p.log_text()
    finally:
        p.shutdown(timeout=10.0)
    return figures(res, log)


def run(scenarios) -> dict:
    out = {}
    for name in scenarios:
        out[name] = {}
        for case, faults in CASES:
            out[name][case] = f = run_case(name, faults)
            print(f"{name:16s} {case:13s} {f['distance_m']:8.3f} m  commands {f['commands']}  "
                  f"fallback {f['fallback_s']:.3f} s  degraded {f['degraded_wheel_s']:.3f} wheel-s  "
                  f"compromised {len(f['compromised'])}", flush=True)
    return out


def _compromised(lines: list[str]) -> str:
    """"no", or the inputs absd distrusted grouped by why ("wheel speed fl, fr, rl, rr: second
    sender")."""
    if not lines:
        return "no"
    by: dict[str, list[str]] = {}
    for line in lines:
        what, _, why = line.partition(": ")
        short = why[why.find("(") + 1:why.rfind(")")] if "(" in why else why
        by.setdefault(short, []).append(what)
    parts = []
    for why, whats in by.items():
        wheels = [w.removeprefix("wheel speed ") for w in whats if w.startswith("wheel speed ")]
        rest = [w for w in whats if not w.startswith("wheel speed ")]
        names = rest + ([f"wheel speed {', '.join(wheels)}"] if wheels else [])
        parts.append(f"{', '.join(names)}: {why}")
    return "; ".join(parts)


def _ratio(f: dict, base: dict) -> str:
    return f"{f['distance_m'] / base['distance_m']:.3f}" if base["distance_m"] else "–"


def table(results: dict) -> str:
    """The table's rows (the block between its markers, tests/doc_table.py)."""
    lines = ["| scenario | case | frames lost / held | commands | brakes on fallback | wheel DEGRADED | "
             "input judged compromised | distance | / no loss |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, cases in results.items():
        base = cases["none"]
        for case, f in cases.items():
            lost = f["frames_lost"] or f["frames_stalled"]
            comp = _compromised(f["compromised"])
            lines.append(f"| {name} | {case} | {lost} | {f['commands']} | {f['fallback_s']:.3f} s | "
                         f"{f['degraded_wheel_s']:.3f} wheel-s | {comp} | {f['distance_m']:.3f} m | "
                         f"{_ratio(f, base)} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--json", type=Path, help="write the figures here")
    ap.add_argument("--from-json", type=Path, help="write the table from a run's figures, no run")
    ap.add_argument("--write", type=Path, help="rewrite this document's frame-loss table")
    a = ap.parse_args(argv)
    if a.from_json:
        results = json.loads(a.from_json.read_text())
    else:
        results = run([s for s in a.scenarios.split(",") if s])
    if a.json:
        a.json.write_text(json.dumps(results, indent=1))
    return doc_table.run("tests.matrix.frame_loss", a.write, NAME, f"`{COMMAND}`", lambda: table(results))


if __name__ == "__main__":
    sys.exit(main())
