//! Every service and every NRC of the server, request bytes against the
//! response bytes ISO 14229-1 gives for them (worked out by hand from the
//! standard's message layouts, not copied from the server's output), the
//! session and security timers, functional-address suppression, and a fuzz.

use super::*;
use crate::diag::memory::{FreezeFrame, LiveValues, TestResult};
use proptest::prelude::*;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::Mutex;

const S: u64 = 1_000_000_000;
/// RFC 4493's AES-128 key and example 2's message and CMAC: the seed this
/// test's generator hands out, and the key a tester must send for it.
const SECRET: [u8; 16] = [
    0x2b, 0x7e, 0x15, 0x16, 0x28, 0xae, 0xd2, 0xa6, 0xab, 0xf7, 0x15, 0x88, 0x09, 0xcf, 0x4f, 0x3c,
];
const SEED: [u8; 16] = [
    0x6b, 0xc1, 0xbe, 0xe2, 0x2e, 0x40, 0x9f, 0x96, 0xe9, 0x3d, 0x7e, 0x11, 0x73, 0x93, 0x17, 0x2a,
];
const KEY: [u8; 16] = [
    0x07, 0x0a, 0x16, 0xb4, 0x6b, 0x4d, 0x41, 0x44, 0xf7, 0x9b, 0xdd, 0x9d, 0xd0, 0x4a, 0x28, 0x7c,
];

struct TestBackend {
    memory: Mutex<FaultMemory>,
    persisted: AtomicU32,
    resets: AtomicU32,
    can_reset: AtomicBool,
    live: LiveData,
    /// Stands for the control loop's side of the actuator test: `None`, a
    /// backend without a loop.
    routine: Option<routine::Cell>,
    /// Starts handed to the loop.
    starts: AtomicU32,
}

impl Backend for TestBackend {
    fn with_memory(&self, f: &mut dyn FnMut(&mut FaultMemory) -> bool) {
        let mut m = self.memory.lock().unwrap();
        if f(&mut m) {
            self.persisted.fetch_add(1, Ordering::Relaxed);
        }
    }
    fn live(&self) -> LiveData {
        self.live
    }
    fn identity(&self) -> Identity {
        Identity {
            software_version: "0.1.0".into(),
            config_digest: vec![0xDE, 0xAD, 0xBE, 0xEF],
        }
    }
    fn request_reset(&self) -> bool {
        self.resets.fetch_add(1, Ordering::Relaxed);
        self.can_reset.load(Ordering::Relaxed)
    }
    fn routine(&self, command: routine::Command) -> bool {
        let Some(c) = &self.routine else { return false };
        if matches!(command, routine::Command::Start { .. }) {
            self.starts.fetch_add(1, Ordering::Relaxed);
        }
        c.request(command);
        true
    }
    fn routine_status(&self) -> Option<(routine::Status, bool)> {
        self.routine.as_ref().map(routine::Cell::status)
    }
}

const FL_LOST: u32 = 0x501187;
const FL_ERRATIC: u32 = 0x50112F;
const DRIVER_LOST: u32 = 0x503187;

fn frame() -> FreezeFrame {
    FreezeFrame::capture(&LiveValues {
        v_ref_mps: 20.0,
        wheel_mps: [14.0, 20.0, 20.0, 20.0],
        slip: [0.3, 0.0, 0.0, 0.0],
        mu_hat: [0.8, f64::NAN, f64::NAN, f64::NAN],
        command_bar: [40.0, 100.0, 100.0, 100.0],
        driver_bar: 100.0,
        mode: 1,
    })
}

/// FL lost: confirmed (3 failed reports, the first at t = 1000 ns);
/// driver lost: one failed report (pending, not confirmed).
fn memory() -> FaultMemory {
    let mut m = FaultMemory::new();
    let fl = Dtc::from_number(FL_LOST).unwrap();
    for t in 0..3 {
        m.report(fl, TestResult::Failed, &frame(), 1000 + t);
    }
    m.report(
        Dtc::from_number(DRIVER_LOST).unwrap(),
        TestResult::Failed,
        &FreezeFrame::default(),
        5000,
    );
    m
}

fn backend_with(m: FaultMemory) -> Arc<TestBackend> {
    Arc::new(TestBackend {
        memory: Mutex::new(m),
        persisted: AtomicU32::new(0),
        resets: AtomicU32::new(0),
        can_reset: AtomicBool::new(true),
        live: LiveData {
            wheel_mps: [12.345, 12.0, f64::NAN, -0.5],
            v_ref_mps: 12.5,
            slip: [0.0123, 0.0, 0.0, 0.0],
            mu_hat: [0.9, 0.9, 0.9, 0.9],
            command_bar: [55.5, 0.0, 0.0, 0.0],
            driver_bar: 60.0,
            mode: 2,
            fault_bits: 0x0102,
            steps: 1000,
            overruns: 1,
            commands_sent: 999,
            tx_errors: 0,
            rx_rejected: 7,
        },
        routine: Some(routine::Cell::default()),
        starts: AtomicU32::new(0),
    })
}

/// The car at standstill, the pedal released: the actuator test may run.
const STILL: LiveData = LiveData {
    wheel_mps: [0.0, 0.01, 0.0, 0.0],
    v_ref_mps: 0.0,
    slip: [0.0; 4],
    mu_hat: [f64::NAN; 4],
    command_bar: [0.0; 4],
    driver_bar: 0.2,
    mode: 0,
    fault_bits: 0,
    steps: 1000,
    overruns: 0,
    commands_sent: 1000,
    tx_errors: 0,
    rx_rejected: 0,
};

/// An unlocked server on a backend with these live values and, with
/// `with_loop`, a control loop.
fn routine_setup(live: LiveData, with_loop: bool) -> (Server, Arc<TestBackend>) {
    let mut b = backend_with(memory());
    let m = Arc::get_mut(&mut b).unwrap();
    m.live = live;
    if !with_loop {
        m.routine = None;
    }
    let mut s = server_with(b.clone(), true);
    unlock(&mut s);
    (s, b)
}

/// What the test loop took: the latest request.
fn taken(b: &TestBackend) -> Option<routine::Request> {
    routine::Request::from_word(b.routine.as_ref()?.request_word())
}

/// The loop publishes `state` for the latest request.
fn loop_says(b: &TestBackend, state: routine::State, wheel: u8, pulses: u8) {
    let c = b.routine.as_ref().unwrap();
    let seq = taken(b).map_or(0, |r| r.seq);
    c.publish(
        routine::Status {
            seq,
            state,
            wheel,
            pulses,
        }
        .to_word(),
    );
}

fn server_with(b: Arc<TestBackend>, key: bool) -> Server {
    Server::with_rng(
        b,
        ServerOptions {
            s3_timeout_ms: 5000,
            security_key: key.then_some(SECRET),
        },
        Box::new(|buf: &mut [u8]| {
            buf.copy_from_slice(&SEED);
            true
        }),
    )
}

fn setup() -> (Server, Arc<TestBackend>) {
    let b = backend_with(memory());
    (server_with(b.clone(), true), b)
}

