//! Regression tests of issue 9's findings: hostile configurations, files and
//! command lines that absd accepted or crashed on. One test per finding; the
//! name says which.

use crate::support;

use absd::config::{self, EnvSource};
use std::io::Write;
use std::path::{Path, PathBuf};
use support::{absd, load_config, load_test_config, root, test_toml};

/// The error must name exactly `key`.
fn refused(overrides: &[(&str, &str)], key: &str) -> String {
    let text = match load_test_config(overrides) {
        Ok(_) => panic!("{overrides:?} accepted"),
        Err(e) => e.to_string(),
    };
    assert!(
        text.contains(&format!("`{key}`")),
        "{overrides:?}: error does not name `{key}`: {text}"
    );
    text
}

#[test]
fn decode_of_a_length_65_line_is_an_error_not_a_panic() {
    let line = format!("vcan0  0A0  [65]  {}", vec!["00"; 65].join(" "));
    assert!(absd::candump::parse_line(&line).is_err());
    let dbc = root().join("dbc/abs.dbc");
    let out = absd(
        &["decode", "--dbc", dbc.to_str().unwrap()],
        &format!("{line}\n"),
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert!(err.contains("[65]"), "the line is reported: {err}");
    assert_eq!(out.status.code(), Some(0), "a bad line is skipped: {err}");
}

#[test]
fn telemetry_interval_1e20_is_refused() {
    refused(&[("telemetry.interval_s", "1e20")], "telemetry.interval_s");
    assert!(load_test_config(&[("telemetry.interval_s", "86400")]).is_ok());
}

#[test]
fn shutdown_handback_of_4e9_periods_is_refused() {
    refused(
        &[("loop.shutdown_handback_periods", "4000000000")],
        "loop.shutdown_handback_periods",
    );
    // Within the period bound but longer than 5 s of hand-back: refused too.
    let e = refused(
        &[
            ("loop.period_ms", "100"),
            ("outputs.status.interval_ms", "100"),
            ("loop.shutdown_handback_periods", "60"),
        ],
        "loop.shutdown_handback_periods",
    );
    assert!(e.contains("5000 ms"), "{e}");
    refused(
        &[("loop.shutdown_handback_periods", "0")],
        "loop.shutdown_handback_periods",
    );
}

#[test]
fn status_interval_of_1e300_is_refused() {
    refused(
        &[("outputs.status.interval_ms", "1e300")],
        "outputs.status.interval_ms",
    );
    refused(
        &[("outputs.status.interval_ms", "0.5")],
        "outputs.status.interval_ms",
    );
}

#[test]
fn cycle_ms_of_zero_or_below_is_refused() {
    for v in ["0", "-10", "1e300", "NaN"] {
        refused(
            &[("inputs.driver.pressure.cycle_ms", v)],
            "inputs.driver.pressure.cycle_ms",
        );
    }
    assert!(load_test_config(&[("inputs.driver.pressure.cycle_ms", "20")]).is_ok());
}

#[test]
fn driver_pressure_on_a_crc_or_counter_signal_is_refused() {
    let e = refused(
        &[("inputs.driver.pressure.signal", "DRV_BRAKE_CRC")],
        "inputs.driver.pressure.signal",
    );
    assert!(e.contains("CRC"), "{e}");
    refused(
        &[("inputs.driver.pressure.signal", "DRV_BRAKE_ALIVE")],
        "inputs.driver.pressure.signal",
    );
    refused(
        &[("inputs.wheel_speed.fl.signal", "WHL_SPD_ALIVE")],
        "inputs.wheel_speed.fl.signal",
    );
    refused(
        &[("inputs.reference_speed.signal", "VEH_MOTION_CRC")],
        "inputs.reference_speed.signal",
    );
}

#[test]
fn driver_pressure_on_absds_own_command_is_refused() {
    let e = refused(
        &[
            ("inputs.driver.pressure.message", "BRAKE_PRESSURE_CMD"),
            ("inputs.driver.pressure.signal", "CMD_P_FL"),
            ("inputs.driver.pressure.cycle_ms", "1"),
        ],
        "inputs.driver.pressure.message",
    );
    assert!(e.contains("absd sends"), "{e}");
    refused(
        &[
            ("inputs.reference_speed.message", "ABS_STATUS"),
            ("inputs.reference_speed.signal", "SLIP_FL"),
        ],
        "inputs.reference_speed.message",
    );
}

#[test]
fn iface_as_a_path_with_nul_or_an_integer_is_refused() {
    for v in [
        "../x",
        "a\u{0}b",
        ".",
        "can 0",
        "vcan0/../x",
        "0123456789abcdef",
    ] {
        refused(&[("can.iface", v)], "can.iface");
    }
    // The integer 0 in the file (the environment types "0" as an integer too).
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(test_toml())
        .unwrap()
        .replace("iface = \"vcan0\"", "iface = 0");
    let p = dir.path().join("c.toml");
    std::fs::write(&p, text).unwrap();
    let e = load_config::<&str>(&p, &[]).unwrap_err().to_string();
    assert!(e.contains("can.iface") && e.contains("string"), "{e}");
    assert!(load_test_config(&[("can.iface", "can-1.x_2")]).is_ok());
}

#[test]
fn config_reads_refuse_devices_fifos_and_big_files() {
    for dev in ["/dev/zero", "/dev/urandom", "/"] {
        let e = config::load(Path::new(dev), EnvSource::None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a regular file"), "{dev}: {e}");
    }
    let dir = tempfile::tempdir().unwrap();
    let big = dir.path().join("big.toml");
    let mut f = std::fs::File::create(&big).unwrap();
    let line = format!("# {}\n", "x".repeat(1000));
    for _ in 0..1100 {
        f.write_all(line.as_bytes()).unwrap();
    }
    drop(f);
    let e = config::load(&big, EnvSource::None).unwrap_err().to_string();
    assert!(e.contains("larger than the limit of 1048576 bytes"), "{e}");
}

#[test]
fn dbc_reads_refuse_devices() {
    let e = refused(&[("dbc.path", "/dev/zero")], "dbc.path");
    assert!(e.contains("not a regular file"), "{e}");
}

#[test]
fn missing_dbc_extra_is_reported_as_dbc_extra() {
    let e = refused(&[("dbc.extra", "/nonexistent/vehicle.dbc")], "dbc.extra[0]");
    assert!(!e.contains("dbc.path"), "{e}");
}

#[test]
fn type_error_inside_controller_names_the_key() {
    let e = refused(&[("controller.k1", "fast")], "controller.k1");
    assert!(e.contains("fast"), "{e}");
    refused(
        &[("controller.actuator_aware", "maybe")],
        "controller.actuator_aware",
    );
    // A range error names the key too.
    refused(&[("controller.k1", "-3")], "controller.k1");
}

#[test]
fn symlinked_config_does_not_echo_the_target() {
    let dir = tempfile::tempdir().unwrap();
    let secret = dir.path().join("secret");
    std::fs::write(&secret, "root:$6$s3cr3t-hash:19000:0:99999:7:::\n").unwrap();
    let link = dir.path().join("absd.toml");
    std::os::unix::fs::symlink(&secret, &link).unwrap();
    let e = config::load(&link, EnvSource::None)
        .unwrap_err()
        .to_string();
    assert!(!e.contains("s3cr3t"), "{e}");
    assert!(e.contains("line 1"), "{e}");
    // The same through the binary.
    let out = absd(&["check-config", "--config", link.to_str().unwrap()], "");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(78), "{err}");
    assert!(!err.contains("s3cr3t"), "{err}");
}

fn sim_file(dir: &Path, name: &str, text: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn sim_period_of_1e9_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let text =
        std::fs::read_to_string(root().join("tests/scenarios/sim/paper-cobble-wet.toml")).unwrap();
    assert!(
        text.contains("period_s = 0.001"),
        "the scenario sets period_s"
    );
    let p = sim_file(
        dir.path(),
        "s.toml",
        text.replace("period_s = 0.001", "period_s = 1e-9")
            .as_bytes(),
    );
    let t = std::time::Instant::now();
    let out = absd(&["sim", p.to_str().unwrap()], "");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(65), "{err}");
    assert!(err.contains("period_s"), "{err}");
    assert!(t.elapsed().as_secs() < 10, "refused, not run");
}

