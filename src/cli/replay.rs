//! `absd replay --config FILE CAPTURE`: what absd commands on the inputs of a capture.
//!
//! Why it can be exact: the replay runs the daemon's own receive checks and control step
//! ([`absd::runtime::offline::FrameStepper`]), not a copy. In `trigger = "frame"` each accepted
//! trigger sample (WHEEL_SPEEDS) is one step and input ages count in steps, so the frames alone
//! decide what absd sent: the replay of a capture of a frame-mode run is bit-identical to what
//! the live daemon sent, and `--compare` checks that frame by frame.
//!
//! Timer-mode captures (`trigger = "timer"`) are replayed with the capture's timestamps as the
//! clock: the control deadlines are reconstructed from the recorded commands' times (their
//! phase on the period grid), and each step sees the input frames captured before the command
//! it produced. That is close but cannot be exact, because the capture does not hold what the
//! daemon's decisions depended on: when its receive thread published a frame and when the loop
//! read the snapshot (a frame captured within microseconds of a step may have been seen one step
//! earlier or later), the loop's own CLOCK_MONOTONIC deadlines (input timeouts are measured on
//! it), and which periods it missed (overruns). The summary says how close it came.
//!
//! With `--what-if FILE` or `--set key=value` the replay shows what another configuration would
//! have commanded on the same inputs. That is open loop: the inputs are what the vehicle did
//! under the recorded commands, not under these, and the output says so.
//!
//! Outputs are `candump -L` lines stamped with the time of the frame that triggered the step, so
//! `absd decode` and cantools read them. Frames of identifiers absd does not read are ignored,
//! as the daemon's kernel filter drops them, and counted in the summary.

use absd::candump::format_log_line;
use absd::capture::observe::{Observation, Observer};
use absd::capture::{self, timer, Capture, CaptureError, Captured, Format};
use absd::config::{self, resolve::Resolved, EnvSource, Trigger};
use absd::frame::Frame;
use absd::runtime::core::StepOutputs;
use absd::runtime::offline::FrameStepper;
use absd::runtime::telemetry::{describe_transition, Event};
use embedded_can::Frame as _;
use std::collections::HashMap;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use super::{coded, EXIT_CONFIG, EXIT_DATAERR, EXIT_NOINPUT, EXIT_USAGE};

/// `--format` of the commands that read captures.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum CaptureFormat {
    /// Detect from the contents.
    Auto,
    /// candump -L, or the default candump format with or without -t.
    Candump,
    /// Vector ASC.
    Asc,
}

impl CaptureFormat {
    fn lib(self) -> Option<Format> {
        match self {
            CaptureFormat::Auto => None,
            CaptureFormat::Candump => Some(Format::Candump),
            CaptureFormat::Asc => Some(Format::Asc),
        }
    }
}

/// Where a capture comes from.
pub struct CaptureArgs {
    pub path: PathBuf,
    pub format: CaptureFormat,
    pub iface: Option<String>,
}

/// Reads a capture and narrows it to one interface; `need_time`: every frame must have a
/// timestamp. Exit 66 for a missing file, 65 for bad contents.
pub fn load_capture(a: &CaptureArgs, need_time: bool) -> anyhow::Result<Capture> {
    let origin = a.path.display().to_string();
    let mut cap = capture::read_file(&a.path, a.format.lib()).map_err(|e| {
        let code = match &e {
            CaptureError::Io { .. } => EXIT_NOINPUT,
            _ => EXIT_DATAERR,
        };
        coded(code, e)
    })?;
    if cap.frames.is_empty() {
        return Err(coded(EXIT_DATAERR, CaptureError::Empty { origin }));
    }
    cap.select_iface(a.iface.as_deref(), &origin)
        .map_err(|e| coded(EXIT_DATAERR, e))?;
    if need_time {
        if let Some(c) = cap.frames.iter().find(|c| c.t.is_none()) {
            return Err(coded(
                EXIT_DATAERR,
                format!(
                    "{origin}: line {}: no timestamp; this needs a timed capture (candump -L or -t)",
                    c.line
                ),
            ));
        }
    }
    Ok(cap)
}

