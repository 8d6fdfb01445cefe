//! Diagnostics as a brake ECU keeps them: a fault memory of DTCs with
//! ISO 14229-1 status bytes, freeze frames and occurrence counters, stored
//! so that it survives a rotated journal and a power loss (issue 19, items
//! 1 and 2).
//!
//! Why absd needs it: the journal and ABS_STATUS say what is wrong *now*;
//! a workshop, a HIL bench or a prototype's engineer reads what went wrong
//! during the drive with a UDS tester, after the fact, and expects the
//! answer a brake ECU gives: which DTC, confirmed or only pending, how
//! often, and the car's state (speeds, slip, μ̂, pressures, mode) when it
//! first happened. So the memory is modelled on the standard rather than
//! on absd's internal fault bits:
//!
//! - [`dtc`]: the table, one 3-byte DTC (SAE J2012 style, `C1011-87`) per
//!   fault absd can detect, as data; [`dtc::Dtc::of`] maps a supervisor
//!   fault to its DTC.
//! - [`memory`]: the status-bit rules, debounce to confirm, aging to heal,
//!   the freeze frame of the first failure, ControlDTCSetting. Pure logic
//!   (time is an argument, no I/O, no allocation, no panic on any input),
//!   so every rule is a unit test.
//! - [`store`]: the versioned, checksummed file in the state directory,
//!   replaced atomically (temporary file, fsync, rename, fsync of the
//!   directory); a bad file is refused with a typed error and kept aside,
//!   never taken for an empty memory; [`store::Persister`] writes on its
//!   own thread, off the 1 kHz path.
//!
//! The daemon feeds it from `runtime::service::diagnostics`, and `uds`
//! serves it to a tester (docs/diagnostics.md, docs/uds.md). The layering: `diag` uses `supervisor` (its fault
//! reasons) and nothing of `runtime`, so that `runtime` can use it.

pub mod dtc;
pub mod memory;
pub mod store;

pub use dtc::{Dtc, DtcInfo, Fault, Input, InputFault, DTC_COUNT, DTC_TABLE};
pub use memory::{
    FaultMemory, FreezeFrame, LiveValues, Record, TestResult, UnknownGroup, AGING_CLEAN_CYCLES,
    CONFIRM_FAILED_REPORTS, GROUP_ALL, STATUS_AVAILABILITY_MASK,
};
pub use store::{FormatError, PersistStats, Persister, Store, StoreError};
