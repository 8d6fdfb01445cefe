//! The fault memory on disk: one versioned, checksummed file in the
//! service's state directory (systemd's `StateDirectory=absd`,
//! `/var/lib/absd`), replaced atomically on every change, written by a
//! thread of its own.
//!
//! # Why this way
//!
//! The point of a fault memory is that it survives what the journal does
//! not: a rotated log, a power loss in the middle of a fault burst. So:
//!
//! - **A change is never half on disk.** [`Store::save`] writes the whole
//!   memory to `faults.json.tmp` in the same directory, fsyncs it, renames
//!   it over `faults.json` and fsyncs the directory. rename(2) within one
//!   file system is atomic: after a crash or a power cut the name points at
//!   the old file or at the new one, never at a mix, and the directory's
//!   fsync makes the new name itself durable before `save` returns.
//! - **A bad file is refused and kept.** A file whose magic, version,
//!   length or CRC-32 does not match, or whose body is not a memory this
//!   build can read, is never taken for an empty memory and never written
//!   over: [`Store::load`] renames it aside (`faults.json.corrupt-<n>`, the
//!   lowest free n, by link + unlink so that an earlier one is never
//!   replaced) and returns [`StoreError::Refused`] saying why and where it
//!   is. Only a missing file is an empty memory.
//! - **The 1 kHz loop never waits for a disk.** [`Persister`] owns the
//!   writing thread; it is handed snapshots over a std channel, and writes
//!   only the newest of whatever arrived while it was writing (a burst of
//!   faults is one or two writes, and the file on disk is always one state
//!   the memory went through).
//!
//! # Format (version 1)
//!
//! ```text
//! absd-fault-memory 1 <body length, decimal> <CRC-32 of the body, 8 hex digits>\n
//! <body: JSON, exactly that many bytes>
//! ```
//!
//! The CRC is CRC-32/ISO-HDLC (zlib's, `crc::CRC_32_ISO_HDLC`). The body is
//! `{"operation_cycle": n, "dtcs": [...]}` with one element per DTC not in
//! its initial state (number, status byte, counters, record); `code` and
//! `name` are there for a person reading the file and ignored on load.

use super::dtc::{code_text, Dtc, DTC_COUNT};
use super::memory::{DtcState, FaultMemory, Record, AGING_CLEAN_CYCLES, CONFIRM_FAILED_REPORTS};
use serde::{Deserialize, Serialize};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::sync::{mpsc, Arc, Mutex};
use std::time::Duration;

/// The file's name in the state directory.
pub const FILE_NAME: &str = "faults.json";
/// The temporary file a save writes before the rename.
pub const TMP_NAME: &str = "faults.json.tmp";
/// The first word of the header.
pub const MAGIC: &str = "absd-fault-memory";
/// The format this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;
/// The largest file accepted: 16 times the largest memory (every DTC with
/// a record, at the widest values: 62 kB, `a_full_memory_fits_the_size_limit`).
pub const MAX_FILE_BYTES: u64 = 1 << 20;
/// The longest header line.
const MAX_HEADER: usize = 128;

const CRC32: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// Why a file is not a fault memory this build reads.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FormatError {
    #[error("not an absd fault memory (no '{MAGIC}' header)")]
    Foreign,
    #[error("format version {0}, this absd reads version {FORMAT_VERSION}")]
    UnknownVersion(String),
    #[error("malformed header: {0}")]
    Header(String),
    #[error("truncated: {got} bytes of a {expected}-byte body")]
    Truncated { expected: u64, got: u64 },
    #[error("{0} bytes after the declared body")]
    TrailingData(u64),
    #[error("larger than {MAX_FILE_BYTES} bytes")]
    TooLarge,
    #[error("checksum mismatch: header says {expected:08x}, body has {actual:08x}")]
    Checksum { expected: u32, actual: u32 },
    #[error("body is not valid: {0}")]
    Body(String),
    #[error("DTC 0x{0:06X} is not one this absd defines")]
    UnknownDtc(u32),
    #[error("DTC 0x{0:06X} appears twice")]
    DuplicateDtc(u32),
    #[error("DTC 0x{dtc:06X}: {what}")]
    Invalid { dtc: u32, what: &'static str },
}

