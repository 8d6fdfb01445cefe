//! The daemon runtime: the control loop on its own thread, the receive thread,
//! and the hand-over structures between them.

pub mod actuator_test;
pub mod core;
pub mod daemon;
pub mod offline;
pub mod rx;
pub mod service;
pub mod snapshot;
pub mod telemetry;
pub mod timing;
