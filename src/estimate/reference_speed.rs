//! Vehicle reference speed from wheel speeds, longitudinal acceleration and (optionally) a
//! ground-speed sensor.
//!
//! # Why this is hard
//! Slip is `λ = (v - ω·r) / v`: an error of x % in `v` is an error of about x percentage points
//! in slip, and the two-time-scale controller regulates slip to 0.15. Under ABS braking *every*
//! wheel is slipping by roughly that amount at once, so the wheels say little about `v`: the
//! fastest wheel is ~15 % slow. Production ABS get away with it because their controllers cycle
//! (a wheel regularly spins back up to near free rolling); a continuous slip controller does not
//! cycle, so the estimator must carry `v` through the stop on the accelerometer.
//!
//! # Model and rules
//! State: `v` (the estimate) and `b`, the accelerometer offset (sensor bias plus road grade,
//! `ax_measured = dv/dt + b`). Every update runs exactly one of these branches:
//!
//! 1. **Ground speed** (`use_ground_speed`, signal present and plausible): output it. The signal
//!    typically arrives at 100 Hz but the estimator runs at 1 kHz, so between two new samples
//!    (a changed value) it is extrapolated with `ax - b`. It is *rejected* (source falls back to
//!    the wheels) when it jumps: it differs from the estimator's own one-step prediction by more
//!    than `ground_max_jump_mps` (plus `ground_jump_growth_mps_per_s` per second since the
//!    estimate was last anchored, because the prediction itself drifts); or when it disagrees
//!    grossly with the wheels: while braking it is below the fastest wheel (a braked wheel cannot
//!    roll faster than the car), when not braking it lies outside the span of the wheel speeds,
//!    each by more than `ground_wheel_tolerance * v + ground_wheel_tolerance_mps`. A rejected
//!    signal must be plausible for `ground_recover_updates` consecutive updates before it is used
//!    again, so a flickering sensor cannot toggle the source every step. The jump rule and the
//!    recovery count (unless the signal was rejected) apply only once the ground speed has been
//!    used: before that the estimate has no ground history to judge a jump by. This matters at
//!    a start mid-stop (a restart on a live bus): the 1 ms wheel speeds come before the first
//!    10 ms ground sample, so the estimate starts at the fastest slipping wheel, and judging the
//!    true ground speed a jump from it would keep the wheels' low speed, and the ABS off, for
//!    the rest of the stop
//!    (issue 16's gateway run). Locked wheels do not
//!    make a correct ground speed implausible: only "slower than a wheel" is checked while
//!    braking.
//! 2. **Not braking, wheels valid**: a second-order complementary observer
//!    `v' = (ax - b) + L1·(w - v)`, `b' = -L2·(w - v)` with a double pole at
//!    `1/observer_time_constant_s`. `w` is the second-fastest valid wheel when three or more are
//!    valid (one spinning driven wheel is ignored), else the fastest. The accelerometer carries
//!    the fast dynamics, the wheels the slow ones, and the observer *learns the accelerometer
//!    offset* while the car rolls freely — the only time the wheels tell the truth. The wheel
//!    correction is clamped to `track_max_correction_mps2` and the offset is learnt only while
//!    the innovation is small, so a transient (a wheel spinning up) does not corrupt `b`. The
//!    same observer, fed the ground speed, learns `b` whenever the ground speed is used.
//!    Without `ax` the estimate follows `w` with time constant `no_ax_time_constant_s`.
//! 3. **Braking, no usable ground speed**: dead reckoning `v' = ax - b` with `b` frozen. The
//!    wheels are used only as a *lower bound*: if the fastest wheel is above the estimate (the
//!    estimate has drifted low, or a wheel is back near free rolling in an ABS release), the
//!    estimate is lifted towards it at up to `braking_rise_rate_mps2`. It is never pulled *down*
//!    towards the wheels, so the common all-wheel slip of ~15 % does not drag it down.
//!    If the low-passed deceleration is below
//!    `coast_decel_mps2` for `coast_delay_s` the tyres carry almost no force, so the fastest wheel is free rolling
//!    (slip below ~2 % on every surface of the sheet): the estimate follows it instead of the
//!    accelerometer. This
//!    closes the worst loop of dead reckoning: an estimate drifting high makes the controller
//!    see slip where there is none, it releases the brakes, the car stops decelerating, and
//!    dead reckoning alone would never bring the estimate down again (the car would roll on
//!    unbraked).
//!    Without `ax` the slope is the low-passed slope of the fastest wheel (the "extrapolate the
//!    last deceleration" rule of production ABS), the coasting rule uses that slope as the
//!    deceleration, and the estimate is also kept within `no_ax_max_slip` above the fastest
//!    wheel.
//! 4. **Nothing valid** ([`RefSource::Hold`]): coast on `ax - b` if present, otherwise hold.
//!
//! In every branch the slope of the estimate is bounded to `[-max_decel_mps2, +max_accel_mps2]`
//! (defaults -1.2 g and +0.5 g: no tyre does better), and while all valid wheels read standstill
//! the estimate decelerates by at least `stopped_min_decel_mps2` (on zero-speed wheels the car is
//! either stopped or sliding, and neither accelerates), so it settles at exactly 0 at standstill
//! instead of integrating accelerometer noise. Inputs that are not finite or out of range are
//! treated as missing; `dt` is clamped to `[0, 0.1 s]`. No branch allocates or can produce NaN.
//!
//! # Known failure modes
//! - **Accelerometer offset during braking.** Dead reckoning integrates any offset not learnt
//!   beforehand: the error grows as `Δb · t_brake`. Long, low-mu stops (ice: tens of seconds)
//!   are the worst case. The offset learnt before the stop (sensor bias and the grade at that
//!   moment) is removed; a grade change during the stop is not. A *negative* residual makes the
//!   estimate too low; the slip controllers then brake the wheels down with it (they hold the
//!   wheels about λr below the estimate), so the fastest-wheel bound cannot stop the drift and
//!   on a long stop the estimate can reach zero before the car stops (then the controllers
//!   switch off and the wheels lock). A *positive* residual makes it too high; with a fixed
//!   λr the controller then releases the wheels to free rolling, the car stops decelerating,
//!   and the coasting rule bounds the error at about `1/(1-λr) - 1` (17.6 %). On ice, whose
//!   friction saturates at 1-2 % slip, the car keeps decelerating with nearly free-rolling
//!   wheels, so a controller that may run large slip (the adaptive reference searching a flat
//!   peak) is not rescued by that rule: the estimate drifts up unbounded. tests/refspeed.rs
//!   prints these figures; learning the offset while rolling freely removes them.
//! - **All four wheels locked.** The wheels only bound `v` from below by 0: the estimate is pure
//!   dead reckoning until a wheel recovers.
//! - **Long all-wheel slip phases** (a continuous slip controller holds all four wheels at
//!   ~15 % slip for the whole stop): same as above, the estimate is only as good as `ax`. Rule 3
//!   keeps this from becoming a *systematic* 15 % error, but cannot cancel drift.
//! - **No accelerometer while braking.** The slope is taken from the fastest wheel, which under
//!   all-wheel slip decelerates like the car only if its slip is constant (at slip λ it
//!   decelerates `(1 - λ)` times as fast, so the estimate drifts high), and the estimate is only
//!   kept within the band `[w_max, w_max / (1 - no_ax_max_slip)]`: errors of the order of λr,
//!   either way. A continuous slip controller needs the accelerometer: in closed loop with
//!   the paper's controller the estimate sits ~1/(1-λr) high, the controller keeps releasing,
//!   and the stops are 1.8-8.7 times longer than with the true speed (tests/refspeed.rs, column
//!   "no ax"); on ice the estimate instead collapses with the wheels.
//! - **Two spinning driven wheels** (not braking): the second-fastest wheel spins too; the
//!   clamp on the wheel correction bounds how fast the estimate follows it.
//! - A ground-speed sensor with a constant offset smaller than the wheel tolerance is accepted.
//! - The coasting rule assumes a surface where a slipping tyre decelerates the car by more
//!   than `coast_decel_mps2` (0.25 m/s²; ice of the sheet gives 0.49). On a surface below
//!   mu ~0.03 the estimate is pulled towards slipping wheels.

