"""Burckhardt tyre curves and the combined-slip force law.

Why this shape: the paper's numerical runs use Burckhardt curves, so the plant uses the same
seven surfaces with the sheet's coefficients; "peak 0.85" style surfaces are a curve scaled so
that its maximum equals the requested value (the peak slip does not move). Combined slip uses
the slip-velocity form of the friction circle: the sliding velocity of the contact patch,
normalised by the wheel's ground speed, gives a resultant slip s; the force has magnitude
mu(s)*Fz and points against the sliding velocity. That one law gives the longitudinal curve
when the wheel runs straight, cornering stiffness (c1*c2 - c3)*Fz per radian at small slip
angles, and the physically right behaviour of a locked wheel (friction against the direction of
travel, no lateral guidance), which is what makes a locked car spin on split mu.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Burckhardt coefficients (c1, c2, c3) from the reference sheet.
SURFACES: dict[str, tuple[float, float, float]] = {
    "dry_asphalt": (1.2801, 23.99, 0.52),
    "wet_asphalt": (0.857, 33.822, 0.347),
    "dry_concrete": (1.1973, 25.168, 0.5373),
    "cobblestone_dry": (1.3713, 6.4565, 0.6691),
    "cobblestone_wet": (0.4004, 33.708, 0.1204),
    "snow": (0.1946, 94.129, 0.0646),
    "ice": (0.05, 306.39, 0.0),
}

#: Resultant slip above which the curve is held constant (sliding faster than the wheel's
#: ground speed, e.g. a locked wheel moving sideways; Burckhardt curves are fitted on [0, 1]).
S_MAX = 1.0


@dataclass(frozen=True)
class Burckhardt:
    """mu(s) = c1*(1 - exp(-c2*s)) - c3*s, for s in [0, 1]."""

    c1: float
    c2: float
    c3: float
    name: str = ""

    def mu(self, s: float) -> float:
        """Friction coefficient at slip s (|s| used, held constant beyond S_MAX)."""
        s = abs(s)
        if s > S_MAX:
            s = S_MAX
        return self.c1 * (1.0 - math.exp(-self.c2 * s)) - self.c3 * s

    def dmu(self, s: float) -> float:
        """d mu / d s (0 beyond S_MAX, where the curve is held)."""
        s = abs(s)
        if s > S_MAX:
            return 0.0
        return self.c1 * self.c2 * math.exp(-self.c2 * s) - self.c3

    def peak(self) -> tuple[float, float]:
        """(slip, mu) of the maximum over [0, 1]."""
        if self.c3 <= 0.0:
            s = S_MAX
        else:
            ratio = self.c1 * self.c2 / self.c3
            s = math.log(ratio) / self.c2 if ratio > 1.0 else 0.0
            s = min(max(s, 0.0), S_MAX)
        return s, self.mu(s)

    def scaled_to_peak(self, peak_mu: float) -> "Burckhardt":
        """The same curve scaled so that its maximum is peak_mu."""
        k = peak_mu / self.peak()[1]
        return Burckhardt(self.c1 * k, self.c2, self.c3 * k, f"{self.name}@{peak_mu:g}")


def surface(name: str, peak: float | None = None) -> Burckhardt:
    """A named surface of the sheet, optionally scaled to a peak friction."""
    try:
        c1, c2, c3 = SURFACES[name]
    except KeyError:
        raise ValueError(
            f"unknown surface {name!r} (known: {', '.join(sorted(SURFACES))})"
        ) from None
    curve = Burckhardt(c1, c2, c3, name)
    if peak is not None:
        if not (0.0 < peak < 3.0):
            raise ValueError(f"peak friction {peak} out of range (0, 3)")
        curve = curve.scaled_to_peak(peak)
    return curve


def contact_forces(
    curve: Burckhardt, fz: float, vx: float, vy: float, omega_r: float, v_eps: float
) -> tuple[float, float, float, float]:
    """Tyre forces in the wheel frame and the longitudinal stiffness for the implicit step.

    vx, vy: contact-patch velocity in the wheel frame (m/s); omega_r: circumferential speed.
    Returns (fx, fy, dfx_domega_r, s_x): forces on the car (N), the derivative of fx with
    respect to omega*r (N s/m, >= 0 below the peak) and the longitudinal slip used.
    """
    den = vx if vx > v_eps else (-vx if -vx > v_eps else v_eps)
    sx = (vx - omega_r) / den
    sy = vy / den
    sr = math.hypot(sx, sy)
    if sr < 1e-9:
        d0 = curve.dmu(0.0)
        return 0.0, 0.0, fz * d0 / den, sx
    if sr > S_MAX:
        mu = curve.mu(S_MAX)
        dmu = 0.0
    else:
        e = math.exp(-curve.c2 * sr)
        mu = curve.c1 * (1.0 - e) - curve.c3 * sr
        dmu = curve.c1 * curve.c2 * e - curve.c3
    k = mu * fz / sr
    fx = -k * sx
    fy = -k * sy
    # d fx / d sx at fixed sy, times d sx / d(omega r) = -1/den.
    ux2 = (sx * sx) / (sr * sr)
    dfx_dsx = -fz * (dmu * ux2 + mu / sr * (1.0 - ux2))
    return fx, fy, -dfx_dsx / den, sx
