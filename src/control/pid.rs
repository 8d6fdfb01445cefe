//! PID on slip, the paper's baseline (numerical gains kP 1000, kI 50, kD 100).
//!
//! The paper does not say how its PID output becomes a torque. absd maps it
//! through the same input gain as the paper's law, so the gains mean the same
//! thing in both (1/s for kP, like k1):
//!
//! ```text
//! e  = λ - λr
//! u  = kP e + kI ∫e dt + kD (de/dt)_filtered   (slip-rate units, 1/s)
//! Tb = clamp(-(v J / r) u, 0, driver)
//! ```
//!
//! Too much slip (e > 0) takes torque away. With kP = k1 the P term is exactly
//! the paper's nominal law (8); what PID lacks is the fast estimator (11):
//! the integral has to build up the friction torque r Fz μ on its own, slowly
//! (kI = 50), so the slip settles below λr while it does. Anti-windup by
//! conditional integration: the integral is frozen while the torque is
//! saturated and the error would push it further into saturation.
//!
//! The derivative needs a filter. In this normalisation the D term feeds
//! back -kD Δe per step onto Δe itself, so an unfiltered kD = 100 at 1 ms
//! is a loop gain of 100 and oscillates bang-bang between 0 and the demand
//! (the paper's continuous-time simulation hides this). With a first-order
//! filter of time constant Tf (`derivative_filter_s`, default 0.2 s) the loop
//! gain is kD dt/(Tf + dt) = 0.5; validation rejects >= 1.

use super::{envelope, invalid, positive, sample, ControlConfigError};
use super::{StepInput, StepOutput, WheelController, WheelParams};
use serde::Deserialize;

fn d_kp() -> f64 {
    1000.0
}
fn d_ki() -> f64 {
    50.0
}
fn d_kd() -> f64 {
    100.0
}
fn d_ref() -> f64 {
    super::PAPER_SLIP_REF
}
fn d_filter() -> f64 {
    0.2
}

/// Configuration of the PID baseline (`kind = "pid"`).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidConfig {
    /// Proportional gain (1/s).
    #[serde(default = "d_kp")]
    pub kp: f64,
    /// Integral gain (1/s^2).
    #[serde(default = "d_ki")]
    pub ki: f64,
    /// Derivative gain (dimensionless).
    #[serde(default = "d_kd")]
    pub kd: f64,
    /// Reference slip.
    #[serde(default = "d_ref")]
    pub slip_ref: f64,
    /// Below this speed (m/s) the driver's demand passes through.
    #[serde(default = "super::default_off_below_mps")]
    pub off_below_mps: f64,
    /// Time constant of the first-order filter on the derivative (s).
    #[serde(default = "d_filter")]
    pub derivative_filter_s: f64,
}

impl Default for PidConfig {
    fn default() -> Self {
        PidConfig {
            kp: d_kp(),
            ki: d_ki(),
            kd: d_kd(),
            slip_ref: d_ref(),
            off_below_mps: super::PAPER_OFF_BELOW_MPS,
            derivative_filter_s: d_filter(),
        }
    }
}

impl PidConfig {
    /// Gains finite and >= 0 (kp > 0), slip_ref in (0, 1), off_below_mps > 0.
    pub fn validate(&self, period_s: f64) -> Result<(), ControlConfigError> {
        positive("kp", self.kp)?;
        for (k, v) in [
            ("ki", self.ki),
            ("kd", self.kd),
            ("derivative_filter_s", self.derivative_filter_s),
        ] {
            super::non_negative(k, v)?;
        }
        if self.kp * period_s >= 2.0 {
            return Err(invalid(
                "kp*period_s",
                self.kp * period_s,
                "must be < 2: the discrete proportional loop is unstable",
            ));
        }
        let d_gain = self.kd * period_s / (self.derivative_filter_s + period_s);
        if d_gain >= 1.0 {
            return Err(invalid(
                "kd*period_s/(derivative_filter_s+period_s)",
                d_gain,
                "must be < 1: the discrete derivative loop is unstable (raise derivative_filter_s)",
            ));
        }
        positive("off_below_mps", self.off_below_mps)?;
        if !(self.slip_ref.is_finite() && self.slip_ref > 0.0 && self.slip_ref < 1.0) {
            return Err(invalid(
                "slip_ref",
                self.slip_ref,
                "must be a slip strictly between 0 and 1",
            ));
        }
        Ok(())
    }
}

