//! An in-memory bus for tests: the daemon side implements [`CanBus`], the test
//! side ([`TestPort`]) injects frames and collects what the daemon sent.
//!
//! Built on std mpsc channels, so sending from the control loop takes no lock
//! the test thread can hold. The interface can be taken "down" to exercise
//! reopen-with-backoff: while down, `open` fails and an open receive half
//! reports an I/O error, as a SocketCAN socket does on ENETDOWN.

use super::{monotonic_ns, BusError, CanBus, CanRx, CanTx, RxEvent, RxFrame};
use crate::frame::Frame;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::time::Duration;

struct Shared {
    up: AtomicBool,
    opens: AtomicU64,
    /// A stall of the receive side to act out once (ns; 0: none).
    stall_ns: AtomicU64,
    /// Stamp frames when the daemon reads them, as a socket without kernel
    /// receive timestamps does (a backlog then reads as a burst).
    stamp_on_read: AtomicBool,
    to_daemon_rx: Mutex<Option<Receiver<RxEvent>>>,
}

/// The daemon's side of an in-memory bus.
pub struct MemoryBus {
    shared: Arc<Shared>,
    from_daemon: Sender<Frame>,
    name: String,
}

/// The test's side: inject frames, read the daemon's frames, pull the plug.
pub struct TestPort {
    shared: Arc<Shared>,
    to_daemon: Sender<RxEvent>,
    from_daemon: Receiver<Frame>,
    /// For further daemon-side connectors ([`TestPort::bus`]).
    daemon_tx: Sender<Frame>,
}

/// Creates a connected bus / test-port pair (interface up).
pub fn pair() -> (MemoryBus, TestPort) {
    let (to_daemon, to_daemon_rx) = mpsc::channel();
    let (from_daemon, from_daemon_rx) = mpsc::channel();
    let shared = Arc::new(Shared {
        up: AtomicBool::new(true),
        opens: AtomicU64::new(0),
        stall_ns: AtomicU64::new(0),
        stamp_on_read: AtomicBool::new(false),
        to_daemon_rx: Mutex::new(Some(to_daemon_rx)),
    });
    (
        MemoryBus {
            shared: shared.clone(),
            from_daemon: from_daemon.clone(),
            name: "mem0".into(),
        },
        TestPort {
            shared,
            to_daemon,
            from_daemon: from_daemon_rx,
            daemon_tx: from_daemon,
        },
    )
}

fn down_error() -> BusError {
    BusError::Io {
        iface: "mem0".into(),
        source: std::io::Error::from_raw_os_error(libc::ENETDOWN),
    }
}

/// Transmit half of the in-memory bus.
pub struct MemoryTx {
    shared: Arc<Shared>,
    tx: Sender<Frame>,
}

/// Receive half of the in-memory bus; gives the channel back when dropped so
/// the bus can be reopened.
pub struct MemoryRx {
    shared: Arc<Shared>,
    rx: Option<Receiver<RxEvent>>,
}

impl CanBus for MemoryBus {
    type Tx = MemoryTx;
    type Rx = MemoryRx;

    fn open(&mut self, _filters: &[(u32, bool)]) -> Result<(MemoryTx, MemoryRx), BusError> {
        if !self.shared.up.load(Ordering::Acquire) {
            return Err(BusError::Open {
                iface: self.name.clone(),
                source: std::io::Error::from_raw_os_error(libc::ENODEV),
            });
        }
        let rx = self
            .shared
            .to_daemon_rx
            .lock()
            .map_err(|_| BusError::Closed)?
            .take();
        let rx = rx.ok_or(BusError::Open {
            iface: self.name.clone(),
            source: std::io::Error::from_raw_os_error(libc::EBUSY),
        })?;
        self.shared.opens.fetch_add(1, Ordering::AcqRel);
        Ok((
            MemoryTx {
                shared: self.shared.clone(),
                tx: self.from_daemon.clone(),
            },
            MemoryRx {
                shared: self.shared.clone(),
                rx: Some(rx),
            },
        ))
    }

    fn name(&self) -> &str {
        &self.name
    }
}

impl CanTx for MemoryTx {
    fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        if !self.shared.up.load(Ordering::Acquire) {
            return Err(down_error());
        }
        self.tx.send(*frame).map_err(|_| BusError::Closed)
    }
}

