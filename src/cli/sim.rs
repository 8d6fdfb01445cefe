//! `absd sim FILE [--json] [--csv FILE]`: one closed-loop quarter-car run.

use crate::cli::{coded, EXIT_DATAERR, EXIT_NOINPUT, EXIT_SOFTWARE};
use absd::sim::{quarter_car, Scenario, ScenarioError};
use anyhow::Context;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct Args {
    /// Scenario file (TOML), e.g. tests/scenarios/sim/paper-cobble-wet.toml.
    pub file: PathBuf,
    /// Print the metrics as one JSON object instead of a summary.
    #[arg(long)]
    pub json: bool,
    /// Write the traces (one row per control period) to this CSV file.
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,
}

/// Bounds of a run `absd sim` accepts: the control period, the simulated
/// time, and the work they add up to (a period of 1e-9 s would otherwise run
/// for days and fill memory with trace rows).
pub const PERIOD_S: (f64, f64) = (1e-5, 0.1);
pub const MAX_TIME_S: f64 = 3600.0;
pub const MAX_CONTROL_STEPS: f64 = 1e7;

fn check_bounds(sc: &Scenario, origin: &str) -> Result<(), String> {
    let (lo, hi) = PERIOD_S;
    if !(sc.period_s >= lo && sc.period_s <= hi) {
        return Err(format!(
            "{origin}: [controller] period_s = {} is outside {lo}..={hi} s",
            sc.period_s
        ));
    }
    if sc.sim.max_time_s.is_nan() || sc.sim.max_time_s > MAX_TIME_S {
        return Err(format!(
            "{origin}: [sim] max_time_s = {} is above {MAX_TIME_S} s",
            sc.sim.max_time_s
        ));
    }
    let steps = sc.sim.max_time_s / sc.period_s;
    if steps > MAX_CONTROL_STEPS {
        return Err(format!(
            "{origin}: [sim] max_time_s / [controller] period_s = {steps:.0} control steps, above {MAX_CONTROL_STEPS:.0}"
        ));
    }
    Ok(())
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let origin = args.file.display().to_string();
    // A file that cannot be opened is EX_NOINPUT; one that opens but is not
    // a small UTF-8 text file is bad data (EX_DATAERR), like a bad scenario.
    let text = absd::files::read_regular_text(&args.file, absd::files::SCENARIO_MAX_BYTES)
        .map_err(|e| {
            let code = if matches!(e, absd::files::ReadError::Io(_)) {
                EXIT_NOINPUT
            } else {
                EXIT_DATAERR
            };
            coded(code, format!("{origin}: {e}"))
        })?;
    let sc = Scenario::from_toml(&text, &origin).map_err(|e| coded(EXIT_DATAERR, e))?;
    check_bounds(&sc, &origin).map_err(|e| coded(EXIT_DATAERR, e))?;
    for w in &sc.warnings {
        eprintln!("warning: {w}");
    }
    let res = quarter_car::run_with(&sc, args.csv.is_some())
        .map_err(|e: ScenarioError| coded(EXIT_DATAERR, e))?;
    if let Some(path) = &args.csv {
        let f = std::fs::File::create(path)
            .with_context(|| format!("cannot create {}", path.display()))
            .map_err(|e| coded(EXIT_SOFTWARE, format!("{e:#}")))?;
        quarter_car::write_csv(&res.trace, std::io::BufWriter::new(f))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    let m = &res.metrics;
    if args.json {
        println!("{}", serde_json::to_string(m)?);
    } else {
        println!("scenario            {origin}");
        println!("controller          {}", m.controller);
        println!(
            "stopping distance   {:.3} m{}",
            m.stopping_distance_m,
            if m.stopped {
                ""
            } else {
                " (max_time_s reached, not stopped)"
            }
        );
        println!("stopping time       {:.3} s", m.stopping_time_s);
        match (m.ideal_distance_m, m.ratio) {
            (Some(i), Some(r)) => println!("ideal distance      {i:.3} m (ratio {r:.4})"),
            _ => println!("ideal distance      - (road not uniform)"),
        }
        if let Some(e) = m.slip_rmse {
            println!("slip rmse           {e:.4}");
        }
        println!("lock time >15 km/h  {:.3} s", m.lock_time_s);
        println!("mu utilisation      {:.4}", m.mu_utilisation);
        for (i, s) in m.segments.iter().enumerate() {
            let f = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.4}"));
            println!(
                "segment {} {:<16} from {} s: peak mu {:.4}, mu_hat mean {} (std {}), true mu {}",
                i + 1,
                s.surface,
                f(s.start_s),
                s.mu_peak,
                f(s.mu_hat_mean),
                f(s.mu_hat_std),
                f(s.mu_mean)
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