#[test]
fn non_utf8_scenario_exits_65_missing_one_66() {
    let dir = tempfile::tempdir().unwrap();
    let p = sim_file(dir.path(), "bad.toml", &[0xFF, 0xFE, b'\n']);
    let out = absd(&["sim", p.to_str().unwrap()], "");
    assert_eq!(out.status.code(), Some(65), "{out:?}");
    let out = absd(&["sim", "/nonexistent/s.toml"], "");
    assert_eq!(out.status.code(), Some(66), "{out:?}");
}

#[test]
fn every_numeric_key_is_bounded_documented_and_refused_outside() {
    let base = load_test_config(&[]).unwrap();
    let doc = std::fs::read_to_string(root().join("systemd/absd.toml")).unwrap();
    let bounds = base.config.numeric_bounds();
    assert!(bounds.len() > 40, "{} keys", bounds.len());
    for (key, value, lo, hi) in bounds {
        assert!(
            value >= lo && value <= hi,
            "{key}: the test config's {value} is outside {lo}..={hi}"
        );
        let leaf = key.rsplit('.').next().unwrap();
        assert!(
            doc.contains(leaf),
            "{key} is not documented in systemd/absd.toml"
        );
        // Above the maximum (scales: their magnitude) is refused, naming the key.
        let over = if hi > 0.0 { hi * 2.0 + 1.0 } else { 1.0 };
        refused(&[(key.as_str(), &format!("{over}"))], &key);
        if lo > 0.0 && !key.ends_with(".scale") {
            // Integer keys: the config crate rounds a fraction, so go one below.
            let under = if value.fract() == 0.0 && lo >= 1.0 && lo.fract() == 0.0 {
                lo - 1.0
            } else {
                lo / 2.0
            };
            refused(&[(key.as_str(), &format!("{under}"))], &key);
        }
    }
}

