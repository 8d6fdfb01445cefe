//! Estimators the controllers need but no sensor gives directly.
//!
//! The slip controllers need the vehicle's speed over ground; most cars measure only the wheel
//! speeds and a longitudinal accelerometer. [`ReferenceSpeed`] turns those (and a ground-speed
//! signal where one exists) into the reference speed; its module documentation explains the
//! model and its limits. [`BrakeGain`] measures the brake gain the car really has while it
//! brakes, which the friction estimate needs and no data sheet gives well.

pub mod brake_gain;
pub mod reference_speed;

pub use brake_gain::{BrakeGain, GainSample};

pub use reference_speed::{
    RefSource, RefSpeedConfig, RefSpeedInput, RefSpeedOutput, ReferenceSpeed,
};
