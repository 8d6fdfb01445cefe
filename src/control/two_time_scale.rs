//! The paper's two-time-scale slip controller (Sun, Zhang, Liu, IEEE TIE 2018),
//! equations (8), (9), (11) and (20) of the reference sheet, discretised at
//! the control period with forward Euler, as the paper runs it.
//!
//! Per step k, with b = r/(v J) the input gain of the degraded slip model:
//!
//! ```text
//! e      = λ - λr
//! δ̂      = -(λ̂ - λ) / (b ε)                  (9, output)
//! Tb     = (dλr/dt - k1 e) / b - δ̂            (8) + (11)
//! Tb     = clamp(Tb, 0, driver)               (safety envelope)
//! λ̂     += (dt/ε) (-(λ̂ - λ) + ε b Tb_applied) (9, state)
//! μ̂      = -δ̂ / (r Fz)                        (20)
//! ```
//!
//! Decisions the paper leaves open:
//! - the estimator integrates the torque *applied after the limits*, so δ̂
//!   cannot wind up while the torque saturates at 0 or at the driver's demand;
//! - λ̂ starts at the first measured λ after (re)activation, so δ̂ starts at 0
//!   instead of carrying a stale estimate across a switch-off;
//! - if a step's dt ever makes dt/ε >= 1.9 (a late step in the daemon), that
//!   step uses the dead-beat gain 1 instead, which is stable for any dt.
//!
//! **Held samples** ([`StepInput::held`]): a car sends its wheel speeds at
//! 50-100 Hz, a tone ring changes only at its edges, and the loop runs at
//! 1 kHz. Acting on the held value means acting on a staircase (for 9 of 10
//! steps the slip looks constant, then it jumps), and integrating the
//! estimator on it means attributing the whole interval's change to one
//! step. So the law and the estimator work on the samples' own time base:
//! - between samples the law regulates the slip *predicted* from the last
//!   new sample with the wheel's own equation, `λ = λs + Σ b (T + δ̂) dt`
//!   over the torques modelled as applied since (the same split into known
//!   torque and unknown road term the estimator makes), and δ̂ is held;
//! - at a new sample the estimator completes its update over the whole
//!   interval I since the previous one, with the time scale `max(ε, I)`
//!   (forward Euler is stable only for I/ε < 2; with ε below the interval
//!   the estimate becomes the finite difference over the interval), so δ̂
//!   and μ̂ stay what they are with a new sample every step.
//! With a new sample every step (`held = false`) nothing of this runs: the
//! law and the estimator are exactly the paper's.
//!
//! **Actuator-aware variant** (`actuator_aware = true`): the paper assumes the
//! torque acts at once; real hydraulics lag and delay it, and the estimator
//! then attributes the lag to the road. The controller carries a model of the
//! actuator ([`crate::actuator::Actuator`] at the control period) and
//! 1. feeds the estimator the *modelled applied* torque (mean over the period)
//!    instead of the command, so δ̂ sees the torque the wheel really gets;
//! 2. predicts the slip over the dead time with the slip model driven by the
//!    torques already in the delay line (a Smith predictor), and regulates
//!    the predicted slip;
//! 3. inverts the first-order lag: it commands the torque that brings the
//!    modelled applied torque to the law's value after `lag_horizon_s`
//!    (dead-beat for one control period by default), within [0, driver].

use super::slip_ref::{AdaptiveSlipConfig, SlipRef, SlipRefState};
use super::{envelope, invalid, non_negative, positive, sample, ControlConfigError};
use super::{StepInput, StepOutput, WheelController, WheelParams};
use crate::actuator::{Actuator, ActuatorConfig, MAX_DELAY_STEPS};
use serde::Deserialize;

fn d_k1() -> f64 {
    1000.0
}
fn d_eps() -> f64 {
    0.001
}
fn d_min() -> f64 {
    0.03
}
fn d_max() -> f64 {
    0.5
}
fn d_start() -> f64 {
    super::PAPER_SLIP_REF
}
fn d_dither() -> f64 {
    0.03
}
fn d_cost() -> f64 {
    0.005
}
fn d_gain() -> f64 {
    0.04
}
fn d_max_step() -> f64 {
    0.3
}

