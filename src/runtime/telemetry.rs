//! Telemetry: counters the loop and the receive thread update with relaxed
//! atomics, histograms handed over by value, and fixed-size events.
//!
//! Nothing here lets the loop wait: counters are atomics read by the slower
//! side; the lateness/compute histograms are owned by the loop and swapped
//! for an empty pair through bounded channels (`try_send`/`try_recv`), so the
//! logger formats one while the loop fills the other; fault and recovery
//! events go through a bounded channel with `try_send`, and an event that does
//! not fit is counted, not waited for.

use crate::diag::memory::LiveValues;
use crate::plan::MAX_SLOTS;
use crate::supervisor::{FaultReason, Transition};
use hdrhistogram::Histogram;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicU8, Ordering::Relaxed};

/// Per input message counters (receive thread).
#[derive(Default)]
pub struct SlotCounters {
    pub received: AtomicU64,
    pub rejected_crc: AtomicU64,
    pub rejected_counter: AtomicU64,
    pub rejected_length: AtomicU64,
    /// Frames passed on with at least one value out of range or SNA (the
    /// supervisor counts the rejected samples themselves in `implausible`).
    pub rejected_value: AtomicU64,
    /// Frames over the message's rate (timer mode; in frame mode the loop judges).
    pub over_rate: AtomicU64,
    /// Frames that failed authentication (SecOC profile).
    pub rejected_auth: AtomicU64,
}

impl SlotCounters {
    /// Frames of this message dropped (length, CRC, counter).
    pub fn rejected(&self) -> u64 {
        self.rejected_crc.load(Relaxed)
            + self.rejected_counter.load(Relaxed)
            + self.rejected_length.load(Relaxed)
            + self.rejected_auth.load(Relaxed)
    }
}

/// Counters shared by the loop, the receive thread and the reporting side.
#[derive(Default)]
pub struct Counters {
    /// Loop iterations (control steps and frame-mode idle steps): watchdog progress.
    pub steps: AtomicU64,
    /// Frame mode: wake-ups of the waiting loop without a step (watchdog progress).
    pub heartbeats: AtomicU64,
    pub overruns: AtomicU64,
    /// Frame mode: trigger samples that arrived while a step was running.
    pub trigger_skipped: AtomicU64,
    pub commands_sent: AtomicU64,
    /// Steps in which no command was sent on purpose (driver demand unknown).
    pub commands_withheld: AtomicU64,
    pub status_sent: AtomicU64,
    pub tx_errors: AtomicU64,
    pub slots: [SlotCounters; MAX_SLOTS],
    /// Input samples the loop's supervisor rejected (range, SNA, wheel acceleration).
    pub implausible: AtomicU64,
    /// Error frames received.
    pub bus_errors: AtomicU64,
    /// The controller's state (`can_io::BusState::as_u8`), as the receive
    /// thread last decoded it from error frames; error-active after a reopen.
    pub bus_state: AtomicU8,
    /// Entries into bus-off, error-passive and error-warning.
    pub bus_off: AtomicU64,
    pub error_passive: AtomicU64,
    pub error_warning: AtomicU64,
    /// Error frames of these kinds.
    pub tx_timeouts: AtomicU64,
    pub lost_arbitration: AtomicU64,
    pub controller_overflows: AtomicU64,
    pub reopens: AtomicU64,
    pub events_dropped: AtomicU64,
    pub bus_up: AtomicBool,
    /// Set by the receive thread on error frames or reopen; cleared by the loop after a status.
    pub bus_fault_latched: AtomicBool,
    /// Latest overall mode (ABS_MODE encoding) and fault bits, for STATUS= lines.
    pub mode: AtomicU64,
    pub fault_bits: AtomicU64,
    /// The loop's latest live values (freeze frames, diagnostics).
    pub live: LiveBoard,
    /// Commands built but not queued: the port had not sent the previous
    /// step's frames, or refused (EAGAIN/ENOBUFS) (`daemon::tx_path`).
    pub commands_dropped: AtomicU64,
    /// Status pages not queued: they yield to the command.
    pub status_dropped: AtomicU64,
    /// Frames whose echo never came back (taken as lost after
    /// `tx_path::ECHO_LOST_PERIODS`).
    pub echoes_lost: AtomicU64,
    /// The UDS actuator test's hand-over: the tester's request, the loop's
    /// status (`uds::routine`).
    pub routine: crate::uds::routine::Cell,
}

