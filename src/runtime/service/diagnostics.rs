//! The fault memory, fed by the running daemon (issue 19; the memory itself
//! is `diag`, docs/diagnostics.md).
//!
//! Why here, on the service's side: the memory's owner must be a thread that
//! may lock, allocate and hand snapshots to the disk writer, and the 1 kHz
//! loop may do none of that. The loop already tells this side what it judges:
//! each input's transitions come as `telemetry::Event::Input`, with the loop's
//! values at that step (the freeze frame), and the counters and the
//! `LiveBoard` are atomics. So the service's event drain hands every event to
//! [`Diagnostics::on_event`] as well as to the log, and [`Diagnostics::tick`]
//! reports each monitor's result to the memory every [`REPORT_INTERVAL`]:
//! failed while the input is faulted, passed while it is usable, nothing while
//! it was never seen (a test that did not run). The freeze frame is that of
//! the step that judged the fault. A fault is also reported the moment its
//! event is drained, so a fault that heals before the next tick is still an
//! occurrence; but not a loss (no sample within the input's timeout): a loss
//! counts once it has lasted a whole report interval in which the bus carried
//! other frames. When every sender stops together (ignition off, a gateway
//! that stopped, the end of a test run) no input's test can run: nine "lost"
//! DTCs would tell the workshop nothing true, so a report interval without
//! any input frame reports no input's result.
//!
//! Besides the inputs, the counters give four tests (`diag::dtc`'s rows that
//! were "not yet"): bus-off (the controller's state from error frames), TX
//! errors (any command frame the socket refused within a report interval),
//! control-loop overruns (more than [`OVERRUNS_PER_REPORT`] missed periods
//! within one) and the real-time set-up (requested and not applied, judged
//! once per run and reported on every tick). Their freeze frame is the
//! `LiveBoard`'s latest values. Commands withheld and the watchdog stay
//! unjudged: both already follow from an input's DTC or end the process.
//!
//! Start: load the file (a refused one is logged, kept aside by `Store::load`,
//! and the memory starts empty), start an operation cycle (one run of the
//! daemon), save. Stop: the persister writes what is pending. Without a state
//! directory (none configured, no `$STATE_DIRECTORY`) the memory is kept in
//! RAM for this run only, and the start log and STATUS= say so; a directory
//! that cannot be used is an error in the log, and absd brakes on: the fault
//! memory never keeps the ABS off.

use crate::can_io::BusState;
use crate::config::DiagnosticsConfig;
use crate::diag::dtc::{Dtc, Fault, Input, InputFault};
use crate::diag::memory::{FaultMemory, FreezeFrame, LiveValues, TestResult};
use crate::diag::store::{PersistStats, Persister, Store};
use crate::runtime::telemetry::{Counters, Event, InputId};
use crate::supervisor::Transition;
use crate::uds::{routine, Backend, Identity, LiveData};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering::Relaxed};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, SystemTime};

/// How often each monitor's result is reported (10 Hz: a standing fault is
/// confirmed 200 ms after its first report, `diag::memory`'s debounce of 3).
pub const REPORT_INTERVAL: Duration = Duration::from_millis(100);

/// Missed periods within one report interval that fail the loop's test (5
/// of the 100 periods at 1 ms: a loop that keeps its deadlines but for a
/// scheduling hiccup passes).
pub const OVERRUNS_PER_REPORT: u64 = 5;

/// Every input the memory has DTCs for, in `InputId` terms.
const INPUTS: [InputId; 9] = [
    InputId::Wheel(0),
    InputId::Wheel(1),
    InputId::Wheel(2),
    InputId::Wheel(3),
    InputId::ReferenceSpeed,
    InputId::Ax,
    InputId::YawRate,
    InputId::Driver,
    InputId::Pedal,
];

fn role(id: InputId) -> Option<Input> {
    Some(match id {
        InputId::Wheel(k) => return Input::wheel(usize::from(k)),
        InputId::ReferenceSpeed => Input::ReferenceSpeed,
        InputId::Ax => Input::Ax,
        InputId::YawRate => Input::YawRate,
        InputId::Driver => Input::Driver,
        InputId::Pedal => Input::Pedal,
    })
}

