//! `absd dbc FILE [--bus-load [--bitrate N]]`: lists a DBC's messages and
//! signals (like `cantools dump`), or computes its bus load.
//!
//! Why a listing of the *compiled* view rather than an echo of the file: it
//! shows what absd will actually decode (byte order, signedness, float
//! type, multiplexing, E2E roles, messages it cannot decode and why), which
//! is what one needs when wiring a new vehicle's DBC into the config.
//!
//! What the load went around (messages absd does not decode, one name given
//! to several identifiers) is printed to stderr as `warning: FILE:LINE: ...`
//! before the listing, and marked in it.

use absd::dbc::busload::{bus_load, BusLoad};
use absd::dbc::{fd_padded_len, ByteOrder, Checksum, Database, Message, MuxRole, ValueKind};
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct Args {
    /// The DBC file.
    pub file: PathBuf,
    /// Print the bus load of the periodic messages instead of the listing.
    #[arg(long)]
    pub bus_load: bool,
    /// Bit rate for --bus-load in bit/s (default: show 500000 and 1000000);
    /// for CAN FD the nominal (arbitration) rate.
    #[arg(long, value_name = "N", requires = "bus_load", value_parser = clap::value_parser!(u64).range(1..))]
    pub bitrate: Option<u64>,
    /// CAN FD data-phase bit rate for --bus-load in bit/s (default 2000000;
    /// used only when the DBC has CAN FD messages).
    #[arg(long, value_name = "N", requires = "bus_load", value_parser = clap::value_parser!(u64).range(1..))]
    pub data_bitrate: Option<u64>,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let db = super::decode::load_dbc(&args.file)?;
    {
        let mut err = std::io::stderr().lock();
        for w in db.warnings() {
            writeln!(err, "warning: {w}")?;
        }
    }
    let text = if args.bus_load {
        let rates = match args.bitrate {
            Some(r) => vec![r],
            None => vec![500_000, 1_000_000],
        };
        format_bus_load(
            &db,
            &bus_load(&db),
            &rates,
            args.data_bitrate.unwrap_or(2_000_000),
        )
    } else {
        format_listing(&db)
    };
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes())?;
    out.flush()?;
    Ok(ExitCode::SUCCESS)
}

fn num(x: f64) -> String {
    format!("{x}")
}

/// The whole listing: a header line, then each message's block.
fn format_listing(db: &Database) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "{}: {} messages", db.origin(), db.messages().len());
    for m in db.messages() {
        let _ = writeln!(s);
        write_message_facts(&mut s, db, m);
        table(&mut s, &signal_rows(m), "    ");
    }
    s
}

/// One message's lines above its signal table: name, id, length, timing,
/// senders, protection, why it is not decoded, shared names, comment.
fn write_message_facts(s: &mut String, db: &Database, m: &Message) {
    let _ = writeln!(s, "{} {}", m.name, m.id_text());
    if m.short_name != m.name {
        let _ = writeln!(
            s,
            "  short name: {} (SystemMessageLongSymbol gives the name above)",
            m.short_name
        );
    }
    let _ = writeln!(
        s,
        "  id:         {} ({} bits, {})",
        m.id_text(),
        if m.extended { 29 } else { 11 },
        if m.extended { "extended" } else { "standard" }
    );
    let _ = writeln!(
        s,
        "  length:     {} bytes{}",
        m.size,
        match (m.is_fd(), fd_padded_len(m.size)) {
            (false, _) => String::new(),
            (true, p) if p == m.size => " (CAN FD)".to_string(),
            (true, p) => format!(" (CAN FD, padded to {p} on the bus)"),
        }
    );
    let _ = writeln!(
        s,
        "  cycle time: {}",
        m.cycle_time_ms
            .map_or("-".to_string(), |c| format!("{c} ms"))
    );
    let _ = writeln!(
        s,
        "  senders:    {}",
        if m.senders.is_empty() {
            "-".to_string()
        } else {
            m.senders.join(", ")
        }
    );
    if let Some(e) = &m.e2e {
        write_e2e(s, m, e);
    }
    if let Some(why) = &m.unsupported {
        let _ = writeln!(s, "  NOT DECODED: {why}");
    }
    let others: Vec<String> = db
        .messages_by_name(&m.name)
        .into_iter()
        .filter(|o| !std::ptr::eq(*o, m))
        .map(Message::id_text)
        .collect();
    if !others.is_empty() {
        let _ = writeln!(
            s,
            "  name:       also given to {}; a config names this one \"{}\"",
            others.join(", "),
            m.id_text()
        );
    }
    if let Some(c) = &m.comment {
        let _ = writeln!(s, "  comment:    {c}");
    }
}

