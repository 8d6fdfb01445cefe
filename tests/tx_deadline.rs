//! The transmit path with deadlines (issue 18, item 2) on the in-memory bus:
//! a port that drains slower than the loop never makes absd send a command
//! late, drops are counted, the status yields, and absd still controls once
//! the port drains again.
//!
//! The memory bus's transmit half models the port (`TestPort::set_tx_port`):
//! a bounded queue that refuses with ENOBUFS, and one frame leaving at most
//! every `interval`, at once on an idle port (a one-frame token bucket, as
//! the guest's tbf qdisc); each frame's echo reaches the daemon when it
//! leaves, and the test sees when each frame was queued and when it left.
//! A feeder thread plays the car at 1 kHz on the wall clock, the front-left
//! wheel slipping 30 % under the driver's 100 bar, as in live_bus.rs.

use crate::support::*;

use absd::can_io::memory::{self, Departure, Injector};
use absd::can_io::{BusError, CanBus, CanTx};
use absd::runtime::daemon::tx_path::{DROPS_FOR_FLT_BUS, ECHO_LOST_PERIODS};
use absd::runtime::daemon::{start, Running, StartOptions};
use std::sync::atomic::{AtomicBool, Ordering::*};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

const R: f64 = 0.31;
const V: f64 = 20.0;
const DRIVER: f64 = 100.0;
const PERIOD_NS: u64 = 1_000_000;
/// 156 frames/s: the tbf qdisc.
const SLOW: Duration = Duration::from_micros(6_400);

