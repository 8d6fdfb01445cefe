//! Per-wheel slip controllers behind one interface.
//!
//! Design decisions:
//! - **One wheel, one instance, no I/O.** The daemon runs four independent
//!   [`Controller`]s (FL, FR, RL, RR); the simulator runs one. Everything a
//!   controller needs arrives in [`StepInput`] each period, everything it
//!   decides leaves in [`StepOutput`], so the same code is tested offline and
//!   deployed on the bus.
//! - **Enum dispatch, not `Box<dyn>`.** [`Controller`] is a plain enum whose
//!   variants hold their whole state inline (fixed-size arrays for delay
//!   lines), so a step never allocates and the four wheels sit in one
//!   contiguous array.
//! - **Safety envelope shared by every kind.** Whatever the law computes, the
//!   torque leaves through [`envelope`]: it is clamped to `[0, driver demand]`
//!   (an ABS can only take torque away), non-finite inputs fall back to the
//!   driver's demand (conventional braking), and below the switch-off speed the
//!   demand passes through unchanged because slip is singular as v -> 0.
//! - **Configuration is data.** [`ControllerConfig`] is the `[controller]` table
//!   of both the sim scenario and the daemon config; `validate` rejects what
//!   would be unstable in discrete time with a message saying why, so a bad
//!   gain is a configuration error, not a wheel lock.

pub mod cross_wheel;
pub mod pid;
pub mod presets;
pub mod rule_based;
pub mod slip_ref;
pub mod two_time_scale;

pub use cross_wheel::{CrossWheel, CrossWheelConfig};
pub use pid::{Pid, PidConfig};
pub use rule_based::{RuleBased, RuleBasedConfig};
pub use slip_ref::{AdaptiveSlipConfig, SlipRef};
pub use two_time_scale::{TwoTimeScale, TwoTimeScaleConfig};

use serde::Deserialize;

/// Physical parameters of one wheel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WheelParams {
    /// Rolling radius r (m).
    pub radius_m: f64,
    /// Wheel inertia J (kg m^2).
    pub inertia_kgm2: f64,
    /// Nominal vertical load Fz (N), used only for the friction estimate μ̂.
    pub normal_load_n: f64,
    /// Brake torque per bar of brake pressure (N m / bar).
    pub torque_per_bar: f64,
    /// This wheel's brake actuator in torque units, if known (the daemon's
    /// `[wheels.<w>.actuator]` converted with `torque_per_bar`, a scenario's
    /// `[actuator]`); the actuator-aware controller models it.
    pub actuator: Option<crate::actuator::ActuatorConfig>,
}

impl WheelParams {
    /// The quarter car of the paper (m = 1230/4 kg, r = 0.31 m, J = 0.6 kg m^2,
    /// Fz = m g) with 20 N m/bar, the plant's front brake gain.
    pub fn paper() -> WheelParams {
        WheelParams {
            radius_m: 0.31,
            inertia_kgm2: 0.6,
            normal_load_n: 1230.0 / 4.0 * G,
            torque_per_bar: 20.0,
            actuator: None,
        }
    }

    /// Every parameter must be finite and strictly positive.
    pub fn validate(&self) -> Result<(), ControlConfigError> {
        for (key, value) in [
            ("radius_m", self.radius_m),
            ("inertia_kgm2", self.inertia_kgm2),
            ("normal_load_n", self.normal_load_n),
            ("torque_per_bar", self.torque_per_bar),
        ] {
            positive(key, value)?;
        }
        Ok(())
    }
}

