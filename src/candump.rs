//! Parsing candump output: the log format of `candump -L` and the default
//! human format, with or without `-t` timestamps.
//!
//! Why parse both: users pipe a live `candump vcan0` into `absd decode` as
//! often as they replay a `candump -l` log. The identifier width tells
//! standard from extended ids exactly as can-utils does (3 hex digits are an
//! 11-bit id, 8 digits a 29-bit id); anything else is rejected rather than
//! guessed. In the human format a two-digit length (`[08]`) marks a CAN FD
//! frame, as candump prints it. Parsing borrows the interface name from the
//! line, so a decode loop allocates nothing per line.

use crate::frame::{make_id, Frame, MAX_PAYLOAD};
use embedded_can::Frame as _;

/// One parsed line.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Record<'a> {
    /// Timestamp in seconds, if the line has one.
    pub t: Option<f64>,
    /// Interface name, if the line has one.
    pub iface: Option<&'a str>,
    /// The frame.
    pub frame: Frame,
}

/// Why a line is not a data frame.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CandumpError {
    /// A remote (RTR) frame: no payload to decode.
    #[error("remote frame {0}: no data")]
    Remote(String),
    /// The line does not follow either candump format.
    #[error("malformed line: {0}")]
    Malformed(String),
}

fn bad(what: impl Into<String>) -> CandumpError {
    CandumpError::Malformed(what.into())
}

/// Parses one line. `Ok(None)` for blank lines and `#` comments.
pub fn parse_line(line: &str) -> Result<Option<Record<'_>>, CandumpError> {
    let line = line.trim();
    if line.is_empty() || line.starts_with('#') {
        return Ok(None);
    }
    let (t, rest) = match line.strip_prefix('(') {
        Some(r) => {
            let close = r.find(')').ok_or_else(|| bad("timestamp without ')'"))?;
            let ts = &r[..close];
            let t: f64 = ts
                .trim()
                .parse()
                .map_err(|_| bad(format!("bad timestamp '{ts}'")))?;
            if !t.is_finite() {
                return Err(bad(format!("bad timestamp '{ts}'")));
            }
            (Some(t), r[close + 1..].trim_start())
        }
        None => (None, line),
    };
    let mut toks = rest.split_whitespace();
    let first = toks
        .next()
        .ok_or_else(|| bad("nothing after the timestamp"))?;
    if first.contains('#') {
        // `candump -L` / cansend without interface: `123#DEAD`.
        return parse_compact(first).map(|frame| {
            Some(Record {
                t,
                iface: None,
                frame,
            })
        });
    }
    let second = toks
        .next()
        .ok_or_else(|| bad("no frame after the interface"))?;
    if second.contains('#') {
        if toks.next().is_some() {
            return Err(bad("trailing text after the frame"));
        }
        return parse_compact(second).map(|frame| {
            Some(Record {
                t,
                iface: Some(first),
                frame,
            })
        });
    }
    // Human format: iface id [len] bytes...
    let iface = first;
    let id_str = second;
    let len_tok = toks
        .next()
        .ok_or_else(|| bad("no [length] after the identifier"))?;
    let len_str = len_tok
        .strip_prefix('[')
        .and_then(|s| s.strip_suffix(']'))
        .ok_or_else(|| bad(format!("expected [length], found '{len_tok}'")))?;
    let len: usize = len_str
        .parse()
        .map_err(|_| bad(format!("bad length '[{len_str}]'")))?;
    if len > MAX_PAYLOAD {
        return Err(bad(format!(
            "length [{len_str}] exceeds the {MAX_PAYLOAD}-byte CAN FD payload"
        )));
    }
    let fd = len_str.len() == 2;
    let id = parse_id(id_str)?;
    let mut payload = [0u8; MAX_PAYLOAD];
    let mut n = 0;
    for tok in toks {
        if n == 0 && tok == "remote" {
            return Err(CandumpError::Remote(id_str.to_string()));
        }
        if n == len {
            // candump -a appends the bytes as ASCII in quotes.
            if tok.starts_with('\'') {
                break;
            }
            return Err(bad(format!("more data bytes than the length [{len_str}]")));
        }
        if tok.len() != 2 {
            return Err(bad(format!("bad data byte '{tok}'")));
        }
        payload[n] =
            u8::from_str_radix(tok, 16).map_err(|_| bad(format!("bad data byte '{tok}'")))?;
        n += 1;
    }
    if n != len {
        return Err(bad(format!("{n} data bytes but length [{len_str}]")));
    }
    let frame = build(id, &payload[..n], fd)?;
    Ok(Some(Record {
        t,
        iface: Some(iface),
        frame,
    }))
}

