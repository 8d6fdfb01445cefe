//! One control step for all four wheels (four `Controller` instances), per
//! controller kind. `cargo bench --bench control`; instruction counts per
//! step come from `examples/control_step.rs` under callgrind (see its docs).

use absd::control::{presets, Controller, StepInput, WheelController, WheelParams};
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("four_wheel_step");
    for (name, cfg) in presets::benchmarked() {
        let mut wheels: [Controller; 4] =
            core::array::from_fn(|_| cfg.build(WheelParams::paper(), 0.001).expect("valid"));
        let ins: Vec<[StepInput; 4]> = (0..64).map(presets::braking_inputs).collect();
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