fn phys(s: &mut Server, req: &[u8]) -> Option<Vec<u8>> {
    s.handle(req, Addressing::Physical, 0)
}

fn at(s: &mut Server, req: &[u8], t: u64) -> Option<Vec<u8>> {
    s.handle(req, Addressing::Physical, t)
}

fn func(s: &mut Server, req: &[u8]) -> Option<Vec<u8>> {
    s.handle(req, Addressing::Functional, 0)
}

fn r(v: &[u8]) -> Option<Vec<u8>> {
    Some(v.to_vec())
}

fn extended(s: &mut Server) {
    assert_eq!(
        phys(s, &[0x10, 0x03]),
        r(&[0x50, 0x03, 0x00, 0x32, 0x01, 0xF4])
    );
}

fn unlock(s: &mut Server) {
    extended(s);
    let mut seed = vec![0x67, 0x01];
    seed.extend_from_slice(&SEED);
    assert_eq!(phys(s, &[0x27, 0x01]), Some(seed));
    let mut key = vec![0x27, 0x02];
    key.extend_from_slice(&KEY);
    assert_eq!(phys(s, &key), r(&[0x67, 0x02]));
    assert!(s.unlocked());
}

#[test]
fn the_key_is_the_cmac_of_the_seed() {
    assert_eq!(key_for(&SECRET, &SEED), KEY);
}

#[test]
fn unknown_services_are_not_supported() {
    let (mut s, _) = setup();
    assert_eq!(phys(&mut s, &[0x2E, 0xF1, 0x90]), r(&[0x7F, 0x2E, 0x11]));
    assert_eq!(phys(&mut s, &[0x7F]), r(&[0x7F, 0x7F, 0x11]));
    assert_eq!(phys(&mut s, &[0x50, 0x01]), r(&[0x7F, 0x50, 0x11]));
    assert_eq!(phys(&mut s, &[]), None);
    assert_eq!(func(&mut s, &[0x2E, 0xF1, 0x90]), None);
}

/// RoutineControl's checks in ISO 14229-1's order: session (0x7F),
/// sub-function (0x12), length (0x13), the routine identifier and the
/// addressing (0x31), security (0x33), the exact length, the wheel (0x31),
/// the sequence (0x24), the conditions (0x22). Nothing reaches the loop.
#[test]
fn routine_control_refusals() {
    let start_fl = [0x31, 0x01, 0xF0, 0x01, 0x00];
    let (mut s, b) = setup();
    assert_eq!(phys(&mut s, &start_fl), r(&[0x7F, 0x31, 0x7F]));
    extended(&mut s);
    assert_eq!(
        phys(&mut s, &[0x31, 0x04, 0xF0, 0x01]),
        r(&[0x7F, 0x31, 0x12])
    );
    assert_eq!(phys(&mut s, &[0x31, 0x01, 0xF0]), r(&[0x7F, 0x31, 0x13]));
    assert_eq!(
        phys(&mut s, &[0x31, 0x01, 0xF0, 0x02, 0x00]),
        r(&[0x7F, 0x31, 0x31])
    );
    assert_eq!(phys(&mut s, &start_fl), r(&[0x7F, 0x31, 0x33]), "locked");
    let (mut s, b2) = routine_setup(STILL, true);
    for bad_len in [
        &[0x31, 0x01, 0xF0, 0x01][..],
        &[0x31, 0x01, 0xF0, 0x01, 0, 0],
    ] {
        assert_eq!(phys(&mut s, bad_len), r(&[0x7F, 0x31, 0x13]));
    }
    assert_eq!(
        phys(&mut s, &[0x31, 0x02, 0xF0, 0x01, 0x00]),
        r(&[0x7F, 0x31, 0x13])
    );
    assert_eq!(
        phys(&mut s, &[0x31, 0x01, 0xF0, 0x01, 0x04]),
        r(&[0x7F, 0x31, 0x31])
    );
    assert_eq!(
        phys(&mut s, &[0x31, 0x03, 0xF0, 0x01]),
        r(&[0x7F, 0x31, 0x24]),
        "no test yet"
    );
    assert_eq!(
        phys(&mut s, &[0x31, 0x02, 0xF0, 0x01]),
        r(&[0x7F, 0x31, 0x24]),
        "none runs"
    );
    // Functionally addressed: refused, and the refusal (0x31) is not sent.
    assert_eq!(func(&mut s, &start_fl), None);
    assert_eq!(taken(&b2), None);
    // Moving, braking, a wheel unknown, the loop not running, no loop at all: 0x22.
    let cases = [
        LiveData {
            v_ref_mps: 0.3,
            ..STILL
        },
        LiveData {
            wheel_mps: [0.0, 0.0, 0.06, 0.0],
            ..STILL
        },
        LiveData {
            wheel_mps: [0.0, 0.0, f64::NAN, 0.0],
            ..STILL
        },
        LiveData {
            driver_bar: 0.5,
            ..STILL
        },
        LiveData {
            driver_bar: f64::NAN,
            ..STILL
        },
        LiveData {
            mode: LiveData::MODE_UNKNOWN,
            ..STILL
        },
        LiveData::unknown(),
    ];
    for live in cases {
        let (mut s, b) = routine_setup(live, true);
        assert_eq!(phys(&mut s, &start_fl), r(&[0x7F, 0x31, 0x22]), "{live:?}");
        assert_eq!(taken(&b), None);
    }
    let (mut s, _) = routine_setup(STILL, false);
    assert_eq!(
        phys(&mut s, &start_fl),
        r(&[0x7F, 0x31, 0x22]),
        "no control loop"
    );
    assert_eq!(b.starts.load(Ordering::Relaxed), 0);
}

