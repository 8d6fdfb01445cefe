//! `absd replay` end to end on the host: a capture of the live daemon (frame trigger, memory
//! bus) written as candump -L and as Vector ASC, replayed by the binary with --compare; tampered,
//! what-if and broken captures.
//!
//! The bit-identity on a capture of a real vcan0 run is tests/e2e/test_replay.py; this test
//! proves the same property on the host, through the whole command line (parsing, stamping,
//! comparison), against the daemon's own threads.

use crate::support::*;

use absd::candump::format_log_line;
use absd::frame::{make_id, Frame};

use embedded_can::Frame as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const R: f64 = 0.31;
const STEPS: u64 = 1500;

fn absd(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_absd"))
        .args(args)
        .current_dir(root())
        .env_remove("ABSD__LOOP__TRIGGER")
        .output()
        .expect("absd runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// (line of the frame in the capture, frame, time, recorded output?) of a live run: a stop from
/// 20 m/s with the front wheels at 30 % slip, FL's sensor lost for steps 400..430, a corrupted
/// VEHICLE_MOTION at step 700, and another ECU's frame 0x123 every 50 steps.
fn live_run() -> Vec<(f64, Frame)> {
    let r = frame_config();
    let mut h = Harness::start(&r);
    let mut out = Vec::new();
    let other = Frame::data_frame(make_id(0x123, false).unwrap(), &[1, 2, 3]).unwrap();
    let (mut vm, mut db) = (0u8, 0u8);
    for k in 0..STEPS {
        let t = 1000.0 + k as f64 * 1e-3;
        let v = (20.0 - 8.0 * k as f64 * 1e-3).max(0.0);
        let mut inputs = Vec::new();
        if k % 10 == 0 {
            let f = vehicle_motion(v, -8.0, vm);
            vm = (vm + 1) & 15;
            inputs.push(if k == 700 { corrupt(f, 5) } else { f });
            let bar = (k as f64 / 200.0).min(1.0) * 120.0;
            inputs.push(driver_brake(bar, bar > 0.0, db));
            db = (db + 1) & 15;
        }
        if k % 50 == 25 {
            inputs.push(other);
        }
        let slip = [0.3, 0.3, 0.1, 0.1];
        let omega = std::array::from_fn(|i| {
            (!(i == 0 && (400..430).contains(&k))).then(|| v * (1.0 - slip[i]) / R)
        });
        inputs.push(wheel_speeds(omega, h.next_ws_counter()));
        for (i, f) in inputs.iter().enumerate() {
            h.port.send(*f);
            out.push((t + i as f64 * 1e-5, *f));
        }
        h.wait_steps(k + 1);
        for (i, f) in h.port.drain().into_iter().enumerate() {
            out.push((t + 2e-4 + i as f64 * 1e-5, f));
        }
    }
    out
}

fn write_candump(path: &Path, frames: &[(f64, Frame)]) {
    let text: String = frames
        .iter()
        .map(|(t, f)| format_log_line(*t, "vcan0", f) + "\n")
        .collect();
    std::fs::write(path, text).unwrap();
}

/// The same frames as python-can's ASCWriter writes them.
fn write_asc(path: &Path, frames: &[(f64, Frame)]) {
    let mut s = String::from(
        "date Tue Dec 15 07:00:00.000 am 2026\nbase hex  timestamps absolute\n\
         internal events logged\n// version 9.0.0\n\
         Begin Triggerblock Tue Dec 15 07:00:00.000 am 2026\n   0.000000 Start of measurement\n",
    );
    let t0 = frames[0].0;
    for (t, f) in frames {
        let dir = if matches!(f.raw_id(), 0x100 | 0x110) {
            "Tx"
        } else {
            "Rx"
        };
        let data: Vec<String> = f.data().iter().map(|b| format!("{b:02X}")).collect();
        s += &format!(
            "{:>11.6} 1  {:<15} {dir:<4} d {:x} {}\n",
            t - t0,
            format!("{:X}", f.raw_id()),
            f.data().len(),
            data.join(" ")
        );
    }
    s += "End TriggerBlock\n";
    std::fs::write(path, s).unwrap();
}

struct Fixture {
    _dir: tempfile::TempDir,
    log: PathBuf,
    asc: PathBuf,
    frames: Vec<(f64, Frame)>,
}

fn fixture() -> &'static Fixture {
    static F: std::sync::OnceLock<Fixture> = std::sync::OnceLock::new();
    F.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let frames = live_run();
        let log = dir.path().join("run.log");
        let asc = dir.path().join("run.asc");
        write_candump(&log, &frames);
        write_asc(&asc, &frames);
        Fixture {
            _dir: dir,
            log,
            asc,
            frames,
        }
    })
}

