//! Property tests of the codec and robustness tests of the loaders.
//!
//! Layouts are built with `SignalCodec::new` (the same constructor the DBC
//! loader uses). Bit placement is checked against an independent bit-by-bit
//! reference written here from the DBC numbering rules.

use absd::candump;
use absd::dbc::{ByteOrder, Database, SignalCodec, ValueKind};
use proptest::prelude::*;

const PAYLOAD: usize = 64;

/// Reference: raw value of a field, one bit at a time. Intel: raw bit k is
/// payload bit start+k. Motorola: the start bit is the MSB; the next less
/// significant bit is one lower in the byte, and after bit 0 of a byte comes
/// bit 7 of the next byte (pos + 15).
fn reference_raw(data: &[u8], start: u64, len: u64, order: ByteOrder) -> u64 {
    let bit = |pos: u64| ((data[(pos / 8) as usize] >> (pos % 8)) & 1) as u64;
    let mut raw = 0u64;
    match order {
        ByteOrder::Intel => {
            for k in 0..len {
                raw |= bit(start + k) << k;
            }
        }
        ByteOrder::Motorola => {
            let mut pos = start;
            for _ in 0..len {
                raw = (raw << 1) | bit(pos);
                pos = if pos.is_multiple_of(8) {
                    pos + 15
                } else {
                    pos - 1
                };
            }
        }
    }
    raw
}

/// A layout that fits the 64-byte payload: (start bit, length, order, kind).
fn layout() -> impl Strategy<Value = (u64, u64, ByteOrder, ValueKind)> {
    let kind = prop_oneof![
        4 => Just(ValueKind::Unsigned),
        4 => Just(ValueKind::Signed),
        1 => Just(ValueKind::Float32),
        1 => Just(ValueKind::Float64),
    ];
    (kind, 1u64..=64, any::<bool>(), any::<u64>()).prop_map(|(kind, len, intel, pick)| {
        let len = match kind {
            ValueKind::Float32 => 32,
            ValueKind::Float64 => 64,
            _ => len,
        };
        let order = if intel {
            ByteOrder::Intel
        } else {
            ByteOrder::Motorola
        };
        // Linear position of the first bit in transmission order, 0..=512-len.
        let lin = pick % (PAYLOAD as u64 * 8 - len + 1);
        let start = match order {
            ByteOrder::Intel => lin,
            // Motorola: lin counts from the MSB of byte 0; start bit is the MSB.
            ByteOrder::Motorola => (lin / 8) * 8 + 7 - lin % 8,
        };
        (start, len, order, kind)
    })
}

fn scaling() -> impl Strategy<Value = (f64, f64)> {
    let factor = prop_oneof![
        Just(1.0),
        Just(0.01),
        Just(0.0062),
        (1e-6f64..1e3).prop_map(|f| f),
        (-1e3f64..-1e-6).prop_map(|f| f),
    ];
    let offset = prop_oneof![Just(0.0), Just(-67.67), -1e4f64..1e4];
    (factor, offset)
}

