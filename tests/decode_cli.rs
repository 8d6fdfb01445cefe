//! `absd decode` and `absd dbc` as a user runs them: stdin in, stdout/stderr
//! and exit code out. Expected values are computed by hand in the comments.

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Output, Stdio};

fn abs_dbc() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("dbc/abs.dbc")
}

fn absd(args: &[&str], stdin: &str) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_absd"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(stdin.as_bytes())
        .unwrap();
    child.wait_with_output().unwrap()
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
    // Hand computation (see src/dbc/busload.rs): 274.3 kbit/s nominal,
    // 333.5 kbit/s with worst-case stuffing.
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
    assert_eq!(total, ["total", "274.3", "333.5"]);
    assert!(
        s.contains("load at 500 kbit/s: 54.9 % nominal, 66.7 % with worst-case stuffing"),
        "{s}"
    );
    assert!(
        s.contains("load at 1000 kbit/s: 27.4 % nominal, 33.4 % with worst-case stuffing"),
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
    // 274300 / 250000 = 109.7 %: the matrix does not fit a 250 kbit/s bus.
    assert!(
        s.contains("load at 250 kbit/s: 109.7 % nominal, 133.4 % with worst-case stuffing"),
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
