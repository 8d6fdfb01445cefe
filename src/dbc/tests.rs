//! Tests of loading: the project's own matrix, multiplexing, extended ids,
//! FD, float signals, located errors, messages set aside and names given twice.

use super::*;

const ABS_DBC: &str = include_str!("../../dbc/abs.dbc");

fn abs() -> Database {
    Database::parse(ABS_DBC, "dbc/abs.dbc").unwrap()
}

#[test]
fn loads_abs_matrix() {
    let db = abs();
    assert_eq!(db.messages().len(), 5);
    let ws = db.message_by_id(0x0A0, false).unwrap();
    assert_eq!(ws.name, "WHEEL_SPEEDS");
    assert_eq!(ws.size, 8);
    assert_eq!(ws.cycle_time_ms, Some(1));
    assert_eq!(ws.senders, vec!["WSS".to_string()]);
    assert!(db.message_by_id(0x0A0, true).is_none());
    let fl = ws.signal("WHL_SPD_FL").unwrap();
    assert_eq!(fl.unit, "rad/s");
    assert_eq!(fl.codec.raw_max(), 0x7FFF);
    assert_eq!((fl.codec.min(), fl.codec.max()), (0.0, 327.66));
    let e2e = ws.e2e.unwrap();
    assert!(e2e.crc.is_none());
    assert_eq!(e2e.counter.unwrap().start_bit(), 60);

    let cmd = db.message_by_name("BRAKE_PRESSURE_CMD").unwrap();
    assert_eq!(cmd.id, 0x100);
    let e2e = cmd.e2e.unwrap();
    assert_eq!(e2e.data_id, 0x10);
    assert_eq!(e2e.crc.unwrap().start_bit(), 56);
    assert_eq!(e2e.counter.unwrap().start_bit(), 52);
    assert_eq!(
        db.message_by_name("VEHICLE_MOTION")
            .unwrap()
            .e2e
            .unwrap()
            .data_id,
        0xB0
    );
    assert_eq!(
        db.message_by_name("DRIVER_BRAKE").unwrap().cycle_time_ms,
        Some(10)
    );
    assert!(db.comment.as_deref().unwrap().contains("CRC-8 SAE J1850"));
}

#[test]
fn abs_status_multiplexing() {
    let db = abs();
    let st = db.message_by_id(0x110, false).unwrap();
    assert!(st.unsupported.is_none());
    assert_eq!(st.multiplexor().unwrap().name, "STATUS_PAGE");
    // Page 1: STATUS_PAGE raw 1 in bits 0..1; SLIP_FL 4|12@1- = -5 (0xFFB):
    // bits 4..15: byte0 high nibble = 0xB, byte1 = 0xFF. byte0 = 0xB1.
    let data = [0xB1, 0xFF, 0, 0, 0, 0, 0, 0];
    let mut got = Vec::new();
    st.for_each_decoded(&data, |s, v| got.push((s.name.clone(), v)));
    let names: Vec<&str> = got.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(
        names,
        [
            "STATUS_PAGE",
            "SLIP_FL",
            "SLIP_FR",
            "SLIP_RL",
            "SLIP_RR",
            "STATUS_ALIVE",
            "STATUS_CRC"
        ]
    );
    assert_eq!(got[0].1, 1.0);
    assert!((got[1].1 - -0.005).abs() < 1e-12);
    // Page 3 is the brake-gain estimate: the switch, four gains, the plain signals.
    let mut got = Vec::new();
    st.for_each_decoded(&[3, 0, 0, 0, 0, 0, 0, 0], |s, _| got.push(s.name.clone()));
    assert_eq!(
        got,
        [
            "STATUS_PAGE",
            "GAIN_EST_FL",
            "GAIN_EST_FR",
            "GAIN_EST_RL",
            "GAIN_EST_RR",
            "STATUS_ALIVE",
            "STATUS_CRC"
        ]
    );
}

