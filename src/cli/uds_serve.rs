//! `absd uds-serve --iface IF --state-dir DIR [--config F]`: the UDS server
//! (`absd::uds`) on a stored fault memory, without the control loop. A
//! workshop's bench tool: a box's memory (its `/var/lib/absd`) read, and
//! cleared, with any UDS tester; and the server the tests/uds suite talks
//! to. Live data is all unknown (each DID's "not available" encoding).
//!
//! The memory is loaded with `diag::store::Store` (a refused file is an
//! error, and `Store::load` has moved it aside, as the daemon's start does)
//! and a clear (0x14) is saved at once. No operation cycle is started: this
//! is not a run of the daemon. ECUReset restarts the server: the thread is
//! stopped after its response, the memory is loaded again from the file and
//! a new server (default session, locked) starts. The `[uds]` section of
//! `--config` (the daemon's configuration file; only `[uds]` and `[can] fd`
//! are read) sets the identifiers and the key; without it, 0x7E0 → 0x7E8,
//! functional 0x7DF, 11-bit, no SecurityAccess. SIGTERM or SIGINT end it.

use absd::diag::memory::FaultMemory;
use absd::diag::store::Store;
use absd::uds::{Backend, Identity, LiveData, UdsConfig, UdsError};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

#[derive(clap::Args)]
pub struct Args {
    /// The CAN interface.
    #[arg(long)]
    iface: String,
    /// The directory of the fault memory (systemd's StateDirectory=absd).
    #[arg(long, default_value = "/var/lib/absd")]
    state_dir: PathBuf,
    /// A configuration file whose [uds] section sets identifiers and key.
    #[arg(long)]
    config: Option<PathBuf>,
}

struct StoredBackend {
    store: Store,
    memory: Mutex<FaultMemory>,
    identity: Identity,
    reset: AtomicBool,
}

impl Backend for StoredBackend {
    fn with_memory(&self, f: &mut dyn FnMut(&mut FaultMemory) -> bool) {
        let mut m = self.memory.lock().unwrap_or_else(|p| p.into_inner());
        if f(&mut m) {
            if let Err(e) = self.store.save(&m) {
                eprintln!("absd uds-serve: saving the fault memory: {e}");
            }
        }
    }
    fn live(&self) -> LiveData {
        LiveData::unknown()
    }
    fn identity(&self) -> Identity {
        self.identity.clone()
    }
    fn request_reset(&self) -> bool {
        self.reset.store(true, Ordering::SeqCst);
        true
    }
}

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

/// The `[uds]` section of `path` and its `[can] fd`, and the file's CRC-32.
fn read_config(path: &std::path::Path) -> anyhow::Result<(UdsConfig, bool, u32)> {
    let text = absd::files::read_regular_text(path, absd::files::CONFIG_MAX_BYTES)
        .map_err(|e| super::coded(super::EXIT_NOINPUT, format!("{}: {e}", path.display())))?;
    let bad = |m: String| super::coded(super::EXIT_CONFIG, format!("{}: {m}", path.display()));
    let table: toml::Table = toml::from_str(&text).map_err(|e| bad(e.to_string()))?;
    let uds = match table.get("uds") {
        Some(v) => v
            .clone()
            .try_into::<UdsConfig>()
            .map_err(|e| bad(format!("[uds]: {e}")))?,
        None => return Err(bad("no [uds] section".into())),
    };
    let fd = table
        .get("can")
        .and_then(|c| c.get("fd"))
        .and_then(|v| v.as_bool())
        .unwrap_or(false);
    let crc = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC).checksum(text.as_bytes());
    Ok((uds, fd, crc))
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let (cfg, digest) = match &args.config {
        Some(p) => {
            let (cfg, bus_fd, crc) = read_config(p)?;
            cfg.validate(bus_fd)
                .map_err(|e| super::coded(super::EXIT_CONFIG, format!("{}: {e}", p.display())))?;
            if !cfg.enabled {
                return Err(super::coded(
                    super::EXIT_CONFIG,
                    format!("{}: uds.enabled = false: nothing to serve", p.display()),
                ));
            }
            (cfg, crc.to_be_bytes().to_vec())
        }
        None => (
            UdsConfig {
                enabled: true,
                physical_request_id: Some(0x7E0),
                response_id: Some(0x7E8),
                ..UdsConfig::default()
            },
            Vec::new(),
        ),
    };
    let store = Store::new(&args.state_dir);
    let load = |store: &Store| {
        store
            .load()
            .map_err(|e| super::coded(super::EXIT_DATAERR, e.to_string()))
    };
    let backend = Arc::new(StoredBackend {
        memory: Mutex::new(load(&store)?),
        store,
        identity: Identity {
            software_version: env!("CARGO_PKG_VERSION").into(),
            config_digest: digest,
        },
        reset: AtomicBool::new(false),
    });
    // SAFETY: the handler only stores to an atomic.
    unsafe {
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
    }
    let ids = cfg.ids().expect("validated and enabled");
    loop {
        let thread = absd::uds::spawn(&cfg, &args.iface, backend.clone()).map_err(|e| {
            let code = match e {
                UdsError::NoInterface { .. } | UdsError::Socket { .. } => super::EXIT_UNAVAILABLE,
                UdsError::Key(_) => super::EXIT_CONFIG,
                _ => super::EXIT_SOFTWARE,
            };
            super::coded(code, e)
        })?;
        println!(
            "absd uds-serve: serving {} on {} (requests 0x{:X}, functional 0x{:X}, responses 0x{:X}{}{})",
            args.state_dir.display(),
            args.iface,
            ids.physical,
            ids.functional,
            ids.response,
            if ids.extended { ", 29-bit" } else { "" },
            if cfg.key_source().is_some() {
                ", SecurityAccess"
            } else {
                ""
            }
        );
        while !STOP.load(Ordering::SeqCst) && !backend.reset.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(20));
        }
        // The thread has sent the reset's response before the flag is seen
        // here (it writes right after handling), so stopping is safe.
        let stats = thread.stop();
        if STOP.load(Ordering::SeqCst) {
            println!(
                "absd uds-serve: stopped: {} requests, {} responses",
                stats.physical_requests + stats.functional_requests,
                stats.responses
            );
            return Ok(ExitCode::SUCCESS);
        }
        backend.reset.store(false, Ordering::SeqCst);
        let reloaded = load(&backend.store)?;
        *backend.memory.lock().unwrap_or_else(|p| p.into_inner()) = reloaded;
        println!("absd uds-serve: ECUReset: memory reloaded, server restarted");
    }
}