fn ulp(x: f64) -> f64 {
    let x = x.abs();
    if x == 0.0 {
        f64::MIN_POSITIVE
    } else {
        f64::from_bits(x.to_bits() + 1) - x
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn decode_raw_matches_reference((start, len, order, kind) in layout(),
                                    data in proptest::collection::vec(any::<u8>(), PAYLOAD)) {
        let c = SignalCodec::new(start, len, order, kind, 1.0, 0.0, 0.0, 0.0).unwrap();
        prop_assert_eq!(c.decode_raw(&data), Some(reference_raw(&data, start, len, order)));
        // The shortest payload that holds the field (byte-loop path, not the u64 word).
        let expected = reference_raw(&data, start, len, order);
        prop_assert_eq!(c.decode_raw(&data[..c.min_payload()]), Some(expected));
        let mut short = data[..c.min_payload()].to_vec();
        c.encode_raw(&mut short, !expected & c.raw_max()).unwrap();
        prop_assert_eq!(reference_raw(&short, start, len, order), !expected & c.raw_max());
        // One byte short of the field: None, never a panic or a partial value.
        prop_assert_eq!(c.decode_raw(&data[..c.min_payload() - 1]), None);
    }

    #[test]
    fn encode_raw_writes_only_the_field((start, len, order, kind) in layout(),
                                        background in proptest::collection::vec(any::<u8>(), PAYLOAD),
                                        raw in any::<u64>()) {
        let c = SignalCodec::new(start, len, order, kind, 1.0, 0.0, 0.0, 0.0).unwrap();
        let raw = raw & c.raw_max();
        let mut data = background.clone();
        c.encode_raw(&mut data, raw).unwrap();
        prop_assert_eq!(reference_raw(&data, start, len, order), raw);
        let mut mask = vec![0u8; PAYLOAD];
        c.encode_raw(&mut mask, c.raw_max()).unwrap();
        prop_assert_eq!(mask.iter().map(|b| b.count_ones()).sum::<u32>() as u64, len);
        for i in 0..PAYLOAD {
            prop_assert_eq!(data[i] & !mask[i], background[i] & !mask[i], "byte {} outside the field changed", i);
        }
    }

    #[test]
    fn encode_then_decode_within_half_a_step((start, len, order, kind) in layout(),
                                             (factor, offset) in scaling(),
                                             raw in any::<u64>(),
                                             jitter in -0.49f64..0.49) {
        let c = SignalCodec::new(start, len, order, kind, factor, offset, 0.0, 0.0).unwrap();
        let raw = raw & c.raw_max();
        let raw_value = c.raw_value(raw);
        prop_assume!(raw_value.is_finite());
        let physical = match kind {
            ValueKind::Unsigned | ValueKind::Signed => (raw_value + jitter) * factor + offset,
            _ => raw_value * factor + offset,
        };
        prop_assume!(physical.is_finite());
        let mut data = [0u8; PAYLOAD];
        match c.encode(&mut data, physical) {
            Ok(()) => {}
            Err(e) => {
                // Only where f64 itself cannot tell the value from the field's
                // bound (64-bit raws, huge floats) may the encoder refuse.
                let scaled = (physical - offset) / factor;
                let bound = match kind {
                    ValueKind::Unsigned => 2f64.powi(len as i32),
                    ValueKind::Signed => 2f64.powi(len as i32 - 1),
                    ValueKind::Float32 => f32::MAX as f64,
                    ValueKind::Float64 => f64::MAX,
                };
                prop_assert!(scaled.abs() >= bound * (1.0 - 1e-9) || (kind == ValueKind::Unsigned && scaled < 0.0 && scaled > -1.0),
                    "refused {} (scaled {}): {}", physical, scaled, e);
                return Ok(());
            }
        }
        let back = c.decode(&data).unwrap();
        // Half a raw step, plus the f64 rounding of the operands involved.
        let tol = match kind {
            ValueKind::Unsigned | ValueKind::Signed => 0.5 * factor.abs(),
            ValueKind::Float32 => (raw_value * factor).abs() * 2f64.powi(-23),
            ValueKind::Float64 => (raw_value * factor).abs() * 2f64.powi(-51),
        } + 8.0 * (ulp(physical) + ulp(offset) + ulp(raw_value * factor));
        prop_assert!((back - physical).abs() <= tol,
            "physical {} -> {} (err {}, tol {}), raw {:#x}", physical, back, (back - physical).abs(), tol, raw);
    }

    #[test]
    fn candump_parser_never_panics(line in "\\PC{0,80}") {
        let _ = candump::parse_line(&line);
    }

    #[test]
    fn candump_parser_never_panics_on_near_miss(id in "[0-9A-Fa-fxR#]{0,10}", data in "[0-9A-Fa-f#.R_ ]{0,40}") {
        let _ = candump::parse_line(&format!("(1.0) vcan0 {id}#{data}"));
        let _ = candump::parse_line(&format!("  vcan0  {id}  [{}]  {data}", data.len() % 70));
    }
}

const ABS_DBC: &str = include_str!("../dbc/abs.dbc");

/// One random edit of a text: delete, insert, replace or duplicate a span.
fn mutate(text: &str, ops: &[(u8, usize, usize, u8)]) -> String {
    let mut b = text.as_bytes().to_vec();
    for &(op, at, n, byte) in ops {
        if b.is_empty() {
            break;
        }
        let at = at % b.len();
        let end = (at + n % 40).min(b.len());
        match op % 4 {
            0 => {
                b.drain(at..end);
            }
            1 => b.insert(at, byte),
            2 => b[at] = byte,
            _ => {
                let span: Vec<u8> = b[at..end].to_vec();
                b.splice(at..at, span);
            }
        }
    }
    String::from_utf8_lossy(&b).into_owned()
}

/// Exercises a loaded database: decode payloads of every length, encode values.
fn exercise(db: &Database, payload: &[u8], value: f64) {
    for m in db.messages() {
        for len in [0, m.size.min(64), payload.len()] {
            let data = &payload[..len.min(payload.len())];
            m.for_each_decoded(data, |_, v| {
                let _ = v;
            });
        }
        let mut buf = [0u8; 64];
        for s in &m.signals {
            let _ = s.codec.encode(&mut buf[..m.size.min(64)], value);
            let _ = s.codec.encode(&mut buf[..1], value);
        }
        if let Some(e) = &m.e2e {
            absd::protection::protect(e, &mut buf[..m.size.min(64)], 3);
            let _ = absd::protection::verify(e, &buf[..m.size.min(64)]);
            let _ = absd::protection::verify(e, &buf[..2]);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    #[test]
    fn mutated_dbc_never_panics(ops in proptest::collection::vec((any::<u8>(), any::<usize>(), any::<usize>(), any::<u8>()), 1..6),
                                payload in proptest::collection::vec(any::<u8>(), 0..=64),
                                value in prop_oneof![any::<f64>(), -1e3f64..1e3]) {
        let text = mutate(ABS_DBC, &ops);
        match Database::parse(&text, "mutated.dbc") {
            Ok(db) => {
                for w in db.warnings() {
                    prop_assert!(w.to_string().starts_with("mutated.dbc"), "{}", w);
                }
                exercise(&db, &payload, value)
            }
            Err(e) => {
                prop_assert_eq!(e.file(), "mutated.dbc");
                prop_assert!(e.to_string().starts_with("mutated.dbc"), "{}", e);
            }
        }
    }

    #[test]
    fn random_text_never_panics(text in "\\PC{0,400}", payload in proptest::collection::vec(any::<u8>(), 0..=64)) {
        if let Ok(db) = Database::parse(&text, "random.dbc") {
            exercise(&db, &payload, 1.0);
        }
        let with_header = format!("VERSION \"\"\nNS_ :\nBS_:\nBU_: A\nBO_ 1 M: 8 A\n{text}");
        if let Ok(db) = Database::parse(&with_header, "random.dbc") {
            exercise(&db, &payload, 1.0);
        }
    }

    #[test]
    fn random_signal_lines_never_panic(start in 0u32..600, len in 0u32..80, order in 0u8..3, sign in "[+-]",
                                       factor in "(-?[0-9]{1,3}(\\.[0-9]{1,4})?|1e308|0)", size in 0u32..80,
                                       mux in "( M| m[0-9]{1,2}| m[0-9]M|)", vt in 0u8..4,
                                       payload in proptest::collection::vec(any::<u8>(), 0..=64)) {
        let text = format!(
            "VERSION \"\"\nNS_ :\nBS_:\nBU_: A\nBO_ 1 M: {size} A\n SG_ S{mux} : {start}|{len}@{order}{sign} ({factor},0) [0|0] \"\" A\n SG_ T : 0|8@1+ (1,0) [0|0] \"\" A\nSIG_VALTYPE_ 1 S : {vt};\n"
        );
        match Database::parse(&text, "sig.dbc") {
            Ok(db) => exercise(&db, &payload, 3.0),
            Err(e) => prop_assert!(e.to_string().starts_with("sig.dbc"), "{}", e),
        }
    }
}

#[test]
fn malformed_dbc_error_names_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("broken.dbc");
    // Line 48 of abs.dbc is the WHEEL_SPEEDS alive counter; break its layout.
    let lines: Vec<&str> = ABS_DBC.lines().collect();
    let n = lines
        .iter()
        .position(|l| l.contains("SG_ WHL_SPD_ALIVE"))
        .unwrap();
    let mut broken: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
    broken[n] = broken[n].replace("60|4@1+", "60|4@1+ (");
    std::fs::write(&path, broken.join("\n")).unwrap();
    let e = Database::from_file(&path).unwrap_err();
    assert_eq!(e.line(), Some(n + 1), "{e}");
    assert!(
        e.to_string()
            .starts_with(&format!("{}:{}:", path.display(), n + 1)),
        "{e}"
    );
    // A layout absd cannot compile (length 0) sets that message aside, not
    // the file, with a warning located on its SG_ line.
    broken[n] = lines[n].replace("60|4@1+", "60|0@1+");
    std::fs::write(&path, broken.join("\n")).unwrap();
    let db = Database::from_file(&path).unwrap();
    let w = db.warnings();
    assert_eq!(w.len(), 1, "{w:?}");
    assert_eq!(w[0].line, Some(n + 1), "{}", w[0]);
    assert!(
        w[0].to_string().starts_with(&format!(
            "{}:{}: message WHEEL_SPEEDS (0x0A0): signal WHL_SPD_ALIVE:",
            path.display(),
            n + 1
        )),
        "{}",
        w[0]
    );
    let ws = db.message_by_name("WHEEL_SPEEDS").unwrap();
    assert!(ws.unsupported.as_deref().unwrap().contains("WHL_SPD_ALIVE"));
    assert!(
        db.messages()
            .iter()
            .filter(|m| m.unsupported.is_none())
            .count()
            == 4
    );
}
