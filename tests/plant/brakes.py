"""Brake hydraulics: dead time, first-order lag, build/dump rate limits (bar/s), and the fallback.

Why a fallback inside the plant: a real hydraulic modulator hands the wheels back to the master
cylinder when its controller goes quiet; that behaviour is what makes a silent or killed absd
safe, so the fault tests need it modelled, not assumed.

Why this chain: a modulator's valves answer a command after a dead time (solenoid and pressure
wave), then the wheel cylinder follows with a lag, and the pump and valve orifices bound how fast
pressure can rise or fall, in bar/s whatever the brake's torque per bar. Each figure may differ
per axle (a value, or [front, rear]), because front and rear circuits differ in volume. The
target min(command, master cylinder), or the master cylinder in fallback, is delayed by the dead
time (a delay line of past targets, linearly interpolated so that a dead time need not be a
multiple of the step), the lag is discretised exactly (p += (target - p)(1 - exp(-dt/tau))) and
then rate limited, so the result does not depend on the step size for steps below tau.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

#: The figures that may be given per axle: a number, or [front, rear].
PER_AXLE = ("lag_s", "dead_time_s", "build_rate_bar_s", "dump_rate_bar_s")


def _axle(v, name: str, where: str) -> tuple[float, float]:
    if isinstance(v, (list, tuple)):
        if len(v) != 2:
            raise ValueError(f"{where}.{name}: a number or [front, rear], got {v!r}")
        f, r = v
    else:
        f = r = v
    for x in (f, r):
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise ValueError(f"{where}.{name}: expected numbers, got {v!r}")
    return float(f), float(r)


@dataclass
class BrakeParams:
    """Defaults: the plant's original 10 ms brake (tests/BUS-CONTRACT.md "Plant defaults")."""

    lag_s: float | tuple[float, float] = 0.010
    dead_time_s: float | tuple[float, float] = 0.0
    build_rate_bar_s: float | tuple[float, float] = 1000.0
    dump_rate_bar_s: float | tuple[float, float] = 1500.0
    fallback_after_s: float = 0.020  # no valid command for this long -> driver pressure

    def __post_init__(self):
        self.validate("[brakes]")

    def validate(self, where: str) -> None:
        for n in PER_AXLE:
            setattr(self, n, _axle(getattr(self, n), n, where))
        if min(self.lag_s) < 0 or min(self.dead_time_s) < 0 or max(self.dead_time_s) > 0.2:
            raise ValueError(f"{where}: lag_s >= 0 and dead_time_s in [0, 0.2] required")
        if min(self.build_rate_bar_s) <= 0 or min(self.dump_rate_bar_s) <= 0 or self.fallback_after_s < 0:
            raise ValueError(f"{where}: rates > 0 and fallback_after_s >= 0 required")

    @classmethod
    def from_dict(cls, d: dict, where: str = "[brakes]") -> "BrakeParams":
        from .params import kwargs_from_table

        p = cls(**kwargs_from_table(cls, d, where, HYDRAULICS, "hydraulics"))
        p.validate(where)
        return p

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def wheel(self, name: str) -> list[float]:
        """A per-axle figure as four per-wheel values, FL FR RL RR."""
        f, r = getattr(self, name)
        return [f, f, r, r]

    def describe(self) -> str:
        lag, dead = self.lag_s, self.dead_time_s
        one = lambda v, k: f"{v[0] * k:g}" if v[0] == v[1] else f"{v[0] * k:g}/{v[1] * k:g}"  # noqa: E731
        s = f"{one(lag, 1000)} ms"
        if max(dead) > 0:
            s += f" + {one(dead, 1000)} ms dead"
        return s + f", {one(self.build_rate_bar_s, 1)}/{one(self.dump_rate_bar_s, 1)} bar/s"


#: The matrix's hydraulics (issue 8): a fast modulator, the issue's 15 + 3 ms unit with
#: 1500/2500 bar/s, and a slow one. The slow unit also has lower rate limits (smaller valve
#: orifices go with slower valves): 1000/1500 bar/s, the plant's original rates.
HYDRAULICS: dict[str, BrakeParams] = {
    "10ms": BrakeParams(lag_s=0.010, dead_time_s=0.0, build_rate_bar_s=1500.0, dump_rate_bar_s=2500.0),
    "15+3ms": BrakeParams(lag_s=0.015, dead_time_s=0.003, build_rate_bar_s=1500.0, dump_rate_bar_s=2500.0),
    "25+5ms": BrakeParams(lag_s=0.025, dead_time_s=0.005, build_rate_bar_s=1000.0, dump_rate_bar_s=1500.0),
}


class Brakes:
    """Four wheel pressures (bar) following min(command, master cylinder) or the master cylinder."""

    def __init__(self, params: BrakeParams):
        self.p = params
        self.pressure = [0.0] * 4
        self.command: list[float] | None = None  # last valid command (bar)
        self.since_valid_s = math.inf  # plant time since the last valid command
        self.fallback = True  # True while the wheels follow the driver
        self._lag = params.wheel("lag_s")
        self._dead = params.wheel("dead_time_s")
        self._up = params.wheel("build_rate_bar_s")
        self._down = params.wheel("dump_rate_bar_s")
        self._hist: list[list[float]] = []  # past targets, newest last
        self._kdt = -1.0  # step size the lag factors below were computed for
        self._k = [1.0] * 4

    def on_command(self, pressures: list[float]) -> None:
        """A valid (CRC and alive checked) command arrived during this step."""
        self.command = pressures
        self.since_valid_s = 0.0

    def targets(self, mc_bar: float) -> list[float]:
        """Pressure each wheel is driven towards this step (before the dead time)."""
        if self.command is None or self.since_valid_s > self.p.fallback_after_s + 1e-9:
            self.fallback = True
            return [mc_bar] * 4
        self.fallback = False
        return [c if c < mc_bar else mc_bar for c in self.command]

    def _delayed(self, tgt: list[float], dt: float) -> list[float]:
        """The targets of dead_time ago (per wheel), from the delay line."""
        if max(self._dead) <= 0.0:
            return tgt
        h = self._hist
        h.append(tgt)
        keep = int(max(self._dead) / dt) + 2
        if len(h) > keep:
            del h[: len(h) - keep]
        out = []
        for i in range(4):
            steps = self._dead[i] / dt
            n = int(steps)
            f = steps - n
            a = h[max(0, len(h) - 1 - n)][i]
            b = h[max(0, len(h) - 2 - n)][i]
            out.append(a + (b - a) * f)
        return out

    def step(self, mc_bar: float, dt: float) -> list[float]:
        """Advance dt; returns the wheel pressures (bar) to hold during the next dt."""
        tgt = self._delayed(self.targets(mc_bar), dt)
        pr = self.pressure
        if dt != self._kdt:
            self._kdt = dt
            self._k = [1.0 - math.exp(-dt / lag) if lag > 0 else 1.0 for lag in self._lag]
        for i in range(4):
            k = self._k[i]
            up = self._up[i] * dt
            down = -self._down[i] * dt
            d = (tgt[i] - pr[i]) * k
            if d > up:
                d = up
            elif d < down:
                d = down
            pr[i] += d
        self.since_valid_s += dt
        return pr
