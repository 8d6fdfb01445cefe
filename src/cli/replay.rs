//! `absd replay --config FILE CAPTURE`: what absd commands on the inputs of a capture.
//!
//! (The stepping itself comes in with the lead's `runtime::offline::FrameStepper`; until then
//! this file holds the capture loading shared by replay, report and monitor.)

use absd::capture::{self, Capture, CaptureError, Format};
use std::path::PathBuf;

use super::{coded, EXIT_DATAERR, EXIT_NOINPUT};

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