/// The `e2e:` line: which signals carry the counter and the checksum, and
/// by which rule (absd's CRC-8 or a vehicle family's).
fn write_e2e(s: &mut String, m: &Message, e: &absd::dbc::E2eSpec) {
    let role = |c: Option<absd::dbc::SignalCodec>| {
        c.and_then(|c| m.signals.iter().find(|s| s.codec == c))
            .map_or("-".to_string(), |s| s.name.clone())
    };
    match e.checksum {
        Checksum::AbsCrc8 => {
            let data_id = if e.crc.is_some() {
                format!("data id 0x{:02X}, ", e.data_id)
            } else {
                String::new()
            };
            let _ = writeln!(
                s,
                "  e2e:        {data_id}alive counter {}, CRC-8 SAE J1850 {}",
                role(e.counter),
                role(e.crc)
            );
        }
        Checksum::Vehicle(f) => {
            let _ = writeln!(
                s,
                "  e2e:        {} checksum {}, counter {} (family from the DBC's name, as opendbc)",
                f.name(),
                role(e.crc),
                role(e.counter)
            );
        }
    }
}

/// The signal table of one message, header row first (with a `short name`
/// column only when some signal has a long name).
fn signal_rows(m: &Message) -> Vec<Vec<String>> {
    let shorts = m.signals.iter().any(|x| x.short_name != x.name);
    let mut header = vec![
        "signal", "start", "len", "order", "type", "factor", "offset", "min", "max", "unit", "mux",
    ];
    if shorts {
        header.push("short name");
    }
    let mut rows: Vec<Vec<String>> = vec![header.iter().map(|h| h.to_string()).collect()];
    for sig in &m.signals {
        rows.push(signal_row(m, sig, shorts));
    }
    rows
}

/// One signal's row of the table, as absd compiled it.
fn signal_row(m: &Message, sig: &absd::dbc::Signal, shorts: bool) -> Vec<String> {
    let c = &sig.codec;
    let mut row = vec![
        sig.name.clone(),
        c.start_bit().to_string(),
        c.len().to_string(),
        match c.byte_order() {
            ByteOrder::Intel => "intel",
            ByteOrder::Motorola => "motorola",
        }
        .to_string(),
        match c.kind() {
            ValueKind::Unsigned => "unsigned",
            ValueKind::Signed => "signed",
            ValueKind::Float32 => "float32",
            ValueKind::Float64 => "float64",
        }
        .to_string(),
        num(c.factor()),
        num(c.offset()),
        if c.has_range() {
            num(c.min())
        } else {
            "-".into()
        },
        if c.has_range() {
            num(c.max())
        } else {
            "-".into()
        },
        if sig.unit.is_empty() {
            "-".into()
        } else {
            sig.unit.clone()
        },
        mux_label(m, &sig.mux),
    ];
    if shorts {
        row.push(if sig.short_name == sig.name {
            "-".into()
        } else {
            sig.short_name.clone()
        });
    }
    row
}

/// `M`, `m3`, `m3M`, `m1-3,5` (with the switch's name when the message has
/// more than one switch), as in the DBC's notation.
fn mux_label(m: &Message, mux: &MuxRole) -> String {
    match mux {
        MuxRole::Plain => "-".to_string(),
        MuxRole::Multiplexor => "M".to_string(),
        MuxRole::Unreachable => "never (switch chain broken)".to_string(),
        MuxRole::Multiplexed {
            switch,
            values,
            is_switch,
        } => {
            let v: Vec<String> = values
                .iter()
                .map(|&(lo, hi)| {
                    if lo == hi {
                        lo.to_string()
                    } else {
                        format!("{lo}-{hi}")
                    }
                })
                .collect();
            let of = if m
                .multiplexor()
                .is_some_and(|r| std::ptr::eq(r, &m.signals[*switch]))
            {
                String::new()
            } else {
                format!(" of {}", m.signals[*switch].name)
            };
            format!("m{}{}{of}", v.join(","), if *is_switch { "M" } else { "" })
        }
    }
}

/// Left-aligned columns separated by two spaces.
fn table(s: &mut String, rows: &[Vec<String>], indent: &str) {
    let cols = rows.iter().map(|r| r.len()).max().unwrap_or(0);
    let widths: Vec<usize> = (0..cols)
        .map(|i| {
            rows.iter()
                .filter_map(|r| r.get(i))
                .map(|c| c.chars().count())
                .max()
                .unwrap_or(0)
        })
        .collect();
    for r in rows {
        let mut line = String::from(indent);
        for (i, c) in r.iter().enumerate() {
            if i + 1 == r.len() {
                line.push_str(c);
            } else {
                let _ = write!(line, "{c:<w$}  ", w = widths[i]);
            }
        }
        let _ = writeln!(s, "{}", line.trim_end());
    }
}