/// What a controller receives each control period.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepInput {
    /// Wheel angular speed ω (rad/s), >= 0.
    pub omega_radps: f64,
    /// Vehicle reference speed v (m/s), measured or estimated.
    pub v_ref_mps: f64,
    /// Torque the driver asks for (N m); the upper bound of the output.
    pub driver_torque_nm: f64,
    /// Time since the previous step (s).
    pub dt_s: f64,
    /// The wheel's vertical load now over its nominal `normal_load_n`
    /// (load transfer under braking, from the daemon's `[vehicle]` and
    /// accelerometer); the friction estimate μ̂ is referred to it. A value
    /// that is not finite and > 0 (the default 0) means "nominal".
    pub load_ratio: f64,
    /// Upper bound of the reference slip this period (cross-wheel logic on
    /// split friction); a value that is not finite and > 0 (the default 0)
    /// means "none".
    pub slip_ref_max: f64,
    /// The wheel speed is the one of an earlier step, held: a car that sends
    /// its wheel speeds at 50-100 Hz, or a tone ring between two edges,
    /// against a 1 kHz loop. A controller with a model of the wheel predicts
    /// the slip from the last new sample instead of acting on a staircase,
    /// and updates its estimator on new samples only, over the time since
    /// the previous one (the default, false, is a new sample every step).
    pub held: bool,
}

/// What a controller decides each control period, with its internal signals.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepOutput {
    /// Brake torque to apply (N m), in `[0, max(driver, 0)]`.
    pub torque_nm: f64,
    /// The same as a brake pressure (bar), via `torque_per_bar`.
    pub pressure_bar: f64,
    /// Measured slip λ = (v - ωr)/v, clamped to [-1, 1]; 0 below the switch-off speed.
    pub slip: f64,
    /// The estimator's state λ̂ (equals `slip` for controllers without one).
    pub slip_hat: f64,
    /// Disturbance estimate δ̂ (N m) = -r Fz μ̂; 0 without an estimator.
    pub delta_hat: f64,
    /// Road friction estimate μ̂; 0 without an estimator.
    pub mu_hat: f64,
    /// Slip the controller regulates to; 0 for controllers without a reference.
    pub slip_ref: f64,
    /// True when the torque is below the driver's demand.
    pub intervening: bool,
}

/// One wheel's controller.
///
/// A period is two calls: [`propose`](Self::propose) decides the torque,
/// [`commit`](Self::commit) tells the controller the torque actually
/// commanded, which cross-wheel logic ([`cross_wheel`]) may have lowered; a
/// controller with an estimator feeds it the committed torque, so that its
/// estimate never attributes a torque it did not apply to the road.
/// [`step`](Self::step) is both, for a wheel on its own.
pub trait WheelController {
    /// One control period's decision. Never allocates, never returns NaN/inf.
    fn propose(&mut self, input: &StepInput) -> StepOutput;
    /// The torque commanded this period, in `[0, proposed]` (values outside
    /// are clamped). Must follow every `propose`.
    fn commit(&mut self, torque_nm: f64);
    /// `propose` and `commit` of the proposed torque.
    #[inline]
    fn step(&mut self, input: &StepInput) -> StepOutput {
        let out = self.propose(input);
        self.commit(out.torque_nm);
        out
    }
    /// Back to the state after construction (e.g. after a supervisor fallback).
    fn reset(&mut self);
}

/// Invalid controller configuration; the message names the key and says why.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ControlConfigError {
    /// A value is out of its allowed range.
    #[error("{key} = {value}: {reason}")]
    Invalid {
        /// The offending key (or expression of keys).
        key: &'static str,
        /// Its value.
        value: f64,
        /// Why it is rejected.
        reason: String,
    },
}

/// Gravitational acceleration used throughout (m/s^2), as in the sheet.
pub const G: f64 = 9.81;

/// The paper's reference slip λr: the default wherever a fixed λr is configured.
pub const PAPER_SLIP_REF: f64 = 0.15;

/// The paper's switch-off speed (m/s): below it every controller passes the
/// driver's demand through (slip is singular as v -> 0).
pub const PAPER_OFF_BELOW_MPS: f64 = 0.2;

/// serde default of `off_below_mps`, shared by every controller kind.
pub(crate) fn default_off_below_mps() -> f64 {
    PAPER_OFF_BELOW_MPS
}

pub(crate) fn invalid(
    key: &'static str,
    value: f64,
    reason: impl Into<String>,
) -> ControlConfigError {
    ControlConfigError::Invalid {
        key,
        value,
        reason: reason.into(),
    }
}

