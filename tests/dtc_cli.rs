//! `absd dtc` as a workshop runs it after the drive: the fault memory that
//! `diag::store` wrote, printed with its status bits, occurrences and freeze
//! frame; an empty or missing memory said so; a bad file refused and left
//! where it is (read-only). `absd monitor` shows the confirmed DTCs of the
//! same file.

use crate::support::absd;
use absd::diag::dtc::{code_text, Dtc, Fault, Input, InputFault};
use absd::diag::memory::{FaultMemory, FreezeFrame, LiveValues, TestResult};
use absd::diag::store::{Store, FILE_NAME};

fn run(dir: &std::path::Path, extra: &[&str]) -> (Option<i32>, String, String) {
    let mut args = vec!["dtc", "--state-dir", dir.to_str().unwrap()];
    args.extend_from_slice(extra);
    let out = absd(&args, "");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn the_stored_memory_is_printed_with_status_occurrences_and_freeze_frame() {
    let dir = tempfile::tempdir().unwrap();
    let lost = Dtc::of(Fault::Input(Input::wheel(0).unwrap(), InputFault::Lost)).unwrap();
    let mut m = FaultMemory::new();
    m.start_operation_cycle();
    let live = LiveValues {
        v_ref_mps: 20.0,
        wheel_mps: [14.0, 20.0, 20.0, 20.0],
        slip: [0.3, 0.0, 0.0, 0.0],
        mu_hat: [0.8, f64::NAN, f64::NAN, f64::NAN],
        command_bar: [40.0, 100.0, 100.0, 100.0],
        driver_bar: 100.0,
        mode: 1,
    };
    // Three failed reports confirm it (diag::memory::CONFIRM_FAILED_REPORTS); the
    // freeze frame is the first one's.
    for k in 0..3 {
        let mut l = live;
        l.v_ref_mps += f64::from(k);
        m.report(
            lost,
            TestResult::Failed,
            &FreezeFrame::capture(&l),
            1_000 + k as u64,
        );
    }
    Store::new(dir.path()).save(&m).unwrap();
    let (code, out, err) = run(dir.path(), &[]);
    assert_eq!(code, Some(0), "{err}");
    println!("{out}"); // docs/diagnostics.md shows this output
    let head = format!(
        "{} (0x{:06X}) {}",
        code_text(lost.number()),
        lost.number(),
        lost.name()
    );
    assert!(out.contains(&head), "{out}");
    assert!(
        out.contains("confirmedDTC") && out.contains("testFailed,"),
        "{out}"
    );
    assert!(out.contains("occurrences 1, first in cycle 1"), "{out}");
    assert!(
        out.contains("v_ref 20.000 m/s"),
        "the first failure's freeze frame: {out}"
    );
    assert!(
        out.contains("mu [0.800, ?, ?, ?]"),
        "unknown values as ?: {out}"
    );
    assert_eq!(
        out.lines().filter(|l| l.contains("(0x")).count(),
        1,
        "{out}"
    );
    // --all lists every DTC the memory supports, each once.
    let (_, all, _) = run(dir.path(), &["--all"]);
    assert_eq!(
        all.lines().filter(|l| l.contains("(0x")).count(),
        m.supported().count()
    );
}

#[test]
fn no_memory_is_an_empty_one_and_a_bad_file_is_refused_and_kept() {
    let dir = tempfile::tempdir().unwrap();
    let (code, out, _) = run(dir.path(), &[]);
    assert_eq!(
        (code, out.as_str()),
        (Some(0), "operation cycle 0\nno DTC stored\n")
    );
    let path = dir.path().join(FILE_NAME);
    std::fs::write(&path, b"absd-fault-memory 1 5 0\n{}\n").unwrap();
    let (code, _, err) = run(dir.path(), &[]);
    assert_eq!(code, Some(65), "{err}");
    assert!(err.contains("not a fault memory absd can read"), "{err}");
    assert_eq!(
        std::fs::read(&path).unwrap(),
        b"absd-fault-memory 1 5 0\n{}\n"
    );
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        1,
        "nothing moved or added"
    );
}

/// `absd monitor --state-dir`: the view's fault-memory line lists the
/// confirmed DTCs of the stored memory (a pending one is not listed), says
/// "none" for an empty directory, and names the error for a bad file.
#[test]
fn the_monitor_shows_the_confirmed_dtcs() {
    let capture = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/wet_cobblestone-lockstep.log"
    );
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/e2e/absd-test.toml");
    let monitor = |dir: &std::path::Path| {
        let out = absd(
            &[
                "monitor",
                "--config",
                config,
                "--capture",
                capture,
                "--at",
                "1",
                "--width",
                "200",
                "--state-dir",
                dir.to_str().unwrap(),
            ],
            "",
        );
        assert_eq!(out.status.code(), Some(0), "{out:?}");
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        // The fault-memory line and the DTC lines under it.
        let lines: Vec<&str> = text
            .lines()
            .skip_while(|l| !l.contains("fault memory ("))
            .take_while(|l| l.contains("fault memory (") || l.contains("│  "))
            .collect();
        assert!(!lines.is_empty(), "no fault-memory line in\n{text}");
        lines.join("\n")
    };
    let dir = tempfile::tempdir().unwrap();
    assert!(
        monitor(dir.path()).contains("confirmed DTCs: none"),
        "{}",
        monitor(dir.path())
    );
    let lost = Dtc::of(Fault::Input(Input::wheel(0).unwrap(), InputFault::Lost)).unwrap();
    let pending = Dtc::of(Fault::Input(Input::wheel(1).unwrap(), InputFault::Lost)).unwrap();
    let mut m = FaultMemory::new();
    m.start_operation_cycle();
    let ff = FreezeFrame::capture(&LiveValues {
        v_ref_mps: 20.0,
        wheel_mps: [14.0, 20.0, 20.0, 20.0],
        slip: [0.3, 0.0, 0.0, 0.0],
        mu_hat: [0.8; 4],
        command_bar: [40.0; 4],
        driver_bar: 100.0,
        mode: 1,
    });
    for k in 0..3 {
        m.report(lost, TestResult::Failed, &ff, k);
    }
    m.report(pending, TestResult::Failed, &ff, 5);
    Store::new(dir.path()).save(&m).unwrap();
    let line = monitor(dir.path());
    assert!(line.contains("confirmed DTCs: 1 "), "{line}");
    assert!(line.contains(&code_text(lost.number())), "{line}");
    assert!(line.contains(lost.name()), "{line}");
    assert!(
        !line.contains(&code_text(pending.number())),
        "pending, not confirmed: {line}"
    );
    let missing = dir.path().join("no-such-dir");
    assert!(
        monitor(&missing).contains("not read: no such directory"),
        "{}",
        monitor(&missing)
    );
    std::fs::write(dir.path().join(FILE_NAME), b"not a memory\n").unwrap();
    let line = monitor(dir.path());
    assert!(
        line.contains("not read") && line.contains("not a fault memory absd can read"),
        "{line}"
    );
}
