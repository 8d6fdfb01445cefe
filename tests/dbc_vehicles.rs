//! Real vehicles' DBC features in the daemon's receive path and config:
//! long names resolving in the mapping (the short name with a note), the
//! vehicle checksum families chosen from the DBC's name or the config, padded
//! frames accepted and short ones rejected, and the shipped vehicle examples.

use crate::support;

use absd::config::{self, resolve::resolve_with, EnvSource};
use absd::dbc::Database;
use absd::frame::{make_id, Frame};
use absd::runtime::rx::{Reject, RxDecoder, Verdict};
use std::path::{Path, PathBuf};
use support::{load_vehicle_config, root, test_toml, venv_opendbc_dir, without_tables};

fn abs() -> Database {
    Database::from_file(&root().join("dbc/abs.dbc")).unwrap()
}

/// A car with Toyota-style messages (the file name makes the family): wheel
/// speeds with CHECKSUM in the last byte, long names on the driver message.
const CAR: &str = r#"VERSION ""
NS_ :
BS_:
BU_: ESC
BO_ 170 WHEEL_SPEEDS: 8 ESC
 SG_ WS_FL : 7|16@0+ (0.01,0) [0|600] "rad/s" XXX
 SG_ WS_FR : 23|16@0+ (0.01,0) [0|600] "rad/s" XXX
 SG_ WS_RL : 39|16@0+ (0.01,0) [0|600] "rad/s" XXX
 SG_ COUNTER : 51|4@0+ (1,0) [0|15] "" XXX
 SG_ CHECKSUM : 63|8@0+ (1,0) [0|255] "" XXX
BO_ 171 WHEEL_SPEEDS_REAR_RIGHT: 2 ESC
 SG_ WS_RR : 7|16@0+ (0.01,0) [0|600] "rad/s" XXX
BO_ 300 DRV_12345678901234567890123_0000: 5 ESC
 SG_ P_1234567890123456789012345_0000 : 0|12@1+ (0.1,0) [0|409.5] "bar" XXX
BA_DEF_ SG_  "SystemSignalLongSymbol" STRING ;
BA_DEF_ BO_  "SystemMessageLongSymbol" STRING ;
BA_DEF_DEF_  "SystemSignalLongSymbol" "";
BA_DEF_DEF_  "SystemMessageLongSymbol" "";
BA_ "SystemMessageLongSymbol" BO_ 300 "DRIVER_BRAKE_DEMAND_WITH_A_LONG_NAME";
BA_ "SystemSignalLongSymbol" SG_ 300 P_1234567890123456789012345_0000 "MASTER_CYLINDER_PRESSURE_LONG_NAME";
"#;

fn config_text(driver_msg: &str, driver_sig: &str, extra: &str) -> String {
    let base = std::fs::read_to_string(test_toml()).unwrap();
    let mut out = without_tables(&base, |header| header.starts_with("[inputs"));
    out.push_str(&format!(
        r#"
[inputs.wheel_speed.fl]
message = "WHEEL_SPEEDS"
signal = "WS_FL"
cycle_ms = 1.0
[inputs.wheel_speed.fr]
message = "WHEEL_SPEEDS"
signal = "WS_FR"
cycle_ms = 1.0
[inputs.wheel_speed.rl]
message = "WHEEL_SPEEDS"
signal = "WS_RL"
cycle_ms = 1.0
[inputs.wheel_speed.rr]
message = "WHEEL_SPEEDS_REAR_RIGHT"
signal = "WS_RR"
cycle_ms = 1.0
[inputs.driver.pressure]
message = "{driver_msg}"
signal = "{driver_sig}"
cycle_ms = 10.0
{extra}
"#
    ));
    out
}

fn resolve(
    car_name: &str,
    driver: (&str, &str),
    extra: &str,
) -> Result<absd::config::Resolved, String> {
    let cfg = config::parse(
        &config_text(driver.0, driver.1, extra),
        "test.toml",
        EnvSource::None,
    )
    .map_err(|e| e.to_string())?;
    let car = Database::parse(CAR, car_name).unwrap();
    resolve_with(&cfg, &[car, abs()], "test.toml").map_err(|e| e.to_string())
}

const LONG: (&str, &str) = (
    "DRIVER_BRAKE_DEMAND_WITH_A_LONG_NAME",
    "MASTER_CYLINDER_PRESSURE_LONG_NAME",
);

/// Toyota's checksum (opendbc toyota_checksum): length + id bytes + all bytes but the last.
fn toyota(id: u32, d: &mut [u8]) {
    let n = d.len();
    let s: u32 =
        n as u32 + (id & 0xFF) + (id >> 8) + d[..n - 1].iter().map(|&b| b as u32).sum::<u32>();
    d[n - 1] = s as u8;
}

fn frame(id: u32, data: &[u8]) -> Frame {
    Frame::data_frame(make_id(id, false).unwrap(), data).unwrap()
}

