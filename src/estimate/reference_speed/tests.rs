//! Synthetic traces: the true speed is a known function of time, the wheels are that speed
//! times (1 - slip), and the expected estimates follow from hand integration.

use super::*;

const DT: f64 = 0.001;

/// A straight-line manoeuvre: cruise at `v0` for `cruise_s`, then brake at constant
/// deceleration `decel` to a stop, with wheel slips ramping from 0 to `slips` over 0.1 s.
#[derive(Clone, Copy)]
struct Stop {
    v0: f64,
    decel: f64,
    cruise_s: f64,
    slips: [f64; 4],
    ax_bias: f64,
    ground: bool,
}

impl Stop {
    fn new(v0: f64, decel: f64, slips: [f64; 4]) -> Stop {
        Stop {
            v0,
            decel,
            cruise_s: 0.5,
            slips,
            ax_bias: 0.0,
            ground: false,
        }
    }
    fn braking(&self, t: f64) -> bool {
        t >= self.cruise_s
    }
    fn v(&self, t: f64) -> f64 {
        let tb = (t - self.cruise_s).max(0.0);
        (self.v0 - self.decel * tb).max(0.0)
    }
    /// Mean acceleration over [t-DT, t], the interval `update` integrates.
    fn ax(&self, t: f64) -> f64 {
        (self.v(t) - self.v(t - DT)) / DT
    }
    fn input(&self, t: f64) -> RefSpeedInput {
        let v = self.v(t);
        let ramp = ((t - self.cruise_s) / 0.1).clamp(0.0, 1.0);
        let mut wheel_mps = [None; 4];
        for (w, s) in wheel_mps.iter_mut().zip(self.slips) {
            *w = Some(v * (1.0 - s * ramp));
        }
        RefSpeedInput {
            wheel_mps,
            ax_mps2: Some(self.ax(t) + self.ax_bias),
            ground_mps: self.ground.then_some(v),
            braking: self.braking(t),
            dt_s: DT,
        }
    }
    fn duration(&self) -> f64 {
        self.cruise_s + self.v0 / self.decel
    }
}

/// Worst |v_est - v| (m/s) and worst relative error above 2 m/s while braking; the
/// callback sees every (t, input, output) for extra checks.
fn run(
    stop: &Stop,
    cfg: &RefSpeedConfig,
    mut check: impl FnMut(f64, &RefSpeedInput, &RefSpeedOutput),
) -> (f64, f64) {
    let mut est = ReferenceSpeed::new(cfg);
    let (mut worst_abs, mut worst_rel) = (0.0f64, 0.0f64);
    let n = (stop.duration() / DT).ceil() as usize + 200;
    for k in 0..n {
        let t = k as f64 * DT;
        let input = stop.input(t);
        let out = est.update(&input);
        let v = stop.v(t);
        let err = if stop.braking(t) { out.v_mps - v } else { 0.0 };
        worst_abs = worst_abs.max(err.abs());
        if v > 2.0 {
            worst_rel = worst_rel.max(err.abs() / v);
        }
        check(t, &input, &out);
    }
    (worst_abs, worst_rel)
}

/// An update with no valid input at all.
fn nothing() -> RefSpeedInput {
    RefSpeedInput {
        dt_s: DT,
        ..Default::default()
    }
}

/// What a fresh estimator says without any input.
const NOTHING_YET: RefSpeedOutput = RefSpeedOutput {
    v_mps: 0.0,
    source: RefSource::Hold,
};

fn cfg() -> RefSpeedConfig {
    RefSpeedConfig::default()
}

#[test]
fn constant_deceleration_with_all_wheels_slipping_is_not_dragged_down() {
    // Dead reckoning on exact ax is exact for constant deceleration (Euler integrates a
    // constant exactly); the wheels at 10-20 % slip are only a lower bound.
    for (v0, decel) in [(27.8, 8.0), (10.0, 3.7), (27.8, 1.8), (10.0, 0.45)] {
        let stop = Stop::new(v0, decel, [0.10, 0.12, 0.15, 0.20]);
        let (abs, rel) = run(&stop, &cfg(), |_, _, out| {
            assert_eq!(out.source, RefSource::WheelEstimate)
        });
        assert!(abs < 1e-6, "v0 {v0} decel {decel}: worst error {abs} m/s");
        assert!(rel < 1e-6);
    }
}

