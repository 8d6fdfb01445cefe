//! `absd decode --dbc FILE [--format json|text]`: decodes candump output
//! read from stdin.
//!
//! Why it keeps going on bad lines: a capture from a real bus contains
//! frames of other ECUs, error frames and truncated lines; each is reported
//! on stderr with its line number and skipped, and only an unreadable DBC is
//! fatal (exit 66 for a missing file, 65 for bad contents). Output goes
//! through one locked, buffered writer, and a line's signals are written
//! straight from the codec callback, so decoding large logs is I/O bound.
//!
//! Lengths: a frame longer than the DBC says is decoded when the sender padded
//! it (classic frames up to 8 bytes, CAN FD frames to the next FD length);
//! any other length is reported and skipped, and the run ends with a count of
//! what was not decoded and why.
//!
//! Messages absd cannot decode (a signal over 64 bits, a length over 64
//! bytes, ...: the DBC load warns about each, on stderr before the output)
//! do not stop the run: their frames are printed with the raw data and the
//! reason, in text `LINE :: NAME not decoded: REASON`, in JSON with `data`
//! (hex) and `not_decoded` (the reason) in place of `signals`. Frames are
//! matched to messages by identifier, never by name (a DBC may give one name
//! to several identifiers).
//!
//! `--integrity` checks each frame as the daemon does: absd's CRC-8 profile,
//! or the vehicle family's checksum (from the DBC's file name as opendbc
//! infers it, or `--checksum FAMILY`), and the alive counter, through the
//! daemon's own per-frame rule (`protection::FrameCheck`, one per identifier). The
//! verdict is the JSON key `integrity` ("ok", "no check", or what failed) or
//! a `[...]` suffix in text. SecOC MACs are not checked (decode has no key).
//!
//! Until issue 21 decode had a counter rule of its own: every frame's counter
//! was compared with the previous frame's, whether that one had passed its
//! checksum or not (opendbc CANParser's rule). The daemon never takes the
//! counter of a frame that failed its checksum; it takes the frame to have
//! used the next value. The two differ after a checksum failure whose
//! counter field was corrupted too (decode used to report the next good
//! frame as a skip; the daemon accepts it), and for a corrupted copy followed
//! by the frame itself (decode used to report a repeat; the daemon accepts
//! it). Decode now reports what the daemon does.
//!
//! JSON numbers: signals whose value is an integer by construction (integer
//! field, whole factor and offset) are printed as exact integers, so 64-bit
//! counters survive; others use the shortest representation that reads
//! back to the same `f64`. A float signal that is NaN or infinite is `null`.

use absd::candump;
use absd::dbc::{Database, DbcError, E2eSpec, Family, Message, Signal};
use absd::protection::{FrameCheck, FrameVerdict};
use embedded_can::Frame as _;
use std::collections::HashMap;
use std::io::{BufRead, BufWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use super::{coded, EXIT_DATAERR, EXIT_NOINPUT};

/// Output format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// The input line followed by `:: NAME(SIGNAL: value unit, ...)`.
    Text,
    /// One JSON object per frame: t, iface, id, extended, name, signals
    /// (or, for a message absd cannot decode, data and not_decoded).
    Json,
}

#[derive(clap::Args)]
pub struct Args {
    /// The DBC file describing the frames.
    #[arg(long, value_name = "FILE")]
    pub dbc: PathBuf,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
    /// Check each frame's checksum or CRC and alive counter and report the verdict.
    #[arg(long)]
    pub integrity: bool,
    /// With --integrity: the vehicle checksum family of every message with
    /// CHECKSUM / COUNTER signals, instead of the one the DBC's file name
    /// implies (honda, toyota, vw-mqb-meb, vw-mlb, vw-pq, subaru, chrysler,
    /// fca-giorgio, hyundai-canfd, tesla, psa, comma-body).
    #[arg(long, value_name = "FAMILY", requires = "integrity", value_parser = parse_family)]
    pub checksum: Option<Family>,
}

fn parse_family(s: &str) -> Result<Family, String> {
    Family::parse(s).ok_or_else(|| {
        let names: Vec<&str> = absd::dbc::integrity::FAMILIES
            .iter()
            .map(|(_, n)| *n)
            .collect();
        format!("unknown checksum family `{s}`; one of {}", names.join(", "))
    })
}

/// The integrity verdict of one frame, from the message's spec and that
/// message's [`FrameCheck`]: the daemon's receive rule, frame for frame.
fn integrity(
    spec: Option<&E2eSpec>,
    checks: &mut HashMap<(u32, bool), FrameCheck>,
    key: (u32, bool),
    data: &[u8],
) -> String {
    let Some(spec) = spec else {
        return "no check".into();
    };
    let check = checks
        .entry(key)
        .or_insert_with(|| FrameCheck::for_spec(Some(spec)));
    match check.check(spec, data) {
        FrameVerdict::Accepted { .. } => "ok".into(),
        FrameVerdict::Checksum(e) => e.to_string(),
        FrameVerdict::Repeated { counter } => format!("counter {counter} repeated"),
        FrameVerdict::Skipped { counter, skipped } => {
            format!("counter {counter} skipped {skipped}")
        }
    }
}