/// Configuration of the two-time-scale law (`kind = "two-time-scale"`).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TwoTimeScaleConfig {
    /// Tracking gain k1 (1/s); the paper: 1000 (numerical), 100 (full vehicle).
    #[serde(default = "d_k1")]
    pub k1: f64,
    /// Estimator time scale ε (s); the paper: 0.001 (numerical), 0.01.
    #[serde(default = "d_eps")]
    pub epsilon: f64,
    /// Reference slip: a number (0.15 in the paper) or "adaptive".
    #[serde(default)]
    pub slip_ref: SlipRef,
    /// Below this speed (m/s) the driver's demand passes through.
    #[serde(default = "super::default_off_below_mps")]
    pub off_below_mps: f64,
    /// Model the actuator inside the estimator and compensate it. The model
    /// is the controller's own (`actuator_lag_s` and the keys below, a
    /// scenario's experiment with a model that differs from the plant) or
    /// else the wheel's ([`WheelParams::actuator`]: the daemon's
    /// `[wheels.<w>.actuator]`, the scenario's `[actuator]`); with neither,
    /// building the controller is an error, never a silent ideal actuator.
    #[serde(default)]
    pub actuator_aware: bool,
    /// The controller's own model: lag τ (s). Required for an own model.
    #[serde(default)]
    pub actuator_lag_s: Option<f64>,
    /// The controller's own model: dead time (s); absent = 0.
    #[serde(default)]
    pub actuator_dead_time_s: Option<f64>,
    /// The controller's own model: torque rise-rate limit (N m/s); absent = unlimited.
    #[serde(default)]
    pub actuator_rise_rate_nm_per_s: Option<f64>,
    /// The controller's own model: torque fall-rate limit (N m/s); absent = unlimited.
    #[serde(default)]
    pub actuator_fall_rate_nm_per_s: Option<f64>,
    /// Time over which the lag inversion brings the applied torque to the
    /// law's value (s); 0 = one control period (dead-beat).
    #[serde(default)]
    pub lag_horizon_s: f64,
    /// Adaptive search: lower bound of λr.
    #[serde(default = "d_min")]
    pub slip_ref_min: f64,
    /// Adaptive search: upper bound of λr.
    #[serde(default = "d_max")]
    pub slip_ref_max: f64,
    /// Adaptive search: starting λr.
    #[serde(default = "d_start")]
    pub slip_ref_start: f64,
    /// Adaptive search: dither amplitude relative to the centre slip.
    #[serde(default = "d_dither")]
    pub slip_ref_dither: f64,
    /// Adaptive search: dither half-period near the peak (s). Absent:
    /// 4 max(1/k1, ε) + modelled dead time + 3 × modelled lag (4 ms with the
    /// paper's gains and no actuator model; 61 ms for k1 300, ε 0.003 and
    /// 15 ms + 3 ms hydraulics), so that the slip and the hydraulics have
    /// settled on each dither level before it is measured. Far from the peak
    /// (steep slope) the search uses 4 max(1/k1, ε) + dead time + 1 × lag.
    #[serde(default)]
    pub slip_ref_half_period_s: Option<f64>,
    /// Adaptive search: cost κ per unit slip (prefer less slip when μ is flat).
    #[serde(default = "d_cost")]
    pub slip_ref_cost: f64,
    /// Adaptive search: centre move per half-cycle per unit relative slope
    /// (dμ/dλ)/μ.
    #[serde(default = "d_gain")]
    pub slip_ref_gain: f64,
    /// Adaptive search: largest centre move per half-cycle, relative to the centre.
    #[serde(default = "d_max_step")]
    pub slip_ref_max_step: f64,
    /// For a wheel whose speed is held between frames (timer mode, a wheel
    /// message's cycle of 2 loop periods or more), k1 is capped at this
    /// value divided by the sample interval: the law then tracks slip on the
    /// clock it sees slip on. Forward Euler on that clock is stable for
    /// k1·T < 2 (the bound check-config applies to frame mode's period; 1 is
    /// dead-beat); absent: [`HELD_SAMPLE_K1T`]. Setting it where no wheel is
    /// held is an error (it would do nothing).
    #[serde(default)]
    pub held_sample_k1t: Option<f64>,
}

/// The default of `held_sample_k1t`. Over the rate and sensor sweeps
/// (`tests/matrix`; geometric mean × the oracle on the 99 uniform cells per
/// variant, against k1 300 uncapped): 50 Hz wheel speeds 1.186 → 1.132
/// (worst 2.170 → 1.708), 100 Hz 1.047 → 1.034 (80 → 84 of 99 within
/// 1.05), a 100 Hz tone ring 1.123 → 1.113; but split μ on that tone ring
/// 1.180 → 1.203. With 1 (dead-beat): 50 Hz 1.108, 100 Hz 1.035, the tone
/// ring's split μ 1.246.
pub const HELD_SAMPLE_K1T: f64 = 1.5;

