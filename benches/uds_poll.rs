//! The control step's time with and without a diagnostic tester polling the
//! live DIDs at 100 Hz, side by side in one run (issue 19's target "the
//! control loop's step time is unchanged while a tester polls DIDs at
//! 100 Hz").
//!
//! Why it exists: the UDS thread reads what the loop publishes (the
//! `LiveBoard`, a sequence lock, and the `Counters` atomics) while the loop
//! writes them, and shares the machine's two cores with it. This bench shows
//! whether that costs the loop anything. The loop never waits on the reader
//! by design; the figures are the check.
//!
//! One step = what the daemon's loop does per period (control_loop.rs `fn
//! step`), minus the socket: decode the input frames as benches/step.rs does
//! (WHEEL_SPEEDS every step, VEHICLE_MOTION and DRIVER_BRAKE every 10th),
//! `StepContext::with_totals`, `Core::step`, `Core::account`, then
//! `counters.live.publish(&core.live())`, `counters.routine.publish(..)`
//! and the step count. Steps run back to back, not at 1 kHz, so the board is
//! written about a thousand times as often as in the daemon: a harder case
//! for the reader than the real one.
//!
//! Two conditions, alternated in blocks (ABAB..., 20 blocks of 20 000 steps)
//! so that the machine's noise hits both alike: A, no tester; B, a tester
//! thread that every 10 ms calls `uds::Server::handle` with 0x22 FD00..FD08
//! (all the live DIDs) through the daemon's own backend
//! (`Diagnostics::uds_backend`, RAM-only fault memory), which reads the same
//! `Arc<Counters>` the stepping thread publishes to. Each step is timed on
//! the thread's CPU clock and on CLOCK_MONOTONIC; per condition the median,
//! p99, p99.9 and max are printed, with the B/A ratios, the requests
//! answered, the tester's own handle() time, whether the tester ran on the
//! stepping thread's CPU (then it preempted the loop instead of running
//! beside it), the steps that ran while a handle() call did, and the
//! responses whose live values were "not available" (the board's read gave
//! up while the loop kept writing: its retries themselves are not visible
//! from outside). Nothing is asserted on timings: the hosts are shared and
//! noisy. The thread CPU clock is a system call (about 600 ns here,
//! printed), so CPU figures include it; the wall clock is the vDSO's (about
//! 30 ns).
//!
//! Run with `cargo bench --bench uds_poll`; `cargo test --benches` runs a
//! short smoke version.

mod common;

use absd::config::DiagnosticsConfig;
use absd::runtime::core::{Core, StepContext};
use absd::runtime::service::diagnostics::Diagnostics;
use absd::runtime::telemetry::Counters;
use absd::uds::{did, Addressing, Identity, Server, ServerOptions};
use common::{resolved, thread_cpu_ns, Inputs};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;

fn wall_ns() -> u64 {
    absd::can_io::clock_ns(libc::CLOCK_MONOTONIC)
}

/// The loop's side: benches/common's core and frames (benches/step.rs's
/// step), publishing to `counters`.
struct Stepper {
    core: Core,
    inputs: Inputs,
    counters: Arc<Counters>,
    i: u64,
}

impl Stepper {
    fn new(r: &absd::config::Resolved, counters: Arc<Counters>) -> Stepper {
        Stepper {
            core: Core::new(r).unwrap(),
            inputs: Inputs::new(r),
            counters,
            i: 0,
        }
    }

    /// One step as control_loop.rs's `fn step` does it, without the socket.
    #[inline(never)]
    fn step(&mut self) -> u64 {
        let c = &*self.counters;
        let ctx = StepContext::with_totals(c, true, false, false);
        let out = self.inputs.step(&mut self.core, self.i, ctx);
        self.i += 1;
        self.core.account(c, &out);
        c.live.publish(&self.core.live());
        c.routine.publish(out.routine_status);
        c.steps.fetch_add(1, Ordering::Release);
        out.command.map_or(0, |f| u64::from(f.data()[0]))
    }
}

use embedded_can::Frame as _;

