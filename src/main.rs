//! The `absd` command line. This is the binary edge: errors become anyhow
//! messages and exit codes here, never inside the library.

mod cli;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "absd",
    version,
    about = "Anti-lock braking service daemon for SocketCAN"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Decode candump output (stdin) with a DBC file.
    Decode(cli::decode::Args),
    /// List the messages and signals of a DBC file.
    Dbc(cli::dbc::Args),
    /// Run an offline closed-loop braking simulation from a scenario file.
    Sim(cli::sim::Args),
    /// Run the daemon on a CAN interface.
    Run(cli::run::Args),
    /// Validate a daemon configuration file without running.
    CheckConfig(cli::check_config::Args),
    /// Run the control step on candump -L lines from stdin (a simulator's pipe, no socket).
    Lockstep(cli::lockstep::Args),
    /// Replay a capture through absd's own control step; --compare checks it against the capture.
    Replay(cli::replay::Args),
    /// Write an HTML report with plots of what absd did in a capture.
    Report(cli::report::Args),
    /// Watch absd on a bus or in a capture: a read-only terminal view at 10 Hz.
    Monitor(cli::monitor::Args),
    /// Print the stored fault memory (DTCs, status, freeze frames) of a state directory.
    Dtc(cli::dtc::Args),
    /// Serve a stored fault memory over UDS (ISO-TP) without the control loop: a bench tool.
    UdsServe(cli::uds_serve::Args),
}

fn main() -> ExitCode {
    // clap exits with 2 on a usage error; absd uses sysexits' EX_USAGE (64) like
    // its other codes, so scripts and systemd see one convention.
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let usage_error = e.use_stderr();
            let _ = e.print();
            return if usage_error {
                ExitCode::from(cli::EXIT_USAGE)
            } else {
                ExitCode::SUCCESS
            };
        }
    };
    let result = match cli.command {
        Command::Decode(a) => cli::decode::run(a),
        Command::Dbc(a) => cli::dbc::run(a),
        Command::Sim(a) => cli::sim::run(a),
        Command::Run(a) => cli::run::run(a),
        Command::CheckConfig(a) => cli::check_config::run(a),
        Command::Lockstep(a) => cli::lockstep::run(a),
        Command::Monitor(a) => cli::monitor::run(a),
        Command::Replay(a) => cli::replay::run(a),
        Command::Report(a) => cli::report::run(a),
        Command::Dtc(a) => cli::dtc::run(a),
        Command::UdsServe(a) => cli::uds_serve::run(a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("absd: error: {e:#}");
            cli::exit_code_for(&e)
        }
    }
}
