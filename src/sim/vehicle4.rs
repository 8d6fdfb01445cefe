//! Four-wheel straight-line braking simulator, to test the reference-speed estimator (and the
//! controllers) in all-wheel ABS stops.
//!
//! The quarter car cannot test the estimator: it has one wheel, and the estimator's difficulty
//! is that under ABS *all* wheels slip at once. This model keeps only what matters for that:
//! - a rigid body moving in a straight line (no yaw, no pitch dynamics) with quasi-static load
//!   transfer: the axle loads follow the deceleration instantly. The deceleration depends on the
//!   loads and the loads on the deceleration; for a given set of wheel frictions the pair is
//!   solved in closed form (`D = g (μF b + μR a) / (L - h (μF - μR))`, μF/μR the mean friction
//!   of the front/rear wheels, a/b the CG's distances to the front/rear axle), so there is no
//!   algebraic loop and no lag;
//! - four wheels with rotational dynamics `J ω' = r Fx - Tb`, Burckhardt friction per wheel
//!   from the road segment under that wheel's axle (front and rear cross a mu jump 2.6 m apart);
//! - per-wheel brake torque from the controllers, sampled at their own period (zero-order hold),
//!   through an optional first-order lag;
//! - the whole state integrated with RK4 at `plant_dt_s` (default 10 kHz). The wheel dynamics
//!   become stiff at low speed (`∂ω'/∂ω ~ r² Fz μ'(λ) / (J v)`), so each plant step is split
//!   into as many RK4 substeps as needed to keep `h·|∂ω'/∂ω| <= 2`; that only happens in the
//!   last metres of a stop.
//!
//! The controllers are fed either the true speed or the *estimated* reference speed (closed
//! loop through [`crate::estimate::ReferenceSpeed`]); the accelerometer reading given to the
//! estimator is the instantaneous acceleration at the sampling instant (an ideal sensor), plus
//! an optional bias and white noise.

use super::tyre::Burckhardt;
use super::G;
use crate::control::{
    ControlConfigError, Controller, ControllerConfig, StepInput, WheelController, WheelParams,
};
use crate::estimate::{RefSpeedConfig, RefSpeedInput, ReferenceSpeed};

/// Body and wheel parameters (defaults: the sheet's 1230 kg hatchback, tests/BUS-CONTRACT.md).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VehicleParams {
    /// Total mass (kg).
    pub mass_kg: f64,
    /// Rolling radius of every wheel (m).
    pub wheel_radius_m: f64,
    /// Inertia of every wheel (kg m²).
    pub wheel_inertia_kgm2: f64,
    /// Height of the centre of gravity (m).
    pub cg_height_m: f64,
    /// Wheelbase (m).
    pub wheelbase_m: f64,
    /// Distance from the front axle back to the centre of gravity (m).
    pub cg_behind_front_m: f64,
}

impl Default for VehicleParams {
    fn default() -> Self {
        VehicleParams {
            mass_kg: 1230.0,
            wheel_radius_m: 0.31,
            wheel_inertia_kgm2: 0.6,
            cg_height_m: 0.55,
            wheelbase_m: 2.6,
            cg_behind_front_m: 1.1,
        }
    }
}

impl VehicleParams {
    /// Static normal load of each wheel (N), FL FR RL RR.
    pub fn static_loads_n(&self) -> [f64; 4] {
        self.loads_n(0.0)
    }

    /// Normal load of each wheel (N) at deceleration `decel` (m/s², positive when braking).
    pub fn loads_n(&self, decel: f64) -> [f64; 4] {
        let (m, l, h) = (self.mass_kg, self.wheelbase_m, self.cg_height_m);
        let a = self.cg_behind_front_m;
        let b = l - a;
        let front = (m * (G * b + decel * h) / l).clamp(0.0, m * G);
        let rear = m * G - front;
        [front / 2.0, front / 2.0, rear / 2.0, rear / 2.0]
    }

    /// The deceleration (m/s²) that wheel frictions `mu` produce, with load transfer.
    pub fn deceleration(&self, mu: &[f64; 4]) -> f64 {
        let (l, h) = (self.wheelbase_m, self.cg_height_m);
        let a = self.cg_behind_front_m;
        let b = l - a;
        let mu_f = 0.5 * (mu[0] + mu[1]);
        let mu_r = 0.5 * (mu[2] + mu[3]);
        // The denominator stays near L for any physical mu; bound it for arbitrary curves.
        let den = (l - h * (mu_f - mu_r)).max(0.1 * l);
        G * (mu_f * b + mu_r * a) / den
    }
}