/// Publishes `vals` (value index, value) into `slot` of the loop's inputs at `t`,
/// as the receive thread would.
fn publish(snap: &absd::runtime::snapshot::Snapshot, slot: usize, vals: &[(usize, f64)], t: u64) {
    let mut a = [f64::NAN; absd::plan::MAX_VALUES];
    for &(i, x) in vals {
        a[i] = x;
    }
    snap.slots[slot].publish(&a, t);
}

/// A step context with the bus up and nothing else going on.
fn step_context() -> absd::runtime::core::StepContext {
    absd::runtime::core::StepContext {
        bus_up: true,
        ..Default::default()
    }
}

#[test]
fn glitch_after_a_gap_is_never_used() {
    // Timer mode, the step driven directly: WHEEL_SPEEDS every 1 ms at 20 m/s,
    // three frames missing (a 4 ms gap, inside the 5 ms timeout), then one
    // frame with the front-left wheel 8 m/s slow (40 % slip: within the
    // 2500 m/s^2 x 4 ms bound, so the acceleration check alone passes it), then
    // normal frames. Used, the glitch would release the front-left brake.
    use absd::runtime::core::Core;
    use absd::runtime::snapshot::Snapshot;
    let r = load_test_config(&[("loop.trigger", "timer")]).unwrap();
    let mut core = Core::new(&r).unwrap();
    let snap = Snapshot::default();
    let v = 20.0;
    let free = v / 0.31;
    let ctx = step_context();
    let (ws, drv, vm) = (
        r.plan.wheels[0].slot,
        r.plan.driver_pressure,
        r.plan.reference_speed.unwrap(),
    );
    let ax = r.plan.ax.unwrap();
    let pedal = r.plan.pedal.unwrap();
    let mut fl_pressures = vec![];
    for k in 0..60u64 {
        let t = k * 1_000_000;
        if k % 10 == 0 {
            publish(
                &snap,
                drv.slot,
                &[(drv.value, 100.0), (pedal.value, 1.0)],
                t,
            );
            publish(&snap, vm.slot, &[(vm.value, v), (ax.value, -5.0)], t);
        }
        let fl = match k {
            31..=33 => None,        // the gap
            34 => Some(0.6 * free), // the glitch
            _ => Some(free),
        };
        if let Some(fl) = fl {
            let w: Vec<(usize, f64)> = (0..4)
                .map(|i| (r.plan.wheels[i].value, if i == 0 { fl } else { free }))
                .collect();
            publish(&snap, ws, &w, t);
        }
        core.read_inputs(&snap);
        core.step(t, ctx, &mut |_| {});
        fl_pressures.push((k, core.report[0].pressure_bar));
    }
    for (k, p) in fl_pressures {
        assert!(
            p >= 100.0 - 1e-9,
            "step {k}: front-left {p} bar, below the driver's 100: the glitch was used"
        );
    }
}

