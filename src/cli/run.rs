//! `absd run`: the daemon. Binary edge: config and DBC errors become exit 78,
//! a missing interface exit 69 when waiting is off, and everything slow
//! (signals, watchdog, STATUS=, logging) runs on a current-thread tokio
//! runtime that only reads atomics and drains bounded channels of the loop.
//!
//! Missing interface at start: by default absd logs the error and retries
//! with exponential backoff (`can.wait_for_interface = true`), and sends
//! READY=1 only once the socket is open, so systemd's start timeout decides
//! how long a boot may wait; with `--exit-on-missing-interface` (or
//! `can.wait_for_interface = false`) it exits 69 (EX_UNAVAILABLE) at once and
//! leaves retrying to Restart=on-failure.

use super::{coded, EXIT_CONFIG, EXIT_SOFTWARE, EXIT_UNAVAILABLE};
use absd::can_io::socketcan::{SocketCanBus, SocketCanOptions};
use absd::config::{self, EnvSource, LogFormat, Resolved};
use absd::runtime::daemon::{open_with_retry, start, Backoff, StartError, StartOptions};
use absd::runtime::telemetry::{
    describe_transition, slot_summary, Event, LoopHistograms, RateLimiter,
};
use anyhow::Context as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering::*};
use std::sync::Arc;
use std::time::Duration;
use tracing::{error, info, warn};

#[derive(clap::Args)]
pub struct Args {
    /// Configuration file.
    #[arg(long, default_value = config::DEFAULT_PATH)]
    config: PathBuf,
    /// Exit with 69 if the CAN interface cannot be opened, instead of retrying.
    #[arg(long)]
    exit_on_missing_interface: bool,
}

/// Sets up tracing: journald under systemd (JOURNAL_STREAM) unless told otherwise.
pub fn init_logging(format: LogFormat) {
    use tracing_subscriber::prelude::*;
    let filter = tracing_subscriber::EnvFilter::try_from_env("ABSD_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let journald = match format {
        LogFormat::Journald => true,
        LogFormat::Auto => std::env::var_os("JOURNAL_STREAM").is_some(),
        _ => false,
    };
    // colours only for a person at a terminal, never in files, pipes or the journal
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let reg = tracing_subscriber::registry().with(filter);
    let res = if journald {
        match tracing_journald::layer() {
            Ok(l) => reg.with(l).try_init(),
            Err(_) => reg
                .with(
                    tracing_subscriber::fmt::layer()
                        .with_ansi(ansi)
                        .with_writer(std::io::stderr),
                )
                .try_init(),
        }
    } else if format == LogFormat::Json {
        reg.with(
            tracing_subscriber::fmt::layer()
                .json()
                .with_writer(std::io::stderr),
        )
        .try_init()
    } else {
        reg.with(
            tracing_subscriber::fmt::layer()
                .with_ansi(ansi)
                .with_writer(std::io::stderr),
        )
        .try_init()
    };
    let _ = res;
}

/// Loads and resolves a config; errors carry exit code 78.
pub fn load_resolved(path: &std::path::Path) -> anyhow::Result<Resolved> {
    let loaded = config::load(path, EnvSource::Process).map_err(|e| coded(EXIT_CONFIG, e))?;
    config::resolve(&loaded).map_err(|e| coded(EXIT_CONFIG, e))
}

/// What an open error usually means, for the operator.
fn hint(e: &absd::can_io::BusError) -> &'static str {
    let code = match e {
        absd::can_io::BusError::Open { source, .. } | absd::can_io::BusError::Io { source, .. } => {
            source.raw_os_error()
        }
        _ => None,
    };
    match code {
        Some(libc::EAFNOSUPPORT) => " (this kernel has no SocketCAN: AF_CAN is not supported)",
        Some(libc::ENODEV) => " (no such interface: create it, e.g. `ip link add dev vcan0 type vcan; ip link set up vcan0`, or systemd/vcan0.netdev)",
        Some(libc::ENETDOWN) => " (the interface is down: `ip link set up IFACE`)",
        Some(libc::EPERM) | Some(libc::EACCES) => " (permission denied: check RestrictAddressFamilies / capabilities)",
        _ => "",
    }
}

/// Sends sd_notify states without ever blocking: the sd-notify crate sends on
/// a blocking datagram socket, and a receiver that stops reading (a test
/// harness that only waits for READY=1, a stalled manager) would then block
/// this thread in sendto once its queue is full, and with it SIGTERM
/// handling. A notification that does not fit is dropped; the next STATUS=
/// or WATCHDOG=1 follows within a second.
fn notify(states: &[sd_notify::NotifyState]) {
    use std::os::linux::net::SocketAddrExt;
    use std::os::unix::net::{SocketAddr, UnixDatagram};
    let Some(path) = std::env::var_os("NOTIFY_SOCKET") else {
        return;
    };
    let msg: String = states.iter().map(|s| format!("{s}\n")).collect();
    let bytes = std::os::unix::ffi::OsStrExt::as_bytes(path.as_os_str());
    let addr = match bytes.strip_prefix(b"@") {
        Some(name) => SocketAddr::from_abstract_name(name),
        None => SocketAddr::from_pathname(&path),
    };
    if let (Ok(sock), Ok(addr)) = (UnixDatagram::unbound(), addr) {
        if sock.set_nonblocking(true).is_ok() {
            let _ = sock.send_to_addr(msg.as_bytes(), &addr);
        }
    }
}

