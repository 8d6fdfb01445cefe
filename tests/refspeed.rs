//! The reference-speed estimator in closed loop: simulated all-wheel ABS stops
//! (`absd::sim::vehicle4`), four controllers fed the *estimated* speed.
//!
//! Asserted (issue 3, item 5): with an exact accelerometer the estimate stays within 3 % of the
//! true speed above 2 m/s in every stop. Reported (printed, so the figures can be quoted): the
//! worst error with an accelerometer bias of +-0.1 m/s^2 (not learnt: braking from the start;
//! and learnt: 5 s of free rolling first) and with accelerometer noise, and the stopping distance
//! with the estimated speed over that with the true speed.
//!
//! `cargo test --release --test refspeed -- --nocapture --test-threads=1` prints the tables.

use absd::control::ControllerConfig;
use absd::estimate::RefSpeedConfig;
use absd::sim::tyre::Surface;
use absd::sim::vehicle4::{
    run_with_controllers, RoadSegment, SpeedFeed, Vehicle4Config, Vehicle4Result,
};

/// Where a road changes, counted from the CG position where braking starts (m).
const JUMP_AT_M: f64 = 15.0;
/// Accelerometer noise for the noisy runs (m/s^2, white, 1 kHz): a consumer MEMS sensor with
/// ~0.01 m/s^2/sqrt(Hz) density over a 1 kHz bandwidth is about 0.3 m/s^2 rms.
const AX_NOISE: f64 = 0.3;
/// Free rolling before the stop in the "learnt offset" runs (s).
const LEARN_S: f64 = 5.0;
/// The target of issue 3, item 5.
const MAX_REL_ERROR: f64 = 0.03;

struct Scenario {
    name: String,
    v0: f64,
    road: Vec<RoadSegment>,
}

fn scenarios() -> Vec<Scenario> {
    let mut out = Vec::new();
    for s in Surface::ALL {
        for v0 in [10.0, 27.8] {
            out.push(Scenario {
                name: format!("{s} {v0}"),
                v0,
                road: vec![RoadSegment {
                    from_m: 0.0,
                    curve: s.curve(),
                }],
            });
        }
    }
    for (a, b) in [
        (Surface::DryAsphalt, Surface::Snow),
        (Surface::Snow, Surface::DryAsphalt),
        (Surface::DryAsphalt, Surface::Ice),
        (Surface::Ice, Surface::DryAsphalt),
    ] {
        out.push(Scenario {
            name: format!("{a}->{b} 27.8"),
            v0: 27.8,
            road: vec![
                RoadSegment {
                    from_m: 0.0,
                    curve: a.curve(),
                },
                RoadSegment {
                    from_m: JUMP_AT_M,
                    curve: b.curve(),
                },
            ],
        });
    }
    out
}

fn controller(toml_text: &str) -> ControllerConfig {
    toml::from_str(toml_text).expect("controller config")
}

fn paper() -> ControllerConfig {
    controller("kind = \"two-time-scale\"\nk1 = 1000.0\nepsilon = 0.001\nslip_ref = 0.15")
}

fn adaptive() -> ControllerConfig {
    controller("kind = \"two-time-scale\"\nk1 = 1000.0\nepsilon = 0.001\nslip_ref = \"adaptive\"")
}

fn sim(
    sc: &Scenario,
    ctrl: &ControllerConfig,
    tweak: impl FnOnce(&mut Vehicle4Config),
) -> Vehicle4Result {
    let mut cfg = Vehicle4Config {
        v0_mps: sc.v0,
        feed: SpeedFeed::Estimated(RefSpeedConfig::default()),
        ..Default::default()
    };
    tweak(&mut cfg);
    // A mu jump stays at the same distance from where the braking starts.
    let shift = cfg.v0_mps * cfg.cruise_s;
    let road: Vec<RoadSegment> = sc
        .road
        .iter()
        .enumerate()
        .map(|(i, seg)| RoadSegment {
            from_m: if i == 0 {
                seg.from_m
            } else {
                seg.from_m + shift
            },
            curve: seg.curve,
        })
        .collect();
    let r = run_with_controllers(&cfg, &road, ctrl)
        .expect("valid controller")
        .expect("valid run");
    assert!(r.stopped, "{}: did not stop: {r:?}", sc.name);
    r
}