/// The loop's live values, published after every step for the slower side
/// (the fault memory's freeze frames of faults that are not an input's, a
/// diagnostic tester's live data): a sequence lock over relaxed atomics. The
/// loop writes without waiting; a reader retries while a write is under way
/// and gives up after a few tries (returning `None`), so it never waits for
/// the loop either.
#[derive(Default)]
pub struct LiveBoard {
    /// Odd while the loop writes; bumped twice per write.
    seq: AtomicU64,
    /// v_ref, wheel ×4, slip ×4, μ̂ ×4, command ×4, driver (f64 bits), mode.
    words: [AtomicU64; LIVE_WORDS],
}

const LIVE_WORDS: usize = 19;

impl LiveBoard {
    /// Publishes `l` (the loop; one writer).
    pub fn publish(&self, l: &LiveValues) {
        use std::sync::atomic::{fence, Ordering::Release};
        let s = self.seq.load(Relaxed);
        self.seq.store(s.wrapping_add(1), Relaxed);
        fence(Release);
        let w = &self.words;
        let mut i = 0;
        let mut put = |x: f64| {
            w[i].store(x.to_bits(), Relaxed);
            i += 1;
        };
        put(l.v_ref_mps);
        for a in [&l.wheel_mps, &l.slip, &l.mu_hat, &l.command_bar] {
            a.iter().for_each(|&x| put(x));
        }
        put(l.driver_bar);
        w[LIVE_WORDS - 1].store(u64::from(l.mode), Relaxed);
        self.seq.store(s.wrapping_add(2), Release);
    }

    /// The latest whole set of values; `None` before the first step, or
    /// when the loop was writing on every one of a few tries.
    pub fn read(&self) -> Option<LiveValues> {
        use std::sync::atomic::{fence, Ordering::Acquire};
        for _ in 0..8 {
            let s0 = self.seq.load(Acquire);
            if s0 == 0 || s0 % 2 == 1 {
                if s0 == 0 {
                    return None;
                }
                std::hint::spin_loop();
                continue;
            }
            let w: [u64; LIVE_WORDS] = std::array::from_fn(|i| self.words[i].load(Relaxed));
            fence(Acquire);
            if self.seq.load(Relaxed) != s0 {
                continue;
            }
            let f = |i: usize| f64::from_bits(w[i]);
            let four = |at: usize| [f(at), f(at + 1), f(at + 2), f(at + 3)];
            return Some(LiveValues {
                v_ref_mps: f(0),
                wheel_mps: four(1),
                slip: four(5),
                mu_hat: four(9),
                command_bar: four(13),
                driver_bar: f(17),
                mode: w[LIVE_WORDS - 1] as u8,
            });
        }
        None
    }
}

impl Counters {
    /// All rejected frames of all input messages plus implausible samples.
    pub fn rx_rejected(&self) -> u64 {
        self.slots.iter().map(SlotCounters::rejected).sum::<u64>() + self.implausible.load(Relaxed)
    }
}

/// Which input an event is about.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum InputId {
    Wheel(u8),
    ReferenceSpeed,
    Ax,
    Driver,
    Pedal,
    YawRate,
}

impl std::fmt::Display for InputId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            InputId::Wheel(i) => write!(
                f,
                "wheel speed {}",
                crate::config::WHEEL_NAMES[*i as usize % 4]
            ),
            InputId::ReferenceSpeed => f.write_str("reference speed"),
            InputId::Ax => f.write_str("longitudinal acceleration"),
            InputId::Driver => f.write_str("driver demand"),
            InputId::Pedal => f.write_str("brake pedal switch"),
            InputId::YawRate => f.write_str("yaw rate"),
        }
    }
}

/// A fixed-size event from the loop or the receive thread.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Event {
    Input {
        input: InputId,
        transition: Transition,
        at_step: u64,
        /// The loop's values as the transition was judged (the fault
        /// memory's freeze frame): this step's wheel speeds and driver
        /// pressure, the previous step's estimate and commands.
        live: LiveValues,
    },
    BusDown,
    BusUp {
        reopens: u64,
    },
    /// The first error frame since start (the rest are counted).
    BusErrorFrame(crate::can_io::ErrorFrame),
    /// The controller's state changed (error frames, or the interface came back).
    BusState {
        from: crate::can_io::BusState,
        to: crate::can_io::BusState,
    },
    ShutdownStarted,
    /// The UDS actuator test started, completed or was aborted.
    ActuatorTest(crate::uds::routine::Status),
}