/// What the controllers get as vehicle speed.
#[derive(Clone, Debug, PartialEq)]
pub enum SpeedFeed {
    /// The true speed (the paper's "full state" assumption).
    True,
    /// The estimate of [`ReferenceSpeed`] with this configuration, without ground speed.
    Estimated(RefSpeedConfig),
}

/// One run's settings.
#[derive(Clone, Debug, PartialEq)]
pub struct Vehicle4Config {
    /// Body and wheels.
    pub vehicle: VehicleParams,
    /// Initial speed (m/s); the wheels start free-rolling.
    pub v0_mps: f64,
    /// Time (s) rolling freely before the driver brakes (lets the estimator learn ax offsets).
    pub cruise_s: f64,
    /// Driver demand per wheel at full pedal (N m), FL FR RL RR. Default 3000 front, 1800 rear
    /// (150 bar times 20 / 12 N m/bar): every wheel locks without ABS on every surface.
    pub driver_max_torque_nm: [f64; 4],
    /// Time (s) of the driver's linear ramp from 0 to full demand. Default 0.2.
    pub driver_ramp_s: f64,
    /// First-order brake lag (s); `None` = ideal actuator.
    pub brake_lag_s: Option<f64>,
    /// Plant integration step (s). Default 1e-4 (10 kHz).
    pub plant_dt_s: f64,
    /// Controller (and estimator) period (s). Default 1e-3.
    pub control_dt_s: f64,
    /// The run ends when the speed is below this (m/s). Default 0.01.
    pub stop_speed_mps: f64,
    /// The run ends at this time (s) even if the car still moves. Default 200.
    pub max_time_s: f64,
    /// Speed given to the controllers.
    pub feed: SpeedFeed,
    /// Bias added to the accelerometer reading (m/s²).
    pub ax_bias_mps2: f64,
    /// Standard deviation of white noise added to the accelerometer reading (m/s²).
    pub ax_noise_mps2: f64,
    /// Seed of the noise generator.
    pub noise_seed: u64,
    /// Give the estimator no accelerometer at all.
    pub no_ax: bool,
    /// Estimation errors are scored only above this true speed (m/s). Default 2.
    pub score_above_mps: f64,
    /// Record a [`TraceRow`] every control step.
    pub trace: bool,
}

impl Default for Vehicle4Config {
    fn default() -> Self {
        Vehicle4Config {
            vehicle: VehicleParams::default(),
            v0_mps: 10.0,
            cruise_s: 0.0,
            driver_max_torque_nm: [3000.0, 3000.0, 1800.0, 1800.0],
            driver_ramp_s: 0.2,
            brake_lag_s: None,
            plant_dt_s: 1e-4,
            control_dt_s: 1e-3,
            stop_speed_mps: 0.01,
            max_time_s: 200.0,
            feed: SpeedFeed::Estimated(RefSpeedConfig::default()),
            ax_bias_mps2: 0.0,
            ax_noise_mps2: 0.0,
            noise_seed: 1,
            no_ax: false,
            score_above_mps: 2.0,
            trace: false,
        }
    }
}

/// A stretch of road starting `from_m` metres ahead of the car's initial CG position.
#[derive(Clone, Debug)]
pub struct RoadSegment {
    /// Start of the segment (m, road coordinate; the CG starts at 0).
    pub from_m: f64,
    /// Its friction curve.
    pub curve: Burckhardt,
}

/// What the brake law sees for one wheel at one control step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LawInput {
    /// Wheel index (FL FR RL RR).
    pub wheel: usize,
    /// Wheel angular speed (rad/s).
    pub omega_radps: f64,
    /// Vehicle speed given to the controller (true or estimated, per [`SpeedFeed`]).
    pub v_ref_mps: f64,
    /// Driver demand for this wheel (N m).
    pub driver_torque_nm: f64,
    /// Control period (s).
    pub dt_s: f64,
}

