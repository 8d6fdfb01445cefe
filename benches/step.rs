//! Work per control step, and the same work in Python in the same run.
//!
//! One step = decode the WHEEL_SPEEDS frame (length, alive counter, SNA and
//! range checks, unit conversion), run the supervisor, update the reference
//! speed, run the four controllers and encode the command frame with counter
//! and CRC; every 10th step also decodes VEHICLE_MOTION and DRIVER_BRAKE and
//! builds the three status pages, as at 1 kHz with 10 ms messages. The rear
//! wheels run at 30 % slip so the controllers intervene (the expensive path).
//!
//! Then benches/scripts/python_loop.py does the same work with cantools and
//! python-can message objects (no bus) and the ratio is printed. Run with
//! `cargo bench --bench step`; ABSD_PYTHON selects the interpreter (default:
//! .venv/bin/python, else python3). Target: <= 2 us per step.

mod common;

use absd::runtime::core::{Core, StepContext};
use common::{resolved, root, thread_cpu_ns, Inputs};
use std::path::PathBuf;

struct Bench {
    core: Core,
    inputs: Inputs,
    i: u64,
}

impl Bench {
    fn new() -> Bench {
        let r = resolved(&[]);
        Bench {
            core: Core::new(&r).unwrap(),
            inputs: Inputs::new(&r),
            i: 0,
        }
    }

    #[inline(never)]
    fn step(&mut self) -> u64 {
        let ctx = StepContext {
            bus_up: true,
            ..Default::default()
        };
        let out = self.inputs.step(&mut self.core, self.i, ctx);
        self.i += 1;
        let c = out.command.map_or(0, |f| u64::from(f.data()[0]));
        out.status.iter().flatten().count() as u64 + c
    }
}

use embedded_can::Frame as _;

/// One step, as the only function the instruction count collects.
#[inline(never)]
fn counted_step(b: &mut Bench) -> u64 {
    b.step()
}

/// Process CPU time (user + system) in ns.
fn process_cpu_ns() -> u64 {
    absd::can_io::clock_ns(libc::CLOCK_PROCESS_CPUTIME_ID)
}

/// The daemon's threads (timer-mode loop at 1 kHz and receive thread) on the
/// in-memory bus with no traffic: CPU share of one core over 5 s. This is the
/// host-side companion of benches/scripts/daemon_vm.sh, which measures `absd run`
/// on vcan0 in the VM (where TCG inflates CPU use).
fn idle_timer_cpu() {
    let r = resolved(&[("ABSD__LOOP__TRIGGER", "timer")]);
    let (mut bus, port) = absd::can_io::memory::pair();
    let (tx, rx) = absd::can_io::CanBus::open(&mut bus, &r.plan.filters()).unwrap();
    let run = absd::runtime::daemon::start(&r, bus, tx, rx, Default::default()).unwrap();
    std::thread::sleep(std::time::Duration::from_millis(500));
    let (c0, t0, s0) = (process_cpu_ns(), std::time::Instant::now(), run.steps());
    std::thread::sleep(std::time::Duration::from_secs(5));
    let (c1, wall, s1) = (process_cpu_ns(), t0.elapsed(), run.steps());
    run.shutdown_handle().shutdown();
    let overruns = run
        .counters
        .overruns
        .load(std::sync::atomic::Ordering::Relaxed);
    let _ = run.join();
    let frames = port.drain().len();
    println!(
        "idle timer mode (in-memory bus, no traffic): CPU {:.2} % of one core over {:.1} s, {} steps ({:.0} per s), {overruns} overruns, {frames} status frames",
        (c1 - c0) as f64 / wall.as_nanos() as f64 * 100.0,
        wall.as_secs_f64(),
        s1 - s0,
        (s1 - s0) as f64 / wall.as_secs_f64()
    );
}

fn main() {
    // `cargo bench` passes --bench; `cargo test --benches` runs this once quickly.
    let quick = !std::env::args().any(|a| a == "--bench");
    let mut b = Bench::new();
    // Instruction count: `ABSD_STEP_COUNT=N` runs N steps to warm up, then N
    // steps through `counted_step`, and exits, for `valgrind --tool=callgrind
    // --toggle-collect='*counted_step*'`: the collected Ir over N is
    // instructions per step (benches/scripts/speed_table.py does it).
    if let Ok(n) = std::env::var("ABSD_STEP_COUNT") {
        let n: u64 = n.parse().expect("ABSD_STEP_COUNT=N");
        let mut sink = 0u64;
        for _ in 0..n {
            sink = sink.wrapping_add(b.step());
        }
        for _ in 0..n {
            sink = sink.wrapping_add(counted_step(std::hint::black_box(&mut b)));
        }
        assert!(
            b.core.report[2].intervening,
            "the rear wheels are being controlled"
        );
        println!("{n} counted steps (sink {})", sink % 10);
        return;
    }
    let n: u64 = if quick { 1_000 } else { 200_000 };
    let rounds = if quick { 1 } else { 15 };
    let mut sink = 0u64;
    for _ in 0..n {
        sink = sink.wrapping_add(b.step());
    }
    let mut per_step: Vec<f64> = (0..rounds)
        .map(|_| {
            let t = thread_cpu_ns();
            for _ in 0..n {
                sink = sink.wrapping_add(std::hint::black_box(b.step()));
            }
            (thread_cpu_ns() - t) as f64 / n as f64
        })
        .collect();
    per_step.sort_by(f64::total_cmp);
    let (min, med) = (per_step[0], per_step[per_step.len() / 2]);
    assert!(
        b.core.report[2].intervening,
        "the rear wheels are being controlled"
    );
    println!("rust step (decode + supervise + ref speed + 4 controllers + encode): median {med:.0} ns, min {min:.0} ns CPU time per step ({rounds} rounds of {n}; sink {})", sink % 10);
    if quick {
        return; // a smoke run of a debug build: no verdict
    }
    println!(
        "target <= 2000 ns: {}",
        if med <= 2000.0 { "met" } else { "MISSED" }
    );
    idle_timer_cpu();
    let py = std::env::var("ABSD_PYTHON")
        .ok()
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            let venv = root().join(".venv/bin/python");
            if venv.exists() {
                venv
            } else {
                PathBuf::from("python3")
            }
        });
    let out = std::process::Command::new(&py)
        .arg(root().join("benches/scripts/python_loop.py"))
        .arg(root().join("dbc/abs.dbc"))
        .output();
    match out {
        Ok(o) if o.status.success() => {
            let text = String::from_utf8_lossy(&o.stdout);
            print!("{text}");
            if let Some(us) = text
                .lines()
                .find_map(|l| l.strip_prefix("python step median_us "))
                .and_then(|s| s.split_whitespace().next())
                .and_then(|s| s.parse::<f64>().ok())
            {
                println!("ratio python / rust (median): {:.0}x", us * 1000.0 / med);
            }
        }
        Ok(o) => println!(
            "python loop failed ({}): {}",
            py.display(),
            String::from_utf8_lossy(&o.stderr)
        ),
        Err(e) => println!("python loop not run ({}): {e}", py.display()),
    }
}
