//! Opening the bus, and reopening it after it went away: exponential backoff,
//! in short sleeps that a stop request can cut off, so neither a start-up
//! wait nor a reopen ever holds up SIGTERM.

use super::error::StartError;
use crate::can_io::{BusError, CanBus};
use std::sync::atomic::{AtomicBool, Ordering::Acquire};
use std::time::{Duration, Instant};

/// Exponential backoff between reopen attempts.
#[derive(Clone, Copy, Debug)]
pub struct Backoff {
    pub min: Duration,
    pub max: Duration,
}

impl Backoff {
    /// The delay after `cur`: doubled, within `[min, max]`.
    pub fn next(&self, cur: Duration) -> Duration {
        (cur * 2).min(self.max).max(self.min)
    }
}

/// Sleeps `d` in short pieces, returning early (true) when `stop` is set.
pub(super) fn sleep_unless(stop: &AtomicBool, d: Duration) -> bool {
    let end = Instant::now() + d;
    while Instant::now() < end {
        if stop.load(Acquire) {
            return true;
        }
        std::thread::sleep((end - Instant::now()).min(Duration::from_millis(20)));
    }
    stop.load(Acquire)
}

/// Opens the bus, retrying with backoff while `wait` is true (else the first
/// error is returned). `on_error` is told about each failure and the delay.
pub fn open_with_retry<B: CanBus>(
    bus: &mut B,
    filters: &[(u32, bool)],
    backoff: Backoff,
    wait: bool,
    stop: &AtomicBool,
    mut on_error: impl FnMut(&BusError, Duration),
) -> Result<(B::Tx, B::Rx), StartError> {
    let mut delay = backoff.min;
    loop {
        match bus.open(filters) {
            Ok(pair) => return Ok(pair),
            Err(e) if !wait => return Err(e.into()),
            Err(e) => {
                on_error(&e, delay);
                if sleep_unless(stop, delay) {
                    return Err(StartError::Stopped);
                }
                delay = backoff.next(delay);
            }
        }
    }
}
