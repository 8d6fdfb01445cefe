//! Log output: journald under systemd, text or JSON on stderr otherwise.
//!
//! Log calls carry their facts as tracing fields (`event`, `state`, `fault`,
//! `input`, counters); the journald layer turns each into a journal field
//! with the prefix `ABSD_` (`journalctl -u absd ABSD_FAULT=timeout`), the
//! JSON format prints them, and the text format prints the message only:
//! every message already says in words what its fields hold.

use crate::config::LogFormat;

/// Prefix of absd's own journal fields (`ABSD_EVENT`, `ABSD_FAULT`, ...).
pub const JOURNAL_FIELD_PREFIX: &str = "ABSD";

/// Sets up tracing once per process (later calls are no-ops): journald when
/// `format` says so, or under systemd (JOURNAL_STREAM) with `auto`.
pub fn init(format: LogFormat) {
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
    let text = || {
        tracing_subscriber::fmt::layer()
            .with_ansi(ansi)
            .with_writer(std::io::stderr)
            .fmt_fields(tracing_subscriber::fmt::format::debug_fn(
                |w, field, value| {
                    if field.name() == "message" {
                        write!(w, "{value:?}")
                    } else {
                        Ok(())
                    }
                },
            ))
    };
    let reg = tracing_subscriber::registry().with(filter);
    let _ = if journald {
        match tracing_journald::layer() {
            Ok(l) => reg
                .with(l.with_field_prefix(Some(JOURNAL_FIELD_PREFIX.into())))
                .try_init(),
            Err(_) => reg.with(text()).try_init(),
        }
    } else if format == LogFormat::Json {
        reg.with(
            tracing_subscriber::fmt::layer()
                .json()
                .with_writer(std::io::stderr),
        )
        .try_init()
    } else {
        reg.with(text()).try_init()
    };
}