/// Loading or saving failed.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The file was refused and renamed aside; the memory starts empty and
    /// the next save writes a new file.
    #[error("fault memory {path} refused ({reason}); kept as {kept_as}")]
    Refused {
        path: PathBuf,
        kept_as: PathBuf,
        reason: FormatError,
    },
    /// The file was refused and could not be renamed aside: do not save
    /// (that would replace it) until someone has looked.
    #[error("fault memory {path} refused ({reason}) and not moved aside: {source}")]
    RefusedInPlace {
        path: PathBuf,
        reason: FormatError,
        source: std::io::Error,
    },
    #[error("fault memory {path}: {op}: {source}")]
    Io {
        path: PathBuf,
        op: &'static str,
        source: std::io::Error,
    },
}

impl StoreError {
    fn io(path: &Path, op: &'static str, source: std::io::Error) -> StoreError {
        StoreError::Io {
            path: path.to_path_buf(),
            op,
            source,
        }
    }
}

/// One DTC in the body.
#[derive(Serialize, Deserialize)]
struct DtcDoc {
    dtc: u32,
    #[serde(default, skip_deserializing)]
    code: String,
    #[serde(default, skip_deserializing)]
    name: String,
    status: u8,
    debounce: u8,
    clean_cycles: u8,
    record: Option<Record>,
}

/// The body.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Body {
    operation_cycle: u32,
    dtcs: Vec<DtcDoc>,
    /// UDS SecurityAccess's wrong keys in a row (left out while 0, so
    /// that files without failures read as before).
    #[serde(default, skip_serializing_if = "is_zero")]
    security_failed_attempts: u8,
}

fn is_zero(n: &u8) -> bool {
    *n == 0
}

/// The file's bytes for `m`.
pub fn encode(m: &FaultMemory) -> Vec<u8> {
    let dtcs = Dtc::all()
        .filter(|d| m.dtcs[d.index()] != DtcState::INITIAL)
        .map(|d| {
            let s = m.dtcs[d.index()];
            DtcDoc {
                dtc: d.number(),
                code: code_text(d.number()),
                name: d.name().to_string(),
                status: s.status,
                debounce: s.debounce,
                clean_cycles: s.clean_cycles,
                record: s.record,
            }
        })
        .collect();
    let body = Body {
        operation_cycle: m.cycle,
        dtcs,
        security_failed_attempts: m.security_failures,
    };
    // Plain data with string keys: serialising cannot fail.
    let body = serde_json::to_vec_pretty(&body).unwrap_or_default();
    let mut out = format!(
        "{MAGIC} {FORMAT_VERSION} {} {:08x}\n",
        body.len(),
        CRC32.checksum(&body)
    )
    .into_bytes();
    out.extend_from_slice(&body);
    out.push(b'\n');
    out
}

