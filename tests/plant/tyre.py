"""Tyre curves of two families (Burckhardt, magic formula) and the combined-slip force law.

Why two families: absd was developed against Burckhardt curves (the paper's numerical runs use
them, so the plant has the same seven surfaces with the sheet's coefficients), and a controller
tuned on one family of curves can fail on another whose peak sits elsewhere. The magic formula
(Pacejka-type, mu(s) = D sin(C atan(B s - E (B s - atan B s)))) is the other family; its dry,
wet, snow and ice coefficients are the widely reproduced longitudinal set tabulated in MathWorks'
"Tire-Road Interaction (Magic Formula)" documentation (wet peaks at slip 0.088, below 0.10), plus
a loose-gravel curve fitted for a peak at slip 0.40 with a slow fall beyond it (locked-wheel
friction 90 % of the peak, as the wedge of gravel in front of a sliding tyre keeps it high).
"peak 0.85" style surfaces are a curve scaled so that its maximum equals the requested value
(the peak slip does not move).

Combined slip uses the slip-velocity form of the friction circle, for both families alike: the
sliding velocity of the contact patch, normalised by the wheel's ground speed, gives a resultant
slip s; the force has magnitude mu(s)*Fz and points against the sliding velocity. That one law
gives the longitudinal curve when the wheel runs straight, cornering stiffness mu'(0)*Fz per
radian at small slip angles, and the physically right behaviour of a locked wheel (friction
against the direction of travel, no lateral guidance), which is what makes a locked car spin on
split mu.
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

#: Magic-formula coefficients (B, C, D, E). Peaks (slip, mu): dry (0.180, 1.00), wet
#: (0.088, 0.82), snow (0.311, 0.30), ice (0.389, 0.10), gravel (0.403, 0.65).
MF_SURFACES: dict[str, tuple[float, float, float, float]] = {
    "mf_dry": (10.0, 1.9, 1.0, 0.97),
    "mf_wet": (12.0, 2.3, 0.82, 1.0),
    "mf_snow": (5.0, 2.0, 0.3, 1.0),
    "mf_ice": (4.0, 2.0, 0.1, 1.0),
    "mf_gravel": (4.3, 1.5, 0.65, 0.0),
}

#: Resultant slip above which a curve is held constant (sliding faster than the wheel's ground
#: speed, e.g. a locked wheel moving sideways; both families are fitted on [0, 1]).
S_MAX = 1.0


class Curve:
    """Common part of the families: mu(s), dmu(s), the peak (cached) and scaling.

    Subclasses implement ``_mu_dmu(s)`` for s in [0, S_MAX] (one evaluation gives both, which
    is what the implicit wheel step needs) and ``scaled(k)`` (the curve times k).
    """

    name: str

    def _mu_dmu(self, s: float) -> tuple[float, float]:  # pragma: no cover - abstract
        raise NotImplementedError

    def scaled(self, k: float) -> "Curve":  # pragma: no cover - abstract
        raise NotImplementedError

    def mu_dmu(self, s: float) -> tuple[float, float]:
        """(mu, d mu/d s) at resultant slip s >= 0 (held constant beyond S_MAX)."""
        if s > S_MAX:
            return self._mu_dmu(S_MAX)[0], 0.0
        return self._mu_dmu(s)

    def mu(self, s: float) -> float:
        """Friction coefficient at slip s (|s| used, held constant beyond S_MAX)."""
        s = abs(s)
        return self._mu_dmu(S_MAX if s > S_MAX else s)[0]

    def dmu(self, s: float) -> float:
        """d mu / d s (0 beyond S_MAX, where the curve is held)."""
        s = abs(s)
        return 0.0 if s > S_MAX else self._mu_dmu(s)[1]

    def peak(self) -> tuple[float, float]:
        """(slip, mu) of the maximum over [0, S_MAX] (computed once)."""
        pk = self.__dict__.get("_peak")
        if pk is None:
            pk = self._find_peak()
            object.__setattr__(self, "_peak", pk)
        return pk

    def _find_peak(self) -> tuple[float, float]:
        """Grid search then golden-section refinement on the bracket (both families are
        unimodal on [0, 1] or monotonic, when the peak is S_MAX)."""
        n = 2000
        best = max(range(n + 1), key=lambda i: self._mu_dmu(i * S_MAX / n)[0])
        lo = max(0.0, (best - 1) * S_MAX / n)
        hi = min(S_MAX, (best + 1) * S_MAX / n)
        g = (math.sqrt(5.0) - 1.0) / 2.0
        for _ in range(80):
            a = hi - g * (hi - lo)
            b = lo + g * (hi - lo)
            if self._mu_dmu(a)[0] < self._mu_dmu(b)[0]:
                lo = a
            else:
                hi = b
        s = 0.5 * (lo + hi)
        return s, self._mu_dmu(s)[0]

    def scaled_to_peak(self, peak_mu: float) -> "Curve":
        """The same curve scaled so that its maximum is peak_mu."""
        return self.scaled(peak_mu / self.peak()[1])

    @property
    def family(self) -> str:
        return type(self).__name__


@dataclass(frozen=True)
class Burckhardt(Curve):
    """mu(s) = c1*(1 - exp(-c2*s)) - c3*s, for s in [0, 1]."""

    c1: float
    c2: float
    c3: float
    name: str = ""

    def _mu_dmu(self, s: float) -> tuple[float, float]:
        e = math.exp(-self.c2 * s)
        return self.c1 * (1.0 - e) - self.c3 * s, self.c1 * self.c2 * e - self.c3

    def _find_peak(self) -> tuple[float, float]:
        if self.c3 <= 0.0:
            s = S_MAX
        else:
            ratio = self.c1 * self.c2 / self.c3
            s = math.log(ratio) / self.c2 if ratio > 1.0 else 0.0
            s = min(max(s, 0.0), S_MAX)
        return s, self._mu_dmu(s)[0]

    def scaled(self, k: float) -> "Burckhardt":
        return Burckhardt(self.c1 * k, self.c2, self.c3 * k, f"{self.name}@{k * self.peak()[1]:g}")


@dataclass(frozen=True)
class MagicFormula(Curve):
    """mu(s) = D sin(C atan(B s - E (B s - atan(B s)))), for s in [0, 1]."""

    B: float
    C: float
    D: float
    E: float
    name: str = ""

    def _mu_dmu(self, s: float) -> tuple[float, float]:
        B, C, D, E = self.B, self.C, self.D, self.E
        x = B * s
        ax = math.atan(x)
        phi = x - E * (x - ax)
        a = C * math.atan(phi)
        dphi = B * (1.0 - E + E / (1.0 + x * x))
        return D * math.sin(a), D * math.cos(a) * C / (1.0 + phi * phi) * dphi

    def scaled(self, k: float) -> "MagicFormula":
        return MagicFormula(self.B, self.C, self.D * k, self.E, f"{self.name}@{k * self.peak()[1]:g}")


def surface(name: str, peak: float | None = None) -> Curve:
    """A named surface of either family, optionally scaled to a peak friction."""
    if name in SURFACES:
        c1, c2, c3 = SURFACES[name]
        curve: Curve = Burckhardt(c1, c2, c3, name)
    elif name in MF_SURFACES:
        B, C, D, E = MF_SURFACES[name]
        curve = MagicFormula(B, C, D, E, name)
    else:
        known = sorted(SURFACES) + sorted(MF_SURFACES)
        raise ValueError(f"unknown surface {name!r} (known: {', '.join(known)})") from None
    if peak is not None:
        if not (0.0 < peak < 3.0):
            raise ValueError(f"peak friction {peak} out of range (0, 3)")
        curve = curve.scaled_to_peak(peak)
    return curve


def contact_forces(
    curve: Curve, fz: float, vx: float, vy: float, omega_r: float, v_eps: float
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
    mu, dmu = curve.mu_dmu(sr)
    k = mu * fz / sr
    fx = -k * sx
    fy = -k * sy
    # d fx / d sx at fixed sy, times d sx / d(omega r) = -1/den.
    ux2 = (sx * sx) / (sr * sr)
    dfx_dsx = -fz * (dmu * ux2 + mu / sr * (1.0 - ux2))
    return fx, fy, -dfx_dsx / den, sx
