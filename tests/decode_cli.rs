//! `absd decode` and `absd dbc` as a user runs them: stdin in, stdout/stderr
//! and exit code out. Expected values are computed by hand in the comments.

use crate::support;

use std::path::PathBuf;
use std::process::Output;
use support::absd;

fn abs_dbc() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("dbc/abs.dbc")
}

fn json_lines(out: &Output) -> Vec<serde_json::Value> {
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn decodes_all_input_formats_to_json() {
    let dbc = abs_dbc();
    // WHEEL_SPEEDS: FL raw 0x2710 = 10000 -> 100 rad/s; FR raw 1 (bit 15) -> 0.01;
    // alive 0xA in byte 7 high nibble.
    let input = "(1700000000.123456) vcan0 0A0#10A70000000000A0\n\
                 \x20 vcan0  0A0   [8]  10 A7 00 00 00 00 00 A0\n\
                 (1700000000.500000)  vcan1  0A0   [8]  10 A7 00 00 00 00 00 A0\n";
    let out = absd(
        &["decode", "--dbc", dbc.to_str().unwrap(), "--format", "json"],
        input,
    );
    assert!(out.status.success(), "{out:?}");
    let v = json_lines(&out);
    assert_eq!(v.len(), 3);
    for o in &v {
        let keys: Vec<&str> = o.as_object().unwrap().keys().map(|k| k.as_str()).collect();
        let mut sorted = keys.clone();
        sorted.sort();
        assert_eq!(sorted, ["extended", "id", "iface", "name", "signals", "t"]);
        assert_eq!(o["id"], 160);
        assert_eq!(o["extended"], false);
        assert_eq!(o["name"], "WHEEL_SPEEDS");
        let s = &o["signals"];
        assert!((s["WHL_SPD_FL"].as_f64().unwrap() - 100.0).abs() < 1e-9);
        assert!((s["WHL_SPD_FR"].as_f64().unwrap() - 0.01).abs() < 1e-12);
        assert_eq!(s["WHL_SPD_RL"].as_f64(), Some(0.0));
        assert_eq!(s["WHL_SPD_ALIVE"], 10);
        assert_eq!(s.as_object().unwrap().len(), 5);
    }
    assert_eq!(v[0]["t"].as_f64(), Some(1700000000.123456));
    assert_eq!(v[0]["iface"], "vcan0");
    assert!(v[1]["t"].is_null());
    assert_eq!(v[2]["iface"], "vcan1");
    assert_eq!(v[2]["t"].as_f64(), Some(1700000000.5));
}

#[test]
fn multiplexed_message_gives_switch_and_selected_page() {
    let dbc = abs_dbc();
    // Page 2 (raw 2 in bits 0..1), MU_EST_FL 4|12 = 1000 = 0x3E8 -> 1.000:
    // byte0 = 0x8 << 4 | 2 = 0x82, byte1 = 0x3E. MU_EST_FR 16|12 = 0x1F4 = 500 -> 0.5:
    // byte2 = 0xF4, byte3 low nibble = 0x1.
    let out = absd(
        &["decode", "--dbc", dbc.to_str().unwrap(), "--format", "json"],
        "110#823EF40100000000\n",
    );
    assert!(out.status.success());
    let v = json_lines(&out);
    let s = v[0]["signals"].as_object().unwrap();
    let mut names: Vec<&str> = s.keys().map(|k| k.as_str()).collect();
    names.sort();
    assert_eq!(
        names,
        [
            "MU_EST_FL",
            "MU_EST_FR",
            "MU_EST_RL",
            "MU_EST_RR",
            "STATUS_ALIVE",
            "STATUS_CRC",
            "STATUS_PAGE"
        ]
    );
    assert_eq!(s["STATUS_PAGE"], 2);
    assert!((s["MU_EST_FL"].as_f64().unwrap() - 1.0).abs() < 1e-12);
    assert!((s["MU_EST_FR"].as_f64().unwrap() - 0.5).abs() < 1e-12);
    assert!(v[0]["iface"].is_null());
}

#[test]
fn bad_lines_are_reported_and_skipped() {
    let dbc = abs_dbc();
    let input = "garbage\n\
                 (1.0) vcan0 123#00\n\
                 (2.0) vcan0 0C0#000000\n\
                 (3.0) vcan0 100#R\n\
                 \n\
                 # comment\n\
                 (4.0) vcan0 0C0#E803011F\n";
    let out = absd(
        &["decode", "--dbc", dbc.to_str().unwrap(), "--format", "json"],
        input,
    );
    assert!(out.status.success(), "bad lines do not fail the run");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("line 1:") && err.contains("malformed"),
        "{err}"
    );
    assert!(
        err.contains("line 2:") && err.contains("unknown standard identifier 0x123"),
        "{err}"
    );
    assert!(
        err.contains("line 3:") && err.contains("3 bytes") && err.contains("not decoded"),
        "{err}"
    );
    assert!(err.contains("line 4:") && err.contains("remote"), "{err}");
    assert!(
        !err.contains("line 5:") && !err.contains("line 6:"),
        "{err}"
    );
    let v = json_lines(&out);
    assert_eq!(v.len(), 1);
    // DRIVER_BRAKE: pressure 0|12 raw 0x3E8 = 1000 -> 100.0 bar; pedal bit 12 = 0
    // (byte1 = 0x03: bits 8..11 = 3, bit 12 = 0); alive 16|4 = 1; CRC byte 0x1F.
    let s = &v[0]["signals"];
    assert!((s["DRV_MC_PRESSURE"].as_f64().unwrap() - 100.0).abs() < 1e-9);
    assert_eq!(s["DRV_BRAKE_PEDAL"], 0);
    assert_eq!(s["DRV_BRAKE_ALIVE"], 1);
    assert_eq!(s["DRV_BRAKE_CRC"], 0x1F);
}

