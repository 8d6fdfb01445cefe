//! Prints the README comparison table: stopping distance as a ratio to the
//! ideal v0²/(2 g μ_peak), quarter car from 10 m/s, 2000 N m demand, 1 ms
//! control period, plant RK4 at 10 kHz, on the seven surfaces of the sheet.
//!
//! `cargo run --release --example compare_controllers`

use absd::control::{
    ConstantTorqueConfig, ControllerConfig, PidConfig, RuleBasedConfig, SlipRef, TwoTimeScaleConfig,
};
use absd::sim::actuator::ActuatorConfig;
use absd::sim::tyre::Surface;
use absd::sim::{run_with, Scenario};

/// The actuator cases: none, 10 ms lag, 20 ms lag + 2 ms dead time.
fn actuator(case: usize) -> Option<ActuatorConfig> {
    match case {
        0 => None,
        1 => Some(ActuatorConfig::lag(0.010)),
        _ => Some(ActuatorConfig {
            dead_time_s: 0.002,
            ..ActuatorConfig::lag(0.020)
        }),
    }
}

fn paper() -> ControllerConfig {
    ControllerConfig::TwoTimeScale(TwoTimeScaleConfig::default())
}

/// The actuator-aware law with its model matching the plant's actuator.
fn aware(case: usize) -> ControllerConfig {
    let a = actuator(case).unwrap_or_default();
    ControllerConfig::TwoTimeScale(TwoTimeScaleConfig {
        actuator_aware: true,
        actuator_lag_s: a.lag_s,
        actuator_dead_time_s: a.dead_time_s,
        ..aware_gains()
    })
}

/// Gains of the actuator-aware variant (the sheet's last row: k1 300, ε 0.003).
fn aware_gains() -> TwoTimeScaleConfig {
    TwoTimeScaleConfig {
        k1: 300.0,
        epsilon: 0.003,
        ..TwoTimeScaleConfig::default()
    }
}

fn adaptive() -> ControllerConfig {
    ControllerConfig::TwoTimeScale(TwoTimeScaleConfig {
        slip_ref: SlipRef::Adaptive,
        ..TwoTimeScaleConfig::default()
    })
}

fn ratio(surface: Surface, ctl: ControllerConfig, case: usize) -> f64 {
    let mut sc = Scenario::paper(surface, ctl);
    sc.actuator = actuator(case);
    let r = run_with(&sc, false).expect("valid scenario");
    r.metrics.ratio.expect("uniform road")
}

fn main() {
    let columns: Vec<(&str, Box<dyn Fn() -> ControllerConfig>, usize)> = vec![
        ("paper", Box::new(paper), 0),
        (
            "PID",
            Box::new(|| ControllerConfig::Pid(PidConfig::default())),
            0,
        ),
        (
            "rule-based",
            Box::new(|| ControllerConfig::RuleBased(RuleBasedConfig::default())),
            0,
        ),
        ("adaptive", Box::new(adaptive), 0),
        ("paper 10ms", Box::new(paper), 1),
        (
            "PID 10ms",
            Box::new(|| ControllerConfig::Pid(PidConfig::default())),
            1,
        ),
        (
            "rule-based 10ms",
            Box::new(|| ControllerConfig::RuleBased(RuleBasedConfig::default())),
            1,
        ),
        ("aware 10ms", Box::new(|| aware(1)), 1),
        ("adaptive 10ms", Box::new(adaptive), 1),
        ("paper 20+2ms", Box::new(paper), 2),
        ("aware 20+2ms", Box::new(|| aware(2)), 2),
    ];
    print!("| surface | ideal (m) | no ABS |");
    for (name, _, _) in &columns {
        print!(" {name} |");
    }
    println!();
    print!("|---|---|---|");
    for _ in &columns {
        print!("---|");
    }
    println!();
    for s in Surface::ALL {
        let mut sc = Scenario::paper(
            s,
            ControllerConfig::ConstantTorque(ConstantTorqueConfig { torque_nm: 2000.0 }),
        );
        let ideal = sc.ideal_distance_m().unwrap_or(f64::NAN);
        sc.actuator = None;
        let no_abs = run_with(&sc, false)
            .expect("valid")
            .metrics
            .ratio
            .unwrap_or(f64::NAN);
        print!("| {s} | {ideal:.2} | {no_abs:.3} |");
        for (_, make, case) in &columns {
            print!(" {:.3} |", ratio(s, make(), *case));
        }
        println!();
    }
}