#[derive(clap::Args)]
pub struct Args {
    /// The configuration absd ran with when the capture was taken (environment overrides
    /// ABSD__SECTION__KEY apply, as for `absd run`).
    #[arg(long, default_value = absd::config::DEFAULT_PATH)]
    config: PathBuf,
    /// The capture: candump -L, candump's default format, or Vector ASC.
    capture: PathBuf,
    /// Capture format.
    #[arg(long, value_enum, default_value_t = CaptureFormat::Auto)]
    format: CaptureFormat,
    /// The interface (candump) or channel (ASC) to replay when the capture has several.
    #[arg(long)]
    iface: Option<String>,
    /// Check the replayed frames against the command and status frames recorded in the
    /// capture: first difference, count; exit status 1 on any difference.
    #[arg(long)]
    compare: bool,
    /// What another configuration would have commanded on the same inputs (open loop).
    #[arg(long, value_name = "FILE")]
    what_if: Option<PathBuf>,
    /// Override a key of the what-if configuration (of --config without --what-if), e.g.
    /// controller.k1=500; repeatable. Makes the replay open loop.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Write the replayed frames here instead of standard output.
    #[arg(short = 'o', long, value_name = "FILE")]
    output: Option<PathBuf>,
    /// Print the supervisor's fault and recovery transitions (one line each) on stderr.
    #[arg(long)]
    events: bool,
}