/// A test from start to results, stop, a second start while one runs, and
/// the end of the session, as the loop's status words say.
#[test]
fn routine_control_start_results_stop_and_the_session() {
    let (mut s, b) = routine_setup(STILL, true);
    let results = [0x31, 0x03, 0xF0, 0x01];
    assert_eq!(
        phys(&mut s, &[0x31, 0x01, 0xF0, 0x01, 0x02]),
        r(&[0x71, 0x01, 0xF0, 0x01])
    );
    assert_eq!(
        taken(&b).map(|r| r.command),
        Some(routine::Command::Start { wheel: 2 })
    );
    // Not taken by the loop yet: running (state 1), no reason, wheel and
    // pulses of the (idle) status.
    assert_eq!(
        phys(&mut s, &results),
        r(&[0x71, 0x03, 0xF0, 0x01, 1, 0, 0, 0])
    );
    assert_eq!(
        phys(&mut s, &[0x31, 0x01, 0xF0, 0x01, 0x00]),
        r(&[0x7F, 0x31, 0x24]),
        "one test at a time"
    );
    loop_says(&b, routine::State::Running, 2, 1);
    assert_eq!(
        phys(&mut s, &results),
        r(&[0x71, 0x03, 0xF0, 0x01, 1, 0, 2, 1])
    );
    loop_says(&b, routine::State::Completed, 2, 3);
    assert_eq!(
        phys(&mut s, &results),
        r(&[0x71, 0x03, 0xF0, 0x01, 2, 0, 2, 3])
    );
    assert_eq!(
        phys(&mut s, &[0x31, 0x02, 0xF0, 0x01]),
        r(&[0x7F, 0x31, 0x24])
    );
    // Again, stopped by the tester: the loop says aborted, reason 1.
    assert_eq!(
        phys(&mut s, &[0x31, 0x01, 0xF0, 0x01, 0x03]),
        r(&[0x71, 0x01, 0xF0, 0x01])
    );
    loop_says(&b, routine::State::Running, 3, 1);
    assert_eq!(
        phys(&mut s, &[0x31, 0x82, 0xF0, 0x01]),
        None,
        "suppressed positive"
    );
    assert_eq!(taken(&b).map(|r| r.command), Some(routine::Command::Stop));
    loop_says(&b, routine::State::Aborted(routine::Abort::Stopped), 3, 1);
    assert_eq!(
        phys(&mut s, &results),
        r(&[0x71, 0x03, 0xF0, 0x01, 3, 1, 3, 1])
    );
    // A running test ends with the session: a session change, and S3.
    assert_eq!(
        phys(&mut s, &[0x31, 0x01, 0xF0, 0x01, 0x00]),
        r(&[0x71, 0x01, 0xF0, 0x01])
    );
    loop_says(&b, routine::State::Running, 0, 1);
    assert_eq!(phys(&mut s, &[0x10, 0x81]), None);
    assert_eq!(
        taken(&b).map(|r| r.command),
        Some(routine::Command::SessionEnded)
    );
    loop_says(
        &b,
        routine::State::Aborted(routine::Abort::SessionEnded),
        0,
        1,
    );
    unlock(&mut s);
    assert_eq!(
        phys(&mut s, &results),
        r(&[0x71, 0x03, 0xF0, 0x01, 3, 2, 0, 1])
    );
    assert_eq!(
        phys(&mut s, &[0x31, 0x01, 0xF0, 0x01, 0x01]),
        r(&[0x71, 0x01, 0xF0, 0x01])
    );
    loop_says(&b, routine::State::Running, 1, 1);
    s.tick(6 * S);
    assert_eq!(s.session(), Session::Default);
    assert_eq!(
        taken(&b).map(|r| r.command),
        Some(routine::Command::SessionEnded)
    );
    assert_eq!(b.starts.load(Ordering::Relaxed), 4);
    // A start the loop has not taken yet, then the session ends: the end
    // replaces the start in the request word, so the test never runs.
    loop_says(
        &b,
        routine::State::Aborted(routine::Abort::SessionEnded),
        1,
        1,
    );
    unlock(&mut s);
    assert_eq!(
        phys(&mut s, &[0x31, 0x01, 0xF0, 0x01, 0x02]),
        r(&[0x71, 0x01, 0xF0, 0x01])
    );
    assert_eq!(phys(&mut s, &[0x10, 0x81]), None);
    assert_eq!(
        taken(&b).map(|r| r.command),
        Some(routine::Command::SessionEnded)
    );
}

#[test]
fn session_control() {
    let (mut s, _) = setup();
    assert_eq!(s.session(), Session::Default);
    // P2 = 50 ms = 0x0032, P2* = 5000 ms = 500 x 10 ms = 0x01F4.
    extended(&mut s);
    assert_eq!(s.session(), Session::Extended);
    assert_eq!(
        phys(&mut s, &[0x10, 0x01]),
        r(&[0x50, 0x01, 0x00, 0x32, 0x01, 0xF4])
    );
    assert_eq!(s.session(), Session::Default);
    assert_eq!(
        phys(&mut s, &[0x10, 0x83]),
        None,
        "suppressed positive response"
    );
    assert_eq!(s.session(), Session::Extended);
    assert_eq!(phys(&mut s, &[0x10, 0x02]), r(&[0x7F, 0x10, 0x12]));
    assert_eq!(phys(&mut s, &[0x10, 0x04]), r(&[0x7F, 0x10, 0x12]));
    assert_eq!(phys(&mut s, &[0x10]), r(&[0x7F, 0x10, 0x13]));
    assert_eq!(phys(&mut s, &[0x10, 0x03, 0x00]), r(&[0x7F, 0x10, 0x13]));
    // A negative response is sent even with the suppress bit.
    assert_eq!(phys(&mut s, &[0x10, 0x82]), r(&[0x7F, 0x10, 0x12]));
    assert_eq!(s.session(), Session::Extended);
}

#[test]
fn s3_timeout_ends_the_extended_session() {
    let (mut s, b) = setup();
    unlock(&mut s);
    assert_eq!(at(&mut s, &[0x85, 0x02], 0), r(&[0xC5, 0x02]));
    assert!(!b.memory.lock().unwrap().dtc_setting());
    // TesterPresent at 4.9 s keeps it; the timer restarts from there.
    assert_eq!(at(&mut s, &[0x3E, 0x80], 4_900_000_000), None);
    s.tick(9_899_999_999);
    assert_eq!(s.session(), Session::Extended);
    assert!(s.unlocked());
    s.tick(9_900_000_000);
    assert_eq!(s.session(), Session::Default);
    assert!(!s.unlocked(), "security is locked again");
    assert!(
        b.memory.lock().unwrap().dtc_setting(),
        "the DTC setting is on again in the default session"
    );
    // Without a tick: a request after S3 finds the default session.
    extended(&mut s);
    assert_eq!(at(&mut s, &[0x85, 0x01], 5 * S), r(&[0x7F, 0x85, 0x7F]));
}

#[test]
fn tester_present() {
    let (mut s, _) = setup();
    assert_eq!(phys(&mut s, &[0x3E, 0x00]), r(&[0x7E, 0x00]));
    assert_eq!(phys(&mut s, &[0x3E, 0x80]), None);
    assert_eq!(func(&mut s, &[0x3E, 0x80]), None);
    assert_eq!(func(&mut s, &[0x3E, 0x00]), r(&[0x7E, 0x00]));
    assert_eq!(phys(&mut s, &[0x3E, 0x01]), r(&[0x7F, 0x3E, 0x12]));
    assert_eq!(phys(&mut s, &[0x3E]), r(&[0x7F, 0x3E, 0x13]));
    assert_eq!(phys(&mut s, &[0x3E, 0x00, 0x00]), r(&[0x7F, 0x3E, 0x13]));
}

