//! Safety supervisor: decides, per input and per step, whether a value may be
//! used. Plain state machines over f64 values and nanosecond times, no I/O, so
//! every degradation path is unit-testable and the loop stays allocation-free.
//!
//! Design decisions:
//! - An input starts `Unknown` and becomes usable on its first good sample:
//!   start-up is not a recovery (otherwise a daemon started before its peers
//!   would stay silent for N samples and the brakes would see a gap).
//! - After a fault (timeout or implausible sample) an input needs
//!   `recovery_samples` consecutive good samples before it is used again, so a
//!   flickering sensor cannot toggle control on and off every frame.
//! - Transitions are returned to the caller, which logs each one once (through
//!   a non-blocking channel); the supervisor itself never logs.
//! - A wheel-speed reading is judged by [`wheel_sensor`]: a tone-ring
//!   sensor's held values, pitch error and low-speed lag are never a fault;
//!   a fault is declared only on persisting evidence (signal, erratic, open,
//!   stuck, off the other wheels), and a single glitch costs one sample. A
//!   sample that follows a gap (rejected frames, or more than 2.5 cycles
//!   since the previous one) is only the reference for the next.
//! - The driver's demand is checked against the rates a master cylinder can
//!   produce, relative to the last *accepted* value (a forged jump must not
//!   become the reference), and against the pedal switch: pressure with the
//!   pedal released is not the driver's.
//! - Whether a message as a whole is still the legitimate sender's is
//!   [`integrity`]'s question; its verdict forces the monitors of every input
//!   of a compromised message into [`FaultReason::Compromised`].

pub mod integrity;
pub mod wheel_sensor;

pub use integrity::Compromise;
pub use wheel_sensor::{SensorFault, WheelSensor, WheelSensorSpec};

/// Why an input is not usable.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FaultReason {
    /// No sample within the timeout.
    Timeout,
    /// Out of range, SNA, or physically impossible change.
    Implausible,
    /// A wheel-speed sensor judged broken ([`wheel_sensor`]).
    Sensor(SensorFault),
    /// The message carrying the input is compromised (see [`integrity`]).
    Compromised(Compromise),
}

/// The state of one monitored input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputState {
    /// No good sample seen yet.
    Unknown,
    /// Usable.
    Ok,
    /// Not usable; `good` consecutive good samples seen since.
    Faulted { reason: FaultReason, good: u32 },
}

/// A change worth one log line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Transition {
    None,
    /// Became unusable.
    Fault(FaultReason),
    /// Usable again after a fault.
    Recovered,
    /// First good sample after start.
    Acquired,
}

/// What the loop saw of an input in this step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sample {
    /// No new sample since the last step.
    Nothing,
    /// A new sample that passed the checks.
    Good,
    /// A new sample that failed the checks.
    Bad,
    /// A new sample that is not used but shows the input alive: a wheel's
    /// first sample after a gap, the reference for the next
    /// (`wheel_sensor::Verdict::Hold`). It keeps the deadline (the sender
    /// did not fall silent) and counts for nothing else.
    Held,
}

/// Deadline monitoring and recovery counting for one input.
#[derive(Clone, Copy, Debug)]
pub struct InputMonitor {
    state: InputState,
    timeout_ns: u64,
    recovery: u32,
    last_good_ns: u64,
}

impl InputMonitor {
    /// A monitor with the given timeout and recovery count (>= 1).
    pub fn new(timeout_ns: u64, recovery_samples: u32) -> Self {
        InputMonitor {
            state: InputState::Unknown,
            timeout_ns,
            recovery: recovery_samples.max(1),
            last_good_ns: 0,
        }
    }

    /// Current state.
    pub fn state(&self) -> InputState {
        self.state
    }

    /// True when the latest value may be used.
    pub fn usable(&self) -> bool {
        self.state == InputState::Ok
    }

