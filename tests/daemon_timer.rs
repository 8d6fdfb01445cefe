//! Timer trigger on the in-memory bus: the loop runs on its own clock,
//! commands follow the inputs a feeder thread sends, and without a driver
//! demand only status frames go out. Counts are bounded loosely: this is a
//! functional check of timer mode on a noisy shared host, not a timing claim.

use crate::support;

use std::time::{Duration, Instant};
use support::*;

#[test]
fn no_traffic_gives_status_but_no_commands() {
    let r = timer_config();
    let h = Harness::start(&r);
    std::thread::sleep(Duration::from_millis(200));
    let frames = h.port.drain();
    assert!(
        frames.iter().all(|f| f.raw_id() == 0x110),
        "no command without a driver demand"
    );
    let p0: Vec<_> = frames.iter().filter_map(|f| decode_status(f).1).collect();
    assert!(
        p0.len() >= 5,
        "status every 10 ms keeps going: {} in 200 ms",
        p0.len()
    );
    assert!(p0
        .iter()
        .all(|p| p.flt_driver && p.mode == 3 && p.flt_wss == [true; 4]));
    assert!(h.run().steps() >= 50, "the loop runs without traffic");
}

#[test]
fn commands_follow_inputs_every_period() {
    let r = timer_config();
    let mut h = Harness::start(&r);
    let t0 = Instant::now();
    let mut k = 0u64;
    let mut cmds = vec![];
    while t0.elapsed() < Duration::from_millis(400) {
        if k.is_multiple_of(10) {
            h.send_slow(Some(15.0), Some(40.0));
        }
        let c = h.next_ws_counter();
        h.port.send(wheel_speeds([Some(15.0 / 0.31); 4], c));
        k += 1;
        for f in h.port.drain() {
            if f.raw_id() == 0x100 {
                cmds.push(decode_command(&f));
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let steps = h.run().steps();
    assert!(cmds.len() > 50, "{} commands in 400 ms", cmds.len());
    assert!(
        cmds.len() as u64 <= steps,
        "never more than one command per step"
    );
    for w in cmds.windows(2) {
        assert_eq!(
            w[1].counter,
            (w[0].counter + 1) % 16,
            "consecutive alive counters"
        );
    }
    assert!(cmds
        .iter()
        .skip(5)
        .all(|c| c.bar == [40.0; 4] && c.abs == [false; 4]));
    let frames = h.shutdown_and_collect();
    let handback: Vec<_> = frames
        .iter()
        .filter(|f| f.raw_id() == 0x100)
        .map(decode_command)
        .collect();
    assert!(
        !handback.is_empty() && handback.len() <= 15,
        "hand-back: about 10 periods of commands, got {}",
        handback.len()
    );
    assert!(handback
        .iter()
        .all(|c| c.bar == [40.0; 4] && c.abs == [false; 4]));
}
