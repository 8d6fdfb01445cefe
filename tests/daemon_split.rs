//! Wheel speeds split over two frames (front and rear, as in Volvo's DBC),
//! in km/h with one unit left blank in the DBC, configured through
//! environment overrides on top of the e2e test config.

use crate::support;

use absd::frame::{make_id, Frame};
use support::*;

const R: f64 = 0.31;
const V: f64 = 20.0;

fn kmh_frame(id: u32, left_radps: f64, right_radps: f64) -> Frame {
    let mut d = [0u8; 8];
    // omega * r is m/s; x 3.6 is km/h; 0.01 km/h per bit.
    pack(&mut d, 0, 16, (left_radps * R * 3.6 / 0.01).round() as u64);
    pack(
        &mut d,
        16,
        16,
        (right_radps * R * 3.6 / 0.01).round() as u64,
    );
    Frame::data_frame(make_id(id, false).unwrap(), &d).unwrap()
}

fn split_config() -> absd::config::Resolved {
    let dbc = root().join("tests/daemon_split.dbc").display().to_string();
    let abs = root().join("dbc/abs.dbc").display().to_string();
    let r = test_config(&[
        ("dbc.path", &dbc),
        ("dbc.extra", &abs),
        ("inputs.wheel_speed.fl.message", "WHEELS_FRONT"),
        ("inputs.wheel_speed.fl.signal", "FRONT_LEFT"),
        ("inputs.wheel_speed.fr.message", "WHEELS_FRONT"),
        ("inputs.wheel_speed.fr.signal", "FRONT_RIGHT"),
        ("inputs.wheel_speed.rl.message", "WHEELS_REAR"),
        ("inputs.wheel_speed.rl.signal", "REAR_LEFT"),
        ("inputs.wheel_speed.rl.unit", "km/h"),
        ("inputs.wheel_speed.rl.cycle_ms", "1"),
        ("inputs.wheel_speed.rr.message", "WHEELS_REAR"),
        ("inputs.wheel_speed.rr.signal", "REAR_RIGHT"),
        ("inputs.wheel_speed.rr.unit", "km/h"),
        ("inputs.wheel_speed.rr.cycle_ms", "1"),
        ("loop.trigger_message", "WHEELS_FRONT"),
        ("loop.idle_timeout_periods", "5000"),
        // One front wheel free, the other at 50 % slip is split friction to
        // the yaw-moment limit, which would hold the free wheel down too;
        // these tests are about decoding, so the four laws act alone.
        ("yaw_control.enabled", "false"),
    ]);
    assert_eq!(
        r.plan
            .slots
            .iter()
            .map(|s| s.name.as_str())
            .collect::<Vec<_>>()
            .len(),
        4
    );
    r
}

#[test]
fn rear_frame_lost_degrades_rear_wheels_only() {
    let r = split_config();
    let mut h = Harness::start(&r);
    let locked = 0.5 * V / R;
    let driver = 100.0;
    let mut rear_degraded_from = None;
    for k in 0..40u64 {
        if k % 10 == 0 {
            h.send_slow(Some(V), Some(driver));
        }
        if k < 20 {
            h.port.send(kmh_frame(0x0A2, locked, locked));
        }
        h.port.send(kmh_frame(0x0A1, locked, locked));
        h.k += 1;
        h.wait_steps(k + 1);
        let out = h.collect();
        let cmd = out.command.expect("driver known");
        assert!(
            cmd.abs[0] && cmd.abs[1] || k < 3,
            "step {k}: front wheels keep control"
        );
        if cmd.bar[2] == driver && !cmd.abs[2] && k >= 20 && rear_degraded_from.is_none() {
            rear_degraded_from = Some(k);
        }
        if k == 30 {
            let p0 = out.page0().unwrap();
            assert_eq!(p0.flt_wss, [false, false, true, true]);
        }
        if (3..20).contains(&k) {
            assert!(
                cmd.abs[2] && cmd.abs[3],
                "step {k}: rear controlled while its frame arrives"
            );
        }
    }
    // Last rear sample at step 19 (19 ms); timeout 5 x 1 ms: first step with age > 5 ms is 25.
    assert_eq!(rear_degraded_from, Some(25));
}

#[test]
fn split_speeds_convert_units_like_the_single_frame() {
    // The same physical speeds through km/h frames give the same slip
    // decision as rad/s: a free-rolling wheel gets the driver's pressure.
    let r = split_config();
    let mut h = Harness::start(&r);
    for k in 0..20u64 {
        if k % 10 == 0 {
            h.send_slow(Some(V), Some(50.0));
        }
        h.port.send(kmh_frame(0x0A2, V / R, 0.5 * V / R));
        h.port.send(kmh_frame(0x0A1, V / R, 0.5 * V / R));
        h.k += 1;
        h.wait_steps(k + 1);
        let cmd = h.collect().command.unwrap();
        assert_eq!((cmd.bar[0], cmd.abs[0]), (50.0, false), "free FL");
        assert_eq!(
            (cmd.bar[2], cmd.abs[2]),
            (50.0, false),
            "free RL (unit from the config)"
        );
        if k > 5 {
            assert!(cmd.abs[1] && cmd.abs[3], "locked FR and RR are controlled");
        }
    }
}