/// The memory in a file's bytes, or why they are not one.
pub fn decode(bytes: &[u8]) -> Result<FaultMemory, FormatError> {
    if bytes.is_empty() {
        return Err(FormatError::Truncated {
            expected: 1,
            got: 0,
        });
    }
    let nl = bytes.iter().take(MAX_HEADER).position(|&b| b == b'\n');
    let head_len = nl.unwrap_or(bytes.len().min(MAX_HEADER));
    let head = std::str::from_utf8(&bytes[..head_len]).map_err(|_| FormatError::Foreign)?;
    let mut words = head.split(' ');
    let magic_word = words.next().unwrap_or("");
    if magic_word != MAGIC {
        // A file cut inside the magic is ours, truncated.
        if nl.is_none() && MAGIC.starts_with(magic_word) && !magic_word.is_empty() {
            return Err(FormatError::Header("cut short".into()));
        }
        return Err(FormatError::Foreign);
    }
    let Some(nl) = nl else {
        return Err(FormatError::Header(if bytes.len() < MAX_HEADER {
            "cut short".into()
        } else {
            "no end of line".into()
        }));
    };
    let version = words.next().unwrap_or("");
    if version != FORMAT_VERSION.to_string() {
        return Err(FormatError::UnknownVersion(
            version.chars().take(20).collect(),
        ));
    }
    let (Some(len), Some(crc), None) = (words.next(), words.next(), words.next()) else {
        return Err(FormatError::Header(format!("{head:?}")));
    };
    let len: u64 = len
        .parse()
        .map_err(|_| FormatError::Header(format!("length {len:?}")))?;
    let crc = u32::from_str_radix(crc, 16)
        .ok()
        .filter(|_| crc.len() == 8)
        .ok_or_else(|| FormatError::Header(format!("checksum {crc:?}")))?;
    let rest = &bytes[nl + 1..];
    let got = rest.len() as u64;
    if got < len {
        return Err(FormatError::Truncated { expected: len, got });
    }
    let (body, tail) = rest.split_at(len as usize);
    if tail != b"\n" {
        return Err(if tail.is_empty() {
            FormatError::Truncated {
                expected: len + 1,
                got,
            }
        } else {
            FormatError::TrailingData((tail.len() - usize::from(tail[0] == b'\n')) as u64)
        });
    }
    let actual = CRC32.checksum(body);
    if actual != crc {
        return Err(FormatError::Checksum {
            expected: crc,
            actual,
        });
    }
    let body: Body = serde_json::from_slice(body).map_err(|e| FormatError::Body(e.to_string()))?;
    let mut m = FaultMemory::new();
    m.cycle = body.operation_cycle;
    m.security_failures = body.security_failed_attempts;
    let mut seen = [false; DTC_COUNT];
    for d in body.dtcs {
        let dtc = Dtc::from_number(d.dtc).ok_or(FormatError::UnknownDtc(d.dtc))?;
        if std::mem::replace(&mut seen[dtc.index()], true) {
            return Err(FormatError::DuplicateDtc(d.dtc));
        }
        let invalid = |what| FormatError::Invalid { dtc: d.dtc, what };
        if d.debounce > CONFIRM_FAILED_REPORTS {
            return Err(invalid("debounce count above the confirmation threshold"));
        }
        if d.clean_cycles >= AGING_CLEAN_CYCLES {
            return Err(invalid("aging count at or above the healing threshold"));
        }
        let tfslc = d.status & super::memory::status::TEST_FAILED_SINCE_LAST_CLEAR != 0;
        if d.record.is_some() != tfslc {
            return Err(invalid(
                "a record without testFailedSinceLastClear, or the reverse",
            ));
        }
        if d.record.is_some_and(|r| r.occurrences == 0) {
            return Err(invalid("a record of 0 occurrences"));
        }
        m.dtcs[dtc.index()] = DtcState {
            status: d.status,
            debounce: d.debounce,
            clean_cycles: d.clean_cycles,
            record: d.record,
        };
    }
    Ok(m)
}

/// The fault memory's file in a state directory.
#[derive(Clone, Debug)]
pub struct Store {
    dir: PathBuf,
}

impl Store {
    /// The store in `dir` (the service's state directory; it must exist).
    pub fn new(dir: impl Into<PathBuf>) -> Store {
        Store { dir: dir.into() }
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The file's path.
    pub fn path(&self) -> PathBuf {
        self.dir.join(FILE_NAME)
    }

    /// The stored memory: empty when there is no file. A file that is not
    /// a memory this build reads is renamed aside ([`StoreError::Refused`]).
    /// A temporary file left by a save that did not finish is removed (it
    /// was never the memory): load before starting the [`Persister`].
    pub fn load(&self) -> Result<FaultMemory, StoreError> {
        let path = self.path();
        match std::fs::remove_file(self.dir.join(TMP_NAME)) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(StoreError::io(&self.dir.join(TMP_NAME), "remove", e)),
        }
        let file = match std::fs::File::open(&path) {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(FaultMemory::new()),
            Err(e) => return Err(StoreError::io(&path, "open", e)),
        };
        let mut bytes = Vec::new();
        file.take(MAX_FILE_BYTES + 1)
            .read_to_end(&mut bytes)
            .map_err(|e| StoreError::io(&path, "read", e))?;
        let result = if bytes.len() as u64 > MAX_FILE_BYTES {
            Err(FormatError::TooLarge)
        } else {
            decode(&bytes)
        };
        result.map_err(|reason| match self.keep_aside() {
            Ok(kept_as) => StoreError::Refused {
                path: path.clone(),
                kept_as,
                reason,
            },
            Err(source) => StoreError::RefusedInPlace {
                path: path.clone(),
                reason,
                source,
            },
        })
    }