#[test]
fn long_names_resolve_and_short_names_with_a_note() {
    let r = resolve("toyota_test_car.dbc", LONG, "").unwrap();
    assert!(r.notes.is_empty(), "{:?}", r.notes);
    let short = resolve(
        "toyota_test_car.dbc",
        (
            "DRV_12345678901234567890123_0000",
            "P_1234567890123456789012345_0000",
        ),
        "",
    )
    .unwrap();
    assert_eq!(short.notes.len(), 2, "{:?}", short.notes);
    assert!(
        short.notes[0].contains("short name of `DRIVER_BRAKE_DEMAND_WITH_A_LONG_NAME`"),
        "{:?}",
        short.notes
    );
    assert!(
        short.notes[1].contains("MASTER_CYLINDER_PRESSURE_LONG_NAME"),
        "{:?}",
        short.notes
    );
    assert_eq!(
        short.plan.slots[short.plan.driver_pressure.slot].name,
        "DRIVER_BRAKE_DEMAND_WITH_A_LONG_NAME"
    );
}

#[test]
fn family_from_the_dbc_name_checks_frames_in_the_receive_path() {
    let r = resolve("toyota_test_car.dbc", LONG, "").unwrap();
    let slot = r.plan.wheels[0].slot;
    assert!(r.plan.slots[slot].e2e.is_some());
    let mut dec = RxDecoder::new(&r.plan.slots);
    let mut good = [0x03, 0xE8, 0x07, 0xD0, 0x0B, 0xB8, 0x00, 0];
    let mut frames = Vec::new();
    for c in 0..4u8 {
        let mut d = good;
        d[6] = (d[6] & 0xF0) | c; // COUNTER 51|4@0: byte 6, bits 3..0

        toyota(0xAA, &mut d);
        frames.push(d);
    }
    good = frames[0];
    assert!(matches!(
        dec.decode(&frame(0xAA, &good)),
        Verdict::Accepted { .. }
    ));
    assert!((dec.values(slot)[r.plan.wheels[0].value] - 10.0).abs() < 1e-9);
    // Next counter, one bit flipped: the checksum rejects it.
    let mut bad = frames[1];
    bad[2] ^= 0x10;
    assert_eq!(
        dec.decode(&frame(0xAA, &bad)),
        Verdict::Rejected {
            slot,
            reason: Reject::Crc
        }
    );
    // The sequence goes on (the rejected frame used its counter value).
    assert!(matches!(
        dec.decode(&frame(0xAA, &frames[2])),
        Verdict::Accepted { .. }
    ));
    // Repeated counter: rejected.
    assert_eq!(
        dec.decode(&frame(0xAA, &frames[2])),
        Verdict::Rejected {
            slot,
            reason: Reject::Counter
        }
    );
    // The same frames under a file name without a family and the config's
    // choice: identical verdicts; "none": unchecked, with a note.
    let mut x = "[inputs.checksum]\nWHEEL_SPEEDS = \"toyota\"\n".to_string();
    let r2 = resolve("renamed_car.dbc", LONG, &x).unwrap();
    assert_eq!(r2.plan.slots[slot].e2e, r.plan.slots[slot].e2e);
    x = "[inputs.checksum]\nWHEEL_SPEEDS = \"none\"\n".into();
    let r3 = resolve("toyota_test_car.dbc", LONG, &x).unwrap();
    assert!(r3.plan.slots[slot].e2e.is_none());
    assert!(r3
        .notes
        .iter()
        .any(|n| n.contains("without an integrity check")));
    let mut dec = RxDecoder::new(&r3.plan.slots);
    assert!(matches!(
        dec.decode(&frame(0xAA, &bad)),
        Verdict::Accepted { .. }
    ));
}

#[test]
fn checksum_choice_from_the_environment() {
    // The environment's keys arrive lowercased and override the file's.
    let env = [(
        "ABSD__INPUTS__CHECKSUM__WHEEL_SPEEDS".to_string(),
        "none".to_string(),
    )]
    .into_iter()
    .collect();
    let cfg = config::parse(
        &config_text(
            LONG.0,
            LONG.1,
            "[inputs.checksum]\nWHEEL_SPEEDS = \"toyota\"\n",
        ),
        "test.toml",
        EnvSource::Map(env),
    )
    .unwrap();
    let car = Database::parse(CAR, "toyota_test_car.dbc").unwrap();
    let r = resolve_with(&cfg, &[car, abs()], "test.toml").unwrap();
    assert!(r.plan.slots[r.plan.wheels[0].slot].e2e.is_none());
    assert!(
        r.notes
            .iter()
            .any(|n| n.contains("without an integrity check")),
        "{:?}",
        r.notes
    );
}