#[test]
fn text_format_is_default() {
    let dbc = abs_dbc();
    let out = absd(
        &["decode", "--dbc", dbc.to_str().unwrap()],
        "(1.0) vcan0 0A0#10A70000000000A0\n",
    );
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(
        s.starts_with("(1.0) vcan0 0A0#10A70000000000A0 :: WHEEL_SPEEDS("),
        "{s}"
    );
    assert!(s.contains("WHL_SPD_FL: 100.0 rad/s"), "{s}");
    assert!(s.contains("WHL_SPD_ALIVE: 10)"), "{s}");
}

#[test]
fn unreadable_dbc_exit_codes() {
    let out = absd(&["decode", "--dbc", "/nonexistent/abs.dbc"], "");
    assert_eq!(out.status.code(), Some(66));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/abs.dbc"));
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.dbc");
    std::fs::write(
        &bad,
        "VERSION \"\"\nNS_ :\nBS_:\nBU_: A\nBO_ 1 M: 8 A\n SG_ S : 0|8@1+ (1,0) [0|0 \"\" A\n",
    )
    .unwrap();
    let out = absd(&["decode", "--dbc", bad.to_str().unwrap()], "");
    assert_eq!(out.status.code(), Some(65));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(&format!("{}:6:", bad.display())), "{err}");
    let out = absd(&["dbc", bad.to_str().unwrap()], "");
    assert_eq!(out.status.code(), Some(65));
}

#[test]
fn dbc_listing() {
    let dbc = abs_dbc();
    let out = absd(&["dbc", dbc.to_str().unwrap()], "");
    assert!(out.status.success());
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(s.contains("5 messages"));
    let cmd = s
        .split("\n\n")
        .find(|b| b.starts_with("BRAKE_PRESSURE_CMD"))
        .unwrap();
    assert!(cmd.contains("cycle time: 1 ms"), "{cmd}");
    assert!(cmd.contains("senders:    ABS"), "{cmd}");
    assert!(cmd.contains("data id 0x10"), "{cmd}");
    let row = cmd
        .lines()
        .find(|l| l.trim_start().starts_with("CMD_P_FR "))
        .unwrap();
    let cols: Vec<&str> = row.split_whitespace().collect();
    assert_eq!(
        cols,
        ["CMD_P_FR", "12", "12", "intel", "unsigned", "0.1", "0", "0", "409.5", "bar", "-"]
    );
    let status = s
        .split("\n\n")
        .find(|b| b.starts_with("ABS_STATUS"))
        .unwrap();
    assert!(status
        .lines()
        .any(|l| l.split_whitespace().next() == Some("STATUS_PAGE") && l.ends_with(" M")));
    assert!(status
        .lines()
        .any(|l| l.split_whitespace().next() == Some("SLIP_RR") && l.ends_with(" m1")));
}

