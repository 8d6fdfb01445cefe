//! Bad captures never panic: property tests of the capture readers and of everything that runs
//! on what they return (the replay's stepper, the report, the monitor model), on captures
//! mangled at random from a valid one: bytes flipped, lines cut, swapped, duplicated, junk and
//! unknown identifiers inserted. Every rejection names a line that exists.

use crate::support::test_config;
use absd::capture::{self, CaptureError, Format};
use absd::monitor::Model;
use absd::runtime::offline::FrameStepper;
use proptest::prelude::*;

/// The first 400 lines of the recorded e2e capture.
fn valid_lines() -> Vec<String> {
    let p = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/wet_cobblestone-lockstep.log"
    );
    std::fs::read_to_string(p)
        .unwrap()
        .lines()
        .take(400)
        .map(String::from)
        .collect()
}

#[derive(Clone, Debug)]
enum Edit {
    FlipByte { line: usize, pos: usize, byte: u8 },
    Cut { line: usize, at: usize },
    Swap(usize, usize),
    Duplicate(usize),
    Insert { line: usize, text: String },
}

fn edit() -> impl Strategy<Value = Edit> {
    let junk = prop_oneof![
        Just("(1797319381.5) vcan0 123#0102".to_string()),
        Just("(1797319381.5) vcan0 18DAF110#0102030405060708".to_string()),
        Just("(1797319381.5) vcan0 0A0#R".to_string()),
        Just("(1797319381.5) vcan0 20000004#0000000000000000".to_string()),
        Just("vcan0 0A0#0102".to_string()),
        Just("(0.0) vcan0 0A0#0102".to_string()),
        Just("   0.1 1 0A0 Rx d 8 01".to_string()),
        "[ -~]{0,40}",
    ];
    prop_oneof![
        (0usize..400, 0usize..48, any::<u8>()).prop_map(|(line, pos, byte)| Edit::FlipByte {
            line,
            pos,
            byte
        }),
        (0usize..400, 0usize..48).prop_map(|(line, at)| Edit::Cut { line, at }),
        (0usize..400, 0usize..400).prop_map(|(a, b)| Edit::Swap(a, b)),
        (0usize..400).prop_map(Edit::Duplicate),
        (0usize..400, junk).prop_map(|(line, text)| Edit::Insert { line, text }),
    ]
}

fn apply(lines: &mut Vec<Vec<u8>>, e: &Edit) {
    let n = lines.len();
    match e {
        Edit::FlipByte { line, pos, byte } => {
            let l = &mut lines[line % n];
            if !l.is_empty() {
                let p = pos % l.len();
                l[p] = *byte;
            }
        }
        Edit::Cut { line, at } => {
            let l = &mut lines[line % n];
            let k = at % (l.len() + 1);
            l.truncate(k);
        }
        Edit::Swap(a, b) => lines.swap(a % n, b % n),
        Edit::Duplicate(a) => {
            let l = lines[a % n].clone();
            lines.insert(a % n, l);
        }
        Edit::Insert { line, text } => lines.insert(line % (n + 1), text.clone().into_bytes()),
    }
}

fn line_of(e: &CaptureError) -> Option<u64> {
    match e {
        CaptureError::Line { line, .. }
        | CaptureError::OutOfOrder { line, .. }
        | CaptureError::MixedTimestamps { line, .. } => Some(*line),
        _ => None,
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    #[test]
    fn mangled_captures_never_panic(edits in proptest::collection::vec(edit(), 1..6),
                                    asc in any::<bool>()) {
        let r = test_config(&[]);
        let mut lines: Vec<Vec<u8>> = valid_lines().into_iter().map(String::into_bytes).collect();
        for e in &edits {
            apply(&mut lines, e);
        }
        let bytes = lines.join(&b'\n');
        let n_lines = bytes.split(|&b| b == b'\n').count() as u64;
        let fmt = if asc { Some(Format::Asc) } else { None };
        match capture::parse_bytes(&bytes, "mangled.log", fmt) {
            Err(e) => {
                let msg = e.to_string();
                prop_assert!(msg.starts_with("mangled.log"), "{msg}");
                if let Some(l) = line_of(&e) {
                    prop_assert!(l >= 1 && l <= n_lines, "line {l} of {n_lines}: {msg}");
                    prop_assert!(msg.contains(&format!("line {l}")), "{msg}");
                }
            }
            Ok(cap) => {
                // Whatever parses runs through the daemon's step, the report and the monitor.
                let mut st = FrameStepper::new(&r).unwrap();
                let mut model = Model::new(&r, "mangled");
                for c in &cap.frames {
                    let _ = st.feed(&c.frame, 0, &mut |_| {});
                    model.feed(c.t.unwrap_or(0.0), &c.frame);
                }
                let v = model.view();
                prop_assert_eq!(v.wheels.len(), 4);
                prop_assert!(!absd::monitor::ui::to_text(&v, 100).is_empty());
                if !cap.frames.is_empty() {
                    if let Ok(d) = absd::report::collect(&r, &cap, "m", "c") {
                        let html = absd::report::render(&d).unwrap();
                        prop_assert_eq!(html.matches("<svg").count(), 5);
                    }
                }
            }
        }
    }

    #[test]
    fn random_text_never_panics(text in "\\PC{0,300}", asc in any::<bool>()) {
        let fmt = if asc { Some(Format::Asc) } else { Some(Format::Candump) };
        let n_lines = text.split('\n').count() as u64;
        if let Err(e) = capture::parse_text(&text, "t", fmt) {
            if let Some(l) = line_of(&e) {
                prop_assert!(l >= 1 && l <= n_lines);
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// The command line on mangled captures, in both trigger modes (timer mode reconstructs its
    /// deadlines from whatever absd frames survive): an answer, never a panic.
    #[test]
    fn replay_command_on_mangled_captures(edits in proptest::collection::vec(edit(), 1..4),
                                          timer in any::<bool>()) {
        let mut lines: Vec<Vec<u8>> = valid_lines().into_iter().map(String::into_bytes).collect();
        for e in &edits {
            apply(&mut lines, e);
        }
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.log");
        std::fs::write(&p, lines.join(&b'\n')).unwrap();
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_absd"))
            .args(["replay", "--config", "tests/e2e/absd-test.toml", "--compare"])
            .arg(&p)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .env("ABSD__LOOP__TRIGGER", if timer { "timer" } else { "frame" })
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        prop_assert!(!err.contains("panicked"), "{err}");
        let code = o.status.code();
        prop_assert!(matches!(code, Some(0) | Some(1) | Some(65)), "{code:?}: {err}");
        if code == Some(65) {
            prop_assert!(err.contains("line ") || err.contains("no command or status"), "{err}");
        }
    }
}