const EXTRA: &str = r#"VERSION ""
NS_ :
BS_:
BU_: A B
BO_ 2566844926 EXT_FD: 64 A
 SG_ F32 : 0|32@1- (1,0) [0|0] "" B
 SG_ F64 : 448|64@1- (2,1) [0|0] "" B
 SG_ BE : 39|16@0+ (0.5,-10) [-10|100] "km/h" B
BO_ 100 BIGMUX: 8 A
 SG_ SEL M : 0|8@1+ (1,0) [0|0] "" B
 SG_ X m0 : 8|8@1+ (1,0) [0|0] "" B
 SG_ Y m1M : 16|8@1+ (1,0) [0|0] "" B
 SG_ Z m2 : 24|8@1+ (1,0) [0|0] "" B
SIG_VALTYPE_ 2566844926 F32 : 1;
SIG_VALTYPE_ 2566844926 F64 : 2;
"#;

#[test]
fn extended_fd_float_and_two_switches_without_sg_mul_val() {
    let db = Database::parse(EXTRA, "extra.dbc").unwrap();
    // 2566844926 = 0x98FEF1FE: bit 31 flags extended, id 0x18FEF1FE.
    let m = db.message_by_id(0x18FE_F1FE, true).unwrap();
    assert!(m.extended && m.is_fd());
    assert_eq!(m.size, 64);
    let mut data = [0u8; 64];
    let f32c = m.signal("F32").unwrap().codec;
    assert_eq!(f32c.kind(), ValueKind::Float32);
    f32c.encode(&mut data, -2.5).unwrap();
    assert_eq!(&data[..4], &(-2.5f32).to_le_bytes());
    let f64c = m.signal("F64").unwrap().codec;
    // physical 7 = raw 3.0 * 2 + 1; raw f64 3.0 in bytes 56..63 little-endian.
    f64c.encode(&mut data, 7.0).unwrap();
    assert_eq!(&data[56..], &3.0f64.to_le_bytes());
    assert_eq!(f64c.decode(&data), Some(7.0));
    // BE 39|16@0+: MSB byte4 bit7, bytes 4..5 big-endian; 50 km/h = (50+10)/0.5 = raw 120 = 0x0078.
    let be = m.signal("BE").unwrap();
    be.codec.encode(&mut data, 50.0).unwrap();
    assert_eq!(&data[4..6], &[0x00, 0x78]);
    assert!(be.codec.encode(&mut data, 100.5).is_err(), "above DBC max");
    // Two switches (SEL M, Y m1M) and no SG_MUL_VAL_: extended multiplexing
    // that assigns nothing, so every signal is always present (as cantools
    // decodes it: {'SEL': 0, 'X': 0, 'Y': 0, 'Z': 0}).
    let bm = db.message_by_name("BIGMUX").unwrap();
    assert!(bm.unsupported.is_none());
    let mut names = Vec::new();
    bm.for_each_decoded(&[0; 8], |s, _| names.push(s.name.clone()));
    assert_eq!(names, ["SEL", "X", "Y", "Z"]);
}

/// cantools' tests/files/dbc/issue_184_extended_mux_cascaded.dbc, reduced:
/// MUX_A selects muxed_A_1 (1) or the nested switch muxed_A_2_MUX_B (2),
/// which selects muxed_B_0 (0) or muxed_B_1 (1); plus ranges.
const CASCADED: &str = r#"VERSION ""
NS_ :
BS_:
BU_: A
BO_ 2147483649 ext_MUX_cascaded: 8 Vector__XXX
 SG_ muxed_B_1 m1 : 24|8@1- (1,0) [0|0] "" Vector__XXX
 SG_ muxed_B_0 m0 : 16|8@1- (1,0) [0|0] "" Vector__XXX
 SG_ muxed_A_2_MUX_B m2M : 8|8@1- (1,0) [0|0] "" Vector__XXX
 SG_ muxed_A_1 m1 : 8|8@1- (1,0) [0|0] "" Vector__XXX
 SG_ MUX_A M : 0|8@1- (1,0) [0|0] "" Vector__XXX
 SG_ RANGED m3 : 32|8@1+ (1,0) [0|0] "" Vector__XXX