    /// Feeds this step's observation at time `now_ns`.
    pub fn update(&mut self, sample: Sample, now_ns: u64) -> Transition {
        self.update_at(sample, now_ns, now_ns)
    }

    /// Feeds this step's observation at `now_ns`, a new sample standing for
    /// time `sample_ns` (its arrival, <= `now_ns`): deadlines run from when a
    /// sample arrived, not from when the loop got to it.
    pub fn update_at(&mut self, sample: Sample, sample_ns: u64, now_ns: u64) -> Transition {
        self.update_read(sample, sample_ns, now_ns, now_ns)
    }

    /// As [`InputMonitor::update_at`], with the receive side's horizon
    /// `read_ns`: the frames that arrived before it have all been read (it
    /// is the arrival stamp of the newest frame read, of any message). A
    /// silence counts only as far as it is seen: up to `read_ns`, or, when
    /// the receive side is further behind (a starved thread with frames in
    /// its socket, or a bus with no traffic at all), up to one timeout
    /// before `now_ns`. So a timeout is declared after the configured
    /// silence where later frames show it, and after at most twice that
    /// where nothing does; never because the receive thread had not yet
    /// read a frame that came in time.
    pub fn update_read(
        &mut self,
        sample: Sample,
        sample_ns: u64,
        now_ns: u64,
        read_ns: u64,
    ) -> Transition {
        let sample_ns = sample_ns.min(now_ns);
        let now_ns = now_ns.min(read_ns.max(now_ns.saturating_sub(self.timeout_ns)));
        match (self.state, sample) {
            (InputState::Unknown, Sample::Good) => {
                self.last_good_ns = sample_ns;
                self.state = InputState::Ok;
                Transition::Acquired
            }
            (InputState::Unknown, _) => Transition::None,
            (InputState::Ok, Sample::Held) => {
                self.last_good_ns = self.last_good_ns.max(sample_ns);
                Transition::None
            }
            (InputState::Ok, Sample::Good) => {
                self.last_good_ns = self.last_good_ns.max(sample_ns);
                Transition::None
            }
            (InputState::Ok, Sample::Bad) => self.fault(FaultReason::Implausible),
            (InputState::Ok, Sample::Nothing) => {
                if now_ns.saturating_sub(self.last_good_ns) > self.timeout_ns {
                    self.fault(FaultReason::Timeout)
                } else {
                    Transition::None
                }
            }
            (InputState::Faulted { reason, good }, Sample::Good) => {
                self.last_good_ns = self.last_good_ns.max(sample_ns);
                if good + 1 >= self.recovery {
                    self.state = InputState::Ok;
                    Transition::Recovered
                } else {
                    self.state = InputState::Faulted {
                        reason,
                        good: good + 1,
                    };
                    Transition::None
                }
            }
            (InputState::Faulted { reason, .. }, Sample::Bad) => {
                self.state = InputState::Faulted { reason, good: 0 };
                Transition::None
            }
            (InputState::Faulted { reason, good }, Sample::Nothing | Sample::Held) => {
                // A gap longer than the timeout also breaks a recovery run.
                if good > 0 && now_ns.saturating_sub(self.last_good_ns) > self.timeout_ns {
                    self.state = InputState::Faulted { reason, good: 0 };
                }
                Transition::None
            }
        }
    }

    /// Forces a fault for `reason` (a compromised message); the transition
    /// is reported only when the reason changes, so it is logged once.
    pub fn force_fault(&mut self, reason: FaultReason) -> Transition {
        match self.state {
            InputState::Faulted { reason: r, .. } if r == reason => {
                self.state = InputState::Faulted { reason, good: 0 };
                Transition::None
            }
            _ => self.fault(reason),
        }
    }

    fn fault(&mut self, reason: FaultReason) -> Transition {
        self.state = InputState::Faulted { reason, good: 0 };
        Transition::Fault(reason)
    }
}