#[test]
fn ecu_reset() {
    let (mut s, b) = setup();
    assert_eq!(phys(&mut s, &[0x11, 0x03]), r(&[0x51, 0x03]));
    assert_eq!(b.resets.load(Ordering::Relaxed), 1);
    // hardReset only in the extended session.
    assert_eq!(phys(&mut s, &[0x11, 0x01]), r(&[0x7F, 0x11, 0x7E]));
    assert_eq!(func(&mut s, &[0x11, 0x01]), None);
    assert_eq!(b.resets.load(Ordering::Relaxed), 1);
    extended(&mut s);
    assert_eq!(phys(&mut s, &[0x11, 0x01]), r(&[0x51, 0x01]));
    assert_eq!(phys(&mut s, &[0x11, 0x83]), None);
    assert_eq!(b.resets.load(Ordering::Relaxed), 3);
    assert_eq!(phys(&mut s, &[0x11, 0x02]), r(&[0x7F, 0x11, 0x12]));
    assert_eq!(phys(&mut s, &[0x11, 0x04]), r(&[0x7F, 0x11, 0x12]));
    assert_eq!(phys(&mut s, &[0x11]), r(&[0x7F, 0x11, 0x13]));
    assert_eq!(phys(&mut s, &[0x11, 0x03, 0x00]), r(&[0x7F, 0x11, 0x13]));
    assert_eq!(b.resets.load(Ordering::Relaxed), 3);
    b.can_reset.store(false, Ordering::Relaxed);
    assert_eq!(phys(&mut s, &[0x11, 0x03]), r(&[0x7F, 0x11, 0x22]));
    assert_eq!(func(&mut s, &[0x11, 0x03]), r(&[0x7F, 0x11, 0x22]));
}

#[test]
fn read_data_by_identifier() {
    let (mut s, _) = setup();
    assert_eq!(
        phys(&mut s, &[0x22, 0xF1, 0x95]),
        r(&[0x62, 0xF1, 0x95, b'0', b'.', b'1', b'.', b'0'])
    );
    // Two DIDs in one request, in the order asked.
    assert_eq!(
        phys(&mut s, &[0x22, 0xFD, 0x10, 0xF1, 0x97]),
        r(&[0x62, 0xFD, 0x10, 0xDE, 0xAD, 0xBE, 0xEF, 0xF1, 0x97, b'a', b'b', b's', b'd'])
    );
    // 12.345 m/s = 12345 mm/s = 0x3039; 12.0 = 12000 = 0x2EE0; NaN = 0x7FFFFFFF;
    // -0.5 m/s = -500 = 0xFFFFFE0C.
    assert_eq!(
        phys(&mut s, &[0x22, 0xFD, 0x00]),
        r(&[
            0x62, 0xFD, 0x00, 0x00, 0x00, 0x30, 0x39, 0x00, 0x00, 0x2E, 0xE0, 0x7F, 0xFF, 0xFF,
            0xFF, 0xFF, 0xFF, 0xFE, 0x0C
        ])
    );
    // 12.5 m/s; slip 0.0123 = 123e-4; 55.5 bar = 5550 cbar = 0x15AE; 60 bar = 6000 = 0x1770.
    assert_eq!(
        phys(&mut s, &[0x22, 0xFD, 0x01, 0xFD, 0x05, 0xFD, 0x06]),
        r(&[
            0x62, 0xFD, 0x01, 0x00, 0x00, 0x30, 0xD4, 0xFD, 0x05, 0x00, 0x00, 0x17, 0x70, 0xFD,
            0x06, 0x02
        ])
    );
    let slip = phys(&mut s, &[0x22, 0xFD, 0x02]).unwrap();
    assert_eq!(slip[3..7], [0x00, 0x00, 0x00, 0x7B]);
    let cmd = phys(&mut s, &[0x22, 0xFD, 0x04]).unwrap();
    assert_eq!(cmd[3..7], [0x00, 0x00, 0x15, 0xAE]);
    let mut counters = vec![0x62, 0xFD, 0x08];
    for c in [1000u64, 1, 999, 0, 7] {
        counters.extend_from_slice(&c.to_be_bytes());
    }
    assert_eq!(phys(&mut s, &[0x22, 0xFD, 0x08]), Some(counters));
    assert_eq!(
        phys(&mut s, &[0x22, 0xFD, 0x07]),
        r(&[0x62, 0xFD, 0x07, 0, 0, 0, 0, 0, 0, 0x01, 0x02])
    );
    // An unsupported DID among supported ones is left out; none supported is 0x31.
    assert_eq!(
        phys(&mut s, &[0x22, 0x12, 0x34, 0xFD, 0x06]),
        r(&[0x62, 0xFD, 0x06, 0x02])
    );
    assert_eq!(phys(&mut s, &[0x22, 0x12, 0x34]), r(&[0x7F, 0x22, 0x31]));
    assert_eq!(func(&mut s, &[0x22, 0x12, 0x34]), None);
    assert_eq!(phys(&mut s, &[0x22]), r(&[0x7F, 0x22, 0x13]));
    assert_eq!(phys(&mut s, &[0x22, 0xF1]), r(&[0x7F, 0x22, 0x13]));
    assert_eq!(
        phys(&mut s, &[0x22, 0xF1, 0x95, 0xFD]),
        r(&[0x7F, 0x22, 0x13])
    );
    assert_eq!(func(&mut s, &[0x22, 0xF1]), r(&[0x7F, 0x22, 0x13]));
    // 100 x the 40-byte counters DID: 4201 bytes > 4095.
    let mut long = vec![0x22];
    for _ in 0..100 {
        long.extend_from_slice(&[0xFD, 0x08]);
    }
    assert_eq!(phys(&mut s, &long), r(&[0x7F, 0x22, 0x14]));
}

#[test]
fn unknown_live_values_read_as_not_available() {
    let b = Arc::new(TestBackend {
        memory: Mutex::new(FaultMemory::new()),
        persisted: AtomicU32::new(0),
        resets: AtomicU32::new(0),
        can_reset: AtomicBool::new(false),
        live: LiveData::unknown(),
        routine: None,
        starts: AtomicU32::new(0),
    });
    let mut s = server_with(b, false);
    assert_eq!(
        phys(&mut s, &[0x22, 0xFD, 0x05, 0xFD, 0x06]),
        r(&[0x62, 0xFD, 0x05, 0x7F, 0xFF, 0xFF, 0xFF, 0xFD, 0x06, 0xFF])
    );
    let c = phys(&mut s, &[0x22, 0xFD, 0x08]).unwrap();
    assert_eq!(c.len(), 3 + 40);
    assert!(c[3..].iter().all(|&b| b == 0xFF));
}

