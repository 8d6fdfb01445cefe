//! Quarter-car scenario files (TOML) for `absd sim`.
//!
//! The file has the tables `[vehicle]`, `[initial]`, `[[road]]` (one or more
//! segments), `[driver]`, optional `[actuator]`, `[controller]` and optional
//! `[sim]`. Every table rejects unknown keys: a misspelt key in a braking
//! scenario silently falling back to a default would produce a plausible but
//! wrong stopping distance. `[controller]` is the same table the daemon
//! config uses ([`ControllerConfig`]) plus `period_s`; it is split off and
//! parsed separately so that the controller keys stay defined in one place.
//!
//! Road segments: the first applies from the start; each later one has
//! exactly one of `from_time_s` or `from_distance_m` and takes over once its
//! condition holds (time and distance only grow, so the active segment is the
//! last one whose condition holds). A segment is either a named `surface` or
//! explicit Burckhardt `c1`, `c2`, `c3`.

use super::tyre::{Burckhardt, Surface};
use super::G;
use crate::actuator::{ActuatorConfig, ActuatorError};
use crate::control::{ControlConfigError, ControllerConfig, WheelParams};
use serde::Deserialize;

/// A scenario that could not be loaded; the message names the table and key.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// Not valid TOML, or a key unknown / of the wrong type.
    #[error("{origin}: {message}")]
    Toml {
        /// File name or other origin.
        origin: String,
        /// The parser's message (with line and column where known).
        message: String,
    },
    /// A value out of range or an inconsistent combination.
    #[error("{origin}: {key}: {reason}")]
    Invalid {
        /// File name or other origin.
        origin: String,
        /// Table and key, e.g. `[vehicle] mass_kg`.
        key: String,
        /// Why.
        reason: String,
    },
    /// The `[controller]` table is invalid.
    #[error("{origin}: [controller] {source}")]
    Controller {
        /// File name or other origin.
        origin: String,
        /// The controller's own message.
        source: ControlConfigError,
    },
    /// The `[actuator]` table is invalid.
    #[error("{origin}: [actuator] {source}")]
    Actuator {
        /// File name or other origin.
        origin: String,
        /// The actuator's own message.
        source: ActuatorError,
    },
}

/// `[vehicle]`: the quarter car.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Vehicle {
    /// Mass carried by this wheel (kg).
    pub mass_kg: f64,
    /// Rolling radius (m).
    pub wheel_radius_m: f64,
    /// Wheel inertia (kg m^2).
    pub wheel_inertia_kgm2: f64,
    /// Brake gain (N m/bar), only for the pressure output and the rule-based
    /// controller's pressure rates; default 20 (the plant's front brake).
    #[serde(default = "d_torque_per_bar")]
    pub torque_per_bar: f64,
}

fn d_torque_per_bar() -> f64 {
    20.0
}

impl Vehicle {
    /// The paper's quarter hatchback (1230/4 kg, 0.31 m, 0.6 kg m^2).
    pub fn paper() -> Vehicle {
        Vehicle {
            mass_kg: 1230.0 / 4.0,
            wheel_radius_m: 0.31,
            wheel_inertia_kgm2: 0.6,
            torque_per_bar: 20.0,
        }
    }

    /// Vertical load Fz = m g (N).
    pub fn normal_load_n(&self) -> f64 {
        self.mass_kg * G
    }

    /// The controller's view of this wheel (nominal Fz = m g).
    pub fn wheel_params(&self) -> WheelParams {
        WheelParams {
            radius_m: self.wheel_radius_m,
            inertia_kgm2: self.wheel_inertia_kgm2,
            normal_load_n: self.normal_load_n(),
            torque_per_bar: self.torque_per_bar,
            actuator: None,
        }
    }
}

/// `[initial]`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Initial {
    /// Vehicle speed at t = 0 (m/s); the wheel starts free-rolling.
    pub speed_mps: f64,
}

/// `[driver]`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Driver {
    /// Brake torque demand (N m), applied from t = 0.
    pub torque_nm: f64,
    /// Linear ramp of the demand from 0 (s); default 0 (a step, as in the paper).
    #[serde(default)]
    pub ramp_s: f64,
}