/// Bounds of the driver's demand.
#[derive(Clone, Copy, Debug)]
pub struct DriverBounds {
    pub max_bar: f64,
    /// Fastest rise and fall a master cylinder produces (bar/s).
    pub rise_bar_per_s: f64,
    pub fall_bar_per_s: f64,
    /// Largest pressure with the pedal switch released.
    pub pedal_released_max_bar: f64,
}

/// Plausibility of the driver's demand: range, master-cylinder rates against
/// the last accepted value, consistency with the pedal switch.
#[derive(Clone, Copy, Debug)]
pub struct DriverPlausibility {
    b: DriverBounds,
    last: Option<(f64, u64)>,
}

/// Quantisation and rounding allowance of a rate check (bar).
const DRIVER_RATE_SLACK_BAR: f64 = 1.0;

impl DriverPlausibility {
    pub fn new(b: DriverBounds) -> Self {
        DriverPlausibility { b, last: None }
    }

    /// Checks `bar` at `t_ns`; `pedal` is the switch when known and usable.
    pub fn check(&mut self, bar: f64, pedal: Option<bool>, t_ns: u64) -> Sample {
        if in_range(bar, 0.0, self.b.max_bar) == Sample::Bad {
            return Sample::Bad;
        }
        if pedal == Some(false) && bar > self.b.pedal_released_max_bar {
            return Sample::Bad;
        }
        if let Some((p0, t0)) = self.last {
            let dt = t_ns.saturating_sub(t0) as f64 * 1e-9;
            let d = bar - p0;
            if d > self.b.rise_bar_per_s * dt + DRIVER_RATE_SLACK_BAR
                || -d > self.b.fall_bar_per_s * dt + DRIVER_RATE_SLACK_BAR
            {
                return Sample::Bad;
            }
        }
        self.last = Some((bar, t_ns));
        Sample::Good
    }

    /// Forgets the reference (after a timeout or a compromise).
    pub fn reset(&mut self) {
        self.last = None;
    }
}

