//! Codec benchmark: decode WHEEL_SPEEDS (four speeds + alive counter) and
//! encode BRAKE_PRESSURE_CMD (four pressures, four flags, counter, CRC), in
//! ns per frame; then, in the same run, cantools on the same frames via
//! benches/scripts/cantools_codec.py, and the ratio.
//!
//! Run: `cargo bench --bench codec` (python: $ABSD_BENCH_PYTHON, else
//! .venv/bin/python, else python3).
//! Instructions per frame: run the bench binary under
//! `valgrind --tool=callgrind` with `ABSD_CODEC_COUNT=decode:100000` and
//! `decode:0` (or `encode:`), subtract, divide by 100000.

use absd::dbc::{Database, SignalCodec};
use absd::protection;
use criterion::Criterion;
use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::Instant;

const FRAMES: usize = 1024;

struct Setup {
    decode_frames: Vec<[u8; 8]>,
    wheel: [SignalCodec; 5],
    pressures: [SignalCodec; 4],
    flags: [SignalCodec; 4],
    spec: absd::dbc::E2eSpec,
    commands: Vec<([f64; 4], u8, u8)>,
}

fn setup(db: &Database) -> Setup {
    let ws = db.message_by_name("WHEEL_SPEEDS").unwrap();
    let cmd = db.message_by_name("BRAKE_PRESSURE_CMD").unwrap();
    let sig = |m: &absd::dbc::Message, n: &str| m.signal(n).unwrap().codec;
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut next = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    let decode_frames = (0..FRAMES).map(|_| next().to_le_bytes()).collect();
    let commands = (0..FRAMES)
        .map(|i| {
            let p = [0, 1, 2, 3].map(|_| (next() % 4096) as f64 / 10.0);
            (p, (next() % 16) as u8, (i % 16) as u8)
        })
        .collect();
    Setup {
        decode_frames,
        wheel: [
            "WHL_SPD_FL",
            "WHL_SPD_FR",
            "WHL_SPD_RL",
            "WHL_SPD_RR",
            "WHL_SPD_ALIVE",
        ]
        .map(|n| sig(ws, n)),
        pressures: ["CMD_P_FL", "CMD_P_FR", "CMD_P_RL", "CMD_P_RR"].map(|n| sig(cmd, n)),
        flags: ["CMD_ABS_FL", "CMD_ABS_FR", "CMD_ABS_RL", "CMD_ABS_RR"].map(|n| sig(cmd, n)),
        spec: cmd.e2e.unwrap(),
        commands,
    }
}

#[inline(never)]
fn decode_one(s: &Setup, data: &[u8]) -> f64 {
    let mut sum = 0.0;
    for c in &s.wheel {
        sum += c.decode(data).unwrap_or(0.0);
    }
    sum
}

#[inline(never)]
fn encode_one(s: &Setup, p: &[f64; 4], flags: u8, counter: u8) -> [u8; 8] {
    let mut data = [0u8; 8];
    for (c, &v) in s.pressures.iter().zip(p) {
        c.encode(&mut data, v).unwrap();
    }
    for (i, c) in s.flags.iter().enumerate() {
        c.encode_raw(&mut data, (flags >> i) as u64 & 1).unwrap();
    }
    protection::protect(&s.spec, &mut data, counter);
    data
}

/// Best of 200 timed passes of 5 x 1024 frames, ns per frame. Short passes
/// and the minimum filter out preemption on a shared machine: the minimum is
/// the uncontended cost.
fn ns_per_frame(mut pass: impl FnMut()) -> f64 {
    let reps = 5;
    (0..200)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..reps {
                pass();
            }
            t.elapsed().as_nanos() as f64 / (reps * FRAMES) as f64
        })
        .fold(f64::INFINITY, f64::min)
}

fn python() -> PathBuf {
    if let Ok(p) = std::env::var("ABSD_BENCH_PYTHON") {
        return p.into();
    }
    let local = Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    if local.exists() {
        local
    } else {
        "python3".into()
    }
}

