//! Vector ASC, as CANoe/CANalyzer and python-can's ASCWriter write it.
//!
//! Only what carries CAN frames is read: classic lines (`t ch id[x] Rx|Tx d dlc bytes...`) and
//! CAN FD lines (`t CANFD ch Rx|Tx id [name] brs esi dlc len bytes...`). Everything the format
//! adds after the bytes (`Length = ...`, bit timing, CRC) is ignored. Headers, events such as
//! `Start of measurement` and error frames are not frames; remote frames are counted as skipped.
//! `base dec` switches identifiers to decimal, as in the header of the file.

use super::Parsed;
use crate::frame::{make_id, Frame, MAX_PAYLOAD};

/// Header state carried from line to line.
#[derive(Default)]
pub(super) struct State {
    decimal_ids: bool,
}

impl State {
    pub(super) fn line<'a>(&mut self, raw: &'a str) -> Result<Parsed<'a>, String> {
        let l = raw.trim();
        if l.is_empty() || l.starts_with("//") {
            return Ok(Parsed::Nothing);
        }
        let mut toks = l.split_whitespace();
        let first = toks.next().unwrap_or("");
        let lower = first.to_ascii_lowercase();
        match lower.as_str() {
            "base" => {
                match toks.next().map(str::to_ascii_lowercase).as_deref() {
                    Some("hex") => self.decimal_ids = false,
                    Some("dec") => self.decimal_ids = true,
                    other => return Err(format!("`base` must be hex or dec, found {other:?}")),
                }
                return Ok(Parsed::Nothing);
            }
            "date" | "begin" | "end" | "internal" | "no" => return Ok(Parsed::Nothing),
            _ => {}
        }
        let t: f64 = match first.parse() {
            Ok(t) if f64::is_finite(t) && t >= 0.0 => t,
            _ => return Err(format!("expected a timestamp in seconds, found `{first}`")),
        };
        let Some(second) = toks.next() else {
            return Err("nothing after the timestamp".into());
        };
        if second.eq_ignore_ascii_case("canfd") {
            return self.fd(t, toks.collect());
        }
        if !second.bytes().all(|b| b.is_ascii_digit()) {
            // An event: `Start of measurement`, `Statistic: ...`, `SV: ...`, ...
            return Ok(Parsed::Skip(format!(
                "ASC event `{}`",
                l[first.len()..].trim()
            )));
        }
        let channel = second;
        let rest: Vec<&str> = toks.collect();
        let id_tok = *rest.first().ok_or("no identifier after the channel")?;
        if id_tok.eq_ignore_ascii_case("errorframe") {
            return Ok(Parsed::Skip("error frame".into()));
        }
        if rest.len() < 3 {
            return Err(format!("incomplete frame line: `{}`", l));
        }
        let id = self.id(id_tok)?;
        dir(rest[1])?;
        match rest[2] {
            "d" | "D" => {}
            "r" | "R" => return Ok(Parsed::Skip(format!("remote frame {id_tok}"))),
            other => {
                return Err(format!(
                    "expected `d` or `r` after the direction, found `{other}`"
                ))
            }
        }
        let dlc_tok = rest.get(3).ok_or("no DLC")?;
        let dlc = u8::from_str_radix(dlc_tok, 16)
            .ok()
            .filter(|&d| d <= 15)
            .ok_or_else(|| format!("bad DLC `{dlc_tok}`"))?;
        let n = usize::from(dlc.min(8));
        let bytes = rest.get(4..4 + n).ok_or_else(|| {
            format!(
                "DLC {dlc} needs {n} data bytes, the line has {}",
                rest.len().saturating_sub(4)
            )
        })?;
        let mut data = [0u8; 8];
        for (d, b) in data.iter_mut().zip(bytes) {
            *d = byte(b)?;
        }
        let frame = Frame::data_frame(id, &data[..n]).ok_or("not a valid classic frame")?;
        Ok(Parsed::Frame {
            t: Some(t),
            iface: channel,
            frame,
        })
    }

    fn fd<'a>(&self, t: f64, rest: Vec<&'a str>) -> Result<Parsed<'a>, String> {
        // CANFD ch dir id [symbolic name] brs esi dlc len bytes...
        if rest.len() < 7 {
            return Err("incomplete CAN FD line".into());
        }
        let channel = rest[0];
        if !channel.bytes().all(|b| b.is_ascii_digit()) {
            return Err(format!("bad CAN FD channel `{channel}`"));
        }
        dir(rest[1])?;
        if rest[2].eq_ignore_ascii_case("errorframe") {
            return Ok(Parsed::Skip("CAN FD error frame".into()));
        }
        let id = self.id(rest[2])?;
        let mut k = 3;
        if !matches!(rest[k], "0" | "1") {
            k += 1; // the symbolic name
        }
        let field = |i: usize| rest.get(i).copied().ok_or("incomplete CAN FD line");
        let (brs, esi) = (field(k)?, field(k + 1)?);
        if !matches!(brs, "0" | "1") || !matches!(esi, "0" | "1") {
            return Err(format!("bad BRS/ESI flags `{brs} {esi}`"));
        }
        let dlc_tok = field(k + 2)?;
        u8::from_str_radix(dlc_tok, 16)
            .ok()
            .filter(|&d| d <= 15)
            .ok_or_else(|| format!("bad DLC `{dlc_tok}`"))?;
        let len_tok = field(k + 3)?;
        let len: usize = len_tok
            .parse()
            .ok()
            .filter(|&n| n <= MAX_PAYLOAD)
            .ok_or_else(|| format!("bad data length `{len_tok}`"))?;
        let bytes = rest.get(k + 4..k + 4 + len).ok_or_else(|| {
            format!(
                "data length {len}, the line has {} bytes",
                rest.len().saturating_sub(k + 4)
            )
        })?;
        let mut data = [0u8; MAX_PAYLOAD];
        for (d, b) in data.iter_mut().zip(bytes) {
            *d = byte(b)?;
        }
        let frame = Frame::fd_frame(id, &data[..len])
            .ok_or_else(|| format!("{len} bytes is not a CAN FD length"))?;
        Ok(Parsed::Frame {
            t: Some(t),
            iface: channel,
            frame,
        })
    }

    fn id(&self, tok: &str) -> Result<embedded_can::Id, String> {
        let (digits, ext) = match tok.strip_suffix(['x', 'X']) {
            Some(d) => (d, true),
            None => (tok, false),
        };
        let raw = if self.decimal_ids {
            digits.parse::<u32>().ok()
        } else {
            u32::from_str_radix(digits, 16).ok()
        }
        .ok_or_else(|| format!("bad identifier `{tok}`"))?;
        // Vector writes 11-bit ids without the `x`; a bare id above 0x7FF is extended.
        make_id(raw, ext || raw > 0x7FF).ok_or_else(|| format!("identifier `{tok}` out of range"))
    }
}

