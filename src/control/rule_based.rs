//! Rule-based threshold ABS in the style of production systems (the classic
//! Bosch-type cycle), as the baseline a user would compare a model-based law
//! with.
//!
//! The only signals are the wheel's circumferential deceleration
//! a_w = -d(ω r)/dt and its slip λ against the reference speed. Phases:
//!
//! | phase | torque | leaves when |
//! |---|---|---|
//! | Follow | = driver | a_w > `decel_threshold_mps2` -> Hold (the first cycle starts) |
//! | Hold (decel) | held | λ > `slip_threshold` -> Dump; a_w < `decel_threshold_mps2` and λ < `slip_threshold` -> Build |
//! | Dump | falls at `dump_rate_bar_per_s` | a_w < 0 (wheel re-accelerates) or λ < `slip_release` -> Hold (accel) |
//! | Hold (accel) | held | -a_w < `accel_threshold_mps2` (the wheel has spun back up) -> Build |
//! | Build | rises at `build_rate_bar_per_s` | a_w > `decel_threshold_mps2` -> Hold (decel) |
//!
//! Defaults: decel threshold 20 m/s^2 (about 2 g: above any vehicle
//! deceleration, so only a wheel running into the unstable side of the
//! friction curve trips it), slip threshold 0.18, release 0.08,
//! re-acceleration threshold 10 m/s^2, dump 6000 bar/s (an open outlet valve
//! empties 100 bar in about 20 ms; at 1500 bar/s the quarter-car wheel, whose
//! slip runs from 0 to 1 in about 20 ms under a 2000 N m step, locks before the
//! dump catches it: 1.07-1.24 x ideal instead of 1.03-1.07), build 600 bar/s
//! (slow re-apply). The rates are pressures, converted with the wheel's
//! `torque_per_bar`; an actuator with lower rate limits caps them. The fixed slip
//! thresholds are what production systems tune per vehicle; they are also why
//! this baseline loses on surfaces whose peak slip is far from them.

use super::{envelope, positive, sample, ControlConfigError};
use super::{StepInput, StepOutput, WheelController, WheelParams};
use serde::Deserialize;

fn d_decel() -> f64 {
    20.0
}
fn d_accel() -> f64 {
    10.0
}
fn d_slip() -> f64 {
    0.18
}
fn d_release() -> f64 {
    0.08
}
fn d_dump() -> f64 {
    6000.0
}
fn d_build() -> f64 {
    600.0
}

/// Configuration of the threshold ABS (`kind = "rule-based"`).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RuleBasedConfig {
    /// Wheel deceleration that ends a pressure build (m/s^2, positive).
    #[serde(default = "d_decel")]
    pub decel_threshold_mps2: f64,
    /// Wheel re-acceleration below which the re-apply starts (m/s^2, positive).
    #[serde(default = "d_accel")]
    pub accel_threshold_mps2: f64,
    /// Slip above which pressure is dumped.
    #[serde(default = "d_slip")]
    pub slip_threshold: f64,
    /// Slip below which a dump stops.
    #[serde(default = "d_release")]
    pub slip_release: f64,
    /// Pressure decrease rate while dumping (bar/s).
    #[serde(default = "d_dump")]
    pub dump_rate_bar_per_s: f64,
    /// Pressure increase rate while building (bar/s).
    #[serde(default = "d_build")]
    pub build_rate_bar_per_s: f64,
    /// Below this speed (m/s) the driver's demand passes through.
    #[serde(default = "super::default_off_below_mps")]
    pub off_below_mps: f64,
}

impl Default for RuleBasedConfig {
    fn default() -> Self {
        RuleBasedConfig {
            decel_threshold_mps2: d_decel(),
            accel_threshold_mps2: d_accel(),
            slip_threshold: d_slip(),
            slip_release: d_release(),
            dump_rate_bar_per_s: d_dump(),
            build_rate_bar_per_s: d_build(),
            off_below_mps: super::PAPER_OFF_BELOW_MPS,
        }
    }
}

impl RuleBasedConfig {
    /// All thresholds and rates finite and > 0; slip_release < slip_threshold < 1.
    pub fn validate(&self, _period_s: f64) -> Result<(), ControlConfigError> {
        for (k, v) in [
            ("decel_threshold_mps2", self.decel_threshold_mps2),
            ("accel_threshold_mps2", self.accel_threshold_mps2),
            ("slip_threshold", self.slip_threshold),
            ("slip_release", self.slip_release),
            ("dump_rate_bar_per_s", self.dump_rate_bar_per_s),
            ("build_rate_bar_per_s", self.build_rate_bar_per_s),
            ("off_below_mps", self.off_below_mps),
        ] {
            positive(k, v)?;
        }
        if self.slip_threshold >= 1.0 {
            return Err(super::invalid(
                "slip_threshold",
                self.slip_threshold,
                "must be < 1",
            ));
        }
        if self.slip_release >= self.slip_threshold {
            return Err(super::invalid(
                "slip_release",
                self.slip_release,
                "must be below slip_threshold",
            ));
        }
        Ok(())
    }
}