#[test]
fn following_the_fastest_wheel_would_be_ten_percent_wrong() {
    // The reason for dead reckoning: the naive estimate (fastest wheel) is off by its slip.
    let stop = Stop::new(20.0, 8.0, [0.10, 0.12, 0.15, 0.20]);
    let t = 1.5;
    let fastest = stop
        .input(t)
        .wheel_mps
        .iter()
        .flatten()
        .fold(0.0f64, |a, &b| a.max(b));
    assert!((fastest - 0.9 * stop.v(t)).abs() < 1e-9);
}

#[test]
fn one_locked_wheel_does_not_matter() {
    let stop = Stop::new(27.8, 7.0, [1.0, 0.15, 0.15, 0.15]);
    let (abs, _) = run(&stop, &cfg(), |_, _, _| {});
    assert!(abs < 1e-6, "worst error {abs}");
}

#[test]
fn all_wheels_locked_coasts_on_ax_and_stops_at_zero() {
    let stop = Stop::new(15.0, 5.0, [1.0; 4]);
    let mut last = f64::NAN;
    let (abs, _) = run(&stop, &cfg(), |_, _, out| last = out.v_mps);
    assert!(abs < 1e-6, "worst error {abs}");
    assert_eq!(last, 0.0);
}

#[test]
fn one_spinning_wheel_is_ignored_when_not_braking() {
    // Accelerating at 2 m/s^2 from 5 m/s; the rear-right wheel spins 30 % fast.
    let mut est = ReferenceSpeed::new(&cfg());
    let mut worst = 0.0f64;
    for k in 0..5000 {
        let t = k as f64 * DT;
        let v = 5.0 + 2.0 * t;
        let out = est.update(&RefSpeedInput {
            wheel_mps: [Some(v), Some(v), Some(v * 1.01), Some(v * 1.3)],
            ax_mps2: Some(2.0),
            ground_mps: None,
            braking: false,
            dt_s: DT,
        });
        worst = worst.max((out.v_mps - v).abs() / v);
    }
    // The tracked (second-fastest) wheel is 1 % fast, so the estimate may be up to 1 % high.
    assert!(worst <= 0.011, "worst relative error {worst}");
}

#[test]
fn spinning_wheel_without_ax_is_ignored_too() {
    let mut est = ReferenceSpeed::new(&cfg());
    let mut out = None;
    for _ in 0..2000 {
        out = Some(est.update(&RefSpeedInput {
            wheel_mps: [Some(12.0), Some(12.0), Some(12.0), Some(20.0)],
            ax_mps2: None,
            ground_mps: None,
            braking: false,
            dt_s: DT,
        }));
    }
    assert!((out.unwrap().v_mps - 12.0).abs() < 1e-9);
}

#[test]
fn ground_speed_is_used_when_present() {
    let mut stop = Stop::new(27.8, 8.0, [0.15; 4]);
    stop.ground = true;
    let (abs, _) = run(&stop, &cfg(), |_, _, out| {
        assert_eq!(out.source, RefSource::Ground)
    });
    assert!(abs < 1e-9);
}

#[test]
fn ground_speed_is_ignored_when_not_configured() {
    let mut stop = Stop::new(27.8, 8.0, [0.15; 4]);
    stop.ground = true;
    let cfg = RefSpeedConfig {
        use_ground_speed: false,
        ..cfg()
    };
    run(&stop, &cfg, |_, _, out| {
        assert_eq!(out.source, RefSource::WheelEstimate)
    });
}

#[test]
fn ground_speed_held_between_samples_is_extrapolated_with_ax() {
    // 100 Hz ground speed fed to a 1 kHz estimator: between samples the output is the last
    // sample plus ax integrated since, i.e. the true speed for constant deceleration.
    let stop = Stop::new(20.0, 8.0, [0.15; 4]);
    let mut est = ReferenceSpeed::new(&cfg());
    let mut sample = 0.0;
    for k in 0..2000 {
        let t = k as f64 * DT;
        if k % 10 == 0 {
            sample = stop.v(t);
        }
        let input = RefSpeedInput {
            ground_mps: Some(sample),
            ..stop.input(t)
        };
        let out = est.update(&input);
        assert_eq!(out.source, RefSource::Ground);
        assert!(
            (out.v_mps - stop.v(t)).abs() < 1e-9,
            "t {t}: {} vs {}",
            out.v_mps,
            stop.v(t)
        );
    }
}