#[test]
fn dbc_bus_load_matches_hand_computation() {
    // Hand computation (see src/dbc/busload.rs): 285.4 kbit/s nominal,
    // 347.0 kbit/s with worst-case stuffing (ABS_STATUS in four pages).
    let dbc = abs_dbc();
    let out = absd(&["dbc", dbc.to_str().unwrap(), "--bus-load"], "");
    assert!(out.status.success());
    let s = String::from_utf8_lossy(&out.stdout);
    let total: Vec<&str> = s
        .lines()
        .find(|l| l.starts_with("total"))
        .unwrap()
        .split_whitespace()
        .collect();
    assert_eq!(total, ["total", "285.4", "347.0"]);
    assert!(
        s.contains("load at 500 kbit/s: 57.1 % nominal, 69.4 % with worst-case stuffing"),
        "{s}"
    );
    assert!(
        s.contains("load at 1000 kbit/s: 28.5 % nominal, 34.7 % with worst-case stuffing"),
        "{s}"
    );
    assert!(s.contains("47 + 8*DLC"));
    let out = absd(
        &[
            "dbc",
            dbc.to_str().unwrap(),
            "--bus-load",
            "--bitrate",
            "250000",
        ],
        "",
    );
    let s = String::from_utf8_lossy(&out.stdout);
    // 285400 / 250000 = 114.2 %: the matrix does not fit a 250 kbit/s bus.
    assert!(
        s.contains("load at 250 kbit/s: 114.2 % nominal, 138.8 % with worst-case stuffing"),
        "{s}"
    );
}

#[test]
fn extended_fd_motorola_and_float_signals() {
    let dir = tempfile::tempdir().unwrap();
    let dbc = dir.path().join("fd.dbc");
    // 2566844926 = 0x98FEF1FE: bit 31 marks the extended id 0x18FEF1FE.
    std::fs::write(
        &dbc,
        "VERSION \"\"\nNS_ :\nBS_:\nBU_: A B\nBO_ 2566844926 EXT_FD: 12 A\n \
         SG_ BE : 7|16@0+ (0.5,-10) [0|0] \"km/h\" B\n SG_ F32 : 32|32@1- (1,0) [0|0] \"\" B\n \
         SG_ U64 : 64|32@1+ (1,0) [0|0] \"\" B\nSIG_VALTYPE_ 2566844926 F32 : 1;\n",
    )
    .unwrap();
    // BE 7|16@0+: bytes 0..1 big-endian 0x0078 = 120 -> 120 * 0.5 - 10 = 50.
    // F32 32|32@1: bytes 4..7 little-endian 00 00 C0 3F = 1.5f32.
    // U64 64|32@1+: bytes 8..11 little-endian 0xFFFFFFFF = 4294967295 (exact integer).
    let input = "(1.0) can0 18FEF1FE##1007800000000C03FFFFFFFFF\n\
                 (2.0) can0 18FEF1FE#0078000000000000\n";
    let out = absd(
        &["decode", "--dbc", dbc.to_str().unwrap(), "--format", "json"],
        input,
    );
    assert!(out.status.success());
    let v = json_lines(&out);
    assert_eq!(v.len(), 1, "the 8-byte frame is reported, not decoded");
    assert_eq!(v[0]["id"], 0x18FE_F1FE);
    assert_eq!(v[0]["extended"], true);
    assert_eq!(v[0]["iface"], "can0");
    let s = &v[0]["signals"];
    assert!((s["BE"].as_f64().unwrap() - 50.0).abs() < 1e-12);
    assert_eq!(s["F32"].as_f64(), Some(1.5));
    assert_eq!(s["U64"].as_u64(), Some(4_294_967_295));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("line 2:") && err.contains("8 bytes") && err.contains("12"),
        "{err}"
    );
}

/// A DBC with long names, an FD message of 10 bytes, nested multiplexing,
/// Toyota checksums (the file name makes the family) and cycle times.
const VEHICLE: &str = r#"VERSION ""
NS_ :
BS_:
BU_: N1234567890123456789012345_0000
BO_ 300 M1234567890123456789012345_0000: 10 N1234567890123456789012345_0000
 SG_ S1234567890123456789012345_0000 : 0|8@1+ (1,0) [0|0] "" Vector__XXX
 SG_ TAIL : 72|8@1+ (1,0) [0|0] "" Vector__XXX
