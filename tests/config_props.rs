//! Property over configurations (issue 9): every configuration that
//! check-config accepts runs thousands of steps of the control path without
//! a panic, and every command it sends stays at or below the driver's demand.
//!
//! Configurations are generated from the e2e test config by drawing every
//! numeric key from a range wider than its bounds (so that about half are
//! refused), the trigger mode, the controller kind and its gains. Accepted
//! ones run the daemon's control path single-threaded and deterministic:
//! frames through the receive decoder (CRC, counters, rate, SecOC-free) into
//! the snapshot, then `Core::step`, 3000 times, on a bus with a random walk
//! of wheel speeds and driver demand plus hostile frames (garbage, SNA, jumps,
//! repeats). The threaded daemon itself runs the extreme accepted
//! configurations in `extreme_configs_run_the_threaded_daemon`.

use crate::support;

use absd::config::Resolved;
use absd::frame::Frame;
use proptest::prelude::*;
use std::fmt::Write as _;
use support::*;

#[derive(Clone, Debug)]
struct Gen {
    period_ms: f64,
    frame_trigger: bool,
    timeouts: [u32; 4],
    recovery: u32,
    max_accel: f64,
    max_pressure: f64,
    rise: f64,
    fall: f64,
    pedal_released: f64,
    rate_tolerance: f64,
    rate_burst_ms: f64,
    interleave: u32,
    status_ms: f64,
    radius: f64,
    inertia: f64,
    torque_per_bar: f64,
    handback: u32,
    idle: u32,
    telemetry_s: f64,
    controller: String,
}

/// Mostly inside the bounds (so that most configurations are accepted and
/// run), one draw in eight from a range well beyond them.
fn mostly(lo: f64, hi: f64, wide_lo: f64, wide_hi: f64) -> BoxedStrategy<f64> {
    prop_oneof![7 => lo..hi, 1 => wide_lo..wide_hi].boxed()
}

fn mostly_u32(lo: u32, hi: u32, wide_hi: u32) -> BoxedStrategy<u32> {
    prop_oneof![7 => lo..hi, 1 => 0..wide_hi].boxed()
}

fn gen() -> impl Strategy<Value = Gen> {
    let ctrl = prop_oneof![
        (10.0..1000.0f64, 0.002..0.05f64, 0.05..0.4f64, any::<bool>()).prop_map(
            |(k1, eps, lr, aware)| format!(
                "kind = \"two-time-scale\"\nk1 = {k1}\nepsilon = {eps}\nslip_ref = {lr}\nactuator_aware = {aware}\n"
            )
        ),
        (0.0..5000.0f64, 0.0..5000.0f64).prop_map(|(kp, ki)| format!(
            "kind = \"pid\"\nkp = {kp}\nki = {ki}\n"
        )),
        Just("kind = \"rule-based\"\n".to_string()),
        Just("kind = \"none\"\n".to_string()),
    ];
    (
        (
            mostly(0.05, 2.0, 0.0, 150.0),
            any::<bool>(),
            prop::array::uniform4(mostly_u32(1, 1000, 1200)),
            mostly_u32(1, 40, 20_000),
            mostly(10.0, 100_000.0, 1.0, 200_000.0),
            mostly(1.0, 409.0, 0.5, 1200.0),
            mostly(10.0, 100_000.0, 1.0, 200_000.0),
            mostly(10.0, 100_000.0, 1.0, 200_000.0),
            mostly(0.0, 100.0, -1.0, 120.0),
        ),
        (
            mostly(0.0, 10.0, -1.0, 12.0),
            mostly(0.0, 1000.0, -10.0, 1200.0),
            mostly_u32(2, 200, 200_000),
            mostly(2.0, 1000.0, 0.01, 2000.0),
            mostly(0.05, 2.0, 0.01, 3.0),
            mostly(0.001, 100.0, 0.0001, 120.0),
            mostly(0.01, 1000.0, 0.001, 1200.0),
            mostly_u32(1, 100, 20_000),
            mostly_u32(1, 100_000, 200_000),
            mostly(0.0, 86_400.0, -1.0, 1e6),
            ctrl,
        ),
    )
        .prop_map(|(a, b)| Gen {
            period_ms: a.0,
            frame_trigger: a.1,
            timeouts: a.2,
            recovery: a.3,
            max_accel: a.4,
            max_pressure: a.5,
            rise: a.6,
            fall: a.7,
            pedal_released: a.8,
            rate_tolerance: b.0,
            rate_burst_ms: b.1,
            interleave: b.2,
            status_ms: b.3,
            radius: b.4,
            inertia: b.5,
            torque_per_bar: b.6,
            handback: b.7,
            idle: b.8,
            telemetry_s: b.9,
            controller: b.10,
        })
}