#[test]
fn ground_speed_dropping_out_hands_over_without_a_step() {
    let stop = Stop::new(27.8, 8.0, [0.12, 0.12, 0.18, 0.18]);
    let mut est = ReferenceSpeed::new(&cfg());
    let mut prev: Option<RefSpeedOutput> = None;
    for k in 0..4000 {
        let t = k as f64 * DT;
        let mut input = stop.input(t);
        // Ground speed present until 1.5 s (mid-stop), absent 1.5-2.0 s, back afterwards.
        input.ground_mps = (!(1.5..2.0).contains(&t)).then_some(stop.v(t));
        let out = est.update(&input);
        let want = if input.ground_mps.is_some() {
            RefSource::Ground
        } else {
            RefSource::WheelEstimate
        };
        if t < 2.0 {
            assert_eq!(out.source, want, "t {t}");
        }
        assert!((out.v_mps - stop.v(t)).abs() < 1e-6, "t {t}");
        if let Some(p) = prev {
            // No step larger than one period at 8 m/s^2 at the hand-over.
            assert!((out.v_mps - p.v_mps).abs() <= 8.0 * DT + 1e-9);
        }
        prev = Some(out);
    }
    assert_eq!(est.ground_rejections(), 0);
}

#[test]
fn ground_speed_that_jumps_is_rejected_until_plausible_again() {
    let cfg = cfg();
    let stop = Stop::new(27.8, 8.0, [0.15; 4]);
    let mut est = ReferenceSpeed::new(&cfg);
    let mut sources = Vec::new();
    for k in 0..2000 {
        let t = k as f64 * DT;
        let mut input = stop.input(t);
        // +5 m/s glitch for 100 ms at 1.0 s.
        let glitch = if (1.0..1.1).contains(&t) { 5.0 } else { 0.0 };
        input.ground_mps = Some(stop.v(t) + glitch);
        let out = est.update(&input);
        assert!(
            (out.v_mps - stop.v(t)).abs() < 1e-6,
            "t {t}: the glitch leaked through"
        );
        sources.push(out.source);
    }
    let k_glitch = 1000;
    let k_back = 1100;
    assert_eq!(sources[k_glitch - 1], RefSource::Ground);
    assert!(sources[k_glitch..k_back]
        .iter()
        .all(|s| *s == RefSource::WheelEstimate));
    assert_eq!(est.ground_rejections(), 100);
    // Needs `ground_recover_updates` plausible updates before it is trusted again.
    let n = cfg.ground_recover_updates as usize;
    assert!(sources[k_back..k_back + n - 1]
        .iter()
        .all(|s| *s == RefSource::WheelEstimate));
    assert_eq!(sources[k_back + n - 1], RefSource::Ground);
}

#[test]
fn ground_speed_below_the_fastest_braked_wheel_is_rejected() {
    // A ground sensor reading half the speed (e.g. wrong scaling) is caught by the wheels
    // even without a jump: from the first update on.
    let stop = Stop::new(20.0, 8.0, [0.15; 4]);
    let mut est = ReferenceSpeed::new(&cfg());
    for k in 0..1500 {
        let t = k as f64 * DT;
        let input = RefSpeedInput {
            ground_mps: Some(0.5 * stop.v(t)),
            ..stop.input(t)
        };
        let out = est.update(&input);
        assert_eq!(out.source, RefSource::WheelEstimate, "t {t}");
        assert!((out.v_mps - stop.v(t)).abs() < 1e-6);
    }
}