impl Driver {
    /// The demand at time `t`.
    pub fn demand(&self, t: f64) -> f64 {
        if self.ramp_s > 0.0 && t < self.ramp_s {
            self.torque_nm * t / self.ramp_s
        } else {
            self.torque_nm
        }
    }
}

/// `[sim]`: integration and stop settings (all optional).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimSettings {
    /// Lowest plant integration rate (Hz); the plant step is period_s / n
    /// for the smallest whole n reaching it. Default 10 000.
    #[serde(default = "d_plant_hz")]
    pub plant_rate_hz: f64,
    /// The run ends when the vehicle speed falls below this (m/s); default 0.05.
    #[serde(default = "d_stop")]
    pub stop_below_mps: f64,
    /// The run ends after this simulated time in any case (s); default 60.
    #[serde(default = "d_max_time")]
    pub max_time_s: f64,
}

fn d_plant_hz() -> f64 {
    10_000.0
}
fn d_stop() -> f64 {
    0.05
}
fn d_max_time() -> f64 {
    60.0
}

impl Default for SimSettings {
    fn default() -> Self {
        SimSettings {
            plant_rate_hz: d_plant_hz(),
            stop_below_mps: d_stop(),
            max_time_s: d_max_time(),
        }
    }
}

/// When a road segment starts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SegmentStart {
    /// The first segment.
    Begin,
    /// At this time (s).
    Time(f64),
    /// At this travelled distance (m).
    Distance(f64),
}

/// One road segment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RoadSegment {
    /// When it takes over.
    pub start: SegmentStart,
    /// Its friction curve.
    pub curve: Burckhardt,
    /// The named surface, if it is one.
    pub surface: Option<Surface>,
}

impl RoadSegment {
    /// A named surface from the start.
    pub fn uniform(surface: Surface) -> RoadSegment {
        RoadSegment {
            start: SegmentStart::Begin,
            curve: surface.curve(),
            surface: Some(surface),
        }
    }

