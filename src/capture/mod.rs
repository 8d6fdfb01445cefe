//! Reading whole bus captures for `absd replay`, `absd report` and `absd monitor --capture`:
//! candump (`-L` log and the default format, via [`crate::candump`]) and Vector ASC.
//!
//! Why a module of its own, stricter than `absd decode`: decode reports a bad line and goes on,
//! because it only prints what it reads. Replay feeds the frames to the controller, so a frame
//! silently dropped or taken out of order would change what absd "would have commanded" without
//! anyone noticing. Here a malformed line and a timestamp going backwards are errors naming the
//! line; lines that are legitimately not data frames (comments, ASC headers and events, remote
//! and error frames) are skipped and counted, so the caller can say what it left out.
//!
//! The interface (candump) or channel (ASC) of every frame is kept: a capture of several buses
//! must be narrowed to one (`--iface`) before it can stand for what one absd received.

mod asc;
pub mod observe;
pub mod timer;

use crate::frame::Frame;
use std::path::Path;

/// The capture formats absd reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// candump output: `candump -L` log lines, or the default format with or without `-t`.
    Candump,
    /// Vector ASC (CANoe/CANalyzer, python-can's ASCWriter).
    Asc,
}

impl std::fmt::Display for Format {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Format::Candump => "candump",
            Format::Asc => "Vector ASC",
        })
    }
}

/// One frame of a capture.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Captured {
    /// 1-based line number in the file.
    pub line: u64,
    /// Timestamp in seconds, if the format or line has one.
    pub t: Option<f64>,
    /// Index into [`Capture::ifaces`].
    pub iface: u16,
    /// The frame.
    pub frame: Frame,
}

/// A whole capture, in file order.
#[derive(Clone, Debug, Default)]
pub struct Capture {
    pub format: Option<Format>,
    /// Data frames in file order (timestamps non-decreasing where present).
    pub frames: Vec<Captured>,
    /// Interface names (candump) or channel numbers (ASC) in order of first appearance;
    /// "" for candump lines that name none.
    pub ifaces: Vec<String>,
    /// Lines that are not data frames and were left out (remote and error frames, ASC events).
    pub skipped: Vec<Skipped>,
}

/// A line left out, and why.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Skipped {
    pub line: u64,
    pub why: String,
}

/// Why a capture cannot be read. Every variant about the contents names the line.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{origin}: line {line}: {message}")]
    Line {
        origin: String,
        line: u64,
        message: String,
    },
    #[error(
        "{origin}: line {line}: timestamp {t:.6} is earlier than {prev_t:.6} on line {prev_line}: \
         the capture is out of order (merged from several files or interfaces?)"
    )]
    OutOfOrder {
        origin: String,
        line: u64,
        t: f64,
        prev_line: u64,
        prev_t: f64,
    },
    #[error("{origin}: line {line}: {what}, but line {other_line} {other}: mixed formats")]
    MixedTimestamps {
        origin: String,
        line: u64,
        what: &'static str,
        other_line: u64,
        other: &'static str,
    },
    #[error("{origin}: frames from several interfaces ({list}): choose one with --iface")]
    SeveralInterfaces { origin: String, list: String },
    #[error("{origin}: no frames from interface `{iface}` (the capture has: {list})")]
    NoSuchInterface {
        origin: String,
        iface: String,
        list: String,
    },
    #[error("{origin}: no CAN data frames in the capture")]
    Empty { origin: String },
}

/// Guesses the format from the first meaningful line: ASC files open with `date`, `base` or
/// `Begin Triggerblock` headers (or `//` comments); anything else is taken as candump.
pub fn detect(text: &str) -> Format {
    for l in text.lines() {
        let l = l.trim();
        if l.is_empty() {
            continue;
        }
        let lower = l.to_ascii_lowercase();
        return if lower.starts_with("date ")
            || lower.starts_with("base ")
            || lower.starts_with("begin triggerblock")
            || lower.starts_with("//")
        {
            Format::Asc
        } else {
            Format::Candump
        };
    }
    Format::Candump
}

/// Reads and parses a capture file (`format`: None = detect).
pub fn read_file(path: &Path, format: Option<Format>) -> Result<Capture, CaptureError> {
    let origin = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| CaptureError::Io {
        path: origin.clone(),
        source,
    })?;
    parse_bytes(&bytes, &origin, format)
}