fn cantools_figures(s: &Setup, dbc: &Path) -> Option<(f64, f64, String)> {
    let dir = tempfile::tempdir().ok()?;
    let file = dir.path().join("frames.txt");
    let mut text = String::new();
    for f in &s.decode_frames {
        text.extend(f.iter().map(|b| format!("{b:02X}")));
        text.push('\n');
    }
    text.push_str("encode\n");
    for (p, flags, counter) in &s.commands {
        text.push_str(&format!(
            "{} {} {} {} {flags} {counter}\n",
            p[0], p[1], p[2], p[3]
        ));
    }
    std::fs::write(&file, text).ok()?;
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/scripts/cantools_codec.py");
    let out = std::process::Command::new(python())
        .arg(script)
        .arg(dbc)
        .arg(&file)
        .output()
        .ok()?;
    if !out.status.success() {
        eprintln!(
            "cantools_codec.py failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        return None;
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).ok()?;
    Some((
        v["decode_ns_per_frame"].as_f64()?,
        v["encode_ns_per_frame"].as_f64()?,
        v["cantools"].as_str()?.to_string(),
    ))
}

fn main() {
    let dbc = Path::new(env!("CARGO_MANIFEST_DIR")).join("dbc/abs.dbc");
    let db = Database::from_file(&dbc).unwrap();
    let s = setup(&db);
    // The encoder must produce what the decoder reads back.
    let f = encode_one(&s, &s.commands[0].0, 5, 7);
    assert_eq!(protection::verify(&s.spec, &f), Ok(Some(7)));

    // Instruction counts: `ABSD_CODEC_COUNT=decode:N` (or encode:N) runs only
    // N frames and exits, for `valgrind --tool=callgrind`; the difference of
    // two runs (N and 0) divided by N is instructions per frame.
    if let Ok(spec) = std::env::var("ABSD_CODEC_COUNT") {
        let (what, n) = spec
            .split_once(':')
            .expect("ABSD_CODEC_COUNT=decode:N|encode:N");
        let n: usize = n.parse().expect("N");
        for i in 0..n {
            let k = i % FRAMES;
            if what == "decode" {
                black_box(decode_one(&s, black_box(&s.decode_frames[k])));
            } else {
                let (p, fl, c) = &s.commands[k];
                black_box(encode_one(&s, black_box(p), *fl, *c));
            }
        }
        return;
    }

    let mut c = Criterion::default()
        .warm_up_time(std::time::Duration::from_millis(500))
        .measurement_time(std::time::Duration::from_secs(2))
        .configure_from_args();
    c.bench_function("decode WHEEL_SPEEDS (5 signals), 1 frame", |b| {
        let mut i = 0;
        b.iter(|| {
            i = (i + 1) % FRAMES;
            black_box(decode_one(&s, black_box(&s.decode_frames[i])))
        })
    });
    c.bench_function(
        "encode BRAKE_PRESSURE_CMD (4 p + 4 flags + counter + CRC), 1 frame",
        |b| {
            let mut i = 0;
            b.iter(|| {
                i = (i + 1) % FRAMES;
                let (p, fl, n) = &s.commands[i];
                black_box(encode_one(&s, black_box(p), *fl, *n))
            })
        },
    );
    c.final_summary();

    // Side by side with cantools, in this run.
    let dec = ns_per_frame(|| {
        for f in &s.decode_frames {
            black_box(decode_one(&s, black_box(f)));
        }
    });
    let enc = ns_per_frame(|| {
        for (p, fl, n) in &s.commands {
            black_box(encode_one(&s, black_box(p), *fl, *n));
        }
    });
    println!("absd   decode WHEEL_SPEEDS:       {dec:8.1} ns/frame (target <= 100)");
    println!("absd   encode BRAKE_PRESSURE_CMD: {enc:8.1} ns/frame (target <= 100)");
    match cantools_figures(&s, &dbc) {
        Some((cd, ce, ver)) => {
            println!("cantools {ver} decode:           {cd:8.1} ns/frame");
            println!("cantools {ver} encode (no CRC):  {ce:8.1} ns/frame");
            println!(
                "ratio decode: absd {:.0}x faster than cantools (target >= 100x)",
                cd / dec
            );
            println!(
                "ratio encode: absd {:.0}x faster than cantools (target >= 100x)",
                ce / enc
            );
        }
        None => println!("cantools figures unavailable (python with cantools not found)"),
    }
}