#[test]
fn read_dtc_count_and_by_status_mask() {
    let (mut s, _) = setup();
    // FL lost 0xAF (TF TFTOC PDTC CDTC TFSLC WIR), driver lost 0x27 (TF TFTOC PDTC
    // TFSLC), the other 56 at 0x50.
    // 0x01: availability mask 0xFF, format 0x00 (J2012-DA_DTCFormat_00), count.
    assert_eq!(
        phys(&mut s, &[0x19, 0x01, 0x08]),
        r(&[0x59, 0x01, 0xFF, 0x00, 0x00, 0x01])
    );
    assert_eq!(
        phys(&mut s, &[0x19, 0x01, 0x04]),
        r(&[0x59, 0x01, 0xFF, 0x00, 0x00, 0x02])
    );
    assert_eq!(
        phys(&mut s, &[0x19, 0x01, 0x10]),
        r(&[0x59, 0x01, 0xFF, 0x00, 0x00, 56])
    );
    assert_eq!(
        phys(&mut s, &[0x19, 0x02, 0x01]),
        r(&[0x59, 0x02, 0xFF, 0x50, 0x11, 0x87, 0xAF, 0x50, 0x31, 0x87, 0x27])
    );
    assert_eq!(
        phys(&mut s, &[0x19, 0x02, 0x08]),
        r(&[0x59, 0x02, 0xFF, 0x50, 0x11, 0x87, 0xAF])
    );
    assert_eq!(phys(&mut s, &[0x19, 0x02, 0x00]), r(&[0x59, 0x02, 0xFF]));
    assert_eq!(phys(&mut s, &[0x19, 0x02]), r(&[0x7F, 0x19, 0x13]));
    assert_eq!(
        phys(&mut s, &[0x19, 0x01, 0x08, 0x00]),
        r(&[0x7F, 0x19, 0x13])
    );
    assert_eq!(phys(&mut s, &[0x19]), r(&[0x7F, 0x19, 0x13]));
    assert_eq!(phys(&mut s, &[0x19, 0x03, 0x00]), r(&[0x7F, 0x19, 0x12]));
    assert_eq!(phys(&mut s, &[0x19, 0x82, 0x08]), r(&[0x7F, 0x19, 0x12]));
    assert_eq!(func(&mut s, &[0x19, 0x03, 0x00]), None);
}

#[test]
fn read_supported_dtcs() {
    let (mut s, _) = setup();
    let v = phys(&mut s, &[0x19, 0x0A]).unwrap();
    assert_eq!(v[..3], [0x59, 0x0A, 0xFF]);
    assert_eq!(v.len(), 3 + 4 * 58);
    // The first row of the table: C1011-87 (FL lost), 0xAF.
    assert_eq!(v[3..7], [0x50, 0x11, 0x87, 0xAF]);
    let numbers: Vec<u32> = v[3..]
        .chunks(4)
        .map(|c| u32::from_be_bytes([0, c[0], c[1], c[2]]))
        .collect();
    let table: Vec<u32> = Dtc::all().map(Dtc::number).collect();
    assert_eq!(numbers, table);
    assert_eq!(phys(&mut s, &[0x19, 0x0A, 0x00]), r(&[0x7F, 0x19, 0x13]));
}

#[test]
fn read_snapshot_record() {
    let (mut s, _) = setup();
    // Record 0x01 with 7 DIDs: v_ref 20 m/s = 20000 mm/s = 0x4E20; wheels 14000 = 0x36B0,
    // 20000 x3; slip 0.3 = 3000 = 0x0BB8, 0 x3; mu 0.8 = 8000 = 0x1F40, NA x3; command 40 bar
    // = 4000 cbar = 0x0FA0, 10000 = 0x2710 x3; driver 10000; mode 1.
    let na = [0x7F, 0xFF, 0xFF, 0xFF];
    let mut want = vec![0x59, 0x04, 0x50, 0x11, 0x87, 0xAF, 0x01, 7];
    want.extend_from_slice(&[0xFD, 0x01, 0x00, 0x00, 0x4E, 0x20]);
    want.extend_from_slice(&[0xFD, 0x00, 0x00, 0x00, 0x36, 0xB0]);
    for _ in 0..3 {
        want.extend_from_slice(&[0x00, 0x00, 0x4E, 0x20]);
    }
    want.extend_from_slice(&[0xFD, 0x02, 0x00, 0x00, 0x0B, 0xB8]);
    want.extend_from_slice(&[0; 12]);
    want.extend_from_slice(&[0xFD, 0x03, 0x00, 0x00, 0x1F, 0x40]);
    for _ in 0..3 {
        want.extend_from_slice(&na);
    }
    want.extend_from_slice(&[0xFD, 0x04, 0x00, 0x00, 0x0F, 0xA0]);
    for _ in 0..3 {
        want.extend_from_slice(&[0x00, 0x00, 0x27, 0x10]);
    }
    want.extend_from_slice(&[0xFD, 0x05, 0x00, 0x00, 0x27, 0x10]);
    want.extend_from_slice(&[0xFD, 0x06, 0x01]);
    assert_eq!(
        phys(&mut s, &[0x19, 0x04, 0x50, 0x11, 0x87, 0x01]),
        Some(want.clone())
    );
    assert_eq!(
        phys(&mut s, &[0x19, 0x04, 0x50, 0x11, 0x87, 0xFF]),
        Some(want)
    );
    // A DTC without a record: DTC and status only.
    assert_eq!(
        phys(&mut s, &[0x19, 0x04, 0x50, 0x11, 0x2F, 0x01]),
        r(&[0x59, 0x04, 0x50, 0x11, 0x2F, 0x50])
    );
    assert_eq!(
        phys(&mut s, &[0x19, 0x04, 0x50, 0x11, 0x87, 0x02]),
        r(&[0x7F, 0x19, 0x31])
    );
    assert_eq!(
        phys(&mut s, &[0x19, 0x04, 0x12, 0x34, 0x56, 0x01]),
        r(&[0x7F, 0x19, 0x31])
    );
    assert_eq!(
        phys(&mut s, &[0x19, 0x04, 0x50, 0x11, 0x87]),
        r(&[0x7F, 0x19, 0x13])
    );
    assert_eq!(func(&mut s, &[0x19, 0x04, 0x12, 0x34, 0x56, 0x01]), None);
    let _ = FL_ERRATIC;
}

#[test]
fn read_extended_data() {
    let (mut s, _) = setup();
    // FL lost: 1 occurrence, aging 0, debounce 3, first in cycle 0, at 1000 ns, last 1000
    // ns (testFailed stayed set: one occurrence, the last-failure time of that one).
    let fl = [0x50, 0x11, 0x87];
    let mut all = vec![0x59, 0x06, 0x50, 0x11, 0x87, 0xAF];
    all.extend_from_slice(&[0x01, 0, 0, 0, 1]);
    all.extend_from_slice(&[0x02, 0]);
    all.extend_from_slice(&[0x03, 3]);
    all.extend_from_slice(&[0x04, 0, 0, 0, 0]);
    all.extend_from_slice(&[0x05, 0, 0, 0, 0, 0, 0, 0x03, 0xE8]);
    let last = {
        let m = memory();
        m.record(Dtc::from_number(FL_LOST).unwrap())
            .unwrap()
            .last_failure_unix_ns
    };
    all.push(0x06);
    all.extend_from_slice(&last.to_be_bytes());
    let req = |n: u8| [0x19, 0x06, fl[0], fl[1], fl[2], n];
    assert_eq!(phys(&mut s, &req(0xFF)), Some(all));
    assert_eq!(
        phys(&mut s, &req(0x01)),
        r(&[0x59, 0x06, 0x50, 0x11, 0x87, 0xAF, 0x01, 0, 0, 0, 1])
    );
    assert_eq!(
        phys(&mut s, &req(0x03)),
        r(&[0x59, 0x06, 0x50, 0x11, 0x87, 0xAF, 0x03, 3])
    );
    // A DTC never failed: the counters, no record's times.
    assert_eq!(
        phys(&mut s, &[0x19, 0x06, 0x50, 0x11, 0x2F, 0xFF]),
        r(&[0x59, 0x06, 0x50, 0x11, 0x2F, 0x50, 0x01, 0, 0, 0, 0, 0x02, 0, 0x03, 0])
    );
    assert_eq!(phys(&mut s, &req(0x07)), r(&[0x7F, 0x19, 0x31]));
    assert_eq!(phys(&mut s, &req(0xFE)), r(&[0x7F, 0x19, 0x31]));
    assert_eq!(
        phys(&mut s, &[0x19, 0x06, 0x00, 0x00, 0x00, 0xFF]),
        r(&[0x7F, 0x19, 0x31])
    );
    assert_eq!(phys(&mut s, &[0x19, 0x06, 0x50]), r(&[0x7F, 0x19, 0x13]));
}

