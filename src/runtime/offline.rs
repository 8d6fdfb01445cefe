//! The daemon's control step without threads, sockets or clocks: frames in,
//! frames out, one call at a time.
//!
//! Why this exists: in `trigger = "frame"` the live daemon is a deterministic
//! function of the frames it receives (input ages count in steps, not wall
//! time). A single-threaded copy of the *wiring* (not of the law: the same
//! [`RxDecoder`], [`Snapshot`], [`Counters`] and [`Core`] the daemon uses)
//! therefore reproduces what the daemon sends, bit for bit, from the same
//! frames. That makes three things possible without a CAN socket: replaying a
//! capture (`absd replay`), driving absd from a simulator over a pipe
//! (`absd lockstep`, the host path of the braking matrix), and tests that
//! prove the determinism the architecture claims.
//!
//! What it reproduces of the frame-mode loop (runtime::daemon): every frame is
//! decoded, checked and published exactly as the receive thread does; every
//! accepted sample of the trigger message runs one step at virtual time
//! `steps x period` (0 for the first); the step context is the one the loop
//! builds on a healthy bus (bus up, no bus fault, no missed periods, the
//! rejection total including the supervisor's implausible samples of earlier
//! steps). What it does not: frame mode's idle steps after
//! `idle_timeout_periods` of *wall-clock* silence (a pipe or a capture has no
//! wall clock that means anything), bus errors and reopens, and the shutdown
//! hand-back. Timer-mode captures use [`FrameStepper::publish`] and
//! [`FrameStepper::step_at`] with the capture's own timestamps as the clock.

use super::core::{Core, CoreError, StepContext, StepOutputs};
use super::rx::RxDecoder;
use super::snapshot::Snapshot;
use super::telemetry::{Counters, Event};
use crate::config::resolve::Resolved;
use crate::frame::Frame;
use std::sync::atomic::Ordering::Relaxed;

/// The daemon's receive side and control step, stepped by the caller.
pub struct FrameStepper {
    core: Core,
    dec: RxDecoder,
    snap: Snapshot,
    counters: Counters,
    trigger_slot: usize,
    period_ns: u64,
    /// Virtual time of the next frame-triggered step.
    next_ns: u64,
}

impl FrameStepper {
    /// Builds the decoder and the controllers from a resolved configuration.
    pub fn new(r: &Resolved) -> Result<FrameStepper, CoreError> {
        Ok(FrameStepper {
            core: Core::new(r)?,
            dec: RxDecoder::new(&r.plan.slots),
            snap: Snapshot::default(),
            counters: Counters::default(),
            trigger_slot: r.plan.trigger_slot,
            period_ns: r.plan.period_ns.max(1),
            next_ns: 0,
        })
    }

    /// Decodes, checks, counts and publishes one received frame, as the
    /// receive thread does. Returns the slot published, if any.
    pub fn publish(&mut self, frame: &Frame, stamp_ns: u64) -> Option<usize> {
        self.dec.handle(frame, stamp_ns, &self.snap, &self.counters)
    }

    /// One control step at `now_ns` on everything published so far, with the
    /// step context of a healthy bus.
    pub fn step_at(&mut self, now_ns: u64, events: &mut impl FnMut(Event)) -> StepOutputs {
        // Every frame up to this step has been published: the receive
        // side's horizon is the step's time.
        self.snap.advance_horizon(now_ns);
        self.core.read_inputs(&self.snap);
        let c = &self.counters;
        let ctx = StepContext::with_totals(c, true, false, false);
        let out = self.core.step(now_ns, ctx, events);
        self.core.account(c, &out);
        // Nothing to send on: every frame counts as sent.
        c.commands_sent
            .fetch_add(u64::from(out.command.is_some()), Relaxed);
        c.status_sent
            .fetch_add(out.status.iter().flatten().count() as u64, Relaxed);
        c.steps.fetch_add(1, Relaxed);
        out
    }

    /// Frame-trigger semantics: publishes `frame`; when it is an accepted
    /// sample of the trigger message, runs the step it triggers (at virtual
    /// time steps x period) and returns what that step sends.
    pub fn feed(
        &mut self,
        frame: &Frame,
        stamp_ns: u64,
        events: &mut impl FnMut(Event),
    ) -> Option<StepOutputs> {
        if self.publish(frame, stamp_ns)? != self.trigger_slot {
            return None;
        }
        let now = self.next_ns;
        self.next_ns = now.saturating_add(self.period_ns);
        Some(self.step_at(now, events))
    }

    /// The control step's state (reports, reference speed, mode).
    pub fn core(&self) -> &Core {
        &self.core
    }

    /// The same counters the daemon keeps (received, rejected, sent).
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// The control period (ns).
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }
}
