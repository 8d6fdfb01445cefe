//! `absd monitor`: a read-only terminal view of absd on a bus (`--iface`) or in a capture
//! (`--capture`), redrawn at 10 Hz.
//!
//! Why it opens the daemon's own SocketCAN layer: the same kernel filters and timestamps as
//! `absd run`, on the ids the configuration names; the transmit half is dropped unused at once,
//! so the monitor cannot send. `--text` prints the view as plain text once a second instead of
//! drawing (for logs and terminals ratatui cannot drive); `--at T` prints the view of a capture
//! at T seconds after its first frame and exits.

use absd::can_io::socketcan::{SocketCanBus, SocketCanOptions};
use absd::can_io::{CanBus, CanRx, RxEvent};
use absd::monitor::{ui, FaultMemoryView, Model};
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use super::replay::{load_capture, CaptureArgs};
use super::{coded, EXIT_UNAVAILABLE, EXIT_USAGE};

#[derive(clap::Args)]
pub struct Args {
    /// Configuration of the absd being watched (message and signal names, DBC, wheel radii).
    #[arg(long, default_value = absd::config::DEFAULT_PATH)]
    config: PathBuf,
    /// Watch this interface (default: the configuration's can.iface); with --capture, the
    /// interface of the capture to show when it has several.
    #[arg(long)]
    iface: Option<String>,
    /// Play a capture back at its recorded pace instead of reading a bus.
    #[arg(long, value_name = "FILE")]
    capture: Option<PathBuf>,
    /// Capture format.
    #[arg(long, value_enum, default_value_t = super::replay::CaptureFormat::Auto)]
    format: super::replay::CaptureFormat,
    /// With --capture: print the view at this many seconds after the first frame, as text, and exit.
    #[arg(long, value_name = "SECONDS")]
    at: Option<f64>,
    /// Print the view as text (every --interval seconds) instead of drawing a terminal view.
    #[arg(long)]
    text: bool,
    /// With --text: seconds between printed views.
    #[arg(long, default_value_t = 1.0, value_name = "SECONDS")]
    interval: f64,
    /// Stop after this many seconds (default: until q, Esc or Ctrl-C; a capture: its end).
    #[arg(long, value_name = "SECONDS")]
    duration: Option<f64>,
    /// Width of the text view (--text, --at).
    #[arg(long, default_value_t = 100)]
    width: u16,
    /// Show the confirmed DTCs of the fault memory stored in this directory, read once a
    /// second (default on a bus: the configuration's [diagnostics] state_directory, else
    /// /var/lib/absd, systemd's StateDirectory=absd; with --capture only when given).
    #[arg(long, value_name = "DIR")]
    state_dir: Option<PathBuf>,
}

/// Where the fault memory is read from: `--state-dir`, else on a bus the
/// configuration's directory or the unit's (none with the memory off).
fn state_dir(args: &Args, r: &absd::config::Resolved) -> Option<PathBuf> {
    if let Some(d) = &args.state_dir {
        return Some(d.clone());
    }
    let d = &r.config.diagnostics;
    (args.capture.is_none() && d.fault_memory).then(|| {
        d.state_directory
            .clone()
            .unwrap_or_else(|| PathBuf::from("/var/lib/absd"))
    })
}

/// Reads the fault memory for the view.
fn read_fault_memory(dir: Option<&std::path::Path>) -> FaultMemoryView {
    let Some(dir) = dir else {
        return FaultMemoryView::NotRead;
    };
    let shown = dir.display().to_string();
    if !dir.is_dir() {
        // No file in an existing directory is an empty memory; no directory
        // is a wrong path (or absd never ran here).
        return FaultMemoryView::Unreadable {
            dir: shown,
            error: "no such directory".into(),
        };
    }
    match super::dtc::load(dir) {
        Ok(m) => FaultMemoryView::Read {
            dir: shown,
            confirmed: super::dtc::confirmed(&m),
        },
        Err(e) => FaultMemoryView::Unreadable {
            dir: shown,
            error: format!("{e:#}"),
        },
    }
}

/// How often the fault memory is read again.
const FAULT_MEMORY_EVERY: Duration = Duration::from_secs(1);

/// Redraw period (10 Hz).
const FRAME: Duration = Duration::from_millis(100);

enum Out {
    Text {
        width: u16,
        every: Duration,
        last: Option<Instant>,
    },
    Tui(ratatui::DefaultTerminal),
}

impl Out {
    /// Draws (or prints); true when the user asked to quit.
    fn show(&mut self, model: &mut Model) -> anyhow::Result<bool> {
        match self {
            Out::Text { width, every, last } => {
                if last.is_none_or(|l| l.elapsed() >= *every) {
                    *last = Some(Instant::now());
                    print_text(model, *width)?;
                }
                Ok(false)
            }
            Out::Tui(term) => {
                let v = model.view();
                term.draw(|f| ui::draw(f, &v))?;
                use ratatui::crossterm::event::{self, Event, KeyCode, KeyModifiers};
                while event::poll(Duration::ZERO)? {
                    if let Event::Key(k) = event::read()? {
                        let ctrl_c = k.code == KeyCode::Char('c')
                            && k.modifiers.contains(KeyModifiers::CONTROL);
                        if ctrl_c || matches!(k.code, KeyCode::Char('q') | KeyCode::Esc) {
                            return Ok(true);
                        }
                    }
                }
                Ok(false)
            }
        }
    }
}

