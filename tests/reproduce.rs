//! Reproduction of the paper's published numbers and of the reference
//! sheet's independent re-simulation with `absd sim`'s quarter car, plus the
//! improvement targets of issue 3. Expected values come from the sheet
//! (../shared/reference/two-time-scale-abs.md) or from closed-form physics
//! computed here independently of the simulator; run with
//! `cargo test --release --test reproduce`.

use absd::actuator::ActuatorConfig;
use absd::control::presets::{actuator_aware, adaptive, paper};
use absd::control::{ControllerConfig, PassThroughConfig, SlipRef};
use absd::sim::tyre::Surface;
use absd::sim::{run, run_with, Scenario, SimResult, TraceRow};
use std::path::PathBuf;

const G: f64 = 9.81;

fn scenario_file(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/scenarios/sim")
        .join(name)
}

fn run_file(name: &str) -> SimResult {
    let sc = Scenario::from_file(&scenario_file(name)).expect("scenario parses");
    run(&sc).expect("scenario runs")
}

fn within(x: f64, target: f64, rel: f64) -> bool {
    (x - target).abs() <= rel * target
}

fn mean(rows: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = rows.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    assert!(n > 0, "no samples");
    s / n as f64
}

/// Paper: 13.45 m with the controller (ideal 13.41 m), mu_hat 0.38 at λ 0.15.
#[test]
fn wet_cobblestone_with_the_paper_law() {
    let r = run_file("paper-cobble-wet.toml");
    let m = &r.metrics;
    assert!(m.stopped);
    assert!(
        within(m.stopping_distance_m, 13.45, 0.01),
        "distance {}",
        m.stopping_distance_m
    );
    // Ideal from the sheet's coefficients, computed here: peak of
    // c1 (1 - e^{-c2 λ}) - c3 λ at λ* = ln(c1 c2 / c3) / c2.
    let (c1, c2, c3) = (0.4004f64, 33.708f64, 0.1204f64);
    let ls = (c1 * c2 / c3).ln() / c2;
    let mu_peak = c1 * (1.0 - (-c2 * ls).exp()) - c3 * ls;
    let ideal = 100.0 / (2.0 * G * mu_peak);
    assert!((ideal - 13.41).abs() < 0.01, "{ideal}");
    assert!((m.ideal_distance_m.unwrap() - ideal).abs() < 1e-9);
    // The paper's braking time: 2.6 s (2.69 s here, to v = 0.05 m/s).
    assert!(
        m.stopping_time_s > 2.5 && m.stopping_time_s < 2.8,
        "{}",
        m.stopping_time_s
    );
    // μ̂ while the slip is regulated (|λ - 0.15| < 0.02, above 1 m/s).
    let regulated: Vec<&TraceRow> = r
        .trace
        .iter()
        .filter(|t| (t.slip - 0.15).abs() < 0.02 && t.v_mps > 1.0)
        .collect();
    assert!(regulated.len() > 2000, "{}", regulated.len());
    let mu_hat = mean(regulated.iter().map(|t| t.mu_hat));
    assert!((mu_hat - 0.38).abs() <= 0.02, "mu_hat {mu_hat}");
    assert_eq!(m.lock_time_s, 0.0);
}

/// Paper: 18.23 m without ABS (constant 2000 N m).
#[test]
fn wet_cobblestone_without_abs() {
    let r = run_file("paper-cobble-wet-no-abs.toml");
    let d = r.metrics.stopping_distance_m;
    assert!(within(d, 18.23, 0.01), "distance {d}");
    assert!(r.metrics.lock_time_s > 1.5, "{}", r.metrics.lock_time_s);
}

/// Paper: mu_hat 1.088 on dry concrete (0-0.5 s), 0.185 on snow afterwards.
#[test]
fn opposite_mu_estimates() {
    let r = run_file("paper-opposite-mu.toml");
    let before = mean(
        r.trace
            .iter()
            .filter(|t| t.t_s >= 0.1 && t.t_s < 0.5)
            .map(|t| t.mu_hat),
    );
    assert!((before - 1.09).abs() <= 0.03, "before {before}");
    let after = mean(
        r.trace
            .iter()
            .filter(|t| t.t_s >= 0.6 && t.v_mps > 1.0)
            .map(|t| t.mu_hat),
    );
    assert!((after - 0.185).abs() <= 0.01, "after {after}");
    assert_eq!(r.metrics.lock_time_s, 0.0);
    assert_eq!(r.metrics.ideal_distance_m, None);
    // Without ABS the wheel locks at once.
    let n = run_file("paper-opposite-mu-no-abs.toml");
    assert!(n.trace.iter().any(|t| t.t_s < 0.05 && t.slip > 0.95));
}