BO_ 400 NESTED: 8 Vector__XXX
 SG_ A M : 0|8@1+ (1,0) [0|0] "" Vector__XXX
 SG_ B m1M : 8|8@1+ (1,0) [0|0] "" Vector__XXX
 SG_ C m2 : 16|8@1+ (1,0) [0|0] "" Vector__XXX
 SG_ D m3 : 24|8@1+ (1,0) [0|0] "" Vector__XXX
BO_ 180 SPEED: 8 Vector__XXX
 SG_ COUNTER : 55|8@0+ (1,0) [0|255] "" Vector__XXX
 SG_ CHECKSUM : 63|8@0+ (1,0) [0|255] "" Vector__XXX
BA_DEF_ SG_  "SystemSignalLongSymbol" STRING ;
BA_DEF_ BO_  "SystemMessageLongSymbol" STRING ;
BA_DEF_ BU_  "SystemNodeLongSymbol" STRING ;
BA_DEF_ BO_  "GenMsgCycleTime" INT 0 10000;
BA_DEF_DEF_  "SystemSignalLongSymbol" "";
BA_DEF_DEF_  "SystemMessageLongSymbol" "";
BA_DEF_DEF_  "SystemNodeLongSymbol" "";
BA_ "SystemNodeLongSymbol" BU_ N1234567890123456789012345_0000 "NODE_WITH_A_NAME_LONGER_THAN_32_CHARACTERS";
BA_ "SystemMessageLongSymbol" BO_ 300 "MESSAGE_WITH_A_NAME_LONGER_THAN_32_CHARACTERS";
BA_ "SystemSignalLongSymbol" SG_ 300 S1234567890123456789012345_0000 "SIGNAL_WITH_A_NAME_LONGER_THAN_32_CHARACTERS";
BA_ "GenMsgCycleTime" BO_ 300 10;
SG_MUL_VAL_ 400 B A 1-1;
SG_MUL_VAL_ 400 C B 2-2;
SG_MUL_VAL_ 400 D B 3-5;
"#;

fn vehicle_dbc(dir: &std::path::Path) -> PathBuf {
    let p = dir.join("toyota_cli_test.dbc");
    std::fs::write(&p, VEHICLE).unwrap();
    p
}

#[test]
fn long_names_padding_and_nested_multiplexing() {
    let dir = tempfile::tempdir().unwrap();
    let dbc = vehicle_dbc(dir.path());
    // 300: 10 bytes travel in a 12-byte FD frame: decoded; 16 bytes and 8 bytes are not.
    // 400: A=1 selects B; B=4 lies in D's range 3-5: A, B, D present.
    let input = "(1.0) can0 12C##070000000000000000055AAAA\n\
                 (2.0) can0 12C##000000000000000000000000000000000\n\
                 (3.0) can0 12C#0000000000000000\n\
                 (4.0) can0 190#0104070900000000\n";
    let out = absd(
        &["decode", "--dbc", dbc.to_str().unwrap(), "--format", "json"],
        input,
    );
    assert!(out.status.success());
    let v = json_lines(&out);
    assert_eq!(v.len(), 2, "{v:?}");
    assert_eq!(
        v[0]["name"],
        "MESSAGE_WITH_A_NAME_LONGER_THAN_32_CHARACTERS"
    );
    assert_eq!(
        v[0]["signals"]["SIGNAL_WITH_A_NAME_LONGER_THAN_32_CHARACTERS"],
        0x70
    );
    assert_eq!(v[0]["signals"]["TAIL"], 0x55);
    let names: Vec<&str> = v[1]["signals"]
        .as_object()
        .unwrap()
        .keys()
        .map(|k| k.as_str())
        .collect();
    assert_eq!(names.len(), 3, "{names:?}");
    assert_eq!(v[1]["signals"]["D"], 9);
    assert!(v[1]["signals"].get("C").is_none());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("line 2:") && err.contains("padded to 12"),
        "{err}"
    );
    assert!(
        err.contains("line 3:") && err.contains("shorter than the DBC's length"),
        "{err}"
    );
    assert!(
        err.contains(
            "2 frames decoded; not decoded for their length: 1 shorter than the DBC's, 1 longer"
        ),
        "{err}"
    );
    // The listing shows long and short names, padding, the nested switch and the family.
    let out = absd(&["dbc", dbc.to_str().unwrap()], "");
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(
        s.contains("short name: M1234567890123456789012345_0000"),
        "{s}"
    );
    assert!(s.contains("S1234567890123456789012345_0000"), "{s}");
    assert!(
        s.contains("NODE_WITH_A_NAME_LONGER_THAN_32_CHARACTERS"),
        "{s}"
    );
    assert!(s.contains("(CAN FD, padded to 12 on the bus)"), "{s}");
    assert!(s.contains("m1M"), "{s}");
    assert!(s.contains("m3-5 of B"), "{s}");
    assert!(
        s.contains("toyota checksum CHECKSUM, counter COUNTER"),
        "{s}"
    );
}

