//! The SecOC profile against the whole in-memory daemon (dbc/abs-secoc.dbc,
//! frame trigger): authentic frames drive it exactly as classic ones do; a
//! sender without the key (alone or interleaved) and replays of recorded
//! authentic frames are rejected and change nothing; the key's file rules.

use crate::support;

use absd::config;
use absd::dbc::Database;
use absd::frame::{make_id, Frame};
use absd::protection::secoc::{self, Authenticator, FreshnessCheck, SecOcKey};
use embedded_can::Frame as _;
use std::collections::HashMap;
use std::os::unix::fs::PermissionsExt;
use std::path::Path;
use support::{load_config, root, test_toml, Harness};

const KEY: [u8; 16] = [
    0x8f, 0x1c, 0x2a, 0x4b, 0x6d, 0x0e, 0x3f, 0x5a, 0x7c, 0x9b, 0x1d, 0x2e, 0x4f, 0x6a, 0x8c, 0x0b,
];

fn key_file(dir: &Path, mode: u32) -> std::path::PathBuf {
    let p = dir.join("secoc.key");
    let hex: String = KEY.iter().map(|b| format!("{b:02x}")).collect();
    std::fs::write(&p, format!("{hex}\n")).unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode)).unwrap();
    p
}

fn load(overrides: &[(&str, String)]) -> Result<config::Resolved, config::ConfigError> {
    load_config(&test_toml(), overrides)
}

fn secoc_config(key: &Path) -> config::Resolved {
    load(&[
        (
            "dbc.path",
            root().join("dbc/abs-secoc.dbc").display().to_string(),
        ),
        ("can.fd", "true".into()),
        ("secoc.key_file", key.display().to_string()),
        ("loop.idle_timeout_periods", "5000".into()),
    ])
    .expect("SecOC config resolves")
}

/// The legitimate sensors, with the key.
struct Sender {
    db: Database,
    auth: Authenticator,
    fv: HashMap<u32, u64>,
    counter: HashMap<u32, u8>,
}

impl Sender {
    fn new(auth: Authenticator) -> Self {
        Sender {
            db: Database::from_file(&root().join("dbc/abs-secoc.dbc")).unwrap(),
            auth,
            fv: HashMap::new(),
            counter: HashMap::new(),
        }
    }

    fn frame(&mut self, name: &str, values: &[(&str, f64)]) -> Frame {
        let m = self.db.message_by_name(name).unwrap();
        let mut d = vec![0u8; m.size];
        for (s, v) in values {
            m.signal(s).unwrap().codec.encode(&mut d, *v).unwrap();
        }
        let c = self.counter.entry(m.id).or_insert(0);
        if let Some(e) = &m.e2e {
            absd::protection::protect_counter(e, &mut d, *c);
        }
        *c = (*c + 1) & 15;
        let fv = self.fv.entry(m.id).or_insert(1);
        secoc::protect(
            &self.auth,
            &m.secoc.unwrap(),
            m.e2e.and_then(|e| e.crc),
            &mut d,
            *fv,
        );
        *fv += 1;
        if let Some(e) = &m.e2e {
            absd::protection::protect_crc(e, &mut d);
        }
        Frame::fd_frame(make_id(m.id, false).unwrap(), &d).unwrap()
    }

    fn wheels(&mut self, omega: [f64; 4]) -> Frame {
        self.frame(
            "WHEEL_SPEEDS",
            &[
                ("WHL_SPD_FL", omega[0]),
                ("WHL_SPD_FR", omega[1]),
                ("WHL_SPD_RL", omega[2]),
                ("WHL_SPD_RR", omega[3]),
            ],
        )
    }
}

/// A run of `steps` lockstep steps with wheels slipping (ABS active); `attack`
/// adds frames before each step's wheel speeds. Returns the decoded command
/// pressures, after checking each command's MAC and freshness.
fn run(key: &Path, steps: u64, mut attack: impl FnMut(u64, &Frame) -> Vec<Frame>) -> Vec<[f64; 4]> {
    let r = secoc_config(key);
    let mut h = Harness::start(&r);
    let auth = Authenticator::new(&SecOcKey::from_bytes(KEY));
    let mut tx = Sender::new(auth.clone());
    let db = Database::from_file(&root().join("dbc/abs-secoc.dbc")).unwrap();
    let cmd = db.message_by_name("BRAKE_PRESSURE_CMD").unwrap().clone();
    let mut check = FreshnessCheck::default();
    let mut out = vec![];
    let (v, r_w) = (20.0, 0.31);
    let mut last_ws = None;
    for k in 0..steps {
        if k % 10 == 0 {
            let f = tx.frame(
                "VEHICLE_MOTION",
                &[("VEH_SPD_REF", v), ("VEH_ACC_LONG", -5.0)],
            );
            h.port.send(f);
            let f = tx.frame(
                "DRIVER_BRAKE",
                &[("DRV_MC_PRESSURE", 120.0), ("DRV_BRAKE_PEDAL", 1.0)],
            );
            h.port.send(f);
        }
        let ws = tx.wheels([0.8 * v / r_w, v / r_w, 0.8 * v / r_w, v / r_w]);
        if let Some(prev) = &last_ws {
            for f in attack(k, prev) {
                h.port.send(f);
            }
        }
        h.port.send(ws);
        last_ws = Some(ws);
        h.k += 1;
        h.wait_steps(k + 1);
        for f in h.port.drain() {
            if f.raw_id() == 0x100 {
                let d = f.data();
                check
                    .verify(
                        &auth,
                        &cmd.secoc.unwrap(),
                        cmd.e2e.and_then(|e| e.crc),
                        d,
                        4,
                    )
                    .expect("absd's command authenticates");
                out.push(std::array::from_fn(|w| {
                    cmd.signals[w].codec.decode(d).unwrap()
                }));
            }
        }
    }
    out
}