/// 0x22 with every live DID.
const REQUEST: [u8; 19] = [
    0x22, 0xFD, 0x00, 0xFD, 0x01, 0xFD, 0x02, 0xFD, 0x03, 0xFD, 0x04, 0xFD, 0x05, 0xFD, 0x06, 0xFD,
    0x07, 0xFD, 0x08,
];

/// What the tester saw in one block.
#[derive(Default)]
struct TesterLog {
    answered: u64,
    /// Responses that were not a whole positive 0x62 with every DID.
    malformed: u64,
    /// Responses with ABS_MODE 0xFF: the backend's `LiveBoard::read`
    /// returned `None` (it gave up while the loop was writing).
    board_unavailable: u64,
    /// (start, end) of each handle() call, CLOCK_MONOTONIC.
    calls: Vec<(u64, u64)>,
    /// Thread CPU time of each handle() call.
    cpu: Vec<u64>,
    /// The CPU each call ran on.
    on_cpu: Vec<i32>,
    /// Of `calls`, those on the CPU the stepping thread was on (filled in
    /// by the stepping side).
    same_cpu: u64,
}

/// ABS_MODE's byte in a positive response to [`REQUEST`], walking the DIDs
/// by their table lengths; `None` if the response is not that.
fn mode_byte(resp: &[u8]) -> Option<u8> {
    let mut at = 1;
    let mut mode = None;
    (resp.first() == Some(&0x62)).then_some(())?;
    for pair in REQUEST[1..].chunks_exact(2) {
        let id = u16::from_be_bytes([pair[0], pair[1]]);
        (resp.get(at..at + 2)? == pair).then_some(())?;
        let len = did::info(id)?.len?;
        if id == did::ABS_MODE {
            mode = resp.get(at + 2).copied();
        }
        at += 2 + len;
    }
    (at == resp.len()).then_some(())?;
    mode
}

/// The tester: one request at once, then every 10 ms (absolute deadlines)
/// until `stop` says so or hangs up.
fn tester(mut server: Server, stop: mpsc::Receiver<()>) -> (Server, TesterLog) {
    let mut log = TesterLog::default();
    let t0 = wall_ns();
    for k in 0u64.. {
        let deadline = t0 + k * 10_000_000;
        let now = wall_ns();
        if deadline > now {
            match stop.recv_timeout(Duration::from_nanos(deadline - now)) {
                Err(mpsc::RecvTimeoutError::Timeout) => {}
                _ => break,
            }
        } else if stop.try_recv().is_ok() {
            break;
        }
        let (c0, w0) = (thread_cpu_ns(), wall_ns());
        let resp = server.handle(&REQUEST, Addressing::Physical, w0);
        let (w1, c1) = (wall_ns(), thread_cpu_ns());
        log.calls.push((w0, w1));
        log.cpu.push(c1 - c0);
        // SAFETY: sched_getcpu has no arguments and no preconditions.
        log.on_cpu.push(unsafe { libc::sched_getcpu() });
        match resp.as_deref().map(mode_byte) {
            Some(Some(m)) => {
                log.answered += 1;
                log.board_unavailable += u64::from(m == 0xFF);
            }
            _ => log.malformed += 1,
        }
    }
    (server, log)
}

/// How long after a handle() call the steps count as "just after" (ns).
const AFTER_NS: u64 = 20_000;

/// One condition's samples.
#[derive(Default)]
struct Samples {
    cpu: Vec<u64>,
    wall: Vec<u64>,
    /// Per block: the median CPU time per step.
    block_medians: Vec<u64>,
}

/// Nearest-rank quantile of sorted `v`.
fn q(v: &[u64], p: f64) -> u64 {
    let n = v.len();
    v[((p * n as f64).ceil() as usize).clamp(1, n) - 1]
}

struct Stats {
    med: u64,
    p99: u64,
    p999: u64,
    max: u64,
}

fn stats(v: &[u64]) -> Stats {
    let mut s = v.to_vec();
    s.sort_unstable();
    Stats {
        med: q(&s, 0.5),
        p99: q(&s, 0.99),
        p999: q(&s, 0.999),
        max: *s.last().unwrap(),
    }
}