use serde::Deserialize;

/// Standard gravity (m/s²), for the default slope bounds.
const G: f64 = 9.806_65;
/// Largest `dt` used for one update; a longer gap is integrated as this.
const MAX_DT_S: f64 = 0.1;
/// Largest |ax| (m/s²) taken as a real measurement.
const MAX_ABS_AX_MPS2: f64 = 3.0 * G;
/// Largest innovation (m/s) at which the accelerometer offset is still learnt.
const LEARN_MAX_INNOVATION_MPS: f64 = 0.5;

/// Configuration of [`ReferenceSpeed`] (the `[reference_speed]` table of the daemon config).
/// Every key is optional; unknown keys are rejected.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RefSpeedConfig {
    /// Use the ground-speed signal when it is present and plausible. Default `true`.
    pub use_ground_speed: bool,
    /// Largest difference (m/s) between the ground speed and the estimator's own one-step
    /// prediction that is not a jump. Default 1.0.
    pub ground_max_jump_mps: f64,
    /// Growth of that tolerance (m/s per second) while the estimate runs on dead reckoning,
    /// covering its drift. Default 0.3.
    pub ground_jump_growth_mps_per_s: f64,
    /// Relative tolerance of the ground-speed/wheel comparison. Default 0.10.
    pub ground_wheel_tolerance: f64,
    /// Absolute tolerance (m/s) of the ground-speed/wheel comparison. Default 1.0.
    pub ground_wheel_tolerance_mps: f64,
    /// Consecutive plausible updates before a rejected ground speed is used again. Default 50.
    pub ground_recover_updates: u32,
    /// Largest deceleration (m/s², positive) the estimate may follow. Default 1.2 g = 11.77.
    pub max_decel_mps2: f64,
    /// Largest acceleration (m/s²) the estimate may follow. Default 0.5 g = 4.90.
    pub max_accel_mps2: f64,
    /// Wheel or ground speeds above this (m/s) are invalid. Default 100.
    pub max_speed_mps: f64,
    /// Time constant (s) of the wheel/ground-tracking observer (double pole). Default 0.5.
    pub observer_time_constant_s: f64,
    /// Bound (m/s²) of the observer's wheel correction. Default 2.0.
    pub track_max_correction_mps2: f64,
    /// Time constant (s) of wheel tracking when no accelerometer is available. Default 0.05.
    pub no_ax_time_constant_s: f64,
    /// Time constant (s) of the fastest wheel's slope filter (braking without `ax`). Default 0.1.
    pub wheel_slope_time_constant_s: f64,
    /// Learn the accelerometer offset while the wheels or the ground speed are trusted.
    /// Default `true`.
    pub learn_ax_offset: bool,
    /// Bound (m/s²) of the learnt accelerometer offset. Default 1.5 (about 9 degrees of grade).
    pub ax_offset_max_mps2: f64,
    /// Braking without an accelerometer: the estimate is kept at most this slip above the
    /// fastest wheel (`v <= w_max / (1 - no_ax_max_slip)`). Default 0.2.
    pub no_ax_max_slip: f64,
    /// While braking, rate (m/s²) at which the estimate is lifted to a faster wheel. Default 10.
    pub braking_rise_rate_mps2: f64,
    /// While braking, a (low-passed) deceleration below this (m/s²) means the tyres carry
    /// almost no force, so the fastest wheel is free rolling and the estimate is pulled down
    /// to it. Default 0.25.
    pub coast_decel_mps2: f64,
    /// Time constant (s) of that deceleration filter and of the pull. Default 0.05.
    pub coast_time_constant_s: f64,
    /// How long (s) the deceleration must stay below `coast_decel_mps2` before the pull starts
    /// (so that the onset of braking, when the deceleration is still building up, is not
    /// mistaken for coasting). Default 0.2.
    pub coast_delay_s: f64,
    /// Wheel speed (m/s) below which a wheel counts as stopped. Default 0.1.
    pub standstill_mps: f64,
    /// Minimum deceleration (m/s²) while every valid wheel is stopped. Default 0.3.
    pub stopped_min_decel_mps2: f64,
}

