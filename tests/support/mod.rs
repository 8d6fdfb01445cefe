//! The one support module of the Rust test binaries (`mod support;` in each): the test configs
//! (the e2e test config and any config file, with dotted-key overrides as `ABSD__` variables
//! give them), `absd` as a user runs it, an independent bit packer and CRC-8 (so the tests do
//! not check absd's codec against itself), the abs.dbc frames the plant sends, a lockstep
//! harness on the memory bus, and the control thread's step on the test's own thread
//! ([`CoreRig`]). (The counting allocator is `tests/alloc_count`, apart: it
//! replaces the global allocator of the binary that declares it.)
#![allow(dead_code)]

use absd::can_io::memory::{self, TestPort};
use absd::config::{self, ConfigError, EnvSource, Resolved};
use absd::frame::{make_id, Frame};
use absd::runtime::core::{Core, StepContext, StepOutputs};
use absd::runtime::daemon::{start, Running, StartOptions};
use absd::runtime::rx::RxDecoder;
use absd::runtime::snapshot::Snapshot;
use absd::runtime::telemetry::Counters;
use embedded_can::Frame as _;
use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command as Process, Output, Stdio};
use std::time::{Duration, Instant};

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The e2e test config, tests/e2e/absd-test.toml (frame trigger, abs.dbc).
pub fn test_toml() -> PathBuf {
    root().join("tests/e2e/absd-test.toml")
}

/// Loads and resolves the config file at `path` as absd does with the `ABSD__` variables of
/// `overrides` set (dotted keys: `("can.iface", "vcan1")` is `ABSD__CAN__IFACE=vcan1`); the DBC
/// is dbc/abs.dbc unless `dbc.path` is among them.
pub fn load_config<V: AsRef<str>>(
    path: &Path,
    overrides: &[(&str, V)],
) -> Result<Resolved, ConfigError> {
    let mut env: HashMap<String, String> = HashMap::new();
    env.insert(
        "ABSD__DBC__PATH".into(),
        root().join("dbc/abs.dbc").display().to_string(),
    );
    for (k, v) in overrides {
        env.insert(
            format!("ABSD__{}", k.replace('.', "__").to_uppercase()),
            v.as_ref().to_string(),
        );
    }
    let loaded = config::load(path, EnvSource::Map(env))?;
    config::resolve(&loaded)
}

/// The e2e test config with overrides (see [`load_config`]).
pub fn load_test_config(overrides: &[(&str, &str)]) -> Result<Resolved, ConfigError> {
    load_config(&test_toml(), overrides)
}

/// A shipped vehicle config (systemd/examples) on its car's DBC `dbc`, with abs.dbc as the
/// extra DBC (what the car's bus does not carry).
pub fn load_vehicle_config(path: &Path, dbc: &Path) -> Result<Resolved, ConfigError> {
    let abs = root().join("dbc/abs.dbc");
    load_config(
        path,
        &[
            ("dbc.path", dbc.display().to_string()),
            ("dbc.extra", abs.display().to_string()),
        ],
    )
}

/// opendbc's DBC directory in the project venv (tests/setup-venv.sh), if it is there.
pub fn venv_opendbc_dir() -> Option<PathBuf> {
    let lib = root().join(".venv/lib");
    std::fs::read_dir(lib)
        .ok()?
        .flatten()
        .map(|e| e.path().join("site-packages/opendbc/dbc"))
        .find(|p| p.is_dir())
}

/// The TOML `text` without the tables whose header line `drop` picks (a table runs to the next
/// header line).
pub fn without_tables(text: &str, drop: impl Fn(&str) -> bool) -> String {
    let mut out = String::new();
    let mut skip = false;
    for line in text.lines() {
        if line.starts_with('[') {
            skip = drop(line);
        }
        if !skip {
            out.push_str(line);
            out.push('\n');
        }
    }
    out
}