const CONFIG: &str = "tests/e2e/absd-test.toml";

/// The figures of `replay: compared N frames (C commands, S status) ...: D differ`.
fn summary(err: &str) -> (usize, usize, usize, usize) {
    let l = err
        .lines()
        .find(|l| l.starts_with("replay: compared "))
        .unwrap_or_else(|| panic!("no summary in:\n{err}"));
    let nums: Vec<usize> = l
        .split(|c: char| !c.is_ascii_digit())
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().unwrap())
        .collect();
    (nums[0], nums[1], nums[2], nums[3])
}

#[test]
fn replay_of_the_live_daemon_is_bit_identical() {
    let fx = fixture();
    let sent_cmd = fx.frames.iter().filter(|f| f.1.raw_id() == 0x100).count();
    let sent_status = fx.frames.iter().filter(|f| f.1.raw_id() == 0x110).count();
    assert!(sent_cmd > 1000 && sent_status > 300);
    let o = absd(&[
        "replay",
        "--config",
        CONFIG,
        "--compare",
        fx.log.to_str().unwrap(),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert_eq!(
        summary(&err),
        (sent_cmd + sent_status, sent_cmd, sent_status, 0),
        "{err}"
    );
    // The other ECU's frames are named, with the line of the first.
    let first_other = fx
        .frames
        .iter()
        .position(|f| f.1.raw_id() == 0x123)
        .unwrap()
        + 1;
    assert!(
        err.contains(&format!("0x123 (line {first_other})")),
        "{err}"
    );
    // The CRC failure is counted as the daemon counts it.
    assert!(err.contains("1 input frames rejected"), "{err}");
    // stdout: the daemon's frames in order, stamped with their trigger frame's time.
    let out = String::from_utf8(o.stdout).unwrap();
    let replayed: Vec<(u32, Vec<u8>)> = out
        .lines()
        .map(|l| {
            let r = absd::candump::parse_line(l).unwrap().unwrap();
            (r.frame.raw_id(), r.frame.data().to_vec())
        })
        .collect();
    let sent: Vec<(u32, Vec<u8>)> = fx
        .frames
        .iter()
        .filter(|f| matches!(f.1.raw_id(), 0x100 | 0x110))
        .map(|f| (f.1.raw_id(), f.1.data().to_vec()))
        .collect();
    assert_eq!(replayed, sent);
    let first_cmd_line = out.lines().next().unwrap();
    let first_ws = fx.frames.iter().find(|f| f.1.raw_id() == 0x0A0).unwrap().0;
    let t = absd::candump::parse_line(first_cmd_line)
        .unwrap()
        .unwrap()
        .t
        .unwrap();
    assert!(
        (t - first_ws).abs() < 1e-6,
        "{first_cmd_line} vs {first_ws}"
    );
}

#[test]
fn asc_capture_replays_the_same() {
    let fx = fixture();
    let a = absd(&[
        "replay",
        "--config",
        CONFIG,
        "--compare",
        fx.log.to_str().unwrap(),
    ]);
    let b = absd(&[
        "replay",
        "--config",
        CONFIG,
        "--compare",
        fx.asc.to_str().unwrap(),
    ]);
    assert_eq!(b.status.code(), Some(0), "{}", stderr(&b));
    assert_eq!(summary(&stderr(&a)), summary(&stderr(&b)));
    let frames = |o: &Output| -> Vec<String> {
        String::from_utf8_lossy(&o.stdout)
            .lines()
            .map(|l| l.split_whitespace().last().unwrap().to_string())
            .collect()
    };
    assert_eq!(frames(&a), frames(&b));
}

#[test]
fn compare_finds_one_changed_command() {
    let fx = fixture();
    let mut frames = fx.frames.clone();
    let k = frames
        .iter()
        .enumerate()
        .filter(|(_, f)| f.1.raw_id() == 0x100)
        .nth(900)
        .unwrap()
        .0;
    let mut data = frames[k].1.data().to_vec();
    data[1] ^= 0x10;
    frames[k].1 = Frame::data_frame(frames[k].1.id(), &data).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("tampered.log");
    write_candump(&p, &frames);
    let o = absd(&[
        "replay",
        "--config",
        CONFIG,
        "--compare",
        p.to_str().unwrap(),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert_eq!(summary(&err).3, 1, "{err}");
    assert!(
        err.contains(&format!("first difference: capture line {}", k + 1)),
        "{err}"
    );
}

#[test]
fn what_if_is_open_loop_and_differs() {
    let fx = fixture();
    let o = absd(&[
        "replay",
        "--config",
        CONFIG,
        "--set",
        "controller.slip_ref=0.35",
        "--compare",
        fx.log.to_str().unwrap(),
    ]);
    let err = stderr(&o);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.starts_with("# open loop: "),
        "{}",
        &out[..200.min(out.len())]
    );
    assert!(err.contains("OPEN LOOP"), "{err}");
    let (_, cmds, _, differ) = summary(&err);
    assert!(differ > 0 && cmds > 1000, "{err}");
    assert_eq!(o.status.code(), Some(1));
    // absd decode reads the open-loop output (the comment line is skipped).
    let mut dec = Command::new(env!("CARGO_BIN_EXE_absd"))
        .args(["decode", "--dbc", "dbc/abs.dbc"])
        .current_dir(root())
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    use std::io::Write;
    // Written from a thread: decode answers line by line, and both pipes
    // fill up (a deadlock) if this thread writes all before it reads.
    let mut stdin = dec.stdin.take().unwrap();
    let input = o.stdout.clone();
    let writer = std::thread::spawn(move || stdin.write_all(&input));
    let d = dec.wait_with_output().unwrap();
    writer.join().unwrap().unwrap();
    assert!(d.status.success() && d.stderr.is_empty(), "{}", stderr(&d));
    assert_eq!(
        String::from_utf8_lossy(&d.stdout).lines().count(),
        out.lines().count() - 1
    );
    // An unknown key is a configuration error naming it.
    let o = absd(&[
        "replay",
        "--config",
        CONFIG,
        "--set",
        "controller.k9=1",
        fx.log.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(78), "{}", stderr(&o));
    assert!(stderr(&o).contains("k9"), "{}", stderr(&o));
}

#[test]
fn bad_captures_name_the_line() {
    let fx = fixture();
    let text = std::fs::read_to_string(&fx.log).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let dir = tempfile::tempdir().unwrap();
    let cases: Vec<(Vec<String>, &str, i32)> = vec![
        (
            // a truncated frame in the middle
            lines
                .iter()
                .enumerate()
                .map(|(i, l)| {
                    if i == 99 {
                        l[..l.len() - 3].to_string()
                    } else {
                        l.to_string()
                    }
                })
                .collect(),
            "line 100: malformed line",
            65,
        ),
        (
            // two lines swapped: time goes backwards
            {
                let mut v: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
                v.swap(200, 210);
                v
            },
            "line 202: timestamp",
            65,
        ),
        (vec![], "no CAN data frames", 65),
        (vec!["garbage".into()], "line 1: malformed line", 65),
    ];
    for (i, (content, want, code)) in cases.into_iter().enumerate() {
        let p = dir.path().join(format!("bad{i}.log"));
        std::fs::write(&p, content.join("\n")).unwrap();
        let o = absd(&[
            "replay",
            "--config",
            CONFIG,
            "--compare",
            p.to_str().unwrap(),
        ]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(code), "case {i}: {err}");
        assert!(err.contains(want), "case {i}: want {want:?} in {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    let o = absd(&["replay", "--config", CONFIG, "/nonexistent/capture.log"]);
    assert_eq!(o.status.code(), Some(66), "{}", stderr(&o));
}
