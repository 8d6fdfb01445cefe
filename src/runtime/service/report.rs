//! What the service tells the operator: the STATUS= line, counter summaries,
//! fault and bus events (rate-limited per input), each with journal fields.
//!
//! Field names (journald adds the `ABSD_` prefix): `event` on every line
//! (config, waiting, ready, realtime, memory, reload, stop, stats, final,
//! input, bus, signal); `state` (STANDBY / ACTIVE / DEGRADED / PASSIVE) on
//! stats and final lines; `fault` (timeout, implausible, bus_down,
//! bus_error) with `input` and `step` on fault lines, `recovered` or
//! `acquired` with `input` on the lines that end one; the counters by name
//! (`steps`, `commands_sent`, ...) on stats and final lines, the transmit
//! gate's (`commands_dropped`, `status_dropped`, `echoes_lost`) on a line of
//! their own, and per input
//! message (`can_message`, `rx`, `dropped`, `dropped_crc`, ...).

use crate::can_io::BusState;
use crate::config::{self, Resolved};
use crate::runtime::daemon::Running;
use crate::runtime::telemetry::{describe_transition, slot_summary, Event, RateLimiter};
use crate::supervisor::{FaultReason, Transition};
use std::sync::atomic::Ordering::Relaxed;
use tracing::{info, warn};

/// ABS_MODE names.
pub const MODES: [&str; 4] = ["STANDBY", "ACTIVE", "DEGRADED", "PASSIVE"];

/// The STATUS= line: mode, interface, faults, the main counters.
pub fn status_line(r: &Resolved, run: &Running) -> String {
    let c = &run.counters;
    let bits = c.fault_bits.load(Relaxed);
    let mut faults: Vec<&str> = (0..4)
        .filter(|k| bits >> k & 1 == 1)
        .map(|k| config::WHEEL_NAMES[k])
        .collect();
    if bits >> 4 & 1 == 1 {
        faults.push("ref");
    }
    if bits >> 5 & 1 == 1 {
        faults.push("driver");
    }
    if !c.bus_up.load(Relaxed) {
        faults.push("bus");
    }
    let bus = BusState::from_u8(c.bus_state.load(Relaxed));
    if bus != BusState::Active {
        faults.push(bus.name());
    }
    let rx: u64 = r
        .plan
        .slots
        .iter()
        .enumerate()
        .map(|(i, _)| c.slots[i].received.load(Relaxed))
        .sum();
    format!(
        "{} on {}; faults: {}; steps {}, cmds {}, rx {}, rejected {}, overruns {}",
        MODES[(c.mode.load(Relaxed) & 3) as usize],
        r.config.can.iface,
        if faults.is_empty() {
            "none".into()
        } else {
            faults.join(",")
        },
        c.steps.load(Relaxed),
        c.commands_sent.load(Relaxed),
        rx,
        c.rx_rejected(),
        c.overruns.load(Relaxed),
    )
}