/// `absd ARGS` with `stdin` written to it: its exit status, stdout and stderr.
pub fn absd(args: &[&str], stdin: &str) -> Output {
    let mut child = Process::new(env!("CARGO_BIN_EXE_absd"))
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

/// CRC-8 SAE J1850: poly 0x1D, init 0xFF, xorout 0xFF, not reflected.
pub fn crc8(bytes: &[u8]) -> u8 {
    let mut crc = 0xFFu8;
    for &b in bytes {
        crc ^= b;
        for _ in 0..8 {
            crc = if crc & 0x80 != 0 {
                (crc << 1) ^ 0x1D
            } else {
                crc << 1
            };
        }
    }
    crc ^ 0xFF
}

/// Writes `raw` into an Intel (little-endian) signal at `start`, `len` bits.
pub fn pack(data: &mut [u8], start: usize, len: usize, raw: u64) {
    for i in 0..len {
        let bit = start + i;
        let v = (raw >> i) & 1;
        data[bit / 8] = (data[bit / 8] & !(1 << (bit % 8))) | ((v as u8) << (bit % 8));
    }
}

/// Reads an Intel signal.
pub fn unpack(data: &[u8], start: usize, len: usize) -> u64 {
    (0..len)
        .map(|i| (((data[(start + i) / 8] >> ((start + i) % 8)) & 1) as u64) << i)
        .sum()
}

fn frame(id: u32, data: &[u8]) -> Frame {
    Frame::data_frame(make_id(id, false).unwrap(), data).unwrap()
}

/// Applies the abs.dbc protection: counter at bits 52..55 (8-byte) or given, CRC in the last byte.
fn protect(data_id: u8, data: &mut [u8], counter_bit: usize, counter: u8) {
    pack(data, counter_bit, 4, u64::from(counter & 15));
    let n = data.len();
    let mut buf = vec![data_id];
    buf.extend_from_slice(&data[..n - 1]);
    data[n - 1] = crc8(&buf);
}

/// WHEEL_SPEEDS 0x0A0: speeds in rad/s (None = SNA), alive counter.
pub fn wheel_speeds(omega: [Option<f64>; 4], counter: u8) -> Frame {
    let mut d = [0u8; 8];
    for (k, w) in omega.iter().enumerate() {
        let raw = w.map_or(0x7FFF, |w| (w / 0.01).round() as u64);
        pack(&mut d, 15 * k, 15, raw);
    }
    pack(&mut d, 60, 4, u64::from(counter & 15));
    frame(0x0A0, &d)
}

/// VEHICLE_MOTION 0x0B0: ground speed m/s, ax m/s^2; CRC data ID 0xB0.
pub fn vehicle_motion(v: f64, ax: f64, counter: u8) -> Frame {
    let mut d = [0u8; 8];
    pack(&mut d, 0, 16, (v / 0.002).round() as u64);
    pack(&mut d, 16, 12, ((ax / 0.01).round() as i64 as u64) & 0xFFF);
    protect(0xB0, &mut d, 52, counter);
    frame(0x0B0, &d)
}

/// DRIVER_BRAKE 0x0C0: master-cylinder pressure bar, pedal; CRC data ID 0xC0.
pub fn driver_brake(bar: f64, pedal: bool, counter: u8) -> Frame {
    let mut d = [0u8; 4];
    pack(&mut d, 0, 12, (bar / 0.1).round() as u64);
    pack(&mut d, 12, 1, u64::from(pedal));
    protect(0xC0, &mut d, 16, counter);
    frame(0x0C0, &d)
}

/// Flips a payload bit (breaks the CRC).
pub fn corrupt(f: Frame, bit: usize) -> Frame {
    let mut d = f.data().to_vec();
    d[bit / 8] ^= 1 << (bit % 8);
    Frame::data_frame(f.id(), &d).unwrap()
}

/// A decoded BRAKE_PRESSURE_CMD.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    pub bar: [f64; 4],
    pub abs: [bool; 4],
    pub counter: u8,
}