#[test]
fn clear_diagnostic_information() {
    let (mut s, b) = setup();
    // An unknown group: 0x31, nothing cleared, nothing persisted.
    assert_eq!(
        phys(&mut s, &[0x14, 0x12, 0x34, 0x56]),
        r(&[0x7F, 0x14, 0x31])
    );
    assert_eq!(func(&mut s, &[0x14, 0x12, 0x34, 0x56]), None);
    assert_eq!(b.persisted.load(Ordering::Relaxed), 0);
    assert_eq!(phys(&mut s, &[0x14, 0xFF, 0xFF]), r(&[0x7F, 0x14, 0x13]));
    assert_eq!(
        phys(&mut s, &[0x14, 0xFF, 0xFF, 0xFF, 0x00]),
        r(&[0x7F, 0x14, 0x13])
    );
    // One DTC.
    assert_eq!(phys(&mut s, &[0x14, 0x50, 0x31, 0x87]), r(&[0x54]));
    assert_eq!(b.persisted.load(Ordering::Relaxed), 1);
    assert_eq!(
        phys(&mut s, &[0x19, 0x02, 0x01]),
        r(&[0x59, 0x02, 0xFF, 0x50, 0x11, 0x87, 0xAF])
    );
    // A component group (FL's sensor: base code 0x5011, FTB 00).
    assert_eq!(phys(&mut s, &[0x14, 0x50, 0x11, 0x00]), r(&[0x54]));
    assert_eq!(phys(&mut s, &[0x19, 0x02, 0x01]), r(&[0x59, 0x02, 0xFF]));
    assert_eq!(
        b.memory
            .lock()
            .unwrap()
            .status(Dtc::from_number(FL_LOST).unwrap()),
        0x50
    );
    // Everything, functionally addressed (a positive response is sent).
    *b.memory.lock().unwrap() = memory();
    assert_eq!(func(&mut s, &[0x14, 0xFF, 0xFF, 0xFF]), r(&[0x54]));
    assert_eq!(
        phys(&mut s, &[0x19, 0x01, 0xFF]),
        r(&[0x59, 0x01, 0xFF, 0x00, 0x00, 58])
    );
    assert!(b.memory.lock().unwrap().records().next().is_none());
    assert_eq!(b.persisted.load(Ordering::Relaxed), 3);
}

#[test]
fn control_dtc_setting() {
    let (mut s, b) = setup();
    assert_eq!(phys(&mut s, &[0x85, 0x01]), r(&[0x7F, 0x85, 0x7F]));
    assert_eq!(func(&mut s, &[0x85, 0x01]), None);
    extended(&mut s);
    assert_eq!(phys(&mut s, &[0x85, 0x01]), r(&[0xC5, 0x01]));
    // Off needs security access.
    assert_eq!(phys(&mut s, &[0x85, 0x02]), r(&[0x7F, 0x85, 0x33]));
    assert!(b.memory.lock().unwrap().dtc_setting());
    assert_eq!(phys(&mut s, &[0x85, 0x03]), r(&[0x7F, 0x85, 0x12]));
    assert_eq!(phys(&mut s, &[0x85]), r(&[0x7F, 0x85, 0x13]));
    assert_eq!(phys(&mut s, &[0x85, 0x01, 0xFF]), r(&[0x7F, 0x85, 0x13]));
    assert_eq!(
        phys(&mut s, &[0x85, 0x01, 0x50, 0x11, 0x87]),
        r(&[0x7F, 0x85, 0x31])
    );
    unlock(&mut s);
    assert_eq!(phys(&mut s, &[0x85, 0x82]), None);
    assert!(!b.memory.lock().unwrap().dtc_setting());
    // Frozen: a report changes nothing.
    {
        let mut m = b.memory.lock().unwrap();
        assert!(!m.report(
            Dtc::from_number(FL_ERRATIC).unwrap(),
            TestResult::Failed,
            &FreezeFrame::default(),
            1
        ));
    }
    assert_eq!(
        phys(&mut s, &[0x85, 0x01, 0xFF, 0xFF, 0xFF]),
        r(&[0xC5, 0x01])
    );
    assert!(b.memory.lock().unwrap().dtc_setting());
    assert_eq!(phys(&mut s, &[0x85, 0x02]), r(&[0xC5, 0x02]));
    // Back to the default session: on again.
    assert_eq!(
        phys(&mut s, &[0x10, 0x01]),
        r(&[0x50, 0x01, 0x00, 0x32, 0x01, 0xF4])
    );
    assert!(b.memory.lock().unwrap().dtc_setting());
}

#[test]
fn security_access_seed_and_key() {
    let (mut s, _) = setup();
    assert_eq!(phys(&mut s, &[0x27, 0x01]), r(&[0x7F, 0x27, 0x7F]));
    extended(&mut s);
    // sendKey before requestSeed.
    let mut key = vec![0x27, 0x02];
    key.extend_from_slice(&KEY);
    assert_eq!(phys(&mut s, &key), r(&[0x7F, 0x27, 0x24]));
    assert_eq!(phys(&mut s, &[0x27]), r(&[0x7F, 0x27, 0x13]));
    assert_eq!(phys(&mut s, &[0x27, 0x03]), r(&[0x7F, 0x27, 0x12]));
    assert_eq!(phys(&mut s, &[0x27, 0x01, 0x00]), r(&[0x7F, 0x27, 0x13]));
    unlock(&mut s);
    // Unlocked: requestSeed answers a seed of zeros.
    let mut zeros = vec![0x67, 0x01];
    zeros.extend_from_slice(&[0; 16]);
    assert_eq!(phys(&mut s, &[0x27, 0x01]), Some(zeros));
    // A session change locks.
    extended(&mut s);
    assert!(!s.unlocked());
    // The key's length is checked; a short key is no attempt.
    let mut seed = vec![0x67, 0x01];
    seed.extend_from_slice(&SEED);
    assert_eq!(phys(&mut s, &[0x27, 0x01]), Some(seed));
    assert_eq!(phys(&mut s, &key[..17]), r(&[0x7F, 0x27, 0x13]));
    assert_eq!(phys(&mut s, &key), r(&[0x67, 0x02]));
}

