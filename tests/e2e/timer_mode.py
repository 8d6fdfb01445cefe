"""One closed-loop timer-mode run on vcan0, with the figures that say whether it was real time.

Used by tests/e2e/test_braking.py (the 1 % comparison with lockstep) and by
tests/e2e/timer_spread.py (the same run repeated, its spread written to docs/results/timer-mode.md).

A run: candump -L captures absd's interface (vcan0 unless tests/e2e/ifaces.py says otherwise), absd starts with ``trigger = "timer"``, the realtime plant
(tests/plant/runner.py ``run_realtime``: plant time is the wall clock) brakes the scenario, absd
stops (SIGTERM) and its final loop statistics (lateness, compute) are read from its log. Rates
come from the capture's kernel timestamps: WHEEL_SPEEDS the plant sent, commands absd sent.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from tests.e2e.ifaces import ABSD, PLANT
from tests.plant import runner
from tests.plant.scenario import load

#: Below this many WHEEL_SPEEDS per second of (guest) clock the plant does not carry 1 kHz:
#: every pass then holds a sample for several steps and the run says nothing about absd.
TIMER_MIN_RATE = 900.0
#: The test config's wheel-speed timeout (supervisor.wheel_speed_timeout_periods x the 1 ms cycle).
#: A run in which the plant left WHEEL_SPEEDS out this long (the guest's vCPU stalled) is not
#: the premise of the comparison: absd then rightly times the wheels out (tests/e2e/test_braking.py
#: repeats such a run, timer_spread.py counts it apart).
WHEEL_TIMEOUT_MS = tomllib.loads((Path(__file__).parent / "absd-test.toml").read_text())[
    "supervisor"]["wheel_speed_timeout_periods"] * 1.0


def stalled(fig: dict) -> bool:
    """The run's plant left WHEEL_SPEEDS out for the wheel-speed timeout (``TimerRun.figures``)."""
    return fig["max_ws_gap_ms"] >= WHEEL_TIMEOUT_MS


def fell_behind(fig: dict) -> bool:
    """The run's plant fell behind its own clock and integrated steps on a held command (its
    ``catch_up_steps``): in the guest a run at 1 kHz has none, and a run with some is a plant that
    did not keep the closed loop the test compares (CI, 2026-12-25: opposite mu +1.64 % with 6
    steps caught up and a 3.9 ms gap, every absd figure clean; -0.03 % in the repeat)."""
    return (fig["catch_up_share"] or 0.0) > 0.0


def repeat(fig: dict) -> bool:
    """The run is not the comparison's premise and is repeated: it stalled or fell behind."""
    return stalled(fig) or fell_behind(fig)


_LATE = re.compile(r"lateness p50 ([\d.]+) us p99 ([\d.]+) us max ([\d.]+) us")
#: A wheel-speed input that came back during the stop (absd's log): each one was a fault while
#: the plant kept sending, i.e. a wheel without ABS on legitimate traffic. The fault at the end
#: of the stop (the plant stops sending) never recovers and is not counted.
_WHEEL_BACK = re.compile(r"wheel speed \w+: recovered at step \d+(?: \((\d+) similar suppressed\))?")


@dataclass
class TimerRun:
    name: str
    result: object  # runner.RunResult
    wall_s: float
    wheel_speeds_per_s: float
    commands_per_s: float
    lateness_us: dict = field(default_factory=dict)  # p50, p99, max of absd's loop
    wheel_recoveries: int = 0  # wheel-speed faults mid-stop (_WHEEL_BACK)
    wheel_log: list = field(default_factory=list)  # absd's log lines on wheel-speed faults
    max_ws_gap_ms: float = 0.0  # the longest the plant left WHEEL_SPEEDS out (candump's stamps)

    @property
    def metrics(self) -> dict:
        return self.result.metrics

    def figures(self, lockstep_m: float) -> dict:
        m, st = self.result.metrics, self.result.stats
        steps = len(self.result.rows)
        fallback = sum(r[self.result.columns.index("fallback")] for r in self.result.rows)
        return {
            "timer_distance_m": m["stop_distance_m"],
            "lockstep_distance_m": lockstep_m,
            "rel_err": m["stop_distance_m"] / lockstep_m - 1.0,
            "plant_steps": steps,
            "wall_s": self.wall_s,
            "plant_passes": st.get("passes"),
            "catch_up_share": (st.get("catch_up_steps", 0) / steps) if steps else None,
            "max_lag_ms": st.get("max_lag_ms"),
            "wheel_speeds_per_s": self.wheel_speeds_per_s,
            "commands_per_s": self.commands_per_s,
            "missed_steps": m["missed_steps"],
            "fallback_steps": fallback,
            "absd_lateness_us": self.lateness_us,
            "wheel_faults_mid_stop": self.wheel_recoveries,
            "max_ws_gap_ms": self.max_ws_gap_ms,
        }


