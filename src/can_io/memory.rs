//! An in-memory bus for tests: the daemon side implements [`CanBus`], the test
//! side ([`TestPort`]) injects frames and collects what the daemon sent.
//!
//! Built on std mpsc channels, so sending from the control loop takes no lock
//! the test thread can hold. The interface can be taken "down" to exercise
//! reopen-with-backoff: while down, `open` fails and an open receive half
//! reports an I/O error, as a SocketCAN socket does on ENETDOWN.
//!
//! The transmit half models a port that can be slower than the loop
//! ([`TestPort::set_tx_port`]): a bounded queue that refuses a frame when
//! full (ENOBUFS, as a full qdisc does) and a port that lets one frame leave
//! at most every `interval`, at once when it has been idle that long (a
//! token bucket of one frame, as a `tc` tbf qdisc with a one-frame burst).
//! A frame reaches the test side, and its echo the daemon, when it leaves;
//! the test side also gets when each frame was queued and when it left
//! ([`TestPort::departures`]). The queue is pumped by the loop's own calls
//! (`send`, `poll_echo`), on the loop's thread: no lock, no timer thread. By
//! default (capacity 0, interval 0) a frame leaves as it is sent and its
//! echo is there at once, as on vcan.

use super::{monotonic_ns, BusError, CanBus, CanRx, CanTx, Echo, RxEvent, RxFrame};
use crate::frame::Frame;
use std::collections::VecDeque;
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
    /// Transmit queue: frames it holds at most (0: unbounded).
    tx_capacity: AtomicU64,
    /// Transmit port: the shortest time between two frames leaving (0: at once).
    tx_interval_ns: AtomicU64,
}

/// A frame the daemon sent, with when it was queued and when it left.
#[derive(Clone, Copy, Debug)]
pub struct Departure {
    pub frame: Frame,
    /// CLOCK_MONOTONIC nanoseconds of the daemon's `send`.
    pub queued_ns: u64,
    /// CLOCK_MONOTONIC nanoseconds when it left the port (its echo's stamp).
    pub left_ns: u64,
}

/// Most frames or echoes the transmit half holds (a larger capacity is capped).
pub const TX_QUEUE_MAX: usize = 64;

/// The daemon's side of an in-memory bus.
pub struct MemoryBus {
    shared: Arc<Shared>,
    from_daemon: Sender<Frame>,
    departures: Sender<Departure>,
    name: String,
}

/// The test's side: inject frames, read the daemon's frames, pull the plug.
pub struct TestPort {
    shared: Arc<Shared>,
    to_daemon: Sender<RxEvent>,
    from_daemon: Receiver<Frame>,
    departures: Receiver<Departure>,
    /// For further daemon-side connectors ([`TestPort::bus`]).
    daemon_tx: Sender<Frame>,
    departures_tx: Sender<Departure>,
}

/// Creates a connected bus / test-port pair (interface up).
pub fn pair() -> (MemoryBus, TestPort) {
    let (to_daemon, to_daemon_rx) = mpsc::channel();
    let (from_daemon, from_daemon_rx) = mpsc::channel();
    let (departures, departures_rx) = mpsc::channel();
    let shared = Arc::new(Shared {
        up: AtomicBool::new(true),
        opens: AtomicU64::new(0),
        stall_ns: AtomicU64::new(0),
        stamp_on_read: AtomicBool::new(false),
        to_daemon_rx: Mutex::new(Some(to_daemon_rx)),
        tx_capacity: AtomicU64::new(0),
        tx_interval_ns: AtomicU64::new(0),
    });
    (
        MemoryBus {
            shared: shared.clone(),
            from_daemon: from_daemon.clone(),
            departures: departures.clone(),
            name: "mem0".into(),
        },
        TestPort {
            shared,
            to_daemon,
            from_daemon: from_daemon_rx,
            departures: departures_rx,
            daemon_tx: from_daemon,
            departures_tx: departures,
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
    departures: Sender<Departure>,
    /// Frames queued, with when.
    queue: VecDeque<(Frame, u64)>,
    /// Echoes of frames that left, for `poll_echo`.
    echoes: VecDeque<Echo>,
    /// When the last frame left (0: none yet).
    last_left_ns: u64,
}

impl MemoryTx {
    /// Lets the frames leave whose time has come by `now`.
    fn pump(&mut self, now: u64) {
        let interval = self.shared.tx_interval_ns.load(Ordering::Acquire);
        while let Some(&(frame, queued_ns)) = self.queue.front() {
            let left_ns = if self.last_left_ns == 0 {
                queued_ns
            } else {
                queued_ns.max(self.last_left_ns + interval)
            };
            if left_ns > now {
                break;
            }
            self.queue.pop_front();
            self.last_left_ns = left_ns;
            let _ = self.tx.send(frame);
            let _ = self.departures.send(Departure {
                frame,
                queued_ns,
                left_ns,
            });
            // A socket whose receive queue is full loses the echo.
            if self.echoes.len() < TX_QUEUE_MAX {
                self.echoes.push_back(Echo {
                    raw_id: frame.raw_id(),
                    mono_ns: left_ns,
                });
            }
        }
    }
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
                departures: self.departures.clone(),
                queue: VecDeque::with_capacity(TX_QUEUE_MAX),
                echoes: VecDeque::with_capacity(TX_QUEUE_MAX),
                last_left_ns: 0,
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
        let now = monotonic_ns();
        self.pump(now);
        let cap = match self.shared.tx_capacity.load(Ordering::Acquire) as usize {
            0 => TX_QUEUE_MAX,
            n => n.min(TX_QUEUE_MAX),
        };
        if self.queue.len() >= cap {
            return Err(BusError::Busy {
                errno: libc::ENOBUFS,
            });
        }
        self.queue.push_back((*frame, now));
        self.pump(now);
        Ok(())
    }

    fn poll_echo(&mut self) -> Option<Echo> {
        self.pump(monotonic_ns());
        self.echoes.pop_front()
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
            departures: self.departures_tx.clone(),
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

    /// Makes the transmit port slow: a queue of `capacity` frames (0: the
    /// most, [`TX_QUEUE_MAX`]) that refuses more with ENOBUFS, and at most
    /// one frame leaving per `interval` (zero: frames leave as they are
    /// sent). Takes effect at the daemon's next send.
    pub fn set_tx_port(&self, capacity: usize, interval: Duration) {
        self.shared
            .tx_capacity
            .store(capacity as u64, Ordering::Release);
        self.shared
            .tx_interval_ns
            .store(interval.as_nanos() as u64, Ordering::Release);
    }

    /// The frames that left since the last call, with when they were
    /// queued and when they left.
    pub fn departures(&self) -> Vec<Departure> {
        self.departures.try_iter().collect()
    }

    /// How many times the daemon opened the bus.
    pub fn opens(&self) -> u64 {
        self.shared.opens.load(Ordering::Acquire)
    }
}