#[test]
fn ground_speed_far_above_free_rolling_wheels_is_rejected() {
    let mut est = ReferenceSpeed::new(&cfg());
    let rolling_at_10 = |ground: f64| RefSpeedInput {
        wheel_mps: [Some(10.0); 4],
        ax_mps2: Some(0.0),
        ground_mps: Some(ground),
        braking: false,
        dt_s: DT,
    };
    let out = est.update(&rolling_at_10(14.0));
    assert_eq!(out.source, RefSource::WheelEstimate);
    assert_eq!(out.v_mps, 10.0);
    // 10.5 is within 10 % + 1 m/s of the wheels: plausible, but the estimate is initialised,
    // so recovery takes ground_recover_updates updates.
    let out = est.update(&rolling_at_10(10.5));
    assert_eq!(est.ground_rejections(), 1);
    assert_eq!(out.source, RefSource::WheelEstimate);
}

#[test]
fn locked_wheels_do_not_make_a_true_ground_speed_implausible() {
    let mut stop = Stop::new(20.0, 6.0, [1.0; 4]);
    stop.ground = true;
    run(&stop, &cfg(), |_, _, out| {
        assert_eq!(out.source, RefSource::Ground)
    });
}

/// Error caused by an accelerometer bias during a stop, with and without the offset learnt
/// beforehand.
fn biased_stop(bias: f64, cruise_s: f64) -> (Stop, f64, f64) {
    let mut stop = Stop::new(20.0, 8.0, [0.10, 0.10, 0.15, 0.15]);
    stop.ax_bias = bias;
    stop.cruise_s = cruise_s;
    let (abs, rel) = run(&stop, &cfg(), |_, _, _| {});
    (stop, abs, rel)
}

#[test]
fn positive_ax_bias_drifts_by_bias_times_time() {
    // Braking starts right away: nothing learnt, so the estimate is high by 0.2 * t_brake,
    // worst at the stop (2.5 s): 0.5 m/s. Above 2 m/s (t_brake = 2.25 s) it is 0.45 m/s on
    // 2 m/s = 22.5 %.
    let (stop, abs, rel) = biased_stop(0.2, 0.0);
    let t = 2.25;
    let mut est = ReferenceSpeed::new(&cfg());
    let mut at_t = 0.0;
    for k in 0..=2250 {
        at_t = est.update(&stop.input(k as f64 * DT)).v_mps;
    }
    assert!((at_t - stop.v(t) - 0.2 * t).abs() < 1e-6, "{at_t}");
    assert!((0.5 - 1e-6..0.5 + 0.3 * 0.2).contains(&abs), "worst {abs}");
    println!(
        "ax bias +0.2 m/s^2, not learnt: worst {abs:.3} m/s, {:.1} % above 2 m/s",
        rel * 100.0
    );
}

#[test]
fn negative_ax_bias_drifts_down_to_the_fastest_wheel_at_most() {
    // The estimate falls 0.2 * t below the truth but never below the fastest wheel (10 %).
    let (stop, abs, rel) = biased_stop(-0.2, 0.0);
    let mut est = ReferenceSpeed::new(&cfg());
    for k in 0..2500 {
        let t = k as f64 * DT;
        let input = stop.input(t);
        let out = est.update(&input);
        let fastest = input
            .wheel_mps
            .iter()
            .flatten()
            .fold(0.0f64, |a, &b| a.max(b));
        let want = (stop.v(t) - 0.2 * t).max(fastest);
        assert!(out.v_mps >= fastest - 1e-9);
        // Being lifted to the wheel is rate-limited, hence the slack.
        assert!(
            (out.v_mps - want).abs() < 0.01,
            "t {t}: {} vs {want}",
            out.v_mps
        );
    }
    println!(
        "ax bias -0.2 m/s^2, not learnt: worst {abs:.3} m/s, {:.1} % above 2 m/s",
        rel * 100.0
    );
}

#[test]
fn ax_bias_learnt_while_cruising_is_removed() {
    // 5 s of free rolling before the stop: the observer (double pole at 2 rad/s) learns the
    // offset to within e^-10 * 11 of it; the stop is then nearly exact.
    for bias in [0.2, -0.2] {
        let (_, abs, rel) = biased_stop(bias, 5.0);
        assert!(abs < 0.01, "bias {bias}: worst {abs}");
        println!("ax bias {bias:+} m/s^2, learnt over 5 s of cruise: worst {abs:.4} m/s, {:.2} % above 2 m/s", rel * 100.0);
    }
    let mut est = ReferenceSpeed::new(&cfg());
    let mut stop = Stop::new(20.0, 8.0, [0.1; 4]);
    stop.ax_bias = 0.2;
    stop.cruise_s = 5.0;
    for k in 0..5000 {
        est.update(&stop.input(k as f64 * DT));
    }
    assert!(
        (est.ax_offset_mps2() - 0.2).abs() < 0.002,
        "{}",
        est.ax_offset_mps2()
    );
}