/// The e2e test config with the generated values in place of its own.
fn render(g: &Gen) -> String {
    let base = std::fs::read_to_string(test_toml()).unwrap();
    let mut out = String::new();
    let mut section = String::new();
    for line in base.lines() {
        let t = line.trim();
        if t.starts_with('[') {
            section = t.to_string();
            if section == "[controller]" {
                writeln!(out, "[controller]\n{}", g.controller).unwrap();
                continue;
            }
        }
        if (section == "[controller]" || section == "[loop]" || section == "[supervisor]")
            && !t.starts_with('[')
        {
            continue;
        }
        let key = t.split('=').next().unwrap_or("").trim();
        if section.starts_with("[wheels.") {
            match key {
                "radius_m" => writeln!(out, "radius_m = {}", g.radius),
                "inertia_kgm2" => writeln!(out, "inertia_kgm2 = {}", g.inertia),
                "torque_per_bar" => writeln!(out, "torque_per_bar = {}", g.torque_per_bar),
                _ => writeln!(out, "{line}"),
            }
            .unwrap();
            continue;
        }
        match (section.as_str(), key) {
            ("[outputs.status]", "interval_ms") => {
                writeln!(out, "interval_ms = {}", g.status_ms).unwrap()
            }
            ("[telemetry]", "interval_s") => {
                writeln!(out, "interval_s = {}", g.telemetry_s).unwrap()
            }
            _ => writeln!(out, "{line}").unwrap(),
        }
        if t == "[loop]" {
            writeln!(
                out,
                "period_ms = {}\ntrigger = \"{}\"\nidle_timeout_periods = {}\nshutdown_handback_periods = {}",
                g.period_ms,
                if g.frame_trigger { "frame" } else { "timer" },
                g.idle,
                g.handback
            )
            .unwrap();
        }
        if t == "[supervisor]" {
            let [w, r, a, d] = g.timeouts;
            writeln!(
                out,
                "wheel_speed_timeout_periods = {w}\nreference_speed_timeout_periods = {r}\nax_timeout_periods = {a}\ndriver_timeout_periods = {d}\nrecovery_samples = {}\nmax_wheel_accel_mps2 = {}\nmax_driver_pressure_bar = {}\nmax_driver_rise_bar_per_s = {}\nmax_driver_fall_bar_per_s = {}\nmax_pressure_pedal_released_bar = {}\nrate_tolerance = {}\nrate_burst_ms = {}\ninterleave_window_frames = {}",
                g.recovery, g.max_accel, g.max_pressure, g.rise, g.fall, g.pedal_released,
                g.rate_tolerance, g.rate_burst_ms, g.interleave
            )
            .unwrap();
        }
    }
    out
}

