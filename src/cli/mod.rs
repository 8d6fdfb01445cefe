//! One module per subcommand. Each owns its clap `Args` and a `run` that maps
//! library errors to messages; exit codes are chosen in one place below.

pub mod check_config;
pub mod dbc;
pub mod decode;
pub mod dtc;
pub mod lockstep;
pub mod monitor;
pub mod replay;
pub mod report;
pub mod run;
pub mod sim;
pub mod uds_serve;

use std::process::ExitCode;

/// Exit codes, following sysexits(3) where one fits, so that systemd and
/// scripts can tell a bad configuration from a runtime failure.
pub const EXIT_USAGE: u8 = 64; // EX_USAGE
pub const EXIT_DATAERR: u8 = 65; // EX_DATAERR: bad DBC, scenario or config contents
pub const EXIT_NOINPUT: u8 = 66; // EX_NOINPUT: a file could not be opened
pub const EXIT_UNAVAILABLE: u8 = 69; // EX_UNAVAILABLE: CAN interface missing
pub const EXIT_SOFTWARE: u8 = 70; // EX_SOFTWARE
pub const EXIT_TEMPFAIL: u8 = 75; // EX_TEMPFAIL: a restart was asked for (UDS ECUReset)
pub const EXIT_CONFIG: u8 = 78; // EX_CONFIG

/// Picks the exit code for an error by looking for a [`CodedError`] in its
/// chain; anything unrecognised is a generic failure (1).
pub fn exit_code_for(e: &anyhow::Error) -> ExitCode {
    for cause in e.chain() {
        if let Some(coded) = cause.downcast_ref::<CodedError>() {
            return ExitCode::from(coded.code);
        }
    }
    ExitCode::from(1)
}

/// An error message together with the exit code it should produce. Displays
/// as the message alone, so the code does not leak into what the user reads.
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub struct CodedError {
    pub code: u8,
    pub message: String,
}

/// `anyhow::Error` carrying `code`, with `e` as the message.
pub fn coded<E>(code: u8, e: E) -> anyhow::Error
where
    E: std::fmt::Display,
{
    anyhow::Error::new(CodedError {
        code,
        message: e.to_string(),
    })
}