fn parse_id(s: &str) -> Result<embedded_can::Id, CandumpError> {
    let extended = match s.len() {
        3 => false,
        8 => true,
        _ => {
            return Err(bad(format!(
                "identifier '{s}' must have 3 (standard) or 8 (extended) hex digits"
            )))
        }
    };
    let raw = u32::from_str_radix(s, 16).map_err(|_| bad(format!("bad identifier '{s}'")))?;
    make_id(raw, extended).ok_or_else(|| bad(format!("identifier '{s}' out of range")))
}

fn build(id: embedded_can::Id, data: &[u8], fd: bool) -> Result<Frame, CandumpError> {
    let f = if fd {
        Frame::fd_frame(id, data)
    } else if data.len() <= 8 {
        Frame::data_frame(id, data)
    } else {
        None
    };
    f.ok_or_else(|| {
        bad(format!(
            "{} payload of {} bytes is not a valid length",
            if fd { "CAN FD" } else { "classic" },
            data.len()
        ))
    })
}

/// `123#DEADBEEF`, `123##1DEADBEEF` (FD, flags nibble), `123#R` (remote).
fn parse_compact(s: &str) -> Result<Frame, CandumpError> {
    let hash = s.find('#').ok_or_else(|| bad("no '#'"))?;
    let id = parse_id(&s[..hash])?;
    let mut rest = &s[hash + 1..];
    let fd = rest.starts_with('#');
    if fd {
        // The character after ## is the FD flags nibble (BRS, ESI).
        let flags = rest[1..]
            .chars()
            .next()
            .ok_or_else(|| bad("no FD flags after '##'"))?;
        if !flags.is_ascii_hexdigit() {
            return Err(bad(format!("bad FD flags '{flags}'")));
        }
        rest = &rest[2..];
    } else if rest.starts_with(['R', 'r']) {
        return Err(CandumpError::Remote(s.to_string()));
    }
    // Classic frames may carry a `_X` length-code suffix (len8_dlc): ignore it.
    if !fd {
        if let Some(u) = rest.find('_') {
            rest = &rest[..u];
        }
    }
    let mut payload = [0u8; MAX_PAYLOAD];
    let mut n = 0;
    let mut digits = rest.bytes().filter(|&b| b != b'.');
    while let Some(hi) = digits.next() {
        let lo = digits
            .next()
            .ok_or_else(|| bad(format!("odd number of hex digits in '{s}'")))?;
        if n == MAX_PAYLOAD {
            return Err(bad(format!("payload over {MAX_PAYLOAD} bytes in '{s}'")));
        }
        let hex = |b: u8| {
            (b as char)
                .to_digit(16)
                .ok_or_else(|| bad(format!("bad hex digit '{}' in '{s}'", b as char)))
        };
        payload[n] = (hex(hi)? << 4 | hex(lo)?) as u8;
        n += 1;
    }
    build(id, &payload[..n], fd)
}

