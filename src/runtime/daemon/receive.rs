//! The receive thread: blocking reads with a short timeout (so that a stop
//! request is seen within 50 ms), decoding into the snapshot, and the reopen
//! of a bus that went away. A new transmit half goes to the loop through a
//! one-slot channel; the loop picks it up at its next step.

use super::error::StartError;
use super::open::{sleep_unless, Backoff};
use crate::can_io::{monotonic_ns, BusState, CanBus, CanRx, ErrorFrame, RxEvent};
use crate::plan::RxMessage;
use crate::runtime::rx::RxDecoder;
use crate::runtime::snapshot::Snapshot;
use crate::runtime::telemetry::{Counters, Event};
use std::sync::atomic::{AtomicBool, Ordering::*};
use std::sync::mpsc::SyncSender;
use std::sync::Arc;
use std::thread::{JoinHandle, Thread};
use std::time::Duration;

/// What the receive thread works with.
pub(super) struct RxThread<B: CanBus> {
    pub bus: B,
    pub rx: B::Rx,
    pub filters: Vec<(u32, bool)>,
    pub slots: Vec<RxMessage>,
    pub trigger_slot: usize,
    pub backoff: Backoff,
    pub snap: Arc<Snapshot>,
    pub counters: Arc<Counters>,
    pub events: SyncSender<Event>,
    /// A reopened bus's transmit half, for the loop.
    pub new_tx: SyncSender<B::Tx>,
    /// Unparked when a trigger sample is published or the bus goes down.
    pub control_loop: Thread,
    pub stop: Arc<AtomicBool>,
}

impl<B: CanBus> RxThread<B> {
    pub fn spawn(self) -> Result<JoinHandle<()>, StartError> {
        std::thread::Builder::new()
            .name("absd-rx".into())
            .spawn(move || self.run())
            .map_err(StartError::Spawn)
    }

    fn run(mut self) {
        let c = &*self.counters;
        let events = &self.events;
        let emit = |e: Event| {
            if events.try_send(e).is_err() {
                c.events_dropped.fetch_add(1, Relaxed);
            }
        };
        let mut dec = RxDecoder::new(&self.slots);
        let mut rx = Some(self.rx);
        let mut delay = self.backoff.min;
        while !self.stop.load(Acquire) {
            match rx.as_mut() {
                Some(port) => match port.recv(Duration::from_millis(50)) {
                    Ok(Some(RxEvent::Frame(f))) => {
                        let stamp = if f.mono_ns == 0 {
                            monotonic_ns()
                        } else {
                            f.mono_ns
                        };
                        if dec.handle(&f.frame, stamp, &self.snap, c) == Some(self.trigger_slot) {
                            self.control_loop.unpark();
                        }
                    }
                    Ok(Some(RxEvent::BusError(f))) => {
                        if c.bus_errors.fetch_add(1, Relaxed) == 0 {
                            emit(Event::BusErrorFrame(f));
                        }
                        on_error_frame(c, &f, &emit);
                        c.bus_fault_latched.store(true, Release);
                    }
                    Ok(None) => {}
                    Err(e) if e.needs_reopen() => {
                        rx = None;
                        emit(Event::BusDown);
                        c.bus_up.store(false, Release);
                        c.bus_fault_latched.store(true, Release);
                        self.control_loop.unpark();
                        delay = self.backoff.min;
                    }
                    Err(_) => {}
                },
                None => {
                    if sleep_unless(&self.stop, delay) {
                        break;
                    }
                    match self.bus.open(&self.filters) {
                        Ok((t, p)) => {
                            let _ = self.new_tx.try_send(t);
                            rx = Some(p);
                            dec.reset();
                            let n = c.reopens.fetch_add(1, Relaxed) + 1;
                            emit(Event::BusUp { reopens: n });
                            // A new socket on an interface that came back:
                            // the controller starts error-active.
                            set_bus_state(c, BusState::Active, &emit);
                            c.bus_up.store(true, Release);
                            c.bus_fault_latched.store(true, Release);
                        }
                        Err(_) => delay = self.backoff.next(delay),
                    }
                }
            }
        }
    }
}

/// Counts an error frame's kinds and moves the controller's state on.
fn on_error_frame(c: &Counters, f: &ErrorFrame, emit: &impl Fn(Event)) {
    if f.tx_timeout() {
        c.tx_timeouts.fetch_add(1, Relaxed);
    }
    if f.lost_arbitration() {
        c.lost_arbitration.fetch_add(1, Relaxed);
    }
    if f.overflow() {
        c.controller_overflows.fetch_add(1, Relaxed);
    }
    let prev = BusState::from_u8(c.bus_state.load(Acquire));
    set_bus_state(c, f.state_after(prev), emit);
}

/// Stores the controller's state; on a change counts the entry and says so.
fn set_bus_state(c: &Counters, to: BusState, emit: &impl Fn(Event)) {
    let from = BusState::from_u8(c.bus_state.swap(to.as_u8(), AcqRel));
    if from == to {
        return;
    }
    let entries = match to {
        BusState::Off => Some(&c.bus_off),
        BusState::Passive => Some(&c.error_passive),
        BusState::Warning => Some(&c.error_warning),
        BusState::Active => None,
    };
    if let Some(n) = entries {
        n.fetch_add(1, Relaxed);
    }
    emit(Event::BusState { from, to });
}
