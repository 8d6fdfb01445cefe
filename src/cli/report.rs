//! `absd report CAPTURE [--config FILE] -o report.html`: one self-contained HTML page with SVG
//! plots of what absd did in a capture (see `absd::report` for where each curve comes from).

use std::path::PathBuf;
use std::process::ExitCode;

use super::replay::{load_capture, CaptureArgs, CaptureFormat};
use super::{coded, EXIT_CONFIG, EXIT_DATAERR, EXIT_NOINPUT};

#[derive(clap::Args)]
pub struct Args {
    /// The capture: candump -L, candump's default format, or Vector ASC.
    capture: PathBuf,
    /// The configuration absd ran with (names, DBC, wheel radii, trigger mode).
    #[arg(long, default_value = absd::config::DEFAULT_PATH)]
    config: PathBuf,
    /// The HTML file to write.
    #[arg(short = 'o', long, value_name = "FILE")]
    output: PathBuf,
    /// Capture format.
    #[arg(long, value_enum, default_value_t = CaptureFormat::Auto)]
    format: CaptureFormat,
    /// The interface (candump) or channel (ASC) to report on when the capture has several.
    #[arg(long)]
    iface: Option<String>,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let r = super::run::load_resolved(&args.config)?;
    let timer = r.config.loop_.trigger == absd::config::Trigger::Timer;
    let cap = load_capture(
        &CaptureArgs {
            path: args.capture.clone(),
            format: args.format,
            iface: args.iface.clone(),
        },
        timer,
    )?;
    let d = absd::report::collect(
        &r,
        &cap,
        &args.capture.display().to_string(),
        &args.config.display().to_string(),
    )
    .map_err(|e| match e {
        absd::report::ReportError::Core(_) => coded(EXIT_CONFIG, e),
        _ => coded(EXIT_DATAERR, e),
    })?;
    let html = absd::report::render(&d).map_err(|e| coded(EXIT_DATAERR, e))?;
    std::fs::write(&args.output, &html)
        .map_err(|e| coded(EXIT_NOINPUT, format!("{}: {e}", args.output.display())))?;
    let s = &d.summary;
    eprintln!(
        "report: {} ({} kB): {} steps, stop distance {}, {} fault(s) reported",
        args.output.display(),
        html.len() / 1024,
        d.steps,
        s.stop_distance_m
            .map_or("– (no stop)".into(), |m| format!("{m:.2} m")),
        d.faults.len()
    );
    Ok(ExitCode::SUCCESS)
}