/// The loop's histograms (nanoseconds).
pub struct LoopHistograms {
    /// Timer mode: wake-up after the deadline; frame mode: step start after the trigger frame's reception.
    pub lateness: Histogram<u64>,
    /// Time from step start to the command being queued.
    pub compute: Histogram<u64>,
    /// From the trigger (wheel-speed) frame's arrival stamp to the echo of
    /// the command that answered it: the command's latency to the wire on a
    /// controller that echoes on transmit completion.
    pub tx_latency: Histogram<u64>,
}

impl LoopHistograms {
    /// Empty histograms covering 1 ns .. 10 s with 2 significant digits (about 40 kB each).
    pub fn new() -> Self {
        let h =
            || Histogram::new_with_bounds(1, 10_000_000_000, 2).expect("static bounds are valid");
        LoopHistograms {
            lateness: h(),
            compute: h(),
            tx_latency: h(),
        }
    }

    /// Clears both for reuse.
    pub fn reset(&mut self) {
        self.lateness.reset();
        self.compute.reset();
        self.tx_latency.reset();
    }

    /// One line: p50/p99/max of each, in microseconds.
    pub fn summary(&self) -> String {
        let q = |h: &Histogram<u64>, p: f64| h.value_at_quantile(p) as f64 / 1000.0;
        format!(
            "lateness p50 {:.1} us p99 {:.1} us max {:.1} us; compute p50 {:.1} us p99 {:.1} us max {:.1} us ({} steps); trigger to command echo p50 {:.1} us p99 {:.1} us max {:.1} us ({} commands)",
            q(&self.lateness, 0.5),
            q(&self.lateness, 0.99),
            self.lateness.max() as f64 / 1000.0,
            q(&self.compute, 0.5),
            q(&self.compute, 0.99),
            self.compute.max() as f64 / 1000.0,
            self.compute.len(),
            q(&self.tx_latency, 0.5),
            q(&self.tx_latency, 0.99),
            self.tx_latency.max() as f64 / 1000.0,
            self.tx_latency.len()
        )
    }
}

impl Default for LoopHistograms {
    fn default() -> Self {
        Self::new()
    }
}

/// Human text for a transition.
pub fn describe_transition(input: InputId, t: Transition) -> Option<String> {
    Some(match t {
        Transition::None => return None,
        Transition::Acquired => format!("{input}: first valid sample"),
        Transition::Recovered => format!("{input}: recovered"),
        Transition::Fault(FaultReason::Timeout) => format!("{input}: timeout"),
        Transition::Fault(FaultReason::Implausible) => format!("{input}: implausible value"),
        Transition::Fault(FaultReason::Compromised(c)) => {
            format!("{input}: not trusted, its message shows {c}; treated as lost")
        }
        Transition::Fault(FaultReason::Sensor(f)) => {
            format!("{input}: sensor fault, {f}; conventional braking on this wheel")
        }
    })
}

/// Rate limiter for fault logging: at most one line per input and kind of
/// transition per interval; suppressed lines are counted and reported with
/// the next one that passes. The kind is part of the key so that a fault
/// right after the input's first sample (a compromise 0.7 s after start) is
/// never swallowed by the limit of the "first valid sample" line.
pub struct RateLimiter {
    interval_ns: u64,
    last: Vec<((InputId, u8), u64, u64)>,
}

/// The kind of a transition, for the limiter: each fault reason on its own,
/// acquisition and recovery together.
fn kind(t: Transition) -> u8 {
    match t {
        Transition::Fault(FaultReason::Timeout) => 1,
        Transition::Fault(FaultReason::Implausible) => 2,
        Transition::Fault(FaultReason::Compromised(_)) => 3,
        Transition::Fault(FaultReason::Sensor(_)) => 4,
        _ => 0,
    }
}

impl RateLimiter {
    /// At most one line per input per `interval_ns`.
    pub fn new(interval_ns: u64) -> Self {
        RateLimiter {
            interval_ns,
            last: Vec::new(),
        }
    }