/// A wheel locked from the start slides at μ(1): d = v0² / (2 g μ(1)).
#[test]
fn locked_wheel_distance_is_v0_squared_over_2_g_mu1() {
    // Burckhardt coefficients of the sheet, restated here.
    let sheet = [
        (Surface::DryAsphalt, 1.2801, 23.99, 0.52),
        (Surface::WetAsphalt, 0.857, 33.822, 0.347),
        (Surface::DryConcrete, 1.1973, 25.168, 0.5373),
        (Surface::CobblestoneDry, 1.3713, 6.4565, 0.6691),
        (Surface::CobblestoneWet, 0.4004, 33.708, 0.1204),
        (Surface::Snow, 0.1946, 94.129, 0.0646),
        (Surface::Ice, 0.05, 306.39, 0.0),
    ];
    for (s, c1, c2, c3) in sheet {
        let (c1, c2, c3): (f64, f64, f64) = (c1, c2, c3);
        let mut sc = Scenario::paper(s, ControllerConfig::PassThrough(PassThroughConfig {}));
        sc.driver.torque_nm = 1.0e6; // locks within microseconds
        let mu1: f64 = c1 * (1.0 - (-c2).exp()) - c3;
        let expected = 100.0 / (2.0 * G * mu1);
        let d = run_with(&sc, false).unwrap().metrics.stopping_distance_m;
        assert!(within(d, expected, 0.001), "{s}: {d} vs {expected}");
    }
}

fn ratio(s: Surface, c: ControllerConfig, act: Option<ActuatorConfig>) -> f64 {
    let mut sc = Scenario::paper(s, c);
    sc.actuator = act;
    run_with(&sc, false).unwrap().metrics.ratio.unwrap()
}

/// The sheet's independent re-simulation (same equations, RK4 at 10 kHz,
/// controller at 1 kHz): ratio to the ideal distance per surface.
#[test]
fn matches_the_sheets_re_simulation() {
    let sheet = [
        (Surface::CobblestoneWet, 1.001),
        (Surface::DryAsphalt, 1.004),
        (Surface::WetAsphalt, 1.003),
        (Surface::DryConcrete, 1.002),
        (Surface::Snow, 1.028),
        (Surface::CobblestoneDry, 1.335),
    ];
    for (s, expected) in sheet {
        let r = ratio(s, paper(), None);
        assert!((r - expected).abs() < 0.0015, "{s}: {r} vs {expected}");
    }
}

/// Sheet, sensitivity table: with the paper's numerical gains a 10 ms lag
/// gives 1.051-1.087 and 20 ms + 2 ms dead time 1.135-1.208 over dry
/// asphalt, wet asphalt, dry concrete, wet cobblestone and snow.
#[test]
fn actuator_sensitivity_matches_the_sheet() {
    let five = [
        Surface::DryAsphalt,
        Surface::WetAsphalt,
        Surface::DryConcrete,
        Surface::CobblestoneWet,
        Surface::Snow,
    ];
    let range = |a: ActuatorConfig| {
        five.iter()
            .map(|s| ratio(*s, paper(), Some(a)))
            .fold((f64::MAX, f64::MIN), |(lo, hi), r| (lo.min(r), hi.max(r)))
    };
    let (lo, hi) = range(ActuatorConfig::lag(0.010));
    assert!(
        (lo - 1.051).abs() < 0.003 && (hi - 1.087).abs() < 0.003,
        "{lo} {hi}"
    );
    let (lo, hi) = range(ActuatorConfig {
        dead_time_s: 0.002,
        ..ActuatorConfig::lag(0.020)
    });
    assert!(
        (lo - 1.135).abs() < 0.003 && (hi - 1.208).abs() < 0.003,
        "{lo} {hi}"
    );
}

/// After the braking onset the paper's law holds λ at λr on every surface.
#[test]
fn slip_error_converges_on_each_uniform_surface() {
    for s in Surface::ALL {
        let r = run(&Scenario::paper(s, paper())).unwrap();
        let worst = r
            .trace
            .iter()
            .filter(|t| t.t_s > 0.1 && t.v_mps > 1.0)
            .map(|t| (t.slip - 0.15).abs())
            .fold(0.0, f64::max);
        assert!(worst < 0.01, "{s}: worst |λ - λr| = {worst}");
        // And it converges: the last 10 % of the regulated samples are tighter.
        let rows: Vec<_> = r
            .trace
            .iter()
            .filter(|t| t.t_s > 0.1 && t.v_mps > 1.0)
            .collect();
        let tail = &rows[rows.len() * 9 / 10..];
        let rms =
            (tail.iter().map(|t| (t.slip - 0.15).powi(2)).sum::<f64>() / tail.len() as f64).sqrt();
        assert!(rms < 0.005, "{s}: tail rms {rms}");
    }
}