BO_ 300 LOOP: 8 A
 SG_ P M : 0|8@1+ (1,0) [0|0] "" A
 SG_ Q m1M : 8|8@1+ (1,0) [0|0] "" A
 SG_ R m1M : 16|8@1+ (1,0) [0|0] "" A
 SG_ S m1 : 24|8@1+ (1,0) [0|0] "" A
SG_MUL_VAL_ 2147483649 muxed_B_1 muxed_A_2_MUX_B 1-1;
SG_MUL_VAL_ 2147483649 muxed_B_0 muxed_A_2_MUX_B 0-0;
SG_MUL_VAL_ 2147483649 muxed_A_2_MUX_B MUX_A 2-2;
SG_MUL_VAL_ 2147483649 muxed_A_1 MUX_A 1-1;
SG_MUL_VAL_ 2147483649 RANGED MUX_A 3-5, 9-9;
SG_MUL_VAL_ 300 Q R 1-1;
SG_MUL_VAL_ 300 R Q 1-1;
SG_MUL_VAL_ 300 S NOPE 1-1;
"#;

fn present(m: &Message, data: &[u8]) -> Vec<String> {
    let mut out = Vec::new();
    m.for_each_present(data, |s| out.push(s.name.clone()));
    out
}

#[test]
fn extended_multiplexing_nested_and_ranges() {
    let db = Database::parse(CASCADED, "cascaded.dbc").unwrap();
    let m = db.message_by_name("ext_MUX_cascaded").unwrap();
    assert!(m.unsupported.is_none(), "{:?}", m.unsupported);
    assert_eq!(m.multiplexor().unwrap().name, "MUX_A");
    assert_eq!(
        present(m, &[1, 0, 0, 0, 0, 0, 0, 0]),
        ["muxed_A_1", "MUX_A"]
    );
    assert_eq!(
        present(m, &[2, 0, 0, 0, 0, 0, 0, 0]),
        ["muxed_B_0", "muxed_A_2_MUX_B", "MUX_A"]
    );
    assert_eq!(
        present(m, &[2, 1, 0, 0, 0, 0, 0, 0]),
        ["muxed_B_1", "muxed_A_2_MUX_B", "MUX_A"]
    );
    // The nested switch selects nothing with 7; MUX_A 7 selects nothing.
    assert_eq!(
        present(m, &[2, 7, 0, 0, 0, 0, 0, 0]),
        ["muxed_A_2_MUX_B", "MUX_A"]
    );
    assert_eq!(present(m, &[7, 0, 0, 0, 0, 0, 0, 0]), ["MUX_A"]);
    // Ranges 3-5 and 9 (plus its own m3).
    for v in [3u8, 4, 5, 9] {
        assert_eq!(
            present(m, &[v, 0, 0, 0, 0, 0, 0, 0]),
            ["MUX_A", "RANGED"],
            "{v}"
        );
    }
    assert_eq!(present(m, &[6, 0, 0, 0, 0, 0, 0, 0]), ["MUX_A"]);
    let nested = m.signal("muxed_A_2_MUX_B").unwrap();
    assert!(matches!(
        nested.mux,
        MuxRole::Multiplexed {
            is_switch: true,
            ..
        }
    ));
    assert_eq!(nested.mux.single_value(), Some(2));
    assert_eq!(m.signal("RANGED").unwrap().mux.single_value(), None);
    // A cycle (Q selects R selects Q) and an unknown switch: never present.
    let l = db.message_by_name("LOOP").unwrap();
    assert_eq!(l.signal("Q").unwrap().mux, MuxRole::Unreachable);
    assert_eq!(l.signal("S").unwrap().mux, MuxRole::Unreachable);
    assert_eq!(present(l, &[1, 1, 1, 1, 0, 0, 0, 0]), ["P"]);
}

