//! The whole control path (receive thread, supervisor, controllers, command
//! and status encoding) against the in-memory bus, stepped like the lockstep
//! plant: expected step numbers follow from the timeouts (3 x 10 ms, 5 x 1 ms)
//! and the recovery count (10) of tests/e2e/absd-test.toml.

use crate::support;

use absd::control::{StepInput, WheelController};
use absd::estimate::{RefSpeedInput, ReferenceSpeed};
use absd::runtime::telemetry::{Event, InputId};
use absd::supervisor::{FaultReason, SensorFault, Transition};
use std::sync::atomic::Ordering::Relaxed;
use std::time::Duration;
use support::*;

const R: f64 = 0.31;
const V: f64 = 20.0;

fn free() -> f64 {
    V / R
}
fn locked() -> f64 {
    0.5 * V / R
}

fn events(h: &Harness) -> Vec<Event> {
    h.run().events.try_iter().collect()
}

#[test]
fn commands_are_min_of_controller_and_driver() {
    let r = frame_config();
    let mut h = Harness::start(&r);
    // An independent replica of the per-wheel computation, fed the values the
    // daemon decodes (the frames quantise to 0.01 rad/s, 0.002 m/s, 0.1 bar).
    let cfg = &r.config;
    let params = cfg.wheels.as_array();
    let mut ctrls: Vec<_> = params
        .iter()
        .map(|p| cfg.controller.build(p.params(), 0.001).unwrap())
        .collect();
    let mut est = ReferenceSpeed::new(&cfg.reference_speed);
    let driver = 80.0;
    let omega = [free(), free(), locked(), locked()];
    let q = |x: f64, lsb: f64| (x / lsb).round() * lsb;
    let mut last_counter = None;
    let mut intervened = [false; 4];
    for k in 0..60 {
        let out = h.step(omega.map(Some), Some(V), Some(driver));
        let cmd = out.command.expect("driver known: a command every step");
        // Alive counter +1 mod 16 per command.
        if let Some(c) = last_counter {
            assert_eq!(cmd.counter, (c + 1) % 16, "step {k}");
        }
        last_counter = Some(cmd.counter);
        let wheel_mps = std::array::from_fn(|i| Some(q(omega[i], 0.01) * params[i].radius_m));
        let v = est
            .update(&RefSpeedInput {
                wheel_mps,
                ax_mps2: Some(-5.0),
                ground_mps: Some(q(V, 0.002)),
                braking: true,
                dt_s: 0.001,
            })
            .v_mps;
        for i in 0..4 {
            let o = ctrls[i].step(&StepInput {
                omega_radps: q(omega[i], 0.01),
                v_ref_mps: v,
                driver_torque_nm: driver * params[i].torque_per_bar,
                dt_s: 0.001,
                load_ratio: 0.0,
                slip_ref_max: 0.0,
                held: false,
            });
            let expect = (o.torque_nm / params[i].torque_per_bar)
                .min(driver)
                .max(0.0);
            assert!(
                cmd.bar[i] <= driver + 1e-9,
                "step {k} wheel {i}: {} above driver",
                cmd.bar[i]
            );
            assert!(
                cmd.bar[i] <= expect + 1e-9 && cmd.bar[i] > expect - 0.1 - 1e-9,
                "step {k} wheel {i}: command {} vs min(controller, driver) {expect}",
                cmd.bar[i]
            );
            intervened[i] |= cmd.abs[i];
            assert_eq!(
                cmd.abs[i],
                cmd.bar[i] < driver,
                "flag iff below the driver, step {k} wheel {i}"
            );
        }
        // Free-rolling wheels (slip 0, below the 0.15 target) get the driver's pressure.
        assert_eq!(cmd.bar[0], driver);
        assert_eq!(cmd.bar[1], driver);
    }
    assert_eq!(
        intervened,
        [false, false, true, true],
        "the locked rear wheels are controlled"
    );
}

