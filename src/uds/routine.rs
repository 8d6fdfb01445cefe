//! The per-wheel actuator test, RoutineControl (0x31) routine
//! [`RID_ACTUATOR_TEST`] (issue 19, item 3; docs/uds.md, "Actuator test"):
//! what the tester and the control loop exchange, and the conditions both
//! sides check.
//!
//! Why a cell of two atomic words: the request comes from the UDS thread,
//! and only the control loop may decide a wheel's command (it alone sees
//! this step's inputs, and it must not wait for a slower thread). So the
//! server writes a request word (a sequence number, start or stop, the
//! wheel) and the loop reads it once a step, runs the test as its own state
//! machine (`runtime::actuator_test`), checks the conditions on every step
//! and publishes a status word. Neither side locks or allocates; a request
//! that the loop has not taken yet is one whose sequence number the status
//! does not carry.
//!
//! The test is the one exception to "never more pressure than the driver":
//! at standstill, with the pedal released, it pulses one wheel's command to
//! the configured `[uds] actuator_test_bar` ([`PULSES`] times
//! [`PULSE_ON_NS`] on, [`PULSE_OFF_NS`] off; [`DURATION_NS`] in all, then it
//! ends on its own). The loop aborts it, and the command goes back to the
//! driver's at once, on any input that breaks a condition: a wheel or the
//! reference speed above [`STANDSTILL_MPS`], the pedal or the driver's
//! pressure, an input that is not usable, the bus, a hand-back, a stop from
//! the tester or the end of the tester's session.

use std::sync::atomic::{AtomicU32, Ordering};

/// The routine identifier (ISO 14229-1's systemSupplierSpecific range).
pub const RID_ACTUATOR_TEST: u16 = 0xF001;
/// Pulses of one test.
pub const PULSES: u8 = 3;
/// Each pulse's time at the test pressure (ns).
pub const PULSE_ON_NS: u64 = 250_000_000;
/// The time at zero after each pulse (ns).
pub const PULSE_OFF_NS: u64 = 250_000_000;
/// The whole test (ns): it completes after this.
pub const DURATION_NS: u64 = PULSES as u64 * (PULSE_ON_NS + PULSE_OFF_NS);
/// Standstill: every wheel's rim speed and the reference speed at most this
/// (m/s; a wheel-speed sensor's resolution, not a creeping car).
pub const STANDSTILL_MPS: f64 = 0.05;
/// The pedal counts as released below this driver's pressure (bar; the
/// core's own threshold for "braking").
pub const RELEASED_BAR: f64 = 0.5;
/// `[uds] actuator_test_bar`'s default and its bounds (bar).
pub const DEFAULT_TEST_BAR: u16 = 20;
pub const TEST_BAR_RANGE: (u16, u16) = (1, 100);

/// What the tester asks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Command {
    /// startRoutine on this wheel (0 FL, 1 FR, 2 RL, 3 RR).
    Start { wheel: u8 },
    /// stopRoutine.
    Stop,
    /// The tester's session ended (S3, a session change): stop.
    SessionEnded,
}

/// The test's state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum State {
    /// Never started in this run.
    Idle,
    Running,
    /// Ran all its pulses.
    Completed,
    Aborted(Abort),
}

/// Why the loop ended a test early (or did not start it).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Abort {
    /// The tester's stopRoutine.
    Stopped,
    /// The tester's session ended.
    SessionEnded,
    /// A wheel or the reference speed above [`STANDSTILL_MPS`].
    Moving,
    /// The pedal, or the driver's pressure at [`RELEASED_BAR`] or more.
    Driver,
    /// A wheel speed or the driver's demand is not usable.
    InputLost,
    /// The bus is down or the brakes are being handed back.
    NotControlling,
}

impl Abort {
    /// The byte in the results' status record.
    pub fn code(self) -> u8 {
        match self {
            Abort::Stopped => 1,
            Abort::SessionEnded => 2,
            Abort::Moving => 3,
            Abort::Driver => 4,
            Abort::InputLost => 5,
            Abort::NotControlling => 6,
        }
    }

    fn from_code(c: u8) -> Option<Abort> {
        Some(match c {
            1 => Abort::Stopped,
            2 => Abort::SessionEnded,
            3 => Abort::Moving,
            4 => Abort::Driver,
            5 => Abort::InputLost,
            6 => Abort::NotControlling,
            _ => return None,
        })
    }

    /// For the log.
    pub fn describe(self) -> &'static str {
        match self {
            Abort::Stopped => "stopped by the tester",
            Abort::SessionEnded => "the tester's session ended",
            Abort::Moving => "a wheel or the car is moving",
            Abort::Driver => "the driver brakes",
            Abort::InputLost => "a wheel speed or the driver's demand is not usable",
            Abort::NotControlling => "absd is not controlling (bus down or hand-back)",
        }
    }
}

impl State {
    /// The byte in the results' status record (ISO 14229-1 leaves it to
    /// the supplier: 0 idle, 1 running, 2 completed, 3 aborted).
    pub fn code(self) -> u8 {
        match self {
            State::Idle => 0,
            State::Running => 1,
            State::Completed => 2,
            State::Aborted(_) => 3,
        }
    }
}