fn pct(r: &Vehicle4Result) -> String {
    format!(
        "{:+.2}%",
        100.0 * r.worst_error_mps.signum() * r.worst_rel_error
    )
}

/// "error / distance ratio to the true-speed run".
fn cell(r: &Vehicle4Result, truth: &Vehicle4Result) -> String {
    format!(
        "{} /{:.3}",
        pct(r),
        r.stopping_distance_m / truth.stopping_distance_m
    )
}

/// Runs every scenario with `ctrl`; asserts the exact-ax target, prints the table.
fn check(label: &str, ctrl: &ControllerConfig, with_learnt_bias: bool) {
    use std::fmt::Write;
    // One block per test, printed at the end, so that parallel tests do not interleave.
    let mut out = String::new();
    writeln!(out, "\n[{label}]").unwrap();
    writeln!(out, "cells: worst (v_est - v)/v above 2 m/s while braking / stopping distance over that with the true v").unwrap();
    writeln!(out, "ax+-0.1: bias not learnt (braking from t = 0); lrn: learnt over {LEARN_S} s of free rolling first; noise: {AX_NOISE} m/s^2 rms").unwrap();
    let mut head = format!(
        "{:<24} {:>16} {:>16} {:>16} {:>16}",
        "scenario", "exact ax", "ax+0.1", "ax-0.1", "noise"
    );
    if with_learnt_bias {
        head += &format!(" {:>16} {:>16}", "ax+0.1 lrn", "ax-0.1 lrn");
    }
    writeln!(out, "{head} {:>9}", "d_true m").unwrap();
    let mut failures = Vec::new();
    let mut worst = 0.0f64;
    for sc in scenarios() {
        let truth = sim(&sc, ctrl, |c| c.feed = SpeedFeed::True);
        let exact = sim(&sc, ctrl, |_| {});
        let plus = sim(&sc, ctrl, |c| c.ax_bias_mps2 = 0.1);
        let minus = sim(&sc, ctrl, |c| c.ax_bias_mps2 = -0.1);
        let noisy = sim(&sc, ctrl, |c| c.ax_noise_mps2 = AX_NOISE);
        let mut row = format!(
            "{:<24} {:>16} {:>16} {:>16} {:>16}",
            sc.name,
            cell(&exact, &truth),
            cell(&plus, &truth),
            cell(&minus, &truth),
            cell(&noisy, &truth)
        );
        if with_learnt_bias {
            for bias in [0.1, -0.1] {
                let r = sim(&sc, ctrl, |c| {
                    c.ax_bias_mps2 = bias;
                    c.cruise_s = LEARN_S;
                });
                row += &format!(" {:>16}", cell(&r, &truth));
            }
        }
        writeln!(out, "{row} {:>9.2}", truth.stopping_distance_m).unwrap();
        worst = worst.max(exact.worst_rel_error);
        if exact.worst_rel_error > MAX_REL_ERROR {
            failures.push(format!(
                "{}: {:.2} %",
                sc.name,
                100.0 * exact.worst_rel_error
            ));
        }
    }
    writeln!(out, "[{label}] worst with exact ax: {:.3} %", 100.0 * worst).unwrap();
    println!("{out}");
    assert!(
        failures.is_empty(),
        "[{label}] estimate off by more than 3 %: {failures:?}"
    );
}

#[test]
fn paper_controller_estimate_within_3_percent() {
    check("paper k1 1000 eps 0.001 slip 0.15", &paper(), true);
}

#[test]
fn adaptive_slip_controller_estimate_within_3_percent() {
    check("adaptive slip reference", &adaptive(), false);
}