impl Default for RefSpeedConfig {
    fn default() -> Self {
        RefSpeedConfig {
            use_ground_speed: true,
            ground_max_jump_mps: 1.0,
            ground_jump_growth_mps_per_s: 0.3,
            ground_wheel_tolerance: 0.10,
            ground_wheel_tolerance_mps: 1.0,
            ground_recover_updates: 50,
            max_decel_mps2: 1.2 * G,
            max_accel_mps2: 0.5 * G,
            max_speed_mps: 100.0,
            observer_time_constant_s: 0.5,
            track_max_correction_mps2: 2.0,
            no_ax_time_constant_s: 0.05,
            wheel_slope_time_constant_s: 0.1,
            learn_ax_offset: true,
            ax_offset_max_mps2: 1.5,
            no_ax_max_slip: 0.2,
            braking_rise_rate_mps2: 10.0,
            coast_decel_mps2: 0.25,
            coast_time_constant_s: 0.05,
            coast_delay_s: 0.2,
            standstill_mps: 0.1,
            stopped_min_decel_mps2: 0.3,
        }
    }
}

/// A [`RefSpeedConfig`] value that cannot work.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("reference_speed.{key}: {reason}")]
pub struct RefSpeedConfigError {
    /// The offending key.
    pub key: &'static str,
    /// Why it is rejected.
    pub reason: &'static str,
}