/// `--set controller.k1=500` as the environment override the config loader understands.
fn set_to_env(s: &str) -> anyhow::Result<(String, String)> {
    let (k, v) = s.split_once('=').ok_or_else(|| {
        coded(
            EXIT_USAGE,
            format!("--set `{s}`: expected KEY=VALUE, e.g. controller.k1=500"),
        )
    })?;
    let k = k.trim();
    if k.is_empty()
        || !k
            .split('.')
            .all(|p| !p.is_empty() && p.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_'))
    {
        return Err(coded(
            EXIT_USAGE,
            format!("--set `{s}`: the key must be a dotted config key such as controller.k1"),
        ));
    }
    Ok((
        format!("ABSD__{}", k.replace('.', "__").to_ascii_uppercase()),
        v.trim().to_string(),
    ))
}

/// The what-if configuration: `file` with the process's ABSD__ overrides and `sets` on top.
fn load_what_if(file: &Path, sets: &[String]) -> anyhow::Result<Resolved> {
    let mut env: HashMap<String, String> = std::env::vars()
        .filter(|(k, _)| k.starts_with("ABSD__"))
        .collect();
    for s in sets {
        let (k, v) = set_to_env(s)?;
        env.insert(k, v);
    }
    let origin = format!(
        "{}{}",
        file.display(),
        if sets.is_empty() {
            String::new()
        } else {
            format!(" with --set {}", sets.join(" --set "))
        }
    );
    let loaded = config::load(file, EnvSource::Map(env)).map_err(|e| {
        coded(
            EXIT_CONFIG,
            format!(
                "{origin}: {}",
                e.to_string()
                    .replacen(&format!("{}: ", file.display()), "", 1)
            ),
        )
    })?;
    config::resolve(&loaded).map_err(|e| coded(EXIT_CONFIG, e))
}

/// One output frame: recorded in the capture or produced by the replay.
#[derive(Clone, Copy)]
struct Out {
    frame: Frame,
    /// Capture line (recorded) or of the triggering frame (replayed).
    line: u64,
    t: Option<f64>,
    /// Timer mode: the control step (deadline index) the frame belongs to.
    step: Option<i64>,
}

#[derive(Default)]
struct Streams {
    commands: Vec<Out>,
    status: Vec<Out>,
}

/// How the comparison went.
#[derive(Default)]
struct Comparison {
    compared_cmd: usize,
    compared_status: usize,
    differ: usize,
    first: Option<(u64, String)>,
    max_dp: Option<(f64, usize, u64)>,
    cmd_identical: usize,
    /// Commands equal apart from the alive counter and CRC.
    cmd_same_content: usize,
    /// Status frames equal apart from the alive counter and CRC.
    status_same_content: usize,
    missing: usize,
    /// Recorded frames after the last step's input that the replay did not produce.
    tail: usize,
}

impl Comparison {
    /// Keeps the difference earliest in the capture.
    fn note_first(&mut self, line: u64, msg: String) {
        if self.first.as_ref().is_none_or(|(l, _)| line < *l) {
            self.first = Some((line, msg));
        }
    }
}

/// The frame with its alive counter and CRC zeroed, to compare contents.
fn masked(f: &Frame, e2e: Option<&absd::dbc::E2eSpec>) -> Frame {
    let mut g = *f;
    if let Some(e) = e2e {
        for c in [e.counter, e.crc].into_iter().flatten() {
            let _ = c.encode_raw(g.data_mut(), 0);
        }
    }
    g
}

fn same(a: &Frame, b: &Frame) -> bool {
    a.raw_id() == b.raw_id() && a.is_extended() == b.is_extended() && a.data() == b.data()
}

fn text_of(o: &Out, iface: &str) -> String {
    let s = format_log_line(o.t.unwrap_or(0.0), iface, &o.frame);
    s.split_whitespace().last().unwrap_or("").to_string()
}

/// `absd replay`: load, replay, write the frames, summarise on stderr, compare if asked.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let r = super::run::load_resolved(&args.config)?;
    let open_loop = args.what_if.is_some() || !args.set.is_empty();
    let step_cfg = if open_loop {
        load_what_if(args.what_if.as_deref().unwrap_or(&args.config), &args.set)?
    } else {
        r.clone()
    };
    let timer = step_cfg.config.loop_.trigger == Trigger::Timer;
    let cap = load_capture(
        &CaptureArgs {
            path: args.capture.clone(),
            format: args.format,
            iface: args.iface.clone(),
        },
        timer,
    )?;
    let origin = args.capture.display().to_string();
    let iface = match cap.ifaces.first().map(String::as_str) {
        Some(s) if !s.is_empty() && cap.format == Some(Format::Candump) => s.to_string(),
        _ => step_cfg.config.can.iface.clone(),
    };
    let input_ids: Vec<(u32, bool)> = step_cfg.plan.filters();
    let (mut recorded, ignored) = split_recorded(&cap, &r, &input_ids);

    let mut err = std::io::stderr().lock();
    let replay = if timer {
        let ctx = TimerContext {
            step_cfg: &step_cfg,
            r: &r,
            cap: &cap,
            input_ids: &input_ids,
            iface: &iface,
            origin: &origin,
        };
        replay_on_recorded_deadlines(&ctx, &mut recorded)?
    } else {
        replay_frame_triggered(&step_cfg, &cap)?
    };
    write_replayed(&args, open_loop, &origin, &iface, &replay.streams)?;
    write_summary(&mut err, &args, open_loop, &replay, &cap, &ignored)?;
    if !args.compare {
        return Ok(ExitCode::SUCCESS);
    }
    let cmp = compare(
        &recorded,
        &replay.streams,
        &iface,
        &r,
        replay.last_trigger_line,
    );
    write_comparison(&mut err, &cmp)?;
    if cmp.compared_cmd + cmp.compared_status == 0 {
        return Err(coded(
            EXIT_DATAERR,
            format!("{origin}: --compare: the capture holds no command or status frame of absd"),
        ));
    }
    Ok(if cmp.differ == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// What one replay produced: the frames, the stepper (for its counters), the line of the last
/// step's input, the supervisor's transitions and how the time axis was made.
struct Replay {
    streams: Streams,
    stepper: FrameStepper,
    last_trigger_line: u64,
    events: Vec<String>,
    timing_note: String,
}

/// Per identifier absd neither reads nor sends: (first line, frames), for the summary.
type Ignored = HashMap<(u32, bool), (u64, u64)>;

/// The recorded frames that are absd's outputs (per the configuration absd ran with), and per
/// identifier absd neither reads nor sends its first line and frame count.
fn split_recorded(cap: &Capture, r: &Resolved, input_ids: &[(u32, bool)]) -> (Streams, Ignored) {
    let (cmd_id, status_id) = (
        (r.plan.command.id, r.plan.command.extended),
        r.plan.status.map(|s| (s.id, s.extended)),
    );
    let is_cmd = |f: &Frame| (f.raw_id(), f.is_extended()) == cmd_id;
    let is_status = |f: &Frame| Some((f.raw_id(), f.is_extended())) == status_id;
    let mut recorded = Streams::default();
    let mut ignored: Ignored = HashMap::new();
    for c in &cap.frames {
        let key = (c.frame.raw_id(), c.frame.is_extended());
        let out = Out {
            frame: c.frame,
            line: c.line,
            t: c.t,
            step: None,
        };
        if is_cmd(&c.frame) {
            recorded.commands.push(out);
        } else if is_status(&c.frame) {
            recorded.status.push(out);
        } else if !input_ids.contains(&key) {
            ignored.entry(key).or_insert((c.line, 0)).1 += 1;
        }
    }
    (recorded, ignored)
}

/// What the timer-mode replay reads: both configurations, the capture, the input identifiers,
/// and the interface and origin the comparison and errors name.
struct TimerContext<'a> {
    step_cfg: &'a Resolved,
    r: &'a Resolved,
    cap: &'a Capture,
    input_ids: &'a [(u32, bool)],
    iface: &'a str,
    origin: &'a str,
}

/// Timer mode: the deadlines from the recorded outputs' times (each recorded output gets its
/// step), then the replay with the receive delay that reproduces the most commands.
fn replay_on_recorded_deadlines(
    ctx: &TimerContext,
    recorded: &mut Streams,
) -> anyhow::Result<Replay> {
    let (step_cfg, origin) = (ctx.step_cfg, ctx.origin);
    let period_ns = step_cfg.plan.period_ns.max(1);
    let outputs: Vec<timer::Output> = {
        let mut v: Vec<timer::Output> = recorded
            .commands
            .iter()
            .map(|o| (o, true))
            .chain(recorded.status.iter().map(|o| (o, false)))
            .filter_map(|(o, command)| {
                o.t.map(|t| timer::Output {
                    line: o.line,
                    t,
                    command,
                })
            })
            .collect();
        v.sort_by_key(|o| o.line);
        v
    };
    let plan = timer::Plan::new(&outputs, period_ns, origin).map_err(|e| match e {
        CaptureError::Empty { .. } => coded(
            EXIT_DATAERR,
            format!(
                "{origin}: trigger = \"timer\" but the capture holds no command or status \
                 frame of absd to take the step times from"
            ),
        ),
        e => coded(EXIT_DATAERR, e),
    })?;
    for o in recorded
        .commands
        .iter_mut()
        .chain(recorded.status.iter_mut())
    {
        o.step = o.t.map(|t| plan.index(t));
    }
    let inputs: Vec<&Captured> = ctx
        .cap
        .frames
        .iter()
        .filter(|c| {
            ctx.input_ids
                .contains(&(c.frame.raw_id(), c.frame.is_extended()))
        })
        .collect();
    // How long after candump saw a frame absd's loop could use it is not in the capture:
    // take the candidate delay that reproduces the most commands (content, not counter).
    let mut best: Option<(usize, f64, Streams, FrameStepper, u64, Vec<String>)> = None;
    for delay_us in RECEIVE_DELAYS_US {
        let mut st = FrameStepper::new(step_cfg).map_err(|e| coded(EXIT_CONFIG, e))?;
        let mut ev = Vec::new();
        let (streams, last) = replay_timer(&mut st, &inputs, &plan, delay_us * 1e-6, &mut ev);
        let score = compare(recorded, &streams, ctx.iface, ctx.r, last).cmd_same_content;
        if best.as_ref().is_none_or(|b| score > b.0) {
            best = Some((score, delay_us, streams, st, last, ev));
        }
    }
    let Some((_, delay_us, streams, stepper, last_trigger_line, events)) = best else {
        unreachable!("RECEIVE_DELAYS_US is not empty")
    };
    let timing_note = format!(
        "{}; receive delay taken as {delay_us:.0} us",
        plan.describe()
    );
    Ok(Replay {
        streams,
        stepper,
        last_trigger_line,
        events,
        timing_note,
    })
}

/// Frame mode: one step per accepted trigger sample, the capture's frames fed in order.
fn replay_frame_triggered(step_cfg: &Resolved, cap: &Capture) -> anyhow::Result<Replay> {
    let stamp = |t: Option<f64>| t.map_or(0, |t| (t.max(0.0) * 1e9) as u64);
    let mut events: Vec<String> = Vec::new();
    let mut stepper = FrameStepper::new(step_cfg).map_err(|e| coded(EXIT_CONFIG, e))?;
    let timing_note = format!(
        "frame trigger: one step per accepted {} sample, virtual time = steps x {} ms",
        step_cfg
            .plan
            .slots
            .get(step_cfg.plan.trigger_slot)
            .map_or("trigger", |s| s.name.as_str()),
        step_cfg.config.loop_.period_ms
    );
    let mut streams = Streams::default();
    let mut last = 0;
    {
        let mut on_event = event_sink(&mut events);
        for c in &cap.frames {
            if let Some(out) = stepper.feed(&c.frame, stamp(c.t), &mut on_event) {
                push(&mut streams, &out, c.line, c.t, None);
                last = c.line;
            }
        }
    }
    Ok(Replay {
        streams,
        stepper,
        last_trigger_line: last,
        events,
        timing_note,
    })
}

/// The replayed frames as `candump -L` lines (to `-o FILE` or stdout), interleaved as the
/// daemon sends them, under an open-loop banner when the configuration differs.
fn write_replayed(
    args: &Args,
    open_loop: bool,
    origin: &str,
    iface: &str,
    replayed: &Streams,
) -> anyhow::Result<()> {
    let sink: Box<dyn Write> = match &args.output {
        Some(p) => Box::new(
            std::fs::File::create(p)
                .map_err(|e| coded(EXIT_NOINPUT, format!("{}: {e}", p.display())))?,
        ),
        None => Box::new(std::io::stdout().lock()),
    };
    let mut w = BufWriter::with_capacity(1 << 16, sink);
    if open_loop {
        writeln!(
            w,
            "# open loop: what {} would have commanded on the inputs of {origin}; the inputs are \
             what the vehicle did under the recorded commands, not under these",
            args.what_if.as_deref().unwrap_or(&args.config).display()
        )?;
    }
    // Interleave as the daemon sends: per step the command, then the status pages.
    let (mut i, mut j) = (0, 0);
    while i < replayed.commands.len() || j < replayed.status.len() {
        let take_cmd = match (replayed.commands.get(i), replayed.status.get(j)) {
            (Some(c), Some(s)) => c.line <= s.line,
            (Some(_), None) => true,
            _ => false,
        };
        let o = if take_cmd {
            i += 1;
            &replayed.commands[i - 1]
        } else {
            j += 1;
            &replayed.status[j - 1]
        };
        let t = o.t.unwrap_or(0.0);
        writeln!(w, "{}", format_log_line(t, iface, &o.frame))?;
    }
    w.flush()?;
    Ok(())
}

/// The stderr summary of a replay: transitions (with --events), the open-loop warning, the
/// step counters, and the capture lines and identifiers left out.
fn write_summary(
    err: &mut impl Write,
    args: &Args,
    open_loop: bool,
    replay: &Replay,
    cap: &Capture,
    ignored: &Ignored,
) -> anyhow::Result<()> {
    let c = replay.stepper.counters();
    use std::sync::atomic::Ordering::Relaxed;
    if args.events {
        for e in &replay.events {
            writeln!(err, "replay: {e}")?;
        }
    }
    if open_loop {
        writeln!(
            err,
            "replay: OPEN LOOP: {} on the recorded inputs; the vehicle did not react to these commands",
            args.what_if.as_deref().unwrap_or(&args.config).display()
        )?;
    }
    writeln!(
        err,
        "replay: {}; {} steps, {} commands ({} withheld), {} status frames; {} input frames \
         rejected as the daemon would",
        replay.timing_note,
        c.steps.load(Relaxed),
        c.commands_sent.load(Relaxed),
        c.commands_withheld.load(Relaxed),
        c.status_sent.load(Relaxed),
        c.rx_rejected(),
    )?;
    if !cap.skipped.is_empty() {
        let s = &cap.skipped[0];
        writeln!(
            err,
            "replay: {} line(s) not data frames, left out (first: line {}: {})",
            cap.skipped.len(),
            s.line,
            s.why
        )?;
    }
    if !ignored.is_empty() {
        let mut v: Vec<_> = ignored.iter().collect();
        v.sort_by_key(|(_, (line, _))| *line);
        let n: u64 = v.iter().map(|(_, (_, n))| n).sum();
        let list: Vec<String> = v
            .iter()
            .take(5)
            .map(|((id, ext), (line, _))| {
                format!("0x{id:0w$X} (line {line})", w = if *ext { 8 } else { 3 })
            })
            .collect();
        writeln!(
            err,
            "replay: {n} frame(s) of {} identifier(s) absd neither reads nor sends, ignored as its \
             kernel filter drops them: {}{}",
            v.len(),
            list.join(", "),
            if v.len() > 5 { ", ..." } else { "" }
        )?;
    }
    Ok(())
}

/// The `--compare` lines on stderr: counts, how many identical, the first difference, frames
/// on one side only, the uncompared tail.
fn write_comparison(err: &mut impl Write, cmp: &Comparison) -> anyhow::Result<()> {
    let tail = cmp.tail;
    writeln!(
        err,
        "replay: compared {} frames ({} commands, {} status) with the capture: {} differ",
        cmp.compared_cmd + cmp.compared_status,
        cmp.compared_cmd,
        cmp.compared_status,
        cmp.differ
    )?;
    if cmp.compared_cmd > 0 {
        let (dp, wheel, line) = cmp.max_dp.unwrap_or((0.0, 0, 0));
        writeln!(
            err,
            "replay: commands bit-identical in {} of {} ({:.2} %), identical apart from alive counter \
             and CRC in {} ({:.2} %), status pages in {} of {}; largest pressure difference {dp:.1} bar{}",
            cmp.cmd_identical,
            cmp.compared_cmd,
            100.0 * cmp.cmd_identical as f64 / cmp.compared_cmd as f64,
            cmp.cmd_same_content,
            100.0 * cmp.cmd_same_content as f64 / cmp.compared_cmd as f64,
            cmp.status_same_content,
            cmp.compared_status,
            if dp > 0.0 {
                format!(" ({} at line {line})", absd::config::WHEEL_NAMES[wheel].to_uppercase())
            } else {
                String::new()
            }
        )?;
    }
    if let Some((_, f)) = &cmp.first {
        writeln!(err, "replay: first difference: {f}")?;
    }
    if cmp.missing > 0 {
        writeln!(
            err,
            "replay: {} frame(s) on one side only (counted as differences)",
            cmp.missing
        )?;
    }
    if tail > 0 {
        writeln!(
            err,
            "replay: {tail} recorded frame(s) after the last step's input not compared (idle or \
             shutdown hand-back steps: a capture cannot reproduce them)"
        )?;
    }
    Ok(())
}

/// Frame-by-frame comparison per stream (commands, status) in order. Recorded frames after the
/// last step's input that the replay did not produce are the daemon's idle/shutdown steps and
/// are left out.
fn compare(rec: &Streams, rep: &Streams, iface: &str, r: &Resolved, last_line: u64) -> Comparison {
    let mut cmp = Comparison::default();
    let mut obs = Observer::new(r);
    let mut pressures = |f: &Frame| match obs.observe(f) {
        Observation::Command(c) => Some(c.pressure_bar),
        _ => None,
    };
    for (rec_s, rep_s, is_cmd) in [
        (&rec.commands, &rep.commands, true),
        (&rec.status, &rep.status, false),
    ] {
        // Pairs in order; in timer mode within each control step.
        let mut pairs: Vec<(Option<&Out>, Option<&Out>)> = Vec::new();
        if rec_s.iter().chain(rep_s).all(|o| o.step.is_some()) {
            let mut by_step: std::collections::BTreeMap<i64, (Vec<&Out>, Vec<&Out>)> =
                Default::default();
            for o in rec_s {
                by_step.entry(o.step.unwrap_or(0)).or_default().0.push(o);
            }
            for o in rep_s {
                by_step.entry(o.step.unwrap_or(0)).or_default().1.push(o);
            }
            for (a, b) in by_step.values() {
                for k in 0..a.len().max(b.len()) {
                    pairs.push((a.get(k).copied(), b.get(k).copied()));
                }
            }
        } else {
            for k in 0..rec_s.len().max(rep_s.len()) {
                pairs.push((rec_s.get(k), rep_s.get(k)));
            }
        }
        for pair in pairs {
            match pair {
                (Some(a), Some(b)) => {
                    if is_cmd {
                        cmp.compared_cmd += 1;
                    } else {
                        cmp.compared_status += 1;
                    }
                    let equal = same(&a.frame, &b.frame);
                    let e2e = if is_cmd {
                        r.plan.command.e2e
                    } else {
                        r.plan.status.and_then(|s| s.e2e)
                    };
                    let content = same(
                        &masked(&a.frame, e2e.as_ref()),
                        &masked(&b.frame, e2e.as_ref()),
                    );
                    if is_cmd {
                        cmp.cmd_same_content += usize::from(content);
                    } else {
                        cmp.status_same_content += usize::from(content);
                    }
                    if is_cmd {
                        cmp.cmd_identical += usize::from(equal);
                        if let (Some(pa), Some(pb)) = (pressures(&a.frame), pressures(&b.frame)) {
                            for w in 0..4 {
                                let d = (pa[w] - pb[w]).abs();
                                if d.is_finite() && cmp.max_dp.is_none_or(|m| d > m.0) {
                                    cmp.max_dp = Some((d, w, a.line));
                                }
                            }
                        }
                    }
                    if !equal {
                        cmp.differ += 1;
                        let msg = format!(
                            "capture line {} (t {:.6}): recorded {}, replayed {}",
                            a.line,
                            a.t.unwrap_or(f64::NAN),
                            text_of(a, iface),
                            text_of(b, iface)
                        );
                        cmp.note_first(a.line, msg);
                    }
                }
                (Some(a), None) if a.line > last_line => cmp.tail += 1, // idle / shutdown steps
                (Some(a), None) => {
                    cmp.differ += 1;
                    cmp.missing += 1;
                    cmp.note_first(
                        a.line,
                        format!(
                            "capture line {}: recorded {} but the replay sent nothing more",
                            a.line,
                            text_of(a, iface)
                        ),
                    );
                }
                (None, Some(b)) => {
                    cmp.differ += 1;
                    cmp.missing += 1;
                    cmp.note_first(
                        b.line,
                        format!(
                            "the replay sent {} (step of capture line {}) that the capture does not hold",
                            text_of(b, iface),
                            b.line
                        ),
                    );
                }
                (None, None) => {}
            }
        }
    }
    cmp
}

/// Candidate delays (us) between candump's timestamp of an input frame and the moment absd's
/// loop could read it, tried in timer mode.
const RECEIVE_DELAYS_US: [f64; 7] = [0.0, 20.0, 50.0, 100.0, 200.0, 300.0, 500.0];

/// Collects the supervisor's transitions as text.
fn event_sink(events: &mut Vec<String>) -> impl FnMut(Event) + '_ {
    move |e: Event| {
        if let Event::Input {
            input,
            transition,
            at_step,
            ..
        } = e
        {
            if let Some(text) = describe_transition(input, transition) {
                events.push(format!("step {at_step}: {text}"));
            }
        }
    }
}

