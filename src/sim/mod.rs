//! Offline closed-loop simulation of the reference sheet's quarter car
//! (`absd sim`), plus the tyre and actuator models shared with the 4-wheel
//! simulator.
//!
//! Why a separate plant and not the daemon on a virtual bus: the paper's
//! numbers are a property of the control law and the quarter-car model, and
//! reproducing them must not depend on CAN timing, quantisation or a Python
//! plant. The same [`crate::control::Controller`] values run here and in the
//! daemon, so a law verified here is the law deployed.

pub mod actuator;
pub mod quarter_car;
pub mod scenario;
pub mod tyre;
pub mod vehicle4;

pub use quarter_car::{run, run_with, Metrics, SimResult, TraceRow};
pub use scenario::{Scenario, ScenarioError};

/// Gravitational acceleration used throughout (m/s^2), as in the sheet.
pub const G: f64 = 9.81;