#[test]
fn status_every_tenth_step_four_pages_after_the_command() {
    let mut h = Harness::start(&frame_config());
    let mut status_counter = None;
    for k in 0..35u64 {
        let out = h.step([Some(free()); 4], Some(V), Some(50.0));
        if k % 10 == 0 {
            let pages: Vec<u8> = out.status.iter().map(|f| decode_status(f).0).collect();
            assert_eq!(pages, [0, 1, 2, 3], "step {k}");
            for f in &out.status {
                let c = absd_counter(f);
                if let Some(p) = status_counter {
                    assert_eq!(c, (p + 1) % 16, "status alive counts frames, not pages");
                }
                status_counter = Some(c);
            }
            let p0 = out.page0().unwrap();
            assert_eq!(p0.mode, 0, "STANDBY: all inputs fine, no intervention");
            assert_eq!(p0.flt_wss, [false; 4]);
        } else {
            assert!(out.status.is_empty(), "step {k}");
        }
    }
}

fn absd_counter(f: &absd::frame::Frame) -> u8 {
    use embedded_can::Frame as _;
    unpack(f.data(), 52, 4) as u8
}

#[test]
fn sna_wheel_gets_driver_pressure_and_fault_bit_others_keep_control() {
    let mut h = Harness::start(&frame_config());
    let driver = 100.0;
    let all_locked = [Some(locked()); 4];
    for _ in 0..10 {
        h.step(all_locked, Some(V), Some(driver));
    }
    // Steps 10..19: front-left SNA.
    for k in 10..20 {
        let out = h.step(
            [None, Some(locked()), Some(locked()), Some(locked())],
            Some(V),
            Some(driver),
        );
        let cmd = out.command.unwrap();
        assert_eq!(
            (cmd.bar[0], cmd.abs[0]),
            (driver, false),
            "step {k}: degraded wheel follows the driver"
        );
        assert!(
            cmd.abs[1] && cmd.abs[2] && cmd.abs[3],
            "step {k}: the others keep control"
        );
        if k == 10 {
            let p0 = out.page0().unwrap();
            assert_eq!(p0.flt_wss, [true, false, false, false]);
            assert_eq!(p0.wheel_state, [2, 1, 1, 1], "DEGRADED, CONTROLLING x3");
            assert_eq!(p0.mode, 2, "DEGRADED");
        }
    }
    // Good again from step 20: the 10th good sample (step 29) recovers the wheel.
    for k in 20..29 {
        let cmd = h.step(all_locked, Some(V), Some(driver)).command.unwrap();
        assert_eq!(
            (cmd.bar[0], cmd.abs[0]),
            (driver, false),
            "step {k}: still recovering"
        );
    }
    let mut back = false;
    for _ in 29..32 {
        back |= h
            .step(all_locked, Some(V), Some(driver))
            .command
            .unwrap()
            .abs[0];
    }
    assert!(back, "front-left controlled again after 10 good samples");
    let p0 = loop {
        let out = h.step(all_locked, Some(V), Some(driver));
        if let Some(p) = out.page0() {
            break p;
        }
    };
    assert_eq!(p0.flt_wss, [false; 4]);
    let ev = events(&h);
    let fl: Vec<_> = ev
        .iter()
        .filter_map(|e| match e {
            Event::Input {
                input: InputId::Wheel(0),
                transition,
                ..
            } => Some(*transition),
            _ => None,
        })
        .collect();
    assert_eq!(
        fl,
        [
            Transition::Acquired,
            Transition::Fault(FaultReason::Implausible),
            Transition::Recovered
        ],
        "each fault and recovery reported once"
    );
    assert!(
        h.run().counters.implausible.load(Relaxed) >= 10,
        "SNA samples counted"
    );
}