fn print_text(model: &mut Model, width: u16) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    for l in ui::to_text(&model.view(), width) {
        writeln!(out, "{l}")?;
    }
    writeln!(out)?;
    out.flush()?;
    Ok(())
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let r = super::run::load_resolved(&args.config)?;
    if args.at.is_some() && args.capture.is_none() {
        return Err(coded(EXIT_USAGE, "--at needs --capture"));
    }
    if let Some(path) = &args.capture {
        let cap = load_capture(
            &CaptureArgs {
                path: path.clone(),
                format: args.format,
                iface: args.iface.clone(),
            },
            false,
        )?;
        let name = path.display().to_string();
        let mut model = Model::new(&r, &name);
        model.set_fault_memory(read_fault_memory(state_dir(&args, &r).as_deref()));
        let t0 = cap.frames.first().and_then(|c| c.t).unwrap_or(0.0);
        if let Some(at) = args.at {
            for c in &cap.frames {
                let t = c.t.unwrap_or(t0);
                if t - t0 > at {
                    break;
                }
                model.feed(t, &c.frame);
            }
            model.tick(t0 + at);
            print_text(&mut model, args.width)?;
            return Ok(ExitCode::SUCCESS);
        }
        let mut out = open_out(&args)?;
        let start = Instant::now();
        let mut next = 0;
        let end_t = cap.frames.last().and_then(|c| c.t).unwrap_or(t0);
        let result = (|| -> anyhow::Result<()> {
            loop {
                let elapsed = start.elapsed().as_secs_f64();
                let now = t0 + elapsed;
                while next < cap.frames.len() && cap.frames[next].t.unwrap_or(t0) <= now {
                    let c = &cap.frames[next];
                    model.feed(c.t.unwrap_or(t0), &c.frame);
                    next += 1;
                }
                model.tick(now.min(end_t));
                if out.show(&mut model)? {
                    return Ok(());
                }
                let done = next == cap.frames.len();
                if args.duration.is_some_and(|d| elapsed >= d)
                    || (done && matches!(out, Out::Text { .. }))
                {
                    return Ok(());
                }
                std::thread::sleep(FRAME);
            }
        })();
        close_out(out, &mut model, args.width)?;
        result?;
        return Ok(ExitCode::SUCCESS);
    }

    let iface = args
        .iface
        .clone()
        .unwrap_or_else(|| r.config.can.iface.clone());
    let mut bus = SocketCanBus::new(SocketCanOptions {
        iface: iface.clone(),
        fd: r.config.can.fd,
        kernel_timestamps: false,
        tx_ids: Vec::new(),
    });
    let mut filters = r.plan.filters();
    filters.push((r.plan.command.id, r.plan.command.extended));
    if let Some(s) = &r.plan.status {
        filters.push((s.id, s.extended));
    }
    let (tx, mut rx) = bus.open(&filters).map_err(|e| coded(EXIT_UNAVAILABLE, e))?;
    drop(tx); // read only
    let mut model = Model::new(&r, &iface);
    let mut out = open_out(&args)?;
    let start = Instant::now();
    let dir = state_dir(&args, &r);
    let mut read_at: Option<Instant> = None;
    let result = (|| -> anyhow::Result<()> {
        loop {
            if read_at.is_none_or(|t| t.elapsed() >= FAULT_MEMORY_EVERY) {
                read_at = Some(Instant::now());
                model.set_fault_memory(read_fault_memory(dir.as_deref()));
            }
            let frame_end = Instant::now() + FRAME;
            loop {
                let left = frame_end.saturating_duration_since(Instant::now());
                if left.is_zero() {
                    break;
                }
                match rx.recv(left) {
                    Ok(Some(RxEvent::Frame(f))) => model.feed(f.mono_ns as f64 * 1e-9, &f.frame),
                    Ok(Some(RxEvent::BusError(e))) => model.bus_error(&e),
                    Ok(None) => {}
                    Err(e) => return Err(coded(EXIT_UNAVAILABLE, e)),
                }
            }
            model.tick(absd::can_io::monotonic_ns() as f64 * 1e-9);
            if out.show(&mut model)? {
                return Ok(());
            }
            if args
                .duration
                .is_some_and(|d| start.elapsed().as_secs_f64() >= d)
            {
                return Ok(());
            }
        }
    })();
    close_out(out, &mut model, args.width)?;
    result?;
    Ok(ExitCode::SUCCESS)
}

fn open_out(args: &Args) -> anyhow::Result<Out> {
    if args.text {
        if !(args.interval.is_finite() && (0.1..=3600.0).contains(&args.interval)) {
            return Err(coded(
                EXIT_USAGE,
                "--interval must be between 0.1 and 3600 seconds",
            ));
        }
        return Ok(Out::Text {
            width: args.width,
            every: Duration::from_secs_f64(args.interval),
            last: None,
        });
    }
    if !std::io::stdout().is_terminal() {
        return Err(coded(
            EXIT_USAGE,
            "standard output is not a terminal: use --text (or --capture FILE --at SECONDS)",
        ));
    }
    Ok(Out::Tui(ratatui::try_init()?))
}

/// Restores the terminal; a text view prints its last frame.
fn close_out(out: Out, model: &mut Model, width: u16) -> anyhow::Result<()> {
    match out {
        Out::Tui(_) => {
            ratatui::try_restore()?;
            Ok(())
        }
        Out::Text { .. } => print_text(model, width),
    }
}