impl CanRx for MemoryRx {
    fn recv(&mut self, timeout: Duration) -> Result<Option<RxEvent>, BusError> {
        if !self.shared.up.load(Ordering::Acquire) {
            return Err(down_error());
        }
        let stall = self.shared.stall_ns.swap(0, Ordering::AcqRel);
        if stall > 0 {
            // A receive thread that was not scheduled: frames queue meanwhile.
            std::thread::sleep(Duration::from_nanos(stall));
        }
        let rx = self.rx.as_ref().ok_or(BusError::Closed)?;
        match rx.recv_timeout(timeout) {
            Ok(RxEvent::Frame(f)) => {
                let read_ns = monotonic_ns();
                let mono_ns = if self.shared.stamp_on_read.load(Ordering::Acquire) {
                    read_ns
                } else {
                    f.mono_ns
                };
                Ok(Some(RxEvent::Frame(RxFrame {
                    mono_ns,
                    read_ns,
                    ..f
                })))
            }
            Ok(ev) => Ok(Some(ev)),
            Err(RecvTimeoutError::Timeout) => Ok(None),
            Err(RecvTimeoutError::Disconnected) => Err(BusError::Closed),
        }
    }
}

impl Drop for MemoryRx {
    fn drop(&mut self) {
        if let (Some(rx), Ok(mut slot)) = (self.rx.take(), self.shared.to_daemon_rx.lock()) {
            *slot = Some(rx);
        }
    }
}

/// A sending end of a [`TestPort`] that another thread can own (a feeder
/// that keeps the bus live while the test watches what the daemon sends).
#[derive(Clone)]
pub struct Injector {
    to_daemon: Sender<RxEvent>,
}

impl Injector {
    /// Delivers a frame, stamped with the current monotonic time (the
    /// kernel's receive stamp of a socket).
    pub fn send(&self, frame: Frame) {
        self.send_stamped(frame, monotonic_ns());
    }

    /// Delivers a frame that arrived at `mono_ns` (CLOCK_MONOTONIC): frames
    /// the daemon reads later than they arrived, as from a socket's queue.
    pub fn send_stamped(&self, frame: Frame, mono_ns: u64) {
        let ev = RxEvent::Frame(RxFrame {
            frame,
            mono_ns,
            read_ns: 0,
        });
        let _ = self.to_daemon.send(ev);
    }
}

impl TestPort {
    /// Another daemon-side connector to the same interface: what a restarted
    /// process opens. It opens once the previous receive half is dropped;
    /// the frames sent meanwhile are queued for it.
    pub fn bus(&self) -> MemoryBus {
        MemoryBus {
            shared: self.shared.clone(),
            from_daemon: self.daemon_tx.clone(),
            name: "mem0".into(),
        }
    }

    /// A sending end for another thread.
    pub fn injector(&self) -> Injector {
        Injector {
            to_daemon: self.to_daemon.clone(),
        }
    }

    /// Delivers a frame to the daemon, stamped with the current monotonic time
    /// (the kernel's receive stamp of a socket).
    pub fn send(&self, frame: Frame) {
        self.injector().send(frame);
    }

    /// Delivers a frame that arrived at `mono_ns` (see [`Injector::send_stamped`]).
    pub fn send_stamped(&self, frame: Frame, mono_ns: u64) {
        self.injector().send_stamped(frame, mono_ns);
    }

    /// Delivers a controller error frame.
    pub fn send_bus_error(&self, frame: super::ErrorFrame) {
        let _ = self.to_daemon.send(RxEvent::BusError(frame));
    }

    /// Waits up to `timeout` for the next frame the daemon sent.
    pub fn recv(&self, timeout: Duration) -> Option<Frame> {
        self.from_daemon.recv_timeout(timeout).ok()
    }

    /// Waits for the next frame with the given identifier, discarding others.
    pub fn recv_id(&self, raw_id: u32, timeout: Duration) -> Option<Frame> {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            let left = deadline.checked_duration_since(std::time::Instant::now())?;
            let f = self.recv(left)?;
            if f.raw_id() == raw_id {
                return Some(f);
            }
        }
    }

    /// Everything the daemon sent so far, without waiting.
    pub fn drain(&self) -> Vec<Frame> {
        self.from_daemon.try_iter().collect()
    }

    /// Makes the daemon's receive side stall for `d` at its next read (a
    /// receive thread that is not scheduled); the frames sent meanwhile
    /// queue and are read in one burst afterwards, with their arrival stamps.
    pub fn stall_rx(&self, d: Duration) {
        self.shared
            .stall_ns
            .store(d.as_nanos().max(1) as u64, Ordering::Release);
    }

    /// Frames get the time the daemon read them as their arrival stamp (true),
    /// as on a socket without kernel receive timestamps, or keep the time
    /// they were sent (false, the default: a kernel stamp).
    pub fn stamp_on_read(&self, on: bool) {
        self.shared.stamp_on_read.store(on, Ordering::Release);
    }

    /// Takes the interface down (true) or brings it back up (false).
    pub fn set_down(&self, down: bool) {
        self.shared.up.store(!down, Ordering::Release);
    }

    /// How many times the daemon opened the bus.
    pub fn opens(&self) -> u64 {
        self.shared.opens.load(Ordering::Acquire)
    }
}