def _rate(times: list[float]) -> float:
    return (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 and times[-1] > times[0] else 0.0


def run(name: str, start_absd, capture_path) -> TimerRun:
    """One timer-mode stop of scenario ``name``; ``start_absd(trigger)`` returns a tests.plant.absd.Absd."""
    # Every earlier test's output not yet on the host (the QEMU guest mounts it 9p cache=loose
    # and writes back lazily): written now, not by the kernel's flusher mid-stop on the guest's
    # one vCPU, the likely cause of the plant's 4-8 ms gaps in the first timer runs after the
    # lockstep scenarios of a whole suite (issue 23; none came with this sync).
    os.sync()
    f = open(capture_path, "w")
    dump = subprocess.Popen(["candump", "-L", ABSD], stdout=f, stderr=subprocess.PIPE)
    try:
        time.sleep(0.3)
        d = start_absd("timer")
        t0 = time.monotonic()
        res = runner.run(load(name), "realtime", channel=PLANT, daemon=True)
        wall = time.monotonic() - t0
        d.stop(timeout=5.0)
    finally:
        dump.send_signal(signal.SIGINT)
        dump.wait(10)
        f.close()
    lines = [ln.split() for ln in capture_path.read_text().splitlines()]
    ws = [float(p[0].strip("()")) for p in lines if len(p) == 3 and p[2].startswith("0A0#")]
    cmd = [float(p[0].strip("()")) for p in lines if len(p) == 3 and p[2].startswith("100#")]
    late = {}
    log = d.log_text()
    mt = _LATE.search(log)
    if mt:
        late = {"p50": float(mt[1]), "p99": float(mt[2]), "max": float(mt[3])}
    back = sum(1 + int(m[1] or 0) for m in _WHEEL_BACK.finditer(log))
    wheel_log = [ln for ln in log.splitlines() if "wheel speed" in ln and "first valid" not in ln]
    gap = max((b - a for a, b in zip(ws, ws[1:])), default=0.0) * 1e3
    return TimerRun(name, res, wall, _rate(ws), _rate(cmd), late, back, wheel_log, gap)


def describe(name: str, fig: dict) -> str:
    late = fig["absd_lateness_us"]
    opt = lambda v, f: "-" if v is None else format(v, f)  # noqa: E731
    share = fig["catch_up_share"]
    return (f"{name}: timer {fig['timer_distance_m']:.2f} m vs lockstep {fig['lockstep_distance_m']:.2f} m "
            f"({100 * fig['rel_err']:+.2f} %), plant {fig['plant_steps']} steps in {fig['wall_s']:.1f} s "
            f"({opt(fig['plant_passes'], 'd')} passes, {opt(share and 100 * share, '.1f')} % caught up, max lag "
            f"{opt(fig['max_lag_ms'], '.0f')} ms), WHEEL_SPEEDS {fig['wheel_speeds_per_s']:.0f}/s, commands "
            f"{fig['commands_per_s']:.0f}/s, absd lateness p50/p99/max {late.get('p50', '-')}/{late.get('p99', '-')}/"
            f"{late.get('max', '-')} us, missed steps {fig['missed_steps']}, fallback steps {fig['fallback_steps']}, "
            f"wheel faults mid-stop {fig['wheel_faults_mid_stop']} (longest WHEEL_SPEEDS gap "
            f"{fig['max_ws_gap_ms']:.1f} ms)")
