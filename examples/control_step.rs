//! A tiny driver for instruction counts of one four-wheel control step:
//!
//! ```text
//! cargo build --release --example control_step
//! valgrind --tool=callgrind --toggle-collect='*step_all*' --callgrind-out-file=/tmp/cg.out \
//!     target/release/examples/control_step two-time-scale 100000
//! callgrind_annotate /tmp/cg.out | head   # total Ir / 100000 = instructions per 4-wheel step
//! ```
//!
//! Kinds: two-time-scale, adaptive, aware, pid, rule-based.

use absd::control::{
    Controller, ControllerConfig, PidConfig, RuleBasedConfig, SlipRef, StepInput,
    TwoTimeScaleConfig, WheelController, WheelParams,
};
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
    let tts = TwoTimeScaleConfig::default();
    let cfg = match kind {
        "two-time-scale" => ControllerConfig::TwoTimeScale(tts),
        "adaptive" => ControllerConfig::TwoTimeScale(TwoTimeScaleConfig {
            slip_ref: SlipRef::Adaptive,
            ..tts
        }),
        "aware" => ControllerConfig::TwoTimeScale(TwoTimeScaleConfig {
            k1: 300.0,
            epsilon: 0.003,
            actuator_aware: true,
            actuator_lag_s: 0.02,
            actuator_dead_time_s: 0.002,
            ..tts
        }),
        "pid" => ControllerConfig::Pid(PidConfig::default()),
        "rule-based" => ControllerConfig::RuleBased(RuleBasedConfig::default()),
        other => {
            eprintln!("unknown kind {other}");
            std::process::exit(64);
        }
    };
    let p = WheelParams {
        radius_m: 0.31,
        inertia_kgm2: 0.6,
        normal_load_n: 3480.0,
        torque_per_bar: 20.0,
    };
    let mut wheels: [Controller; 4] = core::array::from_fn(|_| cfg.build(p, 0.001).expect("valid"));
    let mut sum = 0.0;
    for k in 0..n {
        let v = 20.0;
        let inputs: [StepInput; 4] = core::array::from_fn(|i| {
            let slip = 0.1 + 0.02 * i as f64 + 0.001 * (k % 64) as f64;
            StepInput {
                omega_radps: v * (1.0 - slip) / 0.31,
                v_ref_mps: v,
                driver_torque_nm: 2000.0,
                dt_s: 0.001,
            }
        });
        sum += step_all(&mut wheels, black_box(&inputs));
    }
    println!("{kind}: {n} four-wheel steps, torque sum {sum:.1}");
}
