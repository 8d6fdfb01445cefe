//! `absd lockstep --config FILE`: absd's control step over a pipe, for a
//! simulator that runs in lockstep with it (software in the loop).
//!
//! Why a pipe and not a bus: on a machine without SocketCAN (or in a test
//! that must not depend on machine speed) a simulator still needs the real
//! absd, not a copy of its law. The frames are candump -L lines, so the same
//! text can be replayed, decoded and diffed with the usual tools. Each line
//! on stdin is one received frame; every accepted WHEEL_SPEEDS sample (the
//! configured trigger message) runs one step of the daemon's own wiring
//! ([`absd::runtime::offline::FrameStepper`], exactly as `trigger = "frame"`
//! runs it), and what that step sends is written to stdout at once (command
//! first, then the status pages), stamped with the trigger frame's time, and
//! flushed, so the simulator can wait for the command before its next step.
//! Input ages count in steps, so the result depends only on the frames.
//!
//! Bad lines are reported on stderr with their line number and skipped, as
//! `absd decode` does; fault transitions go to stderr as one line each. At
//! end of input a summary goes to stderr and absd exits 0.

use absd::candump;
use absd::runtime::offline::FrameStepper;
use absd::runtime::telemetry::{describe_transition, Event};
use std::io::{BufRead, BufWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use super::{coded, EXIT_CONFIG};

#[derive(clap::Args)]
pub struct Args {
    /// Configuration file (as for `absd run`; the [can] and [realtime] tables are not used).
    #[arg(long, default_value = absd::config::DEFAULT_PATH)]
    config: PathBuf,
    /// Interface name written in the output lines (default: the config's can.iface).
    #[arg(long, value_name = "NAME")]
    iface: Option<String>,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let r = super::run::load_resolved(&args.config)?;
    let iface = args.iface.unwrap_or_else(|| r.config.can.iface.clone());
    let mut stepper = FrameStepper::new(&r).map_err(|e| coded(EXIT_CONFIG, e))?;
    let stdin = std::io::stdin();
    let mut input = stdin.lock();
    let mut out = BufWriter::with_capacity(1 << 12, std::io::stdout().lock());
    let mut err = BufWriter::new(std::io::stderr().lock());
    let mut buf = Vec::with_capacity(256);
    let (mut lineno, mut bad_lines) = (0u64, 0u64);
    loop {
        buf.clear();
        if input.read_until(b'\n', &mut buf)? == 0 {
            break;
        }
        lineno += 1;
        let rec = match std::str::from_utf8(&buf)
            .map_err(|_| "malformed line: not UTF-8 text".to_string())
            .and_then(|l| candump::parse_line(l).map_err(|e| e.to_string()))
        {
            Ok(Some(rec)) => rec,
            Ok(None) => continue,
            Err(e) => {
                bad_lines += 1;
                writeln!(err, "line {lineno}: {e}; skipped")?;
                err.flush()?;
                continue;
            }
        };
        let t = rec.t.unwrap_or(0.0);
        let stamp_ns = if t > 0.0 { (t * 1e9) as u64 } else { 0 };
        let mut log = |e: Event| {
            if let Event::Input {
                input,
                transition,
                at_step,
            } = e
            {
                if let Some(text) = describe_transition(input, transition) {
                    let _ = writeln!(err, "step {at_step}: {text}");
                }
            }
        };
        if let Some(step) = stepper.feed(&rec.frame, stamp_ns, &mut log) {
            for f in step.command.iter().chain(step.status.iter().flatten()) {
                writeln!(out, "{}", candump::format_log_line(t, &iface, f))?;
            }
            out.flush()?;
            err.flush()?;
        }
    }
    out.flush()?;
    let c = stepper.counters();
    use std::sync::atomic::Ordering::Relaxed;
    writeln!(
        err,
        "absd lockstep: {lineno} lines ({bad_lines} malformed), {} steps, {} commands, {} withheld, {} input frames rejected",
        c.steps.load(Relaxed),
        c.commands_sent.load(Relaxed),
        c.commands_withheld.load(Relaxed),
        c.rx_rejected(),
    )?;
    err.flush()?;
    Ok(ExitCode::SUCCESS)
}
