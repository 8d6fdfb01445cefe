//! The control loop thread: wait for this step's trigger, take a
//! configuration handed over by a reload (only between steps, and only while
//! no wheel is intervening), run one `Core` step, send, account.
//!
//! Frame mode wakes the loop with `Thread::unpark` from the receive thread
//! after a trigger sample is published: a futex wake, no lock, and the loop
//! re-checks the slot's sample count, so a spurious or lost wake-up costs at
//! most one idle timeout, never a wrong step.
//!
//! Sending goes through the transmit gate (`tx_path`): the loop first takes
//! the echoes of what it sent (non-blocking reads of its transmit socket),
//! then queues the command only if nothing of an earlier step is still in
//! flight, and the status pages after it; what cannot go is dropped and
//! counted, never queued to go late. `send` itself never waits (a
//! non-blocking socket that refuses with EAGAIN/ENOBUFS).
//!
//! Everything the loop shares with slower threads is an atomic or a bounded
//! channel used with `try_send`/`try_recv`: it never waits on them. A reload
//! is built (allocated) by the service side; the loop only swaps it in and
//! hands the old core back to be dropped there.

use super::error::StartError;
use super::reload::{LoopParams, ReloadReply, ReloadRequest};
use super::tx_path::{Dropped, TxGate};
use crate::can_io::{monotonic_ns, BusState, CanTx};
use crate::config::Trigger;
use crate::runtime::core::{Core, StepContext, StepOutputs};
use crate::runtime::snapshot::Snapshot;
use crate::runtime::telemetry::{Counters, Event, LoopHistograms};
use crate::runtime::timing::{apply_realtime, PeriodicTimer, RealtimeOptions};
use std::sync::atomic::{AtomicBool, Ordering::*};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

/// Channels between the loop and the slower side.
pub(super) struct LoopChannels<T> {
    pub events: SyncSender<Event>,
    pub full_histograms: SyncSender<LoopHistograms>,
    pub empty_histograms: Receiver<LoopHistograms>,
    /// A reopened bus's transmit half, from the receive thread.
    pub new_tx: Receiver<T>,
    pub reload: Receiver<ReloadRequest>,
    pub reload_reply: SyncSender<ReloadReply>,
}

/// Everything the loop thread owns.
pub(super) struct ControlLoop<T: CanTx> {
    pub core: Core,
    pub snap: Arc<Snapshot>,
    pub counters: Arc<Counters>,
    /// Shutdown requested.
    pub shutdown: Arc<AtomicBool>,
    pub channels: LoopChannels<T>,
    pub trigger: Trigger,
    pub trigger_slot: usize,
    pub period_ns: u64,
    pub params: LoopParams,
    /// Steps between histogram hand-overs (u64::MAX: only at exit).
    pub hist_every: u64,
    pub realtime: RealtimeOptions,
    pub require_realtime: bool,
}

/// Per-run state of the loop (not configuration).
struct State<T> {
    tx: Option<T>,
    /// What of the frames sent is still in flight (`tx_path`).
    gate: TxGate,
    hist: LoopHistograms,
    timer: PeriodicTimer,
    /// Frame mode: virtual time, steps x period.
    vnow: u64,
    last_trigger: u64,
    handback_left: Option<u32>,
    steps_since_hist: u64,
    first: bool,
}

impl<T: CanTx> ControlLoop<T> {
    /// Starts the thread; returns once its real-time set-up is done, with the
    /// options that could not be applied (an error if they were required).
    pub fn spawn(self, tx: T) -> Result<(JoinHandle<LoopHistograms>, Vec<String>), StartError> {
        let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel::<Result<Vec<String>, String>>(1);
        let thread = std::thread::Builder::new()
            .name("absd-loop".into())
            .spawn(move || {
                let failures = apply_realtime(&self.realtime);
                if self.require_realtime && !failures.is_empty() {
                    let _ = ready_tx.send(Err(failures.join("; ")));
                    return LoopHistograms::new();
                }
                let _ = ready_tx.send(Ok(failures));
                self.run(tx)
            })
            .map_err(StartError::Spawn)?;
        match ready_rx.recv() {
            Ok(Ok(w)) => Ok((thread, w)),
            Ok(Err(e)) => {
                let _ = thread.join();
                Err(StartError::Realtime(e))
            }
            Err(_) => Err(StartError::Realtime(
                "control thread ended during set-up".into(),
            )),
        }
    }

    fn run(mut self, tx: T) -> LoopHistograms {
        let mut st = State {
            tx: Some(tx),
            gate: TxGate::new(self.period_ns),
            hist: LoopHistograms::new(),
            timer: PeriodicTimer::new(self.period_ns),
            vnow: 0,
            last_trigger: 0,
            handback_left: None,
            steps_since_hist: 0,
            first: true,
        };
        loop {
            if st.handback_left.is_none() && self.shutdown.load(Acquire) {
                self.emit(Event::ShutdownStarted);
                st.handback_left = Some(self.params.handback_periods);
            }
            if st.handback_left == Some(0) {
                break;
            }
            let Some((now_ns, lateness)) = self.wait_trigger(&mut st) else {
                continue; // start the hand-back at the top
            };
            self.take_reload(st.handback_left.is_some());
            self.step(&mut st, now_ns, lateness);
        }
        st.hist
    }