    /// Renames the file to the first free `faults.json.corrupt-<n>`.
    fn keep_aside(&self) -> std::io::Result<PathBuf> {
        let path = self.path();
        for n in 1..10_000u32 {
            let to = self.dir.join(format!("{FILE_NAME}.corrupt-{n}"));
            match std::fs::hard_link(&path, &to) {
                Ok(()) => {
                    std::fs::remove_file(&path)?;
                    sync_dir(&self.dir)?;
                    return Ok(to);
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
                Err(e) => return Err(e),
            }
        }
        Err(std::io::Error::other("10 000 corrupt files kept already"))
    }

    /// Writes `m` atomically: temporary file, fsync, rename over the file,
    /// fsync of the directory. When it returns Ok the new state is durable;
    /// when it fails (or the process dies in it) the file is the previous
    /// state.
    pub fn save(&self, m: &FaultMemory) -> Result<(), StoreError> {
        let bytes = encode(m);
        let tmp = self.dir.join(TMP_NAME);
        let path = self.path();
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .open(&tmp)
            .map_err(|e| StoreError::io(&tmp, "create", e))?;
        f.write_all(&bytes)
            .map_err(|e| StoreError::io(&tmp, "write", e))?;
        f.sync_all().map_err(|e| StoreError::io(&tmp, "fsync", e))?;
        drop(f);
        std::fs::rename(&tmp, &path).map_err(|e| StoreError::io(&path, "rename", e))?;
        sync_dir(&self.dir).map_err(|e| StoreError::io(&self.dir, "fsync", e))
    }
}

fn sync_dir(dir: &Path) -> std::io::Result<()> {
    std::fs::File::open(dir)?.sync_all()
}

/// What the persister has done so far.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct PersistStats {
    /// Files written.
    pub writes: u64,
    /// Snapshots replaced by a newer one before they were written.
    pub coalesced: u64,
    /// Failed saves (each retried).
    pub errors: u64,
    /// The latest failure.
    pub last_error: Option<String>,
}

#[derive(Default)]
struct Shared {
    writes: AtomicU64,
    coalesced: AtomicU64,
    errors: AtomicU64,
    last_error: Mutex<Option<String>>,
}

/// The persister has stopped (its thread ended).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the fault-memory writer has stopped")]
pub struct PersisterStopped;

/// A failed save is tried again after this, if nothing newer comes first.
pub const RETRY_AFTER: Duration = Duration::from_secs(1);

/// The writing thread: [`Persister::submit`] hands it a snapshot and
/// returns at once; the thread writes the newest snapshot it has, so a burst
/// of submissions becomes few writes and the file is always one of the
/// submitted states. A failed save is retried ([`RETRY_AFTER`]) until a
/// newer snapshot replaces it. [`Persister::finish`] writes what is pending
/// and joins the thread.
pub struct Persister {
    tx: Option<mpsc::Sender<Box<FaultMemory>>>,
    thread: Option<std::thread::JoinHandle<()>>,
    shared: Arc<Shared>,
}

impl Persister {
    /// Starts the writing thread for `store`.
    pub fn spawn(store: Store) -> std::io::Result<Persister> {
        let (tx, rx) = mpsc::channel::<Box<FaultMemory>>();
        let shared = Arc::new(Shared::default());
        let sh = shared.clone();
        let thread = std::thread::Builder::new()
            .name("absd-faultmem".into())
            .spawn(move || writer(store, rx, &sh))?;
        Ok(Persister {
            tx: Some(tx),
            thread: Some(thread),
            shared,
        })
    }

    /// Hands over a snapshot to be written; never waits for the disk.
    pub fn submit(&self, m: &FaultMemory) -> Result<(), PersisterStopped> {
        let tx = self.tx.as_ref().ok_or(PersisterStopped)?;
        tx.send(Box::new(m.clone())).map_err(|_| PersisterStopped)
    }

    /// What it has done so far.
    pub fn stats(&self) -> PersistStats {
        let s = &self.shared;
        PersistStats {
            writes: s.writes.load(Relaxed),
            coalesced: s.coalesced.load(Relaxed),
            errors: s.errors.load(Relaxed),
            last_error: s.last_error.lock().map(|g| g.clone()).unwrap_or(None),
        }
    }

