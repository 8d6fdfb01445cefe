//! Reloading a running daemon's configuration (what SIGHUP does), on the
//! in-memory bus: applied between two steps when no wheel intervenes, with
//! the commands' alive counter and cadence unbroken; refused while a wheel
//! intervenes; refused at once for settings only read at start.

use crate::support;

use absd::runtime::daemon::{needs_restart, ReloadError, ReloadOutcome};
use std::time::{Duration, Instant};
use support::*;

const R: f64 = 0.31;
const V: f64 = 20.0;
const FREE: f64 = V / R;
const LOCKED: f64 = 0.5 * V / R;

fn config(extra: &[(&str, &str)]) -> absd::config::Resolved {
    let mut o = vec![("loop.idle_timeout_periods", "5000")];
    o.extend_from_slice(extra);
    test_config(&o)
}

/// Steps until the reload is answered (it is taken at the next step).
fn outcome(h: &mut Harness, omega: [f64; 4], driver: f64) -> (ReloadOutcome, Vec<Command>) {
    let mut cmds = vec![];
    for _ in 0..5 {
        let out = h.step(omega.map(Some), Some(V), Some(driver));
        cmds.extend(out.command);
        if let Some(o) = h.run.as_mut().unwrap().reload_outcome() {
            return (o, cmds);
        }
    }
    panic!("no reload outcome within 5 steps");
}

/// Shuts down and counts the hand-back commands (each equal to the driver's demand).
fn handback_commands(h: &mut Harness, omega: [f64; 4], driver: f64) -> usize {
    h.run().shutdown_handle().shutdown();
    std::thread::sleep(Duration::from_millis(20));
    let mut n = 0;
    let t = Instant::now();
    while !h.run().finished() {
        assert!(t.elapsed() < Duration::from_secs(5), "hand-back ends");
        let c = h.next_ws_counter();
        h.port.send(wheel_speeds(omega.map(Some), c));
        std::thread::sleep(Duration::from_millis(2));
        for f in h.port.drain() {
            if f.raw_id() == 0x100 {
                let c = decode_command(&f);
                assert_eq!(c.bar, [driver; 4], "hand-back: the driver's demand");
                n += 1;
            }
        }
    }
    let _ = h.run.take().unwrap().join();
    n
}

#[test]
fn reload_applies_between_steps_when_no_wheel_intervenes() {
    let mut h = Harness::start(&config(&[]));
    let omega = [FREE; 4];
    let mut last = None;
    let mut check = |c: &Command, what: &str| {
        if let Some(p) = last {
            assert_eq!(c.counter, (p + 1) % 16, "{what}: alive counter continues");
        }
        last = Some(c.counter);
    };
    for k in 0..20 {
        let c = h.step(omega.map(Some), Some(V), Some(80.0)).command;
        check(&c.expect("a command every step"), &format!("step {k}"));
    }
    // The new configuration hands back for 3 periods instead of 10.
    let new = config(&[
        ("loop.shutdown_handback_periods", "3"),
        ("controller.k1", "250"),
    ]);
    h.run
        .as_mut()
        .unwrap()
        .request_reload(new)
        .expect("reloadable");
    let (o, cmds) = outcome(&mut h, omega, 80.0);
    assert!(matches!(o, ReloadOutcome::Applied { at_step: 20 }), "{o:?}");
    assert_eq!(cmds.len(), 1, "the reload step sent its command");
    for c in &cmds {
        check(c, "reload step");
    }
    for k in 0..20 {
        let c = h.step(omega.map(Some), Some(V), Some(80.0)).command;
        check(
            &c.expect("commands go on after the reload"),
            &format!("after reload, step {k}"),
        );
    }
    assert_eq!(h.run().config().config.loop_.shutdown_handback_periods, 3);
    assert_eq!(
        handback_commands(&mut h, omega, 80.0),
        3,
        "the new hand-back length"
    );
}

#[test]
fn reload_is_refused_while_a_wheel_intervenes() {
    let mut h = Harness::start(&config(&[]));
    let omega = [FREE, FREE, LOCKED, LOCKED];
    let mut abs = false;
    for _ in 0..30 {
        abs |= h
            .step(omega.map(Some), Some(V), Some(80.0))
            .command
            .unwrap()
            .abs[2];
    }
    assert!(abs, "the locked rear wheels are controlled");
    let new = config(&[("loop.shutdown_handback_periods", "3")]);
    h.run
        .as_mut()
        .unwrap()
        .request_reload(new)
        .expect("reloadable");
    let (o, cmds) = outcome(&mut h, omega, 80.0);
    match o {
        ReloadOutcome::Refused {
            intervening,
            shutting_down,
            ..
        } => {
            assert!(!shutting_down);
            assert_eq!(intervening, [false, false, true, true]);
        }
        o => panic!("expected a refusal, got {o:?}"),
    }
    assert!(cmds[0].abs[2], "control went on undisturbed");
    assert_eq!(h.run().config().config.loop_.shutdown_handback_periods, 10);
    assert_eq!(
        handback_commands(&mut h, omega, 80.0),
        10,
        "the old hand-back length"
    );
}

#[test]
fn settings_read_at_start_need_a_restart() {
    let old = config(&[]);
    for (key, value, what) in [
        ("can.iface", "vcan9", "[can]"),
        ("can.fd", "true", "[can]"),
        ("loop.trigger", "timer", "loop.trigger"),
        ("loop.period_ms", "2.0", "loop.period_ms"),
        ("realtime.mlockall", "false", "[realtime]"),
        ("telemetry.interval_s", "5.0", "[telemetry]"),
        ("inputs.ax.scale", "2.0", "[inputs]"),
        // the receive thread converts wheel speeds with the radius
        (
            "wheels.fl.radius_m",
            "0.3",
            "the decoding of the input messages (DBC layout, units, wheel radii)",
        ),
    ] {
        let new = config(&[(key, value)]);
        assert_eq!(needs_restart(&old, &new), Some(what), "{key} = {value}");
    }
    for (key, value) in [
        ("controller.k1", "250"),
        ("supervisor.recovery_samples", "5"),
        ("wheels.fl.torque_per_bar", "18.0"),
        ("loop.shutdown_handback_periods", "3"),
        ("loop.idle_timeout_periods", "100"),
        ("outputs.status.interval_ms", "20.0"),
    ] {
        let new = config(&[(key, value)]);
        assert_eq!(
            needs_restart(&old, &new),
            None,
            "{key} = {value} is reloadable"
        );
    }
    assert_eq!(needs_restart(&old, &config(&[])), None, "the same file");

    let mut h = Harness::start(&old);
    let e = h
        .run
        .as_mut()
        .unwrap()
        .request_reload(config(&[("can.iface", "vcan9")]))
        .unwrap_err();
    assert!(matches!(e, ReloadError::NeedsRestart("[can]")), "{e}");
    // Nothing was handed to the loop.
    h.step([Some(FREE); 4], Some(V), Some(80.0));
    assert!(h.run.as_mut().unwrap().reload_outcome().is_none());
}