/// What the loop last said of an input.
#[derive(Clone, Copy, Debug, PartialEq)]
enum InputTest {
    /// Never seen: its tests have not run.
    Untested,
    /// Usable: every test of the input passes.
    Passing,
    /// Not usable, for this reason; the test of that reason fails. With
    /// the loop's values when it was judged (the freeze frame) and the
    /// report interval in which it came.
    Failing {
        kind: InputFault,
        live: LiveValues,
        since: u64,
    },
}

/// Where the memory is kept, for the start log and STATUS=.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Keeping {
    /// `diagnostics.fault_memory = false`.
    Off,
    /// In RAM for this run: no state directory, or one that cannot be used
    /// (the reason).
    RamOnly(String),
    /// In this file.
    File(PathBuf),
}

/// Counter totals at the last tick.
#[derive(Clone, Copy, Debug, Default)]
struct Totals {
    tx_errors: u64,
    commands_sent: u64,
    overruns: u64,
    steps: u64,
    bus_off: u64,
    /// Frames of every input message received.
    frames: u64,
}

impl Totals {
    fn read(c: &Counters) -> Totals {
        Totals {
            tx_errors: c.tx_errors.load(Relaxed),
            commands_sent: c.commands_sent.load(Relaxed),
            overruns: c.overruns.load(Relaxed),
            steps: c.steps.load(Relaxed),
            bus_off: c.bus_off.load(Relaxed),
            frames: c.slots.iter().map(|s| s.received.load(Relaxed)).sum(),
        }
    }
}

/// The fault memory's owner while the daemon runs.
pub struct Diagnostics {
    /// Shared with whoever reads the memory besides (a diagnostic tester).
    memory: Arc<Mutex<FaultMemory>>,
    /// Set by another reader that changed the memory (a UDS clear): the
    /// next tick persists it.
    changed_elsewhere: Arc<AtomicBool>,
    persister: Option<Persister>,
    keeping: Keeping,
    inputs: [InputTest; INPUTS.len()],
    last: Totals,
    /// The real-time set-up's result (None: nothing was requested).
    realtime: Option<TestResult>,
    since_report: Duration,
    /// Report intervals ended.
    ticks: u64,
}