/// The counter summary (`what` = "stats" or "final"): one line for the loop,
/// one per input message.
pub fn log_counters(r: &Resolved, run: &Running, what: &'static str) {
    let c = &run.counters;
    let state = MODES[(c.mode.load(Relaxed) & 3) as usize];
    let (steps, overruns, skipped) = (
        c.steps.load(Relaxed),
        c.overruns.load(Relaxed),
        c.trigger_skipped.load(Relaxed),
    );
    let (sent, withheld, status) = (
        c.commands_sent.load(Relaxed),
        c.commands_withheld.load(Relaxed),
        c.status_sent.load(Relaxed),
    );
    let (tx_errors, bus_errors, reopens, dropped) = (
        c.tx_errors.load(Relaxed),
        c.bus_errors.load(Relaxed),
        c.reopens.load(Relaxed),
        c.events_dropped.load(Relaxed),
    );
    info!(
        event = what,
        state,
        steps,
        overruns,
        trigger_skipped = skipped,
        commands_sent = sent,
        commands_withheld = withheld,
        status_sent = status,
        tx_errors,
        bus_errors,
        reopens,
        rx_rejected = c.rx_rejected(),
        events_dropped = dropped,
        "{what}: steps {steps} overruns {overruns} trigger_skipped {skipped} commands sent {sent} withheld {withheld} status sent {status} tx_errors {tx_errors} bus_errors {bus_errors} reopens {reopens} events_dropped {dropped}",
    );
    let (cmd_dropped, status_dropped, echoes_lost) = (
        c.commands_dropped.load(Relaxed),
        c.status_dropped.load(Relaxed),
        c.echoes_lost.load(Relaxed),
    );
    info!(
        event = what,
        commands_sent = sent,
        commands_dropped = cmd_dropped,
        status_sent = status,
        status_dropped,
        echoes_lost,
        "{what}: transmit: commands sent {sent} dropped {cmd_dropped}, status sent {status} dropped {status_dropped}, echoes lost {echoes_lost}",
    );
    if bus_errors > 0 {
        let n = |a: &std::sync::atomic::AtomicU64| a.load(Relaxed);
        let bus_state = BusState::from_u8(c.bus_state.load(Relaxed)).name();
        let (off, passive, warning) = (n(&c.bus_off), n(&c.error_passive), n(&c.error_warning));
        let (timeouts, lost, overflows) = (
            n(&c.tx_timeouts),
            n(&c.lost_arbitration),
            n(&c.controller_overflows),
        );
        info!(
            event = what,
            bus_state,
            bus_off = off,
            error_passive = passive,
            error_warning = warning,
            tx_timeouts = timeouts,
            lost_arbitration = lost,
            controller_overflows = overflows,
            "{what}: CAN controller {bus_state}; entries: bus_off {off} error_passive {passive} error_warning {warning}; tx_timeouts {timeouts} lost_arbitration {lost} controller_overflows {overflows}",
        );
    }
    for (i, s) in r.plan.slots.iter().enumerate() {
        let sc = &c.slots[i];
        info!(
            event = what,
            can_message = s.name.as_str(),
            rx = sc.received.load(Relaxed),
            dropped = sc.rejected(),
            dropped_crc = sc.rejected_crc.load(Relaxed),
            dropped_counter = sc.rejected_counter.load(Relaxed),
            dropped_length = sc.rejected_length.load(Relaxed),
            with_bad_values = sc.rejected_value.load(Relaxed),
            "{what}: {}",
            slot_summary(&s.name, sc)
        );
    }
}

/// A journal-friendly name for an input (`wheel_fl`, `driver`, ...).
fn input_field(input: crate::runtime::telemetry::InputId) -> String {
    use crate::runtime::telemetry::InputId::*;
    match input {
        Wheel(k) => format!("wheel_{}", config::WHEEL_NAMES[k as usize % 4]),
        ReferenceSpeed => "reference_speed".into(),
        Ax => "ax".into(),
        Driver => "driver".into(),
        Pedal => "pedal".into(),
        YawRate => "yaw_rate".into(),
    }
}

