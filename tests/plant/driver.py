"""The driver: a panic stop on the pedal, and either a straight wheel or a lane keeper.

Why this lane keeper: UN R13-H judges split-mu braking by the steering correction a driver needs
in the first 2 s, so the driver has to be a closed-loop one that reports its steering-wheel
angle. It is a preview driver (lateral offset of a point a fixed time ahead plus heading)
with a reaction lag and a steering-rate limit, about what a trained test driver does; it is
deliberately not a perfect controller, so that a spinning car still spins.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields


@dataclass
class DriverParams:
    mc_max_bar: float = 150.0
    ramp_s: float = 0.2
    steering: str = "straight"  # or "lane_keeping"
    preview_s: float = 0.8
    preview_min_m: float = 4.0
    gain_rad_per_m: float = 0.08  # road-wheel angle per metre of previewed lateral error
    yaw_rate_gain_s: float = 0.1
    lag_s: float = 0.1
    max_rate_deg_s: float = 600.0  # steering-wheel rate limit
    max_angle_deg: float = 540.0  # steering-wheel angle limit

    @classmethod
    def from_dict(cls, d: dict, where: str = "[driver]") -> "DriverParams":
        names = {f.name for f in fields(cls)}
        for k in d:
            if k not in names:
                raise ValueError(f"{where}: unknown key {k!r} (known: {', '.join(sorted(names))})")
        p = cls(**d)
        if p.steering not in ("straight", "lane_keeping"):
            raise ValueError(f"{where}: steering must be 'straight' or 'lane_keeping', not {p.steering!r}")
        if not (0.0 < p.mc_max_bar <= 409.5) or p.ramp_s < 0:
            raise ValueError(f"{where}: mc_max_bar in (0, 409.5] and ramp_s >= 0 required")
        return p


class Driver:
    def __init__(self, params: DriverParams, steering_ratio: float):
        self.p = params
        self.ratio = steering_ratio
        self.sw_deg = 0.0  # steering-wheel angle, positive = left

    def master_cylinder(self, t: float) -> float:
        """Master-cylinder pressure (bar) at t seconds after brake onset (0 before)."""
        if t < 0.0:
            return 0.0
        p = self.p
        if p.ramp_s <= 0.0 or t >= p.ramp_s:
            return p.mc_max_bar
        return p.mc_max_bar * t / p.ramp_s

    def pedal(self, t: float) -> bool:
        return t >= 0.0

    def steer(self, Y: float, psi: float, u: float, r: float, dt: float) -> float:
        """Update and return the front road-wheel angle (rad) from the lane state."""
        p = self.p
        if p.steering == "straight":
            self.sw_deg = 0.0
            return 0.0
        d = max(p.preview_min_m, p.preview_s * max(u, 0.0))
        err = Y + d * math.sin(psi)
        delta = -p.gain_rad_per_m * err - p.yaw_rate_gain_s * r
        want = math.degrees(delta) * self.ratio
        want = max(-p.max_angle_deg, min(p.max_angle_deg, want))
        k = dt / p.lag_s if p.lag_s > 0 else 1.0
        step = (want - self.sw_deg) * min(k, 1.0)
        lim = p.max_rate_deg_s * dt
        step = max(-lim, min(lim, step))
        self.sw_deg += step
        return math.radians(self.sw_deg / self.ratio)