/// Decodes and verifies a command frame (panics on a bad CRC: absd must never send one).
pub fn decode_command(f: &Frame) -> Command {
    assert_eq!(f.raw_id(), 0x100);
    let d = f.data();
    assert_eq!(d.len(), 8);
    let mut buf = vec![0x10];
    buf.extend_from_slice(&d[..7]);
    assert_eq!(crc8(&buf), d[7], "command CRC");
    Command {
        bar: std::array::from_fn(|k| unpack(d, 12 * k, 12) as f64 * 0.1),
        abs: std::array::from_fn(|k| unpack(d, 48 + k, 1) == 1),
        counter: unpack(d, 52, 4) as u8,
    }
}

/// Page 0 of ABS_STATUS.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StatusPage0 {
    pub mode: u8,
    pub wheel_state: [u8; 4],
    pub flt_wss: [bool; 4],
    pub flt_ref: bool,
    pub flt_driver: bool,
    pub flt_bus: bool,
    pub flt_rx_reject: bool,
    pub flt_shutdown: bool,
    pub cnt_rx_rejected: u64,
    pub counter: u8,
}

/// Returns (page, page-0 fields if page 0) after checking the CRC.
pub fn decode_status(f: &Frame) -> (u8, Option<StatusPage0>) {
    assert_eq!(f.raw_id(), 0x110);
    let d = f.data();
    let mut buf = vec![0x11];
    buf.extend_from_slice(&d[..7]);
    assert_eq!(crc8(&buf), d[7], "status CRC");
    let page = unpack(d, 0, 2) as u8;
    let p0 = (page == 0).then(|| StatusPage0 {
        mode: unpack(d, 2, 2) as u8,
        wheel_state: std::array::from_fn(|k| unpack(d, 4 + 2 * k, 2) as u8),
        flt_wss: std::array::from_fn(|k| unpack(d, 12 + k, 1) == 1),
        flt_ref: unpack(d, 16, 1) == 1,
        flt_driver: unpack(d, 17, 1) == 1,
        flt_bus: unpack(d, 18, 1) == 1,
        flt_rx_reject: unpack(d, 20, 1) == 1,
        flt_shutdown: unpack(d, 21, 1) == 1,
        cnt_rx_rejected: unpack(d, 36, 12),
        counter: unpack(d, 52, 4) as u8,
    });
    (page, p0)
}

/// The e2e test config with overrides (dotted keys, as ABSD__ variables would give).
pub fn test_config(overrides: &[(&str, &str)]) -> Resolved {
    try_test_config(overrides).expect("test config resolves")
}

/// [`test_config`], with the load or resolve error as text.
pub fn try_test_config(overrides: &[(&str, &str)]) -> Result<Resolved, String> {
    load_test_config(overrides).map_err(|e| e.to_string())
}

/// The e2e test config (frame trigger) with the idle timeout out of the way of slow steps.
pub fn frame_config() -> Resolved {
    test_config(&[("loop.idle_timeout_periods", "5000")])
}

/// The e2e test config in timer mode. Generous timeouts: the feeder thread shares a noisy
/// 2-core host, and timeouts are tested deterministically in frame mode (daemon_lockstep).
pub fn timer_config() -> Resolved {
    test_config(&[
        ("loop.trigger", "timer"),
        ("supervisor.driver_timeout_periods", "30"),
        ("supervisor.reference_speed_timeout_periods", "30"),
        ("supervisor.wheel_speed_timeout_periods", "100"),
    ])
}

/// What one lockstep step produced.
#[derive(Debug, Default)]
pub struct StepFrames {
    pub command: Option<Command>,
    pub status: Vec<Frame>,
}

impl StepFrames {
    pub fn page0(&self) -> Option<StatusPage0> {
        self.status.iter().find_map(|f| decode_status(f).1)
    }
}

/// The control thread's step without its threads: the receive decoder and the core on the
/// test's thread, so that the test sees every frame's verdict and every step exactly (and a
/// per-thread allocation count covers them).
pub struct CoreRig {
    pub core: Core,
    pub rx: RxDecoder,
    pub snap: Snapshot,
    pub counters: Counters,
    /// The step's context: the bus up, nothing else.
    pub ctx: StepContext,
}

