//! The brake gain (torque per bar) the car really has, estimated while it
//! brakes.
//!
//! Why: pad friction moves ±20-30 % with temperature, wear and a pad change,
//! and a data sheet's N m/bar is the least known number in absd's config.
//! The slip loop does not care much (it closes on the wheel speed), but the
//! friction estimate does: with the actual gain k times the configured one,
//! the estimator attributes (k - 1) of the brake torque to the road, and in
//! steady slip μ̂ = μ / k. So the reported μ̂ is only as good as the gain.
//!
//! The car's own motion measures it. Each wheel obeys J ω̇ = r Fx - Tb, and
//! the car m ax = -Σ Fx, so, with no tyre model at all,
//!
//! ```text
//! Σ Tb_i / r_i = -m ax - Σ J_i ω̇_i / r_i
//! ```
//!
//! (drag and rolling resistance neglected: a few per cent of a hard stop's
//! force at motorway speed, more on ice). With Tb_i = k_axle g_i p_i, g_i
//! the configured gain and p_i the pressure applied (the commanded pressure
//! through the wheel's actuator model, where one is configured), this is
//! linear in the front and rear factors k_f, k_r. The daemon scales the
//! reported μ̂ by the learnt factor and leaves the law in the configured
//! gain (the law closes on slip; fed the learnt gain, its wander in the
//! first second of a stop moved the adaptive search and cost more than it
//! gave: runtime::core); the regressors here stay in configured-gain units,
//! so the fit does not depend on what absd commanded. While the driver brakes
//! without intervention all four wheels get one pressure and only a common
//! factor is seen; under ABS the pressures differ and the two separate. So
//! the estimate is a least-squares fit with exponential forgetting over the
//! braking samples, with a ridge that pulls k_f and k_r together (weight
//! `TIE`, so that without front/rear excitation both are the common factor)
//! and a prior that pulls their mean to 1, worth `PRIOR_S` of braking at
//! 0.5 g (`PRIOR`: no data, no change, and the first few milliseconds of a
//! stop, where the modelled hydraulics and the real deceleration are least
//! alike, cannot swing it; it acts on the mean only, so that it never
//! splits a common error between the axles).
//! Forces are in units of the car's weight m g, so the weights mean the same
//! for a hatchback and a loaded van. Both sides of the equation pass one
//! low-pass filter (the accelerometer's noise and the wheels' ABS cycles
//! average out, and the filter cannot bias a ratio it applies to both). The
//! factors are bounded to [`K_MIN`, `K_MAX`].
//!
//! Samples count only when the estimate can be right: braking for at least
//! `ONSET_SKIP_S`, with at least `MIN_DRIVER_BAR`, above `MIN_SPEED_MPS`, a
//! usable accelerometer and four
//! usable wheels (a wheel the law does not control may still brake, but its
//! pressure is then the driver's and known; a wheel without a speed has no
//! ω̇). The state survives between stops, so a gain learnt once stays.
//! Allocation-free; plain arithmetic.

/// Bounds of a factor.
pub const K_MIN: f64 = 0.5;
pub const K_MAX: f64 = 2.0;
/// Seconds of braking at 0.5 g the prior at k = 1 is worth.
pub const PRIOR_S: f64 = 0.005;
/// Prior weight at k = 1 (in (m g)² s): `PRIOR_S` at half the weight.
const PRIOR: f64 = PRIOR_S * 0.25;
/// Ridge weight pulling k_f and k_r together ((m g)² s).
const TIE: f64 = 5e-3;
/// Forgetting time constant over braking time (s).
pub const FORGET_S: f64 = 3.0;
/// Low-pass time constant of both sides of the fit (s).
pub const FILTER_S: f64 = 0.02;
/// Braking with at least this master-cylinder pressure (bar).
pub const MIN_DRIVER_BAR: f64 = 5.0;
/// Above this speed (m/s).
pub const MIN_SPEED_MPS: f64 = 3.0;
/// Braking for this long before samples count (s): at the onset the
/// modelled hydraulics and the car's pitch and accelerometer are least alike.
pub const ONSET_SKIP_S: f64 = 0.1;

