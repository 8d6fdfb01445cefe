//! absd on a bus that is live before it starts, and stays live through a
//! stall, a restart and a reload (issue 16), in frame and in timer mode, on
//! the in-memory bus.
//!
//! A feeder thread plays the car: WHEEL_SPEEDS every 1 ms, VEHICLE_MOTION and
//! DRIVER_BRAKE every 10 ms, correct CRCs and consecutive alive counters,
//! on the wall clock; every frame is stamped when it is sent, as the kernel
//! stamps a frame when it arrives. The front-left wheel slips (30 % against
//! a 20 m/s ground speed) under the driver's 100 bar, so an ABS that
//! controls must flag that wheel and command it less than the driver's
//! pressure. Each test asserts exactly that, within a stated time, and that
//! no input message was judged compromised (status page 0: FLT_RX_INTEGRITY
//! and CNT_RX_INTEGRITY stay 0): sending frames is not enough.

use crate::support;

use absd::can_io::memory::{self, Injector, TestPort};
use absd::can_io::CanBus;
use absd::config::Resolved;
use absd::runtime::daemon::{start, ReloadOutcome, Running, StartOptions};
use embedded_can::Frame as _;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::*};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use support::*;

const R: f64 = 0.31;
const V: f64 = 20.0;
const DRIVER: f64 = 100.0;
/// What "controlling" must be reached within, from the first command.
const CONTROL_WITHIN: Duration = Duration::from_millis(100);
/// Once controlling, the longest time without a controlling command.
const MAX_GAP: Duration = Duration::from_millis(50);

/// One wall-clock test at a time: each runs a feeder thread and a daemon's
/// threads on the wall clock, and the test harness would otherwise run all
/// of them at once on this machine's two cores, where a starved feeder is a
/// real silence of the car's wheel speeds (a timeout), not what these tests
/// are about.
fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// The car: a thread sending the inputs at their cycles until stopped.
struct Feeder {
    stop: Arc<AtomicBool>,
    /// Slip of the front-left wheel (f64 bits); the others roll freely.
    slip: Arc<AtomicU64>,
    thread: Option<JoinHandle<u64>>,
}

impl Feeder {
    /// Starts sending; the counters start mid-sequence, as a car's do.
    fn start(inj: Injector) -> Feeder {
        Feeder::start_with(inj, false, 0)
    }

    /// `every_wheel`: all four wheels slip (as under ABS mid-stop), not only
    /// the front-left; `ground_after_ms`: VEHICLE_MOTION (the ground speed)
    /// only from that many milliseconds on, after the wheel speeds.
    fn start_with(inj: Injector, every_wheel: bool, ground_after_ms: u64) -> Feeder {
        Feeder::start_car(inj, every_wheel, ground_after_ms, (V, DRIVER), (7, 11))
    }

    /// The car at ground speed `v` under the driver's `driver` bar, its
    /// alive counters starting at `counters` (WHEEL_SPEEDS, then the 10 ms
    /// messages).
    fn start_car(
        inj: Injector,
        every_wheel: bool,
        ground_after_ms: u64,
        (v, driver): (f64, f64),
        counters: (u8, u8),
    ) -> Feeder {
        let stop = Arc::new(AtomicBool::new(false));
        let slip = Arc::new(AtomicU64::new(0.3f64.to_bits()));
        let (s, sl) = (stop.clone(), slip.clone());
        let thread = std::thread::spawn(move || {
            let t0 = Instant::now();
            let (mut k, (mut ws, mut slow)) = (0u64, counters);
            while !s.load(Acquire) {
                if k.is_multiple_of(10) {
                    if k >= ground_after_ms {
                        inj.send(vehicle_motion(v, -5.0, slow));
                    }
                    inj.send(driver_brake(driver, true, slow));
                    slow = (slow + 1) & 15;
                }
                let fl = v * (1.0 - f64::from_bits(sl.load(Relaxed))) / R;
                let other = if every_wheel { fl } else { v / R };
                inj.send(wheel_speeds(
                    [Some(fl), Some(other), Some(other), Some(other)],
                    ws,
                ));
                ws = (ws + 1) & 15;
                k += 1;
                // The next 1 ms boundary; a car that is late does not burst.
                let next = t0 + Duration::from_millis(k);
                match next.checked_duration_since(Instant::now()) {
                    Some(d) => std::thread::sleep(d),
                    None if Instant::now() - next > Duration::from_millis(5) => {
                        k = t0.elapsed().as_millis() as u64;
                    }
                    None => {}
                }
            }
            k
        });
        Feeder {
            stop,
            slip,
            thread: Some(thread),
        }
    }