#[test]
fn a_gap_under_the_timeout_then_a_late_loop_is_not_a_lost_sensor() {
    // Timer mode, 1 kHz WHEEL_SPEEDS, timeout 5 ms. The sender pauses
    // 4.7 ms (19.8 -> 24.5 ms, then 25.5 and 26.0 ms), and the loop runs its
    // 25 ms step late, after all three have been read: the step sees the
    // newest sample, after a gap (a reference only, not used), at a step
    // time 5.2 ms after the last used one. Measured in the QEMU guest: all
    // four wheels timed out there, on traffic that never stopped for 5 ms.
    use absd::runtime::core::Core;
    use absd::runtime::snapshot::Snapshot;
    use absd::runtime::telemetry::{Event, InputId};
    use absd::supervisor::{FaultReason, Transition};
    const MS: u64 = 1_000_000;
    let r = load_test_config(&[("loop.trigger", "timer")]).unwrap();
    let mut core = Core::new(&r).unwrap();
    let snap = Snapshot::default();
    let free = 20.0 / 0.31;
    let ctx = step_context();
    let (drv, pedal, vm, ax) = (
        r.plan.driver_pressure,
        r.plan.pedal.unwrap(),
        r.plan.reference_speed.unwrap(),
        r.plan.ax.unwrap(),
    );
    let w: Vec<(usize, f64)> = (0..4).map(|i| (r.plan.wheels[i].value, free)).collect();
    let wheels = |t: u64| {
        publish(&snap, r.plan.wheels[0].slot, &w, t);
        snap.advance_horizon(t);
    };
    let mut faults = vec![];
    for k in 1..40u64 {
        let t = k * MS;
        if k % 10 == 0 {
            publish(
                &snap,
                drv.slot,
                &[(drv.value, 100.0), (pedal.value, 1.0)],
                t,
            );
            publish(&snap, vm.slot, &[(vm.value, 20.0), (ax.value, -5.0)], t);
        }
        match k {
            1..=19 => wheels(t),
            20..=24 => {
                if k == 20 {
                    wheels(19 * MS + 800_000);
                }
            }
            25 => {
                for at in [24_500_000, 25_500_000, 26_000_000] {
                    wheels(at);
                }
            }
            _ => wheels(t + MS),
        }
        core.read_inputs(&snap);
        core.step(t, ctx, &mut |e| {
            if let Event::Input {
                input: InputId::Wheel(wh),
                transition: Transition::Fault(FaultReason::Timeout),
                at_step,
                ..
            } = e
            {
                faults.push((wh, at_step));
            }
        });
    }
    assert!(
        faults.is_empty(),
        "wheel timeouts (wheel, step): {faults:?}"
    );
    assert!(core.report.iter().all(|w| w.usable));
}