    /// `Some(suppressed since last)` if a line about `input` making
    /// transition `t` may be logged now.
    pub fn allow(&mut self, input: InputId, t: Transition, now_ns: u64) -> Option<u64> {
        let key = (input, kind(t));
        match self.last.iter_mut().find(|e| e.0 == key) {
            None => {
                self.last.push((key, now_ns, 0));
                Some(0)
            }
            Some(e) if now_ns.saturating_sub(e.1) >= self.interval_ns => {
                let n = e.2;
                e.1 = now_ns;
                e.2 = 0;
                Some(n)
            }
            Some(e) => {
                e.2 += 1;
                None
            }
        }
    }
}

/// Per-message counter line, e.g. `WHEEL_SPEEDS rx 1000 rej 3 (crc 0 cnt 3 len 0 val 0)`.
pub fn slot_summary(name: &str, c: &SlotCounters) -> String {
    format!(
        "{name} rx {} dropped {} (crc {} counter {} length {} authentication {}), with SNA/out-of-range values {}, over the rate {}",
        c.received.load(Relaxed),
        c.rejected(),
        c.rejected_crc.load(Relaxed),
        c.rejected_counter.load(Relaxed),
        c.rejected_length.load(Relaxed),
        c.rejected_auth.load(Relaxed),
        c.rejected_value.load(Relaxed),
        c.over_rate.load(Relaxed)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_live_board_reads_back_whole_sets_of_values() {
        let b = LiveBoard::default();
        assert_eq!(b.read(), None, "nothing before the first step");
        let l = |x: f64| LiveValues {
            v_ref_mps: x,
            wheel_mps: [x + 1.0, x + 2.0, f64::NAN, x + 4.0],
            slip: [0.1, 0.2, 0.3, 0.4],
            mu_hat: [0.5, 0.6, 0.7, 0.8],
            command_bar: [10.0, 20.0, 30.0, 40.0],
            driver_bar: 100.0 + x,
            mode: 2,
        };
        b.publish(&l(1.0));
        b.publish(&l(7.0));
        let r = b.read().unwrap();
        assert_eq!(r.v_ref_mps, 7.0);
        assert_eq!(r.wheel_mps[..2], [8.0, 9.0]);
        assert!(r.wheel_mps[2].is_nan());
        assert_eq!(r.wheel_mps[3], 11.0);
        assert_eq!(
            (r.slip, r.mu_hat, r.command_bar),
            (l(7.0).slip, l(7.0).mu_hat, l(7.0).command_bar)
        );
        assert_eq!((r.driver_bar, r.mode), (107.0, 2));
        // A reader beside a writer only ever sees whole sets.
        let b = std::sync::Arc::new(LiveBoard::default());
        let w = {
            let b = b.clone();
            std::thread::spawn(move || {
                // As the loop writes: a burst of stores, then a pause (a
                // reader that only ever meets writes gives up, by design).
                for i in 0..4_000 {
                    b.publish(&l(f64::from(i)));
                    if i % 4 == 0 {
                        std::thread::yield_now();
                    }
                }
            })
        };
        let mut seen = 0;
        while !w.is_finished() {
            if let Some(r) = b.read() {
                assert_eq!(r.driver_bar - r.v_ref_mps, 100.0, "a torn read: {r:?}");
                assert_eq!(r.wheel_mps[3] - r.v_ref_mps, 4.0, "a torn read: {r:?}");
                seen += 1;
            }
        }
        w.join().unwrap();
        assert!(seen > 0);
    }

    #[test]
    fn rate_limiter_counts_suppressed() {
        let mut r = RateLimiter::new(1000);
        let k = InputId::Wheel(2);
        let f = Transition::Fault(FaultReason::Timeout);
        assert_eq!(r.allow(k, f, 0), Some(0));
        assert_eq!(r.allow(k, f, 10), None);
        assert_eq!(r.allow(k, f, 999), None);
        assert_eq!(
            r.allow(InputId::Driver, f, 999),
            Some(0),
            "other keys independent"
        );
        assert_eq!(r.allow(k, f, 1000), Some(2));
        assert_eq!(r.allow(k, f, 1500), None);
        // A compromise right after the first sample is logged.
        assert_eq!(r.allow(InputId::Ax, Transition::Acquired, 0), Some(0));
        let c = Transition::Fault(FaultReason::Compromised(
            crate::supervisor::Compromise::Flood,
        ));
        assert_eq!(r.allow(InputId::Ax, c, 10), Some(0));
        assert_eq!(r.allow(InputId::Ax, c, 20), None);
    }
}