/// Logs one event from the loop or the receive thread; input events at most
/// once per input per the limiter's interval, with a count of the others.
pub fn log_event(ev: Event, limiter: &mut RateLimiter, now_ns: u64) {
    match ev {
        Event::Input {
            input,
            transition,
            at_step, .. } => {
            let Some(text) = describe_transition(input, transition) else {
                return;
            };
            let Some(suppressed) = limiter.allow(input, transition, now_ns) else {
                return;
            };
            let more = if suppressed > 0 {
                format!(" ({suppressed} similar suppressed)")
            } else {
                String::new()
            };
            let name = input_field(input);
            match transition {
                Transition::Fault(reason) => {
                    let fault = match reason {
                        FaultReason::Timeout => "timeout",
                        FaultReason::Implausible => "implausible",
                        FaultReason::Compromised(_) => "compromised",
                        FaultReason::Sensor(f) => match f {
                            crate::supervisor::SensorFault::Signal => "sensor_signal",
                            crate::supervisor::SensorFault::Erratic => "sensor_erratic",
                            crate::supervisor::SensorFault::Open => "sensor_open",
                            crate::supervisor::SensorFault::Stuck => "sensor_stuck",
                            crate::supervisor::SensorFault::Offset => "sensor_offset",
                        },
                    };
                    warn!(
                        event = "input",
                        fault,
                        input = name.as_str(),
                        step = at_step,
                        suppressed,
                        "{text} at step {at_step}{more}"
                    )
                }
                Transition::Recovered => info!(
                    event = "input",
                    recovered = name.as_str(),
                    input = name.as_str(),
                    step = at_step,
                    "{text} at step {at_step}{more}"
                ),
                _ => info!(
                    event = "input",
                    acquired = name.as_str(),
                    input = name.as_str(),
                    step = at_step,
                    "{text} at step {at_step}{more}"
                ),
            }
        }
        Event::BusDown => warn!(
            event = "bus",
            fault = "bus_down",
            "CAN interface lost; commands stop, reopening with backoff"
        ),
        Event::BusUp { reopens } => info!(
            event = "bus",
            recovered = "bus",
            reopens,
            "CAN interface reopened (reopen #{reopens})"
        ),
        Event::BusErrorFrame(f) => warn!(
            event = "bus",
            fault = "bus_error",
            error_class = f.class,
            "CAN error frame (class 0x{:x}, data {:02x?}); further ones are counted, state changes logged",
            f.class,
            f.data
        ),
        Event::BusState { from, to } if to == BusState::Active => info!(
            event = "bus",
            recovered = from.name(),
            bus_state = to.name(),
            "CAN controller back to error-active (was {}); commands reach the bus again",
            from.name()
        ),
        Event::BusState { from, to } => warn!(
            event = "bus",
            fault = to.name(),
            bus_state = to.name(),
            "CAN controller {} (was {}){}",
            to.name().replace('_', "-"),
            from.name(),
            match to {
                BusState::Off => ": absd's commands cannot reach the brakes until the controller restarts (restart-ms); the brake system falls back to conventional braking",
                BusState::Passive => ": frames may be delayed",
                _ => "",
            }
        ),
        Event::ActuatorTest(s) => {
            use crate::uds::routine::State;
            let wheel = crate::config::WHEEL_NAMES[usize::from(s.wheel & 3)];
            match s.state {
                State::Running => warn!(
                    event = "actuator_test",
                    wheel,
                    "UDS actuator test on {wheel}: pulsing its command at standstill (RoutineControl 0xF001)"
                ),
                State::Completed => info!(
                    event = "actuator_test",
                    wheel,
                    "UDS actuator test on {wheel} completed ({} pulses)",
                    s.pulses
                ),
                State::Aborted(a) => warn!(
                    event = "actuator_test",
                    wheel,
                    reason = a.describe(),
                    "UDS actuator test on {wheel} aborted after {} pulse(s): {}; the wheel has the driver's pressure again",
                    s.pulses,
                    a.describe()
                ),
                State::Idle => {}
            }
        }
        Event::ShutdownStarted => info!(
            event = "stop",
            "shutdown: handing the brakes back to the driver"
        ),
    }
}

/// The process's mapped, resident and locked memory in KiB (VmSize, VmRSS,
/// VmLck of /proc/self/status), for the log after real-time set-up.
pub fn memory_kib() -> Option<(u64, u64, u64)> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let get = |key: &str| {
        s.lines()
            .find_map(|l| l.strip_prefix(key))
            .and_then(|v| v.split_whitespace().next()?.parse::<u64>().ok())
    };
    Some((get("VmSize:")?, get("VmRSS:")?, get("VmLck:")?))
}