/// Parses a capture held in memory. Non-UTF-8 input is an error naming the first bad line.
pub fn parse_bytes(
    bytes: &[u8],
    origin: &str,
    format: Option<Format>,
) -> Result<Capture, CaptureError> {
    if bytes.starts_with(b"LOGG") {
        return Err(CaptureError::Line {
            origin: origin.into(),
            line: 1,
            message: "a Vector BLF file, which absd does not read: convert it to ASC, e.g. with \
                      python-can's `python -m can.logconvert FILE.blf FILE.asc`"
                .into(),
        });
    }
    let text = match std::str::from_utf8(bytes) {
        Ok(t) => t,
        Err(e) => {
            let line = 1 + bytes[..e.valid_up_to()]
                .iter()
                .filter(|&&b| b == b'\n')
                .count() as u64;
            return Err(CaptureError::Line {
                origin: origin.into(),
                line,
                message: "not UTF-8 text (a binary file? BLF is not read directly: convert it \
                          to ASC, e.g. with python-can's `python -m can.logconvert`)"
                    .into(),
            });
        }
    };
    parse_text(text, origin, format)
}

/// Parses capture text.
pub fn parse_text(
    text: &str,
    origin: &str,
    format: Option<Format>,
) -> Result<Capture, CaptureError> {
    let format = format.unwrap_or_else(|| detect(text));
    let mut cap = Capture {
        format: Some(format),
        ..Default::default()
    };
    let mut asc = asc::State::default();
    let mut last_t: Option<(u64, f64)> = None;
    let mut untimed: Option<u64> = None;
    for (i, raw) in text.lines().enumerate() {
        let line = i as u64 + 1;
        let err = |message: String| CaptureError::Line {
            origin: origin.into(),
            line,
            message,
        };
        let parsed = match format {
            Format::Candump => parse_candump(raw).map_err(err)?,
            Format::Asc => asc.line(raw).map_err(err)?,
        };
        let (t, iface, frame) = match parsed {
            Parsed::Nothing => continue,
            Parsed::Skip(why) => {
                cap.skipped.push(Skipped { line, why });
                continue;
            }
            Parsed::Frame { t, iface, frame } => (t, iface, frame),
        };
        match (t, last_t, untimed) {
            (Some(t), Some((pl, pt)), _) if t < pt => {
                return Err(CaptureError::OutOfOrder {
                    origin: origin.into(),
                    line,
                    t,
                    prev_line: pl,
                    prev_t: pt,
                })
            }
            (Some(_), _, Some(pl)) | (None, Some((pl, _)), _) => {
                return Err(CaptureError::MixedTimestamps {
                    origin: origin.into(),
                    line,
                    what: if t.is_some() {
                        "a timestamp"
                    } else {
                        "no timestamp"
                    },
                    other_line: pl,
                    other: if t.is_some() { "had none" } else { "had one" },
                })
            }
            _ => {}
        }
        match t {
            Some(t) => last_t = Some((line, t)),
            None => untimed = untimed.or(Some(line)),
        }
        let idx = match cap.ifaces.iter().position(|s| s == iface) {
            Some(k) => k,
            None => {
                cap.ifaces.push(iface.to_string());
                cap.ifaces.len() - 1
            }
        };
        cap.frames.push(Captured {
            line,
            t,
            iface: idx.min(u16::MAX as usize) as u16,
            frame,
        });
    }
    Ok(cap)
}

/// What one line held.
pub(crate) enum Parsed<'a> {
    /// Blank, comment, header.
    Nothing,
    /// Not a data frame; the reason is kept.
    Skip(String),
    Frame {
        t: Option<f64>,
        iface: &'a str,
        frame: Frame,
    },
}

/// The error-frame flag of a SocketCAN identifier (CAN_ERR_FLAG), as candump prints it.
const CAN_ERR_FLAG: u32 = 0x2000_0000;

fn parse_candump(raw: &str) -> Result<Parsed<'_>, String> {
    use crate::candump::{parse_line, CandumpError};
    match parse_line(raw) {
        Ok(None) => Ok(Parsed::Nothing),
        Ok(Some(r)) => Ok(Parsed::Frame {
            t: r.t,
            iface: r.iface.unwrap_or(""),
            frame: r.frame,
        }),
        Err(CandumpError::Remote(id)) => Ok(Parsed::Skip(format!("remote frame {id}"))),
        Err(CandumpError::Malformed(m)) => {
            // candump -L prints error frames as an 8-digit id with CAN_ERR_FLAG set.
            if let Some(id) = error_frame_id(raw) {
                return Ok(Parsed::Skip(format!("error frame {id:08X}")));
            }
            Err(format!("malformed line: {m}"))
        }
    }
}