#[test]
fn security_access_wrong_keys_attempts_and_delay() {
    let (mut s, _) = setup();
    extended(&mut s);
    let mut wrong = vec![0x27, 0x02];
    wrong.extend_from_slice(&KEY);
    wrong[17] ^= 1;
    let mut right = vec![0x27, 0x02];
    right.extend_from_slice(&KEY);
    let t = 1000;
    assert!(at(&mut s, &[0x27, 0x01], t)
        .unwrap()
        .starts_with(&[0x67, 0x01]));
    assert_eq!(at(&mut s, &wrong, t), r(&[0x7F, 0x27, 0x35]));
    // The seed is spent: the right key now is a sequence error.
    assert_eq!(at(&mut s, &right, t), r(&[0x7F, 0x27, 0x24]));
    assert!(at(&mut s, &[0x27, 0x01], t)
        .unwrap()
        .starts_with(&[0x67, 0x01]));
    assert_eq!(at(&mut s, &wrong, t), r(&[0x7F, 0x27, 0x35]));
    assert!(at(&mut s, &[0x27, 0x01], t)
        .unwrap()
        .starts_with(&[0x67, 0x01]));
    // The third wrong key: exceeded, and the delay starts.
    assert_eq!(at(&mut s, &wrong, t), r(&[0x7F, 0x27, 0x36]));
    assert!(!s.unlocked());
    let end = t + SECURITY_DELAY_NS;
    // Keep the session alive through the delay with TesterPresent.
    let mut now = t;
    while now + 4 * S < end {
        now += 4 * S;
        assert_eq!(at(&mut s, &[0x3E, 0x80], now), None);
        assert_eq!(at(&mut s, &[0x27, 0x01], now), r(&[0x7F, 0x27, 0x37]));
        assert_eq!(at(&mut s, &right, now), r(&[0x7F, 0x27, 0x37]));
    }
    assert_eq!(at(&mut s, &[0x27, 0x01], end - 1), r(&[0x7F, 0x27, 0x37]));
    assert_eq!(s.session(), Session::Extended);
    // The delay has expired: a seed, and the right key unlocks.
    assert!(at(&mut s, &[0x27, 0x01], end)
        .unwrap()
        .starts_with(&[0x67, 0x01]));
    assert_eq!(at(&mut s, &right, end), r(&[0x67, 0x02]));
    assert!(s.unlocked());
}

/// The attempt counter is kept in the fault memory: a new server (absd
/// restarted by an ECUReset or a power cycle) on that memory gives no fresh
/// attempts, and one that started with them used up runs the delay again.
#[test]
fn the_attempt_counter_survives_a_restart() {
    let mut wrong = vec![0x27, 0x02];
    wrong.extend_from_slice(&KEY);
    wrong[17] ^= 1;
    let mut right = vec![0x27, 0x02];
    right.extend_from_slice(&KEY);
    let (mut s, b) = setup();
    extended(&mut s);
    for _ in 0..2 {
        assert!(at(&mut s, &[0x27, 0x01], 0).is_some());
        assert_eq!(at(&mut s, &wrong, 0), r(&[0x7F, 0x27, 0x35]));
    }
    let persisted = b.persisted.load(Ordering::Relaxed);
    assert!(persisted >= 2, "each failure is persisted");
    assert_eq!(b.memory.lock().unwrap().security_failures(), 2);
    // A restart: the third wrong key is the last.
    let mut s = server_with(b.clone(), true);
    extended(&mut s);
    assert!(at(&mut s, &[0x27, 0x01], 0).is_some());
    assert_eq!(at(&mut s, &wrong, 0), r(&[0x7F, 0x27, 0x36]));
    assert_eq!(b.memory.lock().unwrap().security_failures(), 3);
    // Another restart, at 100 s: the delay runs from the server's start.
    let mut s = server_with(b.clone(), true);
    s.tick(100 * S);
    assert!(at(&mut s, &[0x10, 0x03], 100 * S).is_some());
    assert_eq!(at(&mut s, &[0x27, 0x01], 100 * S), r(&[0x7F, 0x27, 0x37]));
    for t in [104, 108] {
        assert_eq!(at(&mut s, &[0x3E, 0x80], t * S), None, "S3 kept alive");
    }
    assert_eq!(
        at(&mut s, &[0x27, 0x01], 110 * S - 1),
        r(&[0x7F, 0x27, 0x37])
    );
    assert!(at(&mut s, &[0x27, 0x01], 110 * S)
        .unwrap()
        .starts_with(&[0x67, 0x01]));
    assert_eq!(at(&mut s, &right, 110 * S), r(&[0x67, 0x02]));
    assert_eq!(
        b.memory.lock().unwrap().security_failures(),
        0,
        "a right key resets it"
    );
    // A clear of the DTCs leaves the counter alone.
    b.memory.lock().unwrap().set_security_failures(1);
    assert_eq!(phys(&mut s, &[0x14, 0xFF, 0xFF, 0xFF]), r(&[0x54]));
    assert_eq!(b.memory.lock().unwrap().security_failures(), 1);
}

#[test]
fn security_access_without_a_key_is_not_supported() {
    let b = backend_with(memory());
    let mut s = server_with(b, false);
    extended(&mut s);
    assert_eq!(phys(&mut s, &[0x27, 0x01]), r(&[0x7F, 0x27, 0x11]));
    assert_eq!(phys(&mut s, &[0x85, 0x02]), r(&[0x7F, 0x85, 0x33]));
}

#[test]
fn a_failing_seed_source_is_conditions_not_correct() {
    let b = backend_with(memory());
    let mut s = Server::with_rng(
        b,
        ServerOptions {
            s3_timeout_ms: 5000,
            security_key: Some(SECRET),
        },
        Box::new(|_: &mut [u8]| false),
    );
    extended(&mut s);
    assert_eq!(phys(&mut s, &[0x27, 0x01]), r(&[0x7F, 0x27, 0x22]));
}

#[test]
fn os_random_seeds_differ() {
    let mut a = [0u8; SEED_LEN];
    let mut b = [0u8; SEED_LEN];
    assert!(os_random(&mut a) && os_random(&mut b));
    assert_ne!(a, b);
}

/// One request per NRC ISO 14229-1 suppresses on functional addressing,
/// and two it does not.
#[test]
fn functional_addressing_suppresses_exactly_the_listed_nrcs() {
    let cases: [(&[u8], u8, bool); 9] = [
        (&[0x2E, 0xF1, 0x90, 0x00], 0x11, false),
        (&[0x10, 0x02], 0x12, false),
        (&[0x22, 0x00, 0x01], 0x31, false),
        (&[0x11, 0x01], 0x7E, false),
        (&[0x85, 0x01], 0x7F, false),
        (&[0x3E], 0x13, true),
        (&[0x14, 0xFF], 0x13, true),
        (&[0x19, 0x02], 0x13, true),
        (&[0x11, 0x03, 0x00], 0x13, true),
    ];
    for (req, code, sent) in cases {
        let (mut s, _) = setup();
        let want = vec![0x7F, req[0], code];
        assert_eq!(phys(&mut s, req), Some(want.clone()), "{req:02X?}");
        let (mut s, _) = setup();
        assert_eq!(func(&mut s, req), sent.then_some(want), "{req:02X?}");
    }
}