fn dir(tok: &str) -> Result<(), String> {
    if tok.eq_ignore_ascii_case("rx") || tok.eq_ignore_ascii_case("tx") {
        Ok(())
    } else {
        Err(format!("expected Rx or Tx, found `{tok}`"))
    }
}

fn byte(tok: &str) -> Result<u8, String> {
    if tok.len() != 2 {
        return Err(format!("bad data byte `{tok}`"));
    }
    u8::from_str_radix(tok, 16).map_err(|_| format!("bad data byte `{tok}`"))
}

#[cfg(test)]
mod tests {
    use crate::capture::{parse_text, Format};
    use embedded_can::Frame as _;

    const PYTHON_CAN: &str = "date Tue Dec 15 07:00:00.000 am 2026
base hex  timestamps absolute
internal events logged
// version 9.0.0
Begin Triggerblock Tue Dec 15 07:00:00.000 am 2026
   0.000000 Start of measurement
   0.001000 1  0A0             Rx   d 8 10 A7 00 00 00 00 00 A0
   0.001200 1  100             Tx   d 8 01 02 03 04 05 06 07 08  Length = 0 BitCount = 0 ID = 256
   0.002000 1  18DAF110x       Rx   d 3 11 22 33
   0.002500 1  123             Rx   r 8
   0.003000 1  ErrorFrame
   0.004000 CANFD   2 Rx        123                                   1 0 9 12 01 02 03 04 05 06 07 08 09 0A 0B 0C        0    0     3000        0        0        0        0        0
End TriggerBlock
";

    #[test]
    fn reads_python_can_output() {
        let c = parse_text(PYTHON_CAN, "a.asc", None).unwrap();
        assert_eq!(c.format, Some(Format::Asc));
        let ids: Vec<u32> = c.frames.iter().map(|f| f.frame.raw_id()).collect();
        assert_eq!(ids, vec![0x0A0, 0x100, 0x18DAF110, 0x123]);
        assert_eq!(c.frames[0].t, Some(0.001));
        assert_eq!(c.frames[0].line, 7);
        assert_eq!(c.frames[1].frame.data(), &[1, 2, 3, 4, 5, 6, 7, 8]);
        assert!(c.frames[2].frame.is_extended());
        let fd = c.frames[3].frame;
        assert!(fd.is_fd() && fd.data().len() == 12 && fd.data()[11] == 0x0C);
        assert_eq!(c.ifaces, vec!["1", "2"]);
        // Start of measurement, the remote frame, the error frame.
        assert_eq!(c.skipped.len(), 3);
    }

    #[test]
    fn decimal_ids_and_errors() {
        let c = parse_text("base dec\n 0.1 1 160 Rx d 1 FF\n", "a", Some(Format::Asc)).unwrap();
        assert_eq!(c.frames[0].frame.raw_id(), 160);
        for (bad, what) in [
            (
                "base hex\n 0.1 1 0A0 Rx d 8 01 02\n",
                "line 2: DLC 8 needs 8 data bytes",
            ),
            (
                "base hex\n 0.1 1 0A0 Xx d 1 01\n",
                "line 2: expected Rx or Tx",
            ),
            ("base hex\n 0.1 1 0A0 Rx d 1 0G\n", "bad data byte"),
            ("base hex\n 0.1 1 ZZZ Rx d 1 01\n", "bad identifier"),
            ("base hex\n abc 1 0A0 Rx d 1 01\n", "expected a timestamp"),
            (
                "base hex\n 0.1 CANFD 1 Rx 123 0 0 9 11 01 02 03 04 05 06 07 08 09 0A 0B\n",
                "11 bytes is not a CAN FD length",
            ),
            (
                "base hex\n 0.1 CANFD 1 Rx 123 0 0 9 12 01\n",
                "data length 12, the line has 1 bytes",
            ),
            ("base oct\n", "line 1: `base` must be hex or dec"),
        ] {
            let e = parse_text(bad, "a.asc", Some(Format::Asc))
                .unwrap_err()
                .to_string();
            assert!(e.contains(what), "{bad:?}: {e}");
        }
    }
}