impl Default for TwoTimeScaleConfig {
    fn default() -> Self {
        TwoTimeScaleConfig {
            k1: d_k1(),
            epsilon: d_eps(),
            slip_ref: SlipRef::default(),
            off_below_mps: super::PAPER_OFF_BELOW_MPS,
            actuator_aware: false,
            actuator_lag_s: None,
            actuator_dead_time_s: None,
            actuator_rise_rate_nm_per_s: None,
            actuator_fall_rate_nm_per_s: None,
            lag_horizon_s: 0.0,
            slip_ref_min: d_min(),
            slip_ref_max: d_max(),
            slip_ref_start: d_start(),
            slip_ref_dither: d_dither(),
            slip_ref_half_period_s: None,
            slip_ref_cost: d_cost(),
            slip_ref_gain: d_gain(),
            slip_ref_max_step: d_max_step(),
            held_sample_k1t: None,
        }
    }
}

impl TwoTimeScaleConfig {
    /// This configuration for a wheel whose speed arrives every
    /// `interval_s` and is held in between: k1 capped at
    /// `held_sample_k1t / interval_s` (never below 2, so that k1 > 1 holds
    /// for any cycle). The adaptive search's half-periods follow from k1.
    pub fn for_held_samples(&self, interval_s: f64) -> TwoTimeScaleConfig {
        let k1t = self.held_sample_k1t.unwrap_or(HELD_SAMPLE_K1T);
        TwoTimeScaleConfig {
            k1: self.k1.min((k1t / interval_s).max(2.0)),
            ..self.clone()
        }
    }

    /// True when any key of the controller's own actuator model is set.
    pub fn has_own_model(&self) -> bool {
        self.actuator_lag_s.is_some()
            || self.actuator_dead_time_s.is_some()
            || self.actuator_rise_rate_nm_per_s.is_some()
            || self.actuator_fall_rate_nm_per_s.is_some()
    }

    /// The controller's own actuator model, if `actuator_lag_s` is given.
    pub fn own_model(&self) -> Option<ActuatorConfig> {
        self.actuator_lag_s.map(|lag_s| ActuatorConfig {
            lag_s,
            dead_time_s: self.actuator_dead_time_s.unwrap_or(0.0),
            rise_rate_nm_per_s: self.actuator_rise_rate_nm_per_s,
            fall_rate_nm_per_s: self.actuator_fall_rate_nm_per_s,
            min_torque_nm: 0.0,
            max_torque_nm: None,
        })
    }

    /// The actuator model the controller of a wheel with `params` uses:
    /// `None` unless actuator-aware; the own model before the wheel's.
    pub fn model_for(
        &self,
        params: &WheelParams,
    ) -> Result<Option<ActuatorConfig>, ControlConfigError> {
        if !self.actuator_aware {
            return Ok(None);
        }
        match self.own_model().or(params.actuator) {
            Some(m) => Ok(Some(m)),
            None => Err(invalid(
                "actuator_aware",
                1.0,
                "needs an actuator model: the wheel's ([wheels.<w>.actuator] in the daemon, \
                 [actuator] in a scenario) or the controller's own actuator_lag_s",
            )),
        }
    }

    /// The coarse search's half-period with an actuator model of `lag_s`
    /// lag and `dead_time_s` dead time: 4 time constants of the slower of
    /// the two loops plus the dead time plus one lag.
    pub fn coarse_half_period(&self, lag_s: f64, dead_time_s: f64) -> f64 {
        4.0 * (1.0 / self.k1).max(self.epsilon) + dead_time_s + lag_s
    }

    /// The dither half-period near the peak (explicit, or 4 max(1/k1, ε)
    /// plus the dead time plus three modelled lag time constants: the
    /// rate-limited hydraulics take about that long to settle on a new
    /// dither level, and a slope measured before they have is biased
    /// upwards).
    pub fn half_period(&self, lag_s: f64, dead_time_s: f64) -> f64 {
        self.slip_ref_half_period_s
            .unwrap_or_else(|| self.coarse_half_period(0.0, dead_time_s) + 3.0 * lag_s)
    }

    /// The adaptive search's tuning for a wheel with `params` and the
    /// modelled actuator `lag_s` and `dead_time_s`.
    pub fn adaptive(
        &self,
        params: &WheelParams,
        lag_s: f64,
        dead_time_s: f64,
    ) -> AdaptiveSlipConfig {
        let fine = self.half_period(lag_s, dead_time_s);
        AdaptiveSlipConfig {
            min: self.slip_ref_min,
            max: self.slip_ref_max,
            start: self.slip_ref_start,
            dither_rel: self.slip_ref_dither,
            half_period_s: fine,
            coarse_half_period_s: self.coarse_half_period(lag_s, dead_time_s).min(fine),
            cost: self.slip_ref_cost,
            gain: self.slip_ref_gain,
            max_step_rel: self.slip_ref_max_step,
            decel_coupling: params.inertia_kgm2 * super::G
                / (params.radius_m * params.radius_m * params.normal_load_n),
        }
    }