#[test]
fn a_wheel_back_near_free_rolling_lifts_a_low_estimate() {
    // Estimate drifting low on a -0.5 m/s^2 bias; at 1.5 s the FL wheel is released back to
    // free rolling (ABS release phase) for 150 ms: the estimate comes back to the truth (the
    // 0.75 m/s gap closes at 10 m/s^2 in 75 ms).
    let mut stop = Stop::new(20.0, 8.0, [0.15; 4]);
    stop.ax_bias = -0.5;
    stop.cruise_s = 0.0;
    let mut est = ReferenceSpeed::new(&cfg());
    let mut out = None;
    for k in 0..1650 {
        let t = k as f64 * DT;
        let mut input = stop.input(t);
        if t >= 1.5 {
            input.wheel_mps[0] = Some(stop.v(t));
        }
        out = Some(est.update(&input));
    }
    let v = stop.v(1.649);
    assert!((out.unwrap().v_mps - v).abs() < 0.01, "{:?} vs {v}", out);
}

#[test]
fn standstill_settles_at_exactly_zero() {
    for braking in [false, true] {
        for bias in [0.0, 0.3, -0.3] {
            let mut est = ReferenceSpeed::new(&cfg());
            // Arrive at 1 m/s, then wheels read zero.
            est.update(&RefSpeedInput {
                wheel_mps: [Some(1.0); 4],
                dt_s: DT,
                ..Default::default()
            });
            let mut out = None;
            for _ in 0..10_000 {
                out = Some(est.update(&RefSpeedInput {
                    wheel_mps: [Some(0.0); 4],
                    ax_mps2: Some(bias),
                    ground_mps: None,
                    braking,
                    dt_s: DT,
                }));
            }
            let out = out.unwrap();
            assert_eq!(out.v_mps, 0.0, "braking {braking} bias {bias}");
            assert_eq!(out.source, RefSource::WheelEstimate);
        }
    }
}

#[test]
fn nothing_valid_holds_or_coasts_on_ax() {
    let mut est = ReferenceSpeed::new(&cfg());
    assert_eq!(est.update(&nothing()), NOTHING_YET);
    est.update(&RefSpeedInput {
        wheel_mps: [Some(10.0); 4],
        dt_s: DT,
        ..Default::default()
    });
    // Wheels lost, no ax: hold.
    for _ in 0..100 {
        let out = est.update(&RefSpeedInput {
            braking: true,
            dt_s: DT,
            ..Default::default()
        });
        assert_eq!(
            out,
            RefSpeedOutput {
                v_mps: 10.0,
                source: RefSource::Hold
            }
        );
    }
    // Wheels lost, ax present: coast on it (100 ms at -5 m/s^2 = -0.5 m/s).
    for _ in 0..100 {
        est.update(&RefSpeedInput {
            ax_mps2: Some(-5.0),
            braking: true,
            dt_s: DT,
            ..Default::default()
        });
    }
    let out = est.update(&RefSpeedInput {
        braking: true,
        dt_s: 0.0,
        ..Default::default()
    });
    assert!((out.v_mps - 9.5).abs() < 1e-9, "{out:?}");
}

