//! Loading real DBC files: the project matrix and, when the venv is present,
//! every DBC of the opendbc package (the differential test compares values;
//! this checks that absd loads all of them and counts what it cannot decode).

use absd::dbc::Database;
use std::path::{Path, PathBuf};

fn opendbc_files() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut out = Vec::new();
    // The project venv (tests/setup-venv.sh, run by the test command before cargo test).
    for venv in [root.join(".venv")] {
        let Ok(lib) = std::fs::read_dir(venv.join("lib")) else {
            continue;
        };
        for py in lib.flatten() {
            let dir = py.path().join("site-packages/opendbc/dbc");
            if let Ok(rd) = std::fs::read_dir(&dir) {
                for f in rd.flatten() {
                    if f.path().extension().is_some_and(|e| e == "dbc") {
                        out.push(f.path());
                    }
                }
            }
        }
        if !out.is_empty() {
            break;
        }
    }
    out.sort();
    out
}

#[test]
fn abs_dbc_loads() {
    let db =
        Database::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("dbc/abs.dbc")).unwrap();
    assert_eq!(db.messages().len(), 5);
}

#[test]
fn opendbc_files_load() {
    let files = opendbc_files();
    if files.is_empty() {
        eprintln!("opendbc not installed; skipped");
        return;
    }
    let mut failed = Vec::new();
    let mut unsupported = 0;
    for f in &files {
        match Database::from_file(f) {
            Ok(db) => {
                let n = db
                    .messages()
                    .iter()
                    .filter(|m| m.unsupported.is_some())
                    .count();
                // Each one is warned about, with its line.
                let warned = db
                    .warnings()
                    .iter()
                    .filter(|w| w.message.ends_with("absd does not decode this message"))
                    .inspect(|w| assert!(w.line.is_some(), "{w}"))
                    .count();
                assert_eq!(warned, n, "{}", f.display());
                unsupported += n;
            }
            Err(e) => failed.push(e.to_string()),
        }
    }
    eprintln!(
        "{} opendbc files, {} failed, {unsupported} messages absd does not decode (standard ids over 11 bits, multiplexed signals without a switch)",
        files.len(),
        failed.len()
    );
    for e in &failed {
        eprintln!("  {e}");
    }
    // absd loads every opendbc file, including those cantools refuses (ids
    // over 11 bits are flagged per message, not fatal for the file).
    assert!(failed.is_empty(), "{failed:#?}");
    assert!(
        files.len() >= 50,
        "only {} opendbc files found",
        files.len()
    );
}

/// The rest of the differential tests' corpus (opendbc's generated DBCs and
/// cantools' test DBCs, written to target/dbc-corpus by
/// tests/differential/corpus.py): absd loads every one of them too.
#[test]
fn differential_corpus_loads() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/dbc-corpus");
    let mut files = Vec::new();
    for sub in ["opendbc-generated", "cantools-45.1.0-tests"] {
        if let Ok(rd) = std::fs::read_dir(dir.join(sub)) {
            files.extend(
                rd.flatten()
                    .map(|e| e.path())
                    .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("dbc"))),
            );
        }
    }
    if files.is_empty() {
        eprintln!("target/dbc-corpus not written yet (tests/differential); skipped");
        return;
    }
    let failed: Vec<String> = files
        .iter()
        .filter_map(|f| Database::from_file(f).err().map(|e| e.to_string()))
        .collect();
    eprintln!("{} corpus files, {} failed", files.len(), failed.len());
    assert!(failed.is_empty(), "{failed:#?}");
}