#[test]
fn a_wheel_acceleration_spike_costs_one_sample_and_repeated_ones_fault() {
    let mut h = Harness::start(&frame_config());
    for _ in 0..5 {
        h.step([Some(free()); 4], Some(V), Some(40.0));
    }
    // +30 rad/s in 1 ms on a 0.31 m wheel is 9300 m/s^2, far above the 2500 m/s^2 bound.
    let spike = [
        Some(free() + 30.0),
        Some(free()),
        Some(free()),
        Some(free()),
    ];
    let before = h.run().counters.implausible.load(Relaxed);
    h.step(spike, Some(V), Some(40.0));
    // The next sample is judged against the last accepted one: back to normal.
    h.step([Some(free()); 4], Some(V), Some(40.0));
    assert_eq!(h.run().counters.implausible.load(Relaxed) - before, 1);
    let p0 = loop {
        if let Some(p) = h.step([Some(free()); 4], Some(V), Some(40.0)).page0() {
            break p;
        }
    };
    assert_eq!(
        p0.flt_wss, [false; 4],
        "a single glitch is not a sensor fault"
    );
    assert!(p0.flt_rx_reject, "but it is a counted rejection");
    // Three spikes within the 100 ms window: an erratic sensor, faulted until
    // `recovery_samples` (10) good ones; the status in between says so.
    let mut flagged = false;
    for k in 0..40 {
        let w = if k % 4 == 0 && k < 12 {
            spike
        } else {
            [Some(free()); 4]
        };
        let out = h.step(w, Some(V), Some(40.0));
        flagged |= out
            .page0()
            .is_some_and(|p| p.flt_wss == [true, false, false, false]);
    }
    assert!(flagged, "FLT_WSS_FL reported while faulted");
    let erratic = events(&h).iter().any(|e| {
        matches!(
            e,
            Event::Input {
                input: InputId::Wheel(0),
                transition: Transition::Fault(FaultReason::Sensor(SensorFault::Erratic)),
                ..
            }
        )
    });
    assert!(erratic, "reported as an erratic sensor");
}

#[test]
fn lost_driver_demand_stops_commands_until_recovered() {
    let mut h = Harness::start(&frame_config());
    let mut first_missing = None;
    let mut first_back = None;
    for k in 0..170u64 {
        // Driver frames at steps 0, 10, 20, then none until step 60, then again.
        let driver = if !(30..60).contains(&k) {
            Some(60.0)
        } else {
            None
        };
        let out = h.step([Some(free()); 4], Some(V), driver);
        match (&out.command, first_missing, first_back) {
            (None, None, _) => first_missing = Some(k),
            (Some(_), Some(_), None) => first_back = Some(k),
            _ => {}
        }
        if k == 60 {
            let p0 = out.page0().unwrap();
            assert!(p0.flt_driver, "fault reported while commands are withheld");
            assert_eq!(p0.mode, 3, "PASSIVE");
        }
    }
    // Last good sample at 20 ms; timeout 30 ms; faulted at the first step with age > 30 ms.
    assert_eq!(first_missing, Some(51));
    // Samples again at 60, 70, ...: the 10th is at 150.
    assert_eq!(first_back, Some(150));
    let drv: Vec<_> = events(&h)
        .into_iter()
        .filter(|e| {
            matches!(
                e,
                Event::Input {
                    input: InputId::Driver,
                    ..
                }
            )
        })
        .collect();
    assert_eq!(drv.len(), 3, "acquired, timeout, recovered: {drv:?}");
}

#[test]
fn reference_speed_timeout_falls_back_to_estimate() {
    let mut h = Harness::start(&frame_config());
    let mut cmds = 0;
    for k in 0..45u64 {
        // VEHICLE_MOTION only at step 0.
        if k % 10 == 0 {
            h.send_slow(if k == 0 { Some(V) } else { None }, Some(70.0));
        }
        let c = h.next_ws_counter();
        h.port.send(wheel_speeds([Some(free()); 4], c));
        h.k += 1;
        h.wait_steps(k + 1);
        let out = h.collect();
        cmds += usize::from(out.command.is_some());
        if k == 30 {
            assert!(
                !out.page0().unwrap().flt_ref,
                "30 ms old: still within the timeout"
            );
        }
        if k == 40 {
            let p0 = out.page0().unwrap();
            assert!(p0.flt_ref);
            assert_eq!(p0.mode, 2, "DEGRADED");
        }
    }
    assert_eq!(cmds, 45, "control continues on the wheel-speed estimate");
}

