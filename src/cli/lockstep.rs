//! `absd lockstep --config FILE`: absd's control step over a pipe, for a
//! simulator that runs in lockstep with it (software in the loop).
//!
//! Why a pipe and not a bus: on a machine without SocketCAN (or in a test
//! that must not depend on machine speed) a simulator still needs the real
//! absd, not a copy of its law. The frames are candump -L lines, so the same
//! text can be replayed, decoded and diffed with the usual tools. Each line
//! on stdin is one received frame, published with its timestamp as the
//! receive thread publishes it. When a step runs depends on the config's
//! `[loop] trigger`, as in the daemon:
//!
//! - `"frame"`: every accepted WHEEL_SPEEDS sample (the configured trigger
//!   message) runs one step of the daemon's own wiring
//!   ([`absd::runtime::offline::FrameStepper`], exactly as `trigger = "frame"`
//!   runs it), stamped with the trigger frame's time. Input ages count in
//!   steps, so the result depends only on the frames.
//! - `"timer"`: the simulator is the clock. A line `tick <t>` (seconds) runs
//!   one step at time t, as the daemon's timer would at that deadline, on
//!   whatever was published before it: a car that sends its wheel speeds at
//!   100 Hz against a 1 kHz loop. Every tick is answered, after the step's
//!   frames, by `tock <t>`, since a step may send nothing (a withheld
//!   command) and the simulator must still know it is done. A tick line with
//!   a frame-mode config is an error (the line is reported and skipped), and
//!   a timer-mode config whose input had lines but no tick at all says so at
//!   the end and exits 65: a switch that does nothing is an error, not a
//!   silent default.
//!
//! What a step sends is written to stdout at once (command first, then the
//! status pages) and flushed, so the simulator can wait for it before its
//! next step. Bad lines are reported on stderr with their line number and
//! skipped, as `absd decode` does; fault transitions go to stderr as one line
//! each. At end of input a summary goes to stderr and absd exits 0.

use absd::candump;
use absd::runtime::offline::FrameStepper;
use absd::runtime::telemetry::{describe_transition, Event};
use std::io::{BufRead, BufWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use super::{coded, EXIT_CONFIG, EXIT_DATAERR};

#[derive(clap::Args)]
pub struct Args {
    /// Configuration file (as for `absd run`; the [can] and [realtime] tables are not used).
    #[arg(long, default_value = absd::config::DEFAULT_PATH)]
    config: PathBuf,
    /// Interface name written in the output lines (default: the config's can.iface).
    #[arg(long, value_name = "NAME")]
    iface: Option<String>,
}

/// What a line of input is.
enum Line<'a> {
    Frame(absd::candump::Record<'a>),
    Tick(f64),
    Nothing,
}

fn parse(text: &str) -> Result<Line<'_>, String> {
    if let Some(rest) = text.trim().strip_prefix("tick") {
        let t: f64 = rest
            .trim()
            .parse()
            .map_err(|_| format!("malformed tick line: bad time '{}'", rest.trim()))?;
        if !t.is_finite() || t < 0.0 {
            return Err(format!("malformed tick line: time {t} is not a time"));
        }
        return Ok(Line::Tick(t));
    }
    match candump::parse_line(text).map_err(|e| e.to_string())? {
        Some(rec) => Ok(Line::Frame(rec)),
        None => Ok(Line::Nothing),
    }
}

fn ns(t: f64) -> u64 {
    if t > 0.0 {
        (t * 1e9).round() as u64
    } else {
        0
    }
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let r = super::run::load_resolved(&args.config)?;
    let iface = args.iface.unwrap_or_else(|| r.config.can.iface.clone());
    let timer = r.config.loop_.trigger == absd::config::Trigger::Timer;
    let mut stepper = FrameStepper::new(&r).map_err(|e| coded(EXIT_CONFIG, e))?;
    let stdin = std::io::stdin();
    let mut input = stdin.lock();
    let mut out = BufWriter::with_capacity(1 << 12, std::io::stdout().lock());
    let mut err = BufWriter::new(std::io::stderr().lock());
    let mut buf = Vec::with_capacity(256);
    let (mut lineno, mut bad_lines, mut ticks) = (0u64, 0u64, 0u64);
    loop {
        buf.clear();
        if input.read_until(b'\n', &mut buf)? == 0 {
            break;
        }
        lineno += 1;
        let line = match std::str::from_utf8(&buf)
            .map_err(|_| "malformed line: not UTF-8 text".to_string())
            .and_then(parse)
        {
            Ok(Line::Tick(_)) if !timer => Err(
                "a tick line, but the config's [loop] trigger is \"frame\": frame mode steps on \
                 WHEEL_SPEEDS frames, not on ticks"
                    .to_string(),
            ),
            other => other,
        };
        let line = match line {
            Ok(l) => l,
            Err(e) => {
                bad_lines += 1;
                writeln!(err, "line {lineno}: {e}; skipped")?;
                err.flush()?;
                continue;
            }
        };
        let mut log = |e: Event| {
            if let Event::Input {
                input,
                transition,
                at_step,
                ..
            } = e
            {
                if let Some(text) = describe_transition(input, transition) {
                    let _ = writeln!(err, "step {at_step}: {text}");
                }
            }
        };
        let (t, step) = match line {
            Line::Nothing => continue,
            Line::Tick(t) => {
                ticks += 1;
                (t, Some(stepper.step_at(ns(t), &mut log)))
            }
            Line::Frame(rec) => {
                let t = rec.t.unwrap_or(0.0);
                if timer {
                    stepper.publish(&rec.frame, ns(t));
                    continue;
                }
                (t, stepper.feed(&rec.frame, ns(t), &mut log))
            }
        };
        let Some(step) = step else { continue };
        for f in step.command.iter().chain(step.status.iter().flatten()) {
            writeln!(out, "{}", candump::format_log_line(t, &iface, f))?;
        }
        if timer {
            writeln!(out, "tock {t:.6}")?;
        }
        out.flush()?;
        err.flush()?;
    }
    out.flush()?;
    let c = stepper.counters();
    use std::sync::atomic::Ordering::Relaxed;
    if timer && ticks == 0 {
        writeln!(
            err,
            "absd lockstep: the config's [loop] trigger is \"timer\" but the input had no tick lines: \
             no step ran (write `tick <seconds>` after each step's frames)"
        )?;
    }
    writeln!(
        err,
        "absd lockstep: {lineno} lines ({bad_lines} malformed), {} steps, {} commands, {} withheld, {} input frames rejected",
        c.steps.load(Relaxed),
        c.commands_sent.load(Relaxed),
        c.commands_withheld.load(Relaxed),
        c.rx_rejected(),
    )?;
    err.flush()?;
    if timer && ticks == 0 && lineno > 0 {
        return Ok(ExitCode::from(EXIT_DATAERR));
    }
    Ok(ExitCode::SUCCESS)
}
