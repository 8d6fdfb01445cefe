//! Brake actuator: dead time, first-order lag, rate limits, torque limits.
//!
//! One discrete model stepped at a fixed step, used three ways: by the
//! quarter-car plant (at the plant rate), by the 4-wheel simulator, and inside
//! the actuator-aware controller (at the control period) as its model of the
//! hydraulics. It lives outside `sim` because the daemon's controllers carry
//! it: the daemon must not depend on the simulators.
//!
//! Two forms of the parameters: [`ActuatorConfig`] is the model in torque
//! units (N m, N m/s), what the model steps in; [`PressureActuatorConfig`] is
//! how a modulator is specified on its data sheet, in pressure units (bar/s),
//! per wheel (`[wheels.<w>.actuator]` of the daemon). The brake gain (N m/bar)
//! differs per axle, so one torque-rate limit cannot fit both axles: the
//! pressure form is converted per wheel with that wheel's gain. The lag uses the exact zero-order-hold discretisation
//! (a = 1 - e^{-h/τ}) so the model is right at any step; the dead time is a
//! fixed-capacity delay line (no allocation; [`MAX_DELAY_STEPS`] steps), and
//! is rounded to a whole number of steps. Limits apply in the order a real
//! valve does: delay, lag, rate limit, then the torque range.

use serde::Deserialize;

/// Capacity of the dead-time delay line, in steps.
pub const MAX_DELAY_STEPS: usize = 512;

/// Actuator parameters (the scenario's `[actuator]` table).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorConfig {
    /// First-order lag time constant τ (s); 0 = none.
    #[serde(default)]
    pub lag_s: f64,
    /// Pure delay between command and lag input (s).
    #[serde(default)]
    pub dead_time_s: f64,
    /// Largest torque increase rate (N m/s); absent = unlimited.
    #[serde(default)]
    pub rise_rate_nm_per_s: Option<f64>,
    /// Largest torque decrease rate (N m/s); absent = unlimited.
    #[serde(default)]
    pub fall_rate_nm_per_s: Option<f64>,
    /// Lowest torque the actuator can apply (N m).
    #[serde(default)]
    pub min_torque_nm: f64,
    /// Highest torque the actuator can apply (N m); absent = unlimited.
    #[serde(default)]
    pub max_torque_nm: Option<f64>,
}

impl Default for ActuatorConfig {
    fn default() -> Self {
        ActuatorConfig {
            lag_s: 0.0,
            dead_time_s: 0.0,
            rise_rate_nm_per_s: None,
            fall_rate_nm_per_s: None,
            min_torque_nm: 0.0,
            max_torque_nm: None,
        }
    }
}

/// Invalid actuator parameters.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{key} = {value}: {reason}")]
pub struct ActuatorError {
    /// The offending key.
    pub key: &'static str,
    /// Its value.
    pub value: f64,
    /// Why.
    pub reason: String,
}

impl ActuatorConfig {
    /// A pure first-order lag.
    pub fn lag(lag_s: f64) -> Self {
        ActuatorConfig {
            lag_s,
            ..Default::default()
        }
    }