/// Loads a DBC for a subcommand, mapping the error to its exit code.
pub fn load_dbc(path: &std::path::Path) -> anyhow::Result<Database> {
    Database::from_file(path).map_err(|e| {
        let code = if matches!(e, DbcError::Io { .. }) {
            EXIT_NOINPUT
        } else {
            EXIT_DATAERR
        };
        coded(code, e)
    })
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let db = load_dbc(&args.dbc)?;
    let specs: HashMap<(u32, bool), Option<E2eSpec>> = if args.integrity {
        db.messages()
            .iter()
            .map(|m| {
                let spec = match args.checksum {
                    Some(f)
                        if m.e2e
                            .is_none_or(|e| e.checksum != absd::dbc::Checksum::AbsCrc8) =>
                    {
                        m.vehicle_e2e(f)
                    }
                    _ => m.e2e,
                };
                ((m.id, m.extended), spec)
            })
            .collect()
    } else {
        HashMap::new()
    };
    let mut checks: HashMap<(u32, bool), FrameCheck> = HashMap::new();
    let (mut decoded, mut short, mut long, mut raw) = (0u64, 0u64, 0u64, 0u64);
    let stdin = std::io::stdin();
    let mut input = stdin.lock();
    let stdout = std::io::stdout();
    let mut out = BufWriter::with_capacity(1 << 16, stdout.lock());
    let stderr = std::io::stderr();
    let mut err = BufWriter::new(stderr.lock());
    for w in db.warnings() {
        writeln!(err, "warning: {w}")?;
    }
    let mut buf = Vec::with_capacity(256);
    let mut lineno = 0u64;
    loop {
        buf.clear();
        if input.read_until(b'\n', &mut buf)? == 0 {
            break;
        }
        lineno += 1;
        let Ok(line) = std::str::from_utf8(&buf) else {
            writeln!(
                err,
                "line {lineno}: malformed line: not UTF-8 text; skipped"
            )?;
            continue;
        };
        let line = line.trim_end_matches(['\n', '\r']);
        let rec = match candump::parse_line(line) {
            Ok(Some(r)) => r,
            Ok(None) => continue,
            Err(e) => {
                writeln!(err, "line {lineno}: {e}; skipped")?;
                continue;
            }
        };
        let f = &rec.frame;
        let id_text = || {
            format!(
                "{:0w$X}",
                f.raw_id(),
                w = if f.is_extended() { 8 } else { 3 }
            )
        };
        let Some(msg) = db.message_by_id(f.raw_id(), f.is_extended()) else {
            writeln!(
                err,
                "line {lineno}: unknown {} identifier 0x{}; skipped",
                if f.is_extended() {
                    "extended"
                } else {
                    "standard"
                },
                id_text()
            )?;
            continue;
        };
        if let Some(why) = &msg.unsupported {
            raw += 1;
            match args.format {
                Format::Json => write_raw_json(&mut out, rec.t, rec.iface, msg, f.data(), why)?,
                Format::Text => {
                    writeln!(out, "{} :: {} not decoded: {why}", line.trim(), msg.name)?
                }
            }
            continue;
        }
        let n = f.data().len();
        if !msg.accepts_len(n) {
            let padded = absd::dbc::fd_padded_len(msg.size);
            let why = if n < msg.size {
                short += 1;
                "shorter than the DBC's length".to_string()
            } else {
                long += 1;
                if msg.is_fd() && padded != msg.size {
                    format!("longer than the DBC's length padded to {padded}")
                } else {
                    "longer than the DBC's length (over 8 bytes only padding to the next CAN FD length is accepted)".to_string()
                }
            };
            writeln!(
                err,
                "line {lineno}: {} (0x{}): frame has {n} bytes, the DBC says {}: {why}; not decoded",
                msg.name,
                id_text(),
                msg.size
            )?;
            continue;
        }
        let verdict = args.integrity.then(|| {
            let key = (msg.id, msg.extended);
            integrity(
                specs.get(&key).and_then(Option::as_ref),
                &mut checks,
                key,
                f.data(),
            )
        });
        decoded += 1;
        match args.format {
            Format::Json => write_json(
                &mut out,
                rec.t,
                rec.iface,
                msg,
                f.data(),
                verdict.as_deref(),
            )?,
            Format::Text => write_text(&mut out, line.trim(), msg, f.data(), verdict.as_deref())?,
        }
    }
    out.flush()?;
    let mut not_decoded = Vec::new();
    if short + long > 0 {
        not_decoded.push(format!(
            "not decoded for their length: {short} shorter than the DBC's, {long} longer"
        ));
    }
    if raw > 0 {
        not_decoded.push(format!("{raw} printed raw (messages absd cannot decode)"));
    }
    if !not_decoded.is_empty() {
        writeln!(err, "{decoded} frames decoded; {}", not_decoded.join("; "))?;
    }
    err.flush()?;
    Ok(ExitCode::SUCCESS)
}