/// Wall-clock time for the memory's records (ns since the Unix epoch).
pub fn wall_ns() -> u64 {
    SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

impl Diagnostics {
    /// Opens the memory as `cfg` says (`state_directory`: the directory
    /// systemd's `$STATE_DIRECTORY` names when the config names none) and
    /// starts this run's operation cycle. `realtime`: the real-time set-up's
    /// result, when one was requested. Also returns what to log: a refused
    /// file, an unusable directory.
    pub fn open(
        cfg: &DiagnosticsConfig,
        state_directory: Option<PathBuf>,
        realtime: Option<TestResult>,
    ) -> (Diagnostics, Vec<String>) {
        let mut notes = Vec::new();
        let mut memory = FaultMemory::new();
        let mut persister = None;
        let keeping = if !cfg.fault_memory {
            Keeping::Off
        } else {
            match cfg.state_directory.clone().or(state_directory) {
                None => Keeping::RamOnly(
                    "no state directory (set diagnostics.state_directory, or run under systemd with StateDirectory=absd)".into(),
                ),
                Some(dir) => match Self::open_store(&dir, &mut memory, &mut notes) {
                    Ok(p) => {
                        let path = Store::new(&dir).path();
                        persister = Some(p);
                        Keeping::File(path)
                    }
                    Err(why) => Keeping::RamOnly(why),
                },
            }
        };
        if keeping != Keeping::Off {
            memory.start_operation_cycle();
        }
        let d = Diagnostics {
            memory: Arc::new(Mutex::new(memory)),
            changed_elsewhere: Arc::new(AtomicBool::new(false)),
            persister,
            keeping,
            inputs: [InputTest::Untested; INPUTS.len()],
            last: Totals::default(),
            realtime,
            since_report: Duration::ZERO,
            ticks: 0,
        };
        d.persist();
        (d, notes)
    }

    /// Loads the file in `dir` into `memory` and starts its writer; the
    /// reason when the directory cannot be used.
    fn open_store(
        dir: &std::path::Path,
        memory: &mut FaultMemory,
        notes: &mut Vec<String>,
    ) -> Result<Persister, String> {
        if !dir.is_dir() {
            return Err(format!(
                "state directory {} does not exist or is not a directory",
                dir.display()
            ));
        }
        let store = Store::new(dir);
        match store.load() {
            Ok(m) => *memory = m,
            // Kept aside by the store; the next save writes a new file.
            Err(e @ crate::diag::StoreError::Refused { .. }) => {
                notes.push(format!("{e}; starting with an empty memory"));
            }
            Err(e) => {
                return Err(format!("fault memory {}: {e}", store.path().display()));
            }
        }
        Persister::spawn(store).map_err(|e| format!("fault memory writer thread: {e}"))
    }

    /// Where the memory is kept.
    pub fn keeping(&self) -> &Keeping {
        &self.keeping
    }

    /// The memory, for a reader besides this owner.
    pub fn memory(&self) -> Arc<Mutex<FaultMemory>> {
        self.memory.clone()
    }

    fn lock(&self) -> MutexGuard<'_, FaultMemory> {
        // A reader that panicked while holding the lock left a whole memory
        // (every change is one `report`): go on with it.
        self.memory.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Hands the memory to the writer (nothing without a file).
    fn persist(&self) {
        if let Some(p) = &self.persister {
            let snapshot = self.lock().clone();
            // A writer that stopped is reported by `finish`.
            let _ = p.submit(&snapshot);
        }
    }

    fn report(&self, dtc: Dtc, result: TestResult, live: &LiveValues, now_ns: u64) -> bool {
        self.lock()
            .report(dtc, result, &FreezeFrame::capture(live), now_ns)
    }

    /// One event of the loop or the receive thread (the service's drain).
    pub fn on_event(&mut self, ev: &Event, now_ns: u64) {
        if self.keeping == Keeping::Off {
            return;
        }
        let Event::Input {
            input,
            transition,
            live,
            ..
        } = *ev
        else {
            return;
        };
        let Some(i) = INPUTS.iter().position(|&x| x == input) else {
            return;
        };
        match transition {
            Transition::None => {}
            Transition::Acquired | Transition::Recovered => self.inputs[i] = InputTest::Passing,
            Transition::Fault(reason) => {
                let kind = InputFault::from_reason(reason);
                self.inputs[i] = InputTest::Failing {
                    kind,
                    live,
                    since: self.ticks,
                };
                // A loss waits for the ticks (see `tick`); any other fault
                // is one now, even if it heals before the next tick.
                let dtc = role(input).and_then(|r| Dtc::of(Fault::of_input(r, reason)));
                if let (Some(dtc), false) = (dtc, kind == InputFault::Lost) {
                    if self.report(dtc, TestResult::Failed, &live, now_ns) {
                        self.persist();
                    }
                }
            }
        }
    }

    /// Called often (the service's 20 ms drain): every [`REPORT_INTERVAL`]
    /// of `elapsed` reports every test's result to the memory.
    pub fn tick(&mut self, elapsed: Duration, counters: &Counters, now_ns: u64) {
        if self.keeping == Keeping::Off {
            return;
        }
        if self.changed_elsewhere.swap(false, Relaxed) {
            self.persist();
        }
        self.since_report += elapsed;
        if self.since_report < REPORT_INTERVAL {
            return;
        }
        self.since_report = Duration::ZERO;
        let board = counters.live.read().unwrap_or(LiveValues {
            v_ref_mps: f64::NAN,
            wheel_mps: [f64::NAN; 4],
            slip: [f64::NAN; 4],
            mu_hat: [f64::NAN; 4],
            command_bar: [f64::NAN; 4],
            driver_bar: f64::NAN,
            mode: 0,
        });
        self.ticks += 1;
        let now = Totals::read(counters);
        let last = std::mem::replace(&mut self.last, now);
        // Frames came in the interval just ended. On a silent bus (ignition
        // off, a stopped gateway, the end of a test) no input's test can
        // run: a lost input is then no fault of its own, and nothing else
        // can be judged without samples.
        let bus_carried = now.frames > last.frames;
        let mut changed = false;
        for (i, &id) in INPUTS.iter().enumerate() {
            if !bus_carried {
                break;
            }
            let Some(input) = role(id) else { continue };
            for kind in InputFault::ALL {
                let Some(dtc) = Dtc::of(Fault::Input(input, kind)) else {
                    continue;
                };
                let (result, live) = match self.inputs[i] {
                    InputTest::Untested => continue,
                    InputTest::Passing => (TestResult::Passed, board),
                    // A loss counts once it has lasted a whole interval in
                    // which the bus carried other frames.
                    InputTest::Failing {
                        kind: InputFault::Lost,
                        since,
                        ..
                    } if kind == InputFault::Lost && self.ticks < since + 2 => continue,
                    InputTest::Failing { kind: k, live, .. } if k == kind => {
                        (TestResult::Failed, live)
                    }
                    // Another test of a faulted input cannot run.
                    InputTest::Failing { .. } => continue,
                };
                changed |= self.report(dtc, result, &live, now_ns);
            }
        }
        let mut judge = |fault: Fault, result: Option<TestResult>| {
            if let (Some(dtc), Some(r)) = (Dtc::of(fault), result) {
                changed |= self.report(dtc, r, &board, now_ns);
            }
        };
        let ran = now.steps > last.steps;
        let bus_off =
            counters.bus_state.load(Relaxed) == BusState::Off.as_u8() || now.bus_off > last.bus_off;
        judge(
            Fault::BusOff,
            (counters.bus_up.load(Relaxed) || bus_off).then_some(if bus_off {
                TestResult::Failed
            } else {
                TestResult::Passed
            }),
        );
        judge(
            Fault::TxErrors,
            if now.tx_errors > last.tx_errors {
                Some(TestResult::Failed)
            } else {
                (now.commands_sent > last.commands_sent).then_some(TestResult::Passed)
            },
        );
        judge(
            Fault::LoopOverrun,
            ran.then_some(if now.overruns - last.overruns > OVERRUNS_PER_REPORT {
                TestResult::Failed
            } else {
                TestResult::Passed
            }),
        );
        judge(Fault::RealtimeNotApplied, self.realtime);
        if changed {
            self.persist();
        }
    }

    /// Writes what is pending and stops the writer.
    pub fn finish(self) -> Option<PersistStats> {
        if self.changed_elsewhere.load(Relaxed) {
            self.persist();
        }
        self.persister.map(Persister::finish)
    }

    /// The daemon as a UDS server sees it: this memory (a change through it
    /// is persisted at the next tick), the loop's live values, `identity`;
    /// an ECUReset sets `reset`, which the service acts on.
    pub fn uds_backend(
        &self,
        counters: Arc<Counters>,
        identity: Identity,
        reset: Arc<AtomicBool>,
    ) -> UdsBackend {
        UdsBackend {
            memory: self.memory.clone(),
            changed: self.changed_elsewhere.clone(),
            counters,
            identity,
            reset,
        }
    }
}

/// Above this reference speed (m/s) an ECUReset is refused (NRC 0x22): a
/// restart is conventional braking for as long as it takes.
pub const RESET_MAX_SPEED_MPS: f64 = 0.3;

/// [`Diagnostics::uds_backend`].
pub struct UdsBackend {
    memory: Arc<Mutex<FaultMemory>>,
    changed: Arc<AtomicBool>,
    counters: Arc<Counters>,
    identity: Identity,
    reset: Arc<AtomicBool>,
}

impl Backend for UdsBackend {
    fn with_memory(&self, f: &mut dyn FnMut(&mut FaultMemory) -> bool) {
        let mut m = self.memory.lock().unwrap_or_else(|p| p.into_inner());
        if f(&mut m) {
            self.changed.store(true, Relaxed);
        }
    }

    fn live(&self) -> LiveData {
        let c = &*self.counters;
        let mut d = LiveData::unknown();
        if let Some(l) = c.live.read() {
            d.wheel_mps = l.wheel_mps;
            d.v_ref_mps = l.v_ref_mps;
            d.slip = l.slip;
            d.mu_hat = l.mu_hat;
            d.command_bar = l.command_bar;
            d.driver_bar = l.driver_bar;
            d.mode = l.mode;
            d.fault_bits = c.fault_bits.load(Relaxed);
        }
        d.steps = c.steps.load(Relaxed);
        d.overruns = c.overruns.load(Relaxed);
        d.commands_sent = c.commands_sent.load(Relaxed);
        d.tx_errors = c.tx_errors.load(Relaxed);
        d.rx_rejected = c.rx_rejected();
        d
    }

    fn identity(&self) -> Identity {
        self.identity.clone()
    }

    fn routine(&self, command: routine::Command) -> bool {
        self.counters.routine.request(command);
        true
    }

    fn routine_status(&self) -> Option<(routine::Status, bool)> {
        Some(self.counters.routine.status())
    }

    /// Only at standstill (or with no reference speed at all: no wheel
    /// has been seen).
    fn request_reset(&self) -> bool {
        let moving = self
            .counters
            .live
            .read()
            .is_some_and(|l| l.v_ref_mps > RESET_MAX_SPEED_MPS);
        if !moving {
            self.reset.store(true, Relaxed);
        }
        !moving
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diag::memory::status::{CONFIRMED_DTC, TEST_FAILED};
    use crate::supervisor::{FaultReason, SensorFault};

    fn live(v: f64) -> LiveValues {
        LiveValues {
            v_ref_mps: v,
            wheel_mps: [v * 0.7, v, v, v],
            slip: [0.3, 0.0, 0.0, 0.0],
            mu_hat: [0.8; 4],
            command_bar: [40.0; 4],
            driver_bar: 100.0,
            mode: 1,
        }
    }

    fn ev(input: InputId, transition: Transition, v: f64) -> Event {
        Event::Input {
            input,
            transition,
            at_step: 0,
            live: live(v),
        }
    }

    fn ram() -> Diagnostics {
        Diagnostics::open(&DiagnosticsConfig::default(), None, None).0
    }

    /// One report interval in which the bus carried input frames.
    fn tick_with_traffic(d: &mut Diagnostics, c: &Counters, elapsed: Duration) {
        c.slots[0].received.fetch_add(10, Relaxed);
        d.tick(elapsed, c, 3);
    }

    fn dtc(input: Input, kind: InputFault) -> Dtc {
        Dtc::of(Fault::Input(input, kind)).unwrap()
    }

    #[test]
    fn a_fault_is_an_occurrence_with_the_freeze_frame_of_its_step_and_confirms_while_it_stands() {
        let mut d = ram();
        let c = Counters::default();
        let open = dtc(Input::WheelFl, InputFault::Open);
        d.on_event(&ev(InputId::Wheel(0), Transition::Acquired, 20.0), 1);
        d.on_event(
            &ev(
                InputId::Wheel(0),
                Transition::Fault(FaultReason::Sensor(SensorFault::Open)),
                17.5,
            ),
            2,
        );
        {
            let m = d.memory.lock().unwrap();
            assert_eq!(m.status(open) & (TEST_FAILED | CONFIRMED_DTC), TEST_FAILED);
            let r = m.record(open).expect("a record at the first failure");
            assert_eq!(r.freeze_frame.v_ref_mm_s, Some(17_500));
            assert_eq!(r.freeze_frame.wheel_mm_s[0], Some(12_250));
        }
        // Two more failed reports (a standing fault) confirm it.
        for _ in 0..2 {
            tick_with_traffic(&mut d, &c, REPORT_INTERVAL);
        }
        let m = d.memory.lock().unwrap();
        assert_ne!(m.status(open) & CONFIRMED_DTC, 0);
        // A silent bus judges nothing: no more failed reports.
        let debounce = m.debounce_count(open);
        drop(m);
        d.tick(REPORT_INTERVAL, &c, 4);
        let m = d.memory.lock().unwrap();
        assert_eq!(m.debounce_count(open), debounce);
        // The freeze frame stays the first failure's.
        assert_eq!(
            m.record(open).unwrap().freeze_frame.v_ref_mm_s,
            Some(17_500)
        );
        // The other tests of the faulted wheel did not run; those of the
        // inputs never seen neither.
        let lost = dtc(Input::WheelFl, InputFault::Lost);
        assert_eq!(m.status(lost) & 0x40, 0x40, "TNCTOC: not run this cycle");
        let driver = dtc(Input::Driver, InputFault::Lost);
        assert_eq!(m.status(driver) & 0x40, 0x40);
    }

    #[test]
    fn a_usable_input_passes_every_test_and_a_recovered_one_stops_failing() {
        let mut d = ram();
        let c = Counters::default();
        d.on_event(&ev(InputId::Driver, Transition::Acquired, 0.0), 1);
        tick_with_traffic(&mut d, &c, REPORT_INTERVAL);
        {
            let m = d.memory.lock().unwrap();
            for kind in InputFault::ALL {
                if let Some(x) = Dtc::of(Fault::Input(Input::Driver, kind)) {
                    assert_eq!(m.status(x), 0x00, "{kind:?}: passed, nothing pending");
                }
            }
        }
        let lost = dtc(Input::Driver, InputFault::Implausible);
        d.on_event(
            &ev(
                InputId::Driver,
                Transition::Fault(FaultReason::Implausible),
                0.0,
            ),
            3,
        );
        d.on_event(&ev(InputId::Driver, Transition::Recovered, 0.0), 4);
        tick_with_traffic(&mut d, &c, REPORT_INTERVAL);
        let m = d.memory.lock().unwrap();
        // Failed once (pending, an occurrence), then passed: testFailed off.
        assert_eq!(m.status(lost) & TEST_FAILED, 0);
        assert_ne!(m.status(lost) & 0x04, 0, "pending");
        assert_eq!(
            m.status(lost) & CONFIRMED_DTC,
            0,
            "one report is not confirmed"
        );
        assert_eq!(m.record(lost).unwrap().occurrences, 1);
    }

    #[test]
    fn ticks_report_only_once_per_interval() {
        let mut d = ram();
        let c = Counters::default();
        d.on_event(
            &ev(
                InputId::Ax,
                Transition::Fault(FaultReason::Implausible),
                0.0,
            ),
            1,
        );
        let bad = dtc(Input::Ax, InputFault::Implausible);
        // Ten 20 ms drains are two report intervals: with the event's own
        // report, three failed reports, the confirmation threshold.
        for _ in 0..9 {
            tick_with_traffic(&mut d, &c, Duration::from_millis(20));
        }
        assert_eq!(d.lock().status(bad) & CONFIRMED_DTC, 0, "two reports only");
        tick_with_traffic(&mut d, &c, Duration::from_millis(20));
        assert_ne!(d.lock().status(bad) & CONFIRMED_DTC, 0);
    }

    #[test]
    fn a_loss_counts_after_a_whole_interval_of_other_traffic_and_never_on_a_silent_bus() {
        let c = Counters::default();
        let lost = dtc(Input::WheelFr, InputFault::Lost);
        let frames = |n: u64| c.slots[0].received.store(n, Relaxed);
        let run = |traffic: bool| {
            let mut d = ram();
            frames(0);
            d.tick(REPORT_INTERVAL, &c, 1);
            d.on_event(&ev(InputId::Wheel(1), Transition::Acquired, 20.0), 1);
            d.on_event(
                &ev(
                    InputId::Wheel(1),
                    Transition::Fault(FaultReason::Timeout),
                    19.0,
                ),
                2,
            );
            let mut n = 0;
            let mut statuses = Vec::new();
            for _ in 0..4 {
                n += u64::from(traffic) * 100;
                frames(n);
                d.tick(REPORT_INTERVAL, &c, 3);
                statuses.push(d.lock().status(lost));
            }
            let record = d.lock().record(lost).copied();
            (statuses, record)
        };
        let (with, record) = run(true);
        // The interval of the event, then a whole one: reported at the
        // second tick, confirmed at the fourth.
        assert_eq!(with[0] & TEST_FAILED, 0, "{with:02X?}");
        assert_ne!(with[1] & TEST_FAILED, 0, "{with:02X?}");
        assert_ne!(with[3] & CONFIRMED_DTC, 0, "{with:02X?}");
        assert_eq!(record.unwrap().freeze_frame.v_ref_mm_s, Some(19_000));
        let (silent, record) = run(false);
        assert!(silent.iter().all(|s| s & TEST_FAILED == 0), "{silent:02X?}");
        assert!(record.is_none());
    }

    #[test]
    fn counters_judge_bus_off_tx_errors_and_overruns() {
        let mut d = ram();
        let c = Counters::default();
        let dtc_of = |f| Dtc::of(f).unwrap();
        c.bus_up.store(true, Relaxed);
        c.steps.store(100, Relaxed);
        c.commands_sent.store(100, Relaxed);
        d.tick(REPORT_INTERVAL, &c, 1);
        assert_eq!(d.lock().status(dtc_of(Fault::BusOff)), 0x00, "passed");
        assert_eq!(d.lock().status(dtc_of(Fault::TxErrors)), 0x00);
        assert_eq!(d.lock().status(dtc_of(Fault::LoopOverrun)), 0x00);
        c.bus_state.store(BusState::Off.as_u8(), Relaxed);
        c.tx_errors.store(3, Relaxed);
        c.steps.store(200, Relaxed);
        c.overruns.store(OVERRUNS_PER_REPORT, Relaxed);
        d.tick(REPORT_INTERVAL, &c, 2);
        assert_ne!(d.lock().status(dtc_of(Fault::BusOff)) & TEST_FAILED, 0);
        assert_ne!(d.lock().status(dtc_of(Fault::TxErrors)) & TEST_FAILED, 0);
        assert_eq!(
            d.lock().status(dtc_of(Fault::LoopOverrun)) & TEST_FAILED,
            0,
            "{OVERRUNS_PER_REPORT} overruns in an interval pass"
        );
        c.overruns.store(2 * OVERRUNS_PER_REPORT + 1, Relaxed);
        c.steps.store(300, Relaxed);
        d.tick(REPORT_INTERVAL, &c, 3);
        assert_ne!(d.lock().status(dtc_of(Fault::LoopOverrun)) & TEST_FAILED, 0);
    }

    #[test]
    fn off_keeps_nothing_and_a_missing_directory_is_ram_only() {
        let off = DiagnosticsConfig {
            fault_memory: false,
            state_directory: None,
        };
        let (mut d, _) = Diagnostics::open(&off, Some("/nonexistent".into()), None);
        assert_eq!(d.keeping(), &Keeping::Off);
        d.on_event(
            &ev(
                InputId::Ax,
                Transition::Fault(FaultReason::Implausible),
                0.0,
            ),
            1,
        );
        assert_eq!(d.lock().records().count(), 0);
        let (d, _) = Diagnostics::open(
            &DiagnosticsConfig::default(),
            Some("/nonexistent/absd".into()),
            None,
        );
        assert!(matches!(d.keeping(), Keeping::RamOnly(why) if why.contains("/nonexistent/absd")));
    }

    #[test]
    fn the_file_holds_the_memory_and_the_next_run_is_the_next_operation_cycle() {
        let dir = std::env::temp_dir().join(format!("absd-diag-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let cfg = DiagnosticsConfig::default();
        let (mut d, notes) = Diagnostics::open(&cfg, Some(dir.clone()), None);
        assert!(notes.is_empty(), "{notes:?}");
        assert_eq!(d.keeping(), &Keeping::File(dir.join("faults.json")));
        d.on_event(
            &ev(
                InputId::Wheel(2),
                Transition::Fault(FaultReason::Sensor(SensorFault::Erratic)),
                12.0,
            ),
            1,
        );
        d.finish().unwrap();
        let (d, _) = Diagnostics::open(&cfg, Some(dir.clone()), None);
        let m = d.lock().clone();
        assert_eq!(m.operation_cycle(), 2);
        let erratic = dtc(Input::WheelRl, InputFault::Erratic);
        let r = m.record(erratic).expect("kept across runs");
        assert_eq!(r.first_failure_cycle, 1);
        assert_eq!(r.freeze_frame.v_ref_mm_s, Some(12_000));
        // A new cycle: failed this cycle is cleared, the failure since the clear stays.
        assert_eq!(m.status(erratic) & 0x02, 0);
        assert_ne!(m.status(erratic) & 0x20, 0);
        drop(d);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