const MODES: [&str; 4] = ["STANDBY", "ACTIVE", "DEGRADED", "PASSIVE"];

fn status_line(r: &Resolved, run: &absd::runtime::daemon::Running) -> String {
    let c = &run.counters;
    let bits = c.fault_bits.load(Relaxed);
    let mut faults: Vec<&str> = (0..4)
        .filter(|k| bits >> k & 1 == 1)
        .map(|k| config::WHEEL_NAMES[k])
        .collect();
    if bits >> 4 & 1 == 1 {
        faults.push("ref");
    }
    if bits >> 5 & 1 == 1 {
        faults.push("driver");
    }
    if !c.bus_up.load(Relaxed) {
        faults.push("bus");
    }
    let rx: u64 = r
        .slots
        .iter()
        .enumerate()
        .map(|(i, _)| c.slots[i].received.load(Relaxed))
        .sum();
    format!(
        "{} on {}; faults: {}; steps {}, cmds {}, rx {}, rejected {}, overruns {}",
        MODES[(c.mode.load(Relaxed) & 3) as usize],
        r.config.can.iface,
        if faults.is_empty() {
            "none".into()
        } else {
            faults.join(",")
        },
        c.steps.load(Relaxed),
        c.commands_sent.load(Relaxed),
        rx,
        c.rx_rejected(),
        c.overruns.load(Relaxed),
    )
}

fn log_counters(r: &Resolved, run: &absd::runtime::daemon::Running, what: &str) {
    let c = &run.counters;
    info!(
        "{what}: steps {} overruns {} trigger_skipped {} commands sent {} withheld {} status sent {} tx_errors {} bus_errors {} reopens {} events_dropped {}",
        c.steps.load(Relaxed),
        c.overruns.load(Relaxed),
        c.trigger_skipped.load(Relaxed),
        c.commands_sent.load(Relaxed),
        c.commands_withheld.load(Relaxed),
        c.status_sent.load(Relaxed),
        c.tx_errors.load(Relaxed),
        c.bus_errors.load(Relaxed),
        c.reopens.load(Relaxed),
        c.events_dropped.load(Relaxed),
    );
    for (i, s) in r.slots.iter().enumerate() {
        info!("{what}: {}", slot_summary(&s.name, &c.slots[i]));
    }
}

