//! Offline closed-loop simulation of the reference sheet's quarter car
//! (`absd sim`), plus the tyre model shared with the 4-wheel simulator (the actuator
//! model is [`crate::actuator`], shared with the daemon's controllers).
//!
//! Why a separate plant and not the daemon on a virtual bus: the paper's
//! numbers are a property of the control law and the quarter-car model, and
//! reproducing them must not depend on CAN timing, quantisation or a Python
//! plant. The same [`crate::control::Controller`] values run here and in the
//! daemon, so a law verified here is the law deployed.

pub mod quarter_car;
pub mod scenario;
pub mod tyre;
pub mod vehicle4;

pub use quarter_car::{run, run_with, Metrics, SimResult, TraceRow};
pub use scenario::{Scenario, ScenarioError};

pub use crate::control::G;