#[test]
fn braking_without_ax_stays_in_the_band_above_the_fastest_wheel() {
    let stop = Stop::new(20.0, 8.0, [0.10, 0.12, 0.15, 0.20]);
    let mut est = ReferenceSpeed::new(&cfg());
    let mut worst = 0.0f64;
    for k in 0..2300 {
        let t = k as f64 * DT;
        let input = RefSpeedInput {
            ax_mps2: None,
            ..stop.input(t)
        };
        let out = est.update(&input);
        let fastest = input
            .wheel_mps
            .iter()
            .flatten()
            .fold(0.0f64, |a, &b| a.max(b));
        assert!(
            out.v_mps >= fastest - 1e-9 && out.v_mps <= fastest / 0.8 + 1e-9,
            "t {t}"
        );
        if stop.v(t) > 2.0 {
            worst = worst.max((out.v_mps - stop.v(t)).abs() / stop.v(t));
        }
    }
    // The band is [0.9 v, 1.125 v] with the fastest wheel at 10 % slip.
    println!(
        "braking without ax: worst error {:.1} % above 2 m/s (fastest wheel at 10 % slip)",
        worst * 100.0
    );
    assert!(worst <= 0.125 + 1e-9);
}

#[test]
fn garbage_inputs_never_give_nan() {
    let bad = [
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        -5.0,
        1e300,
        -0.0,
        0.0,
        5.0,
    ];
    let mut est = ReferenceSpeed::new(&cfg());
    for (i, &a) in bad.iter().enumerate() {
        for (j, &b) in bad.iter().enumerate() {
            for braking in [false, true] {
                let out = est.update(&RefSpeedInput {
                    wheel_mps: [Some(a), Some(b), None, Some(bad[(i + j) % bad.len()])],
                    ax_mps2: Some(b),
                    ground_mps: Some(a),
                    braking,
                    dt_s: bad[(i * 3 + j) % bad.len()],
                });
                assert!(
                    out.v_mps.is_finite() && out.v_mps >= 0.0,
                    "{a} {b} -> {out:?}"
                );
            }
        }
    }
}

#[test]
fn invalid_config_values_fall_back_to_defaults() {
    let bad = RefSpeedConfig {
        max_decel_mps2: f64::NAN,
        observer_time_constant_s: 0.0,
        no_ax_time_constant_s: -1.0,
        ..cfg()
    };
    assert_eq!(
        bad.validate(),
        Err(RefSpeedConfigError {
            key: "max_decel_mps2",
            reason: "must be a finite number > 0"
        })
    );
    let stop = Stop::new(20.0, 8.0, [0.15; 4]);
    let (abs, _) = run(&stop, &bad, |_, _, out| assert!(out.v_mps.is_finite()));
    assert!(abs < 1e-6);
}

#[test]
fn config_from_toml_defaults_and_unknown_keys() {
    let c: RefSpeedConfig = toml::from_str("").unwrap();
    assert_eq!(c, RefSpeedConfig::default());
    assert!(c.validate().is_ok());
    assert!((c.max_decel_mps2 - 1.2 * 9.806_65).abs() < 1e-12);
    let c: RefSpeedConfig =
        toml::from_str("use_ground_speed = false\nmax_decel_mps2 = 10.0").unwrap();
    assert!(!c.use_ground_speed);
    assert_eq!(c.max_decel_mps2, 10.0);
    let e = toml::from_str::<RefSpeedConfig>("max_decel = 10.0")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("unknown field") && e.contains("max_decel"),
        "{e}"
    );
    let e = toml::from_str::<RefSpeedConfig>("ground_recover_updates = -1").unwrap_err();
    assert!(!e.to_string().is_empty());
}

#[test]
fn reset_forgets_everything() {
    let mut est = ReferenceSpeed::new(&cfg());
    for _ in 0..3000 {
        est.update(&RefSpeedInput {
            wheel_mps: [Some(10.0); 4],
            ax_mps2: Some(0.3),
            dt_s: DT,
            ..Default::default()
        });
    }
    assert!(est.ax_offset_mps2() > 0.1);
    est.reset();
    assert_eq!(est.ax_offset_mps2(), 0.0);
    assert_eq!(est.update(&nothing()), NOTHING_YET);
}