impl RefSpeedConfig {
    /// The keys that must be finite and positive, with their values.
    fn positive_keys(&self) -> [(&'static str, f64); 13] {
        [
            ("ground_max_jump_mps", self.ground_max_jump_mps),
            (
                "ground_wheel_tolerance_mps",
                self.ground_wheel_tolerance_mps,
            ),
            ("max_decel_mps2", self.max_decel_mps2),
            ("max_accel_mps2", self.max_accel_mps2),
            ("max_speed_mps", self.max_speed_mps),
            ("observer_time_constant_s", self.observer_time_constant_s),
            ("track_max_correction_mps2", self.track_max_correction_mps2),
            ("no_ax_time_constant_s", self.no_ax_time_constant_s),
            (
                "wheel_slope_time_constant_s",
                self.wheel_slope_time_constant_s,
            ),
            ("braking_rise_rate_mps2", self.braking_rise_rate_mps2),
            ("coast_time_constant_s", self.coast_time_constant_s),
            ("standstill_mps", self.standstill_mps),
            ("stopped_min_decel_mps2", self.stopped_min_decel_mps2),
        ]
    }

    /// The keys that must be finite and non-negative, with their values.
    fn non_negative_keys(&self) -> [(&'static str, f64); 5] {
        [
            ("coast_delay_s", self.coast_delay_s),
            ("coast_decel_mps2", self.coast_decel_mps2),
            (
                "ground_jump_growth_mps_per_s",
                self.ground_jump_growth_mps_per_s,
            ),
            ("ground_wheel_tolerance", self.ground_wheel_tolerance),
            ("ax_offset_max_mps2", self.ax_offset_max_mps2),
        ]
    }

    /// Checks every key; the error names the first bad one.
    pub fn validate(&self) -> Result<(), RefSpeedConfigError> {
        let positive = self
            .positive_keys()
            .map(|(k, v)| (k, v, v > 0.0, "must be a finite number > 0"));
        let non_negative = self
            .non_negative_keys()
            .map(|(k, v)| (k, v, v >= 0.0, "must be a finite number >= 0"));
        for (key, value, ok, reason) in positive.into_iter().chain(non_negative) {
            if !(value.is_finite() && ok) {
                return Err(RefSpeedConfigError { key, reason });
            }
        }
        if !(0.0..0.9).contains(&self.no_ax_max_slip) {
            return Err(RefSpeedConfigError {
                key: "no_ax_max_slip",
                reason: "must be in [0, 0.9)",
            });
        }
        Ok(())
    }

    /// This configuration with every invalid value replaced by its default, so that an
    /// estimator built from an unvalidated configuration still cannot produce NaN.
    fn sanitized(&self) -> RefSpeedConfig {
        let d = RefSpeedConfig::default();
        let pos = |x: f64, def: f64| if x.is_finite() && x > 0.0 { x } else { def };
        let nonneg = |x: f64, def: f64| if x.is_finite() && x >= 0.0 { x } else { def };
        RefSpeedConfig {
            use_ground_speed: self.use_ground_speed,
            ground_max_jump_mps: pos(self.ground_max_jump_mps, d.ground_max_jump_mps),
            ground_jump_growth_mps_per_s: nonneg(
                self.ground_jump_growth_mps_per_s,
                d.ground_jump_growth_mps_per_s,
            ),
            ground_wheel_tolerance: nonneg(self.ground_wheel_tolerance, d.ground_wheel_tolerance),
            ground_wheel_tolerance_mps: pos(
                self.ground_wheel_tolerance_mps,
                d.ground_wheel_tolerance_mps,
            ),
            ground_recover_updates: self.ground_recover_updates,
            max_decel_mps2: pos(self.max_decel_mps2, d.max_decel_mps2),
            max_accel_mps2: pos(self.max_accel_mps2, d.max_accel_mps2),
            max_speed_mps: pos(self.max_speed_mps, d.max_speed_mps),
            observer_time_constant_s: pos(
                self.observer_time_constant_s,
                d.observer_time_constant_s,
            ),
            track_max_correction_mps2: pos(
                self.track_max_correction_mps2,
                d.track_max_correction_mps2,
            ),
            no_ax_time_constant_s: pos(self.no_ax_time_constant_s, d.no_ax_time_constant_s),
            wheel_slope_time_constant_s: pos(
                self.wheel_slope_time_constant_s,
                d.wheel_slope_time_constant_s,
            ),
            learn_ax_offset: self.learn_ax_offset,
            ax_offset_max_mps2: nonneg(self.ax_offset_max_mps2, d.ax_offset_max_mps2),
            no_ax_max_slip: if (0.0..0.9).contains(&self.no_ax_max_slip) {
                self.no_ax_max_slip
            } else {
                d.no_ax_max_slip
            },
            braking_rise_rate_mps2: pos(self.braking_rise_rate_mps2, d.braking_rise_rate_mps2),
            coast_decel_mps2: nonneg(self.coast_decel_mps2, d.coast_decel_mps2),
            coast_time_constant_s: pos(self.coast_time_constant_s, d.coast_time_constant_s),
            coast_delay_s: nonneg(self.coast_delay_s, d.coast_delay_s),
            standstill_mps: pos(self.standstill_mps, d.standstill_mps),
            stopped_min_decel_mps2: pos(self.stopped_min_decel_mps2, d.stopped_min_decel_mps2),
        }
    }
}

/// One update's inputs.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RefSpeedInput {
    /// Wheel circumferential speeds ω·r (m/s), FL FR RL RR; `None` = invalid.
    pub wheel_mps: [Option<f64>; 4],
    /// Measured longitudinal acceleration (m/s², positive forward); `None` = invalid.
    pub ax_mps2: Option<f64>,
    /// Ground speed (m/s); `None` = no valid ground speed.
    pub ground_mps: Option<f64>,
    /// The driver is braking (or the ABS is active).
    pub braking: bool,
    /// Time since the previous update (s).
    pub dt_s: f64,
}

/// Where the reference speed came from in one update.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RefSource {
    /// The ground-speed signal (plausible, extrapolated between its samples).
    Ground,
    /// Estimated from the wheel speeds and the accelerometer.
    WheelEstimate,
    /// No valid wheel speed or ground speed: coasting on `ax`, or holding.
    Hold,
}