#[test]
fn integrity_verdicts() {
    let dir = tempfile::tempdir().unwrap();
    let dbc = vehicle_dbc(dir.path());
    // Toyota checksum of SPEED (0xB4): 8 (length) + 0xB4 + the first 7 bytes.
    // Frame 1: counter 5 in byte 6: 8 + 180 + 5 = 193 = 0xC1. Frame 2: counter 6 -> 0xC2.
    // Frame 3: counter 6 again (0xC2): repeated. Frame 4: counter 7, checksum wrong.
    // Frame 6: counter 7 (0xC3). Frame 7: counter 9 (0xC5). Frame 8: counter 14 (0xCA).
    let input = "(1.0) can0 0B4#00000000000005C1\n\
                 (2.0) can0 0B4#00000000000006C2\n\
                 (3.0) can0 0B4#00000000000006C2\n\
                 (4.0) can0 0B4#00000000000007C2\n\
                 (5.0) can0 190#0000000000000000\n\
                 (6.0) can0 0B4#00000000000007C3\n\
                 (7.0) can0 0B4#00000000000009C5\n\
                 (8.0) can0 0B4#0000000000000ECA\n";
    let out = absd(
        &[
            "decode",
            "--dbc",
            dbc.to_str().unwrap(),
            "--format",
            "json",
            "--integrity",
        ],
        input,
    );
    assert!(out.status.success());
    let v: Vec<String> = json_lines(&out)
        .iter()
        .map(|o| o["integrity"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(v[0], "ok");
    assert_eq!(v[1], "ok");
    assert_eq!(v[2], "counter 6 repeated");
    assert!(
        v[3].contains("checksum mismatch") && v[3].contains("0xc3"),
        "{v:?}"
    );
    assert_eq!(v[4], "no check");
    // The daemon's rule: frame 4 failed its checksum, so its counter 7 was never taken;
    // 7 again after 6 is in order (opendbc's rule, decode's before issue 21: a repeat).
    assert_eq!(v[5], "ok");
    // 7 -> 9 with no checksum failure between: one frame lost on the way (up to 3 in a
    // row continue the sequence, protection::MAX_LOST_FRAMES).
    assert_eq!(v[6], "ok");
    // 9 -> 14: four values skipped, more than lost frames explain: a break.
    assert_eq!(v[7], "counter 14 skipped 4");
    // The same frames read as another family: every checksum fails.
    let out = absd(
        &[
            "decode",
            "--dbc",
            dbc.to_str().unwrap(),
            "--integrity",
            "--checksum",
            "subaru",
        ],
        "(1.0) can0 0B4#00000000000005C1\n",
    );
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(s.contains("[checksum mismatch"), "{s}");
    let out = absd(
        &[
            "decode",
            "--dbc",
            dbc.to_str().unwrap(),
            "--integrity",
            "--checksum",
            "nope",
        ],
        "",
    );
    assert_eq!(out.status.code(), Some(64));
}

#[test]
fn fd_bus_load() {
    let dir = tempfile::tempdir().unwrap();
    let dbc = vehicle_dbc(dir.path());
    // 300: 10 bytes padded to 12, every 10 ms: 100 x 30 = 3000 bit/s nominal (3400 stuffed),
    // 100 x 128 = 12800 bit/s data (15300 stuffed): at 500 k / 2 M: 0.6 % + 0.64 % = 1.24 %,
    // stuffed 0.68 % + 0.765 % = 1.445 % -> 1.4 %.
    let out = absd(
        &[
            "dbc",
            dbc.to_str().unwrap(),
            "--bus-load",
            "--bitrate",
            "500000",
        ],
        "",
    );
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(
        s.contains("load at 500 kbit/s (CAN FD data phase 2000 kbit/s): 1.2 % nominal, 1.4 % with worst-case stuffing"),
        "{s}"
    );
    let row: Vec<&str> = s
        .lines()
        .find(|l| l.starts_with("MESSAGE_WITH"))
        .unwrap()
        .split_whitespace()
        .collect();
    assert_eq!(
        row[2..],
        ["12", "10", "ms", "100", "30", "34", "3.0", "3.4", "128", "153", "12.8", "15.3"]
    );
}

fn data_dbc(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

/// canmatrix's CANopen export gives `Receive_PDO_Mapping_Parameter_1` to 0x301
/// and to 0x181: each frame decodes with its own identifier's signals.
#[test]
fn one_name_at_two_identifiers_decodes_by_identifier() {
    let dbc = data_dbc("canopen_duplicate_names.dbc");
    // 0x301: entries 2, mapped object 0x60400010 (bytes 1..4 little-endian), length 16.
    // 0x181: FL raw 0x2710 = 100 rad/s, RR raw 0xFFFF = -1 -> -0.01 rad/s.
    // 0x301 short (4 bytes): reported with 0x301, not with the other message's id.
    let input = "(1.0) can0 301#0210004060100000\n\
                 (2.0) can0 181#102700000000FFFF\n\
                 (3.0) can0 301#02100040\n";
    let out = absd(
        &["decode", "--dbc", dbc.to_str().unwrap(), "--format", "json"],
        input,
    );
    assert!(out.status.success(), "{out:?}");
    let v = json_lines(&out);
    assert_eq!(v.len(), 2, "{v:?}");
    let name = "Receive_PDO_Mapping_Parameter_1";
    assert_eq!(
        (v[0]["id"].as_u64(), v[0]["name"].as_str()),
        (Some(0x301), Some(name))
    );
    assert_eq!(v[0]["signals"]["Number_Of_Mapped_Objects"], 2);
    assert_eq!(v[0]["signals"]["Mapped_Object_1"], 0x6040_0010u64);
    assert_eq!(v[0]["signals"]["Mapped_Object_1_Length"], 16);
    assert_eq!(v[0]["signals"].as_object().unwrap().len(), 3);
    assert_eq!(
        (v[1]["id"].as_u64(), v[1]["name"].as_str()),
        (Some(0x181), Some(name))
    );
    assert!((v[1]["signals"]["WHEEL_SPEED_FL"].as_f64().unwrap() - 100.0).abs() < 1e-9);
    assert!((v[1]["signals"]["WHEEL_SPEED_RR"].as_f64().unwrap() + 0.01).abs() < 1e-12);
    assert_eq!(v[1]["signals"].as_object().unwrap().len(), 4);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("exceeds 11 bits"), "{err}");
    assert!(
        err.contains(&format!(
            "line 3: {name} (0x301): frame has 4 bytes, the DBC says 8"
        )),
        "{err}"
    );
    let warning = format!(
        "warning: {}:16: 2 messages are named {name}: 0x301 (line 11), 0x181 (line 16)",
        dbc.display()
    );
    assert!(err.contains(&warning), "{err}");
    // `absd dbc` lists both, warns on stderr and marks each in the listing.
    let out = absd(&["dbc", dbc.to_str().unwrap()], "");
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains(&warning));
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(s.contains("3 messages"), "{s}");
    let block = |id: &str| {
        s.split("\n\n")
            .find(|b| b.starts_with(&format!("{name} {id}")))
            .unwrap_or_else(|| panic!("no {id} in {s}"))
            .to_string()
    };
    assert!(block("0x301").contains("also given to 0x181; a config names this one \"0x301\""));
    assert!(block("0x181").contains("also given to 0x301; a config names this one \"0x181\""));
    assert!(
        block("0x181").contains("WHEEL_SPEED_FL") && !block("0x181").contains("Mapped_Object_1")
    );
}

/// canmatrix's j1939.dbc, reduced (DISP1 carries a 1600-bit signal), plus a
/// message over 64 bytes: each is set aside, the rest decodes, and their
/// frames are printed raw with the reason.
#[test]
fn messages_absd_cannot_represent_are_printed_raw() {
    let dir = tempfile::tempdir().unwrap();
    let dbc = dir.path().join("j1939_long_signal.dbc");
    let mut text = std::fs::read_to_string(data_dbc("j1939_long_signal.dbc")).unwrap();
    text +=
        "BO_ 2566844926 BIG: 100 Vector__XXX\n SG_ FIRST : 0|8@1+ (1,0) [0|0] \"\" Vector__XXX\n";
    let big_line = text.lines().position(|l| l.contains(" BIG:")).unwrap() + 1;
    std::fs::write(&dbc, &text).unwrap();
    // TSC1 (0x00000000): mode 1, speed 0x0302 = 770. DISP1 (0x00A80000): raw.
    // FLIC (0x00A90000): 2. BIG (0x18FEF1FE) in a 64-byte FD frame: raw.
    let big_frame = "11".repeat(64);
    let input = format!(
        "(1.0) can0 00000000#0102030405060708\n\
         (2.0) can0 00A80000#0102030405060708\n\
         (3.0) can0 00A90000#0200000000000000\n\
         (4.0) can0 18FEF1FE##0{big_frame}\n"
    );
    let out = absd(
        &["decode", "--dbc", dbc.to_str().unwrap(), "--format", "json"],
        &input,
    );
    assert!(out.status.success(), "{out:?}");
    let v = json_lines(&out);
    assert_eq!(v.len(), 4, "{v:?}");
    assert_eq!(v[0]["name"], "TSC1");
    assert_eq!(v[0]["signals"]["Engine_Override_Control_Mode"], 1);
    assert_eq!(v[0]["signals"]["Engine_Requested_Speed_Speed_Lim"], 770);
    assert_eq!(v[2]["name"], "FLIC");
    assert_eq!(v[2]["signals"]["Lane_Departure_Warning_Enable_Co"], 2);
    let keys = |o: &serde_json::Value| {
        let mut k: Vec<String> = o.as_object().unwrap().keys().cloned().collect();
        k.sort();
        k
    };
    let raw_keys = [
        "data",
        "extended",
        "id",
        "iface",
        "name",
        "not_decoded",
        "t",
    ];
    assert_eq!(keys(&v[1]), raw_keys);
    assert_eq!(
        (v[1]["name"].as_str(), v[1]["id"].as_u64()),
        (Some("DISP1"), Some(0xA8_0000))
    );
    assert_eq!(v[1]["data"], "0102030405060708");
    assert_eq!(
        v[1]["not_decoded"],
        "signal Text_Display_Character: signal length 1600 is not in 1..=64"
    );
    assert_eq!(keys(&v[3]), raw_keys);
    assert_eq!(
        (v[3]["name"].as_str(), v[3]["id"].as_u64()),
        (Some("BIG"), Some(0x18FE_F1FE))
    );
    assert_eq!(v[3]["data"].as_str(), Some(big_frame.as_str()));
    assert_eq!(v[3]["not_decoded"], "length 100 exceeds 64 bytes");
    let err = String::from_utf8_lossy(&out.stderr);
    let file = dbc.display();
    assert!(
        err.contains(&format!(
            "warning: {file}:30: message DISP1 (0x00A80000): signal Text_Display_Character: \
             signal length 1600 is not in 1..=64"
        )),
        "{err}"
    );
    assert!(
        err.contains(&format!(
            "warning: {file}:{big_line}: message BIG (0x18FEF1FE): length 100 exceeds 64 bytes"
        )),
        "{err}"
    );
    assert!(
        err.contains("2 frames decoded; 2 printed raw (messages absd cannot decode)"),
        "{err}"
    );
    // Text: the input line (its raw data) and the reason.
    let out = absd(&["decode", "--dbc", dbc.to_str().unwrap()], &input);
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(
        s.lines().any(|l| l
            == "(2.0) can0 00A80000#0102030405060708 :: DISP1 not decoded: signal \
                Text_Display_Character: signal length 1600 is not in 1..=64"),
        "{s}"
    );
    assert!(
        s.contains(":: FLIC(Lane_Departure_Warning_Enable_Co: 2)"),
        "{s}"
    );
    // `absd dbc` lists every message, the two marked, and warns.
    let out = absd(&["dbc", dbc.to_str().unwrap()], "");
    assert!(out.status.success(), "{out:?}");
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(s.contains("6 messages"), "{s}");
    assert!(
        s.contains("NOT DECODED: signal Text_Display_Character"),
        "{s}"
    );
    assert!(
        s.contains("NOT DECODED: length 100 exceeds 64 bytes"),
        "{s}"
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        err.lines().filter(|l| l.starts_with("warning: ")).count(),
        2,
        "{err}"
    );
}