impl CoreRig {
    pub fn new(r: &Resolved) -> CoreRig {
        CoreRig {
            core: Core::new(r).expect("an accepted configuration builds"),
            rx: RxDecoder::new(&r.plan.slots),
            snap: Snapshot::default(),
            counters: Counters::default(),
            ctx: StepContext {
                bus_up: true,
                ..Default::default()
            },
        }
    }

    /// Decodes one received frame stamped `now_ns`; the slot it published, if any.
    pub fn receive(&mut self, f: &Frame, now_ns: u64) -> Option<usize> {
        self.rx.handle(f, now_ns, &self.snap, &self.counters)
    }

    /// One step of the core at `now_ns` on what was received (events dropped).
    pub fn step(&mut self, now_ns: u64) -> StepOutputs {
        self.core.read_inputs(&self.snap);
        self.core.step(now_ns, self.ctx, &mut |_| {})
    }
}

/// A daemon on the memory bus, stepped like the lockstep plant.
pub struct Harness {
    pub port: TestPort,
    pub run: Option<Running>,
    pub k: u64,
    steps_seen: u64,
    ws_counter: u8,
    vm_counter: u8,
    pub db_counter: u8,
}

impl Harness {
    pub fn start(r: &Resolved) -> Harness {
        let (mut bus, port) = memory::pair();
        let (tx, rx) = absd::can_io::CanBus::open(&mut bus, &r.plan.filters()).unwrap();
        let run = start(r, bus, tx, rx, StartOptions::default()).expect("daemon starts");
        Harness {
            port,
            run: Some(run),
            k: 0,
            steps_seen: 0,
            ws_counter: 0,
            vm_counter: 0,
            db_counter: 0,
        }
    }

    pub fn run(&self) -> &Running {
        self.run.as_ref().unwrap()
    }

    /// Waits until the loop has run `n` steps in total.
    pub fn wait_steps(&mut self, n: u64) {
        let t = Instant::now();
        while self.run().steps() < n {
            assert!(
                t.elapsed() < Duration::from_secs(5),
                "loop stuck at {} steps, want {n}",
                self.run().steps()
            );
            std::thread::sleep(Duration::from_micros(50));
        }
        self.steps_seen = n;
    }

    /// Collects what the daemon sent since the last call.
    pub fn collect(&self) -> StepFrames {
        let mut out = StepFrames::default();
        for f in self.port.drain() {
            match f.raw_id() {
                0x100 => {
                    assert!(out.command.is_none(), "two commands in one step");
                    out.command = Some(decode_command(&f));
                }
                0x110 => out.status.push(f),
                other => panic!("unexpected frame 0x{other:X}"),
            }
        }
        out
    }

    pub fn next_ws_counter(&mut self) -> u8 {
        let c = self.ws_counter;
        self.ws_counter = (c + 1) & 15;
        c
    }

    /// Sends the 10 ms frames with fresh counters.
    pub fn send_slow(&mut self, v: Option<f64>, driver_bar: Option<f64>) {
        if let Some(v) = v {
            self.port.send(vehicle_motion(v, -5.0, self.vm_counter));
            self.vm_counter = (self.vm_counter + 1) & 15;
        }
        if let Some(p) = driver_bar {
            self.port.send(driver_brake(p, p > 0.0, self.db_counter));
            self.db_counter = (self.db_counter + 1) & 15;
        }
    }

    /// One lockstep step: every 10th step the slow frames first, then the wheel speeds;
    /// waits for the step and returns what was sent.
    pub fn step(
        &mut self,
        omega: [Option<f64>; 4],
        v: Option<f64>,
        driver_bar: Option<f64>,
    ) -> StepFrames {
        if self.k.is_multiple_of(10) {
            self.send_slow(v, driver_bar);
        }
        let c = self.next_ws_counter();
        self.port.send(wheel_speeds(omega, c));
        self.k += 1;
        let n = self.steps_seen + 1;
        self.wait_steps(n);
        self.collect()
    }

    /// Shuts down and waits for the loop to end; returns the hand-back frames.
    pub fn shutdown_and_collect(&mut self) -> Vec<Frame> {
        let run = self.run.take().unwrap();
        run.shutdown_handle().shutdown();
        let _ = run.join();
        self.port.drain()
    }
}
