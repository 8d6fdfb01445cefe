//! Configuration: unknown keys and invalid values stop start-up with the key
//! and the reason; environment overrides are typed; the mapping is checked
//! against the DBC; `absd check-config` exits 0 / 78; the shipped example
//! configs (systemd/absd.toml, systemd/examples/*) validate.

use crate::support;

use absd::config::{self, EnvSource, Trigger};
use std::collections::HashMap;
use std::process::Command;
use support::{load_vehicle_config, root, test_toml, venv_opendbc_dir, without_tables};

fn base_text() -> String {
    std::fs::read_to_string(test_toml()).unwrap()
}

fn parse_err(text: &str, env: &[(&str, &str)]) -> String {
    let m: HashMap<String, String> = env
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    match config::parse(text, "test.toml", EnvSource::Map(m)) {
        Ok(_) => panic!("expected an error"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn unknown_keys_are_rejected_with_their_name() {
    let t = base_text().replace("[can]\n", "[can]\nifname = \"can0\"\n");
    let e = parse_err(&t, &[]);
    assert!(e.contains("ifname") && e.contains("unknown field"), "{e}");
    let t = base_text().replace("[wheels.fl]\n", "[wheels.fl]\nradius_mm = 310\n");
    let e = parse_err(&t, &[]);
    assert!(e.contains("radius_mm"), "{e}");
    let t = base_text() + "\n[bogus]\nx = 1\n";
    let e = parse_err(&t, &[]);
    assert!(e.contains("bogus"), "{e}");
    let e = parse_err(&base_text(), &[("ABSD__SUPERVISOR__RECOVERY", "3")]);
    assert!(
        e.contains("recovery"),
        "unknown key from the environment: {e}"
    );
}

#[test]
fn invalid_values_name_key_and_reason() {
    let e = parse_err(&base_text(), &[("ABSD__LOOP__PERIOD_MS", "0")]);
    assert!(e.contains("loop.period_ms") && e.contains("outside"), "{e}");
    let e = parse_err(&base_text(), &[("ABSD__LOOP__PERIOD_MS", "fast")]);
    assert!(e.contains("period_ms"), "{e}");
    let e = parse_err(&base_text(), &[("ABSD__LOOP__TRIGGER", "sometimes")]);
    assert!(e.contains("trigger") || e.contains("sometimes"), "{e}");
    let e = parse_err(&base_text(), &[("ABSD__WHEELS__RR__TORQUE_PER_BAR", "-12")]);
    assert!(e.contains("wheels.rr.torque_per_bar"), "{e}");
    let e = parse_err(&base_text(), &[("ABSD__SUPERVISOR__RECOVERY_SAMPLES", "0")]);
    assert!(e.contains("supervisor.recovery_samples"), "{e}");
    let e = parse_err(
        &base_text(),
        &[("ABSD__REALTIME__SCHED_FIFO_PRIORITY", "120")],
    );
    assert!(e.contains("sched_fifo_priority"), "{e}");
}

#[test]
fn diagnostics_keys_are_checked() {
    let with = |section: &str| base_text() + "\n[diagnostics]\n" + section;
    let e = parse_err(&with("state_directory = \"var/lib/absd\"\n"), &[]);
    assert!(
        e.contains("diagnostics.state_directory") && e.contains("not an absolute path"),
        "{e}"
    );
    // A directory for a memory that is off does nothing: an error, not a silent default.
    let e = parse_err(
        &with("fault_memory = false\nstate_directory = \"/var/lib/absd\"\n"),
        &[],
    );
    assert!(
        e.contains("diagnostics.state_directory") && e.contains("fault_memory = false"),
        "{e}"
    );
    let e = parse_err(&with("state_dir = \"/var/lib/absd\"\n"), &[]);
    assert!(
        e.contains("state_dir") && e.contains("unknown field"),
        "{e}"
    );
    let e = parse_err(
        &base_text(),
        &[("ABSD__DIAGNOSTICS__FAULT_MEMORY", "maybe")],
    );
    assert!(e.contains("fault_memory"), "{e}");
    let ok = config::parse(
        &with("state_directory = \"/var/lib/absd\"\n"),
        "test.toml",
        EnvSource::Map(HashMap::new()),
    )
    .unwrap();
    assert_eq!(
        ok.diagnostics.state_directory.as_deref(),
        Some(std::path::Path::new("/var/lib/absd"))
    );
    assert!(ok.diagnostics.fault_memory, "on by default");
}

#[test]
fn environment_overrides_are_typed() {
    let m: HashMap<String, String> = [
        ("ABSD__LOOP__PERIOD_MS", "2"),
        ("ABSD__LOOP__TRIGGER", "timer"),
        ("ABSD__CAN__IFACE", "can1"),
        ("ABSD__CAN__FD", "true"),
        ("ABSD__REALTIME__CPU_AFFINITY", "0,1"),
        ("ABSD__WHEELS__FL__RADIUS_M", "0.3"),
        ("ABSD__TELEMETRY__LOG_FORMAT", "json"),
    ]
    .iter()
    .map(|(k, v)| (k.to_string(), v.to_string()))
    .collect();
    let c = config::parse(&base_text(), "t", EnvSource::Map(m)).unwrap();
    assert_eq!(c.loop_.period_ms, 2.0);
    assert_eq!(c.loop_.trigger, Trigger::Timer);
    assert_eq!(c.can.iface, "can1");
    assert!(c.can.fd);
    assert_eq!(c.realtime.cpu_affinity, Some(vec![0, 1]));
    assert_eq!(c.wheels.fl.radius_m, 0.3);
    assert_eq!(c.telemetry.log_format, config::LogFormat::Json);
}

#[test]
fn mapping_is_checked_against_the_dbc() {
    let dbc = root().join("dbc/abs.dbc");
    let check = |text: &str| {
        let c = config::parse(text, "t", EnvSource::None).unwrap();
        let db = absd::dbc::Database::from_file(&dbc).unwrap();
        config::resolve::resolve_with(&c, &[db], "t")
            .map(|_| ())
            .unwrap_err()
            .to_string()
    };
    let e = check(&base_text().replacen("signal = \"WHL_SPD_FL\"", "signal = \"WHL_SPD_XX\"", 1));
    assert!(
        e.contains("inputs.wheel_speed.fl.signal") && e.contains("WHL_SPD_XX"),
        "{e}"
    );
    let e = check(&base_text().replacen("message = \"DRIVER_BRAKE\"", "message = \"NO_SUCH\"", 1));
    assert!(
        e.contains("inputs.driver.pressure.message") && e.contains("NO_SUCH"),
        "{e}"
    );
    let e = check(&base_text().replacen("fl = \"CMD_P_FL\"", "fl = \"CMD_ABS_FL\"", 1));
    assert!(
        e.contains("outputs.command.pressure.fl"),
        "a flag is not a pressure: {e}"
    );
    // A wheel speed in rad/s configured as km/h contradicts the DBC.
    let e = check(&base_text().replacen(
        "signal = \"WHL_SPD_RR\"",
        "signal = \"WHL_SPD_RR\"\nunit = \"km/h\"",
        1,
    ));
    assert!(e.contains("inputs.wheel_speed.rr.unit"), "{e}");
}

fn check_config(path: &std::path::Path, env: &[(&str, String)]) -> std::process::Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_absd"));
    cmd.arg("check-config").arg("--config").arg(path);
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.output().unwrap()
}

#[test]
fn check_config_exit_codes() {
    let ok = check_config(&test_toml(), &[]);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        base_text().replace("[loop]\n", "[loop]\nperiod = 1\n"),
    )
    .unwrap();
    let out = check_config(&bad, &[]);
    assert_eq!(out.status.code(), Some(78));
    assert!(String::from_utf8_lossy(&out.stderr).contains("period"));
    let out = check_config(&test_toml(), &[("ABSD__LOOP__PERIOD_MS", "-1".into())]);
    assert_eq!(
        out.status.code(),
        Some(78),
        "environment errors are config errors too"
    );
}

#[test]
fn shipped_example_config_validates() {
    let abs = root().join("dbc/abs.dbc").display().to_string();
    let out = check_config(
        &root().join("systemd/absd.toml"),
        &[("ABSD__DBC__PATH", abs)],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// opendbc's DBC directory: $ABSD_OPENDBC_DIR or the repo's .venv (tests/setup-venv.sh).
fn opendbc_dir() -> Option<std::path::PathBuf> {
    match std::env::var_os("ABSD_OPENDBC_DIR") {
        Some(d) => Some(d.into()),
        None => venv_opendbc_dir(),
    }
}

#[test]
fn vehicle_examples_validate_against_opendbc() {
    let Some(dir) = opendbc_dir() else {
        eprintln!("skipped: no opendbc (run tests/setup-venv.sh or set ABSD_OPENDBC_DIR)");
        return;
    };
    let abs = root().join("dbc/abs.dbc").display().to_string();
    for (file, dbc) in [
        ("toyota_prius_2010.toml", "toyota_prius_2010_pt.dbc"),
        ("volvo_v60_2015.toml", "volvo_v60_2015_pt.dbc"),
        ("vw_mqb.toml", "vw_mqb.dbc"),
    ] {
        let out = check_config(
            &root().join("systemd/examples").join(file),
            &[
                ("ABSD__DBC__PATH", dir.join(dbc).display().to_string()),
                ("ABSD__DBC__EXTRA", abs.clone()),
            ],
        );
        assert!(
            out.status.success(),
            "{file}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

fn example(file: &str, dbc: &std::path::Path) -> absd::config::Resolved {
    load_vehicle_config(&root().join("systemd/examples").join(file), dbc).unwrap()
}

/// Decodes one frame and returns the four wheel values of this frame (rad/s;
/// None for wheels carried by another message).
fn wheels_of(r: &absd::config::Resolved, id: u32, data: &[u8]) -> [Option<f64>; 4] {
    use absd::runtime::rx::{RxDecoder, Verdict};
    let mut dec = RxDecoder::new(&r.plan.slots);
    let f = absd::frame::Frame::data_frame(absd::frame::make_id(id, false).unwrap(), data).unwrap();
    let Verdict::Accepted { slot, .. } = dec.decode(&f) else {
        panic!("frame 0x{id:X} not accepted")
    };
    std::array::from_fn(|k| {
        (r.plan.wheels[k].slot == slot).then(|| dec.values(slot)[r.plan.wheels[k].value])
    })
}

#[test]
fn vehicle_frames_decode_to_rad_per_s() {
    let Some(dir) = opendbc_dir() else {
        eprintln!("skipped: no opendbc (run tests/setup-venv.sh or set ABSD_OPENDBC_DIR)");
        return;
    };
    let close = |a: Option<f64>, b: f64| a.is_some_and(|a| (a - b).abs() < 1e-9 * b.abs().max(1.0));
    const MPH: f64 = 0.44704; // m/s, exact
                              // Toyota WHEEL_SPEEDS 0x0AA, big-endian 16-bit raw, 0.0062 mph, offset -67.67:
                              // bytes 0-1 FR, 2-3 FL, 4-5 RR, 6-7 RL.
    let r = example(
        "toyota_prius_2010.toml",
        &dir.join("toyota_prius_2010_pt.dbc"),
    );
    let w = wheels_of(&r, 0x0AA, &[0x41, 0x51, 0x2A, 0xA3, 0x4E, 0x20, 0xFF, 0xFF]);
    let mph = |raw: f64| (raw * 0.0062 - 67.67) * MPH / 0.31;
    assert!(close(w[1], mph(16721.0)), "FR {:?}", w[1]); // 36.0002 mph
    assert!(close(w[0], mph(10915.0)), "FL {:?}", w[0]); // 0.003 mph
    assert!(close(w[3], mph(20000.0)), "RR {:?}", w[3]);
    assert!(
        w[2].unwrap().is_nan(),
        "RL raw 0xFFFF = 338.6 mph is above the DBC's 250 mph"
    );
    // Volvo wheelspeed0 0x235, big-endian, 0.01 km/h offset -327.68, unit from the config:
    // bytes 6-7 LF, 4-5 RF. Rear wheels are in wheelspeed1.
    let r = example("volvo_v60_2015.toml", &dir.join("volvo_v60_2015_pt.dbc"));
    let w = wheels_of(&r, 0x235, &[0, 0, 0, 0, 0x00, 0x00, 0x93, 0x88]);
    assert!(close(w[0], 50.0 / 3.6 / 0.31), "LF 50 km/h: {:?}", w[0]);
    assert!(
        w[1].unwrap().is_nan(),
        "RF raw 0 = -327.68 km/h is below the range"
    );
    assert!(w[2].is_none() && w[3].is_none());
    // VW ESP_19 0x0B2, little-endian, 0.0075 km/h: bytes 0-1 HL (RL), 2-3 HR, 4-5 VL (FL), 6-7 VR.
    let r = example("vw_mqb.toml", &dir.join("vw_mqb.dbc"));
    let w = wheels_of(&r, 0x0B2, &[0xA0, 0x0F, 0, 0, 0x40, 0x1F, 0, 0]);
    assert!(
        close(w[2], 30.0 / 3.6 / 0.31),
        "RL raw 4000 = 30 km/h: {:?}",
        w[2]
    );
    assert!(
        close(w[0], 60.0 / 3.6 / 0.31),
        "FL raw 8000 = 60 km/h: {:?}",
        w[0]
    );
    assert!(close(w[3], 0.0));
}

/// The test config with the `[wheels.<w>.actuator]` tables removed.
fn without_actuator_tables(text: &str) -> String {
    without_tables(text, |header| header.ends_with(".actuator]"))
}

#[test]
fn actuator_aware_needs_a_per_wheel_model_in_bar_per_s() {
    let base = base_text();
    // The test config models each wheel's modulator, converted per axle.
    let c = config::parse(&base, "t", EnvSource::None).unwrap();
    let front = c.wheels.fl.params().actuator.unwrap();
    let rear = c.wheels.rl.params().actuator.unwrap();
    assert_eq!(front.rise_rate_nm_per_s, Some(1000.0 * 20.0));
    assert_eq!(rear.rise_rate_nm_per_s, Some(1000.0 * 12.0));
    assert_eq!(rear.fall_rate_nm_per_s, Some(1500.0 * 12.0));
    assert!(c.warnings.is_empty(), "{:?}", c.warnings);
    // Aware without a model is an error naming the wheel, not a zero-lag model.
    let e = parse_err(&without_actuator_tables(&base), &[]);
    assert!(
        e.contains("wheels.fl.actuator") && e.contains("actuator_aware"),
        "{e}"
    );
    // Every key of the table is required; bounds are checked.
    let e = parse_err(&base.replacen("dead_time_s = 0.0\n", "", 1), &[]);
    assert!(e.contains("dead_time_s"), "{e}");
    let e = parse_err(&base, &[("ABSD__WHEELS__RR__ACTUATOR__LAG_S", "0.5")]);
    assert!(e.contains("wheels.rr.actuator.lag_s"), "{e}");
    let e = parse_err(
        &base,
        &[("ABSD__WHEELS__FR__ACTUATOR__DUMP_RATE_BAR_PER_S", "0")],
    );
    assert!(e.contains("wheels.fr.actuator.dump_rate_bar_per_s"), "{e}");
    // The scenario-style controller-level model is refused in the daemon.
    let e = parse_err(&base, &[("ABSD__CONTROLLER__ACTUATOR_LAG_S", "0.01")]);
    assert!(
        e.contains("controller.actuator_lag_s") && e.contains("[wheels.<w>.actuator]"),
        "{e}"
    );
    // A model that no controller uses is accepted with a warning.
    let m: HashMap<String, String> = [(
        "ABSD__CONTROLLER__ACTUATOR_AWARE".to_string(),
        "false".to_string(),
    )]
    .into();
    let c = config::parse(&base, "t", EnvSource::Map(m)).unwrap();
    assert!(
        c.warnings.iter().any(|w| w.contains("is not used")),
        "{:?}",
        c.warnings
    );
}

#[test]
fn switching_kind_ignores_the_other_kinds_keys_with_a_warning() {
    // PID has a slip_ref of its own, a number: the recommended "adaptive"
    // is no PID setting and an error, not ignored.
    let e = parse_err(&base_text(), &[("ABSD__CONTROLLER__KIND", "pid")]);
    assert!(e.contains("controller.slip_ref"), "{e}");
    let m: HashMap<String, String> = [
        ("ABSD__CONTROLLER__KIND".to_string(), "pid".to_string()),
        ("ABSD__CONTROLLER__SLIP_REF".to_string(), "0.15".to_string()),
    ]
    .into();
    let c = config::parse(&base_text(), "t", EnvSource::Map(m)).unwrap();
    assert_eq!(c.controller.kind(), "pid");
    let w = c.warnings.join("\n");
    assert!(
        w.contains("k1") && w.contains("epsilon") && w.contains("actuator_aware"),
        "{w}"
    );
    // A typo is still an error.
    let e = parse_err(&base_text(), &[("ABSD__CONTROLLER__EPSILLON", "0.003")]);
    assert!(e.contains("epsillon"), "{e}");
}

// ------------------------------------------------ names, identifiers, messages set aside

/// The test config with `[dbc]` path and extra (repository paths) in place
/// of abs.dbc alone.
fn with_dbcs(path: &str, extra: &str) -> String {
    base_text().replace(
        "path = \"dbc/abs.dbc\"",
        &format!(
            "path = {:?}\nextra = [{:?}]",
            root().join(path),
            root().join(extra)
        ),
    )
}

/// The test config with its wheel speeds from canmatrix's CANopen DBC, where
/// `Receive_PDO_Mapping_Parameter_1` is both 0x301 and 0x181 (the wheel
/// speeds are in 0x181), given as `wheels`; the rest from abs.dbc.
fn canopen_config(wheels: &str) -> String {
    with_dbcs("tests/data/canopen_duplicate_names.dbc", "dbc/abs.dbc")
        .replace(
            "message = \"WHEEL_SPEEDS\"",
            &format!("message = \"{wheels}\""),
        )
        .replace("signal = \"WHL_SPD_", "signal = \"WHEEL_SPEED_")
}

fn resolve_text(text: &str) -> Result<absd::config::Resolved, String> {
    let c = config::parse(text, "t", EnvSource::None).map_err(|e| e.to_string())?;
    let dbs: Vec<absd::dbc::Database> = [c.dbc.path.clone()]
        .iter()
        .chain(&c.dbc.extra)
        .map(|p| absd::dbc::Database::from_file(p).unwrap())
        .collect();
    config::resolve::resolve_with(&c, &dbs, "t").map_err(|e| e.to_string())
}

/// Resolves `text`, expecting an error that says every one of `parts`.
fn refused(text: &str, parts: &[&str]) {
    let e = resolve_text(text)
        .map(|_| ())
        .expect_err("expected a config error");
    for p in parts {
        assert!(e.contains(p), "{p:?} not in: {e}");
    }
}

/// The slot of the front-left wheel: (name, id, extended).
fn wheel_slot(r: &absd::config::Resolved) -> (String, u32, bool) {
    let s = &r.plan.slots[r.plan.wheels[0].slot];
    (s.name.clone(), s.id, s.extended)
}

#[test]
fn a_name_given_to_two_messages_is_refused_with_their_identifiers() {
    let name = "Receive_PDO_Mapping_Parameter_1";
    refused(
        &canopen_config(name),
        &[
            "key `inputs.wheel_speed.fl.message`",
            "`Receive_PDO_Mapping_Parameter_1` names 2 messages in",
            "canopen_duplicate_names.dbc: 0x301, 0x181",
            "give the identifier instead, e.g. message = \"0x301\"",
        ],
    );
    // The identifier picks the message, and its signals.
    let r = resolve_text(&canopen_config("0x181")).unwrap();
    assert_eq!(wheel_slot(&r), (name.to_string(), 0x181, false));
    assert!(r
        .plan
        .wheels
        .iter()
        .all(|w| w.slot == r.plan.wheels[0].slot));
    // FL raw 0x2710 = 100 rad/s, RR raw -2 = -0.02 rad/s (signed, 0.01 rad/s).
    let w = wheels_of(&r, 0x181, &[0x10, 0x27, 0, 0, 0, 0, 0xFE, 0xFF]);
    assert!(
        (w[0].unwrap() - 100.0).abs() < 1e-9 && (w[3].unwrap() + 0.02).abs() < 1e-12,
        "{w:?}"
    );
    // The DBC's warning reaches the operator as a note.
    assert!(
        r.notes.iter().any(|n| n.starts_with("dbc.path: ")
            && n.contains("canopen_duplicate_names.dbc:16: 2 messages are named")),
        "{:?}",
        r.notes
    );
    // The other message of that name has no wheel speeds; no message has 0x182.
    refused(
        &canopen_config("0x301"),
        &[
            "inputs.wheel_speed.fl.signal",
            "(0x301) has no signal `WHEEL_SPEED_FL`",
        ],
    );
    refused(
        &canopen_config("0x182"),
        &["no standard message 0x182 in the DBC file(s)"],
    );
}

#[test]
fn every_key_that_names_a_message_takes_the_identifier() {
    // loop.trigger_message and the keys of [inputs.checksum]: by the shared
    // name refused, by identifier accepted.
    let base = canopen_config("0x181");
    let trigger =
        |m: &str| base.replace("[loop]\n", &format!("[loop]\ntrigger_message = \"{m}\"\n"));
    refused(
        &trigger("Receive_PDO_Mapping_Parameter_1"),
        &[
            "loop.trigger_message",
            "0x301, 0x181",
            "trigger_message = \"0x301\"",
        ],
    );
    let r = resolve_text(&trigger("0x181")).unwrap();
    assert_eq!(r.plan.slots[r.plan.trigger_slot].id, 0x181);
    refused(&trigger("0x301"), &["(0x301) is not an input message"]);
    let checksum = |k: &str| format!("{base}\n[inputs.checksum]\n{k} = \"none\"\n");
    refused(
        &checksum("Receive_PDO_Mapping_Parameter_1"),
        &[
            "inputs.checksum.Receive_PDO_Mapping_Parameter_1",
            "0x301, 0x181",
            "[inputs.checksum] 0x181 = \"none\"",
        ],
    );
    let r = resolve_text(&checksum("0x181")).unwrap();
    assert!(
        r.notes
            .iter()
            .any(|n| n.contains("inputs.checksum.0x181 = \"none\"")),
        "{:?}",
        r.notes
    );
    refused(&checksum("0x301"), &["`0x301` is not an input message"]);
}

#[test]
fn identifiers_tell_standard_from_extended() {
    use absd::config::resolve::MessageRef;
    let id = |id, extended| Ok(MessageRef::Id { id, extended });
    assert_eq!(MessageRef::parse("0x181"), id(0x181, false));
    assert_eq!(MessageRef::parse("0X0181"), id(0x181, false));
    assert_eq!(MessageRef::parse("0x00000181"), id(0x181, true));
    assert_eq!(MessageRef::parse("0x18fef100"), id(0x18FE_F100, true));
    assert_eq!(
        MessageRef::parse("0x800"),
        id(0x800, true),
        "no standard id is over 0x7FF"
    );
    assert_eq!(
        MessageRef::parse("WHEEL_SPEEDS"),
        Ok(MessageRef::Name("WHEEL_SPEEDS"))
    );
    for bad in ["0x", "0x30G", "0x20000000", "0x000000181", "0x-1"] {
        let e = MessageRef::parse(bad).unwrap_err();
        assert!(
            e.contains("is not an identifier") && e.contains("\"0x00000301\""),
            "{bad}: {e}"
        );
    }
    // One number, a standard and an extended message: each by its spelling;
    // asking for the kind that is not there points to the other.
    let dir = tempfile::tempdir().unwrap();
    let dbc = dir.path().join("both.dbc");
    let wheels: String = ["FL", "FR", "RL", "RR"]
        .iter()
        .enumerate()
        .map(|(i, w)| {
            format!(
                " SG_ WHEEL_SPEED_{w} : {}|16@1+ (0.01,0) [0|655.34] \"rad/s\" A\n",
                16 * i
            )
        })
        .collect();
    let both = format!(
        "VERSION \"\"\nNS_ :\nBS_:\nBU_: A\nBO_ 385 STD: 8 A\n{wheels}BO_ 2147484033 EXT: 8 A\n{wheels}\
         BA_DEF_ BO_ \"GenMsgCycleTime\" INT 0 10000;\nBA_ \"GenMsgCycleTime\" BO_ 385 1;\n\
         BA_ \"GenMsgCycleTime\" BO_ 2147484033 1;\n"
    );
    std::fs::write(&dbc, &both).unwrap();
    let text = |wheels: &str| {
        canopen_config(wheels).replace(
            &format!(
                "{:?}",
                root().join("tests/data/canopen_duplicate_names.dbc")
            ),
            &format!("{dbc:?}"),
        )
    };
    let r = resolve_text(&text("0x181")).unwrap();
    assert_eq!(wheel_slot(&r), ("STD".into(), 0x181, false));
    let r = resolve_text(&text("0x00000181")).unwrap();
    assert_eq!(wheel_slot(&r), ("EXT".into(), 0x181, true));
    std::fs::write(&dbc, both.replace("BO_ 385 STD", "BO_ 386 STD")).unwrap();
    refused(
        &text("0x181"),
        &[
            "no standard message 0x181",
            "`EXT` (0x00000181) is the extended one: write \"0x00000181\"",
        ],
    );
}

/// abs.dbc's config with canmatrix's j1939.dbc (DISP1 has a 1600-bit signal)
/// as a further DBC, and the pedal from `pedal` (message and signal lines).
fn with_j1939(pedal: &str) -> String {
    with_dbcs("dbc/abs.dbc", "tests/data/j1939_long_signal.dbc").replace(
        "message = \"DRIVER_BRAKE\"\nsignal = \"DRV_BRAKE_PEDAL\"",
        pedal,
    )
}

#[test]
fn a_message_absd_cannot_decode_is_refused_only_where_the_config_uses_it() {
    let own_pedal = "message = \"DRIVER_BRAKE\"\nsignal = \"DRV_BRAKE_PEDAL\"";
    // Unused: accepted, with a note naming the file, the line and the reason.
    let r = resolve_text(&with_j1939(own_pedal)).unwrap();
    assert!(
        r.notes.iter().any(|n| n.starts_with("dbc.extra[0]: ")
            && n.contains("j1939_long_signal.dbc:30: message DISP1 (0x00A80000): signal Text_Display_Character")),
        "{:?}",
        r.notes
    );
    // An input from it, by name or identifier: refused, though the signal
    // itself is an ordinary one.
    for m in ["DISP1", "0x00A80000"] {
        refused(
            &with_j1939(&format!("message = \"{m}\"\nsignal = \"Text_Display_Index\"")),
            &[
                "inputs.driver.pedal.message",
                "`DISP1` (0x00A80000) cannot be decoded: signal Text_Display_Character: signal length 1600",
            ],
        );
    }
    // As an output: the same.
    refused(
        &with_j1939(own_pedal).replace("message = \"ABS_STATUS\"", "message = \"DISP1\""),
        &["outputs.status.message", "cannot be decoded"],
    );
    // Another J1939 message of that file is usable.
    let r = resolve_text(&with_j1939(
        "message = \"FLIC\"\nsignal = \"Lane_Departure_Warning_Enable_Co\"\ncycle_ms = 10",
    ))
    .unwrap();
    assert!(r
        .plan
        .slots
        .iter()
        .any(|s| s.name == "FLIC" && s.extended && s.id == 0xA9_0000));
}

#[test]
fn check_config_lists_the_identifiers_and_notes_the_dbc_warnings() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("absd.toml");
    std::fs::write(&cfg, canopen_config("Receive_PDO_Mapping_Parameter_1")).unwrap();
    let out = check_config(&cfg, &[]);
    assert_eq!(out.status.code(), Some(78));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("0x301, 0x181") && err.contains("message = \"0x301\""),
        "{err}"
    );
    // The identifier from the environment (a string, not a number).
    let keys = ["FL", "FR", "RL", "RR"].map(|w| format!("ABSD__INPUTS__WHEEL_SPEED__{w}__MESSAGE"));
    let env: Vec<(&str, String)> = keys
        .iter()
        .map(|k| (k.as_str(), "0x181".to_string()))
        .collect();
    let out = check_config(&cfg, &env);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(s.contains("Receive_PDO_Mapping_Parameter_1 (0x181)"), "{s}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.lines()
            .any(|l| l.starts_with("note: dbc.path: ") && l.contains(":16: 2 messages are named")),
        "{err}"
    );
}

#[test]
fn held_sample_k1t_applies_to_held_wheels_and_is_refused_where_it_would_do_nothing() {
    let at_100_hz: Vec<(String, &str)> = ["fl", "fr", "rl", "rr"]
        .iter()
        .map(|w| (format!("inputs.wheel_speed.{w}.cycle_ms"), "10"))
        .collect();
    let with = |extra: &[(&str, &str)]| {
        let mut o: Vec<(&str, &str)> = at_100_hz.iter().map(|(k, v)| (k.as_str(), *v)).collect();
        o.extend_from_slice(extra);
        support::try_test_config(&o)
    };
    // Timer mode, 10 ms wheel messages: every wheel is held, the key is taken.
    let r = with(&[
        ("loop.trigger", "timer"),
        ("controller.held_sample_k1t", "1.5"),
    ])
    .expect("held wheels take held_sample_k1t");
    assert!((0..4).all(|k| r.plan.wheel_held[k]));
    // Frame mode (the test config's): nothing is held, so the key would do nothing.
    let e = with(&[("controller.held_sample_k1t", "1.5")]).expect_err("a switch that does nothing");
    assert!(
        e.contains("controller.held_sample_k1t") && e.contains("do nothing"),
        "{e}"
    );
    // Timer mode at the loop's rate: not held either.
    let e = support::try_test_config(&[
        ("loop.trigger", "timer"),
        ("controller.held_sample_k1t", "1.5"),
    ])
    .expect_err("1 kHz wheels are not held");
    assert!(e.contains("controller.held_sample_k1t"), "{e}");
    // Out of the forward-Euler range.
    for bad in ["0", "2", "-1"] {
        let e = with(&[
            ("loop.trigger", "timer"),
            ("controller.held_sample_k1t", bad),
        ])
        .expect_err("out of range");
        assert!(e.contains("held_sample_k1t"), "{bad}: {e}");
    }
}

#[test]
fn held_on_repeat_is_taken_at_the_loops_rate_and_refused_where_the_wheel_is_held_anyway() {
    let key = "inputs.wheel_speed.rl.held_on_repeat";
    // Frame mode, and timer mode at the 1 ms cycle: every frame would be a sample.
    for trigger in ["frame", "timer"] {
        let r = support::try_test_config(&[("loop.trigger", trigger), (key, "true")])
            .unwrap_or_else(|e| panic!("{trigger}: {e}"));
        assert!(
            (0..4).all(|k| r.plan.wheel_held_on_repeat[k] == (k == 2)),
            "{trigger}"
        );
    }
    // Timer mode, a 100 Hz wheel message: held between its frames already.
    let mut o: Vec<(String, &str)> = ["fl", "fr", "rl", "rr"]
        .iter()
        .map(|w| (format!("inputs.wheel_speed.{w}.cycle_ms"), "10"))
        .collect();
    o.push(("loop.trigger".into(), "timer"));
    o.push((key.into(), "true"));
    let o: Vec<(&str, &str)> = o.iter().map(|(k, v)| (k.as_str(), *v)).collect();
    let e = support::try_test_config(&o).expect_err("a switch that does nothing");
    assert!(e.contains(key) && e.contains("do nothing"), "{e}");
}

#[test]
fn uds_identifiers_may_not_be_absds_own_frames() {
    let r = resolve_text(&base_text()).unwrap();
    let cmd = r.plan.command.id;
    let wheel = r.plan.slots[r.plan.wheels[0].slot].id;
    let uds = |phys: u32, resp: u32| {
        format!(
            "{}\n[uds]\nenabled = true\nphysical_request_id = {phys}\nresponse_id = {resp}\n",
            base_text()
        )
    };
    refused(
        &uds(wheel, 0x7E8),
        &[
            "uds.physical_request_id",
            &format!("0x{wheel:X}"),
            "an input",
        ],
    );
    refused(&uds(0x7E0, cmd), &["uds.response_id", "the command"]);
    let ok = resolve_text(&uds(0x7E0, 0x7E8)).unwrap();
    assert!(ok.config.uds.enabled);
    // A key of a server that is off does nothing: an error.
    let e = parse_err(&(base_text() + "\n[uds]\nresponse_id = 2024\n"), &[]);
    assert!(
        e.contains("uds.response_id") && e.contains("enabled = false"),
        "{e}"
    );
}