#[test]
fn crc_and_counter_errors_are_rejected_and_counted() {
    let r = frame_config();
    let drv_slot = r
        .plan
        .slots
        .iter()
        .position(|s| s.name == "DRIVER_BRAKE")
        .unwrap();
    let mut h = Harness::start(&r);
    for _ in 0..5 {
        h.step([Some(free()); 4], Some(V), Some(90.0));
    }
    // A DRIVER_BRAKE claiming 0 bar with a broken CRC, and one repeating the last counter.
    h.port.send(corrupt(driver_brake(0.0, false, 1), 3));
    h.port.send(driver_brake(0.0, false, 0));
    let mut status = vec![];
    for k in 5..25 {
        let out = h.step([Some(free()); 4], Some(V), Some(90.0));
        // The frame that repeats the counter had a valid CRC: the demand it
        // carries may be the driver's, so no command goes out until the
        // sender's next frame (step 10; `Core::doubt_driver`). The frame
        // with the broken CRC alone would change nothing.
        let cmd = out.command.map(|c| c.bar);
        if k < 10 {
            assert_eq!(cmd, None, "step {k}: withheld after the counter break");
        } else {
            assert_eq!(cmd, Some([90.0; 4]), "step {k}: the sender's demand");
        }
        status.extend(out.page0());
    }
    let c = &h.run().counters.slots[drv_slot];
    assert_eq!(c.rejected_crc.load(Relaxed), 1);
    assert_eq!(c.rejected_counter.load(Relaxed), 1);
    // Status at step 10 reports the rejections; at step 20 the flag is clear again
    // (it means "since the last status"), the counter stays.
    assert_eq!(status.len(), 2);
    assert!(status[0].flt_rx_reject);
    assert_eq!(status[0].cnt_rx_rejected, 2);
    assert!(!status[1].flt_rx_reject);
    assert_eq!(status[1].cnt_rx_rejected, 2);
    // Three corrupted frames that use up counters 3, 4, 5 (the harness sent 1 and 2 at
    // steps 10 and 20), then counter 6 from the harness at step 30: the gap is the
    // three CRC rejections, so 6 is accepted and nothing more is counted.
    for c in 3..6 {
        h.port.send(corrupt(driver_brake(0.0, false, c), 5));
    }
    h.db_counter = 6;
    for _ in 25..35 {
        assert!(h
            .step([Some(free()); 4], Some(V), Some(90.0))
            .command
            .is_some());
    }
    let c = &h.run().counters.slots[drv_slot];
    assert_eq!(c.rejected_crc.load(Relaxed), 4);
    assert_eq!(
        c.rejected_counter.load(Relaxed),
        1,
        "no counter rejection for the CRC gap"
    );
    assert_eq!(
        c.received.load(Relaxed),
        9,
        "frames at 0, 10, 20, 30 and five bad ones"
    );
}