fn format_bus_load(db: &Database, l: &BusLoad, rates: &[u64], data_rate: u64) -> String {
    let fd = l.has_fd();
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Bus load of {} ({}, periodic messages at their GenMsgCycleTime)",
        db.origin(),
        if fd {
            "classic and CAN FD"
        } else {
            "classic CAN"
        }
    );
    let _ = writeln!(
        s,
        "frame bits  = 47 + 8*DLC (11-bit id), 67 + 8*DLC (29-bit id), without stuff bits"
    );
    let _ = writeln!(s, "stuff bits <= floor((34 + 8*DLC - 1) / 4) (11-bit), floor((54 + 8*DLC - 1) / 4) (29-bit), worst case");
    if fd {
        let _ = writeln!(
            s,
            "CAN FD: nominal-rate bits = 30 (11-bit id) or 49 (29-bit id); data-rate bits = 5 + 8*n + 4 + CRC 17 (n <= 16) or 21 + fixed stuff 6 or 7;"
        );
        let _ = writeln!(
            s,
            "        dynamic stuff bits <= floor((17 or 36 + 5 + 8*n - 1) / 4), 4 or 8 of them at the nominal rate; n = DBC length padded to a CAN FD length"
        );
    }
    let _ = writeln!(
        s,
        "multiplexed messages: one frame per multiplexor value per cycle"
    );
    let _ = writeln!(s);
    let mut header = vec![
        "message",
        "id",
        "dlc",
        "cycle",
        "frames/s",
        "bits",
        "bits+stuff",
        "kbit/s",
        "kbit/s+stuff",
    ];
    if fd {
        header.extend([
            "data bits",
            "data bits+stuff",
            "data kbit/s",
            "data kbit/s+stuff",
        ]);
    }
    let mut rows = vec![header.iter().map(|h| h.to_string()).collect::<Vec<_>>()];
    for m in &l.messages {
        let per_s = m.frames_per_cycle as f64 * 1000.0 / m.cycle_ms as f64;
        let mut row = vec![
            m.name.clone(),
            absd::dbc::id_text(m.id, m.extended),
            m.dlc.to_string(),
            format!("{} ms", m.cycle_ms),
            format!("{}", per_s),
            m.bits.0.to_string(),
            m.bits.1.to_string(),
            format!("{:.1}", m.bit_rate.0 / 1000.0),
            format!("{:.1}", m.bit_rate.1 / 1000.0),
        ];
        if fd {
            if m.fd {
                row.extend([
                    m.data_bits.0.to_string(),
                    m.data_bits.1.to_string(),
                    format!("{:.1}", m.data_bit_rate.0 / 1000.0),
                    format!("{:.1}", m.data_bit_rate.1 / 1000.0),
                ]);
            } else {
                row.extend(["-", "-", "-", "-"].map(String::from));
            }
        }
        rows.push(row);
    }
    let mut total: Vec<String> = ["total", "", "", "", "", "", ""]
        .iter()
        .map(|x| x.to_string())
        .chain([
            format!("{:.1}", l.total.0 / 1000.0),
            format!("{:.1}", l.total.1 / 1000.0),
        ])
        .collect();
    if fd {
        total.extend([
            String::new(),
            String::new(),
            format!("{:.1}", l.total_data.0 / 1000.0),
            format!("{:.1}", l.total_data.1 / 1000.0),
        ]);
    }
    rows.push(total);
    table(&mut s, &rows, "");
    let _ = writeln!(s);
    for &r in rates {
        let (u0, u1) = l.utilisation(r as f64, data_rate as f64);
        let phase = if fd {
            format!(
                " (CAN FD data phase {} kbit/s)",
                num(data_rate as f64 / 1000.0)
            )
        } else {
            String::new()
        };
        let _ = writeln!(
            s,
            "load at {} kbit/s{phase}: {:.1} % nominal, {:.1} % with worst-case stuffing",
            num(r as f64 / 1000.0),
            100.0 * u0,
            100.0 * u1
        );
    }
    if !l.aperiodic.is_empty() {
        let _ = writeln!(s, "not counted (no cycle time): {}", l.aperiodic.join(", "));
    }
    if !l.oversized.is_empty() {
        let _ = writeln!(
            s,
            "not counted (over 64 bytes, no CAN frame carries them): {}",
            l.oversized.join(", ")
        );
    }
    s
}