/// One step's measurements.
#[derive(Clone, Copy, Debug, Default)]
pub struct GainSample {
    /// Vehicle mass (kg).
    pub mass_kg: f64,
    /// Longitudinal acceleration, positive forwards, offset removed (m/s²).
    pub ax_mps2: f64,
    /// Wheel angular speeds (rad/s), radii (m), inertias (kg m²).
    pub omega: [f64; 4],
    pub radius_m: [f64; 4],
    pub inertia: [f64; 4],
    /// Torque applied at each wheel if the configured gain were right:
    /// configured gain x applied pressure (N m).
    pub torque_nom_nm: [f64; 4],
    /// The sample is usable (see the module doc).
    pub valid: bool,
    pub dt_s: f64,
}

/// The estimator's state.
#[derive(Clone, Copy, Debug)]
pub struct BrakeGain {
    /// Filtered regressors (front, rear) and target.
    xf: f64,
    xr: f64,
    y: f64,
    /// Previous wheel speeds for ω̇.
    prev_omega: Option<[f64; 4]>,
    /// Least-squares sums with forgetting: Σxf², Σxf xr, Σxr², Σxf y, Σxr y.
    s: [f64; 5],
    k: [f64; 2],
    /// Braking time that went into the fit (s).
    pub seen_s: f64,
    filled: bool,
    /// Time the current braking has lasted (s).
    braking_s: f64,
}

impl Default for BrakeGain {
    fn default() -> Self {
        BrakeGain {
            xf: 0.0,
            xr: 0.0,
            y: 0.0,
            prev_omega: None,
            s: [0.0; 5],
            k: [1.0; 2],
            seen_s: 0.0,
            filled: false,
            braking_s: 0.0,
        }
    }
}

impl BrakeGain {
    /// The factors (actual over configured gain) of the front and rear axle.
    pub fn factors(&self) -> [f64; 2] {
        self.k
    }

    /// The factor of wheel `i` (FL FR RL RR).
    pub fn factor(&self, i: usize) -> f64 {
        self.k[usize::from(i >= 2)]
    }

    /// Feeds one step.
    pub fn update(&mut self, m: &GainSample) {
        let dt = m.dt_s;
        let omega_ok = m.omega.iter().all(|w| w.is_finite());
        let prev = if omega_ok {
            self.prev_omega.replace(m.omega)
        } else {
            self.prev_omega = None;
            None
        };
        if !(m.valid && omega_ok && dt > 0.0 && m.ax_mps2.is_finite() && m.mass_kg > 0.0) {
            self.filled = false;
            self.braking_s = 0.0;
            return;
        }
        self.braking_s += dt;
        if self.braking_s < ONSET_SKIP_S {
            return;
        }
        let Some(prev) = prev else { return };
        let (mut xf, mut xr, mut inertial) = (0.0, 0.0, 0.0);
        for i in 0..4 {
            let r = m.radius_m[i];
            let t = m.torque_nom_nm[i] / r;
            if i < 2 {
                xf += t;
            } else {
                xr += t;
            }
            inertial += m.inertia[i] * (m.omega[i] - prev[i]) / dt / r;
        }
        let w = m.mass_kg * crate::control::G;
        let (xf, xr) = (xf / w, xr / w);
        let y = (-m.mass_kg * m.ax_mps2 - inertial) / w;
        if !(xf.is_finite() && xr.is_finite() && y.is_finite()) {
            return;
        }
        // One low-pass for both sides.
        if self.filled {
            let a = dt / (FILTER_S + dt);
            self.xf += a * (xf - self.xf);
            self.xr += a * (xr - self.xr);
            self.y += a * (y - self.y);
        } else {
            (self.xf, self.xr, self.y) = (xf, xr, y);
            self.filled = true;
        }
        let f = (-dt / FORGET_S).exp();
        let (a, b, c) = (self.xf, self.xr, self.y);
        for (s, v) in self.s.iter_mut().zip([a * a, a * b, b * b, a * c, b * c]) {
            *s = f * *s + v * dt;
        }
        self.seen_s += dt;
        self.solve();
    }

