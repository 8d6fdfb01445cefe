//! CAN I/O behind two small traits, so the daemon runs unchanged on SocketCAN
//! and on an in-memory bus (tests, CI without kernel CAN).
//!
//! Why a connector plus separate transmit and receive halves: the control loop
//! owns the transmit half and must never wait for the receive side, while a
//! dedicated receive thread blocks in `recv`. A lost interface is handled by the
//! receive thread calling [`CanBus::open`] again with backoff and handing the new
//! transmit half to the loop through a channel; the loop never reopens anything
//! itself. Each frame carries its arrival time on CLOCK_MONOTONIC: the kernel's
//! receive stamp (SO_TIMESTAMPNS) where the socket has one, converted from the
//! wall clock, else the time of the read. Why the kernel's: a raw socket
//! queues every frame from the moment it is bound, so a bus that is live
//! before absd starts, or a receive thread that stalls, leaves a backlog that
//! the next reads return in one burst; judged on read times such a burst is a
//! flood, judged on arrival times it is the sender's own cycle.
//!
//! The transmit half never waits: `send` refuses (EAGAIN/ENOBUFS) rather
//! than blocks, and `poll_echo` hands the loop the echoes of the frames it
//! sent, the sign that one has left, so that the loop's transmit gate
//! (`runtime::daemon::tx_path`) can keep a command from being queued behind
//! older ones.

pub mod bus_state;
pub mod memory;
pub mod socketcan;

pub use bus_state::{BusState, ErrorFrame};

use crate::frame::Frame;
use std::time::Duration;

/// A received frame with its timestamps.
#[derive(Clone, Copy, Debug)]
pub struct RxFrame {
    /// The frame.
    pub frame: Frame,
    /// CLOCK_MONOTONIC nanoseconds when the frame arrived: the kernel's
    /// receive stamp where there is one, else the read time.
    pub mono_ns: u64,
    /// CLOCK_MONOTONIC nanoseconds when the frame was read from the socket
    /// (`mono_ns` <= `read_ns`; the difference is the time it waited queued).
    pub read_ns: u64,
}

/// What the receive side reports besides frames.
#[derive(Clone, Copy, Debug)]
pub enum RxEvent {
    /// A data frame.
    Frame(RxFrame),
    /// An error frame from the controller (bus-off, error passive, ...):
    /// its SocketCAN error class bits and payload (see [`bus_state`]).
    BusError(ErrorFrame),
}

/// Errors of the CAN layer.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// The interface could not be opened (missing, AF_CAN unsupported, down).
    #[error("cannot open CAN interface {iface}: {source}")]
    Open {
        iface: String,
        source: std::io::Error,
    },
    /// An I/O error on an open socket (interface went down, buffer full, ...).
    #[error("CAN I/O on {iface}: {source}")]
    Io {
        iface: String,
        source: std::io::Error,
    },
    /// The in-memory bus was closed by the test side.
    #[error("bus closed")]
    Closed,
    /// The frame cannot be sent on this socket (e.g. FD frame on a classic socket).
    #[error("frame not representable on this socket: {0:?}")]
    Unsendable(Frame),
    /// The socket's buffer or the interface's queue is full (EAGAIN,
    /// ENOBUFS): the frame was not queued. A variant of its own, without the
    /// interface's name, so that a refusal on the loop allocates nothing.
    #[error("transmit queue full (errno {errno})")]
    Busy { errno: i32 },
}

impl BusError {
    /// True when the socket should be dropped and reopened (interface gone),
    /// false for transient conditions such as a full transmit queue.
    pub fn needs_reopen(&self) -> bool {
        match self {
            BusError::Open { .. } | BusError::Closed => true,
            BusError::Unsendable(_) | BusError::Busy { .. } => false,
            BusError::Io { source, .. } => !matches!(
                source.raw_os_error(),
                Some(libc::ENOBUFS) | Some(libc::EAGAIN) | Some(libc::EINTR)
            ),
        }
    }

    /// True when a send was refused because the socket's buffer or the
    /// interface's queue is full (EAGAIN, ENOBUFS): the frame was not queued.
    pub fn is_busy(&self) -> bool {
        match self {
            BusError::Busy { .. } => true,
            BusError::Io { source, .. } => matches!(
                source.raw_os_error(),
                Some(libc::ENOBUFS) | Some(libc::EAGAIN)
            ),
            _ => false,
        }
    }
}

/// The echo of a frame this transmit half sent: the sign that it has left
/// (on a controller that echoes on transmit completion, IFF_ECHO), with the
/// time it came back on CLOCK_MONOTONIC.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Echo {
    /// The frame's raw identifier.
    pub raw_id: u32,
    /// CLOCK_MONOTONIC nanoseconds of the echo: the kernel's receive stamp
    /// of the echo where there is one, else the read time.
    pub mono_ns: u64,
}