#[test]
fn long_names_of_messages_signals_and_nodes() {
    let text = r#"VERSION ""
NS_ :
BS_:
BU_: N1234567890123456789012345_0000 RX
BO_ 1 M1234567890123456789012345_0000: 8 N1234567890123456789012345_0000
 SG_ S1234567890123456789012345_0000 : 0|8@1+ (1,0) [0|0] "" RX
 SG_ SHORT : 8|8@1+ (1,0) [0|0] "" RX
BA_DEF_ SG_  "SystemSignalLongSymbol" STRING ;
BA_DEF_ BO_  "SystemMessageLongSymbol" STRING ;
BA_DEF_ BU_  "SystemNodeLongSymbol" STRING ;
BA_DEF_DEF_  "SystemSignalLongSymbol" "";
BA_DEF_DEF_  "SystemMessageLongSymbol" "";
BA_DEF_DEF_  "SystemNodeLongSymbol" "";
BA_ "SystemNodeLongSymbol" BU_ N1234567890123456789012345_0000 "N123456789012345678901234567890123_node";
BA_ "SystemNodeLongSymbol" BU_ RX "RECEIVER_WITH_A_VERY_LONG_NAME_OVER_32";
BA_ "SystemMessageLongSymbol" BO_ 1 "M123456789012345678901234567890123_message";
BA_ "SystemSignalLongSymbol" SG_ 1 S1234567890123456789012345_0000 "S123456789012345678901234567890123_signal";
"#;
    let db = Database::parse(text, "long.dbc").unwrap();
    let m = db
        .message_by_name("M123456789012345678901234567890123_message")
        .unwrap();
    assert_eq!(m.short_name, "M1234567890123456789012345_0000");
    assert!(db
        .message_by_name("M1234567890123456789012345_0000")
        .is_none());
    assert_eq!(
        db.message_by_short_name("M1234567890123456789012345_0000")
            .unwrap()
            .name,
        m.name
    );
    assert_eq!(m.senders, ["N123456789012345678901234567890123_node"]);
    assert_eq!(
        db.nodes,
        [
            "N123456789012345678901234567890123_node",
            "RECEIVER_WITH_A_VERY_LONG_NAME_OVER_32"
        ]
    );
    let s = m
        .signal("S123456789012345678901234567890123_signal")
        .unwrap();
    assert_eq!(s.short_name, "S1234567890123456789012345_0000");
    assert_eq!(s.receivers, ["RECEIVER_WITH_A_VERY_LONG_NAME_OVER_32"]);
    assert_eq!(
        m.signal_by_short_name("S1234567890123456789012345_0000")
            .unwrap()
            .name,
        s.name
    );
    // A signal without a long name is found by its one name only.
    assert!(m.signal("SHORT").is_some() && m.signal_by_short_name("SHORT").is_none());
}

#[test]
fn padded_lengths() {
    // Exact, classic padding up to 8, FD padding to the next FD length.
    assert!(accepts_len(5, 5) && accepts_len(5, 8) && !accepts_len(5, 4));
    assert!(
        !accepts_len(5, 12),
        "5 bytes fit a 5-byte FD frame: 12 is no padding"
    );
    assert!(accepts_len(10, 12) && !accepts_len(10, 16) && !accepts_len(10, 10 - 1));
    assert!(
        accepts_len(10, 10),
        "a 10-byte frame cannot exist, but exact is exact"
    );
    assert!(accepts_len(33, 48) && !accepts_len(33, 64) && accepts_len(64, 64));
    assert!(!accepts_len(8, 12) && !accepts_len(12, 16));
    assert_eq!(fd_padded_len(10), 12);
    assert_eq!(fd_padded_len(49), 64);
    assert_eq!(fd_padded_len(7), 7);
}