/// `value` must be finite and > 0.
pub(crate) fn positive(key: &'static str, value: f64) -> Result<(), ControlConfigError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(invalid(key, value, "must be a finite number > 0"))
    }
}

/// `value` must be finite and >= 0.
pub(crate) fn non_negative(key: &'static str, value: f64) -> Result<(), ControlConfigError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(invalid(key, value, "must be a finite number >= 0"))
    }
}

/// Driver pass-through ("no ABS"): the demand is applied unchanged.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PassThroughConfig {}

/// Constant torque (capped by the driver's demand), the paper's "no ABS" baseline.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConstantTorqueConfig {
    /// The torque applied whenever the driver asks for at least as much (N m).
    pub torque_nm: f64,
}

/// The `[controller]` table (without `period_s`, which belongs to the caller).
///
/// Internally tagged by `kind`. A key that no kind knows is rejected (a
/// typo); a key of another kind is ignored and reported by
/// [`ControllerConfig::from_table`], so that switching `kind` does not mean
/// deleting the other kinds' keys.
#[derive(Clone, Debug, PartialEq)]
pub enum ControllerConfig {
    /// The paper's two-time-scale law, optionally actuator-aware and with an adaptive slip reference.
    TwoTimeScale(TwoTimeScaleConfig),
    /// PID on slip.
    Pid(PidConfig),
    /// Threshold ABS with build / hold / dump phases.
    RuleBased(RuleBasedConfig),
    /// No ABS: the driver's demand passes through.
    PassThrough(PassThroughConfig),
    /// No ABS: a constant torque.
    ConstantTorque(ConstantTorqueConfig),
}

/// The tagged form serde derives; [`ControllerConfig`]'s own
/// `Deserialize` removes other kinds' keys before handing the table to it.
#[derive(Deserialize)]
#[serde(tag = "kind", deny_unknown_fields)]
enum Tagged {
    #[serde(rename = "two-time-scale")]
    TwoTimeScale(TwoTimeScaleConfig),
    #[serde(rename = "pid")]
    Pid(PidConfig),
    #[serde(rename = "rule-based")]
    RuleBased(RuleBasedConfig),
    #[serde(rename = "none")]
    PassThrough(PassThroughConfig),
    #[serde(rename = "constant-torque")]
    ConstantTorque(ConstantTorqueConfig),
}

impl From<Tagged> for ControllerConfig {
    fn from(t: Tagged) -> Self {
        match t {
            Tagged::TwoTimeScale(c) => ControllerConfig::TwoTimeScale(c),
            Tagged::Pid(c) => ControllerConfig::Pid(c),
            Tagged::RuleBased(c) => ControllerConfig::RuleBased(c),
            Tagged::PassThrough(c) => ControllerConfig::PassThrough(c),
            Tagged::ConstantTorque(c) => ControllerConfig::ConstantTorque(c),
        }
    }
}

/// The kinds and their keys, read from the serde derive itself (so the
/// lists cannot drift from the structs).
fn kinds() -> [(&'static str, &'static [&'static str]); 5] {
    [
        ("two-time-scale", struct_fields::<TwoTimeScaleConfig>()),
        ("pid", struct_fields::<PidConfig>()),
        ("rule-based", struct_fields::<RuleBasedConfig>()),
        ("none", struct_fields::<PassThroughConfig>()),
        ("constant-torque", struct_fields::<ConstantTorqueConfig>()),
    ]
}

/// The field names a derived `Deserialize` of a struct asks for: a
/// deserializer that records them from `deserialize_struct` and fails.
fn struct_fields<T: serde::de::DeserializeOwned>() -> &'static [&'static str] {
    use serde::de::{self, Visitor};
    struct Probe<'a>(&'a mut &'static [&'static str]);
    impl<'de> serde::Deserializer<'de> for Probe<'_> {
        type Error = de::value::Error;
        fn deserialize_any<V: Visitor<'de>>(self, _: V) -> Result<V::Value, Self::Error> {
            Err(de::Error::custom("probe"))
        }
        fn deserialize_struct<V: Visitor<'de>>(
            self,
            _: &'static str,
            fields: &'static [&'static str],
            _: V,
        ) -> Result<V::Value, Self::Error> {
            *self.0 = fields;
            Err(de::Error::custom("probe"))
        }
        serde::forward_to_deserialize_any! {
            bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string
            bytes byte_buf option unit unit_struct newtype_struct seq tuple
            tuple_struct map enum identifier ignored_any
        }
    }
    let mut fields: &'static [&'static str] = &[];
    let _ = T::deserialize(Probe(&mut fields));
    fields
}

