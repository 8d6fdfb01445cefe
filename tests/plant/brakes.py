"""Brake hydraulics: first-order lag with build/dump rate limits, and the fallback.

Why a fallback inside the plant: a real hydraulic modulator hands the wheels back to the master
cylinder when its controller goes quiet; that behaviour is what makes a silent or killed absd
safe, so the fault tests need it modelled, not assumed. The lag is discretised exactly
(p += (target - p) * (1 - exp(-dt/tau))) and then rate limited, so the result does not depend
on the step size for steps below tau.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields


@dataclass
class BrakeParams:
    lag_s: float = 0.010
    build_rate_bar_s: float = 1000.0
    dump_rate_bar_s: float = 1500.0
    fallback_after_s: float = 0.020  # no valid command for this long -> driver pressure

    @classmethod
    def from_dict(cls, d: dict, where: str = "[brakes]") -> "BrakeParams":
        names = {f.name for f in fields(cls)}
        for k in d:
            if k not in names:
                raise ValueError(f"{where}: unknown key {k!r} (known: {', '.join(sorted(names))})")
        p = cls(**d)
        if p.lag_s < 0 or p.build_rate_bar_s <= 0 or p.dump_rate_bar_s <= 0 or p.fallback_after_s < 0:
            raise ValueError(f"{where}: lag >= 0, rates > 0 and fallback_after_s >= 0 required")
        return p


class Brakes:
    """Four wheel pressures (bar) following min(command, master cylinder) or the master cylinder."""

    def __init__(self, params: BrakeParams):
        self.p = params
        self.pressure = [0.0] * 4
        self.command: list[float] | None = None  # last valid command (bar)
        self.since_valid_s = math.inf  # plant time since the last valid command
        self.fallback = True  # True while the wheels follow the driver

    def on_command(self, pressures: list[float]) -> None:
        """A valid (CRC and alive checked) command arrived during this step."""
        self.command = pressures
        self.since_valid_s = 0.0

    def targets(self, mc_bar: float) -> list[float]:
        """Pressure each wheel is driven towards this step."""
        if self.command is None or self.since_valid_s > self.p.fallback_after_s + 1e-9:
            self.fallback = True
            return [mc_bar] * 4
        self.fallback = False
        return [c if c < mc_bar else mc_bar for c in self.command]

    def step(self, mc_bar: float, dt: float) -> list[float]:
        """Advance dt; returns the wheel pressures (bar) to hold during the next dt."""
        tgt = self.targets(mc_bar)
        p = self.p
        k = 1.0 - math.exp(-dt / p.lag_s) if p.lag_s > 0 else 1.0
        up = p.build_rate_bar_s * dt
        down = -p.dump_rate_bar_s * dt
        pr = self.pressure
        for i in range(4):
            d = (tgt[i] - pr[i]) * k
            if d > up:
                d = up
            elif d < down:
                d = down
            pr[i] += d
        self.since_valid_s += dt
        return pr