fn log_event(ev: Event, limiter: &mut RateLimiter, now_ns: u64) {
    match ev {
        Event::Input {
            input,
            transition,
            at_step,
        } => {
            if let Some(text) = describe_transition(input, transition) {
                if let Some(suppressed) = limiter.allow(input, now_ns) {
                    let more = if suppressed > 0 {
                        format!(" ({suppressed} similar suppressed)")
                    } else {
                        String::new()
                    };
                    match transition {
                        absd::supervisor::Transition::Fault(_) => {
                            warn!("{text} at step {at_step}{more}")
                        }
                        _ => info!("{text} at step {at_step}{more}"),
                    }
                }
            }
        }
        Event::BusDown => warn!("CAN interface lost; commands stop, reopening with backoff"),
        Event::BusUp { reopens } => info!("CAN interface reopened (reopen #{reopens})"),
        Event::BusErrorFrame(bits) => {
            warn!("CAN error frame (class 0x{bits:x}); further ones are only counted")
        }
        Event::ShutdownStarted => info!("shutdown: handing the brakes back to the driver"),
    }
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let resolved = load_resolved(&args.config)?;
    let cfg = resolved.config.clone();
    init_logging(cfg.telemetry.log_format);
    info!(
        "config {}: interface {}, trigger {:?}, period {} ms, {} input messages",
        args.config.display(),
        cfg.can.iface,
        cfg.loop_.trigger,
        cfg.loop_.period_ms,
        resolved.slots.len()
    );
    for w in &cfg.warnings {
        warn!("{w}");
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("tokio runtime")?;
    rt.block_on(serve(
        resolved,
        args.exit_on_missing_interface || !cfg.can.wait_for_interface,
    ))
}

async fn serve(r: Resolved, exit_on_missing: bool) -> anyhow::Result<ExitCode> {
    use tokio::signal::unix::{signal, SignalKind};
    let cfg = r.config.clone();
    let mut sigterm = signal(SignalKind::terminate()).context("SIGTERM handler")?;
    let mut sigint = signal(SignalKind::interrupt()).context("SIGINT handler")?;
    let stop = Arc::new(AtomicBool::new(false));
    let period = Duration::from_secs_f64(cfg.period_s());
    let mut bus = SocketCanBus::new(SocketCanOptions {
        iface: cfg.can.iface.clone(),
        fd: cfg.can.fd,
        kernel_timestamps: cfg.can.kernel_timestamps,
        send_timeout: period.max(Duration::from_micros(500)),
    });
    let backoff = Backoff {
        min: Duration::from_millis(cfg.can.reopen_backoff_min_ms),
        max: Duration::from_millis(cfg.can.reopen_backoff_max_ms),
    };
    let filters = r.filters();
    let o_stop = stop.clone();
    let mut opener = tokio::task::spawn_blocking(move || {
        let res = open_with_retry(
            &mut bus,
            &filters,
            backoff,
            !exit_on_missing,
            &o_stop,
            |e, d| {
                error!(
                    "{e}{}; retrying in {} ms (can.wait_for_interface = false exits instead)",
                    hint(e),
                    d.as_millis()
                );
                notify(&[sd_notify::NotifyState::Status(&format!(
                    "waiting for CAN interface: {e}"
                ))]);
            },
        );
        res.map(|(tx, rx)| (bus, tx, rx))
    });
    let (bus, tx, rx) = tokio::select! {
        res = &mut opener => match res.context("opener task")? {
            Ok(v) => v,
            Err(StartError::Bus(e)) => return Err(coded(EXIT_UNAVAILABLE, format!("{e}{}", hint(&e)))),
            Err(e) => return Err(coded(EXIT_UNAVAILABLE, e)),
        },
        _ = sigterm.recv() => { stop.store(true, Release); info!("SIGTERM while waiting for the interface; exiting"); return Ok(ExitCode::SUCCESS) }
        _ = sigint.recv() => { stop.store(true, Release); info!("SIGINT while waiting for the interface; exiting"); return Ok(ExitCode::SUCCESS) }
    };
    let tel = cfg.telemetry.clone();
    let run = start(
        &r,
        bus,
        tx,
        rx,
        StartOptions {
            histogram_interval: Duration::from_secs_f64(tel.interval_s),
        },
    )
    .map_err(|e| coded(EXIT_SOFTWARE, e))?;
    for w in &run.realtime_warnings {
        warn!("real-time option not applied: {w} (set realtime.require_realtime = true to refuse to start)");
    }
    info!("ready: control loop running on {}", cfg.can.iface);
    notify(&[
        sd_notify::NotifyState::Ready,
        sd_notify::NotifyState::Status(&status_line(&r, &run)),
    ]);

    let watchdog = sd_notify::watchdog_enabled();
    let mut wd_tick = tokio::time::interval(watchdog.map_or(Duration::from_secs(3600), |d| d / 2));
    let mut ev_tick = tokio::time::interval(Duration::from_millis(20));
    let mut status_tick = tokio::time::interval(Duration::from_secs(1));
    let tel_every = if tel.interval_s > 0.0 {
        Duration::from_secs_f64(tel.interval_s)
    } else {
        Duration::from_secs(3600 * 24)
    };
    let mut tel_tick = tokio::time::interval(tel_every);
    tel_tick.tick().await;
    let mut last_wd_steps = u64::MAX;
    let mut limiter = RateLimiter::new((tel.fault_log_interval_s * 1e9) as u64);
    let mut total = LoopHistograms::new();
    let handle = run.shutdown_handle();
    let t_start = std::time::Instant::now();
    let drain = |run: &absd::runtime::daemon::Running,
                 total: &mut LoopHistograms,
                 limiter: &mut RateLimiter| {
        let now = t_start.elapsed().as_nanos() as u64;
        while let Ok(ev) = run.events.try_recv() {
            log_event(ev, limiter, now);
        }
        while let Ok(mut h) = run.histograms.try_recv() {
            info!("loop: {}", h.summary());
            let _ = total.lateness.add(&h.lateness);
            let _ = total.compute.add(&h.compute);
            h.reset();
            let _ = run.histograms_return.try_send(h);
        }
    };
    let mut unexpected = false;
    loop {
        tokio::select! {
            _ = sigterm.recv() => { info!("SIGTERM"); handle.shutdown(); break }
            _ = sigint.recv() => { info!("SIGINT"); handle.shutdown(); break }
            _ = wd_tick.tick() => {
                let steps = run.progress();
                if watchdog.is_some() && steps != last_wd_steps {
                    notify(&[sd_notify::NotifyState::Watchdog]);
                }
                last_wd_steps = steps;
            }
            _ = ev_tick.tick() => {
                drain(&run, &mut total, &mut limiter);
                if run.finished() { unexpected = true; break }
            }
            _ = status_tick.tick() => notify(&[sd_notify::NotifyState::Status(&status_line(&r, &run))]),
            _ = tel_tick.tick() => log_counters(&r, &run, "stats"),
        }
    }
    notify(&[sd_notify::NotifyState::Stopping]);
    while !run.finished() {
        drain(&run, &mut total, &mut limiter);
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    drain(&run, &mut total, &mut limiter);
    log_counters(&r, &run, "final");
    let last = tokio::task::spawn_blocking(move || {
        let h = run.join();
        (h, ())
    })
    .await
    .context("join")?
    .0;
    let _ = total.lateness.add(&last.lateness);
    let _ = total.compute.add(&last.compute);
    info!("final loop statistics: {}", total.summary());
    if unexpected {
        return Err(coded(EXIT_SOFTWARE, "control loop ended unexpectedly"));
    }
    Ok(ExitCode::SUCCESS)
}