/// Braking at 8 m/s^2 from 10 to 5 m/s on an accelerometer reading 0.5 m/s^2 high (estimate
/// 0.31 m/s high at 5 m/s), then the brakes are released while the pedal is still pressed (the
/// controller sees slip that is not there): the wheels free-roll at the car's speed and the
/// car no longer decelerates. Returns the estimate error after `hold_s` of that.
fn released_with_high_estimate(cfg: &RefSpeedConfig, hold_s: f64) -> f64 {
    let mut est = ReferenceSpeed::new(cfg);
    let mut v = 10.0;
    est.update(&RefSpeedInput {
        wheel_mps: [Some(v); 4],
        ax_mps2: Some(0.0),
        dt_s: DT,
        ..Default::default()
    });
    for _ in 0..625 {
        v -= 8.0 * DT;
        est.update(&RefSpeedInput {
            wheel_mps: [Some(0.85 * v); 4],
            ax_mps2: Some(-8.0 + 0.5),
            braking: true,
            dt_s: DT,
            ground_mps: None,
        });
    }
    let mut out = None;
    for _ in 0..(hold_s / DT) as usize {
        out = Some(est.update(&RefSpeedInput {
            wheel_mps: [Some(v); 4],
            ax_mps2: Some(0.5),
            braking: true,
            dt_s: DT,
            ground_mps: None,
        }));
    }
    out.unwrap().v_mps - v
}

#[test]
fn braking_without_deceleration_pulls_a_high_estimate_down_to_the_wheels() {
    // After the 0.2 s delay and ~0.05 s filter rise the pull (tau 0.05 s) runs for 0.75 s:
    // the 0.31 m/s error is gone to well under 1 mm/s.
    let err = released_with_high_estimate(&cfg(), 1.0);
    assert!(err.abs() < 0.001, "{err}");
    // Within the delay it is still there, plus 0.1 s of the +0.5 m/s^2 offset (the rule does
    // not fire at the onset of braking).
    let err = released_with_high_estimate(&cfg(), 0.1);
    assert!((err - 0.5 * 0.725).abs() < 1e-6, "{err}");
    // Without the rule the error grows for ever: dead reckoning cannot see it.
    let off = RefSpeedConfig {
        coast_delay_s: 1e9,
        ..cfg()
    };
    let err = released_with_high_estimate(&off, 5.0);
    assert!((err - 0.5 * 5.625).abs() < 1e-6, "{err}");
}

#[test]
fn accelerometer_noise_is_not_rectified_into_a_bias() {
    // An ice-like stop: -0.49 m/s^2 for 50 s from 27.8 m/s, wheels at 15 % slip, ax with
    // 0.3 m/s^2 rms white noise. Unbiased integration random-walks by 0.3 * sqrt(DT * 50 s)
    // = 0.067 m/s (1 sigma); clipping each sample's slope to <= 0 would add a bias of
    // about 0.0064 m/s^2, i.e. 0.32 m/s low after 50 s.
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut gaussian = move || {
        let mut u = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let (a, b) = (u(), u());
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    };
    let mut est = ReferenceSpeed::new(&cfg());
    let mut v = 27.8;
    est.update(&RefSpeedInput {
        wheel_mps: [Some(v); 4],
        ax_mps2: Some(0.0),
        dt_s: DT,
        ..Default::default()
    });
    let mut out = None;
    for _ in 0..50_000 {
        v -= 0.49 * DT;
        out = Some(est.update(&RefSpeedInput {
            wheel_mps: [Some(0.85 * v); 4],
            ax_mps2: Some(-0.49 + 0.3 * gaussian()),
            ground_mps: None,
            braking: true,
            dt_s: DT,
        }));
    }
    let err = out.unwrap().v_mps - v;
    assert!(err.abs() < 0.2, "{err}");
}

/// A start mid-stop on a live bus (a restart): the car at 20 m/s decelerating at 5 m/s², every
/// wheel at 50 % slip, wheel speeds every update from the start, the ground speed only every
/// 10th update, the first one 10 ms in, and the driver's demand (`braking`) known only from
/// `braking_from_k`. Returns each update's output.
fn start_mid_stop(braking_from_k: usize) -> Vec<RefSpeedOutput> {
    let mut est = ReferenceSpeed::new(&cfg());
    let mut ground = None;
    (0..300)
        .map(|k| {
            let t = k as f64 * DT;
            let v = 20.0 - 5.0 * t;
            if k % 10 == 0 && k > 0 {
                ground = Some(v);
            }
            est.update(&RefSpeedInput {
                wheel_mps: [Some(0.5 * v); 4],
                ax_mps2: Some(-5.0),
                ground_mps: ground,
                braking: k >= braking_from_k,
                dt_s: DT,
            })
        })
        .collect()
}

