//! The fault memory's file under kill -9 (issue 19, item 2): a child process
//! writes successive memories as fast as it can, directly with
//! `Store::save` or through the `Persister` thread, and is killed with
//! SIGKILL at varied moments; after every kill the file must load, and be
//! exactly one complete state the child wrote (each state is derived from
//! its sequence number, which every record carries as its first-failure
//! time), never a mix, never refused, and never older than the last one
//! seen. The child itself starts by loading what the previous one left,
//! as a restarted daemon would.
//!
//! Its own test binary (Cargo.toml `[[test]] fault_store_crash`): the child
//! is this binary run again with `CHILD_ENV` set, on the `child_writer`
//! test only. The directory is under CARGO_TARGET_TMPDIR, on the disk the
//! build uses (not a tmpfs, where fsync costs nothing and the window
//! between the temporary file and the rename is narrow).
//!
//! `powercut_guest` is the guest half of `tests/powercut/run`, the same
//! states under hard power-offs of a QEMU guest: a SIGKILL leaves the
//! kernel's page cache intact, so only a power cut tests the fsyncs. It
//! lives here to share `state` and `sequence`, and does nothing unless
//! `POWERCUT_DIR_ENV` is set.

use absd::diag::store::TMP_NAME;
use absd::diag::{
    Dtc, FaultMemory, FreezeFrame, LiveValues, Persister, Store, TestResult, DTC_COUNT,
};
use std::os::unix::process::ExitStatusExt;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const CHILD_ENV: &str = "ABSD_FAULT_STORE_CHILD_DIR";
const MODE_ENV: &str = "ABSD_FAULT_STORE_CHILD_MODE";
const KILLS: u64 = 100;
const POWERCUT_DIR_ENV: &str = "ABSD_POWERCUT_DIR";
const POWERCUT_TTY_ENV: &str = "ABSD_POWERCUT_TTY";
const POWERCUT_CUT_ENV: &str = "ABSD_POWERCUT_CUT";
const POWERCUT_SAVE_ENV: &str = "ABSD_POWERCUT_SAVE";

/// The memory of sequence number `s` (>= 1): between 1 and all of the DTCs
/// failed, some confirmed, freeze frames and times from `s`.
fn state(s: u64) -> FaultMemory {
    let mut m = FaultMemory::new();
    m.start_operation_cycle();
    let n = (s % DTC_COUNT as u64) as usize + 1;
    for k in 0..n {
        let d = Dtc::from_index((k + s as usize) % DTC_COUNT).unwrap();
        let v = s as f64 * 0.001 + k as f64;
        let ff = FreezeFrame::capture(&LiveValues {
            v_ref_mps: v,
            wheel_mps: [v, v + 0.5, v - 0.5, v],
            slip: [0.01 * k as f64, 0.0, 0.05, 0.1],
            mu_hat: [0.3, 0.5, 0.7, 0.9],
            command_bar: [v * 2.0, v, 0.0, 10.0],
            driver_bar: v * 2.0,
            mode: (s % 4) as u8,
        });
        for r in 0..1 + (s + k as u64) % 3 {
            m.report(d, TestResult::Failed, &ff, s * 1000 + r);
        }
    }
    m
}

/// The sequence number of a loaded memory (0: nothing written yet).
fn sequence(m: &FaultMemory) -> u64 {
    m.records()
        .next()
        .map_or(0, |(_, r)| r.first_failure_unix_ns / 1000)
}

/// The child: load what is there, then write the next states until killed.
#[test]
fn child_writer() {
    let Some(dir) = std::env::var_os(CHILD_ENV) else {
        return; // a normal run of the suite: nothing to do
    };
    let store = Store::new(dir);
    let m = store
        .load()
        .expect("the child loads what the last one left");
    let mut s = sequence(&m);
    if std::env::var(MODE_ENV).as_deref() == Ok("persister") {
        let p = Persister::spawn(store).unwrap();
        let mut submitted = 0u64;
        loop {
            // At most 8 snapshots in flight: the channel is unbounded.
            let st = p.stats();
            if submitted >= st.writes + st.coalesced + 8 {
                std::thread::yield_now();
                continue;
            }
            s += 1;
            p.submit(&state(s)).unwrap();
            submitted += 1;
        }
    } else {
        loop {
            s += 1;
            store.save(&state(s)).unwrap();
        }
    }
}