    /// Checks the parameters for stepping at `step_s`.
    pub fn validate(&self, step_s: f64) -> Result<(), ActuatorError> {
        let err = |key, value, reason: &str| ActuatorError {
            key,
            value,
            reason: reason.to_string(),
        };
        for (key, v) in [
            ("lag_s", self.lag_s),
            ("dead_time_s", self.dead_time_s),
            ("min_torque_nm", self.min_torque_nm),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(err(key, v, "must be a finite number >= 0"));
            }
        }
        for (key, v) in [
            ("rise_rate_nm_per_s", self.rise_rate_nm_per_s),
            ("fall_rate_nm_per_s", self.fall_rate_nm_per_s),
            ("max_torque_nm", self.max_torque_nm),
        ] {
            if let Some(v) = v {
                if !(v.is_finite() && v > 0.0) {
                    return Err(err(key, v, "must be a finite number > 0"));
                }
            }
        }
        if let Some(max) = self.max_torque_nm {
            if max < self.min_torque_nm {
                return Err(err("max_torque_nm", max, "must be >= min_torque_nm"));
            }
        }
        if !(step_s.is_finite() && step_s > 0.0) {
            return Err(err("step", step_s, "must be a finite number > 0"));
        }
        if (self.dead_time_s / step_s).round() > MAX_DELAY_STEPS as f64 {
            return Err(err(
                "dead_time_s",
                self.dead_time_s,
                &format!("longer than the delay line ({MAX_DELAY_STEPS} steps of {step_s} s)"),
            ));
        }
        Ok(())
    }

    /// True when the actuator is ideal (applied = command).
    pub fn is_ideal(&self) -> bool {
        self.lag_s == 0.0
            && self.dead_time_s == 0.0
            && self.rise_rate_nm_per_s.is_none()
            && self.fall_rate_nm_per_s.is_none()
            && self.min_torque_nm == 0.0
            && self.max_torque_nm.is_none()
    }
}

/// Bounds of the pressure-form keys (documented in systemd/absd.toml).
pub const MAX_LAG_S: f64 = 0.2;
/// Largest modelled dead time (s).
pub const MAX_DEAD_TIME_S: f64 = 0.05;
/// Largest build or dump rate (bar/s).
pub const MAX_RATE_BAR_PER_S: f64 = 100_000.0;

/// A wheel's brake modulator as its data sheet gives it (the daemon's
/// `[wheels.<w>.actuator]` table): every key is required, so that no part of
/// the model is silently ideal.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PressureActuatorConfig {
    /// First-order lag time constant τ (s), 0..=0.2; 0 = no lag.
    pub lag_s: f64,
    /// Pure delay between command and lag input (s), 0..=0.05.
    pub dead_time_s: f64,
    /// Largest pressure build rate (bar/s), > 0 and <= 100 000.
    pub build_rate_bar_per_s: f64,
    /// Largest pressure dump rate (bar/s), > 0 and <= 100 000.
    pub dump_rate_bar_per_s: f64,
}

impl PressureActuatorConfig {
    /// Checks the bounds; the error names the key.
    pub fn validate(&self) -> Result<(), ActuatorError> {
        let err = |key, value, reason: String| ActuatorError { key, value, reason };
        for (key, v, max) in [
            ("lag_s", self.lag_s, MAX_LAG_S),
            ("dead_time_s", self.dead_time_s, MAX_DEAD_TIME_S),
        ] {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                return Err(err(key, v, format!("must be a number in 0..={max} s")));
            }
        }
        for (key, v) in [
            ("build_rate_bar_per_s", self.build_rate_bar_per_s),
            ("dump_rate_bar_per_s", self.dump_rate_bar_per_s),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= MAX_RATE_BAR_PER_S) {
                return Err(err(
                    key,
                    v,
                    format!("must be a number > 0 and <= {MAX_RATE_BAR_PER_S} bar/s"),
                ));
            }
        }
        Ok(())
    }

    /// The model in torque units for a wheel with `torque_per_bar` (N m/bar).
    pub fn torque_model(&self, torque_per_bar: f64) -> ActuatorConfig {
        ActuatorConfig {
            lag_s: self.lag_s,
            dead_time_s: self.dead_time_s,
            rise_rate_nm_per_s: Some(self.build_rate_bar_per_s * torque_per_bar),
            fall_rate_nm_per_s: Some(self.dump_rate_bar_per_s * torque_per_bar),
            min_torque_nm: 0.0,
            max_torque_nm: None,
        }
    }
}

/// The actuator's state, stepped at a fixed step.
#[derive(Clone, Debug)]
pub struct Actuator {
    cfg: ActuatorConfig,
    /// Lag factor per step, 1 - e^{-h/τ} (1 when τ = 0).
    a: f64,
    rise: f64,
    fall: f64,
    max: f64,
    delay: [f64; MAX_DELAY_STEPS],
    n_delay: usize,
    head: usize,
    torque: f64,
}