/// check-config's verdict on the rendered text.
fn accept(text: &str) -> Option<Resolved> {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("absd.toml");
    std::fs::write(&p, text).unwrap();
    load_config::<&str>(&p, &[]).ok()
}

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Runs `steps` steps; returns the number of commands sent.
fn drive(r: &Resolved, steps: u64, seed: u64) -> u64 {
    let mut rig = CoreRig::new(r);
    let period_ns = r.plan.period_ns.max(1);
    let slow_every = (10_000_000 / period_ns).max(1);
    let mut rng = Rng(seed | 1);
    let dref = r.plan.driver_pressure;
    let (mut v, mut driver) = (25.0f64, 0.0f64);
    let (mut c_ws, mut c_vm, mut c_db) = (0u8, 0u8, 0u8);
    let mut driver_sent_q = f64::NAN;
    let mut sent = 0;
    for k in 0..steps {
        let now = k * period_ns;
        let mut frames: Vec<Frame> = vec![];
        if k % slow_every == 0 {
            // Random walk of the driver with rare jumps (some implausible).
            driver = if rng.unit() < 0.02 {
                rng.unit() * 300.0
            } else {
                (driver + (rng.unit() - 0.4) * 20.0).clamp(0.0, 250.0)
            };
            frames.push(vehicle_motion(v, -6.0 + rng.unit(), c_vm));
            frames.push(driver_brake(driver, driver > 2.0, c_db));
            driver_sent_q = (driver / 0.1).round() * 0.1;
            c_vm = (c_vm + 1) & 15;
            c_db = (c_db + 1) & 15;
        }
        v = (v - 8.0 * period_ns as f64 * 1e-9).max(0.0);
        let w: [Option<f64>; 4] = std::array::from_fn(|_| {
            if rng.unit() < 0.005 {
                None
            } else {
                Some(v / 0.31 * (1.0 - 0.4 * rng.unit()))
            }
        });
        frames.push(wheel_speeds(w, c_ws));
        c_ws = (c_ws + 1) & 15;
        // Hostile extras: garbage on an input id, or a repeated frame.
        let mut garbage = None;
        match rng.next() % 50 {
            0 => {
                garbage = Some(frames.len());
                let id = [0x0A0, 0x0B0, 0x0C0][(rng.next() % 3) as usize];
                let b = rng.next().to_le_bytes();
                frames
                    .push(Frame::data_frame(absd::frame::make_id(id, false).unwrap(), &b).unwrap())
            }
            1 => frames.push(frames[0]),
            _ => {}
        }
        for (i, f) in frames.iter().enumerate() {
            let accepted = rig.receive(f, now) == Some(dref.slot);
            // Garbage that passes the driver message's 8-bit CRC and its
            // counter by chance (about 1 in 1000 here) is the driver's word
            // as far as any receiver can tell: the bound is its value until
            // the sender's next frame, which absd then rejects for its
            // counter and must not answer with a command above it.
            let garbage_taken = Some(i) == garbage && accepted;
            if garbage_taken && rig.rx.values(dref.slot)[dref.value].is_finite() {
                driver_sent_q = rig.rx.values(dref.slot)[dref.value];
            }
        }
        let out = rig.step(now);
        if let Some(f) = out.command {
            let c = decode_command(&f);
            for p in c.bar {
                assert!(
                    p.is_finite() && p >= 0.0 && p <= driver_sent_q + 1e-9,
                    "step {k}: command {p} bar, driver {driver_sent_q} bar"
                );
            }
            sent += 1;
        }
        for f in out.status.iter().flatten() {
            let _ = decode_status(f);
        }
    }
    sent
}

#[test]
fn the_generators_centre_is_accepted_and_commands() {
    let g = Gen {
        period_ms: 1.0,
        frame_trigger: true,
        timeouts: [5, 3, 3, 3],
        recovery: 10,
        max_accel: 2500.0,
        max_pressure: 300.0,
        rise: 3000.0,
        fall: 5000.0,
        pedal_released: 5.0,
        rate_tolerance: 0.5,
        rate_burst_ms: 50.0,
        interleave: 64,
        status_ms: 10.0,
        radius: 0.31,
        inertia: 0.6,
        torque_per_bar: 20.0,
        handback: 10,
        idle: 1000,
        telemetry_s: 10.0,
        controller: "kind = \"two-time-scale\"\nk1 = 300\nepsilon = 0.003\n".into(),
    };
    let r = accept(&render(&g)).expect("the centre of the generator is a valid config");
    assert!(drive(&r, 3000, 7) > 1000, "commands flow");
}

static ACCEPTED: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

proptest! {
    // ~28 % of the draws are accepted (enough_generated_configs_are_accepted):
    // about 36 configurations x 3000 steps per run. CP_CASES=N runs N
    // draws instead (a longer search by hand; failures are kept in
    // config_props.proptest-regressions and replayed first on every run).
    #![proptest_config(ProptestConfig { cases: std::env::var("CP_CASES").ok().and_then(|s| s.parse().ok()).unwrap_or(128), ..ProptestConfig::default() })]

    #[test]
    fn accepted_configs_never_panic_nor_exceed_the_driver(g in gen(), seed in any::<u64>()) {
        if let Some(r) = accept(&render(&g)) {
            ACCEPTED.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            drive(&r, 3000, seed);
        }
    }
}

