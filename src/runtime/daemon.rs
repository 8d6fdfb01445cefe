//! Threads of the daemon: the control loop (dedicated std thread, optionally
//! SCHED_FIFO) and the receive thread (blocking reads, reopen with backoff).
//! The slower side (signals, watchdog, logging; tokio in `absd run`) talks to
//! them only through atomics and bounded channels, see `telemetry`.
//!
//! Frame mode wakes the loop with `Thread::unpark` from the receive thread
//! after a trigger sample is published: a futex wake, no lock, and the loop
//! re-checks the slot's sample count, so a spurious or lost wake-up costs at
//! most one idle timeout, never a wrong step.

use super::core::{Core, CoreError, StepContext, StepOutputs};
use super::rx::RxDecoder;
use super::snapshot::Snapshot;
use super::telemetry::{Counters, Event, LoopHistograms};
use super::timing::{apply_realtime, PeriodicTimer, RealtimeOptions};
use crate::can_io::{monotonic_ns, BusError, CanBus, CanRx, CanTx, RxEvent};
use crate::config::resolve::Resolved;
use crate::config::Trigger;
use std::sync::atomic::{AtomicBool, Ordering::*};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::{JoinHandle, Thread};
use std::time::Duration;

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

/// Exponential backoff between reopen attempts.
#[derive(Clone, Copy, Debug)]
pub struct Backoff {
    pub min: Duration,
    pub max: Duration,
}

impl Backoff {
    fn next(&self, cur: Duration) -> Duration {
        (cur * 2).min(self.max).max(self.min)
    }
}

