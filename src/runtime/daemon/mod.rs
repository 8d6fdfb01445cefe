//! Threads of the daemon: the control loop (dedicated std thread, optionally
//! SCHED_FIFO) and the receive thread (blocking reads, reopen with backoff).
//! The slower side (`runtime::service`: signals, watchdog, logging) talks to
//! them only through atomics and bounded channels, see `telemetry`.
//!
//! `start` wires the pieces, one file each: `open` (opening and reopening
//! the bus), `control_loop` (the loop thread), `receive` (the receive
//! thread), `reload` (what a reload may change, and the hand-over),
//! `tx_path` (the transmit gate: a command is never queued to go late),
//! `error`.

mod control_loop;
mod error;
mod open;
mod receive;
mod reload;
pub mod tx_path;

pub use error::StartError;
pub use open::{open_with_retry, Backoff};
pub use reload::{needs_restart, ReloadError, ReloadOutcome};

use super::core::Core;
use super::snapshot::Snapshot;
use super::telemetry::{Counters, Event, LoopHistograms};
use super::timing::RealtimeOptions;
use crate::can_io::CanBus;
use crate::config::resolve::Resolved;
use control_loop::{ControlLoop, LoopChannels};
use receive::RxThread;
use reload::{ReloadReply, ReloadRequest};
use std::sync::atomic::{AtomicBool, Ordering::*};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::{JoinHandle, Thread};
use std::time::Duration;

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
    /// The configuration the loop runs on, and one handed over but not yet answered.
    config: Resolved,
    pending: Option<Resolved>,
    reload_tx: SyncSender<ReloadRequest>,
    reload_rx: Receiver<ReloadReply>,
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

    /// The configuration the loop runs on (the last one applied).
    pub fn config(&self) -> &Resolved {
        &self.config
    }

    /// Hands `new` to the loop, which applies it between two steps if no
    /// wheel is intervening then (see [`Running::reload_outcome`]). Refused
    /// at once, with the loop untouched, when `new` changes a setting the
    /// threads were started with or its controllers cannot be built.
    pub fn request_reload(&mut self, new: Resolved) -> Result<(), ReloadError> {
        if self.pending.is_some() {
            return Err(ReloadError::Pending);
        }
        let req = reload::prepare(&self.config, &new)?;
        match self.reload_tx.try_send(req) {
            Ok(()) => {
                self.pending = Some(new);
                self.shutdown.thread.unpark();
                Ok(())
            }
            Err(TrySendError::Full(_)) => Err(ReloadError::Pending),
            Err(TrySendError::Disconnected(_)) => Err(ReloadError::Stopped),
        }
    }

    /// The loop's answer to the last [`Running::request_reload`], once it
    /// has one; the core that is no longer used is dropped here, off the loop.
    pub fn reload_outcome(&mut self) -> Option<ReloadOutcome> {
        let reply = self.reload_rx.try_recv().ok()?;
        let new = self.pending.take();
        Some(match reply {
            ReloadReply::Applied { at_step, old } => {
                drop(old);
                if let Some(n) = new {
                    self.config = n;
                }
                ReloadOutcome::Applied { at_step }
            }
            ReloadReply::Refused {
                at_step,
                intervening,
                shutting_down,
                unused,
            } => {
                drop(unused);
                ReloadOutcome::Refused {
                    at_step,
                    intervening,
                    shutting_down,
                }
            }
        })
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
    bus: B,
    tx: B::Tx,
    rx: B::Rx,
    opts: StartOptions,
) -> Result<Running, StartError> {
    let cfg = &r.config;
    let snap = Arc::new(Snapshot::default());
    let counters = Arc::new(Counters::default());
    counters.bus_up.store(true, Release);
    let (ev_tx, ev_rx) = sync_channel::<Event>(256);
    let (full_tx, full_rx) = sync_channel::<LoopHistograms>(2);
    let (empty_tx, empty_rx) = sync_channel::<LoopHistograms>(2);
    let _ = empty_tx.try_send(LoopHistograms::new());
    let (newtx_tx, newtx_rx) = sync_channel::<B::Tx>(1);
    let (reload_tx, reload_req_rx) = sync_channel::<ReloadRequest>(1);
    let (reply_tx, reload_rx) = sync_channel::<ReloadReply>(1);
    let flag = Arc::new(AtomicBool::new(false));
    let stop_rx = Arc::new(AtomicBool::new(false));
    let period_ns = r.plan.period_ns.max(1);

    let (loop_thread, realtime_warnings) = ControlLoop {
        core: Core::new(r)?,
        snap: snap.clone(),
        counters: counters.clone(),
        shutdown: flag.clone(),
        channels: LoopChannels {
            events: ev_tx.clone(),
            full_histograms: full_tx,
            empty_histograms: empty_rx,
            new_tx: newtx_rx,
            reload: reload_req_rx,
            reload_reply: reply_tx,
        },
        trigger: cfg.loop_.trigger,
        trigger_slot: r.plan.trigger_slot,
        period_ns,
        params: reload::loop_params(cfg),
        hist_every: if opts.histogram_interval.is_zero() {
            u64::MAX
        } else {
            (opts.histogram_interval.as_nanos() as u64 / period_ns).max(1)
        },
        realtime: RealtimeOptions {
            sched_fifo_priority: cfg.realtime.sched_fifo_priority,
            cpu_affinity: cfg.realtime.cpu_affinity.clone(),
            mlockall: cfg.realtime.mlockall,
        },
        require_realtime: cfg.realtime.require_realtime,
    }
    .spawn(tx)?;
    let loop_handle = loop_thread.thread().clone();

    let rx_thread = RxThread {
        bus,
        rx,
        filters: r.plan.filters(),
        slots: r.plan.slots.clone(),
        trigger_slot: r.plan.trigger_slot,
        backoff: Backoff {
            min: Duration::from_millis(cfg.can.reopen_backoff_min_ms),
            max: Duration::from_millis(cfg.can.reopen_backoff_max_ms),
        },
        snap,
        counters: counters.clone(),
        events: ev_tx,
        new_tx: newtx_tx,
        control_loop: loop_handle.clone(),
        stop: stop_rx.clone(),
    }
    .spawn()?;

    Ok(Running {
        shutdown: ShutdownHandle {
            flag,
            thread: loop_handle,
        },
        stop_rx,
        loop_thread: Some(loop_thread),
        rx_thread: Some(rx_thread),
        config: r.clone(),
        pending: None,
        reload_tx,
        reload_rx,
        counters,
        events: ev_rx,
        histograms: full_rx,
        histograms_return: empty_tx,
        realtime_warnings,
    })
}
