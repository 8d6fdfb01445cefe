//! Offline closed-loop simulation of the reference sheet's quarter car
//! (`absd sim`), plus the tyre and actuator models shared with the 4-wheel
//! simulator.

pub mod actuator;
pub mod tyre;

/// Gravitational acceleration used throughout (m/s^2), as in the sheet.
pub const G: f64 = 9.81;
