//! Speed units of real DBC files.
//!
//! Why a closed enum rather than a unit library: wheel speeds arrive in a
//! handful of spellings (opendbc alone uses "kph", "Kph", "km/h", "rpm",
//! "m/s", "Unit_KiloMeterPerHour", ...) and the daemon only ever needs to turn
//! them into m/s and rad/s; the wheel radius links angular and linear units.
//! Unknown spellings are `None`, so that the configuration must state the unit
//! explicitly instead of absd guessing.

use std::f64::consts::PI;

/// A speed unit: angular (per wheel) or linear.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SpeedUnit {
    /// Radians per second (wheel angular speed).
    RadPerS,
    /// Revolutions per minute (wheel angular speed).
    Rpm,
    /// Metres per second (circumferential speed).
    MPerS,
    /// Kilometres per hour.
    KmPerH,
    /// Miles per hour.
    Mph,
}

const KMH_TO_MPS: f64 = 1.0 / 3.6;
const MPH_TO_MPS: f64 = 0.44704; // exactly 1609.344 m / 3600 s

impl SpeedUnit {
    /// Recognises common spellings, case-insensitive, ignoring surrounding
    /// blanks: "rad/s", "rpm", "m/s", "km/h", "kph", "kmh",
    /// "Unit_KiloMeterPerHour", "mph", and similar `Unit_...` forms.
    pub fn parse(s: &str) -> Option<SpeedUnit> {
        let norm: String = s
            .trim()
            .to_ascii_lowercase()
            .chars()
            .filter(|c| !c.is_whitespace())
            .collect();
        Some(match norm.as_str() {
            "rad/s" | "rad/sec" | "rads" | "radps" | "rad_per_s" | "unit_radianpersecond" => {
                SpeedUnit::RadPerS
            }
            "rpm" | "1/min" | "u/min" | "r/min" | "unit_revolutionperminute" | "unit_rpm" => {
                SpeedUnit::Rpm
            }
            "m/s" | "mps" | "m/sec" | "unit_meterpersecond" | "unit_meterpersec" => {
                SpeedUnit::MPerS
            }
            "km/h"
            | "kph"
            | "kmh"
            | "kmph"
            | "km/hr"
            | "kmhr"
            | "kilometers/hour"
            | "unit_kilometerperhour"
            | "unit_kilometerperhr" => SpeedUnit::KmPerH,
            "mph" | "mi/h" | "miles/hour" | "unit_milesperhour" | "unit_mileperhour" => {
                SpeedUnit::Mph
            }
            _ => return None,
        })
    }

    /// True for the angular units (rad/s, rpm).
    pub fn is_angular(self) -> bool {
        matches!(self, SpeedUnit::RadPerS | SpeedUnit::Rpm)
    }

    /// Converts to linear speed in m/s; angular units use `wheel_radius_m`.
    pub fn to_m_per_s(self, value: f64, wheel_radius_m: f64) -> f64 {
        match self {
            SpeedUnit::RadPerS => value * wheel_radius_m,
            SpeedUnit::Rpm => value * (2.0 * PI / 60.0) * wheel_radius_m,
            SpeedUnit::MPerS => value,
            SpeedUnit::KmPerH => value * KMH_TO_MPS,
            SpeedUnit::Mph => value * MPH_TO_MPS,
        }
    }

    /// Converts to wheel angular speed in rad/s; linear units use `wheel_radius_m`.
    pub fn to_rad_per_s(self, value: f64, wheel_radius_m: f64) -> f64 {
        match self {
            SpeedUnit::RadPerS => value,
            SpeedUnit::Rpm => value * (2.0 * PI / 60.0),
            linear => linear.to_m_per_s(value, wheel_radius_m) / wheel_radius_m,
        }
    }

    /// The canonical spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            SpeedUnit::RadPerS => "rad/s",
            SpeedUnit::Rpm => "rpm",
            SpeedUnit::MPerS => "m/s",
            SpeedUnit::KmPerH => "km/h",
            SpeedUnit::Mph => "mph",
        }
    }
}

impl std::fmt::Display for SpeedUnit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl<'de> serde::Deserialize<'de> for SpeedUnit {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        SpeedUnit::parse(&s).ok_or_else(|| {
            serde::de::Error::custom(format!(
                "unknown speed unit {s:?} (expected rad/s, rpm, m/s, km/h, kph or mph)"
            ))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spellings() {
        for s in [
            "km/h",
            "kph",
            "Kph",
            "KMH",
            "Unit_KiloMeterPerHour",
            " km/h ",
        ] {
            assert_eq!(SpeedUnit::parse(s), Some(SpeedUnit::KmPerH), "{s}");
        }
        assert_eq!(SpeedUnit::parse("rad/s"), Some(SpeedUnit::RadPerS));
        assert_eq!(SpeedUnit::parse("RPM"), Some(SpeedUnit::Rpm));
        assert_eq!(SpeedUnit::parse("m/s"), Some(SpeedUnit::MPerS));
        assert_eq!(SpeedUnit::parse("MPH"), Some(SpeedUnit::Mph));
        assert_eq!(SpeedUnit::parse(""), None);
        assert_eq!(SpeedUnit::parse("bar"), None);
    }

    #[test]
    fn conversions() {
        // 36 km/h = 10 m/s; 10 m/s on a 0.5 m wheel = 20 rad/s.
        assert!((SpeedUnit::KmPerH.to_m_per_s(36.0, 0.5) - 10.0).abs() < 1e-12);
        assert!((SpeedUnit::KmPerH.to_rad_per_s(36.0, 0.5) - 20.0).abs() < 1e-12);
        // 60 rpm = 1 rev/s = 2*pi rad/s; on r = 0.31 m that is 2*pi*0.31 m/s.
        assert!((SpeedUnit::Rpm.to_rad_per_s(60.0, 0.31) - 2.0 * PI).abs() < 1e-12);
        assert!((SpeedUnit::Rpm.to_m_per_s(60.0, 0.31) - 2.0 * PI * 0.31).abs() < 1e-12);
        // 1 mph = 1609.344 m / 3600 s = 0.44704 m/s.
        assert!((SpeedUnit::Mph.to_m_per_s(100.0, 0.3) - 44.704).abs() < 1e-9);
        assert!((SpeedUnit::RadPerS.to_m_per_s(100.0, 0.31) - 31.0).abs() < 1e-12);
        assert!((SpeedUnit::MPerS.to_rad_per_s(31.0, 0.31) - 100.0).abs() < 1e-12);
    }

    #[test]
    fn deserializes() {
        #[derive(serde::Deserialize)]
        struct C {
            unit: SpeedUnit,
        }
        let c: C = serde_json::from_str(r#"{"unit":"Kph"}"#).unwrap();
        assert_eq!(c.unit, SpeedUnit::KmPerH);
        assert!(serde_json::from_str::<C>(r#"{"unit":"furlong/fortnight"}"#).is_err());
    }
}