/// Sleeps `d` in short pieces, returning early (true) when `stop` is set.
fn sleep_unless(stop: &AtomicBool, d: Duration) -> bool {
    let end = std::time::Instant::now() + d;
    while std::time::Instant::now() < end {
        if stop.load(Acquire) {
            return true;
        }
        std::thread::sleep((end - std::time::Instant::now()).min(Duration::from_millis(20)));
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

/// Asks the loop to hand the brakes back and stop.
#[derive(Clone)]
pub struct ShutdownHandle {
    flag: Arc<AtomicBool>,
    thread: Thread,
}

impl ShutdownHandle {
    /// Starts the shutdown hand-back; returns immediately.
    pub fn shutdown(&self) {
        self.flag.store(true, Release);
        self.thread.unpark();
    }

    /// True once shutdown was requested.
    pub fn requested(&self) -> bool {
        self.flag.load(Acquire)
    }
}

/// A running daemon.
pub struct Running {
    shutdown: ShutdownHandle,
    stop_rx: Arc<AtomicBool>,
    loop_thread: Option<JoinHandle<LoopHistograms>>,
    rx_thread: Option<JoinHandle<()>>,
    /// Shared counters.
    pub counters: Arc<Counters>,
    /// Fault / recovery / bus events (bounded; the loop never waits on it).
    pub events: Receiver<Event>,
    /// Filled histograms from the loop (every `histogram_interval`).
    pub histograms: Receiver<LoopHistograms>,
    /// Return emptied histograms here for reuse.
    pub histograms_return: SyncSender<LoopHistograms>,
    /// Real-time options that failed (warnings when not required).
    pub realtime_warnings: Vec<String>,
}

/// Knobs of [`start`] that are not in the config file.
#[derive(Clone, Debug)]
pub struct StartOptions {
    /// How often the loop hands its histograms over (0 = only at exit).
    pub histogram_interval: Duration,
}

impl Default for StartOptions {
    fn default() -> Self {
        StartOptions {
            histogram_interval: Duration::from_secs(10),
        }
    }
}

impl Running {
    /// A handle that triggers the shutdown hand-back.
    pub fn shutdown_handle(&self) -> ShutdownHandle {
        self.shutdown.clone()
    }

    /// Steps the loop has run.
    pub fn steps(&self) -> u64 {
        self.counters.steps.load(Relaxed)
    }

    /// Watchdog progress: steps plus frame-mode idle wake-ups of the loop.
    pub fn progress(&self) -> u64 {
        self.counters.steps.load(Acquire) + self.counters.heartbeats.load(Acquire)
    }

    /// True once the loop thread has ended (after the hand-back).
    pub fn finished(&self) -> bool {
        self.loop_thread.as_ref().is_none_or(|t| t.is_finished())
    }

    /// Waits for the loop to finish (after `shutdown`), stops the receive
    /// thread, and returns the loop's last histograms.
    pub fn join(mut self) -> LoopHistograms {
        let h = self
            .loop_thread
            .take()
            .and_then(|t| t.join().ok())
            .unwrap_or_default();
        self.stop_rx.store(true, Release);
        if let Some(t) = self.rx_thread.take() {
            let _ = t.join();
        }
        h
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        self.shutdown.flag.store(true, Release);
        self.stop_rx.store(true, Release);
        if let Some(t) = &self.loop_thread {
            t.thread().unpark();
        }
    }
}

/// Starts the loop and receive threads on an opened bus.
pub fn start<B: CanBus>(
    r: &Resolved,
    mut bus: B,
    tx: B::Tx,
    rx: B::Rx,
    opts: StartOptions,
) -> Result<Running, StartError> {
    let mut core = Core::new(r)?;
    let cfg = &r.config;
    let snap = Arc::new(Snapshot::default());
    let counters = Arc::new(Counters::default());
    counters.bus_up.store(true, Release);
    let (ev_tx, ev_rx) = sync_channel::<Event>(256);
    let (full_tx, full_rx) = sync_channel::<LoopHistograms>(2);
    let (empty_tx, empty_rx) = sync_channel::<LoopHistograms>(2);
    let _ = empty_tx.try_send(LoopHistograms::new());
    let (newtx_tx, newtx_rx) = sync_channel::<B::Tx>(1);
    let (ready_tx, ready_rx) = sync_channel::<Result<Vec<String>, String>>(1);
    let flag = Arc::new(AtomicBool::new(false));
    let stop_rx = Arc::new(AtomicBool::new(false));

    let rt = RealtimeOptions {
        sched_fifo_priority: cfg.realtime.sched_fifo_priority,
        cpu_affinity: cfg.realtime.cpu_affinity.clone(),
        mlockall: cfg.realtime.mlockall,
    };
    let require_rt = cfg.realtime.require_realtime;
    let trigger = cfg.loop_.trigger;
    let period_ns = r.period_ns.max(1);
    let idle_periods = u64::from(cfg.loop_.idle_timeout_periods);
    let handback_periods = cfg.loop_.shutdown_handback_periods;
    let trigger_slot = r.trigger_slot;
    let hist_every = if opts.histogram_interval.is_zero() {
        u64::MAX
    } else {
        (opts.histogram_interval.as_nanos() as u64 / period_ns).max(1)
    };

    let rx_ev = ev_tx.clone();
    let l_snap = snap.clone();
    let l_counters = counters.clone();
    let l_flag = flag.clone();
    let loop_thread = std::thread::Builder::new()
        .name("absd-loop".into())
        .spawn(move || {
            let failures = apply_realtime(&rt);
            if require_rt && !failures.is_empty() {
                let _ = ready_tx.send(Err(failures.join("; ")));
                return LoopHistograms::new();
            }
            let _ = ready_tx.send(Ok(failures));
            let mut tx = Some(tx);
            let mut hist = LoopHistograms::new();
            let c = &*l_counters;
            let mut emit = |e: Event| {
                if ev_tx.try_send(e).is_err() {
                    c.events_dropped.fetch_add(1, Relaxed);
                }
            };
            let mut timer = PeriodicTimer::new(period_ns);
            let mut vnow: u64 = 0;
            let mut last_trigger = 0u64;
            let mut handback_left: Option<u32> = None;
            let mut steps_since_hist = 0u64;
            let mut first = true;
            loop {
                if handback_left.is_none() && l_flag.load(Acquire) {
                    emit(Event::ShutdownStarted);
                    handback_left = Some(handback_periods);
                }
                if handback_left == Some(0) {
                    break;
                }
                // Wait for this step's trigger.
                let lateness;
                let now_ns;
                match trigger {
                    Trigger::Timer => {
                        let tick = timer.wait();
                        c.overruns.fetch_add(tick.missed, Relaxed);
                        lateness = Some(tick.lateness_ns);
                        now_ns = tick.deadline_ns;
                    }
                    Trigger::Frame => {
                        // During the hand-back a silent bus must not hold up the exit
                        // for long (systemd's stop timeout): at most 100 ms per step.
                        let idle = if handback_left.is_some() {
                            idle_periods.min(100)
                        } else {
                            idle_periods
                        };
                        let give_up = monotonic_ns() + idle * period_ns;
                        let mut triggered = false;
                        loop {
                            let n = l_snap.slots[trigger_slot].samples();
                            if n > last_trigger {
                                c.trigger_skipped.fetch_add(n - last_trigger - 1, Relaxed);
                                last_trigger = n;
                                triggered = true;
                                break;
                            }
                            if handback_left.is_none() && l_flag.load(Acquire) {
                                break;
                            }
                            let t = monotonic_ns();
                            if t >= give_up {
                                break;
                            }
                            // Wake at least every 100 ms so that the watchdog sees a
                            // live loop even when the bus is silent for long.
                            std::thread::park_timeout(Duration::from_nanos(
                                (give_up - t).min(100_000_000),
                            ));
                            c.heartbeats.fetch_add(1, Release);
                        }
                        if handback_left.is_none() && l_flag.load(Acquire) && !triggered {
                            continue; // start the hand-back at the top
                        }
                        if !first {
                            vnow += if triggered {
                                period_ns
                            } else {
                                idle * period_ns
                            };
                        }
                        first = false;
                        now_ns = vnow;
                        // Frame mode: from the trigger frame's reception to the step;
                        // idle steps have no trigger frame and are not recorded.
                        lateness = triggered.then(|| {
                            monotonic_ns().saturating_sub(l_snap.slots[trigger_slot].stamp())
                        });
                    }
                }
                let t0 = monotonic_ns();
                while let Ok(t) = newtx_rx.try_recv() {
                    tx = Some(t);
                }
                core.read_inputs(&l_snap);
                let ctx = StepContext {
                    bus_up: tx.is_some() && c.bus_up.load(Acquire),
                    bus_fault: c.bus_fault_latched.swap(false, AcqRel),
                    handback: handback_left.is_some(),
                    overruns_total: c.overruns.load(Relaxed),
                    rx_rejected_total: c.rx_rejected(),
                };
                let out: StepOutputs = core.step(now_ns, ctx, &mut emit);
                if out.command.is_none() {
                    c.commands_withheld.fetch_add(1, Relaxed);
                }
                if let Some(t) = tx.as_mut() {
                    let mut send =
                        |f: &crate::frame::Frame, counter: &std::sync::atomic::AtomicU64| match t
                            .send(f)
                        {
                            Ok(()) => {
                                counter.fetch_add(1, Relaxed);
                            }
                            Err(_) => {
                                c.tx_errors.fetch_add(1, Relaxed);
                                c.bus_fault_latched.store(true, Release);
                            }
                        };
                    if let Some(f) = &out.command {
                        send(f, &c.commands_sent);
                    }
                    for f in out.status.iter().flatten() {
                        send(f, &c.status_sent);
                    }
                }
                let t1 = monotonic_ns();
                hist.compute.saturating_record((t1 - t0).max(1));
                if let Some(late) = lateness {
                    hist.lateness.saturating_record(late.max(1));
                }
                c.mode.store(u64::from(core.mode), Relaxed);
                c.implausible.store(core.rejected_samples, Relaxed);
                c.fault_bits.store(core.fault_bits(), Relaxed);
                c.steps.fetch_add(1, Release);
                if let Some(n) = handback_left.as_mut() {
                    *n = n.saturating_sub(1);
                }
                steps_since_hist += 1;
                if steps_since_hist >= hist_every {
                    if let Ok(fresh) = empty_rx.try_recv() {
                        let full = std::mem::replace(&mut hist, fresh);
                        match full_tx.try_send(full) {
                            Ok(()) => {}
                            // Nobody listening: keep accumulating into the same pair.
                            Err(TrySendError::Full(h)) | Err(TrySendError::Disconnected(h)) => {
                                hist = h
                            }
                        }
                    }
                    steps_since_hist = 0;
                }
            }
            hist
        })
        .map_err(StartError::Spawn)?;
    let loop_handle = loop_thread.thread().clone();
    let realtime_warnings = match ready_rx.recv() {
        Ok(Ok(w)) => w,
        Ok(Err(e)) => {
            let _ = loop_thread.join();
            return Err(StartError::Realtime(e));
        }
        Err(_) => {
            return Err(StartError::Realtime(
                "control thread ended during set-up".into(),
            ))
        }
    };

    // Receive thread.
    let filters = r.filters();
    let slots = r.slots.clone();
    let backoff = Backoff {
        min: Duration::from_millis(cfg.can.reopen_backoff_min_ms),
        max: Duration::from_millis(cfg.can.reopen_backoff_max_ms),
    };
    let r_counters = counters.clone();
    let r_stop = stop_rx.clone();
    let r_loop = loop_handle.clone();
    let rx_thread = std::thread::Builder::new()
        .name("absd-rx".into())
        .spawn(move || {
            let c = &*r_counters;
            let emit = |e: Event| {
                if rx_ev.try_send(e).is_err() {
                    c.events_dropped.fetch_add(1, Relaxed);
                }
            };
            let mut dec = RxDecoder::new(&slots);
            let mut rx = Some(rx);
            let mut delay = backoff.min;
            while !r_stop.load(Acquire) {
                match rx.as_mut() {
                    Some(port) => match port.recv(Duration::from_millis(50)) {
                        Ok(Some(RxEvent::Frame(f))) => {
                            let stamp = if f.mono_ns == 0 {
                                monotonic_ns()
                            } else {
                                f.mono_ns
                            };
                            if dec.handle(&f.frame, stamp, &snap, c) == Some(trigger_slot) {
                                r_loop.unpark();
                            }
                        }
                        Ok(Some(RxEvent::BusError(bits))) => {
                            if c.bus_errors.fetch_add(1, Relaxed) == 0 {
                                emit(Event::BusErrorFrame(bits));
                            }
                            c.bus_fault_latched.store(true, Release);
                        }
                        Ok(None) => {}
                        Err(e) if e.needs_reopen() => {
                            rx = None;
                            emit(Event::BusDown);
                            c.bus_up.store(false, Release);
                            c.bus_fault_latched.store(true, Release);
                            r_loop.unpark();
                            delay = backoff.min;
                        }
                        Err(_) => {}
                    },
                    None => {
                        if sleep_unless(&r_stop, delay) {
                            break;
                        }
                        match bus.open(&filters) {
                            Ok((t, p)) => {
                                let _ = newtx_tx.try_send(t);
                                rx = Some(p);
                                dec.reset();
                                let n = c.reopens.fetch_add(1, Relaxed) + 1;
                                emit(Event::BusUp { reopens: n });
                                c.bus_up.store(true, Release);
                                c.bus_fault_latched.store(true, Release);
                            }
                            Err(_) => delay = backoff.next(delay),
                        }
                    }
                }
            }
        })
        .map_err(StartError::Spawn)?;

    Ok(Running {
        shutdown: ShutdownHandle {
            flag,
            thread: loop_handle,
        },
        stop_rx,
        loop_thread: Some(loop_thread),
        rx_thread: Some(rx_thread),
        counters,
        events: ev_rx,
        histograms: full_rx,
        histograms_return: empty_tx,
        realtime_warnings,
    })
}
