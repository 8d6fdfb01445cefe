//! A UDS (ISO 14229-1) server over the kernel's ISO-TP (ISO 15765-2), so that
//! absd answers a workshop tester as a brake ECU does (issue 19, item 3):
//! sessions, ECU reset, identification and live data by DID, the fault
//! memory's DTCs with freeze frames and extended data, clear,
//! ControlDTCSetting, SecurityAccess and, behind it, the per-wheel actuator
//! test (RoutineControl). docs/uds.md is the user's view.
//!
//! Why it is split this way:
//!
//! - [`server`] is a pure request → response function (no I/O, time is an
//!   argument), so every service and every negative response code is a unit
//!   test and a fuzz target, without a CAN bus.
//! - [`did`] is the data-identifier table as data (number, length, scaling,
//!   the "not available" encoding), the one place the byte layouts are
//!   written; docs/uds.md's table is the same.
//! - [`isotp`] is the transport: two kernel ISO-TP sockets (physical and
//!   functional requests) polled by a thread of its own, which runs the
//!   session timer and never touches the control loop.
//! - [`routine`] is the actuator test's hand-over to the control loop (two
//!   atomic words) and the conditions it runs under; the loop runs the test
//!   itself (`runtime::actuator_test`), because only the loop sees this
//!   step's inputs.
//! - [`config`] is the `[uds]` section, typed and validated here so that the
//!   config module only embeds it.
//!
//! The server reads the daemon through [`Backend`] (the fault memory under
//! its owner's lock, a copy of the loop's published values, the identity,
//! the restart), so it never holds a reference into the control loop and
//! `runtime` can depend on `uds`, not the reverse.

pub mod config;
pub mod did;
pub mod isotp;
pub mod routine;
pub mod server;

pub use config::{UdsConfig, UdsConfigError};
pub use isotp::{spawn, UdsError, UdsStats, UdsThread};
pub use server::{Addressing, Server, ServerOptions, Session};

use crate::diag::memory::FaultMemory;

/// The daemon as the UDS server sees it.
///
/// Implementations must not block for long: the server's thread answers the
/// tester from these calls (P2 is 50 ms).
pub trait Backend: Send + Sync + 'static {
    /// Runs `f` on the fault memory under the backend's lock; if `f` returns
    /// true the memory changed (a clear) and the backend persists it.
    fn with_memory(&self, f: &mut dyn FnMut(&mut FaultMemory) -> bool);
    /// The live values for 0x22 (a copy; the backend reads the loop's
    /// published values).
    fn live(&self) -> LiveData;
    /// Identity for 0x22: software version, config digest bytes.
    fn identity(&self) -> Identity;
    /// 0x11: ask the service to restart; false when it cannot. Called before
    /// the positive response is sent, so it must only *schedule* the
    /// restart (the response has to get out first: the transport writes it
    /// right after `handle` returns, and waits until it is on the bus).
    fn request_reset(&self) -> bool;
    /// 0x31: hands `command` to the control loop's actuator test
    /// ([`routine`]); false when there is no control loop to run it (the
    /// request is then refused with 0x22). A backend without a loop (`absd
    /// uds-serve`, the tests' benches) keeps this default.
    fn routine(&self, _command: routine::Command) -> bool {
        false
    }
    /// The actuator test's status as the loop last published it, and
    /// whether the loop has taken the latest request; `None` without a
    /// control loop.
    fn routine_status(&self) -> Option<(routine::Status, bool)> {
        None
    }
}

/// The live values, in SI units; NaN where a value is unknown (the DID then
/// carries its "not available" encoding, see [`did`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LiveData {
    /// The four rim speeds (m/s; FL, FR, RL, RR).
    pub wheel_mps: [f64; 4],
    /// Reference speed (m/s).
    pub v_ref_mps: f64,
    pub slip: [f64; 4],
    pub mu_hat: [f64; 4],
    /// Commanded pressure per wheel (bar).
    pub command_bar: [f64; 4],
    /// The driver's pressure (bar).
    pub driver_bar: f64,
    /// ABS_MODE; [`LiveData::MODE_UNKNOWN`] when unknown.
    pub mode: u8,
    /// The supervisor's fault bits.
    pub fault_bits: u64,
    /// Loop counters; [`LiveData::COUNTER_UNKNOWN`] when unknown.
    pub steps: u64,
    pub overruns: u64,
    pub commands_sent: u64,
    pub tx_errors: u64,
    pub rx_rejected: u64,
}

impl LiveData {
    /// `mode` when unknown.
    pub const MODE_UNKNOWN: u8 = 0xFF;
    /// A counter (and `fault_bits`) when unknown.
    pub const COUNTER_UNKNOWN: u64 = u64::MAX;

    /// Everything unknown: what a server without a control loop
    /// (`absd uds-serve`) reports.
    pub fn unknown() -> LiveData {
        LiveData {
            wheel_mps: [f64::NAN; 4],
            v_ref_mps: f64::NAN,
            slip: [f64::NAN; 4],
            mu_hat: [f64::NAN; 4],
            command_bar: [f64::NAN; 4],
            driver_bar: f64::NAN,
            mode: Self::MODE_UNKNOWN,
            fault_bits: Self::COUNTER_UNKNOWN,
            steps: Self::COUNTER_UNKNOWN,
            overruns: Self::COUNTER_UNKNOWN,
            commands_sent: Self::COUNTER_UNKNOWN,
            tx_errors: Self::COUNTER_UNKNOWN,
            rx_rejected: Self::COUNTER_UNKNOWN,
        }
    }
}

/// What 0x22 reports about the software and its configuration.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Identity {
    /// DID 0xF195 (ASCII; longer than [`did::MAX_TEXT`] bytes is cut).
    pub software_version: String,
    /// DID 0xFD10: a digest of the configuration in force (its length is
    /// the backend's; at most [`did::MAX_TEXT`] bytes are sent).
    pub config_digest: Vec<u8>,
}