/// The guest half of `tests/powercut/run` (issue 19's hard power-offs): run
/// in a QEMU guest on an ext4 file system on a virtio disk, with
/// `POWERCUT_DIR_ENV` set to the state directory there. First it loads what
/// the previous boot left and reports it (`check <seq> tmp=<0|1> whole=<0|1>
/// corrupt=<n>`, or `refused <why>`); the host compares that with the last
/// save the previous boot reported done. Then, unless `POWERCUT_CUT_ENV` is
/// `check`, it saves `state(s)` for s = the loaded sequence + 1, + 2, ... as
/// fast as it can and reports `ok <s>` after each `save` returned, until
/// the power goes: `sysrq:<ms>` makes a thread of its own write `o` to
/// /proc/sysrq-trigger that many ms after the first save started (a power-off
/// without any sync), `quit` waits for the host to quit QEMU over its
/// monitor.
///
/// The reports go to `POWERCUT_TTY_ENV` (the guest's second serial port,
/// whose other end is the host's pipe) with a `tcdrain` after each, so a
/// line is in the host's hands before the next save begins: the file after
/// the cut must be the state of the last `ok` line or of the save after it,
/// nothing else. `POWERCUT_SAVE_ENV` selects a broken save (`in-place`,
/// `no-fsync`) that exists only here, to show that the power cut catches
/// what it is meant to catch; the default is `Store::save`.
#[test]
fn powercut_guest() {
    let Some(dir) = std::env::var_os(POWERCUT_DIR_ENV) else {
        return; // a normal run of the suite: nothing to do
    };
    let dir = std::path::PathBuf::from(dir);
    let tty_path = std::env::var(POWERCUT_TTY_ENV).unwrap_or_else(|_| "/dev/ttyS1".into());
    let cut = std::env::var(POWERCUT_CUT_ENV).unwrap_or_default();
    let save_kind = std::env::var(POWERCUT_SAVE_ENV).unwrap_or_else(|_| "store".into());
    let mut tty = std::fs::OpenOptions::new()
        .write(true)
        .open(&tty_path)
        .unwrap_or_else(|e| panic!("{tty_path}: {e}"));
    let mut report = |line: String| {
        use std::io::Write;
        use std::os::fd::AsRawFd;
        tty.write_all(format!("powercut: {line}\n").as_bytes())
            .unwrap();
        // SAFETY: tcdrain on a file descriptor we own; it only waits.
        let rc = unsafe { libc::tcdrain(tty.as_raw_fd()) };
        assert_eq!(rc, 0, "tcdrain: {}", std::io::Error::last_os_error());
    };
    let store = Store::new(&dir);
    let tmp = dir.join(TMP_NAME).exists();
    let mut s = match store.load() {
        Ok(m) => {
            let s = sequence(&m);
            let whole = if s > 0 {
                m == state(s)
            } else {
                m == FaultMemory::new()
            };
            let corrupt = files(&dir).iter().filter(|n| n.contains("corrupt")).count();
            report(format!(
                "check {s} tmp={} whole={} corrupt={corrupt}",
                u8::from(tmp),
                u8::from(whole)
            ));
            s
        }
        Err(e) => {
            // As the daemon would: the memory starts empty (the file is aside).
            report(format!("refused {e}"));
            0
        }
    };
    if cut == "check" {
        return;
    }
    if let Some(ms) = cut.strip_prefix("sysrq:") {
        let ms: u64 = ms.parse().expect("sysrq:<ms>");
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(ms));
            // The power-off: no sync, no unmount; the page cache is lost.
            std::fs::write("/proc/sysrq-trigger", b"o").unwrap();
        });
    }
    report(format!("writing {} {cut} {save_kind}", s + 1));
    loop {
        s += 1;
        match save_kind.as_str() {
            "store" => store.save(&state(s)).unwrap(),
            "in-place" => {
                std::fs::write(store.path(), absd::diag::store::encode(&state(s))).unwrap()
            }
            "no-fsync" => {
                let tmp = dir.join(TMP_NAME);
                std::fs::write(&tmp, absd::diag::store::encode(&state(s))).unwrap();
                std::fs::rename(&tmp, store.path()).unwrap();
            }
            other => panic!("{POWERCUT_SAVE_ENV}={other}: store, in-place or no-fsync"),
        }
        report(format!("ok {s}"));
    }
}

fn files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn sigkill_while_writing_leaves_one_whole_state() {
    assert!(state(1) != state(2) && sequence(&state(77)) == 77);
    let base = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    std::fs::create_dir_all(&base).unwrap();
    let dir = tempfile::tempdir_in(&base).unwrap();
    let store = Store::new(dir.path());
    let exe = std::env::current_exe().unwrap();
    let (mut last, mut mid_write, mut advanced) = (0u64, 0u64, 0u64);
    let t0 = Instant::now();
    for i in 0..KILLS {
        let mode = if i % 2 == 0 { "save" } else { "persister" };
        let mut child = Command::new(&exe)
            .args([
                "--exact",
                "child_writer",
                "--nocapture",
                "--test-threads",
                "1",
            ])
            .env(CHILD_ENV, dir.path())
            .env(MODE_ENV, mode)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Varied moments: 5 to 64 ms after the start (the child's own start
        // takes a few of them), spread over the run by a prime stride.
        std::thread::sleep(Duration::from_millis(5 + (i * 7919) % 60));
        child.kill().unwrap(); // SIGKILL
        let out = child.wait_with_output().unwrap();
        assert_eq!(
            out.status.signal(),
            Some(libc::SIGKILL),
            "kill {i}: the child ended by itself: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        mid_write += u64::from(dir.path().join(TMP_NAME).exists());
        let names = files(dir.path());
        assert!(
            names.iter().all(|n| !n.contains("corrupt")),
            "kill {i}: {names:?}"
        );
        let m = store
            .load()
            .unwrap_or_else(|e| panic!("kill {i} ({mode}): {e}"));
        let s = sequence(&m);
        assert!(s >= last, "kill {i}: state {s} after {last}");
        if s > 0 {
            assert_eq!(m, state(s), "kill {i} ({mode}): state {s} is not whole");
        } else {
            assert_eq!(m, FaultMemory::new());
        }
        advanced += u64::from(s > last);
        last = s;
    }
    eprintln!(
        "{KILLS} SIGKILLs in {:.1} s: {last} states written, {advanced} kills after progress, {mid_write} with a temporary file left (killed inside a save)",
        t0.elapsed().as_secs_f64()
    );
    assert!(
        advanced >= KILLS / 2,
        "the children wrote: {advanced} of {KILLS}"
    );
}
