//! Which signal does what. No signal that can be caught ends absd without
//! the hand-back:
//!
//! - SIGTERM, SIGINT, SIGQUIT: stop. The loop hands the brakes back to the
//!   driver for `loop.shutdown_handback_periods`, then absd exits 0.
//! - SIGHUP: reload (`reload`): re-read and validate the configuration, and
//!   apply it only while no wheel is intervening.
//! - Every other signal whose default action would end the process (SIGUSR1,
//!   SIGUSR2, SIGALRM, SIGVTALRM, SIGPROF, SIGIO, SIGPWR, SIGXCPU, SIGXFSZ,
//!   SIGSTKFLT, SIGTRAP, SIGRTMIN..SIGRTMAX): caught, logged (at most once a
//!   second per signal, with a count of the ones not logged), and ignored.
//! - SIGPIPE is ignored by the Rust runtime (a write error is returned instead).
//!
//! Left at their default on purpose: SIGKILL and SIGSTOP (cannot be caught);
//! SIGSEGV, SIGBUS, SIGILL, SIGFPE and SIGSYS (a fault in absd itself: the
//! process can no longer be trusted to compute a hand-back, so it dies, the
//! brake system falls back to conventional braking when the commands stop,
//! and systemd restarts it, Restart=on-failure); SIGABRT (systemd's
//! WatchdogSignal: a stalled loop cannot hand back either). One quirk: Rust's
//! runtime installs a SIGSEGV/SIGBUS handler to report stack overflows; a
//! SIGSEGV sent with kill(2), where nothing faulted, only makes it restore
//! the default action and return, so the first such signal is survived and
//! a second one kills (tests/gateway measures both).

use tokio::signal::unix::{signal, Signal, SignalKind};
use tracing::warn;

/// The signals absd acts on.
pub struct Signals {
    term: Signal,
    int: Signal,
    quit: Signal,
    hup: Signal,
}

/// What a signal asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Action {
    /// Hand the brakes back and exit (the signal's name).
    Stop(&'static str),
    /// SIGHUP: reload the configuration.
    Reload,
}

impl Signals {
    /// Installs the handlers; the ignored signals get a task each that logs
    /// them (must be called inside the tokio runtime).
    pub fn install() -> std::io::Result<Signals> {
        let s = Signals {
            term: signal(SignalKind::terminate())?,
            int: signal(SignalKind::interrupt())?,
            quit: signal(SignalKind::quit())?,
            hup: signal(SignalKind::hangup())?,
        };
        for (name, n) in ignored() {
            let mut sig = signal(SignalKind::from_raw(n))?;
            tokio::spawn(async move {
                let mut last: Option<std::time::Instant> = None;
                let mut suppressed = 0u64;
                while sig.recv().await.is_some() {
                    if last.is_some_and(|t| t.elapsed().as_secs() < 1) {
                        suppressed += 1;
                        continue;
                    }
                    last = Some(std::time::Instant::now());
                    warn!(
                        event = "signal",
                        signal = name.as_str(),
                        "{name} ignored{}: absd stops on SIGTERM, SIGINT or SIGQUIT (handing the brakes back) and reloads its configuration on SIGHUP",
                        if suppressed > 0 {
                            format!(" ({suppressed} more since the last line)")
                        } else {
                            String::new()
                        }
                    );
                    suppressed = 0;
                }
            });
        }
        Ok(s)
    }

    /// The next signal absd acts on.
    pub async fn next(&mut self) -> Action {
        tokio::select! {
            _ = self.term.recv() => Action::Stop("SIGTERM"),
            _ = self.int.recv() => Action::Stop("SIGINT"),
            _ = self.quit.recv() => Action::Stop("SIGQUIT"),
            _ = self.hup.recv() => Action::Reload,
        }
    }
}

/// The caught-and-ignored signals, by name and number.
pub fn ignored() -> Vec<(String, i32)> {
    let mut v: Vec<(String, i32)> = [
        ("SIGUSR1", libc::SIGUSR1),
        ("SIGUSR2", libc::SIGUSR2),
        ("SIGALRM", libc::SIGALRM),
        ("SIGVTALRM", libc::SIGVTALRM),
        ("SIGPROF", libc::SIGPROF),
        ("SIGIO", libc::SIGIO),
        ("SIGPWR", libc::SIGPWR),
        ("SIGXCPU", libc::SIGXCPU),
        ("SIGXFSZ", libc::SIGXFSZ),
        ("SIGSTKFLT", libc::SIGSTKFLT),
        ("SIGTRAP", libc::SIGTRAP),
    ]
    .into_iter()
    .map(|(n, s)| (n.to_string(), s))
    .collect();
    let (lo, hi) = (libc::SIGRTMIN(), libc::SIGRTMAX());
    v.extend((lo..=hi).map(|s| (format!("SIGRTMIN+{}", s - lo), s)));
    v
}
