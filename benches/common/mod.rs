//! What the control-step benches share (`step`, `uds_poll`): the test
//! configuration, the input frames of a car braking at 25 m/s with its rear
//! wheels at 30 % slip (so the controllers intervene: the expensive path),
//! and feeding them to a core as the receive thread does. One copy, so that
//! the two benches measure the same step.

#![allow(dead_code)] // each bench uses its own part

use absd::config::{self, EnvSource};
use absd::dbc::Database;
use absd::frame::{make_id, Frame};
use absd::runtime::core::{Core, StepContext, StepOutputs};
use absd::runtime::rx::{RxDecoder, Verdict};
use std::path::PathBuf;

/// Thread CPU time in ns: the hosts are shared, so wall time would count
/// other processes' work.
pub fn thread_cpu_ns() -> u64 {
    absd::can_io::clock_ns(libc::CLOCK_THREAD_CPUTIME_ID)
}

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// tests/e2e/absd-test.toml with dbc/abs.dbc and the given ABSD__ overrides.
pub fn resolved(overrides: &[(&str, &str)]) -> config::Resolved {
    let mut env: std::collections::HashMap<String, String> = overrides
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    env.insert(
        "ABSD__DBC__PATH".into(),
        root().join("dbc/abs.dbc").display().to_string(),
    );
    let loaded = config::load(
        &root().join("tests/e2e/absd-test.toml"),
        EnvSource::Map(env),
    )
    .unwrap();
    config::resolve(&loaded).unwrap()
}

/// One frame of `msg` with these signal values, protected (counter, CRC)
/// where the DBC says so.
pub fn encode(db: &Database, msg: &str, values: &[(&str, f64)], counter: u8) -> Frame {
    let m = db.message_by_name(msg).expect("message in abs.dbc");
    let mut data = vec![0u8; m.size];
    for (name, v) in values {
        let s = m.signal(name).expect("signal");
        s.codec.encode(&mut data, *v).expect("encodable");
    }
    if let Some(spec) = &m.e2e {
        absd::protection::protect(spec, &mut data, counter);
    }
    Frame::data_frame(make_id(m.id, m.extended).unwrap(), &data).unwrap()
}

/// The input frames (16 alive-counter values each) and the decoder.
pub struct Inputs {
    dec: RxDecoder,
    ws: Vec<Frame>,
    slow: Vec<(Frame, Frame)>,
}

impl Inputs {
    pub fn new(r: &config::Resolved) -> Inputs {
        let db = Database::from_file(&root().join("dbc/abs.dbc")).unwrap();
        let (v, r_m) = (25.0, 0.31);
        let w = |slip: f64| v * (1.0 - slip) / r_m;
        let ws = (0..16u8)
            .map(|c| {
                let speeds = [
                    ("WHL_SPD_FL", w(0.02)),
                    ("WHL_SPD_FR", w(0.03)),
                    ("WHL_SPD_RL", w(0.30)),
                    ("WHL_SPD_RR", w(0.31)),
                    ("WHL_SPD_ALIVE", f64::from(c)),
                ];
                encode(&db, "WHEEL_SPEEDS", &speeds, c)
            })
            .collect();
        let slow = (0..16u8)
            .map(|c| {
                let motion = [("VEH_SPD_REF", v), ("VEH_ACC_LONG", -6.0)];
                let brake = [("DRV_MC_PRESSURE", 120.0), ("DRV_BRAKE_PEDAL", 1.0)];
                (
                    encode(&db, "VEHICLE_MOTION", &motion, c),
                    encode(&db, "DRIVER_BRAKE", &brake, c),
                )
            })
            .collect();
        Inputs {
            dec: RxDecoder::new(&r.plan.slots),
            ws,
            slow,
        }
    }

    fn feed(&mut self, core: &mut Core, f: &Frame) {
        if let Verdict::Accepted { slot, .. } = self.dec.decode(f) {
            let v = *self.dec.values(slot);
            core.set_inputs(slot, &v);
        }
    }

    /// Step `i`'s frames into `core`: WHEEL_SPEEDS every step, and first
    /// VEHICLE_MOTION and DRIVER_BRAKE every 10th (1 kHz with 10 ms messages).
    pub fn feed_step(&mut self, core: &mut Core, i: u64) {
        if i.is_multiple_of(10) {
            let (a, b) = self.slow[(i / 10 % 16) as usize];
            self.feed(core, &a);
            self.feed(core, &b);
        }
        let f = self.ws[(i % 16) as usize];
        self.feed(core, &f);
    }

    /// Step `i` at 1 kHz: its frames, then `core.step` in `ctx`.
    pub fn step(&mut self, core: &mut Core, i: u64, ctx: StepContext) -> StepOutputs {
        self.feed_step(core, i);
        core.step(i * 1_000_000, ctx, &mut |_| {})
    }
}
