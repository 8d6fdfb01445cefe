//! Property tests of the guarantees every controller kind gives the daemon:
//! no NaN/inf for any input in range (v 0..100 m/s, ω >= 0, finite dt > 0,
//! any driver demand), torque within [0, max(driver, 0)], the driver's
//! demand passed through below the switch-off speed, and no heap
//! allocation in `step`.

mod alloc_count;

use absd::control::{
    ConstantTorqueConfig, Controller, ControllerConfig, PassThroughConfig, PidConfig,
    RuleBasedConfig, SlipRef, StepInput, TwoTimeScaleConfig, WheelController, WheelParams,
};
use alloc_count::allocations;
use proptest::prelude::*;

/// Every kind, including both improvements, with off_below_mps (if any).
fn kinds() -> Vec<(ControllerConfig, f64)> {
    let aware = TwoTimeScaleConfig {
        k1: 300.0,
        epsilon: 0.003,
        actuator_aware: true,
        actuator_lag_s: Some(0.02),
        actuator_dead_time_s: Some(0.002),
        actuator_rise_rate_nm_per_s: Some(20000.0),
        actuator_fall_rate_nm_per_s: Some(30000.0),
        ..TwoTimeScaleConfig::default()
    };
    vec![
        (
            ControllerConfig::TwoTimeScale(TwoTimeScaleConfig::default()),
            0.2,
        ),
        (
            ControllerConfig::TwoTimeScale(TwoTimeScaleConfig {
                slip_ref: SlipRef::Adaptive,
                ..TwoTimeScaleConfig::default()
            }),
            0.2,
        ),
        (ControllerConfig::TwoTimeScale(aware.clone()), 0.2),
        (
            ControllerConfig::TwoTimeScale(TwoTimeScaleConfig {
                slip_ref: SlipRef::Adaptive,
                ..aware
            }),
            0.2,
        ),
        (ControllerConfig::Pid(PidConfig::default()), 0.2),
        (ControllerConfig::RuleBased(RuleBasedConfig::default()), 0.2),
        (
            ControllerConfig::PassThrough(PassThroughConfig {}),
            f64::INFINITY,
        ),
        (
            ControllerConfig::ConstantTorque(ConstantTorqueConfig { torque_nm: 2000.0 }),
            0.0,
        ),
    ]
}

fn build(c: &ControllerConfig, p: WheelParams) -> Controller {
    c.build(p, 0.001).expect("valid configuration")
}

fn input() -> impl Strategy<Value = StepInput> {
    let v = prop_oneof![Just(0.0), 0.0..0.3f64, 0.0..100.0f64, Just(100.0)];
    let omega = prop_oneof![Just(0.0), 0.0..400.0f64, 0.0..1.0e6f64, Just(1.0e300)];
    let driver = prop_oneof![Just(0.0), -100.0..0.0f64, 0.0..5000.0f64, 0.0..1.0e7f64];
    let dt = prop_oneof![Just(0.001), 1.0e-6..0.01f64, 1.0e-6..10.0f64];
    (v, omega, driver, dt).prop_map(|(v, omega, driver, dt)| StepInput {
        omega_radps: omega,
        v_ref_mps: v,
        driver_torque_nm: driver,
        dt_s: dt,
        load_ratio: 0.0,
        slip_ref_max: 0.0,
        held: false,
    })
}

fn params() -> impl Strategy<Value = WheelParams> {
    (0.2..0.5f64, 0.2..3.0f64, 1000.0..8000.0f64, 5.0..50.0f64).prop_map(|(r, j, fz, k)| {
        WheelParams {
            radius_m: r,
            inertia_kgm2: j,
            normal_load_n: fz,
            torque_per_bar: k,
            actuator: None,
        }
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn outputs_are_finite_and_within_the_envelope(
        p in params(),
        steps in proptest::collection::vec(input(), 1..300),
    ) {
        for (cfg, off_below) in kinds() {
            let mut c = build(&cfg, p);
            for inp in &steps {
                let o = c.step(inp);
                let fields = [o.torque_nm, o.pressure_bar, o.slip, o.slip_hat, o.delta_hat,
                              o.mu_hat, o.slip_ref];
                prop_assert!(fields.iter().all(|x| x.is_finite()), "{} {inp:?} -> {o:?}", cfg.kind());
                let cap = inp.driver_torque_nm.max(0.0);
                prop_assert!(o.torque_nm >= 0.0 && o.torque_nm <= cap, "{} {inp:?} -> {o:?}", cfg.kind());
                prop_assert!((o.pressure_bar * p.torque_per_bar - o.torque_nm).abs() <= 1e-9 * cap.max(1.0));
                prop_assert_eq!(o.intervening, o.torque_nm < cap);
                if inp.v_ref_mps < off_below {
                    prop_assert_eq!(o.torque_nm, cap, "{} below switch-off {:?}", cfg.kind(), inp);
                }
            }
        }
    }

    /// Long closed-loop-like sequences (a slowly locking wheel) stay finite too.
    #[test]
    fn sweeps_through_lock_stay_finite(p in params(), v in 0.2..100.0f64, rate in 0.0..1.0f64) {
        for (cfg, _) in kinds() {
            let mut c = build(&cfg, p);
            let mut omega = v / p.radius_m;
            for _ in 0..2000 {
                let o = c.step(&StepInput { omega_radps: omega, v_ref_mps: v,
                    driver_torque_nm: 2000.0, dt_s: 0.001, ..StepInput::default() });
                prop_assert!(o.torque_nm.is_finite() && o.mu_hat.is_finite() && o.slip_hat.is_finite());
                omega = (omega * (1.0 - 0.01 * rate)).max(0.0);
            }
        }
    }
}

#[test]
fn step_does_not_allocate() {
    let p = WheelParams {
        radius_m: 0.31,
        inertia_kgm2: 0.6,
        normal_load_n: 3016.6,
        torque_per_bar: 20.0,
        actuator: None,
    };
    // The counter works: an allocation is seen.
    let seen = allocations();
    drop(std::hint::black_box(Vec::<u8>::with_capacity(16)));
    assert!(allocations() > seen);
    for (cfg, _) in kinds() {
        let mut wheels = [
            build(&cfg, p),
            build(&cfg, p),
            build(&cfg, p),
            build(&cfg, p),
        ];
        let before = allocations();
        for k in 0..5000 {
            for (i, w) in wheels.iter_mut().enumerate() {
                let v = 30.0 - k as f64 * 0.005;
                let slip = 0.05 + 0.02 * i as f64 + 0.1 * ((k % 50) as f64 / 50.0);
                w.step(&StepInput {
                    omega_radps: v * (1.0 - slip) / p.radius_m,
                    v_ref_mps: v,
                    driver_torque_nm: 2000.0,
                    dt_s: 0.001,
                    load_ratio: 0.0,
                    slip_ref_max: 0.0,
                    held: false,
                });
            }
            if k == 2500 {
                wheels[0].reset();
            }
        }
        let after = allocations();
        assert_eq!(after, before, "{} allocated in step", cfg.kind());
    }
}