#[test]
fn syntax_error_names_file_and_line() {
    let text =
        "VERSION \"\"\nNS_ :\nBS_:\nBU_: A\nBO_ 1 M: 8 A\n SG_ S : 0|8@1+ (1,0) [0|0 \"\" A\n";
    let e = Database::parse(text, "bad.dbc").unwrap_err();
    assert_eq!(e.file(), "bad.dbc");
    assert_eq!(e.line(), Some(6), "{e}");
    assert!(e.to_string().starts_with("bad.dbc:6:"), "{e}");
}

#[test]
fn layout_problem_sets_the_message_aside_with_its_line() {
    let text = "VERSION \"\"\nNS_ :\nBS_:\nBU_: A\nBO_ 1 M: 8 A\n SG_ OK : 0|8@1+ (1,0) [0|0] \"\" A\n SG_ S : 0|0@1+ (1,0) [0|0] \"\" A\nBO_ 2 N: 8 A\n SG_ X : 0|8@1+ (1,0) [0|0] \"\" A\n";
    let db = Database::parse(text, "bad.dbc").unwrap();
    let m = db.message_by_id(1, false).unwrap();
    let why = m.unsupported.as_deref().unwrap();
    assert!(
        why.contains("signal S") && why.contains("length 0"),
        "{why}"
    );
    // The signals that compiled stay (for the listing); the others load whole.
    assert_eq!(m.signals.len(), 1);
    assert!(db.message_by_id(2, false).unwrap().unsupported.is_none());
    let w = db.warnings();
    assert_eq!(w.len(), 1, "{w:?}");
    assert_eq!((w[0].file.as_str(), w[0].line), ("bad.dbc", Some(7)));
    assert!(
        w[0].to_string()
            .starts_with("bad.dbc:7: message M (0x001): signal S:"),
        "{}",
        w[0]
    );
    let text = text.replace("0|0@1+", "0|16@1+") + "SIG_VALTYPE_ 1 S : 1;\n";
    let db = Database::parse(&text, "bad.dbc").unwrap();
    let why = db.message_by_id(1, false).unwrap().unsupported.clone();
    assert!(why.as_deref().unwrap().contains("32 bits"), "{why:?}");
}

/// canmatrix's CANopen export: one name at 0x301 and at 0x181.
const DUPLICATE_NAMES: &str = include_str!("../../tests/data/canopen_duplicate_names.dbc");

#[test]
fn one_name_at_two_identifiers_is_two_messages() {
    let db = Database::parse(DUPLICATE_NAMES, "dup.dbc").unwrap();
    let name = "Receive_PDO_Mapping_Parameter_1";
    let rpdo = db.message_by_id(0x301, false).unwrap();
    let tpdo = db.message_by_id(0x181, false).unwrap();
    for m in [rpdo, tpdo] {
        assert_eq!(m.name, name);
        assert!(m.unsupported.is_none(), "{:?}", m.unsupported);
    }
    // Each keeps its own signals, comment and cycle time.
    assert!(rpdo.signal("Mapped_Object_1").is_some() && rpdo.signal("WHEEL_SPEED_FL").is_none());
    assert!(tpdo.signal("WHEEL_SPEED_FL").is_some() && tpdo.signal("Mapped_Object_1").is_none());
    assert_eq!(
        (rpdo.cycle_time_ms, tpdo.cycle_time_ms),
        (Some(100), Some(1))
    );
    assert!(tpdo.comment.as_deref().unwrap().contains("TPDO1"));
    let mut got = Vec::new();
    tpdo.for_each_decoded(&[0x10, 0x27, 0, 0, 0, 0, 0xFF, 0xFF], |s, v| {
        got.push((s.name.clone(), v))
    });
    assert_eq!(got[0], ("WHEEL_SPEED_FL".to_string(), 100.0));
    assert_eq!(got[3], ("WHEEL_SPEED_RR".to_string(), -0.01));
    // By name: both, in file order; no single answer.
    let ids: Vec<u32> = db.messages_by_name(name).iter().map(|m| m.id).collect();
    assert_eq!(ids, [0x301, 0x181]);
    assert!(db.message_by_name(name).is_none());
    // One warning, on the second BO_ line, naming both identifiers.
    let w = db.warnings();
    assert_eq!(w.len(), 1, "{w:?}");
    assert_eq!(w[0].line, Some(16));
    let t = w[0].to_string();
    assert!(
        t.contains(name) && t.contains("0x301 (line 11)") && t.contains("0x181 (line 16)"),
        "{t}"
    );
}

