//! The actuator test (RoutineControl 0xF001) as the control loop runs it:
//! a plain state machine that `core` steps once a period with the tester's
//! request word (`uds::routine::Cell`) and this step's conditions, and that
//! says which wheel gets which pressure while it runs.
//!
//! Why in the loop and not in the UDS thread: the test's pressure is the
//! one command above the driver's that absd ever sends, so the conditions
//! it needs (standstill, pedal released, inputs usable, absd controlling)
//! are checked on the very inputs of the step that sends it, every step.
//! The UDS server checks them too, on the loop's published values, so that
//! a tester hears "conditions not correct" at once; the loop's check is the
//! one the brakes rely on. Time is the step's time (`now_ns`), so a frame
//! mode run counts the pulses in steps. No allocation, no I/O.

use crate::uds::routine::{
    Abort, Command, Request, State, Status, DURATION_NS, PULSE_OFF_NS, PULSE_ON_NS,
};

/// This step's conditions, as the core judged its inputs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Conditions {
    /// The bus is up and no hand-back runs.
    pub controlling: bool,
    /// All four wheel speeds and the driver's demand are usable.
    pub inputs_usable: bool,
    /// Every wheel and the reference speed at standstill.
    pub standstill: bool,
    /// Neither the pedal nor the driver's pressure.
    pub released: bool,
}

impl Conditions {
    /// The first condition that does not hold, in that order.
    fn broken(self) -> Option<Abort> {
        if !self.controlling {
            Some(Abort::NotControlling)
        } else if !self.inputs_usable {
            Some(Abort::InputLost)
        } else if !self.standstill {
            Some(Abort::Moving)
        } else if !self.released {
            Some(Abort::Driver)
        } else {
            None
        }
    }
}

/// The test's state in the loop.
#[derive(Clone, Copy, Debug)]
pub struct ActuatorTest {
    status: Status,
    started_ns: u64,
    test_bar: f64,
}

impl ActuatorTest {
    /// A test that pulses to `test_bar` (`[uds] actuator_test_bar`).
    pub fn new(test_bar: f64) -> ActuatorTest {
        ActuatorTest {
            status: Status::IDLE,
            started_ns: 0,
            test_bar,
        }
    }

    /// The status to publish.
    pub fn status(&self) -> Status {
        self.status
    }

    /// Keeps a reloaded core's test where the old one was (a new core
    /// must not take the last request again as a new one).
    pub fn continue_from(&mut self, old: &ActuatorTest) {
        self.status = old.status;
        self.started_ns = old.started_ns;
    }