/// One wall-clock test at a time (see live_bus.rs: a starved feeder is a
/// real silence of the car, not what these tests are about).
fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// The car at 1 kHz until dropped.
struct Feeder {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Feeder {
    fn start(inj: Injector) -> Feeder {
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let thread = std::thread::spawn(move || {
            let t0 = std::time::Instant::now();
            let mut k = 0u64;
            while !s.load(Acquire) {
                let c = (k & 15) as u8;
                if k.is_multiple_of(10) {
                    let slow = ((k / 10) & 15) as u8;
                    inj.send(vehicle_motion(V, -5.0, slow));
                    inj.send(driver_brake(DRIVER, true, slow));
                }
                let fl = V * 0.7 / R;
                inj.send(wheel_speeds(
                    [Some(fl), Some(V / R), Some(V / R), Some(V / R)],
                    c,
                ));
                k += 1;
                let next = t0 + Duration::from_millis(k);
                if let Some(d) = next.checked_duration_since(std::time::Instant::now()) {
                    std::thread::sleep(d);
                }
            }
        });
        Feeder {
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for Feeder {
    fn drop(&mut self) {
        self.stop.store(true, Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn is_command(d: &Departure) -> bool {
    d.frame.raw_id() == 0x100
}

fn controlling(d: &Departure) -> bool {
    let c = decode_command(&d.frame);
    c.abs[0] && c.bar[0] < DRIVER - 0.5
}

/// Commands that left more than one period after absd queued them.
fn late(ds: &[Departure]) -> Vec<u64> {
    ds.iter()
        .filter(|d| is_command(d) && d.left_ns - d.queued_ns > PERIOD_NS)
        .map(|d| d.left_ns - d.queued_ns)
        .collect()
}

fn counters(run: &Running) -> (u64, u64, u64, u64) {
    let c = &run.counters;
    (
        c.commands_sent.load(Relaxed),
        c.commands_dropped.load(Relaxed),
        c.status_dropped.load(Relaxed),
        c.tx_errors.load(Relaxed),
    )
}

/// The memory bus's port itself (no daemon): a slow port queues, makes the
/// queued frames wait one interval each, and refuses when its queue is
/// full: what the gate is for.
#[test]
fn the_slow_port_model_queues_refuses_and_echoes() {
    let (mut bus, port) = memory::pair();
    let (mut tx, _rx) = bus.open(&[]).unwrap();
    port.set_tx_port(4, SLOW);
    let f = wheel_speeds([Some(1.0); 4], 0);
    // The first leaves at once (an idle port), the next four fill the queue.
    for _ in 0..5 {
        tx.send(&f).unwrap();
    }
    let refused = tx.send(&f).unwrap_err();
    assert!(matches!(refused, BusError::Busy { errno } if errno == libc::ENOBUFS));
    assert!(refused.is_busy());
    assert!(!refused.needs_reopen());
    let e = tx.poll_echo().expect("the first frame's echo");
    assert_eq!(e.raw_id, 0x0A0);
    assert!(tx.poll_echo().is_none(), "the others have not left yet");
    std::thread::sleep(SLOW * 4 + Duration::from_millis(2));
    let mut n = 1;
    while tx.poll_echo().is_some() {
        n += 1;
    }
    assert_eq!(n, 5);
    let ds = port.departures();
    assert_eq!(ds.len(), 5);
    // Without a gate before it, the last of five frames queued in one go
    // leaves four intervals (25.6 ms) after it was queued.
    let waited = ds[4].left_ns - ds[4].queued_ns;
    assert!(
        waited >= 4 * SLOW.as_nanos() as u64 - 1_000_000,
        "the fifth waited {waited} ns"
    );
}

/// The figure on the memory bus: a 1 kHz loop on a 156 frames/s
/// port for a second, then the port drains again.
#[test]
fn a_slow_port_gets_no_late_command_and_absd_controls_once_it_drains() {
    let _serial = one_at_a_time();
    let r = frame_config();
    let (mut bus, port) = memory::pair();
    let (tx, rx) = bus.open(&r.plan.filters()).unwrap();
    let run = start(&r, bus, tx, rx, StartOptions::default()).expect("daemon starts");
    let feeder = Feeder::start(port.injector());

    // The port keeps up: absd controls the slipping wheel and drops nothing.
    std::thread::sleep(Duration::from_millis(300));
    let fast = port.departures();
    let (_, dropped0, status_dropped0, _) = counters(&run);
    assert!(fast.iter().any(|d| is_command(d) && controlling(d)));
    assert_eq!(dropped0, 0, "a port that keeps up drops no command");
    assert_eq!(status_dropped0, 0);
    assert!(
        late(&fast).is_empty(),
        "late on a fast port: {:?}",
        late(&fast)
    );

    // 156 frames/s against a 1 kHz loop, for a second.
    let steps0 = run.counters.steps.load(Relaxed);
    port.set_tx_port(4, SLOW);
    std::thread::sleep(Duration::from_secs(1));
    let slow_steps = run.counters.steps.load(Relaxed) - steps0;
    let slow = port.departures();
    let (sent1, dropped1, status_dropped1, tx_errors1) = counters(&run);
    let commands: Vec<&Departure> = slow.iter().filter(|d| is_command(d)).collect();
    // The port's rate is learned from the one command that waited for it
    // at the onset; after that none waits more than a period.
    let late_slow = late(&slow);
    assert!(
        late_slow.len() <= 1,
        "commands that left more than a period after they were queued: {late_slow:?}"
    );
    assert!(
        commands.len() >= 60,
        "{} commands in a second on a 156 frames/s port",
        commands.len()
    );
    assert!(
        commands.iter().filter(|d| controlling(d)).count() >= commands.len() / 2,
        "absd keeps controlling on the slow port"
    );
    // At most 157 of the second's steps found the port free; the others
    // dropped their command and counted it.
    assert!(
        dropped1 + 160 > slow_steps && slow_steps > 300,
        "dropped commands are counted: {dropped1} of {slow_steps} steps"
    );
    assert!(status_dropped1 > status_dropped0, "the status yields");
    assert_eq!(tx_errors1, 0, "a drop is not an I/O error");
    // Nothing queued waits behind a status page: every status page that
    // left did so after the command queued with it.
    let statuses = slow.iter().filter(|d| !is_command(d)).count();
    assert!(
        statuses * 4 <= commands.len() + 8,
        "status pages took the port's slots: {statuses} against {} commands",
        commands.len()
    );

    // The port drains again: absd keeps controlling while it finds the
    // port's full rate again, and within 300 ms it sends every step's
    // command, nothing dropped (counted against the steps the loop ran:
    // a busy host runs fewer than the wall clock's).
    port.set_tx_port(0, Duration::ZERO);
    std::thread::sleep(Duration::from_millis(300));
    let recovering = port.departures();
    let (sent2, dropped2, ..) = counters(&run);
    let steps2 = run.counters.steps.load(Relaxed);
    std::thread::sleep(Duration::from_millis(300));
    let drained = port.departures();
    let (sent3, dropped3, ..) = counters(&run);
    let steps = run.counters.steps.load(Relaxed) - steps2;
    assert!(recovering.iter().any(|d| is_command(d) && controlling(d)));
    assert_eq!(dropped3, dropped2, "drops once the port drains again");
    let n = drained.iter().filter(|d| is_command(d)).count() as u64;
    assert!(
        steps > 100 && n + 2 >= steps && sent3 - sent2 + 2 >= steps,
        "{n} commands left in {steps} steps once the port drains (sent {sent1} -> {sent2} -> {sent3})"
    );
    assert!(drained
        .iter()
        .filter(|d| is_command(d))
        .all(|d| controlling(d) || decode_command(&d.frame).bar[0] <= DRIVER));
    assert!(late(&drained).is_empty());

    drop(feeder);
    run.shutdown_handle().shutdown();
    let c = run.counters.clone();
    let hist = run.join();
    let all = port.departures();
    let (sent, dropped, ..) = (
        c.commands_sent.load(Relaxed),
        c.commands_dropped.load(Relaxed),
    );
    // Every step either withheld its command, sent it or dropped it, and
    // every command sent left.
    assert_eq!(
        sent + dropped + c.commands_withheld.load(Relaxed),
        c.steps.load(Relaxed)
    );
    let left = fast.len() + slow.len() + recovering.len() + drained.len() + all.len();
    let left_commands = [&fast, &slow, &recovering, &drained, &all]
        .iter()
        .flat_map(|v| v.iter())
        .filter(|d| is_command(d))
        .count() as u64;
    assert!(left > 0);
    assert_eq!(left_commands, sent);
    // The trigger-to-echo latency is recorded for the commands that left.
    assert!(hist.tx_latency.len() + 2 >= sent && hist.tx_latency.len() <= sent);
}

/// A port that stops draining: the one frame queued never comes back, the
/// gate forgets it after ECHO_LOST_PERIODS and tries again, the full queue
/// refuses (ENOBUFS): drops, not I/O errors, FLT_BUS once they persist,
/// and no frame leaves while the port is stuck.
#[test]
fn a_stuck_port_refuses_drops_are_counted_and_make_flt_bus() {
    let _serial = one_at_a_time();
    let r = frame_config();
    let (mut bus, port) = memory::pair();
    let (tx, rx) = bus.open(&r.plan.filters()).unwrap();
    let run = start(&r, bus, tx, rx, StartOptions::default()).expect("daemon starts");
    let feeder = Feeder::start(port.injector());
    std::thread::sleep(Duration::from_millis(200));
    let _ = port.departures();
    let c = &run.counters;
    let steps0 = c.steps.load(Relaxed);
    let dropped0 = c.commands_dropped.load(Relaxed);
    port.set_tx_port(1, Duration::from_secs(30));
    let stuck = Duration::from_nanos(ECHO_LOST_PERIODS * PERIOD_NS * 3);
    std::thread::sleep(stuck);
    let left = port.departures();
    assert!(
        left.len() <= 5,
        "at most the step in flight at the stall left: {}",
        left.len()
    );
    assert!(c.echoes_lost.load(Relaxed) >= 1, "the lost echo is counted");
    let dropped = c.commands_dropped.load(Relaxed);
    // Nearly every step of the stall dropped its command (counted against
    // the steps the loop ran, not the wall clock: a busy host runs fewer).
    let steps = c.steps.load(Relaxed) - steps0;
    assert!(
        (dropped - dropped0) as f64 > 0.8 * steps as f64 && steps > 50,
        "{} of {steps} steps dropped their command",
        dropped - dropped0
    );
    assert_eq!(c.tx_errors.load(Relaxed), 0);
    // FLT_BUS: the port drains again; the next status page reports the
    // drops that persisted (DROPS_FOR_FLT_BUS in a row).
    assert!(dropped >= u64::from(DROPS_FOR_FLT_BUS));
    port.set_tx_port(0, Duration::ZERO);
    let deadline = std::time::Instant::now() + Duration::from_millis(200);
    let mut flt_bus = false;
    while std::time::Instant::now() < deadline && !flt_bus {
        flt_bus = port
            .drain()
            .iter()
            .filter(|f| f.raw_id() == 0x110)
            .filter_map(|f| decode_status(f).1)
            .any(|p| p.flt_bus);
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(flt_bus, "persisting drops latch FLT_BUS");
    drop(feeder);
    run.shutdown_handle().shutdown();
    let _ = run.join();
}

/// A status page the gate dropped takes nothing with it: the core keeps
/// what the page latched (here a rejected input frame, FLT_RX_REJECT) for
/// the next page that goes, which without `status_not_sent` would not say
/// it (the finding of issue 18's transmit gate).
#[test]
fn a_dropped_status_page_keeps_its_latches_for_the_next() {
    use absd::runtime::core::{Core, StepContext};
    use absd::runtime::snapshot::Snapshot;
    let r = frame_config();
    let flags_after_drop = |give_back: bool| -> (bool, bool) {
        let mut core = Core::new(&r).unwrap();
        let snap = Snapshot::default();
        let mut pages = vec![];
        let mut dropped = false;
        for k in 0..400u64 {
            core.read_inputs(&snap);
            let ctx = StepContext {
                bus_up: true,
                // One input frame rejected at 50 ms.
                rx_rejected_total: u64::from(k >= 50),
                ..Default::default()
            };
            let out = core.step(k * PERIOD_NS, ctx, &mut |_| {});
            if !out.status_due || k < 50 {
                continue;
            }
            let p0 = out.status[0].map(|f| decode_status(&f).1.unwrap());
            let p0 = p0.expect("page 0 built");
            if !dropped {
                // The first page after the rejection: dropped by the gate.
                assert!(p0.flt_rx_reject, "the page built says it");
                dropped = true;
                if give_back {
                    core.status_not_sent();
                }
                continue;
            }
            pages.push(p0.flt_rx_reject);
            if pages.len() == 2 {
                break;
            }
        }
        (pages[0], pages[1])
    };
    assert_eq!(
        flags_after_drop(true),
        (true, false),
        "the next page says it once, then the latch clears"
    );
    assert_eq!(
        flags_after_drop(false),
        (false, false),
        "without status_not_sent the rejection is lost with the page"
    );
}
