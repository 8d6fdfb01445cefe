//! `absd lockstep` as a simulator drives it: frame-triggered steps with a
//! frame-mode config, tick-driven steps with a timer-mode config (a car that
//! sends its wheel speeds at 100 Hz against the 1 kHz loop), and the errors
//! of a switch that would do nothing.

use crate::support;

use absd::candump::format_log_line;
use std::io::Write;
use std::process::{Command, Stdio};
use support::*;

/// The e2e test config with `trigger`, written where absd can read it.
fn config_file(dir: &tempfile::TempDir, trigger: &str) -> std::path::PathBuf {
    let text = std::fs::read_to_string(test_toml()).unwrap();
    let dbc = root().join("dbc/abs.dbc");
    let text = text
        .replace(
            "path = \"dbc/abs.dbc\"",
            &format!("path = \"{}\"", dbc.display()),
        )
        .replace("trigger = \"frame\"", &format!("trigger = \"{trigger}\""));
    assert!(text.contains(&format!("trigger = \"{trigger}\"")));
    let p = dir.path().join("absd.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn lockstep(config: &std::path::Path, input: &str) -> (i32, String, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_absd"))
        .args(["lockstep", "--config"])
        .arg(config)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // From a thread: absd answers as it reads, and with both pipes full a
    // writer that writes everything before it reads would deadlock.
    let mut stdin = child.stdin.take().unwrap();
    let input = input.to_string();
    let writer = std::thread::spawn(move || stdin.write_all(input.as_bytes()));
    let out = child.wait_with_output().unwrap();
    writer.join().unwrap().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// `steps` ms of a car at 20 m/s, the driver at 50 bar: VEHICLE_MOTION and
/// DRIVER_BRAKE every 10 ms, WHEEL_SPEEDS every `ws_every` ms, each step's
/// frames followed by a tick line when `ticks`.
fn drive(steps: u64, ws_every: u64, ticks: bool) -> String {
    let (mut s, mut ws, mut slow) = (String::new(), 0u8, 0u8);
    for k in 0..steps {
        let t = k as f64 * 1e-3;
        if k % 10 == 0 {
            for f in [
                vehicle_motion(20.0, -2.0, slow),
                driver_brake(50.0, true, slow),
            ] {
                s += &format_log_line(t, "vcan0", &f);
                s.push('\n');
            }
            slow = (slow + 1) & 15;
        }
        if k % ws_every == 0 {
            s += &format_log_line(t, "vcan0", &wheel_speeds([Some(20.0 / 0.31); 4], ws));
            s.push('\n');
            ws = (ws + 1) & 15;
        }
        if ticks {
            s += &format!("tick {t:.6}\n");
        }
    }
    s
}

#[test]
fn timer_config_steps_on_every_tick_with_wheel_speeds_at_100_hz() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config_file(&dir, "timer");
    let (rc, out, err) = lockstep(&cfg, &drive(200, 10, true));
    assert_eq!(rc, 0, "{err}");
    let lines: Vec<&str> = out.lines().collect();
    let tocks: Vec<&str> = lines
        .iter()
        .copied()
        .filter(|l| l.starts_with("tock "))
        .collect();
    assert_eq!(tocks.len(), 200, "one tock per tick");
    for (k, t) in tocks.iter().enumerate() {
        assert_eq!(*t, format!("tock {:.6}", k as f64 * 1e-3));
    }
    // Between two tocks: that step's command (once the driver is known) and,
    // every 10 ms, its status pages, stamped with the tick's time.
    let mut step = 0;
    let mut commands_per_step = vec![0; 200];
    for l in &lines {
        if l.starts_with("tock ") {
            step += 1;
        } else if l.contains(" 100#") {
            let t: f64 = l[1..l.find(')').unwrap()].parse().unwrap();
            assert!((t - step as f64 * 1e-3).abs() < 1e-9, "{l} in step {step}");
            commands_per_step[step] += 1;
        }
    }
    assert!(commands_per_step.iter().all(|&n| n <= 1));
    assert_eq!(
        commands_per_step.iter().sum::<i32>(),
        200,
        "a command at every 1 ms tick, also between the 100 Hz wheel-speed frames"
    );
    assert!(err.contains("200 steps"), "{err}");
}

#[test]
fn a_tick_with_a_frame_config_is_an_error_and_a_timer_config_without_ticks_too() {
    let dir = tempfile::tempdir().unwrap();
    let frame = config_file(&dir, "frame");
    let (rc, out, err) = lockstep(&frame, &drive(20, 1, true));
    assert_eq!(rc, 0, "{err}");
    assert_eq!(out.lines().filter(|l| l.starts_with("tock")).count(), 0);
    assert_eq!(
        err.matches("a tick line, but the config's [loop] trigger is \"frame\"")
            .count(),
        20,
        "{err}"
    );
    // Frame mode still stepped on each WHEEL_SPEEDS frame.
    assert_eq!(out.lines().filter(|l| l.contains(" 100#")).count(), 20);
    let dir2 = tempfile::tempdir().unwrap();
    let timer = config_file(&dir2, "timer");
    let (rc, out, err) = lockstep(&timer, &drive(20, 1, false));
    assert_eq!(rc, 65, "{err}");
    assert!(out.is_empty());
    assert!(err.contains("no tick lines: no step ran"), "{err}");
    let (_, _, err) = lockstep(&timer, "tick x\ntick -1\n");
    assert!(
        err.contains("line 1: malformed tick line: bad time 'x'"),
        "{err}"
    );
    assert!(err.contains("line 2: malformed tick line"), "{err}");
}