    /// Rejects gains that are unstable in discrete time or violate k1 > 1.
    pub fn validate(&self, period_s: f64) -> Result<(), ControlConfigError> {
        positive("k1", self.k1)?;
        positive("epsilon", self.epsilon)?;
        positive("off_below_mps", self.off_below_mps)?;
        if self.k1 <= 1.0 {
            return Err(invalid(
                "k1",
                self.k1,
                "the paper's Lyapunov condition needs k1 > 1",
            ));
        }
        if self.k1 * period_s >= 2.0 {
            return Err(invalid(
                "k1*period_s",
                self.k1 * period_s,
                "must be < 2: the discrete slip-tracking loop (forward Euler) is unstable",
            ));
        }
        if period_s / self.epsilon >= 2.0 {
            return Err(invalid(
                "period_s/epsilon",
                period_s / self.epsilon,
                "must be < 2: the discrete fast estimator (forward Euler) is unstable",
            ));
        }
        match self.slip_ref {
            SlipRef::Fixed(x) => {
                if !(x.is_finite() && x > 0.0 && x < 1.0) {
                    return Err(invalid(
                        "slip_ref",
                        x,
                        "must be a slip strictly between 0 and 1",
                    ));
                }
            }
            SlipRef::Adaptive => {
                for (k, v) in [
                    ("slip_ref_min", self.slip_ref_min),
                    ("slip_ref_max", self.slip_ref_max),
                    ("slip_ref_start", self.slip_ref_start),
                ] {
                    if !(v.is_finite() && v > 0.0 && v < 1.0) {
                        return Err(invalid(k, v, "must be a slip strictly between 0 and 1"));
                    }
                }
                if self.slip_ref_min >= self.slip_ref_max {
                    return Err(invalid(
                        "slip_ref_min",
                        self.slip_ref_min,
                        "must be below slip_ref_max",
                    ));
                }
                if !(self.slip_ref_min..=self.slip_ref_max).contains(&self.slip_ref_start) {
                    return Err(invalid(
                        "slip_ref_start",
                        self.slip_ref_start,
                        "must lie within [slip_ref_min, slip_ref_max]",
                    ));
                }
                positive("slip_ref_dither", self.slip_ref_dither)?;
                if self.slip_ref_dither >= 0.5 {
                    return Err(invalid(
                        "slip_ref_dither",
                        self.slip_ref_dither,
                        "must be < 0.5",
                    ));
                }
                non_negative("slip_ref_cost", self.slip_ref_cost)?;
                non_negative("slip_ref_gain", self.slip_ref_gain)?;
                positive("slip_ref_max_step", self.slip_ref_max_step)?;
                if self.slip_ref_max_step >= 1.0 {
                    return Err(invalid(
                        "slip_ref_max_step",
                        self.slip_ref_max_step,
                        "must be < 1",
                    ));
                }
                let half = self.half_period(0.0, 0.0);
                positive("slip_ref_half_period_s", half)?;
                if half < 3.0 * period_s {
                    return Err(invalid(
                        "slip_ref_half_period_s",
                        half,
                        "must span at least 3 control periods",
                    ));
                }
            }
        }
        non_negative("lag_horizon_s", self.lag_horizon_s)?;
        if let Some(k1t) = self.held_sample_k1t {
            if !(k1t > 0.0 && k1t < 2.0) {
                return Err(invalid(
                    "held_sample_k1t",
                    k1t,
                    "must be > 0 and < 2 (forward Euler on the sample clock)",
                ));
            }
        }
        if self.has_own_model() {
            if !self.actuator_aware {
                return Err(invalid(
                    "actuator_lag_s",
                    self.actuator_lag_s.unwrap_or(f64::NAN),
                    "an actuator model is used only with actuator_aware = true",
                ));
            }
            let Some(model) = self.own_model() else {
                return Err(invalid(
                    "actuator_lag_s",
                    f64::NAN,
                    "the controller's own actuator model needs actuator_lag_s \
                     (the dead time and rates alone are not a model)",
                ));
            };
            model
                .validate(period_s)
                .map_err(|e| invalid(actuator_key(e.key), e.value, e.reason))?;
        }
        Ok(())
    }

    /// Everything [`Self::validate`] checks plus what needs the wheel: the
    /// actuator model, and its dead time against the adaptive half-period.
    pub fn validate_for(
        &self,
        params: &WheelParams,
        period_s: f64,
    ) -> Result<(), ControlConfigError> {
        self.validate(period_s)?;
        if let Some(m) = self.model_for(params)? {
            m.validate(period_s)
                .map_err(|e| invalid(actuator_key(e.key), e.value, e.reason))?;
        }
        Ok(())
    }
}