#[test]
fn a_standard_id_cut_to_16_bits_keeps_its_own_number() {
    // can-dbc stores 65921 = 0x10181 as 0x181: the message must neither take
    // the real 0x181's frames nor be named by that number.
    let text = "VERSION \"\"\nNS_ :\nBS_:\nBU_: A\nBO_ 385 REAL: 8 A\n SG_ X : 0|8@1+ (1,0) [0|0] \"\" A\nBO_ 65921 REAL: 8 A\n SG_ Y : 0|8@1+ (1,0) [0|0] \"\" A\n";
    let db = Database::parse(text, "cut.dbc").unwrap();
    let real = db.message_by_id(0x181, false).unwrap();
    assert!(real.unsupported.is_none() && real.signal("X").is_some());
    let cut = &db.messages()[1];
    assert_eq!(cut.id, 0x10181);
    assert_eq!(
        cut.unsupported.as_deref(),
        Some("standard identifier 0x10181 exceeds 11 bits")
    );
    let w: Vec<String> = db.warnings().iter().map(|w| w.to_string()).collect();
    assert!(
        w.iter().any(
            |w| w.starts_with("cut.dbc:7: message REAL (0x10181): standard identifier 0x10181")
        ),
        "{w:?}"
    );
}

#[test]
fn one_identifier_given_twice_warns_and_the_last_decodes() {
    let text = "VERSION \"\"\nNS_ :\nBS_:\nBU_: A\nBO_ 291 FIRST: 8 A\n SG_ X : 0|8@1+ (1,0) [0|0] \"\" A\nBO_ 291 SECOND: 8 A\n SG_ Y : 0|8@1+ (1,0) [0|0] \"\" A\n";
    let db = Database::parse(text, "twice.dbc").unwrap();
    assert_eq!(db.message_by_id(0x123, false).unwrap().name, "SECOND");
    let w: Vec<String> = db.warnings().iter().map(|w| w.to_string()).collect();
    assert_eq!(
        w,
        [
            "twice.dbc:7: 2 messages have the identifier 0x123: FIRST (line 5), SECOND (line 7); \
          absd decodes its frames as SECOND, the last (as cantools does)"
        ]
    );
}

/// Reduced from canmatrix's j1939.dbc: DISP1 carries a 1600-bit signal.
const LONG_SIGNAL: &str = include_str!("../../tests/data/j1939_long_signal.dbc");

