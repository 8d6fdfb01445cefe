//! absd as a systemd service: the lifecycle around the daemon's threads.
//!
//! Start: load and resolve the configuration, open the interface, start the
//! threads, READY=1. Run: STATUS= every second, WATCHDOG=1 only while the
//! loop makes progress, fault events and counter summaries to the log, the
//! signals of `signals`. Stop: the hand-back, STOPPING=1, final statistics,
//! exit 0. Everything here runs on a current-thread tokio runtime that only
//! reads atomics and drains bounded channels of the loop.
//!
//! **A missing interface** (`can.wait_for_interface = true`, the default):
//! absd sends READY=1 at once with a STATUS= that says it is waiting and
//! why, keeps the watchdog fed, and retries with exponential backoff
//! (`can.reopen_backoff_*`); it logs the first failure, then a line only
//! when the error changes and a "still waiting" line every minute. So a
//! boot without the interface never runs into systemd's start timeout (no
//! restart loop) and `systemctl status absd` says what is missing; the
//! control loop starts as soon as the interface appears. During the wait a
//! SIGHUP re-reads the configuration and, if it is valid, waits for the
//! interface it names instead (nothing is controlling yet, so nothing can be
//! intervening). With `--exit-on-missing-interface` (or
//! `can.wait_for_interface = false`) absd exits 69 (EX_UNAVAILABLE) and
//! leaves retrying to Restart=on-failure.
//!
//! **Reload** (SIGHUP, `systemctl reload absd`): RELOADING=1; the file is
//! read and validated like at start (`absd check-config`); a configuration
//! that does not load, or that changes a setting only read at start (see
//! `daemon::needs_restart`), is refused at once. Otherwise the loop takes it
//! between two steps if no wheel intervened in the step before, or else
//! keeps the old one. Each outcome is one log line (`event = "reload"`,
//! `outcome` = applied / refused) and stays in the STATUS= line until the
//! next reload; READY=1 follows in every case. The running configuration is
//! never left half-applied.

pub mod diagnostics;
mod logging;
mod notify;
mod report;
pub mod signals;

pub use logging::{init as init_logging, JOURNAL_FIELD_PREFIX};

use crate::can_io::socketcan::{SocketCanBus, SocketCanOptions};
use crate::can_io::{BusError, CanBus};
use crate::config::{self, ConfigError, EnvSource, Resolved, WHEEL_NAMES};
use crate::diag::memory::TestResult;
use crate::runtime::daemon::{
    open_with_retry, start, Backoff, ReloadError, ReloadOutcome, Running, StartError, StartOptions,
};
use crate::runtime::telemetry::{LoopHistograms, RateLimiter};
use diagnostics::{Diagnostics, Keeping};
use report::{log_counters, log_event, memory_kib, status_line};
use signals::{Action, Signals};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering::*};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tracing::{error, info, warn};

/// How `absd run` was asked to run.
#[derive(Clone, Debug)]
pub struct ServiceOptions {
    pub config_path: PathBuf,
    /// Exit (69) when the interface cannot be opened instead of waiting.
    pub exit_on_missing_interface: bool,
}

/// Why the service ended with a failure.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// The configuration (or its DBC) is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// `realtime.require_realtime` and an option could not be had.
    #[error("{0}")]
    Realtime(String),
    /// The CAN interface cannot be opened and waiting is off.
    #[error("{0}")]
    Unavailable(String),
    /// Anything else (threads, runtime, a loop that ended by itself).
    #[error("{0}")]
    Internal(String),
    /// A UDS tester's ECUReset: absd handed the brakes back and stops so
    /// that its service manager starts it again.
    #[error("restart requested by a UDS tester (ECUReset); the brakes were handed back")]
    ResetRequested,
}

/// Reads and resolves the configuration at `path` (environment overrides included).
pub fn load(path: &Path) -> Result<Resolved, ConfigError> {
    let loaded = config::load(path, EnvSource::Process)?;
    config::resolve(&loaded)
}

/// `absd run`: loads the configuration, sets up logging and runs the service
/// on SocketCAN until a stop signal.
pub fn run(opts: ServiceOptions) -> Result<(), ServiceError> {
    let resolved = load(&opts.config_path)?;
    logging::init(resolved.config.telemetry.log_format);
    crate::runtime::timing::limit_malloc_arenas();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| ServiceError::Internal(format!("tokio runtime: {e}")))?;
    rt.block_on(serve(opts, resolved, socketcan_bus))
}

