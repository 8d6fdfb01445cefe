//! Reloading the configuration of a running daemon.
//!
//! What a reload may change is what the control step owns: the controller,
//! the wheels (but their radii), the reference-speed estimator, the
//! supervisor, the vehicle, the outputs, and the loop's idle timeout and
//! hand-back length. Everything the threads were started with stays: the
//! interface and its socket options, the input messages and how they are
//! decoded (DBC layout, units, the wheel radii that turn wheel speeds into
//! rad/s: the receive thread's decoder and kernel filters), the trigger and
//! the period, the real-time options, telemetry. A reload that changes one of those is
//! refused with the first such key named; the daemon keeps running on its
//! configuration and the operator restarts it.
//!
//! The comparison masks the reloadable parts of the new configuration with
//! the old ones and compares the rest as a whole (by its `Debug` text, which
//! prints every field and floats exactly), so a section added later is
//! "needs a restart" until someone decides otherwise.
//!
//! The new `Core` is built here, on the caller's thread, and handed to the
//! loop, which swaps it in between two steps only while no wheel is
//! intervening (see `control_loop`); the old core comes back to be dropped
//! on the caller's side.

use crate::config::resolve::Resolved;
use crate::config::Config;
use crate::runtime::core::{Core, CoreError};

/// The loop's settings that a reload may change.
#[derive(Clone, Copy, Debug)]
pub(super) struct LoopParams {
    /// Frame mode: periods without a trigger frame before an idle step.
    pub idle_periods: u64,
    /// Periods of driver-demand commands after a shutdown request.
    pub handback_periods: u32,
}

/// A new core and loop settings on their way to the loop.
pub(super) struct ReloadRequest {
    pub core: Box<Core>,
    pub params: LoopParams,
}

/// The loop's answer.
pub(super) enum ReloadReply {
    Applied {
        at_step: u64,
        old: Box<Core>,
    },
    Refused {
        at_step: u64,
        intervening: [bool; 4],
        shutting_down: bool,
        unused: Box<Core>,
    },
}

/// Why a reload was not even handed to the loop.
#[derive(Debug, thiserror::Error)]
pub enum ReloadError {
    #[error("changing {0} needs a restart")]
    NeedsRestart(&'static str),
    #[error(transparent)]
    Core(#[from] CoreError),
    #[error("a reload is already waiting for the control loop")]
    Pending,
    #[error("the control loop has ended")]
    Stopped,
}

/// What became of a reload the loop received.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReloadOutcome {
    /// The new configuration runs from step `at_step` on.
    Applied { at_step: u64 },
    /// Kept the old one: these wheels were intervening at `at_step`, or a
    /// shutdown hand-back was running.
    Refused {
        at_step: u64,
        intervening: [bool; 4],
        shutting_down: bool,
    },
}

pub(super) fn loop_params(cfg: &Config) -> LoopParams {
    LoopParams {
        idle_periods: u64::from(cfg.loop_.idle_timeout_periods),
        handback_periods: cfg.loop_.shutdown_handback_periods,
    }
}

/// The first setting of `new` that differs from `old` and cannot change
/// without a restart, if any.
pub fn needs_restart(old: &Resolved, new: &Resolved) -> Option<&'static str> {
    let (o, n) = (&old.config, &new.config);
    let dbg = |x: &dyn std::fmt::Debug| format!("{x:?}");
    // The receive thread keeps the slots it started with; what the core
    // takes from them (silence for the integrity check) is rebuilt anyway.
    let layout = |r: &Resolved| {
        let mut s = r.plan.slots.clone();
        for m in &mut s {
            m.silence_ns = 0;
            m.rx_rate = None;
        }
        dbg(&s)
    };
    let rx_rate = |r: &Resolved| dbg(&r.plan.slots.iter().map(|m| m.rx_rate).collect::<Vec<_>>());
    let named: [(&'static str, String, String); 12] = [
        ("[can]", dbg(&o.can), dbg(&n.can)),
        ("[dbc]", dbg(&o.dbc), dbg(&n.dbc)),
        ("[inputs]", dbg(&o.inputs), dbg(&n.inputs)),
        (
            "loop.period_ms",
            dbg(&o.loop_.period_ms),
            dbg(&n.loop_.period_ms),
        ),
        ("loop.trigger", dbg(&o.loop_.trigger), dbg(&n.loop_.trigger)),
        (
            "loop.trigger_message",
            dbg(&(&o.loop_.trigger_message, old.plan.trigger_slot)),
            dbg(&(&n.loop_.trigger_message, new.plan.trigger_slot)),
        ),
        (
            "the decoding of the input messages (DBC layout, units, wheel radii)",
            layout(old),
            layout(new),
        ),
        (
            "supervisor.rate_tolerance / rate_burst_ms (timer mode: the receive thread's rate check)",
            rx_rate(old),
            rx_rate(new),
        ),
        ("[realtime]", dbg(&o.realtime), dbg(&n.realtime)),
        ("[telemetry]", dbg(&o.telemetry), dbg(&n.telemetry)),
        (
            "[diagnostics]",
            dbg(&o.diagnostics),
            dbg(&n.diagnostics),
        ),
        ("[uds]", dbg(&o.uds), dbg(&n.uds)),
    ];
    if let Some((what, _, _)) = named.iter().find(|(_, a, b)| a != b) {
        return Some(what);
    }
    // Anything else that is not reloadable (sections added later included).
    let mut masked = n.clone();
    masked.controller = o.controller.clone();
    masked.wheels = o.wheels.clone();
    masked.reference_speed = o.reference_speed.clone();
    masked.supervisor = o.supervisor.clone();
    masked.vehicle = o.vehicle.clone();
    masked.outputs = o.outputs.clone();
    masked.loop_.idle_timeout_periods = o.loop_.idle_timeout_periods;
    masked.loop_.shutdown_handback_periods = o.loop_.shutdown_handback_periods;
    (dbg(&masked) != dbg(o)).then_some("a setting that is only read at start")
}

/// Builds what the loop needs for `new`, after checking it may be reloaded.
pub(super) fn prepare(old: &Resolved, new: &Resolved) -> Result<ReloadRequest, ReloadError> {
    if let Some(what) = needs_restart(old, new) {
        return Err(ReloadError::NeedsRestart(what));
    }
    Ok(ReloadRequest {
        core: Box::new(Core::new(new)?),
        params: loop_params(&new.config),
    })
}
