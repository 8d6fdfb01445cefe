//! `absd check-config`: loads the config (with environment overrides), loads
//! the DBC and checks the mapping against it, exactly as `absd run` does
//! before opening the bus. Exit 0 when valid, 78 (EX_CONFIG) otherwise.

use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct Args {
    /// Configuration file.
    #[arg(long, default_value = absd::config::DEFAULT_PATH)]
    config: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let r = super::run::load_resolved(&args.config)?;
    let c = &r.config;
    for w in &c.warnings {
        eprintln!("warning: {w}");
    }
    println!(
        "{}: ok: interface {}, trigger \"{}\" every {} ms, {} input message(s): {}; command 0x{:X}{}{}",
        args.config.display(),
        c.can.iface,
        match c.loop_.trigger {
            absd::config::Trigger::Timer => "timer",
            absd::config::Trigger::Frame => "frame",
        },
        c.loop_.period_ms,
        r.plan.slots.len(),
        r.plan.slots
            .iter()
            .map(|s| format!("{} ({})", s.name, absd::dbc::id_text(s.id, s.extended)))
            .collect::<Vec<_>>()
            .join(", "),
        r.plan.command.id,
        r.plan.status
            .map_or(String::new(), |s| format!(", status 0x{:X}", s.id)),
        match c.secoc.as_ref().and_then(|s| s.source()) {
            None => String::new(),
            Some(absd::protection::secoc::KeySource::File(p)) => {
                format!("; SecOC on, key file {}", p.display())
            }
            Some(absd::protection::secoc::KeySource::Credential(n)) => {
                format!("; SecOC on, key from credential {n}")
            }
        },
    );
    for n in &r.notes {
        eprintln!("note: {n}");
    }
    Ok(ExitCode::SUCCESS)
}