/// Writes a JSON string literal.
fn json_str(w: &mut impl Write, s: &str) -> std::io::Result<()> {
    w.write_all(b"\"")?;
    for c in s.chars() {
        match c {
            '"' => w.write_all(b"\\\"")?,
            '\\' => w.write_all(b"\\\\")?,
            c if (c as u32) < 0x20 => write!(w, "\\u{:04x}", c as u32)?,
            c => write!(w, "{c}")?,
        }
    }
    w.write_all(b"\"")
}

/// Writes a signal's value: exact integer where the value is an integer by
/// construction, else the shortest round-trip float, `null` if not finite.
fn write_value(w: &mut impl Write, s: &Signal, data: &[u8], v: f64) -> std::io::Result<()> {
    if let Some(i) = s.codec.decode_exact_int(data) {
        write!(w, "{i}")
    } else if v.is_finite() {
        write!(w, "{v:?}")
    } else {
        w.write_all(b"null")
    }
}

/// Writes `{"t":..,"iface":..,"id":..,"extended":..,"name":..` (the object
/// left open).
fn write_json_head(
    w: &mut impl Write,
    t: Option<f64>,
    iface: Option<&str>,
    msg: &Message,
) -> std::io::Result<()> {
    w.write_all(b"{\"t\":")?;
    match t {
        Some(t) => write!(w, "{t:?}")?,
        None => w.write_all(b"null")?,
    }
    w.write_all(b",\"iface\":")?;
    match iface {
        Some(i) => json_str(w, i)?,
        None => w.write_all(b"null")?,
    }
    write!(
        w,
        ",\"id\":{},\"extended\":{},\"name\":",
        msg.id, msg.extended
    )?;
    json_str(w, &msg.name)
}

fn write_json(
    w: &mut impl Write,
    t: Option<f64>,
    iface: Option<&str>,
    msg: &Message,
    data: &[u8],
    verdict: Option<&str>,
) -> std::io::Result<()> {
    write_json_head(w, t, iface, msg)?;
    w.write_all(b",\"signals\":{")?;
    write_signals(w, msg, data, b",", |w, s, v| {
        json_str(w, &s.name)?;
        w.write_all(b":")?;
        write_value(w, s, data, v)
    })?;
    w.write_all(b"}")?;
    if let Some(v) = verdict {
        w.write_all(b",\"integrity\":")?;
        json_str(w, v)?;
    }
    w.write_all(b"}\n")
}

/// A frame of a message absd cannot decode: its raw data in hex and why.
fn write_raw_json(
    w: &mut impl Write,
    t: Option<f64>,
    iface: Option<&str>,
    msg: &Message,
    data: &[u8],
    why: &str,
) -> std::io::Result<()> {
    write_json_head(w, t, iface, msg)?;
    w.write_all(b",\"data\":\"")?;
    for b in data {
        write!(w, "{b:02X}")?;
    }
    w.write_all(b"\",\"not_decoded\":")?;
    json_str(w, why)?;
    w.write_all(b"}\n")
}

/// Writes every decoded signal of `data` with `item`, separated by `sep`.
fn write_signals<W: Write>(
    w: &mut W,
    msg: &Message,
    data: &[u8],
    sep: &[u8],
    mut item: impl FnMut(&mut W, &Signal, f64) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let mut first = true;
    let mut res: std::io::Result<()> = Ok(());
    msg.for_each_decoded(data, |s, v| {
        if res.is_ok() {
            if !first {
                res = w.write_all(sep);
            }
            first = false;
            if res.is_ok() {
                res = item(w, s, v);
            }
        }
    });
    res
}

fn write_text(
    w: &mut impl Write,
    line: &str,
    msg: &Message,
    data: &[u8],
    verdict: Option<&str>,
) -> std::io::Result<()> {
    write!(w, "{line} :: {}(", msg.name)?;
    write_signals(w, msg, data, b", ", |w, s, v| {
        write!(w, "{}: ", s.name)?;
        write_value(w, s, data, v)?;
        if !s.unit.is_empty() {
            write!(w, " {}", s.unit)?;
        }
        Ok(())
    })?;
    w.write_all(b")")?;
    if let Some(v) = verdict {
        write!(w, " [{v}]")?;
    }
    w.write_all(b"\n")
}