    fn emit(&self, e: Event) {
        if self.channels.events.try_send(e).is_err() {
            self.counters.events_dropped.fetch_add(1, Relaxed);
        }
    }

    /// Waits for this step's trigger: `Some((now_ns, lateness))`, or `None`
    /// when a shutdown request arrived while waiting in frame mode.
    fn wait_trigger(&mut self, st: &mut State<T>) -> Option<(u64, Option<u64>)> {
        let c = &*self.counters;
        match self.trigger {
            Trigger::Timer => {
                let tick = st.timer.wait();
                c.overruns.fetch_add(tick.missed, Relaxed);
                Some((tick.deadline_ns, Some(tick.lateness_ns)))
            }
            Trigger::Frame => {
                let period_ns = self.period_ns;
                // During the hand-back a silent bus must not hold up the exit
                // for long (systemd's stop timeout): at most 100 ms per step.
                let idle = if st.handback_left.is_some() {
                    self.params.idle_periods.min(100)
                } else {
                    self.params.idle_periods
                };
                let give_up = monotonic_ns() + idle * period_ns;
                let mut triggered = false;
                loop {
                    let n = self.snap.slots[self.trigger_slot].samples();
                    if n > st.last_trigger {
                        c.trigger_skipped
                            .fetch_add(n - st.last_trigger - 1, Relaxed);
                        st.last_trigger = n;
                        triggered = true;
                        break;
                    }
                    if st.handback_left.is_none() && self.shutdown.load(Acquire) {
                        break;
                    }
                    let t = monotonic_ns();
                    if t >= give_up {
                        break;
                    }
                    // Wake at least every 100 ms so that the watchdog sees a
                    // live loop even when the bus is silent for long.
                    std::thread::park_timeout(Duration::from_nanos((give_up - t).min(100_000_000)));
                    c.heartbeats.fetch_add(1, Release);
                }
                if st.handback_left.is_none() && self.shutdown.load(Acquire) && !triggered {
                    return None;
                }
                // Loop time is one period per step, also when the step takes
                // over several samples from a backlog (a stalled loop, a bus
                // live before the start): the samples in between were never
                // the law's, and a jump would read as a gap in the wheel
                // signals. Rates are the receive side's, in bus time
                // (`RateClock::Triggers`).
                if !st.first {
                    st.vnow += if triggered {
                        period_ns
                    } else {
                        idle * period_ns
                    };
                }
                st.first = false;
                // Frame mode: from the trigger frame's reception to the step;
                // idle steps have no trigger frame and are not recorded.
                let lateness = triggered.then(|| {
                    monotonic_ns().saturating_sub(self.snap.slots[self.trigger_slot].stamp())
                });
                Some((st.vnow, lateness))
            }
        }
    }

    /// Swaps in a configuration a reload handed over, if any, when no wheel
    /// intervened in the last step and no hand-back runs; otherwise refuses
    /// it. Either way the core that is not used goes back to the service side.
    fn take_reload(&mut self, handing_back: bool) {
        let Ok(mut req) = self.channels.reload.try_recv() else {
            return;
        };
        let at_step = self.core.steps();
        let intervening = self.core.report.map(|r| r.intervening);
        let reply = if handing_back || intervening.iter().any(|&w| w) {
            ReloadReply::Refused {
                at_step,
                intervening,
                shutting_down: handing_back,
                unused: req.core,
            }
        } else {
            req.core.carry_over(&self.core);
            std::mem::swap(&mut *req.core, &mut self.core);
            self.params = req.params;
            ReloadReply::Applied {
                at_step,
                old: req.core,
            }
        };
        // The service side drains this channel; if it cannot take the reply,
        // the core is dropped here, once, which is all a full channel costs.
        let _ = self.channels.reload_reply.try_send(reply);
    }