/// The actuator-aware variant with the sheet's k1 300, ε 0.003 and the
/// actuator model matching the plant.
fn aware(a: ActuatorConfig) -> ControllerConfig {
    actuator_aware(a.lag_s, a.dead_time_s, SlipRef::Fixed(0.15))
}

/// Issue 3 targets: <= 1.02 x ideal with a 10 ms lag, <= 1.04 x with
/// 20 ms + 2 ms dead time, on dry asphalt, wet asphalt, dry concrete and wet
/// cobblestone; and better than the paper's law on the same actuator.
#[test]
fn actuator_aware_meets_the_targets() {
    let four = [
        Surface::DryAsphalt,
        Surface::WetAsphalt,
        Surface::DryConcrete,
        Surface::CobblestoneWet,
    ];
    for (a, target) in [
        (ActuatorConfig::lag(0.010), 1.02),
        (
            ActuatorConfig {
                dead_time_s: 0.002,
                ..ActuatorConfig::lag(0.020)
            },
            1.04,
        ),
    ] {
        for s in four {
            let r = ratio(s, aware(a), Some(a));
            let base = ratio(s, paper(), Some(a));
            assert!(r <= target, "{s} {a:?}: {r}");
            assert!(r < base, "{s} {a:?}: {r} vs paper {base}");
        }
    }
}

/// Issue 3 targets: <= 1.03 x ideal on all seven surfaces and no surface
/// worse than with λr = 0.15 (to 4 decimals of the ratio).
#[test]
fn adaptive_slip_reference_meets_the_targets() {
    let adaptive = adaptive();
    for s in Surface::ALL {
        let r = ratio(s, adaptive.clone(), None);
        let fixed = ratio(s, paper(), None);
        assert!(r <= 1.03, "{s}: {r}");
        assert!(r <= fixed + 1e-4, "{s}: adaptive {r} vs fixed {fixed}");
    }
}

/// `absd sim --json` prints the documented keys; `--csv` writes the columns.
#[test]
fn cli_prints_json_and_writes_csv() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("trace.csv");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_absd"))
        .arg("sim")
        .arg(scenario_file("paper-cobble-wet.toml"))
        .arg("--json")
        .arg("--csv")
        .arg(&csv)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for k in [
        "stopping_distance_m",
        "stopping_time_s",
        "ideal_distance_m",
        "ratio",
        "slip_rmse",
        "lock_time_s",
    ] {
        assert!(v.get(k).is_some_and(|x| x.is_number()), "{k} in {v}");
    }
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "t_s,v_mps,wheel_mps,slip,slip_hat,mu_hat,torque_nm,distance_m"
    );
    assert!(lines.count() > 2000);
    // Non-uniform road: ideal is null.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_absd"))
        .arg("sim")
        .arg(scenario_file("paper-opposite-mu.toml"))
        .arg("--json")
        .output()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(
        v["ideal_distance_m"].is_null() && v["ratio"].is_null(),
        "{v}"
    );
    // A bad file: exit 65 and the key in the message.
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        std::fs::read_to_string(scenario_file("paper-cobble-wet.toml"))
            .unwrap()
            .replace("k1 = 1000.0", "k1 = 1000.0\nk3 = 1.0"),
    )
    .unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_absd"))
        .arg("sim")
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(65));
    assert!(String::from_utf8_lossy(&out.stderr).contains("k3"));
}

/// Every shipped scenario parses, runs and stops; only the no-ABS ones lock.
#[test]
fn shipped_scenarios_run() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/scenarios/sim");
    let mut n = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        n += 1;
        let sc = Scenario::from_file(&path).unwrap_or_else(|e| panic!("{e}"));
        let m = run_with(&sc, false).unwrap().metrics;
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        assert!(m.stopped, "{name}");
        let no_abs = name.contains("no-abs");
        assert_eq!(
            m.lock_time_s > 0.0,
            no_abs,
            "{name}: lock {}",
            m.lock_time_s
        );
    }
    assert!(n >= 4, "{n} scenarios");
}