fn push(s: &mut Streams, out: &StepOutputs, line: u64, t: Option<f64>, step: Option<i64>) {
    if let Some(f) = out.command {
        s.commands.push(Out {
            frame: f,
            line,
            t,
            step,
        });
    }
    for f in out.status.iter().flatten() {
        s.status.push(Out {
            frame: *f,
            line,
            t,
            step,
        });
    }
}

/// Runs the timer-mode plan with one receive delay. Returns the outputs and the line of the
/// last input published.
fn replay_timer(
    stepper: &mut FrameStepper,
    inputs: &[&Captured],
    plan: &timer::Plan,
    delay_s: f64,
    events: &mut Vec<String>,
) -> (Streams, u64) {
    let mut streams = Streams::default();
    let mut on_event = event_sink(events);
    let mut last = 0;
    timer::replay(
        stepper,
        inputs,
        plan,
        delay_s,
        &mut on_event,
        |st, out, _, line| {
            push(&mut streams, out, line, Some(st.read_t), Some(st.n));
            last = line;
        },
    );
    (streams, last)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_maps_to_the_environment_override() {
        assert_eq!(
            set_to_env("controller.k1=500").unwrap(),
            ("ABSD__CONTROLLER__K1".into(), "500".into())
        );
        assert_eq!(
            set_to_env(" controller.slip_ref = adaptive").unwrap(),
            ("ABSD__CONTROLLER__SLIP_REF".into(), "adaptive".into())
        );
        for bad in ["k1", "=5", "controller..k1=5", "controller.k-1=5"] {
            assert!(set_to_env(bad).is_err(), "{bad}");
        }
    }
}