/// One update's result.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefSpeedOutput {
    /// Reference speed (m/s), finite and >= 0.
    pub v_mps: f64,
    /// Where it came from.
    pub source: RefSource,
}

/// Summary of the valid wheel speeds of one update.
#[derive(Clone, Copy, Debug)]
struct WheelStats {
    count: usize,
    max: f64,
    second: f64,
    min: f64,
}

impl WheelStats {
    fn of(wheels: &[Option<f64>; 4], max_speed: f64) -> WheelStats {
        let mut s = WheelStats {
            count: 0,
            max: 0.0,
            second: 0.0,
            min: f64::INFINITY,
        };
        for w in wheels.iter().flatten() {
            // Slightly negative readings (reversing, sensor offset) count as standing still.
            if !w.is_finite() || *w < -1.0 || *w > max_speed {
                continue;
            }
            let w = w.max(0.0);
            s.count += 1;
            if w > s.max {
                s.second = s.max;
                s.max = w;
            } else if w > s.second {
                s.second = w;
            }
            s.min = s.min.min(w);
        }
        if s.count == 0 {
            s.min = 0.0;
        }
        s
    }

    /// The wheel to follow when not braking: robust to one spinning wheel.
    fn tracked(&self) -> f64 {
        if self.count >= 3 {
            self.second
        } else {
            self.max
        }
    }
}

