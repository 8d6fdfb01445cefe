//! Why the daemon could not start; shared by the pieces of `daemon`.

use crate::can_io::BusError;
use crate::runtime::core::CoreError;

/// Errors starting the daemon.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    #[error(transparent)]
    Core(#[from] CoreError),
    /// `realtime.require_realtime` is set and something could not be had.
    #[error("real-time set-up failed (realtime.require_realtime = true): {0}")]
    Realtime(String),
    #[error("cannot spawn thread: {0}")]
    Spawn(std::io::Error),
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error("stopped while waiting for the CAN interface")]
    Stopped,
}