fn actuator_key(k: &str) -> &'static str {
    match k {
        "lag_s" => "actuator_lag_s",
        "dead_time_s" => "actuator_dead_time_s",
        "rise_rate_nm_per_s" => "actuator_rise_rate_nm_per_s",
        "fall_rate_nm_per_s" => "actuator_fall_rate_nm_per_s",
        _ => "actuator",
    }
}

/// The two-time-scale controller of one wheel.
#[derive(Clone, Debug)]
pub struct TwoTimeScale {
    params: WheelParams,
    k1: f64,
    eps: f64,
    off_below: f64,
    period: f64,
    slip_ref: SlipRefState,
    /// Actuator model (actuator-aware variant only).
    model: Option<Actuator>,
    /// Lag-inversion gain: 1 / (fraction of a step closed per control period).
    inv_gain: f64,
    /// Reciprocals and ratios precomputed at build (the step divides once,
    /// by v, in `sample`): r/J, J/r, 1/ε, 1/period, 1/(r Fz), 1/torque_per_bar.
    r_over_j: f64,
    j_over_r: f64,
    inv_eps: f64,
    inv_period: f64,
    inv_r_fz: f64,
    inv_tpb: f64,
    lambda_hat: f64,
    prev_ref: f64,
    active: bool,
    /// Held samples (see the module doc): steps since the last new sample,
    /// that sample's innovation λ - λ̂ and the correction gain already
    /// applied to it, its slip, the δ̂ held until the next one, and the
    /// predicted slip change since.
    held_run: u32,
    innov: f64,
    alpha_done: f64,
    lam_sample: f64,
    delta_held: f64,
    eps_held: f64,
    pred_acc: f64,
    /// What `propose` left for `commit`.
    pending: Pending,
    /// The last committed torque was the law's own and below the driver's
    /// demand (the adaptive search learns only then).
    intervening: bool,
}

/// The part of a period's state `commit` needs from `propose`.
#[derive(Clone, Copy, Debug, Default)]
struct Pending {
    /// The estimator runs this period (false: below switch-off).
    active: bool,
    /// Input gain r/(v J), measured slip and period of the sample.
    b: f64,
    slip: f64,
    dt: f64,
    /// The proposed torque (upper bound of the committed one) and the demand.
    proposed: f64,
    driver: f64,
    /// This step's wheel speed was held, and the δ̂ the law used.
    held: bool,
    delta_hat: f64,
}

impl TwoTimeScale {
    /// Builds from a configuration already validated for `period_s`.
    pub fn new(cfg: &TwoTimeScaleConfig, params: WheelParams, period_s: f64) -> Self {
        // Validated by `validate_for`: an aware controller has a model here.
        let model_cfg = cfg.model_for(&params).ok().flatten();
        let model = model_cfg.and_then(|m| Actuator::new(&m, period_s, 0.0).ok());
        let horizon = cfg.lag_horizon_s.max(period_s);
        let inv_gain = match model_cfg {
            Some(m) if m.lag_s > 0.0 => 1.0 / -(-horizon / m.lag_s).exp_m1(),
            _ => 1.0,
        };
        let (lag, dead) = model_cfg.map_or((0.0, 0.0), |m| (m.lag_s, m.dead_time_s));
        TwoTimeScale {
            params,
            k1: cfg.k1,
            eps: cfg.epsilon,
            off_below: cfg.off_below_mps,
            period: period_s,
            slip_ref: SlipRefState::new(cfg.slip_ref, cfg.adaptive(&params, lag, dead)),
            model,
            inv_gain,
            r_over_j: params.radius_m / params.inertia_kgm2,
            j_over_r: params.inertia_kgm2 / params.radius_m,
            inv_eps: 1.0 / cfg.epsilon,
            inv_period: 1.0 / period_s,
            inv_r_fz: 1.0 / (params.radius_m * params.normal_load_n),
            inv_tpb: 1.0 / params.torque_per_bar,
            lambda_hat: 0.0,
            prev_ref: 0.0,
            active: false,
            held_run: 0,
            innov: 0.0,
            alpha_done: 0.0,
            lam_sample: 0.0,
            delta_held: 0.0,
            eps_held: cfg.epsilon,
            pred_acc: 0.0,
            pending: Pending::default(),
            intervening: false,
        }
    }

    /// The forward-Euler gain of the estimator over `dt` (dead-beat 1 when
    /// dt/ε >= 1.9, a late step in the daemon).
    #[inline]
    fn alpha(&self, dt: f64) -> f64 {
        let ratio = dt * self.inv_eps;
        if ratio < 1.9 {
            ratio
        } else {
            1.0
        }
    }