#[test]
fn a_signal_over_64_bits_or_a_message_over_64_bytes_sets_one_message_aside() {
    let text = format!(
        "{LONG_SIGNAL}BO_ 2566844926 BIG: 100 Vector__XXX\n SG_ FIRST : 0|8@1+ (1,0) [0|0] \"\" Vector__XXX\n"
    );
    let big_line = text.lines().position(|l| l.contains(" BIG:")).unwrap() + 1;
    let db = Database::parse(&text, "j1939.dbc").unwrap();
    assert_eq!(db.messages().len(), 6);
    let disp1 = db.message_by_name("DISP1").unwrap();
    assert_eq!((disp1.id, disp1.extended), (0xA8_0000, true));
    assert_eq!(
        disp1.unsupported.as_deref(),
        Some("signal Text_Display_Character: signal length 1600 is not in 1..=64")
    );
    let big = db.message_by_name("BIG").unwrap();
    assert_eq!(
        big.unsupported.as_deref(),
        Some("length 100 exceeds 64 bytes")
    );
    for m in db.messages() {
        if !["DISP1", "BIG"].contains(&m.name.as_str()) {
            assert!(m.unsupported.is_none(), "{}: {:?}", m.name, m.unsupported);
        }
    }
    let ats = db.message_by_name("ATS").unwrap();
    let mut got = Vec::new();
    ats.for_each_decoded(&[0xFF; 8], |_, v| got.push(v));
    assert_eq!(got.last().copied(), Some((1u64 << 56) as f64 - 1.0));
    let w: Vec<(Option<usize>, String)> = db
        .warnings()
        .iter()
        .map(|w| (w.line, w.to_string()))
        .collect();
    assert_eq!(w.len(), 2, "{w:?}");
    assert_eq!(
        w[0].0,
        Some(30),
        "the SG_ line of Text_Display_Character: {w:?}"
    );
    assert!(w[0].1.starts_with("j1939.dbc:30: message DISP1 (0x00A80000): signal Text_Display_Character: signal length 1600"), "{w:?}");
    assert_eq!(w[1].0, Some(big_line), "{w:?}");
    assert!(
        w[1].1
            .contains("BIG (0x18FEF1FE): length 100 exceeds 64 bytes"),
        "{w:?}"
    );
}

#[test]
fn missing_file_is_io_error() {
    let e = Database::from_file(Path::new("/nonexistent/x.dbc")).unwrap_err();
    assert!(matches!(e, DbcError::Io { .. }));
    assert!(e.to_string().contains("/nonexistent/x.dbc"));
}

#[test]
fn sg_mul_val_restating_plain_mux_and_lone_m_switch() {
    // As in opendbc's vw_pq.dbc: the switch is written `m` (no M) and the
    // SG_MUL_VAL_ lines name it; each maps one value equal to the signal's mN.
    let text = "VERSION \"\"\nNS_ :\nBS_:\nBU_: A\nBO_ 648 M2: 8 A\n SG_ CODE m : 6|2@1+ (1,0) [0|3] \"\" A\n SG_ V0 m0 : 0|6@1+ (1,0) [0|63] \"\" A\n SG_ V1 m1 : 0|6@1+ (10,0) [0|630] \"\" A\nBO_ 100 TRUNC: 8 A\n SG_ X : 0|8@1+ (1,0) [0|0] \"\" A\nBO_ 70000 BIG: 8 A\n SG_ X : 0|8@1+ (1,0) [0|0] \"\" A\n\nSG_MUL_VAL_ 648 V0 CODE 0-0;\nSG_MUL_VAL_ 648 V1 CODE 1-1;\n";
    let db = Database::parse(text, "mux.dbc").unwrap();
    let m = db.message_by_name("M2").unwrap();
    assert!(m.unsupported.is_none(), "{:?}", m.unsupported);
    assert_eq!(m.multiplexor().unwrap().name, "CODE");
    // CODE raw 1 in bits 6..7 (0x40), V1 raw 5 in bits 0..5 -> 0x45 -> 50.
    let mut got = Vec::new();
    m.for_each_decoded(&[0x45, 0, 0, 0, 0, 0, 0, 0], |s, v| {
        got.push((s.name.clone(), v))
    });
    assert_eq!(got, [("CODE".to_string(), 1.0), ("V1".to_string(), 50.0)]);
    // 70000 = 0x11170 has no 11-bit spelling (can-dbc would truncate it to 16 bits).
    let big = db.message_by_name("BIG").unwrap();
    assert!(
        big.unsupported.as_deref().unwrap().contains("0x11170"),
        "{:?}",
        big.unsupported
    );
    assert!(db.message_by_name("TRUNC").unwrap().unsupported.is_none());
}