impl ControllerConfig {
    /// Keys of `table` that belong to a kind other than its `kind` (and not
    /// to it): ignored when the table is parsed. Empty if `kind` is missing
    /// or unknown (then parsing reports that).
    pub fn foreign_keys<'a>(kind: &str, keys: impl IntoIterator<Item = &'a str>) -> Vec<String> {
        let all = kinds();
        let Some((_, own)) = all.iter().find(|(k, _)| *k == kind) else {
            return Vec::new();
        };
        keys.into_iter()
            .filter(|key| {
                *key != "kind"
                    && !own.contains(key)
                    && all.iter().any(|(_, fields)| fields.contains(key))
            })
            .map(str::to_string)
            .collect()
    }

    /// Parses a `[controller]` table; returns the configuration and the keys
    /// of other kinds that were ignored (for a warning).
    pub fn from_table(mut table: toml::Table) -> Result<(ControllerConfig, Vec<String>), String> {
        let kind = table
            .get("kind")
            .and_then(|v| v.as_str())
            .unwrap_or_default()
            .to_string();
        let ignored = Self::foreign_keys(&kind, table.keys().map(String::as_str));
        for k in &ignored {
            table.remove(k);
        }
        let tagged: Tagged = toml::Value::Table(table)
            .try_into()
            .map_err(|e: toml::de::Error| e.message().trim_end().to_string())?;
        Ok((tagged.into(), ignored))
    }
}

impl<'de> Deserialize<'de> for ControllerConfig {
    /// Other kinds' keys are dropped silently here; callers that can warn
    /// use [`ControllerConfig::foreign_keys`] (the daemon's config loader,
    /// the scenario loader).
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let table = toml::Table::deserialize(d)?;
        Self::from_table(table)
            .map(|(c, _)| c)
            .map_err(serde::de::Error::custom)
    }
}

impl Default for ControllerConfig {
    /// The paper's numerical set-up: k1 1000, ε 0.001, λr 0.15, off below 0.2 m/s.
    fn default() -> Self {
        ControllerConfig::TwoTimeScale(TwoTimeScaleConfig::default())
    }
}

impl ControllerConfig {
    /// The `kind` string of this configuration.
    pub fn kind(&self) -> &'static str {
        match self {
            ControllerConfig::TwoTimeScale(_) => "two-time-scale",
            ControllerConfig::Pid(_) => "pid",
            ControllerConfig::RuleBased(_) => "rule-based",
            ControllerConfig::PassThrough(_) => "none",
            ControllerConfig::ConstantTorque(_) => "constant-torque",
        }
    }

    /// Checks the configuration for a controller run every `period_s` seconds.
    pub fn validate(&self, period_s: f64) -> Result<(), ControlConfigError> {
        positive("period_s", period_s)?;
        match self {
            ControllerConfig::TwoTimeScale(c) => c.validate(period_s),
            ControllerConfig::Pid(c) => c.validate(period_s),
            ControllerConfig::RuleBased(c) => c.validate(period_s),
            ControllerConfig::PassThrough(_) => Ok(()),
            ControllerConfig::ConstantTorque(c) => non_negative("torque_nm", c.torque_nm),
        }
    }

    /// This configuration for a wheel whose speed is held between samples
    /// `interval_s` apart (see [`TwoTimeScaleConfig::for_held_samples`]);
    /// the other laws are unchanged.
    pub fn for_held_samples(&self, interval_s: f64) -> ControllerConfig {
        match self {
            ControllerConfig::TwoTimeScale(c) => {
                ControllerConfig::TwoTimeScale(c.for_held_samples(interval_s))
            }
            other => other.clone(),
        }
    }

    /// Validates, then builds a controller for one wheel.
    pub fn build(
        &self,
        params: WheelParams,
        period_s: f64,
    ) -> Result<Controller, ControlConfigError> {
        params.validate()?;
        match self {
            ControllerConfig::TwoTimeScale(c) => c.validate_for(&params, period_s)?,
            other => other.validate(period_s)?,
        }
        Ok(match self {
            ControllerConfig::TwoTimeScale(c) => {
                Controller::TwoTimeScale(TwoTimeScale::new(c, params, period_s))
            }
            ControllerConfig::Pid(c) => Controller::Pid(Pid::new(c, params)),
            ControllerConfig::RuleBased(c) => Controller::RuleBased(RuleBased::new(c, params)),
            ControllerConfig::PassThrough(_) => Controller::PassThrough(PassThrough { params }),
            ControllerConfig::ConstantTorque(c) => Controller::ConstantTorque(ConstantTorque {
                params,
                torque_nm: c.torque_nm,
            }),
        })
    }
}