/// The transmit half, owned by the control loop. Neither method waits:
/// `send` refuses ([`BusError::is_busy`]) rather than blocks when the
/// socket or the interface's queue is full, and `poll_echo` returns `None`
/// when no echo is there yet.
pub trait CanTx: Send + 'static {
    /// Queues one frame for transmission, without waiting.
    fn send(&mut self, frame: &Frame) -> Result<(), BusError>;
    /// The next echo of a frame this half sent, in the order they were
    /// sent, without waiting.
    fn poll_echo(&mut self) -> Option<Echo>;
}

/// The receive half, owned by the receive thread.
pub trait CanRx: Send + 'static {
    /// Waits up to `timeout` for the next frame or bus event; `Ok(None)` on timeout.
    fn recv(&mut self, timeout: Duration) -> Result<Option<RxEvent>, BusError>;
}

/// Opens (and reopens) a bus. `filters` are the (raw id, extended) pairs the
/// daemon wants to receive; implementations install them as kernel filters.
pub trait CanBus: Send + 'static {
    /// The transmit half.
    type Tx: CanTx;
    /// The receive half.
    type Rx: CanRx;
    /// Opens the bus; called again after a failure, with backoff by the caller.
    fn open(&mut self, filters: &[(u32, bool)]) -> Result<(Self::Tx, Self::Rx), BusError>;
    /// A name for messages (interface name).
    fn name(&self) -> &str;
}

/// CLOCK_MONOTONIC in nanoseconds.
pub fn monotonic_ns() -> u64 {
    clock_ns(libc::CLOCK_MONOTONIC)
}

/// The longest a frame is believed to have waited in the socket's queue: a
/// kernel stamp older than this (a wall-clock step between stamp and read)
/// is not trusted and the frame counts as arrived when it was read.
pub const MAX_QUEUED_NS: u64 = 10_000_000_000;

/// The arrival time on CLOCK_MONOTONIC of a frame the kernel stamped at
/// `kernel_wall_ns` (CLOCK_REALTIME) and that was read at `read_mono_ns`
/// while the wall clock read `read_wall_ns`: the read time minus the time it
/// waited. A stamp from the future or older than [`MAX_QUEUED_NS`] (the wall
/// clock was stepped in between) gives the read time.
pub fn arrival_ns(kernel_wall_ns: u64, read_wall_ns: u64, read_mono_ns: u64) -> u64 {
    match read_wall_ns.checked_sub(kernel_wall_ns) {
        Some(waited) if waited <= MAX_QUEUED_NS => read_mono_ns.saturating_sub(waited),
        _ => read_mono_ns,
    }
}

/// CLOCK_REALTIME and CLOCK_MONOTONIC read as one pair `(wall, mono)`: the
/// wall clock between two monotonic reads, their midpoint as its monotonic
/// time, the tightest of three tries. Read one after the other, a thread
/// preempted between the two reads (one busy core) shifts a converted
/// stamp by the whole preemption: measured in the QEMU guest, arrival
/// stamps up to 0.7 ms off the kernel's, enough to make a 4.9 ms gap of a
/// 1 kHz message look like a 5 ms timeout.
pub fn wall_mono_pair() -> (u64, u64) {
    let mut best = (0, 0, u64::MAX);
    for _ in 0..3 {
        let m1 = monotonic_ns();
        let w = clock_ns(libc::CLOCK_REALTIME);
        let m2 = monotonic_ns();
        let span = m2.saturating_sub(m1);
        if span < best.2 {
            best = (w, m1 + span / 2, span);
        }
        if span < 20_000 {
            break;
        }
    }
    (best.0, best.1)
}

/// Reads a clock (CLOCK_MONOTONIC, CLOCK_THREAD_CPUTIME_ID, ...) in nanoseconds.
pub fn clock_ns(clock: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime only writes into the timespec we own; an invalid
    // clock id leaves it zero.
    unsafe { libc::clock_gettime(clock, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

#[cfg(test)]
mod tests {
    use super::*;
    const MS: u64 = 1_000_000;

    #[test]
    fn arrival_is_the_read_time_minus_the_time_queued() {
        let (wall, mono) = (1_700_000_000_000 * MS, 5_000 * MS);
        // Queued 120 ms (a backlog at start): arrived 120 ms before the read.
        assert_eq!(arrival_ns(wall - 120 * MS, wall, mono), mono - 120 * MS);
        // Stamped "after" the read (the wall clock stepped back): the read time.
        assert_eq!(arrival_ns(wall + MS, wall, mono), mono);
        // Older than MAX_QUEUED_NS (the wall clock stepped forward): the read time.
        assert_eq!(arrival_ns(wall - MAX_QUEUED_NS - 1, wall, mono), mono);
        // Never before the monotonic epoch.
        assert_eq!(arrival_ns(wall - 3 * MS, wall, 2 * MS), 0);
    }
}