    /// A label for reports: the surface name or the coefficients.
    pub fn label(&self) -> String {
        match self.surface {
            Some(s) => s.name().to_string(),
            None => format!(
                "c1={} c2={} c3={}",
                self.curve.c1, self.curve.c2, self.curve.c3
            ),
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RoadFile {
    surface: Option<Surface>,
    c1: Option<f64>,
    c2: Option<f64>,
    c3: Option<f64>,
    from_time_s: Option<f64>,
    from_distance_m: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    vehicle: Vehicle,
    initial: Initial,
    road: Vec<RoadFile>,
    driver: Driver,
    actuator: Option<ActuatorConfig>,
    controller: toml::Table,
    #[serde(default)]
    sim: SimSettings,
}

/// A validated quarter-car braking scenario.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    /// The quarter car.
    pub vehicle: Vehicle,
    /// Initial vehicle speed (m/s).
    pub initial_speed_mps: f64,
    /// Road segments, first from the start.
    pub road: Vec<RoadSegment>,
    /// The driver's demand.
    pub driver: Driver,
    /// The brake actuator; `None` = ideal.
    pub actuator: Option<ActuatorConfig>,
    /// The controller under test.
    pub controller: ControllerConfig,
    /// Control period (s).
    pub period_s: f64,
    /// Integration and stop settings.
    pub sim: SimSettings,
    /// What the loader ignored (keys of other controller kinds), for a warning.
    pub warnings: Vec<String>,
}

impl Scenario {
    /// The controller's view of the wheel: the quarter car's parameters
    /// with the plant's `[actuator]` as the wheel's actuator, which an
    /// actuator-aware controller without a model of its own uses.
    pub fn wheel_params(&self) -> WheelParams {
        WheelParams {
            actuator: self.actuator,
            ..self.vehicle.wheel_params()
        }
    }

    /// The paper's numerical set-up on one surface: quarter car from 10 m/s,
    /// 2000 N m demand, ideal actuator, 1 ms control period.
    pub fn paper(surface: Surface, controller: ControllerConfig) -> Scenario {
        Scenario {
            vehicle: Vehicle::paper(),
            initial_speed_mps: 10.0,
            road: vec![RoadSegment::uniform(surface)],
            driver: Driver {
                torque_nm: 2000.0,
                ramp_s: 0.0,
            },
            actuator: None,
            controller,
            period_s: 0.001,
            sim: SimSettings::default(),
            warnings: Vec::new(),
        }
    }

    /// Parses and validates a scenario file's text.
    pub fn from_toml(text: &str, origin: &str) -> Result<Scenario, ScenarioError> {
        let toml_err = |e: toml::de::Error| ScenarioError::Toml {
            origin: origin.to_string(),
            message: e.to_string().trim_end().to_string(),
        };
        let file: ScenarioFile = toml::from_str(text).map_err(toml_err)?;
        let invalid = |key: String, reason: &str| ScenarioError::Invalid {
            origin: origin.to_string(),
            key,
            reason: reason.to_string(),
        };
        let mut table = file.controller;
        let period_s = match table.remove("period_s") {
            None => 0.001,
            Some(toml::Value::Float(x)) => x,
            Some(toml::Value::Integer(i)) => i as f64,
            Some(_) => {
                return Err(invalid(
                    "[controller] period_s".into(),
                    "must be a number (seconds)",
                ))
            }
        };
        let (controller, ignored) =
            ControllerConfig::from_table(table).map_err(|message| ScenarioError::Toml {
                origin: origin.to_string(),
                message: format!("[controller]: {message}"),
            })?;
        let warnings = if ignored.is_empty() {
            Vec::new()
        } else {
            vec![format!(
                "{origin}: [controller] keys of other kinds ignored for kind = \"{}\": {}",
                controller.kind(),
                ignored.join(", ")
            )]
        };
        let mut road = Vec::with_capacity(file.road.len());
        for (i, r) in file.road.iter().enumerate() {
            let key = |k: &str| format!("[[road]] #{} {k}", i + 1);
            let (curve, surface) = match (r.surface, r.c1, r.c2, r.c3) {
                (Some(s), None, None, None) => (s.curve(), Some(s)),
                (None, Some(c1), Some(c2), Some(c3)) => (Burckhardt { c1, c2, c3 }, None),
                (Some(_), ..) => {
                    return Err(invalid(
                        key("surface"),
                        "give either surface or c1, c2, c3, not both",
                    ))
                }
                _ => {
                    return Err(invalid(
                        key("surface"),
                        "needs surface = \"..\" or all of c1, c2, c3",
                    ))
                }
            };
            let start = match (i, r.from_time_s, r.from_distance_m) {
                (0, None, None) => SegmentStart::Begin,
                (0, ..) => {
                    return Err(invalid(
                        key("from_time_s"),
                        "the first segment applies from the start; from_time_s / from_distance_m belong to later ones",
                    ))
                }
                (_, Some(t), None) => SegmentStart::Time(t),
                (_, None, Some(d)) => SegmentStart::Distance(d),
                _ => {
                    return Err(invalid(
                        key("from_time_s"),
                        "a later segment needs exactly one of from_time_s or from_distance_m",
                    ))
                }
            };
            road.push(RoadSegment {
                start,
                curve,
                surface,
            });
        }
        let s = Scenario {
            vehicle: file.vehicle,
            initial_speed_mps: file.initial.speed_mps,
            road,
            driver: file.driver,
            actuator: file.actuator,
            controller,
            period_s,
            sim: file.sim,
            warnings,
        };
        s.validate(origin)?;
        Ok(s)
    }

    /// Reads and parses a scenario file.
    pub fn from_file(path: &std::path::Path) -> Result<Scenario, ScenarioError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError::Toml {
            origin: origin.clone(),
            message: e.to_string(),
        })?;
        Scenario::from_toml(&text, &origin)
    }