#[test]
fn a_start_mid_stop_takes_the_ground_speed_that_comes_after_the_wheels() {
    for braking_from_k in [0, 15] {
        let out = start_mid_stop(braking_from_k);
        // Before the first ground sample the estimate can only be the slipping wheels'.
        assert_eq!(out[0].source, RefSource::WheelEstimate);
        // The first ground sample is used at once when it is plausible (braking known: the
        // wheels are a lower bound), and from then on every update. Judged before the driver's
        // demand was known (outside the span of free-rolling wheels), it is rejected once and
        // needs `ground_recover_updates` plausible updates like any rejected signal.
        let first = if braking_from_k == 0 {
            10
        } else {
            braking_from_k + cfg().ground_recover_updates as usize - 1
        };
        for (k, o) in out.iter().enumerate().skip(first) {
            let v = 20.0 - 5.0 * k as f64 * DT;
            assert_eq!(
                o.source,
                RefSource::Ground,
                "braking from {braking_from_k}, update {k}"
            );
            assert!((o.v_mps - v).abs() < 0.01, "update {k}: {} vs {v}", o.v_mps);
        }
    }
}

/// Braking with all wheels locked, the ground speed lost for 0.3 s (VEHICLE_MOTION timed out)
/// and then back, true: it is used again after the recovery count, not rejected as a jump from
/// the locked wheels' estimate for the rest of the stop. Without an accelerometer, and with the
/// accelerometer on VEHICLE_MOTION too (lost and back with the ground speed, in one update).
#[test]
fn ground_speed_back_after_a_loss_with_locked_wheels_and_no_accelerometer_is_used_again() {
    for ax_on_vehicle_motion in [false, true] {
        ground_back_after_a_loss(ax_on_vehicle_motion);
    }
}

fn ground_back_after_a_loss(ax_on_vehicle_motion: bool) {
    let cfg = cfg();
    let stop = Stop::new(27.8, 8.0, [1.0; 4]);
    let mut est = ReferenceSpeed::new(&cfg);
    let mut back_at = None;
    for k in 0..2500 {
        let t = k as f64 * DT;
        let mut input = stop.input(t);
        let lost = (1.0..1.3).contains(&t);
        if lost || !ax_on_vehicle_motion {
            input.ax_mps2 = None;
        }
        input.ground_mps = (!lost).then_some(stop.v(t));
        let out = est.update(&input);
        if t >= 1.3 && back_at.is_none() && out.source == RefSource::Ground {
            back_at = Some(t);
        }
        if let Some(b) = back_at {
            if t > b {
                assert!((out.v_mps - stop.v(t)).abs() < 0.05, "t {t}: {}", out.v_mps);
            }
        }
    }
    let back_at = back_at.expect("the ground speed was never used again");
    let n = cfg.ground_recover_updates as f64;
    assert!(
        back_at <= 1.3 + (n + 1.0) * DT,
        "ax on VEHICLE_MOTION {ax_on_vehicle_motion}: used again at {back_at} s"
    );
}

/// The same stop with the ground speed present but glitching +5 m/s for 0.1 s: without an
/// accelerometer the jump rule still rejects it (only a *lost* ground speed lifts the rule).
#[test]
fn a_doubted_ground_speed_without_an_accelerometer_keeps_the_jump_rule() {
    let stop = Stop::new(27.8, 8.0, [0.15; 4]);
    let mut est = ReferenceSpeed::new(&cfg());
    for k in 0..2000 {
        let t = k as f64 * DT;
        let mut input = stop.input(t);
        input.ax_mps2 = None;
        let glitch = if (1.0..1.1).contains(&t) { 5.0 } else { 0.0 };
        input.ground_mps = Some(stop.v(t) + glitch);
        let out = est.update(&input);
        if (1.0..1.1).contains(&t) {
            assert_ne!(out.source, RefSource::Ground, "t {t}: the glitch was used");
            assert!(out.v_mps < stop.v(t) + 1.0, "t {t}: {}", out.v_mps);
        }
    }
    assert_eq!(est.ground_rejections(), 100);
}