/// A valid answer to `req`: nothing, a positive response to its SID, or a
/// three-byte negative response to its SID with a listed NRC.
fn valid_answer(req: &[u8], resp: &Option<Vec<u8>>) -> Result<(), String> {
    let Some(r) = resp else { return Ok(()) };
    let Some(&sid) = req.first() else {
        return Err("a response to an empty request".into());
    };
    if r.first() == Some(&sid.wrapping_add(0x40)) && sid != 0x3F {
        // A positive response only to a service this server has.
        return if [0x10, 0x11, 0x14, 0x19, 0x22, 0x27, 0x31, 0x3E, 0x85].contains(&sid) {
            Ok(())
        } else {
            Err(format!("positive response {r:02X?} to SID {sid:02X}"))
        };
    }
    if r.len() == 3 && r[0] == 0x7F && r[1] == sid && nrc::ALL.contains(&r[2]) {
        return Ok(());
    }
    Err(format!("{r:02X?} answers {req:02X?}"))
}

fn request() -> impl Strategy<Value = Vec<u8>> {
    let sid = prop_oneof![
        4 => prop::sample::select(vec![0x10u8, 0x11, 0x14, 0x19, 0x22, 0x27, 0x31, 0x3E, 0x85]),
        1 => any::<u8>(),
    ];
    let sub = prop_oneof![
        3 => prop::sample::select(vec![
            0x00u8, 0x01, 0x02, 0x03, 0x04, 0x06, 0x0A, 0x81, 0x82, 0x83, 0xFF
        ]),
        1 => any::<u8>(),
    ];
    let random = (
        sid,
        sub,
        prop::collection::vec(any::<u8>(), 0..24),
        0usize..26,
    )
        .prop_map(|(sid, sub, rest, len)| {
            let mut v = vec![sid, sub];
            v.extend(rest);
            v.truncate(len);
            v
        });
    // The steps to the states random bytes never reach: the extended
    // session, a seed, the right key for it (the test's seed source always
    // gives SEED), so that the fuzz also runs unlocked.
    let mut key = vec![0x27, 0x02];
    key.extend_from_slice(&KEY);
    let steps = prop::sample::select(vec![
        vec![0x10, 0x03],
        vec![0x27, 0x01],
        key,
        vec![0x85, 0x02],
        vec![0x85, 0x81],
        vec![0x11, 0x01],
        vec![0x14, 0xFF, 0xFF, 0xFF],
        vec![0x19, 0x04, 0x50, 0x11, 0x87, 0xFF],
        vec![0x22, 0xFD, 0x08, 0xF1, 0x95],
        vec![0x31, 0x01, 0xF0, 0x01, 0x00],
        vec![0x31, 0x01, 0xF0, 0x01, 0x03],
        vec![0x31, 0x02, 0xF0, 0x01],
        vec![0x31, 0x03, 0xF0, 0x01],
    ]);
    prop_oneof![3 => random, 2 => steps]
}

/// How many request sequences the fuzz runs (each up to 32 requests).
const FUZZ_CASES: u32 = 10_000;

/// Random sequences of requests (SIDs, sub-functions, lengths, bytes,
/// addressing, time steps mostly under 1 s, some up to 12 s; and a share of
/// well-formed requests that reach the extended session and the unlocked
/// state) against a server with a key, the car moving or at standstill:
/// never a panic, every answer valid for its request, no suppressed NRC sent
/// on functional addressing, and no request that reaches the brakes but a
/// physical startRoutine, unlocked, at standstill (issue 19's "no UDS
/// request makes absd command anything, except the routine under its
/// stated conditions"). Prints how many requests it ran and how many
/// started the test.
#[test]
fn fuzz_requests_never_panic_and_answer_validly() {
    use proptest::test_runner::{Config, TestRunner};
    use std::cell::Cell;
    let requests = Cell::new(0u64);
    let answered = Cell::new(0u64);
    let started = Cell::new(0u64);
    let mut runner = TestRunner::new(Config {
        cases: FUZZ_CASES,
        failure_persistence: None,
        ..Config::default()
    });
    let seqs = prop::collection::vec(
        (
            request(),
            any::<bool>(),
            prop_oneof![4 => 0u64..1_000_000_000, 1 => 0u64..12_000_000_000],
        ),
        1..32,
    );
    // Half the sequences start unlocked (extended session, seed, key), so
    // that the unlocked services, the actuator test among them, get many
    // random requests too.
    let mut key = vec![0x27, 0x02];
    key.extend_from_slice(&KEY);
    let unlock_first = [vec![0x10, 0x03], vec![0x27, 0x01], key];
    let result = runner.run(
        &(seqs, any::<bool>(), any::<bool>()),
        |(seq, still, unlocked)| {
            let b = backend_with(memory());
            let b = if still {
                let mut b = b;
                Arc::get_mut(&mut b).unwrap().live = STILL;
                b
            } else {
                b
            };
            let mut s = server_with(b.clone(), true);
            let mut now = 0u64;
            let prefix = unlock_first.iter().filter(|_| unlocked);
            let seq = prefix
                .map(|r| (r.clone(), false, 0))
                .chain(seq)
                .collect::<Vec<_>>();
            for (req, functional, dt) in seq {
                now += dt;
                let a = if functional {
                    Addressing::Functional
                } else {
                    Addressing::Physical
                };
                let starts = b.starts.load(Ordering::Relaxed);
                let resp = s.handle(&req, a, now);
                if b.starts.load(Ordering::Relaxed) != starts {
                    started.set(started.get() + 1);
                    prop_assert!(
                        still
                            && a == Addressing::Physical
                            && s.unlocked()
                            && req.len() == 5
                            && req[..4] == [0x31, 0x01, 0xF0, 0x01],
                        "{:02X?} started the actuator test",
                        req
                    );
                }
                requests.set(requests.get() + 1);
                answered.set(answered.get() + u64::from(resp.is_some()));
                if let Err(e) = valid_answer(&req, &resp) {
                    prop_assert!(false, "{}", e);
                }
                if let (Some(r), Addressing::Functional) = (&resp, a) {
                    if r[0] == 0x7F {
                        prop_assert!(!nrc::suppressed_on_functional(r[2]), "{:02X?}", r);
                    }
                }
            }
            Ok(())
        },
    );
    if let Err(e) = result {
        panic!("{e}");
    }
    eprintln!(
        "fuzz: {FUZZ_CASES} sequences, {} requests, {} answered, {} started the actuator test",
        requests.get(),
        answered.get(),
        started.get()
    );
    assert!(started.get() > 0, "the fuzz never reached a start");
    assert!(requests.get() >= u64::from(FUZZ_CASES));
}