/// A built controller of any kind (enum dispatch, state inline).
// The two-time-scale variant carries the actuator model's delay line inline
// (a few KiB): boxing it would put a heap pointer chase in every step, and
// four controllers are built once, so the size difference is the point.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
pub enum Controller {
    /// See [`TwoTimeScale`].
    TwoTimeScale(TwoTimeScale),
    /// See [`Pid`].
    Pid(Pid),
    /// See [`RuleBased`].
    RuleBased(RuleBased),
    /// See [`PassThrough`].
    PassThrough(PassThrough),
    /// See [`ConstantTorque`].
    ConstantTorque(ConstantTorque),
}

impl WheelController for Controller {
    #[inline]
    fn propose(&mut self, input: &StepInput) -> StepOutput {
        match self {
            Controller::TwoTimeScale(c) => c.propose(input),
            Controller::Pid(c) => c.propose(input),
            Controller::RuleBased(c) => c.propose(input),
            Controller::PassThrough(c) => c.propose(input),
            Controller::ConstantTorque(c) => c.propose(input),
        }
    }

    #[inline]
    fn commit(&mut self, torque_nm: f64) {
        match self {
            Controller::TwoTimeScale(c) => c.commit(torque_nm),
            Controller::Pid(c) => c.commit(torque_nm),
            Controller::RuleBased(c) => c.commit(torque_nm),
            Controller::PassThrough(c) => c.commit(torque_nm),
            Controller::ConstantTorque(c) => c.commit(torque_nm),
        }
    }

    fn reset(&mut self) {
        match self {
            Controller::TwoTimeScale(c) => c.reset(),
            Controller::Pid(c) => c.reset(),
            Controller::RuleBased(c) => c.reset(),
            Controller::PassThrough(c) => c.reset(),
            Controller::ConstantTorque(c) => c.reset(),
        }
    }
}

/// Sanitised view of one step's input, shared by every controller kind.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Sample {
    /// Driver demand, >= 0 and finite (0 if the input was not).
    pub driver: f64,
    /// Vehicle speed, finite and >= 0.
    pub v: f64,
    /// Slip clamped to [-1, 1] (0 when `active` is false).
    pub slip: f64,
    /// 1/v when `active` (one division per step, shared by the laws), else 0.
    pub inv_v: f64,
    /// Wheel circumferential speed ω r.
    pub wheel_mps: f64,
    /// Period, finite and > 0.
    pub dt: f64,
    /// False below the switch-off speed or for non-finite input: pass the demand through.
    pub active: bool,
    /// 1 / load ratio (1 for a nominal or unusable ratio).
    pub inv_load: f64,
    /// Upper bound of the reference slip (infinity: none).
    pub slip_ref_max: f64,
}