    /// Minimises the forgetting-weighted squared error plus
    /// TIE (kf - kr)² + PRIOR ((kf + kr)/2 - 1)², all in units of m g.
    fn solve(&mut self) {
        let [sff, sfr, srr, sfy, sry] = self.s;
        let q = 0.25 * PRIOR;
        let a11 = sff + TIE + q;
        let a12 = sfr - TIE + q;
        let a22 = srr + TIE + q;
        let b1 = sfy + 0.5 * PRIOR;
        let b2 = sry + 0.5 * PRIOR;
        let det = a11 * a22 - a12 * a12;
        if !(det.is_finite() && det > 0.0) {
            return;
        }
        let kf = (b1 * a22 - a12 * b2) / det;
        let kr = (a11 * b2 - a12 * b1) / det;
        if kf.is_finite() && kr.is_finite() {
            self.k = [kf.clamp(K_MIN, K_MAX), kr.clamp(K_MIN, K_MAX)];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A straight-line stop: every wheel at slip `slip`, braked with actual
    /// gains `true_k` x the configured ones; the estimator sees the
    /// configured torques, the accelerometer and the wheel speeds.
    fn stop(true_k: [f64; 2], front_bar: f64, rear_bar: f64, seconds: f64) -> BrakeGain {
        let (m, r, j, g) = (1230.0, 0.31, 0.6, [20.0, 20.0, 12.0, 12.0]);
        let mut e = BrakeGain::default();
        let mut v = 25.0;
        let dt = 0.001;
        for k in 0..(seconds / dt) as usize {
            // Pressures modulated as under ABS, each axle at its own pace
            // (the front at 3 Hz by ±30 %, the rear at 2 Hz by ±50 %).
            let t = k as f64 * dt;
            let wf = 1.0 + 0.3 * (std::f64::consts::TAU * 3.0 * t).sin();
            let wr = 1.0 + 0.5 * (std::f64::consts::TAU * 2.0 * t + 1.0).sin();
            let p = [front_bar * wf, front_bar * wf, rear_bar * wr, rear_bar * wr];
            let tb: [f64; 4] = std::array::from_fn(|i| true_k[usize::from(i >= 2)] * g[i] * p[i]);
            // Every wheel at slip 0.1: ω = 0.9 v / r, so ω̇ = 0.9 ax / r, and
            // J ω̇ = r Fx - Tb, m ax = -Σ Fx give ax (m + 4 J 0.9 / r²) = -Σ Tb / r.
            let ax = -tb.iter().map(|t| t / r).sum::<f64>() / (m + 4.0 * j * 0.9 / (r * r));
            v += ax * dt;
            e.update(&GainSample {
                mass_kg: m,
                ax_mps2: ax,
                omega: [v * 0.9 / r; 4],
                radius_m: [r; 4],
                inertia: [j; 4],
                torque_nom_nm: std::array::from_fn(|i| g[i] * p[i]),
                valid: true,
                dt_s: dt,
            });
        }
        e
    }

    #[test]
    fn a_common_error_is_found_within_a_second_of_braking() {
        for k in [0.75, 0.8, 1.0, 1.25] {
            let e = stop([k, k], 60.0, 40.0, 1.0);
            let [kf, kr] = e.factors();
            assert!(
                (kf - k).abs() < 0.01 && (kr - k).abs() < 0.01,
                "{k}: {kf} {kr}"
            );
        }
    }

    #[test]
    fn front_and_rear_separate_when_their_pressures_differ() {
        // The ridge that keeps a common error common makes a split slow to
        // resolve: after 3 s of modulated braking most of it is.
        let e = stop([1.2, 0.9], 60.0, 40.0, 3.0);
        let [kf, kr] = e.factors();
        assert!(
            (kf - 1.2).abs() < 0.05 && (kr - 0.9).abs() < 0.08,
            "{kf} {kr}"
        );
        assert!(kf - kr > 0.2, "{kf} {kr}");
    }

    #[test]
    fn no_braking_no_change_and_the_bounds_hold() {
        let mut e = BrakeGain::default();
        for _ in 0..1000 {
            e.update(&GainSample {
                mass_kg: 1230.0,
                ax_mps2: -3.0,
                omega: [60.0; 4],
                radius_m: [0.31; 4],
                inertia: [0.6; 4],
                torque_nom_nm: [0.0; 4],
                valid: false,
                dt_s: 0.001,
            });
        }
        assert_eq!(e.factors(), [1.0, 1.0]);
        // A gain three times the configured one is reported at the bound.
        let e = stop([3.0, 3.0], 20.0, 15.0, 1.0);
        assert_eq!(e.factors(), [K_MAX, K_MAX]);
    }
}