#[test]
fn enough_generated_configs_are_accepted() {
    // The property is only as good as the accepted share: draw 400 and count.
    use proptest::strategy::ValueTree;
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    let n = (0..400)
        .filter(|_| accept(&render(&gen().new_tree(&mut runner).unwrap().current())).is_some())
        .count();
    eprintln!("{n} of 400 generated configurations accepted");
    assert!(n >= 100, "only {n} of 400 accepted");
}

#[test]
fn extreme_configs_run_the_threaded_daemon() {
    // The bounds' corners the e2e config can take, through the real threads.
    for overrides in [
        vec![
            ("supervisor.wheel_speed_timeout_periods", "1"),
            ("supervisor.driver_timeout_periods", "1"),
            ("supervisor.recovery_samples", "1"),
            ("supervisor.rate_tolerance", "0"),
            ("supervisor.rate_burst_ms", "0"),
            ("supervisor.interleave_window_frames", "2"),
        ],
        vec![
            ("supervisor.wheel_speed_timeout_periods", "1000"),
            ("supervisor.driver_timeout_periods", "1000"),
            ("supervisor.recovery_samples", "10000"),
            ("supervisor.max_driver_rise_bar_per_s", "100000"),
            ("supervisor.max_driver_fall_bar_per_s", "100000"),
            ("supervisor.rate_tolerance", "10"),
            ("supervisor.rate_burst_ms", "1000"),
            ("loop.idle_timeout_periods", "100000"),
            ("outputs.status.interval_ms", "1000"),
        ],
    ] {
        let r = test_config(&overrides);
        let mut h = Harness::start(&r);
        let mut rng = Rng(99);
        let mut driver: f64 = 80.0;
        for k in 0..2000u64 {
            if k % 10 == 0 {
                driver = (driver + (rng.unit() - 0.5) * 10.0).clamp(0.0, 200.0);
            }
            let w = 20.0 / 0.31 * (1.0 - 0.3 * rng.unit());
            let out = h.step([Some(w); 4], Some(20.0), Some(driver));
            if let Some(c) = out.command {
                let q = (driver / 0.1).round() * 0.1;
                assert!(
                    c.bar.iter().all(|&p| p <= q + 1e-9),
                    "{overrides:?} step {k}: {c:?}"
                );
            }
        }
    }
}

/// The rule the property found (`Core::doubt_driver`): after a frame of the
/// driver's message that absd rejects for its counter (its CRC is right, so
/// it may carry the real demand), no command goes out until the next sample
/// is accepted; then the commands follow the new demand. The wheels roll
/// freely, so every command is the driver's pressure.
#[test]
fn a_counter_break_on_the_driver_withholds_commands_until_its_next_sample() {
    let r = frame_config();
    let mut rig = CoreRig::new(&r);
    let period_ns = r.plan.period_ns;
    let (mut c_ws, mut c_db) = (0u8, 0u8);
    let mut sent: Vec<Option<f64>> = vec![];
    for k in 0..100u64 {
        let now = k * period_ns;
        let mut frames = vec![];
        if k % 10 == 0 {
            frames.push(vehicle_motion(20.0, -5.0, (k / 10) as u8 & 15));
            // At step 50 the sender's counter jumps by 6 (more than the
            // 3 frames that may be lost in a row) with the pedal eased.
            if k == 50 {
                c_db = (c_db + 5) & 15;
            }
            let bar = if k < 50 { 100.0 } else { 70.0 };
            frames.push(driver_brake(bar, true, c_db));
            c_db = (c_db + 1) & 15;
        }
        frames.push(wheel_speeds([Some(20.0 / 0.31); 4], c_ws));
        c_ws = (c_ws + 1) & 15;
        for f in &frames {
            rig.receive(f, now);
        }
        let out = rig.step(now);
        sent.push(out.command.map(|f| decode_command(&f).bar[0]));
    }
    assert!(sent[20..50].iter().all(|&c| c == Some(100.0)), "{sent:?}");
    assert!(
        sent[50..60].iter().all(Option::is_none),
        "withheld: {sent:?}"
    );
    assert!(sent[60..].iter().all(|&c| c == Some(70.0)), "{sent:?}");
}