    /// Checks ranges and consistency; `origin` labels the messages.
    pub fn validate(&self, origin: &str) -> Result<(), ScenarioError> {
        let invalid = |key: &str, reason: &str| ScenarioError::Invalid {
            origin: origin.to_string(),
            key: key.to_string(),
            reason: reason.to_string(),
        };
        let pos = |key: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(invalid(key, &format!("{v}: must be a finite number > 0")))
            }
        };
        let nonneg = |key: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(invalid(key, &format!("{v}: must be a finite number >= 0")))
            }
        };
        pos("[vehicle] mass_kg", self.vehicle.mass_kg)?;
        pos("[vehicle] wheel_radius_m", self.vehicle.wheel_radius_m)?;
        pos(
            "[vehicle] wheel_inertia_kgm2",
            self.vehicle.wheel_inertia_kgm2,
        )?;
        pos("[vehicle] torque_per_bar", self.vehicle.torque_per_bar)?;
        pos("[initial] speed_mps", self.initial_speed_mps)?;
        if self.initial_speed_mps > 100.0 {
            return Err(invalid("[initial] speed_mps", "must be at most 100 m/s"));
        }
        nonneg("[driver] torque_nm", self.driver.torque_nm)?;
        nonneg("[driver] ramp_s", self.driver.ramp_s)?;
        pos("[controller] period_s", self.period_s)?;
        pos("[sim] plant_rate_hz", self.sim.plant_rate_hz)?;
        pos("[sim] stop_below_mps", self.sim.stop_below_mps)?;
        pos("[sim] max_time_s", self.sim.max_time_s)?;
        if self.period_s * self.sim.plant_rate_hz > 100_000.0 {
            return Err(invalid(
                "[sim] plant_rate_hz",
                "more than 100 000 plant steps per control period",
            ));
        }
        if self.road.is_empty() {
            return Err(invalid("[[road]]", "at least one segment is required"));
        }
        let (mut last_t, mut last_d) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
        for (i, r) in self.road.iter().enumerate() {
            let label = |k: &str| format!("[[road]] #{} {k}", i + 1);
            for (k, v) in [("c1", r.curve.c1), ("c2", r.curve.c2), ("c3", r.curve.c3)] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(invalid(
                        &label(k),
                        &format!("{v}: must be a finite number >= 0"),
                    ));
                }
            }
            if r.curve.peak().1 <= 0.0 {
                return Err(invalid(
                    &label("c1"),
                    "the friction curve has no positive peak",
                ));
            }
            match r.start {
                SegmentStart::Begin if i > 0 => {
                    return Err(invalid(
                        &label("from_time_s"),
                        "only the first segment has no start",
                    ))
                }
                SegmentStart::Time(t) => {
                    nonneg(&label("from_time_s"), t)?;
                    if t <= last_t {
                        return Err(invalid(
                            &label("from_time_s"),
                            "must increase from segment to segment",
                        ));
                    }
                    last_t = t;
                }
                SegmentStart::Distance(d) => {
                    nonneg(&label("from_distance_m"), d)?;
                    if d <= last_d {
                        return Err(invalid(
                            &label("from_distance_m"),
                            "must increase from segment to segment",
                        ));
                    }
                    last_d = d;
                }
                _ => {}
            }
        }
        if let Some(a) = &self.actuator {
            a.validate(self.plant_step_s())
                .map_err(|source| ScenarioError::Actuator {
                    origin: origin.to_string(),
                    source,
                })?;
        }
        self.controller
            .build(self.wheel_params(), self.period_s)
            .map_err(|source| ScenarioError::Controller {
                origin: origin.to_string(),
                source,
            })?;
        Ok(())
    }

    /// Plant steps per control period.
    pub fn substeps(&self) -> usize {
        ((self.period_s * self.sim.plant_rate_hz).ceil() as usize).max(1)
    }

    /// The plant integration step (s).
    pub fn plant_step_s(&self) -> f64 {
        self.period_s / self.substeps() as f64
    }

    /// True when the road is one segment.
    pub fn is_uniform(&self) -> bool {
        self.road.len() == 1
    }

    /// v0^2 / (2 g μ_peak) for a uniform road, the physical limit.
    pub fn ideal_distance_m(&self) -> Option<f64> {
        self.is_uniform().then(|| {
            let mu = self.road[0].curve.peak().1;
            self.initial_speed_mps.powi(2) / (2.0 * G * mu)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = r#"
[vehicle]
mass_kg = 307.5
wheel_radius_m = 0.31
wheel_inertia_kgm2 = 0.6
[initial]
speed_mps = 10.0
[[road]]
surface = "dry_concrete"
[[road]]
surface = "snow"
from_time_s = 0.5
[driver]
torque_nm = 2000.0
[controller]
kind = "two-time-scale"
period_s = 0.001
k1 = 1000.0
epsilon = 0.001
slip_ref = 0.15
actuator_aware = false
off_below_mps = 0.2
"#;

    #[test]
    fn parses_the_issue_keys() {
        let s = Scenario::from_toml(BASE, "t.toml").unwrap();
        assert_eq!(s.road.len(), 2);
        assert_eq!(s.road[1].start, SegmentStart::Time(0.5));
        assert_eq!(s.road[1].surface, Some(Surface::Snow));
        assert_eq!(s.period_s, 0.001);
        assert_eq!(s.substeps(), 10);
        assert_eq!(s.ideal_distance_m(), None);
        assert_eq!(s.controller, ControllerConfig::default());
    }

    fn err(text: &str) -> String {
        Scenario::from_toml(text, "t.toml").unwrap_err().to_string()
    }

    #[test]
    fn errors_name_the_key() {
        let e = err(&BASE.replace("mass_kg", "mass"));
        assert!(e.contains("t.toml") && e.contains("mass"), "{e}");
        let e = err(&BASE.replace("k1 = 1000.0", "k1 = 1000.0\nkq = 3.0"));
        assert!(e.contains("[controller]") && e.contains("kq"), "{e}");
        // A key of another kind is ignored with a warning.
        let s = Scenario::from_toml(
            &BASE.replace("k1 = 1000.0", "k1 = 1000.0\nkp = 3.0"),
            "t.toml",
        )
        .unwrap();
        assert_eq!(s.warnings.len(), 1);
        assert!(s.warnings[0].contains("kp"), "{:?}", s.warnings);
        // actuator_aware takes the scenario's [actuator]; without one it is an error.
        let aware = BASE.replace("actuator_aware = false", "actuator_aware = true");
        let e = err(&aware);
        assert!(
            e.contains("actuator_aware") && e.contains("needs an actuator model"),
            "{e}"
        );
        let s =
            Scenario::from_toml(&format!("{aware}\n[actuator]\nlag_s = 0.01\n"), "t.toml").unwrap();
        assert_eq!(s.wheel_params().actuator.map(|a| a.lag_s), Some(0.01));
        // An own model only with actuator_aware, and only with a lag.
        let e = err(&BASE.replace("k1 = 1000.0", "k1 = 1000.0\nactuator_lag_s = 0.01"));
        assert!(
            e.contains("actuator_lag_s") && e.contains("only with actuator_aware"),
            "{e}"
        );
        let e = err(&aware.replace("k1 = 1000.0", "k1 = 1000.0\nactuator_dead_time_s = 0.002"));
        assert!(e.contains("needs actuator_lag_s"), "{e}");
        let e = err(&BASE.replace("k1 = 1000.0", "k1 = 3000.0"));
        assert!(
            e.contains("[controller]") && e.contains("k1*period_s"),
            "{e}"
        );
        let e = err(&BASE.replace("from_time_s = 0.5", ""));
        assert!(e.contains("[[road]] #2"), "{e}");
        let e = err(&BASE.replace("surface = \"snow\"", "surface = \"mud\""));
        assert!(e.contains("mud"), "{e}");
        let e = err(&BASE.replace("speed_mps = 10.0", "speed_mps = -1.0"));
        assert!(e.contains("[initial] speed_mps"), "{e}");
        let e = err(&format!("{BASE}\n[actuator]\nlag_s = -0.01\n"));
        assert!(e.contains("[actuator] lag_s"), "{e}");
        let e = err(&format!("{BASE}\n[actuator]\nlag = 0.01\n"));
        assert!(e.contains("lag"), "{e}");
        let e = err(&BASE.replace("period_s = 0.001", "period_s = \"fast\""));
        assert!(e.contains("period_s"), "{e}");
    }

    #[test]
    fn coefficients_instead_of_a_name() {
        let text = BASE.replace(
            "surface = \"dry_concrete\"",
            "c1 = 1.1973\nc2 = 25.168\nc3 = 0.5373",
        );
        let s = Scenario::from_toml(&text, "t.toml").unwrap();
        assert_eq!(s.road[0].curve, Surface::DryConcrete.curve());
        assert_eq!(s.road[0].surface, None);
        let e = err(&BASE.replace("surface = \"dry_concrete\"", "c1 = 1.0"));
        assert!(e.contains("[[road]] #1"), "{e}");
    }
}