    /// Predicted slip after the model's dead time and the modelled applied
    /// torque at that moment, from the torques already in the delay line.
    #[inline]
    fn predict(model: &Actuator, slip: f64, b: f64, delta_hat: f64, dt: f64) -> (f64, f64) {
        let mut t = model.applied();
        let mut lam = slip;
        let n = model.delay_steps().min(MAX_DELAY_STEPS);
        if n == 0 {
            return (lam, t);
        }
        for k in 0..n {
            let next = model.lag_step(t, model.queued(k));
            lam += dt * b * (0.5 * (t + next) + delta_hat);
            t = next;
        }
        (lam, t)
    }
}

impl WheelController for TwoTimeScale {
    fn propose(&mut self, input: &StepInput) -> StepOutput {
        let p = self.params;
        let s = sample(input, p.radius_m, self.off_below, self.period);
        if !s.active {
            self.active = false;
            let mut out = envelope(s.driver, &s, self.inv_tpb);
            self.pending = Pending {
                active: false,
                proposed: out.torque_nm,
                driver: s.driver,
                ..Pending::default()
            };
            out.slip_ref = self.slip_ref.centre();
            return out;
        }
        // b = r/(v J), the input gain of the slip model, and g = 1/b.
        let b = self.r_over_j * s.inv_v;
        let g = s.v * self.j_over_r;
        let held = input.held && self.active;
        if !self.active {
            self.active = true;
            self.lambda_hat = s.slip;
            self.prev_ref = self.slip_ref.centre();
            self.held_run = 0;
        }
        let dt = s.dt;
        let inv_dt = if dt == self.period {
            self.inv_period
        } else {
            1.0 / dt
        };
        let (slip, delta_hat, inv_eps) = if held {
            // Between samples: the slip the wheel's equation predicts, δ̂ held.
            (
                super::clampf(self.lam_sample + self.pred_acc, -1.0, 1.0),
                self.delta_held,
                1.0 / self.eps_held,
            )
        } else {
            let inv_eps = if self.held_run > 0 {
                // A new sample after held steps: the estimator's correction
                // over the whole interval since the previous sample.
                let interval = f64::from(self.held_run + 1) * dt;
                let eps_e = self.eps.max(interval);
                self.lambda_hat += (interval / eps_e - self.alpha_done) * self.innov;
                1.0 / eps_e
            } else {
                self.inv_eps
            };
            self.held_run = 0;
            (s.slip, -(self.lambda_hat - s.slip) * g * inv_eps, inv_eps)
        };
        if !held {
            self.lam_sample = s.slip;
            self.delta_held = delta_hat;
            self.eps_held = 1.0 / inv_eps;
            self.pred_acc = 0.0;
        }
        let mu_hat = -delta_hat * self.inv_r_fz * s.inv_load;
        let lr = self
            .slip_ref
            .update(slip, mu_hat, dt, self.intervening, s.slip_ref_max);
        let dlr = (lr - self.prev_ref) * inv_dt;
        self.prev_ref = lr;

        let out = match self.model.as_ref() {
            None => {
                let tb = (dlr - self.k1 * (slip - lr)) * g - delta_hat;
                envelope(tb, &s, self.inv_tpb)
            }
            Some(m) => {
                let (lam_pred, t_pred) = Self::predict(m, slip, b, delta_hat, dt);
                let want = (dlr - self.k1 * (lam_pred - lr)) * g - delta_hat;
                let cmd = t_pred + (want - t_pred) * self.inv_gain;
                // The reference's feed-forward in that command.
                let ff = dlr * g * self.inv_gain;
                // A command beyond what the rate limit lets the actuator use
                // this step moves the torque no faster, but it would sit in
                // the delay line and act later: keep it to the useful range.
                // Except where the law asks for the driver's torque or more,
                // even without the reference's feed-forward: then the
                // driver's pressure passes unchanged (conventional braking;
                // the brake system's own rate limits apply), never a model's
                // estimate of how fast it can follow. The adaptive reference
                // moves in steps (its dither, its centre), and the
                // feed-forward of a step is a one-period impulse that alone
                // may ask for more than the driver: passed through, it was a
                // one-step release to the driver's pressure, with an INACTIVE
                // status page, on wheels under control (19 in one e2e stop on
                // wet cobblestone, 2 left with this rule). Holding every wheel
                // under control to the useful range instead (no pass-through
                // while below the driver) left none, but cost up to 1.6 % on
                // split μ (the high-μ wheels re-apply more slowly): measured
                // on the base matrix sweep, docs/results.md. What remains
                // (runs of 2-3 periods after the search's largest moves) was
                // not removed at its cause either: slewing λr's centre, a
                // smaller largest move of the search, or testing the torque
                // wanted before the lag inversion, each
                // cost the base sweep (docs/results.md, "The pass-through
                // that remains").
                let (lo, hi) = m.effective_range(t_pred);
                let hi = if cmd >= s.driver && cmd - ff >= s.driver {
                    f64::INFINITY
                } else {
                    hi
                };
                envelope(super::clampf(cmd, lo, hi), &s, self.inv_tpb)
            }
        };
        self.pending = Pending {
            active: true,
            b,
            slip: s.slip,
            dt,
            proposed: out.torque_nm,
            driver: s.driver,
            held,
            delta_hat,
        };
        StepOutput {
            slip,
            slip_hat: self.lambda_hat,
            delta_hat,
            mu_hat,
            slip_ref: lr,
            ..out
        }
    }

