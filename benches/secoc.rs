//! SecOC cost per frame against the control step's budget: sign a
//! BRAKE_PRESSURE_CMD and verify a WHEEL_SPEEDS frame of dbc/abs-secoc.dbc
//! (AES-128-CMAC over data ID + 16-byte payload + freshness, 32-bit MAC), next
//! to the CRC-8 protection of the same frame in the same run.
//!
//! Per 1 ms step absd verifies 1.2 input frames (WHEEL_SPEEDS every step,
//! VEHICLE_MOTION and DRIVER_BRAKE every 10th) and signs 1.3 (the command, and
//! three status pages every 10th): the "per step" line adds those up.
//!
//! Run: `cargo bench --bench secoc`. Instructions per frame: run the bench
//! binary under `valgrind --tool=callgrind` with `ABSD_SECOC_COUNT=sign:N`
//! (or `verify:N`, `crc:N`) and with N = 0, subtract, divide by N.

use absd::dbc::Database;
use absd::protection::{self, secoc};
use criterion::Criterion;
use std::hint::black_box;
use std::path::Path;

const FRAMES: usize = 1024;

fn main() {
    let db = Database::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("dbc/abs-secoc.dbc"))
        .unwrap();
    let cmd = db.message_by_name("BRAKE_PRESSURE_CMD").unwrap().clone();
    let ws = db.message_by_name("WHEEL_SPEEDS").unwrap().clone();
    let auth = secoc::Authenticator::new(&secoc::SecOcKey::from_bytes([0x42; 16]));
    let (cs, ce) = (cmd.secoc.unwrap(), cmd.e2e.unwrap());
    let wsec = ws.secoc.unwrap();
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut next = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    let payloads: Vec<[u8; 16]> = (0..FRAMES)
        .map(|_| {
            let mut d = [0u8; 16];
            d[..8].copy_from_slice(&next().to_le_bytes());
            d
        })
        .collect();
    // Authentic WHEEL_SPEEDS frames with freshness 1..=FRAMES, verified in order
    // (a fresh receiver per pass, so every one is accepted).
    let ws_frames: Vec<[u8; 16]> = payloads
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let mut d = *p;
            secoc::protect(&auth, &wsec, None, &mut d, i as u64 + 1);
            d
        })
        .collect();
    let sign = |d: &mut [u8; 16], fv: u64| {
        protection::protect_counter(&ce, d, fv as u8);
        secoc::protect(&auth, &cs, ce.crc, d, fv);
        protection::protect_crc(&ce, d);
    };
    let crc_only = |d: &mut [u8; 16], c: u8| protection::protect(&ce, d, c);
    {
        let mut rx = secoc::FreshnessCheck::default();
        for f in &ws_frames {
            rx.verify(&auth, &wsec, None, f, 1).expect("authentic");
        }
    }

    if let Ok(spec) = std::env::var("ABSD_SECOC_COUNT") {
        let (what, n) = spec
            .split_once(':')
            .expect("ABSD_SECOC_COUNT=sign|verify|crc:N");
        let n: usize = n.parse().expect("N");
        let mut rx = secoc::FreshnessCheck::default();
        for i in 0..n {
            let k = i % FRAMES;
            let mut d = payloads[k];
            match what {
                "sign" => sign(&mut d, i as u64 + 1),
                "crc" => crc_only(&mut d, i as u8),
                _ => {
                    if k == 0 {
                        rx = secoc::FreshnessCheck::default();
                    }
                    let _ = black_box(rx.verify(&auth, &wsec, None, black_box(&ws_frames[k]), 1));
                }
            }
            black_box(d);
        }
        return;
    }

    let mut c = Criterion::default()
        .warm_up_time(std::time::Duration::from_millis(500))
        .measurement_time(std::time::Duration::from_secs(2))
        .configure_from_args();
    let mut g = c.benchmark_group("per frame");
    g.bench_function("CRC-8 + counter only (BRAKE_PRESSURE_CMD, 16 B)", |b| {
        let mut i = 0;
        b.iter(|| {
            i = (i + 1) % FRAMES;
            let mut d = payloads[i];
            crc_only(&mut d, i as u8);
            black_box(d)
        })
    });
    g.bench_function("sign: counter + freshness + CMAC-32 + CRC-8", |b| {
        let mut i = 0u64;
        b.iter(|| {
            i += 1;
            let mut d = payloads[i as usize % FRAMES];
            sign(&mut d, i);
            black_box(d)
        })
    });
    g.bench_function("verify: freshness + CMAC-32 (WHEEL_SPEEDS)", |b| {
        let mut i = 0;
        let mut rx = secoc::FreshnessCheck::default();
        b.iter(|| {
            if i == 0 {
                rx = secoc::FreshnessCheck::default();
            }
            let r = rx.verify(&auth, &wsec, None, black_box(&ws_frames[i]), 1);
            i = (i + 1) % FRAMES;
            black_box(r)
        })
    });
    g.finish();
    c.final_summary();
}
