//! The UDS actuator test (RoutineControl 0xF001) through the whole daemon on
//! the in-memory bus, stepped like the lockstep plant: what the command
//! frames carry while a test runs, that it ends on its own after three
//! pulses, that each broken condition (the driver's pedal, a moving wheel, a
//! stop) gives the wheel back to the driver in the step that sees it, and
//! that a reload does not start a finished test again. The request is
//! written where the UDS server writes it (`Counters::routine`); the server's
//! own checks are `uds::server`'s unit tests, the udsoncan session is
//! tests/uds/test_uds_daemon.py.

use crate::support;

use absd::runtime::telemetry::Event;
use absd::uds::routine::{Abort, Command as Routine, State, DEFAULT_TEST_BAR};
use support::*;

const STILL: [Option<f64>; 4] = [Some(0.0); 4];

fn config() -> absd::config::Resolved {
    test_config(&[("loop.idle_timeout_periods", "5000")])
}

/// `n` lockstep steps at standstill with this driver's pressure; the commands.
fn steps(h: &mut Harness, n: usize, omega: [Option<f64>; 4], driver: f64) -> Vec<Command> {
    (0..n)
        .map(|_| {
            h.step(omega, Some(0.0), Some(driver))
                .command
                .expect("a command every step")
        })
        .collect()
}

fn state(h: &Harness) -> State {
    h.run().counters.routine.status().0.state
}

fn test_events(h: &Harness) -> Vec<State> {
    h.run()
        .events
        .try_iter()
        .filter_map(|e| match e {
            Event::ActuatorTest(s) => Some(s.state),
            _ => None,
        })
        .collect()
}

#[test]
fn a_test_pulses_one_wheel_and_nothing_else_then_ends() {
    let mut h = Harness::start(&config());
    let before = steps(&mut h, 50, STILL, 0.0);
    assert!(before
        .iter()
        .all(|c| c.bar == [0.0; 4] && c.abs == [false; 4]));
    h.run()
        .counters
        .routine
        .request(Routine::Start { wheel: 1 });
    let cmds = steps(&mut h, 1600, STILL, 0.0);
    let bar = f64::from(DEFAULT_TEST_BAR);
    let on: Vec<usize> = (0..cmds.len()).filter(|&i| cmds[i].bar[1] == bar).collect();
    assert_eq!(on.len(), 750, "three pulses of 250 steps (1 ms each)");
    // One step's lag at most between the request and the first pulse (the
    // loop reads the request as the step starts).
    assert!(on[0] <= 1, "first pulse at step {}", on[0]);
    assert_eq!(on[249] - on[0], 249);
    assert_eq!(on[250] - on[0], 500, "250 ms off between pulses");
    assert_eq!(on[749] - on[0], 1249);
    let end = on[0] + 1500;
    for (i, c) in cmds.iter().enumerate() {
        let testing = (on[0]..end).contains(&i);
        assert!(
            c.bar[1] == bar || c.bar[1] == 0.0,
            "step {i}: FR {}",
            c.bar[1]
        );
        assert_eq!(c.abs, [false, testing, false, false], "step {i}");
        assert_eq!(
            [c.bar[0], c.bar[2], c.bar[3]],
            [0.0; 3],
            "step {i}: only FR"
        );
    }
    assert_eq!(state(&h), State::Completed);
    assert_eq!(h.run().counters.routine.status().0.pulses, 3);
    assert_eq!(test_events(&h), [State::Running, State::Completed]);
    // A reload between tests: the finished request is not taken again.
    h.run.as_mut().unwrap().request_reload(config()).unwrap();
    let after = steps(&mut h, 300, STILL, 0.0);
    assert!(h.run.as_mut().unwrap().reload_outcome().is_some());
    assert!(after
        .iter()
        .all(|c| c.bar == [0.0; 4] && c.abs == [false; 4]));
    assert_eq!(state(&h), State::Completed);
}

#[test]
fn the_pedal_a_moving_wheel_and_a_stop_each_end_the_test_in_the_step_that_sees_them() {
    let mut h = Harness::start(&config());
    steps(&mut h, 50, STILL, 0.0);
    let bar = f64::from(DEFAULT_TEST_BAR);

    // The driver brakes (10 bar) mid-pulse: the step that reads the
    // pressure commands the driver's, with no flag.
    h.run()
        .counters
        .routine
        .request(Routine::Start { wheel: 2 });
    let pulse = steps(&mut h, 100, STILL, 0.0);
    assert!(pulse[5..].iter().all(|c| c.bar[2] == bar && c.abs[2]));
    // The slow frames (the driver's pressure) go out every 10th step, first.
    while !h.k.is_multiple_of(10) {
        steps(&mut h, 1, STILL, 0.0);
    }
    let c = steps(&mut h, 1, STILL, 10.0)[0];
    assert!(c.bar[2] <= 10.0 && !c.abs[2], "RL {} {:?}", c.bar[2], c.abs);
    assert_eq!(state(&h), State::Aborted(Abort::Driver));
    steps(&mut h, 20, STILL, 0.0);

    // A wheel turns (0.3 m/s at 1 rad/s): aborted in that step.
    h.run()
        .counters
        .routine
        .request(Routine::Start { wheel: 0 });
    steps(&mut h, 20, STILL, 0.0);
    let moving = [Some(1.0), Some(0.0), Some(0.0), Some(0.0)];
    let c = steps(&mut h, 1, moving, 0.0)[0];
    assert_eq!((c.bar[0], c.abs[0]), (0.0, false));
    assert_eq!(state(&h), State::Aborted(Abort::Moving));
    steps(&mut h, 20, STILL, 0.0);

    // The tester's stop.
    h.run()
        .counters
        .routine
        .request(Routine::Start { wheel: 3 });
    assert!(steps(&mut h, 20, STILL, 0.0)[5..]
        .iter()
        .all(|c| c.bar[3] == bar));
    h.run().counters.routine.request(Routine::Stop);
    let c = steps(&mut h, 1, STILL, 0.0)[0];
    assert_eq!((c.bar[3], c.abs[3]), (0.0, false));
    assert_eq!(state(&h), State::Aborted(Abort::Stopped));
    // A start while a wheel turns: aborted in its first step, and logged.
    h.run()
        .counters
        .routine
        .request(Routine::Start { wheel: 1 });
    let c = steps(&mut h, 1, moving, 0.0)[0];
    assert_eq!((c.bar[1], c.abs[1]), (0.0, false));
    assert_eq!(state(&h), State::Aborted(Abort::Moving));
    let ev = test_events(&h);
    assert_eq!(
        ev,
        [
            State::Running,
            State::Aborted(Abort::Driver),
            State::Running,
            State::Aborted(Abort::Moving),
            State::Running,
            State::Aborted(Abort::Stopped),
            State::Aborted(Abort::Moving),
        ]
    );
}