    /// Stops sending; returns the alive counters the next frames would
    /// have carried (WHEEL_SPEEDS, then the 10 ms messages).
    fn stop(mut self, counters: (u8, u8)) -> (u8, u8) {
        self.stop.store(true, Release);
        let k = self.thread.take().map_or(0, |t| t.join().unwrap());
        let step = |c: u8, n: u64| ((u64::from(c) + n) & 15) as u8;
        (step(counters.0, k), step(counters.1, k.div_ceil(10)))
    }

    fn set_slip(&self, slip: f64) {
        self.slip.store(slip.to_bits(), Relaxed);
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

/// What the daemon sent, with when the test received it.
#[derive(Default)]
struct Seen {
    commands: Vec<(Instant, Command)>,
    integrity_flagged: usize,
    integrity_count: u64,
    status_pages: usize,
    /// (when, FLT_RX_INTEGRITY, CNT_RX_INTEGRITY) at every change, for the messages.
    integrity_changes: Vec<(Instant, u64, u64)>,
    /// The driver's pressure when it is not [`DRIVER`].
    driver: Option<f64>,
    /// (when, FLT_BUS) of every status page 0.
    bus_flags: Vec<(Instant, bool)>,
}

impl Seen {
    /// Commands that control the slipping wheel: flagged and below the driver.
    fn controlling(&self, c: &Command) -> bool {
        c.abs[0] && c.bar[0] < self.driver() - 0.5
    }

    fn driver(&self) -> f64 {
        self.driver.unwrap_or(DRIVER)
    }

    fn first_command(&self) -> Option<Instant> {
        self.commands.first().map(|c| c.0)
    }

    fn first_controlling_after(&self, t: Instant) -> Option<Instant> {
        self.commands
            .iter()
            .find(|(at, c)| *at >= t && self.controlling(c))
            .map(|c| c.0)
    }

    /// The longest time after `t` without a command that controls the
    /// slipping wheel (the static feed never answers the controller, so its
    /// law swings; an ABS that has stopped controlling shows a long gap).
    fn longest_gap_after(&self, t: Instant) -> Duration {
        let mut last = t;
        let mut gap = Duration::ZERO;
        for (at, c) in self.commands.iter().filter(|(at, _)| *at >= t) {
            if self.controlling(c) {
                gap = gap.max(*at - last);
                last = *at;
            }
        }
        let end = self.commands.last().map_or(t, |c| c.0);
        gap.max(end.saturating_duration_since(last))
    }

    fn assert_never_above_driver(&self) {
        for (_, c) in &self.commands {
            assert!(
                c.bar.iter().all(|&p| p <= self.driver() + 1e-9),
                "a command above the driver's pressure: {c:?}"
            );
        }
    }
}

/// Collects what the daemon sends for `d`.
fn watch(port: &TestPort, d: Duration, seen: &mut Seen) {
    let end = Instant::now() + d;
    while let Some(left) = end.checked_duration_since(Instant::now()) {
        let Some(f) = port.recv(left) else { break };
        let at = Instant::now();
        match f.raw_id() {
            0x100 => seen.commands.push((at, decode_command(&f))),
            0x110 => {
                let d = f.data();
                seen.status_pages += 1;
                if unpack(d, 0, 2) == 0 {
                    seen.bus_flags.push((at, unpack(d, 18, 1) == 1));
                    let (flt, cnt) = (unpack(d, 22, 1), unpack(d, 48, 4));
                    seen.integrity_flagged += usize::from(flt == 1);
                    seen.integrity_count = seen.integrity_count.max(cnt);
                    if seen
                        .integrity_changes
                        .last()
                        .is_none_or(|c| (c.1, c.2) != (flt, cnt))
                    {
                        seen.integrity_changes.push((at, flt, cnt));
                    }
                }
            }
            _ => {}
        }
    }
}

/// The test config in `trigger` mode, with a 50 ms wheel-speed timeout
/// (the test config's is 5 ms): a feeder thread on a shared host can stall
/// that long, and a timeout releases the wheel, which these tests would
/// take for a loss of control (or a reload refusal that did not happen).
/// What they are about is the judgement of live traffic, not timeouts.
fn config(trigger: &str) -> Resolved {
    config_with(trigger, &[])
}

/// [`config`] with more dotted-key overrides.
fn config_with(trigger: &str, more: &[(&str, &str)]) -> Resolved {
    let mut keys = vec![
        ("loop.trigger", trigger),
        ("supervisor.wheel_speed_timeout_periods", "50"),
    ];
    keys.extend_from_slice(more);
    test_config(&keys)
}

/// A bus whose feeder has been sending for `live_for` since the socket
/// was bound (the frames of that time are queued), then absd started on it;
/// `kernel_stamps`: frames carry their arrival time (else their read time).
fn start_on_live_bus(
    r: &Resolved,
    live_for: Duration,
    kernel_stamps: bool,
) -> (TestPort, Feeder, Running) {
    start_on_live_bus_slipping(r, live_for, kernel_stamps, 0.3)
}

/// [`start_on_live_bus`] with the front-left wheel at `slip` from the
/// first frame on.
fn start_on_live_bus_slipping(
    r: &Resolved,
    live_for: Duration,
    kernel_stamps: bool,
    slip: f64,
) -> (TestPort, Feeder, Running) {
    let (mut bus, port) = memory::pair();
    port.stamp_on_read(!kernel_stamps);
    let (tx, rx) = bus.open(&r.plan.filters()).unwrap();
    let feeder = Feeder::start(port.injector());
    feeder.set_slip(slip);
    std::thread::sleep(live_for);
    let run = start(r, bus, tx, rx, StartOptions::default()).expect("daemon starts");
    (port, feeder, run)
}

/// Asserts the daemon controls within [`CONTROL_WITHIN`] of its first
/// command and keeps controlling, without a compromise; returns the time to
/// control.
fn assert_controls(seen: &Seen, what: &str) -> Duration {
    seen.assert_never_above_driver();
    let first = seen
        .first_command()
        .unwrap_or_else(|| panic!("{what}: no command at all"));
    let ctl = seen
        .first_controlling_after(first)
        .unwrap_or_else(|| panic!("{what}: never controlled the slipping wheel"));
    let took = ctl - first;
    assert!(
        took <= CONTROL_WITHIN,
        "{what}: controlling {took:?} after the first command (limit {CONTROL_WITHIN:?})"
    );
    let gap = seen.longest_gap_after(ctl);
    assert!(
        gap <= MAX_GAP,
        "{what}: {gap:?} without a controlling command after the first one (limit {MAX_GAP:?})"
    );
    assert!(seen.status_pages > 0, "{what}: no status");
    assert_eq!(
        (seen.integrity_flagged, seen.integrity_count),
        (0, 0),
        "{what}: an input message was judged compromised"
    );
    took
}

fn started_on_a_live_bus_controls(trigger: &str, kernel_stamps: bool) {
    let r = config(trigger);
    // ~150 ms of set-up with the bus live: that many frames queue first.
    let (port, _feeder, run) = start_on_live_bus(&r, Duration::from_millis(150), kernel_stamps);
    let mut seen = Seen::default();
    watch(&port, Duration::from_millis(400), &mut seen);
    let took = assert_controls(&seen, &format!("{trigger} mode, started on a live bus"));
    println!("{trigger} mode: controlling {took:?} after the first command");
    drop(run);
}

/// absd (re)started while the driver's pressure has locked a wheel: the
/// locked wheel reads 0 while the others turn. That is a wheel to release,
/// not a sensor to distrust before it has ever been seen: a wheel whose
/// first samples read 0 must be acquired and controlled like any other
/// (an open sensor is still found, as `Open`, once absd has released it).
/// Before the fix absd held such a wheel's samples until the others slowed
/// below the "turning" speed: it never controlled the rest of the stop
/// (the e2e restart mid-stop, controlling again only after 1.19 s).
fn started_with_a_locked_wheel_controls(trigger: &str) {
    let r = config(trigger);
    let (port, feeder, run) = start_on_live_bus_slipping(&r, Duration::from_millis(20), true, 1.0);
    let mut seen = Seen::default();
    // The wheel stays locked until absd first releases it, then spins up
    // within 20 ms to the 30 % slip the feeder holds (faster than a tyre
    // could would be an erratic sensor).
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(200) && seen.first_controlling_after(t0).is_none() {
        watch(&port, Duration::from_millis(2), &mut seen);
    }
    for i in 1..=20 {
        feeder.set_slip(1.0 - 0.7 * f64::from(i) / 20.0);
        watch(&port, Duration::from_millis(1), &mut seen);
    }
    watch(&port, Duration::from_millis(300), &mut seen);
    drop(feeder);
    let took = assert_controls(&seen, &format!("{trigger} mode, started with FL locked"));
    println!("{trigger} mode, FL locked: controlling {took:?} after the first command");
    drop(run);
}

#[test]
fn frame_mode_started_with_a_locked_wheel_controls() {
    let _one = one_at_a_time();
    started_with_a_locked_wheel_controls("frame");
}

#[test]
fn timer_mode_started_with_a_locked_wheel_controls() {
    let _one = one_at_a_time();
    started_with_a_locked_wheel_controls("timer");
}

#[test]
fn frame_mode_started_on_a_live_bus_controls() {
    let _serial = one_at_a_time();
    started_on_a_live_bus_controls("frame", true);
}

#[test]
fn timer_mode_started_on_a_live_bus_controls() {
    let _serial = one_at_a_time();
    started_on_a_live_bus_controls("timer", true);
}

/// Without kernel receive stamps the backlog reads as one burst: the
/// sender's in-sequence frames must still not count as a flood.
#[test]
fn frame_mode_started_on_a_live_bus_without_kernel_stamps() {
    let _serial = one_at_a_time();
    started_on_a_live_bus_controls("frame", false);
}

#[test]
fn timer_mode_started_on_a_live_bus_without_kernel_stamps() {
    let _serial = one_at_a_time();
    started_on_a_live_bus_controls("timer", false);
}

fn a_stalled_receive_thread_then_the_backlog(trigger: &str) {
    let r = config(trigger);
    let (port, _feeder, run) = start_on_live_bus(&r, Duration::from_millis(20), true);
    let mut before = Seen::default();
    watch(&port, Duration::from_millis(200), &mut before);
    assert_controls(&before, &format!("{trigger} mode, before the stall"));
    // 100 ms without a read; ~110 frames queue and are read at once.
    port.stall_rx(Duration::from_millis(100));
    let stalled = Instant::now();
    let mut after = Seen::default();
    watch(&port, Duration::from_millis(400), &mut after);
    let back = after
        .first_controlling_after(stalled + Duration::from_millis(100))
        .expect("controls again after the stall");
    let took = back - (stalled + Duration::from_millis(100));
    after.assert_never_above_driver();
    assert!(
        took <= CONTROL_WITHIN,
        "{trigger} mode: controlling {took:?} after the stall ended"
    );
    assert_eq!(
        (after.integrity_flagged, after.integrity_count),
        (0, 0),
        "{trigger} mode: the backlog after a stall was judged a compromise"
    );
    println!("{trigger} mode: controlling {took:?} after a 100 ms receive stall");
    drop(run);
}

#[test]
fn frame_mode_after_a_stalled_receive_thread() {
    let _serial = one_at_a_time();
    a_stalled_receive_thread_then_the_backlog("frame");
}

#[test]
fn timer_mode_after_a_stalled_receive_thread() {
    let _serial = one_at_a_time();
    a_stalled_receive_thread_then_the_backlog("timer");
}

/// A start mid-stop with every wheel slipping, whose first ground-speed
/// sample comes 30 ms after the first wheel speeds (a restart on a live bus:
/// which message reaches the new process first is chance). The wheels alone
/// say the car is as slow as they are; the ground speed that follows must
/// be taken, or absd never sees slip and never controls (the gateway's
/// SIGKILL restart, issue 16).
fn started_mid_stop_ground_speed_after_the_wheels(trigger: &str) {
    let r = config(trigger);
    let (mut bus, port) = memory::pair();
    let (tx, rx) = bus.open(&r.plan.filters()).unwrap();
    let run = start(&r, bus, tx, rx, StartOptions::default()).expect("daemon starts");
    let _feeder = Feeder::start_with(port.injector(), true, 30);
    let mut seen = Seen::default();
    watch(&port, Duration::from_millis(400), &mut seen);
    let took = assert_controls(
        &seen,
        &format!("{trigger} mode, ground speed after the wheels"),
    );
    println!("{trigger} mode: controlling {took:?} after the first command");
    drop(run);
}

#[test]
fn frame_mode_started_mid_stop_ground_speed_after_the_wheels() {
    let _serial = one_at_a_time();
    started_mid_stop_ground_speed_after_the_wheels("frame");
}

#[test]
fn timer_mode_started_mid_stop_ground_speed_after_the_wheels() {
    let _serial = one_at_a_time();
    started_mid_stop_ground_speed_after_the_wheels("timer");
}

fn restart_mid_stop(trigger: &str) {
    let r = config(trigger);
    let (mut bus, port) = memory::pair();
    let (tx, rx) = bus.open(&r.plan.filters()).unwrap();
    let _feeder = Feeder::start(port.injector());
    let run = start(&r, bus, tx, rx, StartOptions::default()).expect("daemon starts");
    let mut first = Seen::default();
    watch(&port, Duration::from_millis(150), &mut first);
    assert_controls(&first, &format!("{trigger} mode, first process"));
    // The process goes (its threads stop; the bus stays live and queues)...
    run.shutdown_handle().shutdown();
    let _ = run.join();
    std::thread::sleep(Duration::from_millis(50));
    // ...and the next one opens the same bus: what queued meanwhile comes first.
    let mut bus = port.bus();
    let (tx, rx) = bus
        .open(&r.plan.filters())
        .expect("the interface opens again");
    let run = start(&r, bus, tx, rx, StartOptions::default()).expect("daemon restarts");
    let _ = port.drain();
    let mut second = Seen::default();
    watch(&port, Duration::from_millis(300), &mut second);
    let took = assert_controls(&second, &format!("{trigger} mode, after a restart"));
    println!("{trigger} mode: controlling {took:?} after the restart's first command");
    drop(run);
}

#[test]
fn frame_mode_restart_mid_stop() {
    let _serial = one_at_a_time();
    restart_mid_stop("frame");
}

#[test]
fn timer_mode_restart_mid_stop() {
    let _serial = one_at_a_time();
    restart_mid_stop("timer");
}

/// The whole bus falls silent for `silence` and comes back restarted, as
/// after a gateway or ignition cycle with absd still running: every
/// sender's alive counter starts elsewhere (a break on every message), and
/// the car is slower (three quarters of the speed: every wheel speed
/// jumps) under the driver's `driver` bar. Returns what absd sent from then
/// on.
fn the_bus_restarts(trigger: &str, silence: Duration, driver: f64) -> (Seen, Running) {
    // The shipped idle timeout (systemd/absd.toml: 50 periods), not the
    // test config's 1 s: frame mode sees a silence of the whole bus only
    // through idle steps.
    let r = config_with(trigger, &[("loop.idle_timeout_periods", "50")]);
    let (mut bus, port) = memory::pair();
    let (tx, rx) = bus.open(&r.plan.filters()).unwrap();
    let feeder = Feeder::start(port.injector());
    let run = start(&r, bus, tx, rx, StartOptions::default()).expect("daemon starts");
    let mut before = Seen::default();
    watch(&port, Duration::from_millis(150), &mut before);
    assert_controls(&before, &format!("{trigger} mode, before the silence"));
    let (ws, slow) = feeder.stop((7, 11));
    let mut silent = Seen::default();
    watch(&port, silence, &mut silent);
    silent.assert_never_above_driver();
    let restarted = ((ws + 8) & 15, (slow + 8) & 15);
    let _feeder = Feeder::start_car(port.injector(), false, 0, (V * 0.75, driver), restarted);
    let back = Instant::now();
    let mut after = Seen {
        driver: Some(driver),
        ..Seen::default()
    };
    watch(&port, Duration::from_millis(300), &mut after);
    after.commands.retain(|c| c.0 >= back);
    (after, run)
}

/// After a silence longer than the identifiers' timeouts (0.5 s: ten times
/// the wheel speeds' here, 25 times the 10 ms messages'; absd hands back
/// meanwhile), new counters and new values, the driver now at 190 bar
/// where the last frame said 100 (more than the master cylinder can rise
/// in a cycle: without the silence a sender change, see below), are a
/// sender restart: absd must control again, with no message judged
/// compromised. In frame mode the silence shows in loop time through the
/// idle steps (no trigger frame comes), in timer mode on the arrival
/// stamps.
fn the_bus_restarts_after_a_silence(trigger: &str) {
    let (after, run) = the_bus_restarts(trigger, Duration::from_millis(500), DRIVER + 90.0);
    let what = format!("{trigger} mode, after the bus restarted");
    let took = assert_controls(&after, &what);
    println!("{trigger} mode: controlling {took:?} after the bus restarted");
    drop(run);
}

#[test]
fn frame_mode_the_bus_restarts_after_a_silence() {
    let _serial = one_at_a_time();
    the_bus_restarts_after_a_silence("frame");
}

#[test]
fn timer_mode_the_bus_restarts_after_a_silence() {
    let _serial = one_at_a_time();
    the_bus_restarts_after_a_silence("timer");
}

/// The same restart with no silence before it, and a driver demand that
/// jumps by more than the master cylinder can rise in one or two 10 ms
/// cycles (100 → 190 bar), is what a second sender taking over the
/// identifiers looks like: a sender change, judged a compromise. What the
/// tests above would see if absd missed the silence.
fn a_restart_without_a_silence_is_a_sender_change(trigger: &str) {
    let (after, run) = the_bus_restarts(trigger, Duration::ZERO, DRIVER + 90.0);
    assert!(
        after.integrity_flagged > 0 && after.integrity_count > 0,
        "{trigger} mode: new counters and a driver-demand jump with no silence were not judged a compromise"
    );
    drop(run);
}

#[test]
fn frame_mode_a_restart_without_a_silence_is_a_sender_change() {
    let _serial = one_at_a_time();
    a_restart_without_a_silence_is_a_sender_change("frame");
}

#[test]
fn timer_mode_a_restart_without_a_silence_is_a_sender_change() {
    let _serial = one_at_a_time();
    a_restart_without_a_silence_is_a_sender_change("timer");
}

/// A real controller's error frames (the kernel's sja1000 driver sends
/// them; vcan never does): error-passive, then bus-off, then the restart
/// that `restart-ms` makes. absd reports each state in the journal (one
/// `BusState` event per change) and holds FLT_BUS in every status while
/// the controller is error-passive or off the bus; after the restart it
/// clears and absd still controls the slipping wheel.
fn bus_states_are_reported_and_control_goes_on(trigger: &str) {
    use absd::can_io::bus_state::{controller, ErrorFrame};
    use absd::can_io::BusState;
    use absd::runtime::telemetry::Event;
    let r = config(trigger);
    let (port, _feeder, run) = start_on_live_bus(&r, Duration::from_millis(20), true);
    let mut before = Seen::default();
    watch(&port, Duration::from_millis(100), &mut before);
    assert_controls(&before, &format!("{trigger} mode, before the error frames"));
    assert!(
        before.bus_flags.iter().all(|f| !f.1),
        "FLT_BUS on a healthy bus"
    );
    let state = || BusState::from_u8(run.counters.bus_state.load(Acquire));
    // Error-passive: reported in the next status, about 10 ms.
    let at = Instant::now();
    port.send_bus_error(ErrorFrame::controller(controller::TX_PASSIVE));
    let mut passive = Seen::default();
    watch(&port, Duration::from_millis(60), &mut passive);
    let flagged = passive
        .bus_flags
        .iter()
        .find(|f| f.1)
        .map(|f| f.0 - at)
        .unwrap_or_else(|| panic!("{trigger} mode: error-passive never set FLT_BUS"));
    assert!(
        flagged <= Duration::from_millis(25),
        "{trigger} mode: FLT_BUS {flagged:?} after the error frame"
    );
    assert_eq!(state(), BusState::Passive);
    // Bus-off: FLT_BUS in every status for as long as it lasts (no further
    // error frame comes while the controller is off the bus).
    port.send_bus_error(ErrorFrame::of_class(
        absd::can_io::bus_state::class::BUS_OFF,
    ));
    let mut off = Seen::default();
    watch(&port, Duration::from_millis(150), &mut off);
    assert_eq!(state(), BusState::Off);
    let late: Vec<_> = off.bus_flags.iter().skip(2).collect();
    assert!(
        late.len() >= 8 && late.iter().all(|f| f.1),
        "{trigger} mode: FLT_BUS while bus-off: {:?}",
        off.bus_flags.iter().map(|f| f.1).collect::<Vec<_>>()
    );
    // The controller restarts: FLT_BUS clears within two status intervals.
    let restarted = Instant::now();
    port.send_bus_error(ErrorFrame::of_class(
        absd::can_io::bus_state::class::RESTARTED,
    ));
    let mut after = Seen::default();
    watch(&port, Duration::from_millis(150), &mut after);
    assert_eq!(state(), BusState::Active);
    let cleared = after
        .bus_flags
        .iter()
        .find(|f| !f.1)
        .map(|f| f.0 - restarted)
        .unwrap_or_else(|| panic!("{trigger} mode: FLT_BUS never cleared after the restart"));
    assert!(
        cleared <= Duration::from_millis(35),
        "{trigger} mode: FLT_BUS cleared {cleared:?} after the restart"
    );
    assert!(after.bus_flags.iter().skip_while(|f| f.1).all(|f| !f.1));
    // Still controlling: the restart changes nothing of the inputs.
    let back = after
        .first_controlling_after(restarted)
        .expect("controls after the restart");
    assert!(back - restarted <= CONTROL_WITHIN);
    assert!(after.longest_gap_after(back) <= MAX_GAP);
    let states: Vec<_> = run
        .events
        .try_iter()
        .filter_map(|e| match e {
            Event::BusState { from, to } => Some((from, to)),
            _ => None,
        })
        .collect();
    use BusState::*;
    assert_eq!(
        states,
        [(Active, Passive), (Passive, Off), (Off, Active)],
        "{trigger} mode: the journal's state changes"
    );
    let c = &run.counters;
    let n = |a: &AtomicU64| a.load(Relaxed);
    assert_eq!(
        (n(&c.bus_errors), n(&c.error_passive), n(&c.bus_off)),
        (3, 1, 1)
    );
    println!("{trigger} mode: FLT_BUS {flagged:?} after error-passive, cleared {cleared:?} after the restart");
    drop(run);
}

#[test]
fn frame_mode_bus_states_are_reported_and_control_goes_on() {
    let _serial = one_at_a_time();
    bus_states_are_reported_and_control_goes_on("frame");
}

#[test]
fn timer_mode_bus_states_are_reported_and_control_goes_on() {
    let _serial = one_at_a_time();
    bus_states_are_reported_and_control_goes_on("timer");
}

/// Asks `run` to reload the same config and watches until it answers (2 s at
/// most); returns when it was asked and the outcome.
fn reload_and_wait(
    port: &TestPort,
    run: &mut Running,
    trigger: &str,
    during: &mut Seen,
) -> (Instant, Option<ReloadOutcome>) {
    run.request_reload(config(trigger))
        .expect("reload accepted for the loop");
    let asked = Instant::now();
    let mut outcome = None;
    while outcome.is_none() && asked.elapsed() < Duration::from_secs(2) {
        watch(port, Duration::from_millis(5), during);
        outcome = run.reload_outcome();
    }
    (asked, outcome)
}

fn reload_mid_stop(trigger: &str) {
    let r = config(trigger);
    let (port, feeder, mut run) = start_on_live_bus(&r, Duration::from_millis(20), true);
    let mut seen = Seen::default();
    watch(&port, Duration::from_millis(150), &mut seen);
    assert_controls(&seen, &format!("{trigger} mode, before the reload"));
    // While the wheel is controlled, a reload is refused and control goes on.
    let mut during = Seen::default();
    let (asked, outcome) = reload_and_wait(&port, &mut run, trigger, &mut during);
    assert!(
        matches!(outcome, Some(ReloadOutcome::Refused { .. })),
        "{trigger} mode: a reload while intervening: {outcome:?}"
    );
    watch(&port, Duration::from_millis(100), &mut during);
    assert!(
        during.longest_gap_after(asked) <= MAX_GAP,
        "{trigger} mode: control went on through the refused reload"
    );
    // The wheel rolls freely: the reload applies; then it slips again.
    feeder.set_slip(0.0);
    watch(&port, Duration::from_millis(100), &mut during);
    let (_, outcome) = reload_and_wait(&port, &mut run, trigger, &mut during);
    assert!(
        matches!(outcome, Some(ReloadOutcome::Applied { .. })),
        "{trigger} mode: a reload while free rolling: {outcome:?}"
    );
    feeder.set_slip(0.3);
    let slipped = Instant::now();
    let mut after = Seen::default();
    watch(&port, Duration::from_millis(300), &mut after);
    let back = after
        .first_controlling_after(slipped)
        .expect("controls after the reload");
    assert!(
        back - slipped <= CONTROL_WITHIN,
        "{trigger} mode: controlling {:?} after the wheel slipped again",
        back - slipped
    );
    after.assert_never_above_driver();
    assert_eq!((after.integrity_flagged, after.integrity_count), (0, 0));
    drop(run);
}

#[test]
fn frame_mode_reload_mid_stop() {
    let _serial = one_at_a_time();
    reload_mid_stop("frame");
}

#[test]
fn timer_mode_reload_mid_stop() {
    let _serial = one_at_a_time();
    reload_mid_stop("timer");
}

/// A flood beside the real sender compromises the wheel speeds; when it
/// ends, the real sender's traffic heals the message (no silence needed,
/// the car never falls silent) and absd controls again. One compromise.
fn a_flood_that_ends_heals(trigger: &str) {
    // The silence that counts as a sender restart is the message's timeout:
    // 50 ms here (see `config`), so that a stalled feeder does not end the
    // compromise early and the test stays about healing.
    let r = config(trigger);
    let heal = Duration::from_secs_f64(r.config.supervisor.integrity_heal_ms * 1e-3);
    let (port, _feeder, run) = start_on_live_bus(&r, Duration::from_millis(20), true);
    let mut seen = Seen::default();
    watch(&port, Duration::from_millis(100), &mut seen);
    assert_controls(&seen, &format!("{trigger} mode, before the flood"));
    // 200 ms of random WHEEL_SPEEDS frames beside the sender's, ~20 per ms.
    let inj = port.injector();
    let flood = std::thread::spawn(move || {
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        let t = Instant::now();
        while t.elapsed() < Duration::from_millis(200) {
            for _ in 0..20 {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                let f = absd::frame::Frame::data_frame(
                    absd::frame::make_id(0x0A0, false).unwrap(),
                    &x.to_le_bytes(),
                )
                .unwrap();
                inj.send(f);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    });
    let mut during = Seen::default();
    watch(&port, Duration::from_millis(200), &mut during);
    flood.join().unwrap();
    let ended = Instant::now();
    during.assert_never_above_driver();
    assert!(
        during.integrity_flagged > 0,
        "{trigger} mode: the flood was not judged a compromise"
    );
    let mut after = Seen::default();
    watch(&port, heal + Duration::from_millis(400), &mut after);
    after.assert_never_above_driver();
    let rel = |v: &[(Instant, u64, u64)]| -> Vec<(f64, u64, u64)> {
        v.iter()
            .map(|c| ((c.0 - ended).as_secs_f64() * 1e3, c.1, c.2))
            .collect()
    };
    let trace = format!(
        "integrity (ms after the flood ended, FLT, CNT): during {:?}, after {:?}",
        rel(&during.integrity_changes),
        rel(&after.integrity_changes)
    );
    let back = after.first_controlling_after(ended).unwrap_or_else(|| {
        let events: Vec<_> = run
            .events
            .try_iter()
            .filter(|e| matches!(e, absd::runtime::telemetry::Event::Input { .. }))
            .collect();
        panic!("{trigger} mode: never controlled again after the flood; {trace}; {events:?}")
    });
    let took = back - ended;
    // The heal time of clean traffic, then the wheel's recovery samples.
    assert!(
        took >= heal && took <= heal + Duration::from_millis(150),
        "{trigger} mode: controlling {took:?} after the flood ended (heal time {heal:?}); {trace}; {:?}",
        run.events.try_iter().filter(|e| matches!(e, absd::runtime::telemetry::Event::Input { .. })).collect::<Vec<_>>()
    );
    let events: Vec<_> = run
        .events
        .try_iter()
        .filter(|e| matches!(e, absd::runtime::telemetry::Event::Input { .. }))
        .collect();
    assert_eq!(
        after.integrity_count, 1,
        "{trigger} mode: one compromise for one flood; {trace}; {events:?}"
    );
    println!("{trigger} mode: controlling {took:?} after the flood ended");
    drop(run);
}

#[test]
fn frame_mode_a_flood_that_ends_heals() {
    let _serial = one_at_a_time();
    a_flood_that_ends_heals("frame");
}

#[test]
fn timer_mode_a_flood_that_ends_heals() {
    let _serial = one_at_a_time();
    a_flood_that_ends_heals("timer");
}

/// The receive side's rate check on a backlog read in one burst: the
/// sender's in-sequence frames are never over the rate, whatever their
/// stamps; a flood of random frames is.
fn backlog_excess(trigger: &str, flood: bool) -> [u64; 3] {
    use absd::runtime::rx::RxDecoder;
    use absd::runtime::snapshot::Snapshot;
    use absd::runtime::telemetry::Counters;
    let r = config(trigger);
    let mut dec = RxDecoder::new(&r.plan.slots);
    let (snap, counters) = (Snapshot::default(), Counters::default());
    // 300 ms of the car, all read at the same instant (one stamp).
    let (mut ws, mut slow) = (5u8, 9u8);
    let mut x = 0x2545_F491_4F6C_DD1Du64;
    for k in 0..300u64 {
        if k % 10 == 0 {
            dec.handle(&vehicle_motion(V, -5.0, slow), 1, &snap, &counters);
            dec.handle(&driver_brake(DRIVER, true, slow), 1, &snap, &counters);
            slow = (slow + 1) & 15;
        }
        dec.handle(&wheel_speeds([Some(V / R); 4], ws), 1, &snap, &counters);
        ws = (ws + 1) & 15;
        if flood {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let f = absd::frame::Frame::data_frame(
                absd::frame::make_id(0x0A0, false).unwrap(),
                &x.to_le_bytes(),
            )
            .unwrap();
            dec.handle(&f, 1, &snap, &counters);
        }
    }
    std::array::from_fn(|s| snap.slots[s].stream().excess)
}

#[test]
fn a_backlog_in_sequence_is_never_over_the_rate_in_either_mode() {
    assert_eq!(backlog_excess("frame", false), [0, 0, 0]);
    assert_eq!(backlog_excess("timer", false), [0, 0, 0]);
    // A frame of junk beside every sender frame: over the rate in both.
    assert!(backlog_excess("frame", true)[0] > 0);
    assert!(backlog_excess("timer", true)[0] > 0);
}