/// The SocketCAN bus a configuration asks for.
pub fn socketcan_bus(r: &Resolved) -> SocketCanBus {
    let cfg = &r.config;
    SocketCanBus::new(SocketCanOptions {
        iface: cfg.can.iface.clone(),
        fd: cfg.can.fd,
        kernel_timestamps: cfg.can.kernel_timestamps,
        tx_ids: r.plan.tx_ids(),
    })
}

/// What an open error usually means, for the operator.
fn hint(e: &BusError) -> &'static str {
    let code = match e {
        BusError::Open { source, .. } | BusError::Io { source, .. } => source.raw_os_error(),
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

fn log_config(path: &Path, r: &Resolved) {
    let cfg = &r.config;
    info!(
        event = "config",
        iface = cfg.can.iface.as_str(),
        "config {}: interface {}, trigger {:?}, period {} ms, {} input messages",
        path.display(),
        cfg.can.iface,
        cfg.loop_.trigger,
        cfg.loop_.period_ms,
        r.plan.slots.len()
    );
}

/// Runs the service with buses made by `make_bus` (SocketCAN in `run`, the
/// memory bus in tests) until a stop signal, and returns after the hand-back.
pub async fn serve<B, F>(
    opts: ServiceOptions,
    mut resolved: Resolved,
    make_bus: F,
) -> Result<(), ServiceError>
where
    B: CanBus,
    F: Fn(&Resolved) -> B,
{
    let mut sig =
        Signals::install().map_err(|e| ServiceError::Internal(format!("signal handlers: {e}")))?;
    log_config(&opts.config_path, &resolved);
    let Some((bus, tx, rx)) = open_reloading(&opts, &mut sig, &mut resolved, &make_bus).await?
    else {
        return Ok(());
    };
    let tel = resolved.config.telemetry.clone();
    let mut run = start(
        &resolved,
        bus,
        tx,
        rx,
        StartOptions {
            histogram_interval: Duration::from_secs_f64(tel.interval_s),
        },
    )
    .map_err(|e| match e {
        StartError::Realtime(m) => ServiceError::Realtime(format!(
            "real-time set-up failed (realtime.require_realtime = true): {m}"
        )),
        e => ServiceError::Internal(e.to_string()),
    })?;
    let realtime_note = report_realtime(&resolved, &run);
    let (mut diag, diag_note) = open_diagnostics(&resolved, &run);
    let reset = Arc::new(AtomicBool::new(false));
    let (uds, uds_note) = start_uds(&opts.config_path, &resolved, &run, &diag, &reset);
    let start_note = format!("{realtime_note}{diag_note}{uds_note}");
    info!(
        event = "ready",
        iface = resolved.config.can.iface.as_str(),
        "ready: control loop running on {}",
        resolved.config.can.iface
    );
    let mut reload_note = String::new();
    let status = |r: &Resolved, run: &Running, reload_note: &str| {
        format!("{}{start_note}{reload_note}", status_line(r, run))
    };
    notify::ready(&status(&resolved, &run, &reload_note));

    let watchdog = notify::watchdog_interval();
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
    let t_start = Instant::now();
    let mut last_drain = Instant::now();
    let mut drain = |run: &Running,
                     total: &mut LoopHistograms,
                     limiter: &mut RateLimiter,
                     diag: &mut Diagnostics| {
        let now = t_start.elapsed().as_nanos() as u64;
        let wall = diagnostics::wall_ns();
        while let Ok(ev) = run.events.try_recv() {
            diag.on_event(&ev, wall);
            log_event(ev, limiter, now);
        }
        diag.tick(last_drain.elapsed(), &run.counters, wall);
        last_drain = Instant::now();
        while let Ok(mut h) = run.histograms.try_recv() {
            info!(event = "stats", "loop: {}", h.summary());
            let _ = total.lateness.add(&h.lateness);
            let _ = total.compute.add(&h.compute);
            let _ = total.tx_latency.add(&h.tx_latency);
            h.reset();
            let _ = run.histograms_return.try_send(h);
        }
    };
    let mut unexpected = false;
    loop {
        tokio::select! {
            action = sig.next() => match action {
                Action::Stop(name) => {
                    info!(event = "stop", signal = name, "{name}");
                    handle.shutdown();
                    break
                }
                Action::Reload => {
                    notify::notify(&[sd_notify::NotifyState::Reloading]);
                    if let Some(note) = request_reload(&opts.config_path, &mut run) {
                        reload_note = note;
                        notify::ready(&status(run.config(), &run, &reload_note));
                    }
                }
            },
            _ = wd_tick.tick() => {
                let steps = run.progress();
                if watchdog.is_some() && steps != last_wd_steps {
                    notify::notify(&[sd_notify::NotifyState::Watchdog]);
                }
                last_wd_steps = steps;
            }
            _ = ev_tick.tick() => {
                drain(&run, &mut total, &mut limiter, &mut diag);
                if let Some(outcome) = run.reload_outcome() {
                    reload_note = report_reload(outcome);
                    notify::ready(&status(run.config(), &run, &reload_note));
                }
                if run.finished() { unexpected = true; break }
                if reset.load(Relaxed) {
                    warn!(event = "reset", "ECUReset from a UDS tester: handing the brakes back and exiting 75 for a restart");
                    handle.shutdown();
                    break
                }
            }
            _ = status_tick.tick() => notify::status(&status(run.config(), &run, &reload_note)),
            _ = tel_tick.tick() => log_counters(run.config(), &run, "stats"),
        }
    }
    notify::notify(&[sd_notify::NotifyState::Stopping]);
    while !run.finished() {
        drain(&run, &mut total, &mut limiter, &mut diag);
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    drain(&run, &mut total, &mut limiter, &mut diag);
    let r = run.config().clone();
    log_counters(&r, &run, "final");
    if let Some(u) = uds {
        let st = u.stop();
        info!(
            event = "uds",
            "UDS: {} physical and {} functional requests, {} responses, {} receive and {} send errors",
            st.physical_requests,
            st.functional_requests,
            st.responses,
            st.rx_errors,
            st.tx_errors
        );
    }
    if let Some(st) = diag.finish() {
        let level_error = st.errors > 0;
        let text = format!(
            "fault memory: {} writes, {} coalesced, {} failed{}",
            st.writes,
            st.coalesced,
            st.errors,
            st.last_error
                .as_deref()
                .map_or(String::new(), |e| format!(" (last: {e})"))
        );
        if level_error {
            error!(
                event = "diagnostics",
                fault = "fault_memory_write",
                "{text}"
            );
        } else {
            info!(event = "diagnostics", "{text}");
        }
    }
    let last = tokio::task::spawn_blocking(move || run.join())
        .await
        .map_err(|e| ServiceError::Internal(format!("join: {e}")))?;
    let _ = total.lateness.add(&last.lateness);
    let _ = total.compute.add(&last.compute);
    let _ = total.tx_latency.add(&last.tx_latency);
    info!(
        event = "final",
        "final loop statistics: {}",
        total.summary()
    );
    if unexpected {
        return Err(ServiceError::Internal(
            "control loop ended unexpectedly".into(),
        ));
    }
    if reset.load(Relaxed) {
        return Err(ServiceError::ResetRequested);
    }
    Ok(())
}

/// Starts the UDS server when `[uds] enabled` (docs/uds.md); a server that
/// cannot start is an error in the log and in STATUS=, and absd brakes on.
/// The configuration's digest (DID 0xFD10) is the CRC-32 of its file.
fn start_uds(
    path: &Path,
    r: &Resolved,
    run: &Running,
    diag: &Diagnostics,
    reset: &Arc<AtomicBool>,
) -> (Option<crate::uds::UdsThread>, String) {
    let cfg = &r.config;
    if !cfg.uds.enabled {
        return (None, String::new());
    }
    let digest = crate::files::read_regular(path, crate::files::CONFIG_MAX_BYTES)
        .map(|b| {
            crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC)
                .checksum(&b)
                .to_be_bytes()
                .to_vec()
        })
        .unwrap_or_default();
    let backend = diag.uds_backend(
        run.counters.clone(),
        crate::uds::Identity {
            software_version: env!("CARGO_PKG_VERSION").into(),
            config_digest: digest,
        },
        reset.clone(),
    );
    match crate::uds::spawn(&cfg.uds, &cfg.can.iface, Arc::new(backend)) {
        Ok(t) => {
            let ids = cfg.uds.ids().expect("enabled and validated");
            info!(
                event = "uds",
                "UDS on {}: requests 0x{:X} (functional 0x{:X}), responses 0x{:X}{}",
                cfg.can.iface,
                ids.physical,
                ids.functional,
                ids.response,
                if ids.extended { ", 29-bit" } else { "" }
            );
            (Some(t), String::new())
        }
        Err(e) => {
            error!(
                event = "uds",
                fault = "uds_unavailable",
                "UDS server not started: {e}"
            );
            (None, "; UDS server not started (see the log)".into())
        }
    }
}

/// Opens the interface, waiting for it when the config says so (`None`: a
/// stop signal came first). A reload during the wait re-reads the
/// configuration into `resolved` and starts the wait over.
async fn open_reloading<B, F>(
    opts: &ServiceOptions,
    sig: &mut Signals,
    resolved: &mut Resolved,
    make_bus: &F,
) -> Result<Option<(B, B::Tx, B::Rx)>, ServiceError>
where
    B: CanBus,
    F: Fn(&Resolved) -> B,
{
    let wait = !opts.exit_on_missing_interface && resolved.config.can.wait_for_interface;
    // Wait for the interface; a reload during the wait starts it over.
    loop {
        match wait_for_bus(sig, resolved, make_bus(resolved), wait).await? {
            Waited::Open(b, t, r) => return Ok(Some((b, t, r))),
            Waited::Stopped => return Ok(None),
            Waited::Reload => match load(&opts.config_path) {
                Ok(new) => {
                    info!(
                        event = "reload",
                        outcome = "applied",
                        "reload while waiting for the interface: configuration re-read, waiting for {}",
                        new.config.can.iface
                    );
                    log_config(&opts.config_path, &new);
                    *resolved = new;
                }
                Err(e) => error!(
                    event = "reload",
                    outcome = "refused",
                    "reload refused: {e}; keeping the configuration read before"
                ),
            },
        }
    }
}

enum Waited<B: CanBus> {
    Open(B, B::Tx, B::Rx),
    Stopped,
    Reload,
}

/// Opens the bus, waiting for it (READY=1 with a "waiting" STATUS=) when
/// `wait`; returns early on a stop signal or a SIGHUP.
async fn wait_for_bus<B: CanBus>(
    sig: &mut Signals,
    r: &Resolved,
    mut bus: B,
    wait: bool,
) -> Result<Waited<B>, ServiceError> {
    let cfg = &r.config;
    let stop = Arc::new(AtomicBool::new(false));
    let backoff = Backoff {
        min: Duration::from_millis(cfg.can.reopen_backoff_min_ms),
        max: Duration::from_millis(cfg.can.reopen_backoff_max_ms),
    };
    let filters = r.plan.filters();
    let iface = cfg.can.iface.clone();
    let o_stop = stop.clone();
    let waiting = Arc::new(AtomicBool::new(false));
    let o_waiting = waiting.clone();
    let mut opener = tokio::task::spawn_blocking(move || {
        let mut log = WaitLog::new(iface, backoff.max);
        let res = open_with_retry(&mut bus, &filters, backoff, wait, &o_stop, |e, d| {
            o_waiting.store(true, Release);
            log.failed(e, d);
        });
        res.map(|(tx, rx)| (bus, tx, rx))
    });
    let watchdog = notify::watchdog_interval();
    let mut wd_tick = tokio::time::interval(watchdog.map_or(Duration::from_secs(3600), |d| d / 2));
    loop {
        tokio::select! {
            res = &mut opener => {
                return match res.map_err(|e| ServiceError::Internal(format!("opener task: {e}")))? {
                    Ok((b, t, rx)) => Ok(Waited::Open(b, t, rx)),
                    Err(StartError::Bus(e)) => Err(ServiceError::Unavailable(format!("{e}{}", hint(&e)))),
                    Err(StartError::Stopped) => Ok(Waited::Stopped),
                    Err(e) => Err(ServiceError::Unavailable(e.to_string())),
                }
            }
            action = sig.next() => {
                if let Action::Stop(name) = action {
                    stop.store(true, Release);
                    let _ = opener.await;
                    info!(event = "stop", signal = name, "{name} while waiting for the interface; exiting");
                    return Ok(Waited::Stopped)
                }
                notify::notify(&[sd_notify::NotifyState::Reloading]);
                stop.store(true, Release);
                return match opener.await {
                    // It opened just now: go on with the configuration it opened.
                    Ok(Ok((b, t, rx))) => {
                        warn!(event = "reload", outcome = "refused", "reload refused: the interface opened just as the SIGHUP came; send it again");
                        Ok(Waited::Open(b, t, rx))
                    }
                    _ => Ok(Waited::Reload),
                };
            }
            _ = wd_tick.tick() => {
                // Nothing can stall while waiting but this task itself.
                if watchdog.is_some() && waiting.load(Acquire) {
                    notify::notify(&[sd_notify::NotifyState::Watchdog]);
                }
            }
        }
    }
}

/// The log of a wait for the interface: the first failure with its hint, a
/// line when the error changes, and a "still waiting" line every minute;
/// READY=1 with the reason in STATUS= after the first failure.
struct WaitLog {
    iface: String,
    backoff_max: Duration,
    since: Option<Instant>,
    last_error: String,
    last_line: Instant,
    attempts: u64,
}

impl WaitLog {
    const REMIND: Duration = Duration::from_secs(60);

    fn new(iface: String, backoff_max: Duration) -> Self {
        WaitLog {
            iface,
            backoff_max,
            since: None,
            last_error: String::new(),
            last_line: Instant::now(),
            attempts: 0,
        }
    }

    fn failed(&mut self, e: &BusError, retry_in: Duration) {
        self.attempts += 1;
        let text = format!("{e}{}", hint(e));
        let since = *self.since.get_or_insert_with(Instant::now);
        if text != self.last_error {
            error!(
                event = "waiting",
                fault = "interface_missing",
                iface = self.iface.as_str(),
                "{text}; waiting for it: next try in {} ms, then backing off to one every {} ms (can.wait_for_interface = false exits instead)",
                retry_in.as_millis(),
                self.backoff_max.as_millis()
            );
            notify::ready(&format!("waiting for CAN interface {}: {e}", self.iface));
            self.last_error = text;
            self.last_line = Instant::now();
        } else if self.last_line.elapsed() >= Self::REMIND {
            warn!(
                event = "waiting",
                fault = "interface_missing",
                iface = self.iface.as_str(),
                attempts = self.attempts,
                "still waiting for CAN interface {} ({} attempts in {} s): {text}",
                self.iface,
                self.attempts,
                since.elapsed().as_secs()
            );
            self.last_line = Instant::now();
        }
    }
}

/// Opens the fault memory (`[diagnostics]`, systemd's `$STATE_DIRECTORY`)
/// and logs where it is kept; returns the memory and what the STATUS= line
/// should keep saying.
fn open_diagnostics(r: &Resolved, run: &Running) -> (Diagnostics, String) {
    let rt = &r.config.realtime;
    let requested = rt.mlockall || rt.sched_fifo_priority.is_some() || rt.cpu_affinity.is_some();
    let realtime = requested.then_some(if run.realtime_warnings.is_empty() {
        TestResult::Passed
    } else {
        TestResult::Failed
    });
    // systemd lists one directory per StateDirectory= entry, ':'-separated.
    let systemd_dir = std::env::var_os("STATE_DIRECTORY").and_then(|v| {
        std::env::split_paths(&v)
            .next()
            .filter(|p| !p.as_os_str().is_empty())
    });
    let named = r.config.diagnostics.state_directory.is_some() || systemd_dir.is_some();
    let (diag, notes) = Diagnostics::open(&r.config.diagnostics, systemd_dir, realtime);
    for n in notes {
        warn!(event = "diagnostics", fault = "fault_memory_refused", "{n}");
    }
    match diag.keeping() {
        Keeping::Off => {
            info!(
                event = "diagnostics",
                "fault memory off (diagnostics.fault_memory = false)"
            );
            (diag, "; fault memory off".into())
        }
        Keeping::File(path) => {
            info!(
                event = "diagnostics",
                "fault memory {} (operation cycle {})",
                path.display(),
                diag.memory().lock().map_or(0, |m| m.operation_cycle())
            );
            (diag, String::new())
        }
        Keeping::RamOnly(why) => {
            if named {
                error!(
                    event = "diagnostics",
                    fault = "fault_memory_not_persisted",
                    "fault memory kept in RAM only, lost at exit: {why}"
                );
            } else {
                warn!(
                    event = "diagnostics",
                    "fault memory kept in RAM only, lost at exit: {why}"
                );
            }
            (diag, "; fault memory in RAM only".into())
        }
    }
}

/// Logs the real-time options that failed (loudly: they were asked for) and
/// the memory figures; returns what the STATUS= line should keep saying.
fn report_realtime(r: &Resolved, run: &Running) -> String {
    let rt = &r.config.realtime;
    for n in &r.notes {
        warn!(event = "config", "config: {n}");
    }
    for w in &r.config.warnings {
        warn!(event = "config", "{w}");
    }
    for w in &run.realtime_warnings {
        error!(
            event = "realtime",
            fault = "realtime_not_applied",
            "real-time option not applied: {w} (set realtime.require_realtime = true to refuse to start)"
        );
    }
    if rt.mlockall || rt.sched_fifo_priority.is_some() {
        if let Some((size, rss, locked)) = memory_kib() {
            info!(
                event = "memory",
                vm_size_kib = size,
                vm_rss_kib = rss,
                vm_locked_kib = locked,
                "memory after real-time set-up: mapped {size} KiB, resident {rss} KiB, locked {locked} KiB"
            );
        }
    }
    if run.realtime_warnings.is_empty() {
        String::new()
    } else {
        format!(
            "; real-time NOT applied: {}",
            run.realtime_warnings.join("; ")
        )
    }
}

/// Reads and checks the configuration for a reload and hands it to the loop.
/// Returns the STATUS= note when the reload is already decided (refused).
fn request_reload(path: &Path, run: &mut Running) -> Option<String> {
    let new = match load(path) {
        Ok(n) => n,
        Err(e) => {
            error!(
                event = "reload",
                outcome = "refused",
                reason = "invalid",
                "reload refused: {e}; keeping the running configuration"
            );
            return Some("; last reload refused: invalid configuration (see the log)".into());
        }
    };
    match run.request_reload(new) {
        Ok(()) => None,
        Err(e) => {
            let reason = match e {
                ReloadError::NeedsRestart(_) => "needs_restart",
                ReloadError::Core(_) => "invalid",
                ReloadError::Pending => "pending",
                ReloadError::Stopped => "stopped",
            };
            let hint = match e {
                ReloadError::NeedsRestart(_) => " (systemctl restart absd)",
                _ => "",
            };
            warn!(
                event = "reload",
                outcome = "refused",
                reason,
                "reload refused: {e}{hint}; keeping the running configuration"
            );
            Some(format!("; last reload refused: {e}"))
        }
    }
}

/// Logs the loop's answer to a reload; returns the STATUS= note.
fn report_reload(outcome: ReloadOutcome) -> String {
    match outcome {
        ReloadOutcome::Applied { at_step } => {
            info!(
                event = "reload",
                outcome = "applied",
                step = at_step,
                "reload: new configuration applied at step {at_step}"
            );
            format!("; last reload applied at step {at_step}")
        }
        ReloadOutcome::Refused {
            at_step,
            intervening,
            shutting_down,
        } => {
            let why = if shutting_down {
                "the shutdown hand-back is running".to_string()
            } else {
                let wheels: Vec<&str> = (0..4)
                    .filter(|&k| intervening[k])
                    .map(|k| WHEEL_NAMES[k])
                    .collect();
                format!("ABS intervening on {}", wheels.join(","))
            };
            warn!(
                event = "reload",
                outcome = "refused",
                reason = "intervening",
                step = at_step,
                "reload refused at step {at_step}: {why}; keeping the running configuration (reload again once no wheel is controlled)"
            );
            format!("; last reload refused at step {at_step}: {why}")
        }
    }
}