/// Result of one run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Vehicle4Result {
    /// Distance travelled from the start of braking (m).
    pub stopping_distance_m: f64,
    /// Time from the start of braking to the stop (s).
    pub stopping_time_s: f64,
    /// Whether the car stopped before `max_time_s`.
    pub stopped: bool,
    /// Worst |v_est - v| / v while braking with v above `score_above_mps`.
    pub worst_rel_error: f64,
    /// Signed error (m/s) and true speed where that worst relative error occurred.
    pub worst_error_mps: f64,
    /// True speed at the worst relative error (m/s).
    pub worst_error_at_mps: f64,
    /// Time (s) during which some wheel had slip > 0.95 above 15 km/h (lock).
    pub lock_time_s: f64,
    /// Control steps taken.
    pub control_steps: u64,
    /// One row per control step if [`Vehicle4Config::trace`].
    pub trace: Vec<TraceRow>,
}

/// The state at one control step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TraceRow {
    /// Time (s).
    pub t_s: f64,
    /// True speed (m/s).
    pub v_mps: f64,
    /// Speed given to the controllers (m/s).
    pub v_ref_mps: f64,
    /// Accelerometer reading given to the estimator (m/s²).
    pub ax_mps2: f64,
    /// Wheel speeds ω·r (m/s).
    pub wheel_mps: [f64; 4],
    /// Commanded brake torques (N m).
    pub torque_nm: [f64; 4],
}

/// Plant state.
#[derive(Clone, Copy, Debug, Default)]
struct State {
    x: f64,
    v: f64,
    omega: [f64; 4],
    torque: [f64; 4],
}

impl State {
    fn axpy(&self, h: f64, d: &State) -> State {
        let mut s = *self;
        s.x += h * d.x;
        s.v += h * d.v;
        for i in 0..4 {
            s.omega[i] += h * d.omega[i];
            s.torque[i] += h * d.torque[i];
        }
        s
    }
}

/// Slip with the usual regularisation near standstill (braking and driving side).
fn slip(v: f64, wheel_speed: f64) -> f64 {
    let den = v.max(wheel_speed).max(1e-3);
    ((v - wheel_speed) / den).clamp(-1.0, 1.0)
}

/// xorshift64* with Box-Muller: deterministic noise without a dependency.
struct Noise(u64);