/// The reference-speed estimator (see the module documentation). One instance per vehicle.
#[derive(Clone, Debug)]
pub struct ReferenceSpeed {
    cfg: RefSpeedConfig,
    initialized: bool,
    /// Observer state: the estimate (m/s) and the accelerometer offset (m/s²).
    v: f64,
    ax_offset: f64,
    /// The ground speed used (extrapolated) in the last update, if it was used.
    ground_used: Option<f64>,
    /// Whether the ground speed has been used since the start (or `reset`): until then the
    /// estimate has no ground history that a jump could be judged against.
    ground_ever_used: bool,
    /// Last raw ground sample, to detect new samples.
    ground_raw_prev: Option<f64>,
    /// Extrapolated ground speed (valid while `ground_raw_prev` is `Some`).
    ground_extrapolated: f64,
    ground_good_run: u32,
    ground_rejections: u64,
    /// The estimate rests on the braked wheels alone since the ground speed was lost (braking,
    /// no accelerometer): a lower bound, not a prediction a returning ground speed could jump
    /// from (see `check_ground`).
    wheels_only: bool,
    /// Time (s) since the estimate was last anchored to the ground speed or free-rolling wheels.
    dead_reckoning_s: f64,
    /// Fastest wheel of the previous update and its filtered slope (m/s²).
    fastest_prev: Option<f64>,
    fastest_slope: f64,
    /// Low-passed deceleration `-(ax - b)` (m/s²), for the coasting rule.
    decel_filtered: f64,
    /// Time (s) braking with the filtered deceleration below `coast_decel_mps2`.
    coasting_s: f64,
}

impl ReferenceSpeed {
    /// A fresh estimator; invalid configuration values are replaced by their defaults
    /// (call [`RefSpeedConfig::validate`] to report them).
    pub fn new(cfg: &RefSpeedConfig) -> Self {
        ReferenceSpeed {
            cfg: cfg.sanitized(),
            initialized: false,
            v: 0.0,
            ax_offset: 0.0,
            ground_used: None,
            ground_ever_used: false,
            ground_raw_prev: None,
            ground_extrapolated: 0.0,
            ground_good_run: 0,
            ground_rejections: 0,
            wheels_only: false,
            dead_reckoning_s: 0.0,
            fastest_prev: None,
            fastest_slope: 0.0,
            decel_filtered: 0.0,
            coasting_s: 0.0,
        }
    }

    /// Forgets all state (estimate, learnt offset, ground-speed history, counters).
    pub fn reset(&mut self) {
        *self = ReferenceSpeed::new(&self.cfg);
    }

    /// The learnt accelerometer offset (m/s²): `ax_measured - dv/dt`.
    pub fn ax_offset_mps2(&self) -> f64 {
        self.ax_offset
    }

    /// Updates in which a present ground speed was rejected as implausible.
    pub fn ground_rejections(&self) -> u64 {
        self.ground_rejections
    }

    /// One estimation step. Never allocates; the output is finite and >= 0.
    pub fn update(&mut self, input: &RefSpeedInput) -> RefSpeedOutput {
        let cfg = &self.cfg;
        let dt = if input.dt_s.is_finite() {
            input.dt_s.clamp(0.0, MAX_DT_S)
        } else {
            0.0
        };
        let wheels = WheelStats::of(&input.wheel_mps, cfg.max_speed_mps);
        let ax = input
            .ax_mps2
            .filter(|a| a.is_finite() && a.abs() <= MAX_ABS_AX_MPS2);
        self.update_wheel_slope(&wheels, dt);
        // Set while braking with neither the ground speed nor an accelerometer; cleared only
        // when the wheels roll freely again or the ground speed is used (not when `ax` comes
        // back: with VEHICLE_MOTION it returns with the ground speed, in the update that judges
        // the ground speed against this estimate).
        if !input.braking {
            self.wheels_only = false;
        } else if input.ground_mps.is_none() && ax.is_none() {
            self.wheels_only = true;
        }

        // The acceleration the estimate follows (before the standstill and slope bounds).
        let accel = match ax {
            Some(a) => a - self.ax_offset,
            None if input.braking => self.fastest_slope,
            None => 0.0,
        };
        let accel = self.bound_slope(accel, &wheels);
        // Without an accelerometer `accel` is the fastest wheel's slope while braking: at a
        // steady slip λ it decelerates (1 - λ) times as fast as the car, enough for the rule.
        let k = dt / (self.cfg.coast_time_constant_s + dt);
        self.decel_filtered += k * (-accel - self.decel_filtered);
        if input.braking && self.decel_filtered < self.cfg.coast_decel_mps2 {
            self.coasting_s += dt;
        } else {
            self.coasting_s = 0.0;
        }

        let cfg_no_ax_max_slip = self.cfg.no_ax_max_slip;
        let ground = self.check_ground(input, &wheels, accel, dt);
        let (v, source) = match ground {
            Some(g) => {
                if !self.initialized || !self.ground_ever_used {
                    self.v = g;
                }
                self.ground_ever_used = true;
                self.wheels_only = false;
                self.observe(g, ax.map(|_| accel), dt);
                self.dead_reckoning_s = 0.0;
                (g, RefSource::Ground)
            }
            None => {
                if let Some(g) = self.ground_used {
                    // The ground speed just dropped out: continue from it without a step.
                    self.v = g;
                }
                if wheels.count == 0 {
                    if self.initialized {
                        self.v += accel * dt;
                    }
                    self.dead_reckoning_s += dt;
                    (self.v, RefSource::Hold)
                } else if !self.initialized {
                    self.v = if input.braking {
                        wheels.max
                    } else {
                        wheels.tracked()
                    };
                    (self.v, RefSource::WheelEstimate)
                } else if input.braking {
                    if self.coasting_s >= self.cfg.coast_delay_s {
                        self.coast(&wheels, dt);
                    } else {
                        self.dead_reckon(accel, &wheels, dt);
                    }
                    if ax.is_none() {
                        self.v = self.v.min(wheels.max / (1.0 - cfg_no_ax_max_slip));
                    }
                    (self.v, RefSource::WheelEstimate)
                } else {
                    match ax {
                        Some(_) => self.observe(wheels.tracked(), Some(accel), dt),
                        None => self.follow(wheels.tracked(), dt),
                    }
                    self.dead_reckoning_s = 0.0;
                    (self.v, RefSource::WheelEstimate)
                }
            }
        };
        self.ground_used = ground;
        self.v = sane(self.v);
        if ground.is_some() || wheels.count > 0 {
            self.initialized = true;
        }
        RefSpeedOutput {
            v_mps: sane(v),
            source,
        }
    }