#[test]
fn samples_count_as_held_where_the_message_is_slower_than_the_loop_or_repeats_a_turning_wheel() {
    // Timer mode at 1 ms. With abs.dbc's 1 ms WHEEL_SPEEDS cycle a step
    // without a frame is clock jitter: the last value stands as a sample
    // (held = false). With `cycle_ms = 10` (a 100 Hz car) the 9 steps between
    // frames are held (the law predicts the slip between samples). At the
    // 1 ms cycle, a frame that repeats a turning wheel's value exactly (a
    // tone ring between edges) is held too; a standing wheel's 0 is not.
    use absd::runtime::core::Core;
    use absd::runtime::snapshot::Snapshot;
    let run =
        |overrides: &[(&str, &str)], every: u64, speed: &dyn Fn(u64) -> f64| -> Vec<[bool; 4]> {
            let r = load_test_config(overrides).unwrap();
            let mut core = Core::new(&r).unwrap();
            let snap = Snapshot::default();
            let put = |slot: usize, vals: &[(usize, f64)], t: u64| publish(&snap, slot, vals, t);
            let ctx = step_context();
            let (drv, pedal, vm, ax) = (
                r.plan.driver_pressure,
                r.plan.pedal.unwrap(),
                r.plan.reference_speed.unwrap(),
                r.plan.ax.unwrap(),
            );
            let mut held = vec![];
            for k in 0..60u64 {
                let t = k * 1_000_000;
                if k % 10 == 0 {
                    put(drv.slot, &[(drv.value, 100.0), (pedal.value, 1.0)], t);
                    put(vm.slot, &[(vm.value, 20.0), (ax.value, -5.0)], t);
                }
                if k % every == 0 {
                    let w: Vec<(usize, f64)> =
                        (0..4).map(|i| (r.plan.wheels[i].value, speed(k))).collect();
                    put(r.plan.wheels[0].slot, &w, t);
                }
                core.read_inputs(&snap);
                core.step(t, ctx, &mut |_| {});
                held.push(core.wheels_held());
            }
            held
        };
    let free = 20.0 / 0.31;
    let slowing = |k: u64| free - 0.01 * k as f64;
    // 1 ms cycle, a frame only every 2nd step (jitter, and within the timeout).
    let fast = run(&[("loop.trigger", "timer")], 2, &slowing);
    assert!(fast.iter().all(|h| *h == [false; 4]), "{fast:?}");
    // A frame every step, the value new at every 4th (a tone ring's edges):
    // every frame a sample, unless the wheels are marked held_on_repeat.
    let edges = |k: u64| slowing(k / 4 * 4);
    let plain = run(&[("loop.trigger", "timer")], 1, &edges);
    assert!(plain.iter().all(|h| *h == [false; 4]), "{plain:?}");
    // Timer mode, and `key = value` on each wheel-speed input.
    let timer_with = |key: &str, value: &'static str| -> Vec<(String, &'static str)> {
        let mut o = vec![("loop.trigger".to_string(), "timer")];
        o.extend(
            ["fl", "fr", "rl", "rr"].map(|w| (format!("inputs.wheel_speed.{w}.{key}"), value)),
        );
        o
    };
    let ring_keys = timer_with("held_on_repeat", "true");
    let ring_keys: Vec<(&str, &str)> = ring_keys.iter().map(|(k, v)| (k.as_str(), *v)).collect();
    let ring = run(&ring_keys, 1, &edges);
    for (k, h) in ring.iter().enumerate().skip(10) {
        assert_eq!(*h, [k % 4 != 0; 4], "step {k}: {ring:?}");
    }
    // A standing wheel repeats 0: a sample every step, marked or not.
    let stand = run(&ring_keys, 1, &|_| 0.0);
    assert!(stand.iter().all(|h| *h == [false; 4]), "{stand:?}");
    let slow = timer_with("cycle_ms", "10");
    let slow: Vec<(&str, &str)> = slow.iter().map(|(k, v)| (k.as_str(), *v)).collect();
    let slow = run(&slow, 10, &slowing);
    for (k, h) in slow.iter().enumerate().skip(10) {
        let want = k % 10 != 0;
        assert_eq!(*h, [want; 4], "step {k}: {slow:?}");
    }
}