/// Sanitises the input: slip computation, switch-off, non-finite fallbacks.
#[inline]
pub(crate) fn sample(input: &StepInput, radius: f64, off_below: f64, period: f64) -> Sample {
    let driver = if input.driver_torque_nm.is_finite() {
        input.driver_torque_nm.max(0.0)
    } else {
        0.0
    };
    let finite = input.v_ref_mps.is_finite() && input.omega_radps.is_finite();
    let v = if finite {
        input.v_ref_mps.max(0.0)
    } else {
        0.0
    };
    let wheel_mps = if finite {
        input.omega_radps * radius
    } else {
        0.0
    };
    let dt = if input.dt_s.is_finite() && input.dt_s > 0.0 {
        input.dt_s
    } else {
        period
    };
    let active = finite && v >= off_below && v > 0.0;
    let inv_v = if active { 1.0 / v } else { 0.0 };
    let slip = clampf((v - wheel_mps) * inv_v, -1.0, 1.0);
    let inv_load = if input.load_ratio.is_finite() && input.load_ratio > 0.0 {
        1.0 / input.load_ratio
    } else {
        1.0
    };
    let slip_ref_max = if input.slip_ref_max.is_finite() && input.slip_ref_max > 0.0 {
        input.slip_ref_max
    } else {
        f64::INFINITY
    };
    Sample {
        inv_load,
        slip_ref_max,
        driver,
        v,
        slip,
        inv_v,
        wheel_mps,
        dt,
        active,
    }
}

/// `x` limited to [lo, hi] for finite x and lo <= hi; cheaper than
/// `f64::clamp` (no NaN handling, no bounds assertion) on the step path.
#[inline]
pub(crate) fn clampf(x: f64, lo: f64, hi: f64) -> f64 {
    if x < lo {
        lo
    } else if x > hi {
        hi
    } else {
        x
    }
}

/// Clamps a law's torque into the safety envelope and fills the common
/// outputs; `inv_tpb` is 1 / torque_per_bar.
#[inline]
pub(crate) fn envelope(torque: f64, s: &Sample, inv_tpb: f64) -> StepOutput {
    let torque = if torque.is_finite() {
        clampf(torque, 0.0, s.driver)
    } else {
        s.driver
    };
    StepOutput {
        torque_nm: torque,
        pressure_bar: torque * inv_tpb,
        slip: s.slip,
        slip_hat: s.slip,
        delta_hat: 0.0,
        mu_hat: 0.0,
        slip_ref: 0.0,
        intervening: torque < s.driver,
    }
}

/// No ABS: the driver's demand passes through.
#[derive(Clone, Debug)]
pub struct PassThrough {
    params: WheelParams,
}

impl WheelController for PassThrough {
    fn propose(&mut self, input: &StepInput) -> StepOutput {
        let s = sample(input, self.params.radius_m, 0.0, 1.0);
        envelope(s.driver, &s, 1.0 / self.params.torque_per_bar)
    }
    fn commit(&mut self, _: f64) {}
    fn reset(&mut self) {}
}

/// No ABS: a constant torque, never above the driver's demand.
#[derive(Clone, Debug)]
pub struct ConstantTorque {
    params: WheelParams,
    torque_nm: f64,
}

impl WheelController for ConstantTorque {
    fn propose(&mut self, input: &StepInput) -> StepOutput {
        let s = sample(input, self.params.radius_m, 0.0, 1.0);
        envelope(self.torque_nm, &s, 1.0 / self.params.torque_per_bar)
    }
    fn commit(&mut self, _: f64) {}
    fn reset(&mut self) {}
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<ControllerConfig, toml::de::Error> {
        toml::from_str(text)
    }