    /// Low-passed slope of the fastest wheel (used while braking without an accelerometer).
    fn update_wheel_slope(&mut self, wheels: &WheelStats, dt: f64) {
        if wheels.count == 0 {
            self.fastest_prev = None;
            return;
        }
        if let (Some(prev), true) = (self.fastest_prev, dt > 0.0) {
            let raw =
                ((wheels.max - prev) / dt).clamp(-self.cfg.max_decel_mps2, self.cfg.max_accel_mps2);
            let k = dt / (self.cfg.wheel_slope_time_constant_s + dt);
            self.fastest_slope += k * (raw - self.fastest_slope);
        }
        self.fastest_prev = Some(wheels.max);
    }

    /// Applies the physical bounds to the slope of the estimate.
    fn bound_slope(&self, accel: f64, wheels: &WheelStats) -> f64 {
        let mut a = accel;
        if wheels.count > 0 && wheels.max < self.cfg.standstill_mps {
            a = a.min(-self.cfg.stopped_min_decel_mps2);
        }
        a.clamp(-self.cfg.max_decel_mps2, self.cfg.max_accel_mps2)
    }

    /// The ground speed to use this update, if any (plausibility and recovery rules).
    fn check_ground(
        &mut self,
        input: &RefSpeedInput,
        wheels: &WheelStats,
        accel: f64,
        dt: f64,
    ) -> Option<f64> {
        let cfg = &self.cfg;
        let raw = match input.ground_mps {
            Some(g) if cfg.use_ground_speed => g,
            _ => {
                self.ground_raw_prev = None;
                self.ground_good_run = 0;
                return None;
            }
        };
        let in_range = raw.is_finite() && raw >= -1.0 && raw <= cfg.max_speed_mps;
        let candidate = if !in_range {
            None
        } else if self.ground_raw_prev == Some(raw) {
            // Same sample as before: extrapolate, but never far from the sample itself.
            let g = self.ground_extrapolated + accel * dt;
            Some(
                g.clamp(raw - cfg.ground_max_jump_mps, raw + cfg.ground_max_jump_mps)
                    .max(0.0),
            )
        } else {
            Some(raw.max(0.0))
        };
        self.ground_raw_prev = candidate.map(|_| raw);
        let Some(g) = candidate else {
            self.ground_good_run = 0;
            self.ground_rejections += 1;
            return None;
        };
        self.ground_extrapolated = g;

        let mut plausible = true;
        // The jump rule needs a ground history: an estimate that only the wheels have set (a
        // start mid-stop, when the wheel speeds came first) is a lower bound while braking, not
        // a prediction the first ground samples must match.
        // Nor while the estimate rests on braked wheels alone since the ground speed was lost:
        // with locked wheels and no accelerometer it falls with them, and the ground speed that
        // comes back (VEHICLE_MOTION after a timeout) would be a jump from it until the end of
        // the stop. A ground speed present but doubted keeps the rule (`wheels_only` is set only
        // by its absence).
        if self.initialized && self.ground_ever_used && !self.wheels_only {
            let predicted = self.ground_used.unwrap_or(self.v) + accel * dt;
            let tol =
                cfg.ground_max_jump_mps + cfg.ground_jump_growth_mps_per_s * self.dead_reckoning_s;
            plausible &= (g - predicted).abs() <= tol;
        }
        if wheels.count > 0 {
            let tol = cfg.ground_wheel_tolerance * g + cfg.ground_wheel_tolerance_mps;
            plausible &= g >= wheels.max - tol;
            if !input.braking {
                plausible &= g >= wheels.min - tol && g <= wheels.max + tol;
            }
        }
        if !plausible {
            self.ground_good_run = 0;
            self.ground_rejections += 1;
            return None;
        }
        self.ground_good_run = self.ground_good_run.saturating_add(1);
        // Never used and never doubted: nothing to recover from.
        let fresh = !self.ground_ever_used && self.ground_rejections == 0;
        let trusted = self.ground_used.is_some() || !self.initialized || fresh;
        (trusted || self.ground_good_run >= cfg.ground_recover_updates).then_some(g)
    }

