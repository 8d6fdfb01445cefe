//! The offline stepper (`runtime::offline`, behind `absd lockstep` and the
//! replay) against the live daemon in `trigger = "frame"` on the memory bus:
//! the same frames in must give the same frames out, byte for byte, through a
//! braking stop with rejected frames, a lost wheel sensor and its recovery.

use crate::support;

use absd::frame::Frame;
use absd::runtime::offline::FrameStepper;
use embedded_can::Frame as _;
use support::*;

const R: f64 = 0.31;

/// Input frames of step `k` of an open-loop stop: the car decelerates at
/// 8 m/s^2 from 25 m/s, the front wheels run at 30 % slip (so the controllers
/// intervene), the rear ones near the peak; FL's sensor sends SNA for steps
/// 200..230; every 97th VEHICLE_MOTION has a broken CRC.
fn frames_of_step(k: u64, counters: &mut [u8; 3]) -> Vec<Frame> {
    let t = k as f64 * 0.001;
    let v = (25.0 - 8.0 * t).max(0.0);
    let slip = [0.30, 0.30, 0.12, 0.12];
    let mut out = Vec::new();
    if k.is_multiple_of(10) {
        let vm = vehicle_motion(v, -8.0, counters[1]);
        counters[1] = (counters[1] + 1) & 15;
        out.push(if k.is_multiple_of(970) && k > 0 {
            corrupt(vm, 3)
        } else {
            vm
        });
        let bar = (t / 0.2).min(1.0) * 120.0;
        out.push(driver_brake(bar, bar > 0.0, counters[2]));
        counters[2] = (counters[2] + 1) & 15;
    }
    let omega: [Option<f64>; 4] = std::array::from_fn(|i| {
        if i == 0 && (200..230).contains(&k) {
            None
        } else {
            Some(v * (1.0 - slip[i]) / R)
        }
    });
    out.push(wheel_speeds(omega, counters[0]));
    counters[0] = (counters[0] + 1) & 15;
    out
}

fn bytes(f: &Frame) -> (u32, Vec<u8>) {
    (f.raw_id(), f.data().to_vec())
}

#[test]
fn offline_stepper_sends_what_the_frame_mode_daemon_sends() {
    let r = frame_config();
    let mut live = Harness::start(&r);
    let mut offline = FrameStepper::new(&r).unwrap();
    let mut counters = [0u8; 3];
    let mut compared = 0usize;
    let mut intervening_steps = 0usize;
    for k in 0..2500u64 {
        let frames = frames_of_step(k, &mut counters);
        let mut expected = Vec::new();
        for f in &frames {
            live.port.send(*f);
            if let Some(out) = offline.feed(f, k * 1_000_000, &mut |_| {}) {
                expected.extend(out.command.iter().map(bytes));
                expected.extend(out.status.iter().flatten().map(bytes));
            }
        }
        live.wait_steps(k + 1);
        let got: Vec<_> = live.port.drain().iter().map(bytes).collect();
        assert_eq!(got, expected, "step {k}: live daemon vs offline stepper");
        compared += got.len();
        intervening_steps += usize::from(offline.core().report.iter().any(|w| w.intervening));
    }
    // The run exercised what it claims to: control, a lost sensor, rejections.
    assert!(
        intervening_steps > 1000,
        "{intervening_steps} intervening steps"
    );
    assert!(compared > 2500 + 3 * 240, "{compared} frames compared");
    assert!(
        offline.counters().rx_rejected() >= 2,
        "CRC rejections counted"
    );
    let live_run = live.run.take().unwrap();
    assert_eq!(
        live_run.counters.rx_rejected(),
        offline.counters().rx_rejected()
    );
}