impl Noise {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        ((self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn gaussian(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

struct Plant<'a> {
    p: VehicleParams,
    road: &'a [RoadSegment],
    lag: Option<f64>,
}

impl Plant<'_> {
    /// The curve under a point of the road.
    fn curve_at(&self, pos: f64) -> &Burckhardt {
        let mut c = &self.road[0].curve;
        for seg in self.road {
            if pos >= seg.from_m {
                c = &seg.curve;
            }
        }
        c
    }

    /// The curves under the four wheels for CG position `x`.
    fn curves(&self, x: f64) -> [&Burckhardt; 4] {
        let front = self.curve_at(x + self.p.cg_behind_front_m);
        let rear = self.curve_at(x + self.p.cg_behind_front_m - self.p.wheelbase_m);
        [front, front, rear, rear]
    }

    fn mus(&self, s: &State, curves: &[&Burckhardt; 4]) -> [f64; 4] {
        let r = self.p.wheel_radius_m;
        let mut mu = [0.0; 4];
        for i in 0..4 {
            let l = slip(s.v, s.omega[i] * r);
            mu[i] = curves[i].mu(l);
        }
        mu
    }

    fn derivative(&self, s: &State, curves: &[&Burckhardt; 4], cmd: &[f64; 4]) -> State {
        let p = &self.p;
        let mu = self.mus(s, curves);
        let decel = p.deceleration(&mu);
        let fz = p.loads_n(decel);
        let mut d = State {
            x: s.v.max(0.0),
            ..State::default()
        };
        let fx_total: f64 = (0..4).map(|i| mu[i] * fz[i]).sum();
        d.v = -fx_total / p.mass_kg;
        if s.v <= 0.0 && d.v < 0.0 {
            d.v = 0.0;
        }
        for i in 0..4 {
            let tb = if self.lag.is_some() {
                s.torque[i]
            } else {
                cmd[i]
            };
            let net = p.wheel_radius_m * mu[i] * fz[i] - tb.max(0.0);
            d.omega[i] = if s.omega[i] <= 0.0 && net < 0.0 {
                0.0
            } else {
                net / p.wheel_inertia_kgm2
            };
            if let Some(tau) = self.lag {
                d.torque[i] = (cmd[i] - s.torque[i]) / tau;
            }
        }
        d
    }

    /// RK4 substeps needed for step `h` from state `s`: keeps `h * |∂ω'/∂ω|` below 2, with
    /// the friction slope taken as its largest value within 0.05 of the current slip (curves
    /// are steepest at small slip, where a wheel may go during the step).
    fn substeps(&self, s: &State, curves: &[&Burckhardt; 4], h: f64) -> usize {
        let p = &self.p;
        // Largest load each wheel can see: front at 1.3 g, rear at rest.
        let (hard, rest) = (p.loads_n(1.3 * G), p.loads_n(0.0));
        let r = p.wheel_radius_m;
        let mut k: f64 = 0.0;
        for i in 0..4 {
            let fz = hard[i].max(rest[i]);
            let speed = s.v.max(s.omega[i] * r).max(1e-3);
            let gain = r * r * fz / (p.wheel_inertia_kgm2 * speed);
            // |dμ/dλ| is largest at the ends of [lo, hi] (the slope decreases with slip).
            let lo = (slip(s.v, s.omega[i] * r).abs() - 0.05).max(0.0);
            let hi = (lo + 0.1).min(1.0);
            let slope = curves[i].slope(lo).abs().max(curves[i].slope(hi).abs());
            k = k.max(gain * slope);
        }
        if let Some(tau) = self.lag {
            k = k.max(1.0 / tau);
        }
        ((h * k / 2.0).ceil() as usize).clamp(1, 10_000)
    }

    fn step(&self, s: &State, cmd: &[f64; 4], h: f64) -> State {
        let curves = self.curves(s.x);
        let n = self.substeps(s, &curves, h);
        let hs = h / n as f64;
        let mut s = *s;
        for _ in 0..n {
            let k1 = self.derivative(&s, &curves, cmd);
            let k2 = self.derivative(&s.axpy(hs / 2.0, &k1), &curves, cmd);
            let k3 = self.derivative(&s.axpy(hs / 2.0, &k2), &curves, cmd);
            let k4 = self.derivative(&s.axpy(hs, &k3), &curves, cmd);
            s.x += hs / 6.0 * (k1.x + 2.0 * k2.x + 2.0 * k3.x + k4.x);
            s.v += hs / 6.0 * (k1.v + 2.0 * k2.v + 2.0 * k3.v + k4.v);
            for i in 0..4 {
                s.omega[i] +=
                    hs / 6.0 * (k1.omega[i] + 2.0 * k2.omega[i] + 2.0 * k3.omega[i] + k4.omega[i]);
                s.torque[i] += hs / 6.0
                    * (k1.torque[i] + 2.0 * k2.torque[i] + 2.0 * k3.torque[i] + k4.torque[i]);
                s.omega[i] = s.omega[i].max(0.0);
            }
            s.v = s.v.max(0.0);
        }
        s
    }
}

/// Runs one stop on `road` (at least one segment; the first applies from the start whatever its
/// `from_m`), with `law` computing each wheel's commanded brake torque every control period.
/// Returns `None` if the road is empty or a step setting is not positive.
pub fn run(
    cfg: &Vehicle4Config,
    road: &[RoadSegment],
    mut law: impl FnMut(&LawInput) -> f64,
) -> Option<Vehicle4Result> {
    let valid = |x: f64| x.is_finite() && x > 0.0;
    if road.is_empty()
        || !valid(cfg.plant_dt_s)
        || !valid(cfg.control_dt_s)
        || !cfg.v0_mps.is_finite()
    {
        return None;
    }
    let p = cfg.vehicle;
    let r = p.wheel_radius_m;
    let plant = Plant {
        p,
        road,
        lag: cfg.brake_lag_s.filter(|t| *t > 0.0),
    };
    let mut s = State {
        v: cfg.v0_mps,
        omega: [cfg.v0_mps / r; 4],
        ..State::default()
    };
    let mut estimator = match &cfg.feed {
        SpeedFeed::True => None,
        SpeedFeed::Estimated(c) => Some(ReferenceSpeed::new(c)),
    };
    let mut noise = Noise(cfg.noise_seed.max(1));
    let substeps = ((cfg.control_dt_s / cfg.plant_dt_s).round() as usize).max(1);
    let h = cfg.control_dt_s / substeps as f64;
    let mut res = Vehicle4Result::default();
    let mut cmd = [0.0; 4];
    let mut x_brake = 0.0;
    let mut t: f64;
    let mut k: u64 = 0;
    loop {
        t = k as f64 * cfg.control_dt_s;
        let braking = t >= cfg.cruise_s;
        if braking && s.v <= cfg.stop_speed_mps {
            res.stopped = true;
            break;
        }
        if t >= cfg.max_time_s {
            break;
        }
        if !braking {
            x_brake = s.x;
        }
        let ramp = if cfg.driver_ramp_s > 0.0 {
            ((t - cfg.cruise_s) / cfg.driver_ramp_s).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let demand = if braking { ramp } else { 0.0 };
        // Sensors and reference speed.
        // An ideal accelerometer: the instantaneous acceleration, sampled.
        let ax = plant.derivative(&s, &plant.curves(s.x), &cmd).v
            + cfg.ax_bias_mps2
            + cfg.ax_noise_mps2 * noise.gaussian();
        let v_ref = match estimator.as_mut() {
            None => s.v,
            Some(e) => {
                let out = e.update(&RefSpeedInput {
                    wheel_mps: s.omega.map(|w| Some(w * r)),
                    ax_mps2: (!cfg.no_ax).then_some(ax),
                    ground_mps: None,
                    braking: demand > 0.0,
                    dt_s: if k == 0 { 0.0 } else { cfg.control_dt_s },
                });
                if braking && s.v > cfg.score_above_mps {
                    let err = out.v_mps - s.v;
                    if err.abs() / s.v > res.worst_rel_error {
                        res.worst_rel_error = err.abs() / s.v;
                        res.worst_error_mps = err;
                        res.worst_error_at_mps = s.v;
                    }
                }
                out.v_mps
            }
        };
        for (i, c) in cmd.iter_mut().enumerate() {
            let driver = demand * cfg.driver_max_torque_nm[i];
            let u = law(&LawInput {
                wheel: i,
                omega_radps: s.omega[i],
                v_ref_mps: v_ref,
                driver_torque_nm: driver,
                dt_s: cfg.control_dt_s,
            });
            *c = if u.is_finite() {
                u.clamp(0.0, driver.max(0.0))
            } else {
                0.0
            };
        }
        if cfg.trace {
            res.trace.push(TraceRow {
                t_s: t,
                v_mps: s.v,
                v_ref_mps: v_ref,
                ax_mps2: ax,
                wheel_mps: s.omega.map(|w| w * r),
                torque_nm: cmd,
            });
        }
        if s.v > 15.0 / 3.6 && (0..4).any(|i| slip(s.v, s.omega[i] * r) > 0.95) {
            res.lock_time_s += cfg.control_dt_s;
        }
        // Plant.
        for _ in 0..substeps {
            s = plant.step(&s, &cmd, h);
        }
        k += 1;
    }
    res.stopping_distance_m = s.x - x_brake;
    res.stopping_time_s = (t - cfg.cruise_s).max(0.0);
    res.control_steps = k;
    Some(res)
}

#[cfg(test)]
mod tests;

/// Brake gain (N m/bar) of the front and rear wheels (tests/BUS-CONTRACT.md plant defaults).
pub const TORQUE_PER_BAR: [f64; 4] = [20.0, 20.0, 12.0, 12.0];

/// Four controllers of one kind, each with its wheel's parameters (static load from the
/// geometry, brake gain per axle).
pub fn controllers(
    cfg: &ControllerConfig,
    vehicle: &VehicleParams,
    period_s: f64,
) -> Result<[Controller; 4], ControlConfigError> {
    let loads = vehicle.static_loads_n();
    let build = |i: usize| {
        let params = WheelParams {
            radius_m: vehicle.wheel_radius_m,
            inertia_kgm2: vehicle.wheel_inertia_kgm2,
            normal_load_n: loads[i],
            torque_per_bar: TORQUE_PER_BAR[i],
            actuator: None,
        };
        cfg.build(params, period_s)
    };
    Ok([build(0)?, build(1)?, build(2)?, build(3)?])
}

/// [`run`] with four controllers of `controller`'s kind as the brake law.
pub fn run_with_controllers(
    cfg: &Vehicle4Config,
    road: &[RoadSegment],
    controller: &ControllerConfig,
) -> Result<Option<Vehicle4Result>, ControlConfigError> {
    let mut c = controllers(controller, &cfg.vehicle, cfg.control_dt_s)?;
    Ok(run(cfg, road, |i| {
        c[i.wheel]
            .step(&StepInput {
                omega_radps: i.omega_radps,
                v_ref_mps: i.v_ref_mps,
                driver_torque_nm: i.driver_torque_nm,
                dt_s: i.dt_s,
                load_ratio: 0.0,
                slip_ref_max: 0.0,
                held: false,
            })
            .torque_nm
    }))
}