    fn commit(&mut self, torque_nm: f64) {
        let pd = self.pending;
        let t = if torque_nm.is_finite() {
            super::clampf(torque_nm, 0.0, pd.proposed)
        } else {
            pd.proposed
        };
        // The law is in control when it brakes below the driver and nothing
        // downstream (the cross-wheel limit) cut its torque: only then does
        // the slip answer to its own reference.
        self.intervening = t < pd.driver && t >= pd.proposed;
        let applied = match self.model.as_mut() {
            None => t,
            Some(m) => {
                let before = m.applied();
                let after = m.step(t);
                0.5 * (before + after)
            }
        };
        if !pd.active {
            return;
        }
        // The slip the wheel's equation predicts for the next held step.
        self.pred_acc += pd.dt * pd.b * (applied + pd.delta_hat);
        let lh = if pd.held {
            // No new measurement: only the known torque moves the estimate;
            // the correction waits for the next sample (see `propose`).
            self.held_run = self.held_run.saturating_add(1);
            self.lambda_hat + pd.dt * pd.b * applied
        } else {
            // The paper's update for one step; if the next steps are held,
            // the rest of the interval's correction follows at the next sample.
            let alpha = self.alpha(pd.dt);
            self.innov = -(self.lambda_hat - pd.slip);
            self.alpha_done = alpha;
            self.lambda_hat + alpha * (self.innov + self.eps * pd.b * applied)
        };
        // Bounded state: a slip estimate beyond ±10 is meaningless and would
        // only arise from inputs outside the guarantees (keeps μ̂ finite).
        self.lambda_hat = if lh.is_finite() {
            super::clampf(lh, -10.0, 10.0)
        } else {
            pd.slip
        };
    }