    /// One control step at `now_ns`: inputs, `Core::step`, send, accounting.
    fn step(&mut self, st: &mut State<T>, now_ns: u64, lateness: Option<u64>) {
        let c = &*self.counters;
        let t0 = monotonic_ns();
        while let Ok(t) = self.channels.new_tx.try_recv() {
            st.tx = Some(t);
            st.gate.reset();
        }
        self.core.read_inputs(&self.snap);
        // FLT_BUS: an error frame, a reopen or persisting drops since the
        // last status, or a controller that is still error-passive or bus-off.
        let bus_fault = c.bus_fault_latched.swap(false, AcqRel);
        let ctx = StepContext::with_totals(
            c,
            st.tx.is_some() && c.bus_up.load(Acquire),
            bus_fault || c.bus_state.load(Acquire) >= BusState::Passive.as_u8(),
            st.handback_left.is_some(),
        );
        let events = &self.channels.events;
        let mut emit = |e: Event| {
            if events.try_send(e).is_err() {
                c.events_dropped.fetch_add(1, Relaxed);
            }
        };
        let out: StepOutputs = self.core.step(now_ns, ctx, &mut emit);
        self.core.account(c, &out);
        c.live.publish(&self.core.live());
        c.routine.publish(out.routine_status);
        if let Some(t) = st.tx.as_mut() {
            let trigger_ns = self.snap.slots[self.trigger_slot].stamp();
            let page0_sent = send_gated(t, &mut st.gate, &mut st.hist, c, &out, trigger_ns);
            // A status that was built but dropped did not tell the car:
            // keep what it latched (the bus fault here, the core's own
            // latches there) for the next one that goes.
            if out.status_due && !page0_sent {
                self.core.status_not_sent();
                if bus_fault {
                    c.bus_fault_latched.store(true, Release);
                }
            }
        } else {
            if out.status_due {
                self.core.status_not_sent();
            }
            if bus_fault {
                c.bus_fault_latched.store(true, Release);
            }
        }
        let t1 = monotonic_ns();
        st.hist.compute.saturating_record((t1 - t0).max(1));
        if let Some(late) = lateness {
            st.hist.lateness.saturating_record(late.max(1));
        }
        c.steps.fetch_add(1, Release);
        if let Some(n) = st.handback_left.as_mut() {
            *n = n.saturating_sub(1);
        }
        self.hand_over_histograms(st);
    }

    /// Every `hist_every` steps: swap the filled histograms for an empty pair
    /// from the service side, if it has returned one.
    fn hand_over_histograms(&mut self, st: &mut State<T>) {
        st.steps_since_hist += 1;
        if st.steps_since_hist < self.hist_every {
            return;
        }
        if let Ok(fresh) = self.channels.empty_histograms.try_recv() {
            let full = std::mem::replace(&mut st.hist, fresh);
            match self.channels.full_histograms.try_send(full) {
                Ok(()) => {}
                // Nobody listening: keep accumulating into the same pair.
                Err(TrySendError::Full(h)) | Err(TrySendError::Disconnected(h)) => st.hist = h,
            }
        }
        st.steps_since_hist = 0;
    }
}

/// Takes the echoes, then queues what the gate lets go: the command when
/// nothing earlier is in flight, the status pages after it while the port
/// keeps up (see `tx_path`); counts what is dropped. Returns whether the
/// first status page was queued.
fn send_gated<T: CanTx>(
    t: &mut T,
    gate: &mut TxGate,
    hist: &mut LoopHistograms,
    c: &Counters,
    out: &StepOutputs,
    trigger_ns: u64,
) -> bool {
    while let Some(e) = t.poll_echo() {
        if let Some(latency) = gate.echo(e) {
            hist.tx_latency.saturating_record(latency.max(1));
        }
    }
    let now = monotonic_ns();
    c.echoes_lost.fetch_add(gate.expire(now), Relaxed);
    let free = gate.free(now);
    let pacing = gate.pacing();
    // May the status pages go: after this step's command, or in a free slot
    // when there is none; under pacing only page 0 and only without a command.
    let mut status_ok = free;
    if let Some(f) = &out.command {
        let sent = free
            && match t.send(f) {
                Ok(()) => {
                    gate.queued(f.raw_id(), now, trigger_ns, true);
                    c.commands_sent.fetch_add(1, Relaxed);
                    true
                }
                Err(e) if e.is_busy() => false,
                Err(_) => {
                    c.tx_errors.fetch_add(1, Relaxed);
                    c.bus_fault_latched.store(true, Release);
                    false
                }
            };
        if !sent {
            c.commands_dropped.fetch_add(1, Relaxed);
            if gate.command_dropped() == Dropped::Fault {
                c.bus_fault_latched.store(true, Release);
            }
        }
        status_ok = sent && !pacing;
    }
    let pages = if pacing { 1 } else { out.status.len() };
    let mut page0_sent = false;
    for (i, f) in out.status.iter().enumerate() {
        let Some(f) = f else { continue };
        if !status_ok || i >= pages || !gate.has_room() {
            c.status_dropped.fetch_add(1, Relaxed);
            continue;
        }
        match t.send(f) {
            Ok(()) => {
                gate.queued(f.raw_id(), now, 0, false);
                c.status_sent.fetch_add(1, Relaxed);
                page0_sent |= i == 0;
            }
            Err(e) => {
                c.status_dropped.fetch_add(1, Relaxed);
                if !e.is_busy() {
                    c.tx_errors.fetch_add(1, Relaxed);
                    c.bus_fault_latched.store(true, Release);
                }
                // The port refused: the later pages would not fit either.
                status_ok = false;
            }
        }
    }
    page0_sent
}
