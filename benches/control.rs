//! One control step for all four wheels (four `Controller` instances), per
//! controller kind. `cargo bench --bench control`; instruction counts per
//! step come from `examples/control_step.rs` under callgrind (see its docs).

use absd::control::{
    Controller, ControllerConfig, PidConfig, RuleBasedConfig, SlipRef, StepInput,
    TwoTimeScaleConfig, WheelController, WheelParams,
};
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

fn configs() -> Vec<(&'static str, ControllerConfig)> {
    let tts = TwoTimeScaleConfig::default();
    vec![
        (
            "two-time-scale",
            ControllerConfig::TwoTimeScale(tts.clone()),
        ),
        (
            "adaptive",
            ControllerConfig::TwoTimeScale(TwoTimeScaleConfig {
                slip_ref: SlipRef::Adaptive,
                ..tts.clone()
            }),
        ),
        (
            "aware-20ms+2ms",
            ControllerConfig::TwoTimeScale(TwoTimeScaleConfig {
                k1: 300.0,
                epsilon: 0.003,
                actuator_aware: true,
                actuator_lag_s: 0.02,
                actuator_dead_time_s: 0.002,
                ..tts
            }),
        ),
        ("pid", ControllerConfig::Pid(PidConfig::default())),
        (
            "rule-based",
            ControllerConfig::RuleBased(RuleBasedConfig::default()),
        ),
    ]
}

fn params() -> WheelParams {
    WheelParams {
        radius_m: 0.31,
        inertia_kgm2: 0.6,
        normal_load_n: 3480.0,
        torque_per_bar: 20.0,
    }
}

/// Inputs of a braking wheel around λ 0.1..0.2, different per wheel.
fn inputs(k: u32) -> [StepInput; 4] {
    let v = 20.0;
    core::array::from_fn(|i| {
        let slip = 0.1 + 0.02 * i as f64 + 0.001 * (k % 64) as f64;
        StepInput {
            omega_radps: v * (1.0 - slip) / 0.31,
            v_ref_mps: v,
            driver_torque_nm: 2000.0,
            dt_s: 0.001,
        }
    })
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("four_wheel_step");
    for (name, cfg) in configs() {
        let mut wheels: [Controller; 4] =
            core::array::from_fn(|_| cfg.build(params(), 0.001).expect("valid"));
        let ins: Vec<[StepInput; 4]> = (0..64).map(inputs).collect();
        let mut k = 0usize;
        g.bench_function(name, |b| {
            b.iter(|| {
                let inp = &ins[k & 63];
                k = k.wrapping_add(1);
                let mut t = 0.0;
                for (w, i) in wheels.iter_mut().zip(inp) {
                    t += w.step(black_box(i)).torque_nm;
                }
                black_box(t)
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
