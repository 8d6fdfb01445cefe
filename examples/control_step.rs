//! A tiny driver for instruction counts of one four-wheel control step:
//!
//! ```text
//! cargo build --release --example control_step
//! valgrind --tool=callgrind --toggle-collect='*step_all*' --callgrind-out-file=/tmp/cg.out \
//!     target/release/examples/control_step two-time-scale 100000
//! callgrind_annotate /tmp/cg.out | head   # total Ir / 100000 = instructions per 4-wheel step
//! ```
//!
//! Kinds: two-time-scale, adaptive, aware-20ms+2ms, pid, rule-based
//! (`absd::control::presets::benchmarked`).

use absd::control::{presets, Controller, StepInput, WheelController, WheelParams};
use std::hint::black_box;

#[inline(never)]
fn step_all(wheels: &mut [Controller; 4], inputs: &[StepInput; 4]) -> f64 {
    let mut t = 0.0;
    for (w, i) in wheels.iter_mut().zip(inputs) {
        t += w.step(i).torque_nm;
    }
    t
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let kind = args.get(1).map_or("two-time-scale", |s| s.as_str());
    let n: u32 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(100_000);
    let Some((_, cfg)) = presets::benchmarked().into_iter().find(|(k, _)| *k == kind) else {
        eprintln!("unknown kind {kind}");
        std::process::exit(64);
    };
    let p = WheelParams::paper();
    let mut wheels: [Controller; 4] = core::array::from_fn(|_| cfg.build(p, 0.001).expect("valid"));
    let mut sum = 0.0;
    for k in 0..n {
        let inputs = presets::braking_inputs(k);
        sum += step_all(&mut wheels, black_box(&inputs));
    }
    println!("{kind}: {n} four-wheel steps, torque sum {sum:.1}");
}