    /// Complementary observer step towards a trusted measurement `y` (ground or free-rolling
    /// wheels); `accel` is `ax - b` (bounded) or `None` without an accelerometer.
    fn observe(&mut self, y: f64, accel: Option<f64>, dt: f64) {
        let Some(accel) = accel else {
            self.follow(y, dt);
            return;
        };
        let cfg = &self.cfg;
        let w0 = 1.0 / cfg.observer_time_constant_s;
        // Predict with the accelerometer, then correct with the measurement.
        let innovation = y - (self.v + accel * dt);
        let correction = (2.0 * w0 * innovation).clamp(
            -cfg.track_max_correction_mps2,
            cfg.track_max_correction_mps2,
        );
        let slope = (accel + correction).clamp(-cfg.max_decel_mps2, cfg.max_accel_mps2);
        self.v += slope * dt;
        if cfg.learn_ax_offset && innovation.abs() <= LEARN_MAX_INNOVATION_MPS {
            let b = self.ax_offset - w0 * w0 * innovation * dt;
            self.ax_offset = b.clamp(-cfg.ax_offset_max_mps2, cfg.ax_offset_max_mps2);
        }
    }

    /// First-order, slope-limited tracking of `y` (no accelerometer).
    fn follow(&mut self, y: f64, dt: f64) {
        let cfg = &self.cfg;
        let slope = ((y - self.v) / cfg.no_ax_time_constant_s)
            .clamp(-cfg.max_decel_mps2, cfg.max_accel_mps2);
        let step = slope * dt;
        // Do not overshoot the target within one long step.
        self.v = if step.abs() >= (y - self.v).abs() {
            y
        } else {
            self.v + step
        };
    }

    /// Braking without ground speed: dead reckoning, lower-bounded by the fastest wheel.
    /// The slope is not clipped to <= 0 sample by sample: that would rectify accelerometer
    /// noise into a bias (on ice, 0.3 m/s² of noise would become -0.006 m/s²); the coasting
    /// rule bounds an estimate that rises.
    fn dead_reckon(&mut self, accel: f64, wheels: &WheelStats, dt: f64) {
        self.v += accel * dt;
        if wheels.max > self.v {
            self.v += (wheels.max - self.v).min(self.cfg.braking_rise_rate_mps2 * dt);
        }
        self.dead_reckoning_s += dt;
    }
}

impl ReferenceSpeed {
    /// Braking but hardly decelerating: the tyres carry no force, so the fastest wheel is free
    /// rolling; the estimate follows it (not the accelerometer, whose offset may be what made
    /// the estimate drift in the first place).
    fn coast(&mut self, wheels: &WheelStats, dt: f64) {
        let k = dt / (self.cfg.coast_time_constant_s + dt);
        self.v += k * (wheels.max - self.v);
        self.dead_reckoning_s = 0.0;
    }
}

/// Finite and non-negative.
fn sane(v: f64) -> f64 {
    if v.is_finite() {
        v.max(0.0)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests;
