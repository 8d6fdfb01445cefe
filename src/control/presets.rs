//! Named configurations used by the comparison example, the benchmarks and
//! the tests, so that "the paper's law" or "the actuator-aware variant" means
//! the same numbers everywhere they are measured.

use super::{ControllerConfig, PidConfig, RuleBasedConfig, SlipRef, TwoTimeScaleConfig};

/// The paper's numerical set-up: k1 1000, ε 0.001, λr 0.15, off below 0.2 m/s.
pub fn paper() -> ControllerConfig {
    ControllerConfig::TwoTimeScale(TwoTimeScaleConfig::default())
}

/// The paper's law with the adaptive reference slip.
pub fn adaptive() -> ControllerConfig {
    ControllerConfig::TwoTimeScale(TwoTimeScaleConfig {
        slip_ref: SlipRef::Adaptive,
        ..TwoTimeScaleConfig::default()
    })
}

/// The actuator-aware variant with the sheet's gains (k1 300, ε 0.003) and an
/// actuator model of `lag_s` lag and `dead_time_s` dead time.
pub fn actuator_aware(lag_s: f64, dead_time_s: f64, slip_ref: SlipRef) -> ControllerConfig {
    ControllerConfig::TwoTimeScale(TwoTimeScaleConfig {
        k1: 300.0,
        epsilon: 0.003,
        slip_ref,
        actuator_aware: true,
        actuator_lag_s: Some(lag_s),
        actuator_dead_time_s: Some(dead_time_s),
        ..TwoTimeScaleConfig::default()
    })
}

/// PID with the paper's numerical gains (kP 1000, kI 50, kD 100).
pub fn pid() -> ControllerConfig {
    ControllerConfig::Pid(PidConfig::default())
}

/// The threshold ABS with its documented default thresholds.
pub fn rule_based() -> ControllerConfig {
    ControllerConfig::RuleBased(RuleBasedConfig::default())
}

/// The kinds measured by the benchmarks, by name.
pub fn benchmarked() -> [(&'static str, ControllerConfig); 5] {
    [
        ("two-time-scale", paper()),
        ("adaptive", adaptive()),
        (
            "aware-20ms+2ms",
            actuator_aware(0.020, 0.002, SlipRef::Fixed(0.15)),
        ),
        ("pid", pid()),
        ("rule-based", rule_based()),
    ]
}

/// Inputs of four braking wheels at 20 m/s around λ 0.1..0.2, varied with `k`
/// (period 64) so a benchmark cannot constant-fold them; radius 0.31 m.
pub fn braking_inputs(k: u32) -> [super::StepInput; 4] {
    let v = 20.0;
    core::array::from_fn(|i| {
        let slip = 0.1 + 0.02 * i as f64 + 0.001 * (k % 64) as f64;
        super::StepInput {
            omega_radps: v * (1.0 - slip) / 0.31,
            v_ref_mps: v,
            driver_torque_nm: 2000.0,
            dt_s: 0.001,
            load_ratio: 0.0,
            slip_ref_max: 0.0,
            held: false,
        }
    })
}
