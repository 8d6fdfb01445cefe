//! `absd dtc --state-dir DIR`: prints the fault memory that `diag::store`
//! keeps there (issue 19), offline, as a workshop would read it after the
//! drive: each DTC that failed since the last clear, its ISO 14229-1 status
//! byte spelt out, occurrences and the freeze frame of its first failure.
//! Read-only: a bad file is reported (exit 65) and left where it is; only
//! the daemon's own load moves a bad file aside.

use absd::diag::dtc::code_text;
use absd::diag::memory::{status, FaultMemory};
use absd::diag::store::{decode, FILE_NAME, MAX_FILE_BYTES};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct Args {
    /// The directory of the fault memory (systemd's StateDirectory=absd).
    #[arg(long, default_value = "/var/lib/absd")]
    state_dir: PathBuf,
    /// Also list the DTCs whose tests ran and passed (status without a failure).
    #[arg(long)]
    all: bool,
}

/// The status byte's set bits by their ISO 14229-1 names.
fn status_names(s: u8) -> String {
    const NAMES: [(u8, &str); 8] = [
        (status::TEST_FAILED, "testFailed"),
        (
            status::TEST_FAILED_THIS_OPERATION_CYCLE,
            "testFailedThisOperationCycle",
        ),
        (status::PENDING_DTC, "pendingDTC"),
        (status::CONFIRMED_DTC, "confirmedDTC"),
        (
            status::TEST_NOT_COMPLETED_SINCE_LAST_CLEAR,
            "testNotCompletedSinceLastClear",
        ),
        (
            status::TEST_FAILED_SINCE_LAST_CLEAR,
            "testFailedSinceLastClear",
        ),
        (
            status::TEST_NOT_COMPLETED_THIS_OPERATION_CYCLE,
            "testNotCompletedThisOperationCycle",
        ),
        (
            status::WARNING_INDICATOR_REQUESTED,
            "warningIndicatorRequested",
        ),
    ];
    let v: Vec<&str> = NAMES
        .iter()
        .filter(|(b, _)| s & b != 0)
        .map(|(_, n)| *n)
        .collect();
    if v.is_empty() {
        "none".into()
    } else {
        v.join(", ")
    }
}

fn opt(v: f64, unit: &str) -> String {
    if v.is_finite() {
        format!("{v:.3}{unit}")
    } else {
        "?".into()
    }
}

/// The memory as text, one block per DTC.
pub fn render(m: &FaultMemory, all: bool) -> String {
    let mut out = format!("operation cycle {}\n", m.operation_cycle());
    let mut n = 0;
    for (dtc, s) in m.supported() {
        let record = m.record(dtc);
        if record.is_none() && !all {
            continue;
        }
        n += 1;
        out += &format!(
            "{} (0x{:06X}) {}: status 0x{s:02X} ({})\n",
            code_text(dtc.number()),
            dtc.number(),
            dtc.name(),
            status_names(s)
        );
        if let Some(r) = record {
            let f = r.freeze_frame.values();
            out += &format!(
                "  occurrences {}, first in cycle {}; freeze frame: v_ref {}, wheels [{}], slip [{}], mu [{}], command [{}], driver {}, mode {}\n",
                r.occurrences,
                r.first_failure_cycle,
                opt(f.v_ref_mps, " m/s"),
                f.wheel_mps.map(|v| opt(v, "")).join(", "),
                f.slip.map(|v| opt(v, "")).join(", "),
                f.mu_hat.map(|v| opt(v, "")).join(", "),
                f.command_bar.map(|v| opt(v, "")).join(", "),
                opt(f.driver_bar, " bar"),
                f.mode
            );
        }
    }
    if n == 0 {
        out += "no DTC stored\n";
    }
    out
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let m = load(&args.state_dir)?;
    print!("{}", render(&m, args.all));
    Ok(ExitCode::SUCCESS)
}

/// The fault memory stored in `dir` (none stored: an empty memory), read
/// only; the error carries the exit code and names the file.
pub fn load(dir: &std::path::Path) -> anyhow::Result<FaultMemory> {
    let path = dir.join(FILE_NAME);
    Ok(match absd::files::read_regular(&path, MAX_FILE_BYTES) {
        Ok(bytes) => decode(&bytes).map_err(|e| {
            super::coded(
                super::EXIT_DATAERR,
                format!("{}: not a fault memory absd can read: {e}", path.display()),
            )
        })?,
        Err(e) if e.is_not_found() => FaultMemory::new(),
        Err(e) => {
            return Err(super::coded(
                super::EXIT_NOINPUT,
                format!("{}: {e}", path.display()),
            ))
        }
    })
}

/// The confirmed DTCs of a memory, one short text each (`absd monitor`).
pub fn confirmed(m: &FaultMemory) -> Vec<String> {
    m.supported()
        .filter(|(_, s)| s & status::CONFIRMED_DTC != 0)
        .map(|(dtc, _)| {
            let n = m.record(dtc).map_or(0, |r| r.occurrences);
            format!("{} {} (×{n})", code_text(dtc.number()), dtc.name())
        })
        .collect()
}
