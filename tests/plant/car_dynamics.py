"""Four-wheel planar car: body (longitudinal, lateral, yaw), wheel spin, load transfer.

Why this integrator: the wheel-slip dynamics are stiff (at 1 m/s on dry asphalt the slip time
constant is ~0.1 ms) while the body is slow, so each 1 ms plant step is split into a few
substeps (default 2) in which every wheel is advanced with a linearly implicit Euler step in its
own tyre force (exact stiffness of the friction-circle law along omega) and the body with
explicit Euler on the forces of that substep. This is unconditionally stable for the wheels down
to standstill and costs one tyre evaluation per wheel per substep, which keeps a step at roughly
0.1 ms of plain-float Python (no numpy: per-step array overhead would dominate).

Load transfer is quasi-static (CG height over wheelbase/track) on accelerations passed through
a first-order lag that stands in for the pitch/roll dynamics of the suspension and breaks the
algebraic loop between load and force.

Substeps: 2 per 1 ms is the default because the e2e suite runs this Python in a TCG guest where
every bytecode counts; against 8 substeps it changes stopping distances by 0.03-0.2 % (measured
on five scenarios, conventional and slip-controlled), far inside every tolerance the suite uses. Aerodynamic drag and rolling resistance are left out so
the uniform-road ideal stopping distance v0^2/(2 g mu_peak) is the physical limit of this car.

Frames: body x forward, y left, yaw counter-clockwise; ground X along the initial heading, Y to
the left. Wheel order FL, FR, RL, RR.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .road import Road
from .tyre import contact_forces

G = 9.81
WHEELS = ("FL", "FR", "RL", "RR")


@dataclass
class VehicleParams:
    """Defaults: the sheet's 1230 kg hatchback (tests/BUS-CONTRACT.md "Plant defaults")."""

    mass_kg: float = 1230.0
    wheel_radius_m: float = 0.31
    wheel_inertia_kgm2: float = 0.6
    cg_height_m: float = 0.55
    wheelbase_m: float = 2.6
    cg_to_front_m: float = 1.1
    track_m: float = 1.5
    yaw_inertia_kgm2: float = 1800.0
    brake_gain_front_nm_per_bar: float = 20.0
    brake_gain_rear_nm_per_bar: float = 12.0
    steering_ratio: float = 16.0
    load_transfer_lag_s: float = 0.02
    v_eps_mps: float = 0.3  # slip denominator floor (slip is singular at standstill)
    substeps: int = 2  # see the module doc: 2 vs 8 changes stopping distances by < 0.2 %
    # The brakes' actual torque per bar over the data sheet's (issue 17): one factor for all
    # wheels or [FL, FR, RL, RR]. absd is configured with the data sheet (brake_gains); the
    # plant brakes with actual_brake_gains, so a factor != 1 is a misconfigured absd.
    brake_gain_factor: float | tuple[float, float, float, float] = 1.0

    @classmethod
    def from_dict(cls, d: dict, where: str = "[vehicle]") -> "VehicleParams":
        """Overrides from a scenario table; unknown keys are an error naming the key."""
        from .params import kwargs_from_table
        from .car_catalogue import DATA_SHEETS

        p = cls(**kwargs_from_table(cls, d, where, {n: s.vehicle for n, s in DATA_SHEETS.items()}, "vehicle"))
        if p.substeps < 1 or p.mass_kg <= 0 or p.wheel_radius_m <= 0 or p.wheel_inertia_kgm2 <= 0:
            raise ValueError(f"{where}: substeps >= 1 and positive mass, radius, inertia required")
        if not (0.0 < p.cg_to_front_m < p.wheelbase_m):
            raise ValueError(f"{where}: cg_to_front_m must lie inside the wheelbase")
        try:
            p.gain_factors()
        except ValueError as e:
            raise ValueError(f"{where}.brake_gain_factor: {e}") from None
        return p

    def static_loads(self) -> list[float]:
        """Static normal load per wheel (N), FL FR RL RR."""
        b = self.wheelbase_m - self.cg_to_front_m
        front = self.mass_kg * G * b / self.wheelbase_m / 2.0
        rear = self.mass_kg * G * self.cg_to_front_m / self.wheelbase_m / 2.0
        return [front, front, rear, rear]

    def brake_gains(self) -> list[float]:
        """The data sheet's torque per bar, FL FR RL RR (what absd is configured with)."""
        f, r = self.brake_gain_front_nm_per_bar, self.brake_gain_rear_nm_per_bar
        return [f, f, r, r]

    def gain_factors(self) -> list[float]:
        """brake_gain_factor as four per-wheel factors (each in (0, 10])."""
        k = self.brake_gain_factor
        ks = list(k) if isinstance(k, (list, tuple)) else [k] * 4
        if len(ks) != 4 or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not 0.0 < x <= 10.0
                               for x in ks):
            raise ValueError(f"a factor in (0, 10] or four of them [FL, FR, RL, RR], not {k!r}")
        return [float(x) for x in ks]

    def actual_brake_gains(self) -> list[float]:
        """The torque per bar the plant's brakes really have: data sheet x factor."""
        return [g * k for g, k in zip(self.brake_gains(), self.gain_factors())]


