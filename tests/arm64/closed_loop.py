#!/usr/bin/env python3
"""The main job's four scenarios, the python plant against `absd lockstep` over the pipe, for
one absd binary (tests/arm64/compare runs it once for amd64 and once for arm64 under qemu-user).

Usage (from the repository root, with the project venv):
    .venv/bin/python tests/arm64/closed_loop.py OUT_DIR ABSD [--wrapper "CMD ARGS"]

For each paper scenario (tests/scenarios/*.toml with paper = true; the ones tests/main-job
runs) it writes into OUT_DIR:
  <scenario>.metrics.json  every metric of the run, floats as repr (all digits)
  <scenario>.trace.csv     the plant's 1 ms trace, floats as repr (not metrics.write's %.6g)
  <scenario>.in.log        the candump -L lines the plant sent to absd (a capture `absd
                           lockstep` can be fed again)
  <scenario>.out.log       the lines absd wrote back
and prints "<scenario> stop_distance_m <repr> ..." per scenario. --wrapper runs ABSD under a
command (split like a shell would), e.g. `--wrapper "qemu-aarch64 -L /usr/aarch64-linux-gnu"`.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests.plant import runner, scenario  # noqa: E402
from tests.plant.absd import DEFAULT_CONFIG  # noqa: E402
from tests.plant.pipe import AbsdPipe  # noqa: E402


class RecordingPipe(AbsdPipe):
    """AbsdPipe that keeps every line written to absd and every line read from it."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.sent: list[bytes] = []
        self.received: list[bytes] = []

    def _flush(self) -> None:
        self.sent.extend(self._pending)
        super()._flush()

    def _line(self, end: float):
        line = super()._line(end)
        if line is not None:
            self.received.append(line + b"\n")
        return line


def _cell(x) -> str:
    return repr(x) if isinstance(x, float) else str(x)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("absd", type=Path)
    ap.add_argument("--wrapper", default="", help="command line to run ABSD under")
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    for scn in scenario.all_scenarios(paper_only=True):
        p = RecordingPipe(DEFAULT_CONFIG, command=shlex.split(a.wrapper) + [str(a.absd)])
        try:
            res = runner.run_lockstep(scenario.load(scn.source), p, daemon=True)
        finally:
            rc = p.shutdown(timeout=30.0)
        res.metrics["absd_exit_status"] = rc
        stem = a.out / scn.name
        (stem.parent / f"{scn.name}.metrics.json").write_text(
            json.dumps(res.metrics, indent=1, sort_keys=True, default=repr) + "\n")
        with open(stem.parent / f"{scn.name}.trace.csv", "w") as f:
            f.write(",".join(res.columns) + "\n")
            for r in res.rows:
                f.write(",".join(_cell(x) for x in r) + "\n")
        (stem.parent / f"{scn.name}.in.log").write_bytes(b"".join(p.sent))
        (stem.parent / f"{scn.name}.out.log").write_bytes(b"".join(p.received))
        print(f"{scn.name} stop_distance_m {res.metrics.get('stop_distance_m')!r} "
              f"misses {res.metrics.get('missed_steps', res.stats.get('missed', '?'))} exit {rc}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
