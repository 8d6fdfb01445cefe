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
//! JSON numbers: signals whose value is an integer by construction (integer
//! field, whole factor and offset) are printed as exact integers, so 64-bit
//! counters survive; others use the shortest representation that reads
//! back to the same `f64`. A float signal that is NaN or infinite is `null`.

use absd::candump;
use absd::dbc::{Database, DbcError, Message, Signal};
use embedded_can::Frame as _;
use std::io::{BufRead, BufWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use super::{coded, EXIT_DATAERR, EXIT_NOINPUT};

/// Output format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// The input line followed by `:: NAME(SIGNAL: value unit, ...)`.
    Text,
    /// One JSON object per frame: t, iface, id, extended, name, signals.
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
    let stdin = std::io::stdin();
    let mut input = stdin.lock();
    let stdout = std::io::stdout();
    let mut out = BufWriter::with_capacity(1 << 16, stdout.lock());
    let stderr = std::io::stderr();
    let mut err = BufWriter::new(stderr.lock());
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
            writeln!(
                err,
                "line {lineno}: {} (0x{}): cannot decode: {why}; skipped",
                msg.name,
                id_text()
            )?;
            continue;
        }
        if f.data().len() != msg.size {
            writeln!(
                err,
                "line {lineno}: {} (0x{}): frame has {} bytes, the DBC says {}; not decoded",
                msg.name,
                id_text(),
                f.data().len(),
                msg.size
            )?;
            continue;
        }
        match args.format {
            Format::Json => write_json(&mut out, rec.t, rec.iface, msg, f.data())?,
            Format::Text => write_text(&mut out, line.trim(), msg, f.data())?,
        }
    }
    out.flush()?;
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

fn write_json(
    w: &mut impl Write,
    t: Option<f64>,
    iface: Option<&str>,
    msg: &Message,
    data: &[u8],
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
    json_str(w, &msg.name)?;
    w.write_all(b",\"signals\":{")?;
    write_signals(w, msg, data, b",", |w, s, v| {
        json_str(w, &s.name)?;
        w.write_all(b":")?;
        write_value(w, s, data, v)
    })?;
    w.write_all(b"}}\n")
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

fn write_text(w: &mut impl Write, line: &str, msg: &Message, data: &[u8]) -> std::io::Result<()> {
    write!(w, "{line} :: {}(", msg.name)?;
    write_signals(w, msg, data, b", ", |w, s, v| {
        write!(w, "{}: ", s.name)?;
        write_value(w, s, data, v)?;
        if !s.unit.is_empty() {
            write!(w, " {}", s.unit)?;
        }
        Ok(())
    })?;
    w.write_all(b")\n")
}