class Vehicle:
    """State and one-step integration. All public state is plain floats / lists of floats."""

    def __init__(self, params: VehicleParams, road: Road, v0: float):
        self.p = params
        self.road = road
        a = params.cg_to_front_m
        b = params.wheelbase_m - a
        h = params.track_m / 2.0
        self.wx = [a, a, -b, -b]
        self.wy = [h, -h, h, -h]
        self.fz_static = params.static_loads()
        self.X = 0.0
        self.Y = 0.0
        self.psi = 0.0
        self.u = v0
        self.v = 0.0
        self.r = 0.0
        self.omega = [v0 / params.wheel_radius_m] * 4
        self.ax = 0.0  # sensor accelerations (body frame, m/s^2), last substep
        self.ay = 0.0
        self.ax_f = 0.0  # lagged accelerations for load transfer
        self.ay_f = 0.0
        self.distance = 0.0
        # per-wheel outputs of the last substep (for traces and metrics)
        self.slip = [0.0] * 4
        self.fz = list(self.fz_static)
        self.fx = [0.0] * 4
        self.mu_true = [0.0] * 4  # surface curve at the wheel's longitudinal slip
        self.curves = [road.base] * 4
        self.tb = [0.0] * 4  # brake torque applied in the last substep (N m)
        self.gains = params.actual_brake_gains()
        # called after every substep as hook(t_end, h, omega_before, omega_after): the tone-ring
        # sensors integrate the wheel angle at the integrator's own resolution (sensors.py)
        self.substep_hook = None

    def normal_loads(self) -> list[float]:
        p = self.p
        m, hcg, L, t = p.mass_kg, p.cg_height_m, p.wheelbase_m, p.track_m
        a = p.cg_to_front_m
        b = L - a
        dlong = m * self.ax_f * hcg / L / 2.0  # ax < 0 when braking: front gains
        dlat_f = m * (b / L) * self.ay_f * hcg / t  # ay > 0 (left): right wheels gain
        dlat_r = m * (a / L) * self.ay_f * hcg / t
        s = self.fz_static
        fz = [
            s[0] - dlong - dlat_f,
            s[1] - dlong + dlat_f,
            s[2] + dlong - dlat_r,
            s[3] + dlong + dlat_r,
        ]
        return [f if f > 0.0 else 0.0 for f in fz]

    def step(self, pressures: list[float], steer_rad: float, t: float, dt: float,
             hold: tuple[float | None, list[float]] | None = None) -> None:
        """Advance dt seconds with wheel pressures (bar, held) and front wheel angle steer_rad.

        hold = (slip, tb_max): the oracle's brake instead of the pressures. In every substep each
        wheel gets the torque that puts its longitudinal slip exactly at ``slip`` (None: the peak
        slip of the curve under that wheel at that moment) at the end of the substep, solved from
        the same linearly implicit wheel equation the integrator uses, limited to [0, tb_max[i]]
        (the driver's torque: a wheel whose driver cannot reach the slip gets the driver's).
        The torques applied are left in ``tb``.
        """
        p = self.p
        n = p.substeps
        h = dt / n
        R = p.wheel_radius_m
        J = p.wheel_inertia_kgm2
        m = p.mass_kg
        Iz = p.yaw_inertia_kgm2
        veps = p.v_eps_mps
        gains = self.gains
        if hold is None:
            tb = [gains[i] * pressures[i] for i in range(4)]
            self.tb = tb
            hold_slip = tb_max = None
        else:
            hold_slip, tb_max = hold
            tb = self.tb
        cd = math.cos(steer_rad)
        sd = math.sin(steer_rad)
        wx, wy = self.wx, self.wy
        road = self.road
        uniform = road.kind == "uniform"
        lag = h / p.load_transfer_lag_s if p.load_transfer_lag_s > 0 else 1.0
        if lag > 1.0:
            lag = 1.0
        hR2_J = h * R * R / J
        omega = self.omega
        slip = self.slip
        fxs = self.fx
        curves = self.curves
        hook = self.substep_hook
        for j in range(n):
            if hook is not None:
                before = omega[:]
            u, v, r = self.u, self.v, self.r
            psi = self.psi
            cpsi = math.cos(psi)
            spsi = math.sin(psi)
            fz = self.normal_loads()
            sfx = sfy = mz = 0.0
            for i in range(4):
                xi, yi = wx[i], wy[i]
                vxw = u - r * yi
                vyw = v + r * xi
                if i < 2:
                    vxw, vyw = vxw * cd + vyw * sd, vyw * cd - vxw * sd
                if uniform:
                    curve = road.base
                else:
                    curve = road.curve_at(self.X + xi * cpsi - yi * spsi, self.Y + xi * spsi + yi * cpsi, t)
                curves[i] = curve
                w0 = omega[i]
                fx, fy, dfx, sx = contact_forces(curve, fz[i], vxw, vyw, w0 * R, veps)
                # J dw/dt = -R fx - Tb (brake opposes rotation; wheels do not spin backwards),
                # linearly implicit in the tyre force.
                stiff = hR2_J * dfx
                den = 1.0 + stiff if stiff > 0.0 else 1.0
                if tb_max is not None:
                    lam = curve.peak()[0] if hold_slip is None else hold_slip
                    # omega*R that gives slip lam at the wheel's next ground speed (slip's
                    # denominator floored at v_eps as in contact_forces)
                    vn = vxw + self.ax * h
                    wr = vn * (1.0 - lam) if vn > veps else vn - lam * veps
                    q = -R * fx - J * ((wr if wr > 0.0 else 0.0) / R - w0) * den / h
                    tb[i] = 0.0 if q < 0.0 else (tb_max[i] if q > tb_max[i] else q)
                w1 = w0 + h * (-R * fx - tb[i]) / J / den
                omega[i] = w1 if w1 > 0.0 else 0.0
                slip[i] = sx
                fxs[i] = fx
                if i < 2:
                    fx, fy = fx * cd - fy * sd, fx * sd + fy * cd
                sfx += fx
                sfy += fy
                mz += xi * fy - yi * fx
            ax = sfx / m
            ay = sfy / m
            self.X += (u * cpsi - v * spsi) * h
            self.Y += (u * spsi + v * cpsi) * h
            self.psi = psi + r * h
            self.distance += math.sqrt(u * u + v * v) * h
            self.u = u + (ax + v * r) * h
            self.v = v + (ay - u * r) * h
            self.r = r + mz / Iz * h
            self.ax, self.ay = ax, ay
            self.ax_f += (ax - self.ax_f) * lag
            self.ay_f += (ay - self.ay_f) * lag
            self.fz = fz
            if hook is not None:
                hook(t + (j + 1) * h, h, before, omega)
        mus = self.mu_true
        for i in range(4):
            mus[i] = curves[i].mu(slip[i])

    def speed(self) -> float:
        """Ground speed (m/s)."""
        return math.hypot(self.u, self.v)