#[test]
fn shutdown_hands_back_to_the_driver_then_exits() {
    let mut h = Harness::start(&frame_config());
    let mut abs_seen = false;
    for _ in 0..25 {
        abs_seen |= h
            .step([Some(locked()); 4], Some(V), Some(120.0))
            .command
            .unwrap()
            .abs
            .iter()
            .any(|&a| a);
    }
    assert!(abs_seen, "ABS was intervening before shutdown");
    let handle = h.run().shutdown_handle();
    handle.shutdown();
    // The loop is parked waiting for a frame; give it a moment to see the flag.
    std::thread::sleep(Duration::from_millis(20));
    let mut shutdown_status = false;
    for k in 0..10 {
        let out = h.step([Some(locked()); 4], Some(V), Some(120.0));
        let cmd = out
            .command
            .unwrap_or_else(|| panic!("hand-back step {k} sends a command"));
        assert_eq!(cmd.bar, [120.0; 4], "hand-back step {k}: driver's demand");
        assert_eq!(cmd.abs, [false; 4]);
        if let Some(p0) = out.page0() {
            assert!(p0.flt_shutdown);
            assert_eq!(p0.mode, 3);
            shutdown_status = true;
        }
    }
    assert!(shutdown_status);
    let t = std::time::Instant::now();
    while !h.run().finished() {
        assert!(
            t.elapsed() < Duration::from_secs(2),
            "loop ends after the hand-back"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    h.port.send(wheel_speeds([Some(locked()); 4], 0));
    std::thread::sleep(Duration::from_millis(20));
    assert!(
        h.port.drain().is_empty(),
        "nothing sent after the hand-back"
    );
    assert!(events(&h).contains(&Event::ShutdownStarted));
    let _ = h.run.take().unwrap().join();
}

#[test]
fn interface_down_stops_sending_and_reopens() {
    let r = test_config(&[
        ("loop.idle_timeout_periods", "20"),
        ("can.reopen_backoff_min_ms", "10"),
        ("can.reopen_backoff_max_ms", "20"),
    ]);
    let mut h = Harness::start(&r);
    for _ in 0..20 {
        assert!(h
            .step([Some(free()); 4], Some(V), Some(30.0))
            .command
            .is_some());
    }
    h.port.set_down(true);
    let t = std::time::Instant::now();
    while h.run().counters.bus_up.load(Relaxed) {
        assert!(
            t.elapsed() < Duration::from_secs(2),
            "receive thread notices the loss"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    // Idle steps while down: nothing reaches the bus.
    std::thread::sleep(Duration::from_millis(100));
    assert!(h.port.drain().is_empty());
    assert!(
        h.run().counters.tx_errors.load(Relaxed) >= 1,
        "idle steps tried and counted the failure"
    );
    h.port.set_down(false);
    while h.port.opens() < 2 {
        assert!(
            t.elapsed() < Duration::from_secs(3),
            "reopened with backoff"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    std::thread::sleep(Duration::from_millis(5));
    let n = h.run().steps();
    h.wait_steps(n);
    let mut bus_flag = false;
    let mut back = None;
    for k in 0..150 {
        let out = h.step([Some(free()); 4], Some(V), Some(30.0));
        bus_flag |= out.page0().is_some_and(|p| p.flt_bus);
        if out.command.is_some() && back.is_none() {
            back = Some(k);
        }
    }
    assert!(
        bus_flag,
        "the bus fault is reported once status can be sent again"
    );
    assert!(
        back.is_some(),
        "commands resume after the driver demand recovers"
    );
    let ev = events(&h);
    assert!(ev.contains(&Event::BusDown) && ev.iter().any(|e| matches!(e, Event::BusUp { .. })));
}

/// MU_EST_* of status page 2, decoded by hand (12 bits at 4, 16, 28, 40; 0.001).
fn mu_page(out: &StepFrames) -> Option<[f64; 4]> {
    use embedded_can::Frame as _;
    out.status
        .iter()
        .find(|f| decode_status(f).0 == 2)
        .map(|f| {
            let d = f.data();
            [4, 16, 28, 40].map(|b| unpack(d, b, 12) as f64 * 0.001)
        })
}

#[test]
fn mu_estimate_is_referred_to_the_dynamic_load() {
    // The same run with and without [vehicle]: the harness sends ax = -5 m/s^2, so
    // 1230 kg * 5 * 0.55 m / 2.6 m / 2 = 650.5 N moves to each front wheel from each rear one.
    let run = |with_vehicle: bool| {
        let mut r = frame_config();
        if let Some(v) = r.config.vehicle.as_mut() {
            // The harness's deceleration is not its brakes' (a constant -5
            // m/s^2): the gain learnt from it would scale the estimate.
            v.learn_brake_gain = Some(false);
        }
        if !with_vehicle {
            r.config.vehicle = None;
        }
        let mut h = Harness::start(&r);
        let mut last = None;
        for _ in 0..41 {
            // Slip 0.1, below the 0.15 target: the wheels get the driver's 30 bar,
            // and the estimate is that torque over r * Fz (about 0.5 front, 0.45 rear).
            let out = h.step([Some(0.9 * V / R); 4], Some(V), Some(30.0));
            last = mu_page(&out).or(last);
        }
        last.unwrap()
    };
    let (dynamic, nominal) = (run(true), run(false));
    let shift = 1230.0 * 5.0 * 0.55 / 2.6 / 2.0;
    for k in 0..4 {
        let fz0 = if k < 2 { 3480.0 } else { 2552.0 };
        let fz = if k < 2 { fz0 + shift } else { fz0 - shift };
        let want = nominal[k] * fz0 / fz;
        assert!(
            nominal[k] > 0.05,
            "wheel {k}: the controller estimates some friction"
        );
        assert!(
            (dynamic[k] - want).abs() <= 0.0015,
            "wheel {k}: {} vs {want}",
            dynamic[k]
        );
    }
}