impl Actuator {
    /// An actuator stepped every `step_s`, initially applying `initial_nm`.
    pub fn new(
        cfg: &ActuatorConfig,
        step_s: f64,
        initial_nm: f64,
    ) -> Result<Actuator, ActuatorError> {
        cfg.validate(step_s)?;
        let a = if cfg.lag_s > 0.0 {
            -(-step_s / cfg.lag_s).exp_m1()
        } else {
            1.0
        };
        let mut act = Actuator {
            cfg: *cfg,
            a,
            rise: cfg.rise_rate_nm_per_s.map_or(f64::INFINITY, |r| r * step_s),
            fall: cfg.fall_rate_nm_per_s.map_or(f64::INFINITY, |r| r * step_s),
            max: cfg.max_torque_nm.unwrap_or(f64::INFINITY),
            delay: [0.0; MAX_DELAY_STEPS],
            n_delay: (cfg.dead_time_s / step_s).round() as usize,
            head: 0,
            torque: 0.0,
        };
        act.reset(initial_nm);
        Ok(act)
    }

    /// The configuration.
    pub fn config(&self) -> &ActuatorConfig {
        &self.cfg
    }

    /// Dead time in steps.
    pub fn delay_steps(&self) -> usize {
        self.n_delay
    }

    /// Sets the applied torque and fills the delay line with it.
    pub fn reset(&mut self, torque_nm: f64) {
        let t = self.limit(if torque_nm.is_finite() {
            torque_nm
        } else {
            0.0
        });
        self.torque = t;
        self.delay = [t; MAX_DELAY_STEPS];
        self.head = 0;
    }

    /// The torque currently applied.
    #[inline]
    pub fn applied(&self) -> f64 {
        self.torque
    }

    /// The command that leaves the delay line `k` steps from now
    /// (0 = the next step's input to the lag), for `k < delay_steps()`.
    #[inline]
    pub fn queued(&self, k: usize) -> f64 {
        self.delay[(self.head + k) % MAX_DELAY_STEPS]
    }

    #[inline]
    fn limit(&self, t: f64) -> f64 {
        // Plain comparisons rather than f64::min/max/clamp: the inputs are
        // finite here and this runs several times per control step.
        if t > self.max {
            self.max
        } else if t < self.cfg.min_torque_nm {
            self.cfg.min_torque_nm
        } else {
            t
        }
    }

    /// The lag inputs beyond which, from applied torque `from`, one step is
    /// rate limited: a command outside `[lo, hi]` moves the torque no
    /// further than the bound does. (±infinity without rate limits.)
    #[inline]
    pub fn effective_range(&self, from: f64) -> (f64, f64) {
        (from - self.fall / self.a, from + self.rise / self.a)
    }

    /// The torque after one step from `from` towards the lag input `input`.
    #[inline]
    pub fn lag_step(&self, from: f64, input: f64) -> f64 {
        let mut d = self.a * (input - from);
        if d > self.rise {
            d = self.rise;
        } else if d < -self.fall {
            d = -self.fall;
        }
        self.limit(from + d)
    }