    /// One step: takes a new request from `request_word`, then, while the
    /// test runs, checks `cond` and the time. Returns the tested wheel and
    /// its pressure (bar) for this step, `None` when no test runs.
    pub fn step(
        &mut self,
        request_word: u32,
        now_ns: u64,
        cond: Conditions,
    ) -> Option<(usize, f64)> {
        let running = self.status.state == State::Running;
        if let Some(r) = Request::from_word(request_word).filter(|r| r.seq != self.status.seq) {
            self.status.seq = r.seq;
            match r.command {
                // A start while one runs is the server's 0x24; here it is
                // not a second test.
                Command::Start { wheel } if !running => {
                    self.status.state = State::Running;
                    self.status.wheel = wheel;
                    self.status.pulses = 0;
                    self.started_ns = now_ns;
                }
                Command::Stop if running => self.status.state = State::Aborted(Abort::Stopped),
                Command::SessionEnded if running => {
                    self.status.state = State::Aborted(Abort::SessionEnded)
                }
                _ => {}
            }
        }
        if self.status.state != State::Running {
            return None;
        }
        if let Some(a) = cond.broken() {
            self.status.state = State::Aborted(a);
            return None;
        }
        let t = now_ns.saturating_sub(self.started_ns);
        if t >= DURATION_NS {
            self.status.state = State::Completed;
            return None;
        }
        let cycle = PULSE_ON_NS + PULSE_OFF_NS;
        self.status.pulses = (t / cycle + 1) as u8;
        let bar = if t % cycle < PULSE_ON_NS {
            self.test_bar
        } else {
            0.0
        };
        Some((usize::from(self.status.wheel), bar))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::uds::routine::{Cell, PULSES};

    const OK: Conditions = Conditions {
        controlling: true,
        inputs_usable: true,
        standstill: true,
        released: true,
    };
    const MS: u64 = 1_000_000;

    /// Steps the test at 1 kHz from `from_ms` to `to_ms` (exclusive) and
    /// returns what it commanded each step.
    fn run(
        t: &mut ActuatorTest,
        cell: &Cell,
        from_ms: u64,
        to_ms: u64,
        cond: impl Fn(u64) -> Conditions,
    ) -> Vec<Option<(usize, f64)>> {
        (from_ms..to_ms)
            .map(|ms| {
                let out = t.step(cell.request_word(), ms * MS, cond(ms));
                cell.publish(t.status().to_word());
                out
            })
            .collect()
    }

    #[test]
    fn a_test_pulses_one_wheel_three_times_then_completes() {
        let cell = Cell::default();
        let mut t = ActuatorTest::new(20.0);
        assert!(run(&mut t, &cell, 0, 10, |_| OK)
            .iter()
            .all(Option::is_none));
        cell.request(Command::Start { wheel: 2 });
        let out = run(&mut t, &cell, 10, 1600, |_| OK);
        let on: Vec<u64> = (0..out.len() as u64)
            .filter(|&i| out[i as usize] == Some((2, 20.0)))
            .collect();
        let zero = out.iter().filter(|o| **o == Some((2, 0.0))).count();
        assert_eq!(
            on.len() as u64,
            u64::from(PULSES) * 250,
            "3 pulses of 250 ms"
        );
        assert_eq!(zero as u64, u64::from(PULSES) * 250);
        assert_eq!(
            (on[0], on[249], on[250]),
            (0, 249, 500),
            "on 250 ms, off 250 ms"
        );
        assert!(out[1500..].iter().all(Option::is_none), "ends after 1.5 s");
        let s = cell.status().0;
        assert_eq!((s.state, s.wheel, s.pulses), (State::Completed, 2, PULSES));
        // The completed request is not taken again.
        assert!(run(&mut t, &cell, 1600, 1700, |_| OK)
            .iter()
            .all(Option::is_none));
    }

    #[test]
    fn each_broken_condition_aborts_at_once_and_the_command_goes_back() {
        let cases = [
            (
                Conditions {
                    released: false,
                    ..OK
                },
                Abort::Driver,
            ),
            (
                Conditions {
                    standstill: false,
                    ..OK
                },
                Abort::Moving,
            ),
            (
                Conditions {
                    inputs_usable: false,
                    ..OK
                },
                Abort::InputLost,
            ),
            (
                Conditions {
                    controlling: false,
                    ..OK
                },
                Abort::NotControlling,
            ),
        ];
        for (bad, why) in cases {
            let cell = Cell::default();
            let mut t = ActuatorTest::new(20.0);
            cell.request(Command::Start { wheel: 0 });
            let out = run(&mut t, &cell, 0, 400, |ms| if ms >= 100 { bad } else { OK });
            assert!(out[..100].iter().all(|o| o.is_some()), "{why:?}");
            assert!(out[100..].iter().all(Option::is_none), "{why:?}");
            assert_eq!(cell.status().0.state, State::Aborted(why));
            // A broken condition at the start: aborted in its first step.
            cell.request(Command::Start { wheel: 1 });
            assert!(run(&mut t, &cell, 400, 401, |_| bad)[0].is_none());
            assert_eq!(cell.status().0.state, State::Aborted(why));
        }
    }

    #[test]
    fn stop_and_session_end_abort_and_a_second_start_is_not_a_second_test() {
        let cell = Cell::default();
        let mut t = ActuatorTest::new(20.0);
        cell.request(Command::Start { wheel: 3 });
        run(&mut t, &cell, 0, 100, |_| OK);
        cell.request(Command::Start { wheel: 0 });
        let out = run(&mut t, &cell, 100, 200, |_| OK);
        assert!(out.iter().all(|o| o.is_some_and(|(w, _)| w == 3)));
        assert_eq!(cell.status().0.pulses, 1, "the first test goes on");
        cell.request(Command::Stop);
        assert!(run(&mut t, &cell, 200, 210, |_| OK)
            .iter()
            .all(Option::is_none));
        assert_eq!(cell.status().0.state, State::Aborted(Abort::Stopped));
        cell.request(Command::Start { wheel: 1 });
        run(&mut t, &cell, 210, 220, |_| OK);
        cell.request(Command::SessionEnded);
        assert!(run(&mut t, &cell, 220, 230, |_| OK)
            .iter()
            .all(Option::is_none));
        assert_eq!(cell.status().0.state, State::Aborted(Abort::SessionEnded));
        // A stop when nothing runs changes nothing but the number taken.
        cell.request(Command::Stop);
        run(&mut t, &cell, 230, 231, |_| OK);
        assert_eq!(cell.status(), (t.status(), true));
        assert_eq!(t.status().state, State::Aborted(Abort::SessionEnded));
    }
}