    #[test]
    fn config_is_tagged_by_kind_and_rejects_unknown_keys() {
        let c = parse("kind = \"two-time-scale\"\nk1 = 500.0\nepsilon = 0.002\n").unwrap();
        match c {
            ControllerConfig::TwoTimeScale(t) => {
                assert_eq!(t.k1, 500.0);
                assert_eq!(t.epsilon, 0.002);
                assert_eq!(t.slip_ref, SlipRef::Fixed(0.15));
                assert_eq!(t.off_below_mps, 0.2);
            }
            other => panic!("wrong kind {other:?}"),
        }
        let e = parse("kind = \"two-time-scale\"\nk2 = 5.0\n").unwrap_err();
        assert!(e.to_string().contains("k2"), "{e}");
        // Another kind's key is ignored (and reported), a key of no kind is not.
        let e = parse("kind = \"none\"\nk2 = 5.0\n").unwrap_err();
        assert!(e.to_string().contains("k2"), "{e}");
        assert_eq!(
            parse("kind = \"none\"\nk1 = 5.0\nkp = 3\n").unwrap(),
            ControllerConfig::PassThrough(PassThroughConfig {})
        );
        let table: toml::Table = toml::from_str(
            "kind = \"pid\"\nk1 = 5.0\nkp = 3.0\nslip_ref = 0.1\nactuator_aware = true\n",
        )
        .unwrap();
        let (c, ignored) = ControllerConfig::from_table(table).unwrap();
        assert_eq!(c.kind(), "pid");
        assert_eq!(ignored, ["actuator_aware", "k1"]);
        let table: toml::Table = toml::from_str("kind = \"pid\"\nk1 = 5.0\nkpp = 3.0\n").unwrap();
        let e = ControllerConfig::from_table(table).unwrap_err();
        assert!(e.contains("kpp"), "{e}");
        let e = parse("kind = \"fuzzy\"\n").unwrap_err();
        assert!(e.to_string().contains("fuzzy"), "{e}");
        assert_eq!(
            parse("kind = \"none\"\n").unwrap(),
            ControllerConfig::PassThrough(PassThroughConfig {})
        );
        let c = parse("kind = \"two-time-scale\"\nslip_ref = \"adaptive\"\n").unwrap();
        match c {
            ControllerConfig::TwoTimeScale(t) => assert_eq!(t.slip_ref, SlipRef::Adaptive),
            other => panic!("wrong kind {other:?}"),
        }
        assert!(parse("kind = \"two-time-scale\"\nslip_ref = \"best\"\n").is_err());
        // Integers and numeric strings (environment overrides) are numbers.
        let c = parse("kind = \"two-time-scale\"\nk1 = 500\nslip_ref = \"0.12\"\n").unwrap();
        match c {
            ControllerConfig::TwoTimeScale(t) => {
                assert_eq!(t.k1, 500.0);
                assert_eq!(t.slip_ref, SlipRef::Fixed(0.12));
            }
            other => panic!("wrong kind {other:?}"),
        }
    }

    #[test]
    fn pass_through_and_constant_respect_the_envelope() {
        let p = WheelParams::paper();
        let mut c = ControllerConfig::PassThrough(PassThroughConfig {})
            .build(p, 0.001)
            .unwrap();
        let mut input = StepInput {
            omega_radps: 0.0,
            v_ref_mps: 10.0,
            driver_torque_nm: 1500.0,
            dt_s: 0.001,
            load_ratio: 0.0,
            slip_ref_max: 0.0,
            held: false,
        };
        let out = c.step(&input);
        assert_eq!(out.torque_nm, 1500.0);
        assert_eq!(out.pressure_bar, 75.0);
        assert_eq!(out.slip, 1.0);
        assert!(!out.intervening);
        let mut k = ControllerConfig::ConstantTorque(ConstantTorqueConfig { torque_nm: 2000.0 })
            .build(p, 0.001)
            .unwrap();
        assert_eq!(k.step(&input).torque_nm, 1500.0);
        input.driver_torque_nm = 2500.0;
        assert_eq!(k.step(&input).torque_nm, 2000.0);
        input.driver_torque_nm = f64::NAN;
        assert_eq!(k.step(&input).torque_nm, 0.0);
        input.driver_torque_nm = -3.0;
        assert_eq!(c.step(&input).torque_nm, 0.0);
    }

    #[test]
    fn wheel_params_are_validated() {
        let mut p = WheelParams::paper();
        p.inertia_kgm2 = 0.0;
        let e = ControllerConfig::default().build(p, 0.001).unwrap_err();
        assert!(e.to_string().contains("inertia_kgm2"), "{e}");
    }
}
