//! The hostile bus in timer mode (the rate judged per frame on the receive
//! stamps): a second sender and a flood against a feeder thread on the noisy
//! shared host. Bounds are loose on counts and strict on the invariants: no
//! command above the driver's demand, none below it on free-rolling wheels.

use crate::support;

use absd::frame::{make_id, Frame};
use embedded_can::Frame as _;
use std::time::{Duration, Instant};
use support::*;

const V: f64 = 15.0;
const DRIVER: f64 = 40.0;

fn run(attack: impl Fn(u64) -> Vec<Frame>) -> (Vec<Command>, Vec<Command>, Vec<bool>) {
    let r = timer_config();
    let mut h = Harness::start(&r);
    let t0 = Instant::now();
    let mut k = 0u64;
    let (mut before, mut after, mut flags) = (vec![], vec![], vec![]);
    let attack_from = Duration::from_millis(200);
    while t0.elapsed() < Duration::from_millis(600) {
        let attacking = t0.elapsed() >= attack_from;
        if k.is_multiple_of(10) {
            h.send_slow(Some(V), Some(DRIVER));
        }
        if attacking {
            for f in attack(k) {
                h.port.send(f);
            }
        }
        let c = h.next_ws_counter();
        h.port.send(wheel_speeds([Some(V / 0.31); 4], c));
        k += 1;
        for f in h.port.drain() {
            match f.raw_id() {
                0x100 if attacking => after.push(decode_command(&f)),
                0x100 => before.push(decode_command(&f)),
                0x110 if attacking => {
                    if let (0, Some(_)) = decode_status(&f) {
                        flags.push(unpack(f.data(), 22, 1) == 1);
                    }
                }
                _ => {}
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    (before, after, flags)
}

fn assert_driver_exactly(cmds: &[Command], what: &str) {
    for c in cmds {
        assert_eq!(c.bar, [DRIVER; 4], "{what}: {:?}", c.bar);
        assert_eq!(c.abs, [false; 4], "{what}");
    }
}

#[test]
fn timer_mode_second_sender_degrades_the_wheels_and_commands_go_on() {
    let (before, after, flags) = run(|k| {
        vec![wheel_speeds(
            [Some(0.0), Some(V / 0.31), Some(V / 0.31), Some(V / 0.31)],
            (k + 8) as u8,
        )]
    });
    assert!(before.len() > 20, "{} commands before", before.len());
    assert_driver_exactly(&before, "before");
    assert_driver_exactly(&after, "second sender");
    assert!(
        after.len() > 50,
        "driver demand untouched: {} commands",
        after.len()
    );
    // After the first status of the attack, every one reports it.
    assert!(
        flags.len() > 5 && flags[1..].iter().all(|&f| f),
        "{flags:?}"
    );
}

#[test]
fn timer_mode_flood_withholds_commands() {
    let (_, after, flags) = run(|k| {
        (0..40u64)
            .map(|i| {
                let x = (k * 40 + i).wrapping_mul(0x9E37_79B9_7F4A_7C15);
                let id = [0x0A0, 0x0B0, 0x0C0][(x % 3) as usize];
                let len = if id == 0x0C0 { 4 } else { 8 };
                Frame::data_frame(make_id(id, false).unwrap(), &x.to_le_bytes()[..len]).unwrap()
            })
            .collect()
    });
    for c in &after {
        assert!(c.bar.iter().all(|&b| b <= DRIVER), "{:?}", c.bar);
        assert!(c.bar.iter().all(|&b| b >= DRIVER), "released {:?}", c.bar);
    }
    assert!(
        after.len() < 10,
        "{} commands during the flood",
        after.len()
    );
    // The first status of the attack may go out before the receive thread
    // has counted enough frames over the rate (timer mode, real threads);
    // every one after it reports the flood.
    assert!(
        flags.len() > 5 && flags[1..].iter().all(|&f| f),
        "{flags:?}"
    );
}
