//! `absd run`: the daemon. The lifecycle (waiting for the interface, READY=1,
//! the watchdog, signals, reload, the hand-back) is `runtime::service`; this
//! is the binary edge: arguments in, an exit code out. A bad configuration
//! or a required real-time option that cannot be had exits 78 (EX_CONFIG:
//! restarting cannot fix it, and the unit's RestartPreventExitStatus=78
//! stops systemd from trying), a missing interface with waiting off 69
//! (EX_UNAVAILABLE: Restart=on-failure retries), an ECUReset from a UDS
//! tester 75 (EX_TEMPFAIL, after the hand-back: Restart=on-failure starts
//! absd again), anything else 70.

use super::{coded, EXIT_CONFIG, EXIT_SOFTWARE, EXIT_TEMPFAIL, EXIT_UNAVAILABLE};
use absd::config::{self, Resolved};
use absd::runtime::service::{self, ServiceError, ServiceOptions};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct Args {
    /// Configuration file.
    #[arg(long, default_value = config::DEFAULT_PATH)]
    config: PathBuf,
    /// Exit with 69 if the CAN interface cannot be opened, instead of retrying.
    #[arg(long)]
    exit_on_missing_interface: bool,
}

/// Loads and resolves a config; errors carry exit code 78.
pub fn load_resolved(path: &std::path::Path) -> anyhow::Result<Resolved> {
    service::load(path).map_err(|e| coded(EXIT_CONFIG, e))
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let opts = ServiceOptions {
        config_path: args.config,
        exit_on_missing_interface: args.exit_on_missing_interface,
    };
    match service::run(opts) {
        Ok(()) => Ok(ExitCode::SUCCESS),
        Err(e) => {
            let code = match e {
                ServiceError::Config(_) | ServiceError::Realtime(_) => EXIT_CONFIG,
                ServiceError::Unavailable(_) => EXIT_UNAVAILABLE,
                ServiceError::Internal(_) => EXIT_SOFTWARE,
                ServiceError::ResetRequested => EXIT_TEMPFAIL,
            };
            Err(coded(code, e))
        }
    }
}