/// One `candump -L` line (without newline): `(1700000000.123456) vcan0 123#DEADBEEF`.
/// FD frames are written `123##0...` (flags nibble 0: absd's frames carry no BRS/ESI).
pub fn format_log_line(t: f64, iface: &str, frame: &Frame) -> String {
    use std::fmt::Write;
    // Sign and magnitude apart: -0.1 s is "(-0000000000.100000)", not floor and
    // remainder ("-1.900000"). candump itself never writes a negative time, but
    // a plant clock that starts before brake onset does.
    let micros = (t * 1e6).round() as i64;
    let (sign, mag) = if micros < 0 {
        ("-", micros.unsigned_abs())
    } else {
        ("", micros as u64)
    };
    let mut s = String::with_capacity(40 + 2 * frame.data().len());
    let _ = write!(
        s,
        "({sign}{:010}.{:06}) {iface} ",
        mag / 1_000_000,
        mag % 1_000_000
    );
    let width = if frame.is_extended() { 8 } else { 3 };
    let _ = write!(s, "{:0width$X}", frame.raw_id());
    if frame.is_remote_frame() {
        s.push_str("#R");
        if frame.dlc() > 0 {
            let _ = write!(s, "{:X}", frame.dlc());
        }
        return s;
    }
    s.push_str(if frame.is_fd() { "##0" } else { "#" });
    for b in frame.data() {
        let _ = write!(s, "{b:02X}");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(line: &str) -> Record<'_> {
        parse_line(line).unwrap().unwrap()
    }

    #[test]
    fn log_format() {
        let r = rec("(1700000000.123456) vcan0 123#DEADBEEF");
        assert_eq!(r.t, Some(1700000000.123456));
        assert_eq!(r.iface, Some("vcan0"));
        assert_eq!(r.frame.raw_id(), 0x123);
        assert!(!r.frame.is_extended() && !r.frame.is_fd());
        assert_eq!(r.frame.data(), &[0xDE, 0xAD, 0xBE, 0xEF]);
        let r = rec("(1700000000.000001) can1 18DAF110##1DEADBEEF");
        assert!(r.frame.is_extended() && r.frame.is_fd());
        assert_eq!(r.frame.raw_id(), 0x18DAF110);
        assert_eq!(r.frame.data(), &[0xDE, 0xAD, 0xBE, 0xEF]);
        let r = rec("123#");
        assert_eq!((r.t, r.iface, r.frame.data().len()), (None, None, 0));
        assert_eq!(rec("123#DE.AD").frame.data(), &[0xDE, 0xAD]);
        let fd12 = format!("(1.0) vcan0 7FF##0{}", "AB".repeat(12));
        assert_eq!(rec(&fd12).frame.data(), &[0xAB; 12]);
    }

    #[test]
    fn human_format() {
        let r = rec("  vcan0  123   [4]  DE AD BE EF");
        assert_eq!((r.t, r.iface), (None, Some("vcan0")));
        assert_eq!(r.frame.data(), &[0xDE, 0xAD, 0xBE, 0xEF]);
        assert!(!r.frame.is_fd());
        let r = rec("(1700000000.123456)  vcan0  123   [4]  DE AD BE EF");
        assert_eq!(r.t, Some(1700000000.123456));
        let r = rec("  vcan0  12345678  [08]  01 02 03 04 05 06 07 08");
        assert!(r.frame.is_fd() && r.frame.is_extended());
        assert_eq!(r.frame.raw_id(), 0x12345678);
        let r = rec("  vcan0  123   [0] ");
        assert_eq!(r.frame.data().len(), 0);
        let r = rec("  vcan0  123   [2]  41 42   'AB'");
        assert_eq!(r.frame.data(), b"AB");
    }

    #[test]
    fn skips_and_rejects() {
        assert_eq!(parse_line(""), Ok(None));
        assert_eq!(parse_line("   # comment"), Ok(None));
        assert!(matches!(
            parse_line("(1.0) vcan0 123#R"),
            Err(CandumpError::Remote(_))
        ));
        assert!(matches!(
            parse_line("  vcan0  123   [4]  remote request"),
            Err(CandumpError::Remote(_))
        ));
        for bad_line in [
            "(1.0 vcan0 123#00",
            "(x) vcan0 123#00",
            "vcan0 1234#00",                // 4 digits: neither standard nor extended
            "vcan0 800#00",                 // standard id over 0x7FF
            "vcan0 123#0",                  // odd digits
            "vcan0 123#0G",                 // bad hex
            "vcan0 123#000000000000000000", // 9 bytes classic
            "vcan0 123##0000000000000000000000", // 11 bytes: not an FD length
            "  vcan0  123   [4]  DE AD BE",
            "  vcan0  123   [2]  DE AD BE",
            "  vcan0  123   4  DE AD",
            "  vcan0  123   [9]  00 00 00 00 00 00 00 00 00",
            "vcan0",
            "vcan0 123#00 extra",
        ] {
            assert!(
                matches!(parse_line(bad_line), Err(CandumpError::Malformed(_))),
                "{bad_line}"
            );
        }
    }

    #[test]
    fn negative_times_keep_their_value() {
        let f = Frame::data_frame(make_id(0x100, false).unwrap(), &[1]).unwrap();
        let line = format_log_line(-0.1, "vcan0", &f);
        assert!(line.starts_with("(-0000000000.100000) "), "{line}");
        assert_eq!(rec(&line).t, Some(-0.1));
    }

    #[test]
    fn format_round_trips() {
        let id = make_id(0x0A0, false).unwrap();
        let f = Frame::data_frame(id, &[0x10, 0xA7, 0, 0, 0, 0, 0, 0xA0]).unwrap();
        let line = format_log_line(1700000000.123456, "vcan0", &f);
        assert_eq!(line, "(1700000000.123456) vcan0 0A0#10A70000000000A0");
        let r = rec(&line);
        assert_eq!(r.frame, f);
        assert_eq!(r.t, Some(1700000000.123456));
        let ext = make_id(0x18DAF110, true).unwrap();
        let fd = Frame::fd_frame(ext, &[1; 12]).unwrap();
        let line = format_log_line(0.5, "can0", &fd);
        assert_eq!(
            line,
            format!("(0000000000.500000) can0 18DAF110##0{}", "01".repeat(12))
        );
        assert_eq!(rec(&line).frame, fd);
    }
}