/// A value checked against a closed range; NaN (decoder rejection) is bad.
pub fn in_range(v: f64, lo: f64, hi: f64) -> Sample {
    if v.is_finite() && v >= lo && v <= hi {
        Sample::Good
    } else {
        Sample::Bad
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    const MS: u64 = 1_000_000;

    #[test]
    fn first_sample_acquires_then_timeout_faults() {
        let mut m = InputMonitor::new(5 * MS, 3);
        assert_eq!(m.update(Sample::Nothing, 0), Transition::None);
        assert!(!m.usable());
        assert_eq!(m.update(Sample::Good, MS), Transition::Acquired);
        assert!(m.usable());
        // 5 ms after the last good sample: still within the timeout (> is required).
        assert_eq!(m.update(Sample::Nothing, 6 * MS), Transition::None);
        assert_eq!(
            m.update(Sample::Nothing, 6 * MS + 1),
            Transition::Fault(FaultReason::Timeout)
        );
        assert!(!m.usable());
        assert_eq!(
            m.update(Sample::Nothing, 7 * MS),
            Transition::None,
            "fault logged once"
        );
    }

    #[test]
    fn a_silence_counts_only_as_far_as_the_receive_side_has_read() {
        let mut m = InputMonitor::new(5 * MS, 3);
        m.update(Sample::Good, 0);
        // 8 ms without a sample, but the receive side has read nothing newer
        // than 2 ms (a starved thread, the next frame maybe in its socket):
        // not a timeout yet; it is one at twice the timeout whatever it read.
        assert_eq!(
            m.update_read(Sample::Nothing, 0, 8 * MS, 2 * MS),
            Transition::None
        );
        assert_eq!(
            m.update_read(Sample::Nothing, 0, 10 * MS, 2 * MS),
            Transition::None
        );
        assert_eq!(
            m.update_read(Sample::Nothing, 0, 10 * MS + 1, 2 * MS),
            Transition::Fault(FaultReason::Timeout)
        );
        // A frame of another message read at 6 ms shows the silence: the
        // configured timeout applies.
        let mut m = InputMonitor::new(5 * MS, 3);
        m.update(Sample::Good, 0);
        assert_eq!(
            m.update_read(Sample::Nothing, 0, 7 * MS, 5 * MS),
            Transition::None
        );
        assert_eq!(
            m.update_read(Sample::Nothing, 0, 7 * MS, 6 * MS),
            Transition::Fault(FaultReason::Timeout)
        );
        // A horizon ahead of the loop's time changes nothing.
        let mut m = InputMonitor::new(5 * MS, 3);
        m.update(Sample::Good, 0);
        assert_eq!(
            m.update_read(Sample::Nothing, 0, 5 * MS, 50 * MS),
            Transition::None
        );
    }

    #[test]
    fn a_held_sample_keeps_the_deadline_and_counts_for_nothing_else() {
        let mut m = InputMonitor::new(5 * MS, 2);
        assert_eq!(m.update(Sample::Held, 0), Transition::None);
        assert!(!m.usable(), "a held sample does not acquire");
        m.update(Sample::Good, MS);
        assert_eq!(m.update(Sample::Held, 5 * MS), Transition::None);
        assert_eq!(
            m.update(Sample::Nothing, 10 * MS),
            Transition::None,
            "deadline from 5 ms"
        );
        m.update(Sample::Bad, 11 * MS);
        assert_eq!(m.update(Sample::Held, 12 * MS), Transition::None);
        assert_eq!(m.update(Sample::Held, 13 * MS), Transition::None);
        assert!(!m.usable(), "held samples do not recover a faulted input");
    }

    #[test]
    fn recovery_needs_consecutive_good_samples() {
        let mut m = InputMonitor::new(5 * MS, 3);
        m.update(Sample::Good, 0);
        assert_eq!(
            m.update(Sample::Bad, MS),
            Transition::Fault(FaultReason::Implausible)
        );
        assert_eq!(m.update(Sample::Good, 2 * MS), Transition::None);
        assert_eq!(m.update(Sample::Good, 3 * MS), Transition::None);
        assert_eq!(
            m.update(Sample::Bad, 4 * MS),
            Transition::None,
            "run broken"
        );
        assert_eq!(m.update(Sample::Good, 5 * MS), Transition::None);
        assert_eq!(m.update(Sample::Good, 6 * MS), Transition::None);
        assert!(!m.usable());
        assert_eq!(m.update(Sample::Good, 7 * MS), Transition::Recovered);
        assert!(m.usable());
    }

    #[test]
    fn driver_demand_rates_and_pedal() {
        let mut d = DriverPlausibility::new(DriverBounds {
            max_bar: 300.0,
            rise_bar_per_s: 3000.0,
            fall_bar_per_s: 5000.0,
            pedal_released_max_bar: 5.0,
        });
        let ms10 = 10 * MS;
        assert_eq!(d.check(0.0, Some(false), 0), Sample::Good);
        assert_eq!(d.check(30.0, Some(true), ms10), Sample::Good); // +30 bar in 10 ms
        assert_eq!(d.check(100.0, Some(true), 2 * ms10), Sample::Bad); // +70
                                                                       // The reference stays 30 bar at 10 ms: 100 bar is plausible 30 ms later.
        assert_eq!(d.check(100.0, Some(true), 4 * ms10), Sample::Good);
        assert_eq!(d.check(281.6, Some(true), 5 * ms10), Sample::Bad);
        assert_eq!(
            d.check(0.0, Some(true), 6 * ms10),
            Sample::Good,
            "-100 in 20 ms"
        );
        assert_eq!(d.check(4.0, Some(false), 7 * ms10), Sample::Good);
        assert_eq!(
            d.check(20.0, Some(false), 8 * ms10),
            Sample::Bad,
            "pedal released"
        );
        assert_eq!(d.check(f64::NAN, None, 9 * ms10), Sample::Bad);
        assert_eq!(d.check(301.0, None, 100 * ms10), Sample::Bad);
    }
}