fn error_frame_id(raw: &str) -> Option<u32> {
    let tok = raw.split_whitespace().find(|t| t.contains('#'))?;
    let id = tok.split('#').next()?;
    let v = u32::from_str_radix(id, 16).ok()?;
    (id.len() == 8 && v & CAN_ERR_FLAG != 0).then_some(v)
}

impl Capture {
    /// Keeps only the frames of one interface: `iface` if given, else the only one there is.
    pub fn select_iface(&mut self, iface: Option<&str>, origin: &str) -> Result<(), CaptureError> {
        // Each name quoted (a stray byte in a name shows) with the line it
        // first appears on.
        let list = || {
            self.ifaces
                .iter()
                .enumerate()
                .map(|(k, s)| {
                    let name = if s.is_empty() {
                        "(none)".to_string()
                    } else {
                        format!("{s:?}")
                    };
                    match self.frames.iter().find(|c| usize::from(c.iface) == k) {
                        Some(c) => format!("{name} from line {}", c.line),
                        None => name,
                    }
                })
                .collect::<Vec<_>>()
                .join(", ")
        };
        let keep = match iface {
            Some(name) => match self.ifaces.iter().position(|s| s == name) {
                Some(k) => k as u16,
                None => {
                    return Err(CaptureError::NoSuchInterface {
                        origin: origin.into(),
                        iface: name.into(),
                        list: list(),
                    })
                }
            },
            None if self.ifaces.len() > 1 => {
                return Err(CaptureError::SeveralInterfaces {
                    origin: origin.into(),
                    list: list(),
                })
            }
            None => 0,
        };
        self.frames.retain(|c| c.iface == keep);
        if self.frames.is_empty() {
            return Err(CaptureError::Empty {
                origin: origin.into(),
            });
        }
        Ok(())
    }

    /// The interface name of a frame ("" when the line named none).
    pub fn iface_of(&self, c: &Captured) -> &str {
        self.ifaces.get(c.iface as usize).map_or("", String::as_str)
    }

    /// True when every frame has a timestamp.
    pub fn timed(&self) -> bool {
        self.frames.iter().all(|c| c.t.is_some())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use embedded_can::Frame as _;

    #[test]
    fn candump_log_and_skips() {
        let text = "(1.000000) vcan0 0A0#0102\n\
                    # a comment\n\
                    (1.000500) vcan0 123#R\n\
                    (1.000600) vcan0 20000080#0000000000000000\n\
                    (1.001000) vcan0 100#AABB\n";
        let c = parse_text(text, "t", None).unwrap();
        assert_eq!(c.format, Some(Format::Candump));
        assert_eq!(c.frames.len(), 2);
        assert_eq!(c.frames[1].line, 5);
        assert_eq!(c.frames[1].frame.raw_id(), 0x100);
        assert_eq!(c.skipped.len(), 2);
        assert_eq!(c.skipped[0].line, 3);
        assert!(c.skipped[1].why.contains("error frame"));
        assert_eq!(c.ifaces, vec!["vcan0"]);
    }

    #[test]
    fn errors_name_the_line() {
        let e = parse_text("(1.0) vcan0 0A0#01\n(2.0) vcan0 0A0#0\n", "cap.log", None)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("cap.log: line 2: malformed line"), "{e}");
        let e = parse_text("(2.0) vcan0 0A0#01\n\n(1.5) vcan0 0A0#01\n", "c", None)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("line 3: timestamp 1.500000 is earlier than 2.000000 on line 1"),
            "{e}"
        );
        let e = parse_text("(2.0) vcan0 0A0#01\nvcan0 0A0#01\n", "c", None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("mixed formats"), "{e}");
        let e = parse_bytes(b"(1.0) vcan0 0A0#01\n\xff\xfe\n", "c", None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 2: not UTF-8"), "{e}");
    }

    #[test]
    fn interface_selection() {
        let text = "(1.0) vcan0 0A0#01\n(1.1) vcan1 0A0#02\n(1.2) vcan0 0A0#03\n";
        let mut c = parse_text(text, "c", None).unwrap();
        let e = c.clone().select_iface(None, "c").unwrap_err().to_string();
        assert!(
            e.contains("\"vcan0\" from line 1, \"vcan1\" from line 2") && e.contains("--iface"),
            "{e}"
        );
        assert!(c.clone().select_iface(Some("can9"), "c").is_err());
        c.select_iface(Some("vcan1"), "c").unwrap();
        assert_eq!(c.frames.len(), 1);
        assert_eq!(c.frames[0].frame.data(), &[2]);
    }
}