/// What the loop publishes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Status {
    /// The sequence number of the last request the loop took.
    pub seq: u16,
    pub state: State,
    /// The wheel of the latest test.
    pub wheel: u8,
    /// Pulses begun so far.
    pub pulses: u8,
}

impl Status {
    pub const IDLE: Status = Status {
        seq: 0,
        state: State::Idle,
        wheel: 0,
        pulses: 0,
    };

    /// One word: seq, state, abort reason, wheel and pulses a byte or
    /// nibble each.
    pub fn to_word(self) -> u32 {
        let reason = match self.state {
            State::Aborted(a) => a.code(),
            _ => 0,
        };
        u32::from(self.seq) << 16
            | u32::from(self.state.code()) << 12
            | u32::from(reason & 0xF) << 8
            | u32::from(self.wheel & 0xF) << 4
            | u32::from(self.pulses & 0xF)
    }

    pub fn from_word(w: u32) -> Status {
        let state = match (w >> 12) & 0xF {
            1 => State::Running,
            2 => State::Completed,
            3 => State::Aborted(Abort::from_code(((w >> 8) & 0xF) as u8).unwrap_or(Abort::Stopped)),
            _ => State::Idle,
        };
        Status {
            seq: (w >> 16) as u16,
            state,
            wheel: ((w >> 4) & 0xF) as u8,
            pulses: (w & 0xF) as u8,
        }
    }
}

/// A request as the loop reads it: its sequence number and the command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Request {
    pub seq: u16,
    pub command: Command,
}

impl Request {
    /// The request word; 0 is "no request ever" (sequence numbers start at 1).
    pub fn to_word(self) -> u32 {
        let (c, w) = match self.command {
            Command::Start { wheel } => (1, wheel),
            Command::Stop => (2, 0),
            Command::SessionEnded => (3, 0),
        };
        u32::from(self.seq) << 16 | c << 8 | u32::from(w)
    }

    /// None for the word 0 or one no server writes.
    pub fn from_word(w: u32) -> Option<Request> {
        let seq = (w >> 16) as u16;
        let wheel = (w & 0xFF) as u8;
        let command = match (w >> 8) & 0xFF {
            1 if wheel < 4 => Command::Start { wheel },
            2 => Command::Stop,
            3 => Command::SessionEnded,
            _ => return None,
        };
        (seq != 0).then_some(Request { seq, command })
    }
}

/// The hand-over between the UDS thread (requests) and the loop (status).
#[derive(Debug, Default)]
pub struct Cell {
    request: AtomicU32,
    status: AtomicU32,
}

impl Cell {
    /// The tester's side: a new request; returns its sequence number. Only
    /// the UDS thread writes requests, so a load and a store suffice.
    pub fn request(&self, command: Command) -> u16 {
        let prev = Request::from_word(self.request.load(Ordering::Acquire)).map_or(0, |r| r.seq);
        let seq = prev.wrapping_add(1).max(1);
        self.request
            .store(Request { seq, command }.to_word(), Ordering::Release);
        seq
    }

    /// The loop's side: the latest request word (0: none).
    pub fn request_word(&self) -> u32 {
        self.request.load(Ordering::Acquire)
    }

    /// The loop's side: its status.
    pub fn publish(&self, status_word: u32) {
        self.status.store(status_word, Ordering::Release);
    }

    /// The tester's side: the loop's latest status, and whether the loop
    /// has taken the latest request (a start not taken yet counts as
    /// running).
    pub fn status(&self) -> (Status, bool) {
        let s = Status::from_word(self.status.load(Ordering::Acquire));
        let pending = Request::from_word(self.request.load(Ordering::Acquire))
            .is_some_and(|r| r.seq != s.seq);
        (s, !pending)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn words_round_trip() {
        for state in [
            State::Idle,
            State::Running,
            State::Completed,
            State::Aborted(Abort::Stopped),
            State::Aborted(Abort::SessionEnded),
            State::Aborted(Abort::Moving),
            State::Aborted(Abort::Driver),
            State::Aborted(Abort::InputLost),
            State::Aborted(Abort::NotControlling),
        ] {
            let s = Status {
                seq: 0xBEEF,
                state,
                wheel: 3,
                pulses: 2,
            };
            assert_eq!(Status::from_word(s.to_word()), s);
        }
        for command in [
            Command::Start { wheel: 0 },
            Command::Start { wheel: 3 },
            Command::Stop,
            Command::SessionEnded,
        ] {
            let r = Request { seq: 7, command };
            assert_eq!(Request::from_word(r.to_word()), Some(r));
        }
        assert_eq!(Request::from_word(0), None);
        // A wheel beyond RR is no request.
        assert_eq!(Request::from_word(1 << 16 | 1 << 8 | 4), None);
    }

    #[test]
    fn a_request_is_pending_until_the_loop_publishes_its_number() {
        let c = Cell::default();
        assert_eq!(c.status(), (Status::IDLE, true));
        let seq = c.request(Command::Start { wheel: 1 });
        assert_eq!(seq, 1);
        assert!(!c.status().1, "not taken yet");
        c.publish(
            Status {
                seq,
                state: State::Running,
                wheel: 1,
                pulses: 1,
            }
            .to_word(),
        );
        assert_eq!(c.status().0.state, State::Running);
        assert!(c.status().1);
        assert_eq!(c.request(Command::Stop), 2);
        assert!(!c.status().1);
    }
}