    /// Advances one step with `command` entering the delay line; returns the
    /// applied torque at the end of the step.
    #[inline]
    pub fn step(&mut self, command: f64) -> f64 {
        let command = if command.is_finite() { command } else { 0.0 };
        let input = if self.n_delay == 0 {
            command
        } else {
            let out = self.delay[self.head];
            self.delay[(self.head + self.n_delay) % MAX_DELAY_STEPS] = command;
            self.head = (self.head + 1) % MAX_DELAY_STEPS;
            out
        };
        self.torque = self.lag_step(self.torque, input);
        self.torque
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ideal_actuator_passes_the_command() {
        let mut a = Actuator::new(&ActuatorConfig::default(), 1e-4, 0.0).unwrap();
        assert_eq!(a.step(123.0), 123.0);
        assert!(ActuatorConfig::default().is_ideal());
        assert!(!ActuatorConfig::lag(0.01).is_ideal());
    }

    #[test]
    fn lag_reaches_63_percent_after_one_time_constant() {
        let mut a = Actuator::new(&ActuatorConfig::lag(0.01), 1e-4, 0.0).unwrap();
        let mut t = 0.0;
        for _ in 0..100 {
            t = a.step(1000.0);
        }
        let expected = 1000.0 * (1.0 - (-1.0f64).exp());
        assert!((t - expected).abs() < 1e-6, "{t} vs {expected}");
    }

    #[test]
    fn dead_time_delays_by_whole_steps() {
        let cfg = ActuatorConfig {
            dead_time_s: 0.002,
            ..Default::default()
        };
        let mut a = Actuator::new(&cfg, 0.001, 0.0).unwrap();
        assert_eq!(a.delay_steps(), 2);
        assert_eq!(a.step(10.0), 0.0);
        assert_eq!(a.step(20.0), 0.0);
        assert_eq!(a.step(30.0), 10.0);
        assert_eq!(a.step(30.0), 20.0);
        assert_eq!(a.step(30.0), 30.0);
    }

    #[test]
    fn rate_and_torque_limits_apply() {
        let cfg = ActuatorConfig {
            rise_rate_nm_per_s: Some(1000.0),
            fall_rate_nm_per_s: Some(2000.0),
            max_torque_nm: Some(1.5),
            ..Default::default()
        };
        let mut a = Actuator::new(&cfg, 0.001, 0.0).unwrap();
        assert!((a.step(100.0) - 1.0).abs() < 1e-12);
        assert_eq!(a.step(100.0), 1.5);
        assert!((a.step(0.0) - 0.0).abs() < 1e-12);
        let bad = ActuatorConfig {
            dead_time_s: 1.0,
            ..Default::default()
        };
        let e = Actuator::new(&bad, 1e-4, 0.0).unwrap_err();
        assert_eq!(e.key, "dead_time_s");
        let bad = ActuatorConfig {
            lag_s: -1.0,
            ..Default::default()
        };
        assert_eq!(bad.validate(1e-3).unwrap_err().key, "lag_s");
    }

    #[test]
    fn pressure_form_converts_rates_with_the_wheels_gain() {
        let p = PressureActuatorConfig {
            lag_s: 0.015,
            dead_time_s: 0.003,
            build_rate_bar_per_s: 1500.0,
            dump_rate_bar_per_s: 2500.0,
        };
        p.validate().unwrap();
        let front = p.torque_model(20.0);
        let rear = p.torque_model(12.0);
        assert_eq!(front.rise_rate_nm_per_s, Some(30_000.0));
        assert_eq!(front.fall_rate_nm_per_s, Some(50_000.0));
        assert_eq!(rear.rise_rate_nm_per_s, Some(18_000.0));
        assert_eq!((rear.lag_s, rear.dead_time_s), (0.015, 0.003));
        for (bad, key) in [
            (PressureActuatorConfig { lag_s: 0.3, ..p }, "lag_s"),
            (PressureActuatorConfig { lag_s: -0.001, ..p }, "lag_s"),
            (
                PressureActuatorConfig {
                    dead_time_s: 0.06,
                    ..p
                },
                "dead_time_s",
            ),
            (
                PressureActuatorConfig {
                    build_rate_bar_per_s: 0.0,
                    ..p
                },
                "build_rate_bar_per_s",
            ),
            (
                PressureActuatorConfig {
                    dump_rate_bar_per_s: f64::NAN,
                    ..p
                },
                "dump_rate_bar_per_s",
            ),
        ] {
            assert_eq!(bad.validate().unwrap_err().key, key);
        }
        let e = toml::from_str::<PressureActuatorConfig>("lag_s = 0.01\ndead_time_s = 0.0\n")
            .unwrap_err();
        assert!(e.to_string().contains("build_rate_bar_per_s"), "{e}");
    }
}
