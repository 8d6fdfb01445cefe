//! Estimators the controllers need but no sensor gives directly.
//!
//! The slip controllers need the vehicle's speed over ground; most cars measure only the wheel
//! speeds and a longitudinal accelerometer. [`ReferenceSpeed`] turns those (and a ground-speed
//! signal where one exists) into the reference speed; its module documentation explains the
//! model and its limits.

pub mod reference_speed;

pub use reference_speed::{
    RefSource, RefSpeedConfig, RefSpeedInput, RefSpeedOutput, ReferenceSpeed,
};