fn line(what: &str, s: &Stats) -> String {
    format!(
        "{what}: median {} ns, p99 {} ns, p99.9 {} ns, max {} ns",
        s.med, s.p99, s.p999, s.max
    )
}

fn main() {
    // `cargo bench` passes --bench; `cargo test --benches` runs this once quickly.
    let quick = !std::env::args().any(|a| a == "--bench");
    let (blocks, per_block) = if quick { (4, 2_000) } else { (20, 20_000) };
    let r = resolved(&[]);
    let counters = Arc::new(Counters::default());
    let mut st = Stepper::new(&r, counters.clone());
    let (diagnostics, _) = Diagnostics::open(&DiagnosticsConfig::default(), None, None);
    let identity = Identity {
        software_version: env!("CARGO_PKG_VERSION").into(),
        config_digest: vec![0; 8],
    };
    let backend =
        diagnostics.uds_backend(counters.clone(), identity, Arc::new(AtomicBool::new(false)));
    let mut server = Some(Server::new(Arc::new(backend), ServerOptions::default()));

    // What the two clock reads around a step cost by themselves.
    let overhead: Vec<(u64, u64)> = (0..10_000)
        .map(|_| {
            let (c0, w0) = (thread_cpu_ns(), wall_ns());
            let (w1, c1) = (wall_ns(), thread_cpu_ns());
            (c1 - c0, w1 - w0)
        })
        .collect();
    let mut sink = 0u64;
    for _ in 0..per_block {
        sink = sink.wrapping_add(st.step());
    }

    let (mut a, mut b) = (Samples::default(), Samples::default());
    let mut log = TesterLog::default();
    // B's steps that overlapped a handle() call: (cpu, wall).
    let mut overlapped: Vec<(u64, u64)> = Vec::new();
    // B's steps that began within AFTER_NS after a handle() call ended (on
    // the loop's CPU the tester's run leaves its caches cold): (cpu, wall).
    let mut after: Vec<(u64, u64)> = Vec::new();
    let mut starts = vec![0u64; per_block];
    let mut cpu = vec![0u64; per_block];
    let mut wall = vec![0u64; per_block];
    let mut on_cpu = vec![0i32; per_block];
    let mut migrations = 0u64;
    for block in 0..blocks {
        let with_tester = block % 2 == 1;
        let running = with_tester.then(|| {
            let (stop_tx, stop_rx) = mpsc::channel();
            let s = server.take().unwrap();
            (stop_tx, std::thread::spawn(move || tester(s, stop_rx)))
        });
        for k in 0..per_block {
            let (c0, w0) = (thread_cpu_ns(), wall_ns());
            sink = sink.wrapping_add(std::hint::black_box(st.step()));
            let (w1, c1) = (wall_ns(), thread_cpu_ns());
            starts[k] = w0;
            cpu[k] = c1 - c0;
            wall[k] = w1 - w0;
            // Outside the timed part. SAFETY: no arguments, no preconditions.
            on_cpu[k] = unsafe { libc::sched_getcpu() };
        }
        migrations += on_cpu.windows(2).filter(|w| w[0] != w[1]).count() as u64;
        let into = if with_tester { &mut b } else { &mut a };
        into.cpu.extend_from_slice(&cpu);
        into.wall.extend_from_slice(&wall);
        into.block_medians.push(stats(&cpu).med);
        if let Some((stop, thread)) = running {
            let _ = stop.send(());
            let (s, l) = thread.join().unwrap();
            server = Some(s);
            for (k, (&w0, &w)) in starts.iter().zip(&wall).enumerate() {
                let overlaps = l.calls.iter().any(|&(h0, h1)| w0 < h1 && h0 < w0 + w);
                if overlaps {
                    overlapped.push((cpu[k], w));
                } else if l
                    .calls
                    .iter()
                    .any(|&(_, h1)| h1 <= w0 && w0 < h1 + AFTER_NS)
                {
                    after.push((cpu[k], w));
                }
            }
            // The stepping thread's CPU at its last step that began before
            // each call.
            for (&(h0, _), &c) in l.calls.iter().zip(&l.on_cpu) {
                let k = starts.partition_point(|&w0| w0 <= h0).saturating_sub(1);
                log.same_cpu += u64::from(on_cpu[k] == c);
            }
            log.answered += l.answered;
            log.malformed += l.malformed;
            log.board_unavailable += l.board_unavailable;
            log.calls.extend(l.calls);
            log.cpu.extend(l.cpu);
        }
    }
    assert!(
        st.core.report[2].intervening,
        "the rear wheels are being controlled"
    );

    let ov_c: Vec<u64> = overhead.iter().map(|o| o.0).collect();
    let ov_w: Vec<u64> = overhead.iter().map(|o| o.1).collect();
    println!(
        "uds_poll: {blocks} blocks of {per_block} steps, A (no tester) and B (0x22 FD00..FD08 every 10 ms) alternating; sink {}",
        sink % 10
    );
    println!(
        "clock reads alone (included in every step below): thread CPU median {} ns, wall median {} ns",
        stats(&ov_c).med,
        stats(&ov_w).med
    );
    let (ac, aw, bc, bw) = (stats(&a.cpu), stats(&a.wall), stats(&b.cpu), stats(&b.wall));
    println!("{}", line("A thread CPU per step", &ac));
    println!("{}", line("B thread CPU per step", &bc));
    println!("{}", line("A wall per step      ", &aw));
    println!("{}", line("B wall per step      ", &bw));
    let ratio = |x: u64, y: u64| x as f64 / y as f64;
    println!(
        "B/A thread CPU: median {:.3}, p99 {:.3}; B/A wall: median {:.3}, p99 {:.3}",
        ratio(bc.med, ac.med),
        ratio(bc.p99, ac.p99),
        ratio(bw.med, aw.med),
        ratio(bw.p99, aw.p99)
    );
    println!(
        "block medians (thread CPU, ns): A {:?}; B {:?}",
        a.block_medians, b.block_medians
    );
    let durations: Vec<u64> = log.calls.iter().map(|&(h0, h1)| h1 - h0).collect();
    if durations.is_empty() {
        println!("tester: no request sent");
    } else {
        let (hw, hc) = (stats(&durations), stats(&log.cpu));
        println!(
            "tester: {} requests answered ({} sent, {} malformed); handle() wall median {} ns, max {} ns; thread CPU median {} ns",
            log.answered,
            log.calls.len(),
            log.malformed,
            hw.med,
            hw.max,
            hc.med
        );
        println!(
            "tester on the stepping thread's CPU (it had to take the loop's core): {} of {} calls; the stepping thread changed CPU {migrations} times",
            log.same_cpu,
            log.calls.len()
        );
    }
    println!(
        "live board: {} of {} responses had no live values (LiveBoard::read gave up; its retries are not observable)",
        log.board_unavailable, log.answered
    );
    if overlapped.is_empty() {
        println!("B steps that overlapped a handle() call: none");
    } else {
        let oc: Vec<u64> = overlapped.iter().map(|o| o.0).collect();
        let ow: Vec<u64> = overlapped.iter().map(|o| o.1).collect();
        let (oc, ow) = (stats(&oc), stats(&ow));
        println!(
            "B steps that overlapped a handle() call: {}; thread CPU median {} ns, max {} ns; wall median {} ns, max {} ns",
            overlapped.len(),
            oc.med,
            oc.max,
            ow.med,
            ow.max
        );
    }
    if after.is_empty() {
        println!("B steps that began within {AFTER_NS} ns after a handle() call: none");
    } else {
        let (ac, aw): (Vec<u64>, Vec<u64>) = after.iter().copied().unzip();
        let (ac, aw) = (stats(&ac), stats(&aw));
        println!(
            "B steps that began within {AFTER_NS} ns after a handle() call: {}; thread CPU median {} ns, max {} ns; wall median {} ns, max {} ns",
            after.len(),
            ac.med,
            ac.max,
            aw.med,
            aw.max
        );
    }
    drop(server);
    let _ = diagnostics.finish();
}