/// Phase of the threshold cycle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// Not yet intervening: the driver's demand passes through.
    Follow,
    /// Pressure held after the wheel started decelerating hard.
    HoldDecel,
    /// Pressure falling.
    Dump,
    /// Pressure held while the wheel spins back up.
    HoldAccel,
    /// Pressure rising slowly.
    Build,
}

/// Threshold ABS of one wheel.
#[derive(Clone, Debug)]
pub struct RuleBased {
    params: WheelParams,
    cfg: RuleBasedConfig,
    phase: Phase,
    torque: f64,
    prev_wheel: f64,
    have_prev: bool,
}

impl RuleBased {
    /// Builds from a validated configuration.
    pub fn new(cfg: &RuleBasedConfig, params: WheelParams) -> Self {
        RuleBased {
            params,
            cfg: cfg.clone(),
            phase: Phase::Follow,
            torque: 0.0,
            prev_wheel: 0.0,
            have_prev: false,
        }
    }

    /// The current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }
}

impl WheelController for RuleBased {
    fn propose(&mut self, input: &StepInput) -> StepOutput {
        let p = self.params;
        let c = &self.cfg;
        let s = sample(input, p.radius_m, c.off_below_mps, 1e-3);
        let decel = if self.have_prev {
            (self.prev_wheel - s.wheel_mps) / s.dt
        } else {
            0.0
        };
        self.prev_wheel = s.wheel_mps;
        self.have_prev = true;
        if !s.active {
            self.phase = Phase::Follow;
            self.torque = s.driver;
            return envelope(s.driver, &s, 1.0 / p.torque_per_bar);
        }
        let per_bar = p.torque_per_bar;
        self.phase = match self.phase {
            Phase::Follow if decel > c.decel_threshold_mps2 || s.slip > c.slip_threshold => {
                Phase::HoldDecel
            }
            Phase::HoldDecel if s.slip > c.slip_threshold => Phase::Dump,
            Phase::HoldDecel if decel < c.decel_threshold_mps2 => Phase::Build,
            Phase::Dump if decel < 0.0 || s.slip < c.slip_release => Phase::HoldAccel,
            Phase::HoldAccel if -decel < c.accel_threshold_mps2 && s.slip < c.slip_threshold => {
                Phase::Build
            }
            Phase::Build if decel > c.decel_threshold_mps2 || s.slip > c.slip_threshold => {
                Phase::HoldDecel
            }
            other => other,
        };
        self.torque = match self.phase {
            Phase::Follow => s.driver,
            Phase::HoldDecel | Phase::HoldAccel => self.torque,
            Phase::Dump => self.torque - c.dump_rate_bar_per_s * per_bar * s.dt,
            Phase::Build => self.torque + c.build_rate_bar_per_s * per_bar * s.dt,
        }
        .clamp(0.0, s.driver);
        envelope(self.torque, &s, 1.0 / p.torque_per_bar)
    }

    /// The pressure ramps continue from what was commanded, if lower.
    fn commit(&mut self, torque_nm: f64) {
        if torque_nm.is_finite() && torque_nm < self.torque {
            self.torque = torque_nm.max(0.0);
        }
    }

    fn reset(&mut self) {
        self.phase = Phase::Follow;
        self.torque = 0.0;
        self.have_prev = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cycle_goes_hold_dump_hold_build() {
        let p = WheelParams::paper();
        let mut c = RuleBased::new(&RuleBasedConfig::default(), p);
        let v = 10.0;
        let mut step = |wheel_mps: f64| {
            c.step(&StepInput {
                omega_radps: wheel_mps / p.radius_m,
                v_ref_mps: v,
                driver_torque_nm: 2000.0,
                dt_s: 0.001,
                load_ratio: 0.0,
                slip_ref_max: 0.0,
                held: false,
            });
            c.phase()
        };
        assert_eq!(step(10.0), Phase::Follow);
        // 0.03 m/s per ms = 30 m/s^2 > 20: hold.
        assert_eq!(step(9.97), Phase::HoldDecel);
        // Slip above 0.18: dump.
        assert_eq!(step(8.0), Phase::Dump);
        // Wheel speeds up again: hold while it re-accelerates fast.
        assert_eq!(step(8.1), Phase::HoldAccel);
        assert_eq!(step(8.2), Phase::HoldAccel);
        // Re-acceleration below 10 m/s^2 (0.005 m/s per ms): build.
        assert_eq!(step(8.205), Phase::Build);
    }
}