    fn reset(&mut self) {
        self.slip_ref.reset();
        if let Some(m) = self.model.as_mut() {
            m.reset(0.0);
        }
        self.lambda_hat = 0.0;
        self.prev_ref = 0.0;
        self.active = false;
        self.held_run = 0;
        self.innov = 0.0;
        self.alpha_done = 0.0;
        self.pred_acc = 0.0;
        self.pending = Pending::default();
        self.intervening = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::ControllerConfig;

    fn cfg() -> TwoTimeScaleConfig {
        TwoTimeScaleConfig::default()
    }

    #[test]
    fn validation_rejects_unstable_and_paper_violating_gains() {
        let check = |c: TwoTimeScaleConfig, dt: f64, key: &str| {
            let e = c.validate(dt).unwrap_err().to_string();
            assert!(e.contains(key), "{e}");
        };
        assert!(cfg().validate(0.001).is_ok());
        check(
            TwoTimeScaleConfig {
                k1: 2000.0,
                ..cfg()
            },
            0.001,
            "k1*period_s",
        );
        check(
            TwoTimeScaleConfig {
                epsilon: 0.0005,
                ..cfg()
            },
            0.001,
            "period_s/epsilon",
        );
        check(TwoTimeScaleConfig { k1: 1.0, ..cfg() }, 0.001, "k1 > 1");
        check(
            TwoTimeScaleConfig {
                k1: f64::NAN,
                ..cfg()
            },
            0.001,
            "k1",
        );
        check(
            TwoTimeScaleConfig {
                epsilon: -1.0,
                ..cfg()
            },
            0.001,
            "epsilon",
        );
        check(
            TwoTimeScaleConfig {
                off_below_mps: 0.0,
                ..cfg()
            },
            0.001,
            "off_below_mps",
        );
        check(
            TwoTimeScaleConfig {
                slip_ref: SlipRef::Fixed(1.0),
                ..cfg()
            },
            0.001,
            "slip_ref",
        );
        let e = ControllerConfig::TwoTimeScale(cfg())
            .validate(0.0)
            .unwrap_err();
        assert!(e.to_string().contains("period_s"), "{e}");
    }

    /// Anti-windup, by hand: with λ held below λr the law saturates at the
    /// driver's demand; because the estimator integrates the *applied*
    /// torque, its fixed point is λ̂ - λ = ε b T_driver (μ̂ = T/(r Fz)) and
    /// the torque falls as soon as the slip exceeds the reference, instead
    /// of staying saturated while a wound-up δ̂ unwinds.
    #[test]
    fn estimator_is_fed_the_applied_torque() {
        let p = WheelParams::paper();
        let mut c = TwoTimeScale::new(&cfg(), p, 0.001);
        let v = 10.0;
        let at = |slip: f64| StepInput {
            omega_radps: v * (1.0 - slip) / p.radius_m,
            v_ref_mps: v,
            driver_torque_nm: 2000.0,
            dt_s: 0.001,
            load_ratio: 0.0,
            slip_ref_max: 0.0,
            held: false,
        };
        let mut out = c.step(&at(0.10));
        for _ in 0..50 {
            out = c.step(&at(0.10));
        }
        let b = p.radius_m / (v * p.inertia_kgm2);
        assert_eq!(out.torque_nm, 2000.0);
        assert!(
            (out.slip_hat - 0.10 - 0.001 * b * 2000.0).abs() < 1e-9,
            "{out:?}"
        );
        let mu = 2000.0 / (p.radius_m * p.normal_load_n);
        assert!((out.mu_hat - mu).abs() < 1e-9, "{out:?}");
        // Slip jumps to 0.16: e = 0.01 and the observer sees the jump too,
        // δ̂ = -(λ̂ - λ)/(b ε) with λ̂ = 0.10 + ε b 2000: about 645 N m, well
        // below the demand (a wound-up δ̂ would keep it at 2000).
        let out = c.step(&at(0.16));
        let lambda_hat = 0.10 + 0.001 * b * 2000.0;
        let expected = -1000.0 * 0.01 / b + (lambda_hat - 0.16) / (b * 0.001);
        assert!(expected > 500.0 && expected < 800.0, "{expected}");
        assert!(
            (out.torque_nm - expected).abs() < 1e-6,
            "{out:?} vs {expected}"
        );
    }

    #[test]
    fn passes_the_driver_through_below_switch_off() {
        let mut c = TwoTimeScale::new(&cfg(), WheelParams::paper(), 0.001);
        let out = c.step(&StepInput {
            omega_radps: 0.0,
            v_ref_mps: 0.19,
            driver_torque_nm: 1234.0,
            dt_s: 0.001,
            load_ratio: 0.0,
            slip_ref_max: 0.0,
            held: false,
        });
        assert_eq!(out.torque_nm, 1234.0);
        assert!(!out.intervening);
    }

    #[test]
    fn locked_wheel_releases_the_brake() {
        let mut c = TwoTimeScale::new(&cfg(), WheelParams::paper(), 0.001);
        let out = c.step(&StepInput {
            omega_radps: 0.0,
            v_ref_mps: 10.0,
            driver_torque_nm: 2000.0,
            dt_s: 0.001,
            load_ratio: 0.0,
            slip_ref_max: 0.0,
            held: false,
        });
        assert_eq!(out.torque_nm, 0.0);
        assert!(out.intervening);
        assert_eq!(out.slip, 1.0);
    }

    #[test]
    fn held_samples_cap_k1_on_the_sample_clock() {
        let c = TwoTimeScaleConfig { k1: 300.0, ..cfg() };
        // k1·T = 1.5 by default: 150 at 100 Hz, 75 at 50 Hz.
        assert_eq!(c.for_held_samples(0.010).k1, 150.0);
        assert_eq!(c.for_held_samples(0.020).k1, 75.0);
        // Never raised, and never to k1 <= 1 however slow the wheel.
        assert_eq!(c.for_held_samples(0.002).k1, 300.0);
        assert_eq!(c.for_held_samples(5.0).k1, 2.0);
        let c = TwoTimeScaleConfig {
            held_sample_k1t: Some(1.0),
            ..c
        };
        assert_eq!(c.for_held_samples(0.010).k1, 100.0);
        // Only k1 changes.
        let held = c.for_held_samples(0.010);
        assert_eq!(TwoTimeScaleConfig { k1: 300.0, ..held }, c);
        for bad in [0.0, 2.0, f64::NAN] {
            let c = TwoTimeScaleConfig {
                held_sample_k1t: Some(bad),
                ..cfg()
            };
            assert!(c.validate(0.001).is_err(), "{bad} accepted");
        }
    }
}