    /// Writes the pending snapshot (one more attempt if saves fail), stops
    /// the thread and returns the statistics.
    pub fn finish(mut self) -> PersistStats {
        self.stop();
        self.stats()
    }

    fn stop(&mut self) {
        drop(self.tx.take());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Persister {
    fn drop(&mut self) {
        self.stop();
    }
}

fn writer(store: Store, rx: mpsc::Receiver<Box<FaultMemory>>, sh: &Shared) {
    let mut pending: Option<Box<FaultMemory>> = None;
    let mut open = true;
    loop {
        if pending.is_none() {
            if !open {
                return;
            }
            match rx.recv() {
                Ok(m) => pending = Some(m),
                Err(_) => return,
            }
        }
        // Coalesce: only the newest of what arrived is written.
        while open {
            match rx.try_recv() {
                Ok(m) => {
                    sh.coalesced.fetch_add(1, Relaxed);
                    pending = Some(m);
                }
                Err(mpsc::TryRecvError::Empty) => break,
                Err(mpsc::TryRecvError::Disconnected) => open = false,
            }
        }
        let Some(m) = pending.as_deref() else {
            continue;
        };
        match store.save(m) {
            Ok(()) => {
                sh.writes.fetch_add(1, Relaxed);
                pending = None;
            }
            Err(e) => {
                sh.errors.fetch_add(1, Relaxed);
                if let Ok(mut g) = sh.last_error.lock() {
                    *g = Some(e.to_string());
                }
                if !open {
                    return; // finish: the one more attempt failed
                }
                match rx.recv_timeout(RETRY_AFTER) {
                    Ok(m) => {
                        sh.coalesced.fetch_add(1, Relaxed);
                        pending = Some(m);
                    }
                    Err(mpsc::RecvTimeoutError::Timeout) => {}
                    Err(mpsc::RecvTimeoutError::Disconnected) => open = false,
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::memory::{FreezeFrame, LiveValues, TestResult};
    use super::*;

    fn sample() -> FaultMemory {
        let mut m = FaultMemory::new();
        m.start_operation_cycle();
        let ff = FreezeFrame::capture(&LiveValues {
            v_ref_mps: 22.5,
            wheel_mps: [22.0, 21.0, f64::NAN, 22.4],
            slip: [0.02, 0.07, 0.0, 0.01],
            mu_hat: [0.9, 0.85, 0.0, 0.9],
            command_bar: [80.0, 60.5, 0.0, 80.0],
            driver_bar: 80.0,
            mode: 1,
        });
        for i in [0usize, 5, 17, 40, 57] {
            let d = Dtc::from_index(i).unwrap();
            for t in 0..=(i as u64 % 4) {
                m.report(d, TestResult::Failed, &ff, 1_700_000_000_000_000_000 + t);
            }
        }
        m.report(Dtc::from_index(3).unwrap(), TestResult::Passed, &ff, 5);
        m
    }

    fn corrupt_files(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.contains(".corrupt-"))
            .collect();
        v.sort();
        v
    }

    #[test]
    fn round_trip_is_exact() {
        let m = sample();
        assert_eq!(decode(&encode(&m)), Ok(m.clone()));
        assert_eq!(decode(&encode(&FaultMemory::new())), Ok(FaultMemory::new()));
        let dir = tempfile::tempdir().unwrap();
        let s = Store::new(dir.path());
        assert_eq!(s.load().unwrap(), FaultMemory::new(), "missing file: empty");
        s.save(&m).unwrap();
        assert_eq!(s.load().unwrap(), m);
        assert!(!dir.path().join(TMP_NAME).exists());
        let text = std::fs::read_to_string(s.path()).unwrap();
        assert!(text.starts_with("absd-fault-memory 1 "), "{text}");
        assert!(text.contains("\"code\": \"C1011-87\""), "readable: {text}");
        assert!(!text.contains("security"), "no failures, no key: {text}");
        let mut m2 = m.clone();
        assert!(m2.set_security_failures(2));
        s.save(&m2).unwrap();
        assert_eq!(s.load().unwrap().security_failures(), 2);
        assert!(std::fs::read_to_string(s.path())
            .unwrap()
            .contains("\"security_failed_attempts\": 2"));
    }

    /// Every kind of bad file is refused with its reason and kept aside,
    /// byte for byte, and an earlier kept file is never replaced.
    #[test]
    fn bad_files_are_refused_and_kept_aside() {
        let good = encode(&sample());
        let mut flipped = good.clone();
        let at = flipped.len() - 10;
        flipped[at] ^= 0x01;
        let other_version = String::from_utf8(good.clone())
            .unwrap()
            .replacen("absd-fault-memory 1 ", "absd-fault-memory 2 ", 1)
            .into_bytes();
        let mut trailing = good.clone();
        trailing.extend_from_slice(b"more");
        let mut no_newline = good.clone();
        no_newline.pop();
        no_newline.push(b'x');
        let unknown_dtc = {
            let body = br#"{"operation_cycle":1,"dtcs":[{"dtc":1193046,"status":39,"debounce":1,"clean_cycles":0,"record":null}]}"#;
            let mut v =
                format!("{MAGIC} 1 {} {:08x}\n", body.len(), CRC32.checksum(body)).into_bytes();
            v.extend_from_slice(body);
            v.push(b'\n');
            v
        };
        let not_json = {
            let body = b"{not json";
            let mut v =
                format!("{MAGIC} 1 {} {:08x}\n", body.len(), CRC32.checksum(body)).into_bytes();
            v.extend_from_slice(body);
            v.push(b'\n');
            v
        };
        type Check = fn(&FormatError) -> bool;
        let cases: Vec<(&str, Vec<u8>, Check)> = vec![
            ("truncated", good[..good.len() / 2].to_vec(), |e| {
                matches!(e, FormatError::Truncated { .. })
            }),
            ("cut in header", good[..10].to_vec(), |e| {
                matches!(e, FormatError::Header(_))
            }),
            ("empty", Vec::new(), |e| {
                matches!(e, FormatError::Truncated { .. })
            }),
            ("flipped bit", flipped, |e| {
                matches!(e, FormatError::Checksum { .. })
            }),
            ("foreign", b"{\"some\": \"other json\"}\n".to_vec(), |e| {
                *e == FormatError::Foreign
            }),
            ("binary", vec![0xFF, 0x00, 0x13, 0x37], |e| {
                *e == FormatError::Foreign
            }),
            (
                "version 2",
                other_version,
                |e| matches!(e, FormatError::UnknownVersion(v) if v == "2"),
            ),
            ("trailing", trailing, |e| {
                matches!(e, FormatError::TrailingData(4))
            }),
            ("one byte instead of the end of line", no_newline, |e| {
                matches!(e, FormatError::TrailingData(1))
            }),
            ("unknown DTC", unknown_dtc, |e| {
                *e == FormatError::UnknownDtc(0x123456)
            }),
            ("not JSON", not_json, |e| matches!(e, FormatError::Body(_))),
        ];
        let dir = tempfile::tempdir().unwrap();
        let s = Store::new(dir.path());
        for (n, (what, bytes, check)) in cases.into_iter().enumerate() {
            std::fs::write(s.path(), &bytes).unwrap();
            match s.load() {
                Err(StoreError::Refused {
                    kept_as, reason, ..
                }) => {
                    assert!(check(&reason), "{what}: {reason}");
                    assert_eq!(
                        kept_as,
                        dir.path().join(format!("faults.json.corrupt-{}", n + 1)),
                        "{what}"
                    );
                    assert_eq!(
                        std::fs::read(&kept_as).unwrap(),
                        bytes,
                        "{what}: kept as it was"
                    );
                    assert!(!s.path().exists(), "{what}: moved, not copied");
                }
                other => panic!("{what}: {other:?}"),
            }
            assert_eq!(
                corrupt_files(dir.path()).len(),
                n + 1,
                "{what}: earlier kept files stay"
            );
        }
        // After a refusal the memory starts empty and a save writes a new file.
        assert_eq!(s.load().unwrap(), FaultMemory::new());
        s.save(&sample()).unwrap();
        assert_eq!(s.load().unwrap(), sample());
    }

    #[test]
    fn refused_message_says_why_and_where() {
        let dir = tempfile::tempdir().unwrap();
        let s = Store::new(dir.path());
        std::fs::write(s.path(), b"hello").unwrap();
        let e = s.load().unwrap_err().to_string();
        assert!(e.contains("not an absd fault memory"), "{e}");
        assert!(e.contains("faults.json.corrupt-1"), "{e}");
    }

    #[test]
    fn a_leftover_temporary_file_is_not_the_memory() {
        let dir = tempfile::tempdir().unwrap();
        let s = Store::new(dir.path());
        s.save(&sample()).unwrap();
        std::fs::write(
            dir.path().join(TMP_NAME),
            &encode(&FaultMemory::new())[..20],
        )
        .unwrap();
        assert_eq!(s.load().unwrap(), sample());
        assert!(!dir.path().join(TMP_NAME).exists());
    }

    #[test]
    fn persister_writes_the_newest_and_coalesces() {
        let dir = tempfile::tempdir().unwrap();
        let s = Store::new(dir.path());
        let p = Persister::spawn(s.clone()).unwrap();
        let mut m = FaultMemory::new();
        let mut last = m.clone();
        for k in 0..200u32 {
            m.start_operation_cycle();
            let d = Dtc::from_index(k as usize % DTC_COUNT).unwrap();
            m.report(d, TestResult::Failed, &FreezeFrame::default(), u64::from(k));
            p.submit(&m).unwrap();
            last = m.clone();
        }
        let st = p.finish();
        assert_eq!(s.load().unwrap(), last, "the last state is on disk");
        assert_eq!(st.errors, 0);
        assert_eq!(st.writes + st.coalesced, 200, "{st:?}");
        assert!(st.writes >= 1);
    }

    #[test]
    fn persister_counts_failures_and_stops_cleanly() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("no-such-dir");
        let p = Persister::spawn(Store::new(&missing)).unwrap();
        p.submit(&sample()).unwrap();
        let st = p.finish();
        assert!(st.errors >= 1, "{st:?}");
        assert_eq!(st.writes, 0);
        assert!(st.last_error.unwrap().contains("create"));
    }

    /// The largest memory (every DTC with a record) is far below the limit.
    #[test]
    fn a_full_memory_fits_the_size_limit() {
        let mut m = FaultMemory::new();
        m.start_operation_cycle();
        let ff = FreezeFrame::capture(&LiveValues {
            v_ref_mps: -1e6,
            wheel_mps: [-1e6; 4],
            slip: [-1e5; 4],
            mu_hat: [-1e5; 4],
            command_bar: [-1e7; 4],
            driver_bar: -1e7,
            mode: 255,
        });
        for d in Dtc::all() {
            for _ in 0..3 {
                m.report(d, TestResult::Failed, &ff, u64::MAX);
            }
        }
        let n = encode(&m).len() as u64;
        eprintln!("a full memory: {n} bytes");
        assert!(n * 8 < MAX_FILE_BYTES, "{n}");
        assert_eq!(decode(&encode(&m)), Ok(m));
    }

    #[test]
    fn invalid_counters_are_refused() {
        let mut m = sample();
        m.dtcs[0].debounce = CONFIRM_FAILED_REPORTS + 1;
        assert!(matches!(
            decode(&encode(&m)),
            Err(FormatError::Invalid { .. })
        ));
        let mut m = sample();
        m.dtcs[0].record = None;
        assert!(matches!(
            decode(&encode(&m)),
            Err(FormatError::Invalid { .. })
        ));
    }

    proptest::proptest! {
        /// Any bytes: decode returns, never panics.
        #[test]
        fn decode_never_panics(bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..512)) {
            let _ = decode(&bytes);
        }

        /// A valid file with any single byte changed is refused or reads
        /// back as the same memory (a change in the human `code`/`name`
        /// fields would, but the CRC covers them): never another memory.
        #[test]
        fn one_changed_byte_is_caught(pos in 0usize..4096, x in 1u8..=255) {
            let m = sample();
            let mut b = encode(&m);
            let p = pos % b.len();
            b[p] ^= x;
            if let Ok(n) = decode(&b) {
                proptest::prop_assert_eq!(n, m);
            }
        }
    }
}