#[test]
fn checksum_config_errors() {
    // CHECKSUM / COUNTER signals but no family known: refused, naming the key.
    let e = resolve("renamed_car.dbc", LONG, "").unwrap_err();
    assert!(
        e.contains("inputs.checksum.WHEEL_SPEEDS") && e.contains("names no checksum family"),
        "{e}"
    );
    let e = resolve(
        "toyota_test_car.dbc",
        LONG,
        "[inputs.checksum]\nWHEEL_SPEEDS = \"toyoda\"\n",
    )
    .unwrap_err();
    assert!(
        e.contains("`toyoda` is not one of") && e.contains("hyundai-canfd"),
        "{e}"
    );
    let e = resolve(
        "toyota_test_car.dbc",
        LONG,
        "[inputs.checksum]\nNOT_AN_INPUT = \"toyota\"\n",
    )
    .unwrap_err();
    assert!(e.contains("inputs.checksum.NOT_AN_INPUT"), "{e}");
    let e = resolve(
        "toyota_test_car.dbc",
        LONG,
        "[inputs.checksum]\nWHEEL_SPEEDS_REAR_RIGHT = \"toyota\"\n",
    )
    .unwrap_err();
    assert!(e.contains("no checksum or counter signal"), "{e}");
}

#[test]
fn padded_frames_are_taken_and_short_ones_rejected() {
    let r = resolve("toyota_test_car.dbc", LONG, "").unwrap();
    let slot = r.plan.driver_pressure.slot;
    let mut dec = RxDecoder::new(&r.plan.slots);
    // DBC length 5: an 8-byte classic frame is a padded one; 4 bytes are too short.
    let v = dec.decode(&frame(300, &[0xE8, 0x03, 0, 0, 0, 0xFF, 0xFF, 0xFF]));
    assert!(matches!(v, Verdict::Accepted { .. }), "{v:?}");
    assert!((dec.values(slot)[r.plan.driver_pressure.value] - 100.0).abs() < 1e-9);
    assert_eq!(
        dec.decode(&frame(300, &[0xE8, 0x03, 0, 0])),
        Verdict::Rejected {
            slot,
            reason: Reject::Length
        }
    );
    // 12 bytes: not a padding of a 5-byte message (FD carries 5 exactly).
    let f12 = Frame::fd_frame(make_id(300, false).unwrap(), &[0; 12]).unwrap();
    assert!(matches!(
        dec.decode(&f12),
        Verdict::Rejected {
            reason: Reject::Length,
            ..
        }
    ));
}

/// opendbc's generated DBC `name` written to `dir` (opendbc builds some at run time).
fn generated(name: &str, dir: &Path) -> PathBuf {
    let out = dir.join(format!("{name}.dbc"));
    let py = root().join(".venv/bin/python");
    let st = std::process::Command::new(py)
        .args([
            "-c",
            "import sys; from opendbc import get_generated_dbcs; open(sys.argv[2], 'w').write(get_generated_dbcs()[sys.argv[1]])",
            name,
            out.to_str().unwrap(),
        ])
        .status()
        .unwrap();
    assert!(st.success());
    out
}

/// Every example config in systemd/examples validates against its opendbc DBC
/// (by the file name its `dbc.path` gives) with abs.dbc as the extra file.
#[test]
fn every_vehicle_example_validates() {
    let Some(dir) = venv_opendbc_dir() else {
        eprintln!("skipped: no opendbc (run tests/setup-venv.sh)");
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let mut n = 0;
    for e in std::fs::read_dir(root().join("systemd/examples")).unwrap() {
        let path = e.unwrap().path();
        let text = std::fs::read_to_string(&path).unwrap();
        let dbc_name = text
            .lines()
            .find_map(|l| l.strip_prefix("path = \""))
            .and_then(|p| p.trim_end_matches('"').rsplit('/').next())
            .unwrap()
            .to_string();
        let dbc = if dir.join(&dbc_name).exists() {
            dir.join(&dbc_name)
        } else {
            generated(dbc_name.trim_end_matches(".dbc"), tmp.path())
        };
        let r =
            load_vehicle_config(&path, &dbc).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        // The integrity checks the README's table of examples states.
        let checked: Vec<String> = r
            .plan
            .slots
            .iter()
            .filter_map(|s| match s.e2e.map(|e| e.checksum) {
                Some(absd::dbc::Checksum::Vehicle(f)) => Some(format!("{}:{}", s.name, f.name())),
                _ => None,
            })
            .collect();
        let want: &[&str] = match path.file_stem().unwrap().to_str().unwrap() {
            "vw_mqb" => &["ESP_05:vw-mqb-meb", "ESP_02:vw-mqb-meb"],
            "hyundai_canfd" => &["WHEEL_SPEEDS:hyundai-canfd"],
            _ => &[],
        };
        assert_eq!(checked, want, "{}", path.display());
        // Notes only for checks switched off on purpose (inputs.checksum = "none").
        assert!(
            r.notes
                .iter()
                .all(|n| n.contains("without an integrity check")),
            "{}: {:?}",
            path.display(),
            r.notes
        );
        n += 1;
    }
    assert!(n >= 6, "only {n} example configs");
}