/// PID slip controller of one wheel.
#[derive(Clone, Debug)]
pub struct Pid {
    params: WheelParams,
    cfg: PidConfig,
    integral: f64,
    prev_e: f64,
    /// Filtered kD de/dt.
    d_term: f64,
    active: bool,
}

impl Pid {
    /// Builds from a validated configuration.
    pub fn new(cfg: &PidConfig, params: WheelParams) -> Self {
        Pid {
            params,
            cfg: cfg.clone(),
            integral: 0.0,
            prev_e: 0.0,
            d_term: 0.0,
            active: false,
        }
    }
}

impl WheelController for Pid {
    fn propose(&mut self, input: &StepInput) -> StepOutput {
        let p = self.params;
        let s = sample(input, p.radius_m, self.cfg.off_below_mps, 1e-3);
        if !s.active {
            self.active = false;
            let mut out = envelope(s.driver, &s, 1.0 / p.torque_per_bar);
            out.slip_ref = self.cfg.slip_ref;
            return out;
        }
        let e = s.slip - self.cfg.slip_ref;
        if !self.active {
            self.active = true;
            self.integral = 0.0;
            self.prev_e = e;
            self.d_term = 0.0;
        }
        let gain = s.v * p.inertia_kgm2 / p.radius_m;
        let c = &self.cfg;
        // Backward-Euler first-order filter on kD de/dt.
        let tf = c.derivative_filter_s;
        self.d_term = (tf * self.d_term + c.kd * (e - self.prev_e)) / (tf + s.dt);
        self.prev_e = e;
        let candidate = self.integral + e * s.dt;
        let u = c.kp * e + c.ki * candidate + self.d_term;
        let raw = -gain * u;
        // Conditional integration: keep the new integral unless the output
        // saturates and the error drives it further out.
        let saturated_high = raw > s.driver && e < 0.0;
        let saturated_low = raw < 0.0 && e > 0.0;
        if !(saturated_high || saturated_low) && candidate.is_finite() {
            self.integral = candidate.clamp(-100.0, 100.0);
        }
        let mut out = envelope(raw, &s, 1.0 / p.torque_per_bar);
        out.slip_ref = c.slip_ref;
        out
    }

    /// Nothing to feed: the integral is bounded by the driver's demand already.
    fn commit(&mut self, _: f64) {}

    fn reset(&mut self) {
        self.integral = 0.0;
        self.prev_e = 0.0;
        self.d_term = 0.0;
        self.active = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn output_follows_the_documented_mapping() {
        let p = WheelParams::paper();
        let mut c = Pid::new(&PidConfig::default(), p);
        let v = 10.0;
        let at = |slip: f64| StepInput {
            omega_radps: v * (1.0 - slip) / p.radius_m,
            v_ref_mps: v,
            driver_torque_nm: 5000.0,
            dt_s: 0.001,
            load_ratio: 0.0,
            slip_ref_max: 0.0,
            held: false,
        };
        let gain = v * p.inertia_kgm2 / p.radius_m;
        // First step at λ = 0.10: e = -0.05, ∫e = -5e-5, de/dt = 0.
        let out = c.step(&at(0.10));
        let expected = -gain * (1000.0 * -0.05 + 50.0 * -0.05e-3);
        assert!(
            (out.torque_nm - expected).abs() < 1e-6,
            "{out:?} {expected}"
        );
        // Second step at λ = 0.12: e = -0.03, ∫e = -8e-5, Δe = 0.02; the
        // filtered D term is kD Δe / (Tf + dt) = 100 * 0.02 / 0.201.
        let out = c.step(&at(0.12));
        let d = 100.0 * 0.02 / 0.201;
        let expected = -gain * (1000.0 * -0.03 + 50.0 * -0.08e-3 + d);
        assert!(expected > 0.0);
        assert!(
            (out.torque_nm - expected).abs() < 1e-6,
            "{out:?} {expected}"
        );
        assert!(PidConfig {
            kp: 0.0,
            ..PidConfig::default()
        }
        .validate(0.001)
        .is_err());
    }
}