#[test]
fn spoofer_without_key_and_replays_change_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let key = key_file(dir.path(), 0o600);
    let clean = run(&key, 120, |_, _| vec![]);
    assert_eq!(clean.len(), 120, "one authenticated command per step");
    assert!(
        clean.iter().any(|p| p[0] < 120.0 - 1.0),
        "ABS intervenes on the slipping front-left wheel"
    );
    // An interleaved sender without the key (the sensor's frame with the
    // front-left wheel locked, the MAC it cannot compute left as it was) and
    // the previous authentic frame replayed, every step from step 30 on.
    let mut recorded: Vec<Frame> = vec![];
    let attacked = run(&key, 120, |k, prev| {
        recorded.push(*prev);
        if k < 30 {
            return vec![];
        }
        let mut forged = prev.data().to_vec();
        forged[0] = 0;
        forged[1] &= 0x80; // FL = 0 rad/s
        vec![
            Frame::fd_frame(prev.id(), &forged).unwrap(),
            *prev,
            recorded[(k as usize * 7) % recorded.len()],
        ]
    });
    assert_eq!(attacked, clean, "braking unaffected, command for command");
}

#[test]
fn lone_spoofer_without_key_is_never_acted_on() {
    let dir = tempfile::tempdir().unwrap();
    let key = key_file(dir.path(), 0o600);
    let r = secoc_config(&key);
    let mut h = Harness::start(&r);
    let mut legit = Sender::new(Authenticator::new(&SecOcKey::from_bytes(KEY)));
    let mut spoofer = Sender::new(Authenticator::new(&SecOcKey::from_bytes([0x55; 16])));
    for k in 0..40u64 {
        if k % 10 == 0 {
            let f = legit.frame(
                "DRIVER_BRAKE",
                &[("DRV_MC_PRESSURE", 120.0), ("DRV_BRAKE_PEDAL", 1.0)],
            );
            h.port.send(f);
        }
        h.port.send(legit.wheels([64.5; 4]));
        h.wait_steps(k + 1);
    }
    h.port.drain();
    // The sensor is gone; a spoofer with a wrong key reports a locked wheel.
    for _ in 0..100 {
        h.port.send(spoofer.wheels([0.0, 64.5, 64.5, 64.5]));
    }
    std::thread::sleep(std::time::Duration::from_millis(200));
    let sent = h.port.drain();
    assert!(
        sent.iter().all(|f| f.raw_id() != 0x100),
        "no step, hence no command, on a forged frame"
    );
    let c = &h.run().counters.slots[r.plan.wheels[0].slot];
    assert_eq!(
        c.rejected_auth.load(std::sync::atomic::Ordering::Relaxed),
        100
    );
}

#[test]
fn key_rules_and_all_or_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let key = key_file(dir.path(), 0o644);
    let e = load(&[
        (
            "dbc.path",
            root().join("dbc/abs-secoc.dbc").display().to_string(),
        ),
        ("can.fd", "true".into()),
        ("secoc.key_file", key.display().to_string()),
    ])
    .unwrap_err()
    .to_string();
    assert!(e.contains("secoc.key_file") && e.contains("others"), "{e}");
    let hex: String = KEY.iter().map(|b| format!("{b:02x}")).collect();
    assert!(!e.contains(&hex[..8]), "the key is never shown: {e}");
    // [secoc] on abs.dbc (no SecOC fields): refused, naming an input.
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o600)).unwrap();
    let e = load(&[("secoc.key_file", key.display().to_string())])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("inputs.wheel_speed.fl.message") && e.contains("no SecOC"),
        "{e}"
    );
    // The SecOC DBC without [secoc]: refused too (nothing read unverified).
    let e = load(&[
        (
            "dbc.path",
            root().join("dbc/abs-secoc.dbc").display().to_string(),
        ),
        ("can.fd", "true".into()),
    ])
    .unwrap_err()
    .to_string();
    assert!(e.contains("carries SecOC fields"), "{e}");
    // A credential without $CREDENTIALS_DIRECTORY names the key and the reason.
    let e = load(&[
        (
            "dbc.path",
            root().join("dbc/abs-secoc.dbc").display().to_string(),
        ),
        ("can.fd", "true".into()),
        ("secoc.key_credential", "absd-key".into()),
    ]);
    if std::env::var_os("CREDENTIALS_DIRECTORY").is_none() {
        let e = e.unwrap_err().to_string();
        assert!(
            e.contains("secoc.key_credential") && e.contains("CREDENTIALS_DIRECTORY"),
            "{e}"
        );
    }
    // Both or neither key source: refused.
    let e = load(&[
        (
            "dbc.path",
            root().join("dbc/abs-secoc.dbc").display().to_string(),
        ),
        ("can.fd", "true".into()),
        ("secoc.freshness_window", "10".into()),
    ])
    .unwrap_err()
    .to_string();
    assert!(e.contains("secoc.key_file"), "{e}");
}
