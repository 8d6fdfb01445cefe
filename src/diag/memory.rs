//! The fault memory: one ISO 14229-1 status byte per DTC of the table, with
//! the debounce and aging counters and, for a DTC that has failed since the
//! last clear, its record (occurrences, times, the freeze frame of the first
//! failure).
//!
//! # Status bits (ISO 14229-1, annex D.2: `DTCStatusMask`)
//!
//! | bit | name | set | cleared |
//! |---|---|---|---|
//! | 0 | testFailed (TF) | a failed report | a passed report; a clear |
//! | 1 | testFailedThisOperationCycle (TFTOC) | a failed report | the start of an operation cycle; a clear |
//! | 2 | pendingDTC (PDTC) | a failed report | the start of a cycle after a cycle in which the test ran and never failed; a clear |
//! | 3 | confirmedDTC (CDTC) | [`CONFIRM_FAILED_REPORTS`] failed reports since the DTC was last pending-free | aging ([`AGING_CLEAN_CYCLES`] clean cycles); a clear |
//! | 4 | testNotCompletedSinceLastClear (TNCSLC) | a clear (and a memory never cleared) | any report |
//! | 5 | testFailedSinceLastClear (TFSLC) | a failed report | aging; a clear |
//! | 6 | testNotCompletedThisOperationCycle (TNCTOC) | the start of an operation cycle; a clear | any report |
//! | 7 | warningIndicatorRequested (WIR) | confirmation | the start of a cycle after a clean cycle; aging; a clear |
//!
//! A memory that was never cleared starts as one just cleared: every DTC at
//! `0x50` (TNCSLC | TNCTOC), as ISO 14229-1 gives for the initial state.
//! The choices the standard leaves open, and absd's answer:
//!
//! - **TFSLC at aging.** ISO 14229-1 lets a server keep TFSLC after a DTC
//!   aged out or reset it; absd resets it with the record (AUTOSAR Dem's
//!   "aging and displacement" handling), so that TFSLC means "the memory
//!   holds a record of this DTC". A DTC has a record exactly when TFSLC is
//!   set.
//! - **An operation cycle** is one run of the daemon (a power or ignition
//!   cycle of the box): the daemon calls [`FaultMemory::start_operation_cycle`]
//!   once at start, after loading the stored memory, so that the cycle that
//!   ended with the last run is judged then (pending cleared, aging counted).
//!   A cycle in which a test never ran (TNCTOC still set) neither clears
//!   pending nor counts for aging: a fault must be seen to have gone.
//! - **The record** keeps the freeze frame of the *first* failure since the
//!   DTC was last cleared or aged out (what a workshop needs to tell the
//!   cause; later failures only count occurrences and move the
//!   last-failure time).
//! - **The occurrence counter** counts testFailed going 0 -> 1 (AUTOSAR
//!   Dem's TF-based processing): a fault that stands over many reports is
//!   one occurrence.
//!
//! # Debounce and aging (the numbers and why)
//!
//! The supervisor already matures every fault before it reports it
//! (erratic is three impossible jumps within 100 ms, a timeout is the
//! configured number of periods, a compromise is counter evidence), so the
//! memory does not filter noise; its debounce decides when a failure is
//! *confirmed*, i.e. stored as a fault the car has and not a one-off. The
//! daemon is meant to report every monitor's result periodically (as AUTOSAR
//! monitors report each test cycle; 10 Hz is intended), failed while its
//! input is faulted, passed while it is usable.
//!
//! - [`CONFIRM_FAILED_REPORTS`] = 3 failed reports confirm, counted until a
//!   cycle passes without failure (passed reports do not count down: an
//!   intermittent fault is still a fault). A single event can straddle two
//!   periodic reports; three means a fault that stood for more than a whole
//!   report period, or came back. At 10 Hz a standing fault is confirmed
//!   200 ms after its first report. (The driver's warning does not wait
//!   for this: it follows the live state in ABS_STATUS.)
//! - [`AGING_CLEAN_CYCLES`] = 40 operation cycles in which the test ran and
//!   never failed heal a DTC: confirmed cleared, record removed. 40 is the
//!   OBD convention (ISO 15031 / SAE J1979: a confirmed code is erased after
//!   40 warm-up cycles without a recurrence): weeks of driving, so that a
//!   workshop visit still finds an intermittent sensor fault, and a fault
//!   repaired long ago does not stay forever.
//!
//! # ControlDTCSetting
//!
//! [`FaultMemory::set_dtc_setting`] (UDS 0x85): while off, reports change
//! nothing (the statuses are frozen, as ISO 14229-1 has it); a clear and an
//! operation cycle still apply. It is not stored: a new memory, like a new
//! diagnostic session, has it on.
//!
//! Pure logic: no I/O, no clock (time is an argument), no allocation, and
//! no input makes it panic (a [`Dtc`] always has a row).

use super::dtc::{Dtc, DTC_COUNT};
use serde::{Deserialize, Serialize};

/// The DTC status byte's bits (ISO 14229-1 D.2).
pub mod status {
    pub const TEST_FAILED: u8 = 0x01;
    pub const TEST_FAILED_THIS_OPERATION_CYCLE: u8 = 0x02;
    pub const PENDING_DTC: u8 = 0x04;
    pub const CONFIRMED_DTC: u8 = 0x08;
    pub const TEST_NOT_COMPLETED_SINCE_LAST_CLEAR: u8 = 0x10;
    pub const TEST_FAILED_SINCE_LAST_CLEAR: u8 = 0x20;
    pub const TEST_NOT_COMPLETED_THIS_OPERATION_CYCLE: u8 = 0x40;
    pub const WARNING_INDICATOR_REQUESTED: u8 = 0x80;
    /// A DTC just cleared, or never tested.
    pub const INITIAL: u8 =
        TEST_NOT_COMPLETED_SINCE_LAST_CLEAR | TEST_NOT_COMPLETED_THIS_OPERATION_CYCLE;
}
use status::*;

/// Failed reports that confirm a DTC (see the module doc).
pub const CONFIRM_FAILED_REPORTS: u8 = 3;
/// Clean operation cycles that heal a DTC (see the module doc).
pub const AGING_CLEAN_CYCLES: u8 = 40;
/// The status bits this memory supports (`DTCStatusAvailabilityMask`): all 8.
pub const STATUS_AVAILABILITY_MASK: u8 = 0xFF;
/// The group of every DTC for a clear (ISO 14229-1 `groupOfDTC`).
pub const GROUP_ALL: u32 = 0xFF_FFFF;

/// One test's result.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TestResult {
    Failed,
    Passed,
}

/// The live values at a failure, as the caller has them (SI, f64; NaN
/// where a value is unknown).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LiveValues {
    /// Reference speed (m/s).
    pub v_ref_mps: f64,
    /// The four wheels' rim speeds (m/s; fl, fr, rl, rr).
    pub wheel_mps: [f64; 4],
    pub slip: [f64; 4],
    pub mu_hat: [f64; 4],
    /// Commanded pressure per wheel (bar).
    pub command_bar: [f64; 4],
    /// The driver's pressure (bar).
    pub driver_bar: f64,
    /// ABS_MODE.
    pub mode: u8,
}

/// The stored freeze frame: the live values in fixed point, as a UDS
/// freeze-frame record carries them (and so that a stored value reads back
/// exactly). `None` is a value that was unknown (NaN) or out of range.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FreezeFrame {
    /// Reference speed (mm/s).
    pub v_ref_mm_s: Option<i32>,
    /// Rim speeds (mm/s).
    pub wheel_mm_s: [Option<i32>; 4],
    /// Slip (1e-4).
    pub slip_e4: [Option<i32>; 4],
    /// μ̂ (1e-4).
    pub mu_e4: [Option<i32>; 4],
    /// Commanded pressure (0.01 bar).
    pub command_cbar: [Option<i32>; 4],
    /// The driver's pressure (0.01 bar).
    pub driver_cbar: Option<i32>,
    pub mode: u8,
}

fn fixed(v: f64, scale: f64) -> Option<i32> {
    let x = (v * scale).round();
    (x.is_finite() && x >= f64::from(i32::MIN) && x <= f64::from(i32::MAX)).then_some(x as i32)
}

fn real(v: Option<i32>, scale: f64) -> f64 {
    v.map_or(f64::NAN, |x| f64::from(x) / scale)
}

impl FreezeFrame {
    /// The freeze frame of these live values.
    pub fn capture(l: &LiveValues) -> FreezeFrame {
        FreezeFrame {
            v_ref_mm_s: fixed(l.v_ref_mps, 1e3),
            wheel_mm_s: l.wheel_mps.map(|v| fixed(v, 1e3)),
            slip_e4: l.slip.map(|v| fixed(v, 1e4)),
            mu_e4: l.mu_hat.map(|v| fixed(v, 1e4)),
            command_cbar: l.command_bar.map(|v| fixed(v, 1e2)),
            driver_cbar: fixed(l.driver_bar, 1e2),
            mode: l.mode,
        }
    }

    /// Back in SI units (NaN where unknown).
    pub fn values(&self) -> LiveValues {
        LiveValues {
            v_ref_mps: real(self.v_ref_mm_s, 1e3),
            wheel_mps: self.wheel_mm_s.map(|v| real(v, 1e3)),
            slip: self.slip_e4.map(|v| real(v, 1e4)),
            mu_hat: self.mu_e4.map(|v| real(v, 1e4)),
            command_bar: self.command_cbar.map(|v| real(v, 1e2)),
            driver_bar: real(self.driver_cbar, 1e2),
            mode: self.mode,
        }
    }
}

/// What the memory keeps of a DTC that failed since the last clear.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Record {
    /// testFailed 0 -> 1 transitions (at least 1).
    pub occurrences: u32,
    /// Wall-clock time of the first and the latest occurrence (ns since the
    /// Unix epoch, as the caller passed it).
    pub first_failure_unix_ns: u64,
    pub last_failure_unix_ns: u64,
    /// The operation cycle of the first failure ([`FaultMemory::operation_cycle`]).
    pub first_failure_cycle: u32,
    /// At the first failure.
    pub freeze_frame: FreezeFrame,
}

/// One DTC's state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct DtcState {
    pub(super) status: u8,
    /// Failed reports towards confirmation (<= CONFIRM_FAILED_REPORTS).
    pub(super) debounce: u8,
    /// Clean cycles towards healing (< AGING_CLEAN_CYCLES).
    pub(super) clean_cycles: u8,
    pub(super) record: Option<Record>,
}

impl DtcState {
    pub(super) const INITIAL: DtcState = DtcState {
        status: INITIAL,
        debounce: 0,
        clean_cycles: 0,
        record: None,
    };
}

/// The fault memory.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FaultMemory {
    pub(super) dtcs: [DtcState; DTC_COUNT],
    /// Operation cycles started since the memory was created.
    pub(super) cycle: u32,
    dtc_setting: bool,
    /// UDS SecurityAccess: wrong keys in a row, kept with the memory so that
    /// a restart (ECUReset, a power cycle) does not give a tester fresh
    /// attempts (`uds::server`).
    pub(super) security_failures: u8,
}

impl Default for FaultMemory {
    fn default() -> Self {
        Self::new()
    }
}

/// A clear's group is none that ISO 14229-1 or absd defines.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("no DTC group 0x{0:06X} (0xFFFFFF all, a DTC number, or a base code with FTB 00)")]
pub struct UnknownGroup(pub u32);

impl FaultMemory {
    /// An empty memory (never cleared: every DTC at [`status::INITIAL`]).
    pub fn new() -> FaultMemory {
        FaultMemory {
            dtcs: [DtcState::INITIAL; DTC_COUNT],
            cycle: 0,
            dtc_setting: true,
            security_failures: 0,
        }
    }

    /// The status byte of `dtc`.
    pub fn status(&self, dtc: Dtc) -> u8 {
        self.state(dtc).status
    }

    /// The record of `dtc`, when it failed since the last clear.
    pub fn record(&self, dtc: Dtc) -> Option<&Record> {
        self.state(dtc).record.as_ref()
    }

    /// Failed reports counted towards confirmation.
    pub fn debounce_count(&self, dtc: Dtc) -> u8 {
        self.state(dtc).debounce
    }

    /// Clean operation cycles counted towards healing.
    pub fn aging_count(&self, dtc: Dtc) -> u8 {
        self.state(dtc).clean_cycles
    }

    /// Operation cycles started since the memory was created.
    pub fn operation_cycle(&self) -> u32 {
        self.cycle
    }

    /// `DTCStatusAvailabilityMask`.
    pub fn status_availability_mask(&self) -> u8 {
        STATUS_AVAILABILITY_MASK
    }

    /// The DTCs whose status has a bit of `mask` (and of the availability
    /// mask), with their status, in table order: UDS 0x19 0x02
    /// (reportDTCByStatusMask).
    pub fn by_status_mask(&self, mask: u8) -> impl Iterator<Item = (Dtc, u8)> + '_ {
        let mask = mask & STATUS_AVAILABILITY_MASK;
        Dtc::all()
            .map(|d| (d, self.status(d)))
            .filter(move |&(_, s)| s & mask != 0)
    }

    /// How many DTCs [`FaultMemory::by_status_mask`] yields: UDS 0x19 0x01.
    pub fn count_by_status_mask(&self, mask: u8) -> usize {
        self.by_status_mask(mask).count()
    }

    /// The DTCs with a record (failed since the last clear), in table order.
    pub fn records(&self) -> impl Iterator<Item = (Dtc, &Record)> + '_ {
        Dtc::all().filter_map(|d| self.record(d).map(|r| (d, r)))
    }

    /// Every DTC with its status, in table order: UDS 0x19 0x0A
    /// (reportSupportedDTC).
    pub fn supported(&self) -> impl Iterator<Item = (Dtc, u8)> + '_ {
        Dtc::all().map(|d| (d, self.status(d)))
    }

    /// ControlDTCSetting (UDS 0x85): `false` freezes every status.
    pub fn set_dtc_setting(&mut self, on: bool) {
        self.dtc_setting = on;
    }

    /// Whether reports update statuses.
    pub fn dtc_setting(&self) -> bool {
        self.dtc_setting
    }

    /// SecurityAccess's wrong keys in a row (a clear of DTCs leaves it).
    pub fn security_failures(&self) -> u8 {
        self.security_failures
    }

    /// Sets [`FaultMemory::security_failures`]; true if it changed.
    pub fn set_security_failures(&mut self, n: u8) -> bool {
        std::mem::replace(&mut self.security_failures, n) != n
    }

    fn state(&self, dtc: Dtc) -> &DtcState {
        &self.dtcs[dtc.index() % DTC_COUNT]
    }

    /// One test result for `dtc` at `now_unix_ns` (wall clock), with the
    /// freeze frame to keep if this is the first failure since the DTC was
    /// cleared. Returns whether anything changed (what the persister must
    /// write). With the DTC setting off, nothing changes.
    pub fn report(
        &mut self,
        dtc: Dtc,
        result: TestResult,
        freeze: &FreezeFrame,
        now_unix_ns: u64,
    ) -> bool {
        if !self.dtc_setting {
            return false;
        }
        let cycle = self.cycle;
        let e = &mut self.dtcs[dtc.index() % DTC_COUNT];
        let before = *e;
        // Any completed test: the "not completed" bits go (ISO 14229-1 D.2,
        // bits 4 and 6: cleared once the test has run, passed or failed).
        e.status &=
            !(TEST_NOT_COMPLETED_SINCE_LAST_CLEAR | TEST_NOT_COMPLETED_THIS_OPERATION_CYCLE);
        match result {
            TestResult::Passed => {
                // Bit 0: testFailed is the latest result.
                e.status &= !TEST_FAILED;
            }
            TestResult::Failed => {
                let new_occurrence = e.status & TEST_FAILED == 0;
                // Bits 0, 1, 2, 5 are set on a failed result (bit 2 pending
                // at once: the standard's "failed in the current or last
                // completed cycle").
                e.status |= TEST_FAILED
                    | TEST_FAILED_THIS_OPERATION_CYCLE
                    | PENDING_DTC
                    | TEST_FAILED_SINCE_LAST_CLEAR;
                // Bit 3 once the confirmation threshold is reached; bit 7
                // with it (the warning indicator of a confirmed DTC).
                e.debounce = e.debounce.saturating_add(1).min(CONFIRM_FAILED_REPORTS);
                if e.debounce >= CONFIRM_FAILED_REPORTS {
                    e.status |= CONFIRMED_DTC | WARNING_INDICATOR_REQUESTED;
                }
                // A failure starts the aging over.
                e.clean_cycles = 0;
                match &mut e.record {
                    None => {
                        e.record = Some(Record {
                            occurrences: 1,
                            first_failure_unix_ns: now_unix_ns,
                            last_failure_unix_ns: now_unix_ns,
                            first_failure_cycle: cycle,
                            freeze_frame: *freeze,
                        })
                    }
                    Some(r) if new_occurrence => {
                        r.occurrences = r.occurrences.saturating_add(1);
                        r.last_failure_unix_ns = now_unix_ns;
                    }
                    Some(_) => {}
                }
            }
        }
        *e != before
    }

    /// Ends the operation cycle in progress and starts the next: for each
    /// DTC whose test ran in the ended cycle and never failed, pending and
    /// the warning indicator go, the debounce starts over, and a DTC with a
    /// record counts one clean cycle towards healing (after
    /// [`AGING_CLEAN_CYCLES`]: confirmed and TFSLC cleared, record removed).
    /// Then every DTC's TFTOC is cleared and TNCTOC set.
    pub fn start_operation_cycle(&mut self) {
        self.cycle = self.cycle.saturating_add(1);
        for e in &mut self.dtcs {
            let tested = e.status & TEST_NOT_COMPLETED_THIS_OPERATION_CYCLE == 0;
            let failed = e.status & TEST_FAILED_THIS_OPERATION_CYCLE != 0;
            if tested && !failed {
                // Bit 2: pending is cleared after a cycle that completed the
                // test without a failure; bit 7 likewise (ISO 14229-1 lets
                // the indicator go when its conditions are no longer met).
                e.status &= !(PENDING_DTC | WARNING_INDICATOR_REQUESTED);
                e.debounce = 0;
                if e.record.is_some() || e.status & CONFIRMED_DTC != 0 {
                    e.clean_cycles = e.clean_cycles.saturating_add(1);
                    if e.clean_cycles >= AGING_CLEAN_CYCLES {
                        // Aged: bit 3 and bit 5 cleared, the record removed.
                        e.status &= !(CONFIRMED_DTC | TEST_FAILED_SINCE_LAST_CLEAR);
                        e.record = None;
                        e.clean_cycles = 0;
                    }
                }
            }
            // Bit 1 cleared and bit 6 set at the start of every cycle.
            e.status &= !TEST_FAILED_THIS_OPERATION_CYCLE;
            e.status |= TEST_NOT_COMPLETED_THIS_OPERATION_CYCLE;
        }
    }

    /// ClearDiagnosticInformation (UDS 0x14): `group` is [`GROUP_ALL`], a
    /// DTC number, or a base code with FTB 0x00 (`0x501100`: every DTC of
    /// wheel-speed sensor FL). Each DTC of the group goes back to
    /// [`status::INITIAL`] (0x50: ISO 14229-1's status after a clear), its
    /// counters to 0 and its record away. Returns how many DTCs it cleared.
    pub fn clear(&mut self, group: u32) -> Result<usize, UnknownGroup> {
        let matches = |n: u32| {
            group == GROUP_ALL || n == group || (group & 0xFF == 0 && n >> 8 == group >> 8)
        };
        let mut n = 0;
        for d in Dtc::all() {
            if matches(d.number()) {
                self.dtcs[d.index() % DTC_COUNT] = DtcState::INITIAL;
                n += 1;
            }
        }
        if n == 0 {
            return Err(UnknownGroup(group));
        }
        Ok(n)
    }
}

#[cfg(test)]
mod tests {
    use super::super::dtc::{Fault, Input, InputFault};
    use super::*;
    use proptest::prelude::*;

    fn wheel_lost() -> Dtc {
        Dtc::of(Fault::Input(Input::WheelFl, InputFault::Lost)).unwrap()
    }

    fn ff(v: f64) -> FreezeFrame {
        FreezeFrame::capture(&LiveValues {
            v_ref_mps: v,
            wheel_mps: [v, v * 0.9, v, v],
            slip: [0.0, 0.1, 0.0, 0.0],
            mu_hat: [0.8; 4],
            command_bar: [50.0, 20.0, 40.0, 40.0],
            driver_bar: 50.0,
            mode: 1,
        })
    }

    /// ISO 14229-1 D.2: a DTC never tested or just cleared is 0x50.
    #[test]
    fn a_new_memory_is_all_initial() {
        let m = FaultMemory::new();
        assert!(Dtc::all().all(|d| m.status(d) == 0x50));
        assert_eq!(m.count_by_status_mask(0x50), DTC_COUNT);
        assert_eq!(m.count_by_status_mask(0x2F), 0);
        assert_eq!(m.status_availability_mask(), 0xFF);
    }

    /// Bits 0, 1, 2, 5 on a failed result, 4 and 6 cleared by any result;
    /// bit 0 cleared by a passed one, the rest kept until the cycle ends.
    #[test]
    fn failed_then_passed_in_one_cycle() {
        let mut m = FaultMemory::new();
        let d = wheel_lost();
        m.start_operation_cycle();
        assert!(m.report(d, TestResult::Failed, &ff(20.0), 100));
        assert_eq!(
            m.status(d),
            TEST_FAILED
                | TEST_FAILED_THIS_OPERATION_CYCLE
                | PENDING_DTC
                | TEST_FAILED_SINCE_LAST_CLEAR
        );
        assert_eq!(m.status(d), 0x27);
        assert!(m.report(d, TestResult::Passed, &ff(0.0), 200));
        assert_eq!(m.status(d), 0x26, "testFailed follows the latest result");
        assert!(!m.report(d, TestResult::Passed, &ff(0.0), 300), "no change");
        // A test that only passed: not-completed bits go, nothing else.
        let e = Dtc::from_index(1).unwrap();
        m.report(e, TestResult::Passed, &ff(0.0), 0);
        assert_eq!(m.status(e), 0x00);
    }

    /// Bit 3 after CONFIRM_FAILED_REPORTS failed reports, bit 7 with it;
    /// passed reports in between do not count down.
    #[test]
    fn debounce_confirms_on_the_third_failed_report() {
        let mut m = FaultMemory::new();
        let d = wheel_lost();
        m.start_operation_cycle();
        m.report(d, TestResult::Failed, &ff(1.0), 1);
        m.report(d, TestResult::Passed, &ff(1.0), 2);
        m.report(d, TestResult::Failed, &ff(1.0), 3);
        assert_eq!(m.status(d) & CONFIRMED_DTC, 0);
        assert_eq!(m.debounce_count(d), 2);
        m.report(d, TestResult::Failed, &ff(1.0), 4);
        assert_eq!(
            m.status(d) & (CONFIRMED_DTC | WARNING_INDICATOR_REQUESTED),
            0x88
        );
        assert_eq!(m.debounce_count(d), CONFIRM_FAILED_REPORTS);
        // A clean cycle resets the debounce of a DTC that is not confirmed.
        let e = Dtc::from_index(2).unwrap();
        m.report(e, TestResult::Failed, &ff(1.0), 5);
        m.report(e, TestResult::Failed, &ff(1.0), 6);
        m.report(e, TestResult::Passed, &ff(1.0), 7);
        m.start_operation_cycle();
        m.report(e, TestResult::Passed, &ff(1.0), 8);
        m.start_operation_cycle();
        assert_eq!(m.debounce_count(e), 0);
        assert_eq!(
            m.status(e) & PENDING_DTC,
            0,
            "pending cleared after a clean cycle"
        );
        m.report(e, TestResult::Failed, &ff(1.0), 9);
        assert_eq!(m.status(e) & CONFIRMED_DTC, 0, "counting starts over");
    }

    /// Bit 1 cleared and bit 6 set at every cycle start; bit 2 and 7 only
    /// after a cycle that tested and never failed; an untested cycle changes
    /// nothing.
    #[test]
    fn operation_cycle_rules() {
        let mut m = FaultMemory::new();
        let d = wheel_lost();
        m.start_operation_cycle();
        for t in 0..3 {
            m.report(d, TestResult::Failed, &ff(1.0), t);
        }
        assert_eq!(m.status(d), 0xAF);
        m.start_operation_cycle();
        // Failed in the last cycle: pending and warning stay.
        assert_eq!(m.status(d), 0xED);
        // A cycle in which the test never ran: nothing changes.
        m.start_operation_cycle();
        assert_eq!(m.status(d), 0xED);
        assert_eq!(m.aging_count(d), 0);
        // A cycle that passed: pending and warning go, confirmed stays.
        m.report(d, TestResult::Passed, &ff(1.0), 10);
        assert_eq!(m.status(d), 0xAC);
        m.start_operation_cycle();
        assert_eq!(m.status(d), 0x68, "confirmed | TFSLC | TNCTOC");
        assert_eq!(m.aging_count(d), 1);
    }

    /// A confirmed DTC heals after AGING_CLEAN_CYCLES clean cycles; a
    /// failure in between starts the count over; untested cycles do not count.
    #[test]
    fn aging_heals_after_the_stated_clean_cycles() {
        let mut m = FaultMemory::new();
        let d = wheel_lost();
        m.start_operation_cycle();
        for t in 0..3 {
            m.report(d, TestResult::Failed, &ff(1.0), t);
        }
        m.report(d, TestResult::Passed, &ff(1.0), 3);
        let clean_cycle = |m: &mut FaultMemory| {
            m.start_operation_cycle();
            m.report(d, TestResult::Passed, &ff(0.0), 0);
        };
        // The first start judges the failed cycle: no count; each later one
        // judges a clean cycle.
        for _ in 0..5 {
            clean_cycle(&mut m);
        }
        assert_eq!(m.aging_count(d), 4);
        m.start_operation_cycle();
        assert_eq!(m.aging_count(d), 5);
        m.start_operation_cycle(); // judges a cycle without a test: no count
        assert_eq!(m.aging_count(d), 5);
        // A failure restarts the aging.
        m.report(d, TestResult::Failed, &ff(1.0), 50);
        m.report(d, TestResult::Passed, &ff(1.0), 51);
        assert_eq!(m.aging_count(d), 0);
        assert_eq!(m.record(d).unwrap().occurrences, 2);
        for _ in 0..AGING_CLEAN_CYCLES - 1 {
            clean_cycle(&mut m);
        }
        assert_eq!(m.status(d) & CONFIRMED_DTC, CONFIRMED_DTC);
        assert!(m.record(d).is_some());
        clean_cycle(&mut m);
        m.start_operation_cycle();
        assert_eq!(
            m.status(d),
            TEST_NOT_COMPLETED_THIS_OPERATION_CYCLE,
            "healed"
        );
        assert!(m.record(d).is_none(), "record removed");
        assert_eq!(m.records().count(), 0);
    }

    /// The freeze frame is the first failure's; occurrences count TF 0 -> 1.
    #[test]
    fn freeze_frame_at_first_failure_and_occurrences() {
        let mut m = FaultMemory::new();
        let d = wheel_lost();
        m.start_operation_cycle();
        m.report(d, TestResult::Failed, &ff(22.2), 1_000);
        m.report(d, TestResult::Failed, &ff(11.1), 2_000); // standing: same occurrence
        m.report(d, TestResult::Passed, &ff(5.0), 3_000);
        m.start_operation_cycle();
        m.report(d, TestResult::Failed, &ff(33.3), 4_000);
        let r = *m.record(d).unwrap();
        assert_eq!(r.occurrences, 2);
        assert_eq!(r.first_failure_unix_ns, 1_000);
        assert_eq!(r.last_failure_unix_ns, 4_000);
        assert_eq!(r.first_failure_cycle, 1);
        assert_eq!(r.freeze_frame, ff(22.2));
        let v = r.freeze_frame.values();
        assert_eq!(v.v_ref_mps, 22.2);
        assert_eq!(v.wheel_mps[1], 19.98);
        assert_eq!(v.command_bar, [50.0, 20.0, 40.0, 40.0]);
        assert_eq!(v.mode, 1);
        // Unknown values stay unknown.
        let u = FreezeFrame::capture(&LiveValues {
            v_ref_mps: f64::NAN,
            driver_bar: f64::INFINITY,
            slip: [1e300, -1e300, 0.5, 0.0],
            ..Default::default()
        });
        assert_eq!(u.v_ref_mm_s, None);
        assert_eq!(u.driver_cbar, None);
        assert_eq!(u.slip_e4, [None, None, Some(5000), Some(0)]);
        assert!(u.values().v_ref_mps.is_nan());
    }

    /// ClearDiagnosticInformation: all, a base code's group, one DTC.
    #[test]
    fn clear_by_group() {
        let mut m = FaultMemory::new();
        m.start_operation_cycle();
        for d in Dtc::all() {
            m.report(d, TestResult::Failed, &ff(1.0), 1);
        }
        assert_eq!(m.count_by_status_mask(TEST_FAILED), DTC_COUNT);
        // Every FTB of C1011 (wheel FL): 8 DTCs.
        assert_eq!(m.clear(0x501100), Ok(8));
        assert_eq!(m.status(wheel_lost()), 0x50);
        assert!(m.record(wheel_lost()).is_none());
        assert_eq!(m.count_by_status_mask(TEST_FAILED), DTC_COUNT - 8);
        let one = Dtc::from_number(0x501264).unwrap();
        assert_eq!(m.clear(0x501264), Ok(1));
        assert_eq!(m.status(one), 0x50);
        assert_eq!(m.clear(0x123456), Err(UnknownGroup(0x123456)));
        assert_eq!(m.clear(0x999900), Err(UnknownGroup(0x999900)));
        assert_eq!(m.clear(GROUP_ALL), Ok(DTC_COUNT));
        assert_eq!(m, {
            let mut n = FaultMemory::new();
            n.start_operation_cycle();
            n
        });
    }

    /// 0x19 0x02: by mask, in table order, with the status.
    #[test]
    fn by_status_mask_lists_matching_dtcs() {
        let mut m = FaultMemory::new();
        m.start_operation_cycle();
        let a = Dtc::from_index(3).unwrap();
        let b = Dtc::from_index(40).unwrap();
        m.report(b, TestResult::Failed, &ff(1.0), 1);
        m.report(a, TestResult::Failed, &ff(1.0), 1);
        m.report(a, TestResult::Passed, &ff(1.0), 2);
        let failed: Vec<_> = m.by_status_mask(TEST_FAILED).collect();
        assert_eq!(failed, vec![(b, 0x27)]);
        let pending: Vec<_> = m.by_status_mask(PENDING_DTC).collect();
        assert_eq!(pending, vec![(a, 0x26), (b, 0x27)]);
        assert_eq!(m.count_by_status_mask(0), 0);
        // 0x19 0x0A: every DTC, a passed one (status 0x00) too.
        assert_eq!(m.supported().count(), DTC_COUNT);
        let c = Dtc::from_index(7).unwrap();
        m.report(c, TestResult::Passed, &ff(1.0), 3);
        assert_eq!(m.count_by_status_mask(0xFF), DTC_COUNT - 1);
        assert!(m.supported().any(|x| x == (c, 0x00)));
    }

    /// ControlDTCSetting off: reports change nothing; on again: they do.
    #[test]
    fn dtc_setting_off_freezes_statuses() {
        let mut m = FaultMemory::new();
        m.start_operation_cycle();
        let d = wheel_lost();
        m.set_dtc_setting(false);
        assert!(!m.dtc_setting());
        assert!(!m.report(d, TestResult::Failed, &ff(1.0), 1));
        assert_eq!(m.status(d), 0x50);
        assert!(m.record(d).is_none());
        m.set_dtc_setting(true);
        assert!(m.report(d, TestResult::Failed, &ff(1.0), 1));
        m.set_dtc_setting(false);
        assert!(!m.report(d, TestResult::Passed, &ff(1.0), 2));
        assert_eq!(m.status(d) & TEST_FAILED, TEST_FAILED);
        // A clear still applies.
        assert_eq!(m.clear(GROUP_ALL), Ok(DTC_COUNT));
        assert_eq!(m.status(d), 0x50);
    }

    #[derive(Clone, Debug)]
    pub(crate) enum Op {
        Report(usize, bool, u64),
        Cycle,
        Clear(u32),
        Setting(bool),
    }

    pub(crate) fn op() -> impl Strategy<Value = Op> {
        prop_oneof![
            8 => (0..DTC_COUNT, any::<bool>(), any::<u64>()).prop_map(|(i, f, t)| Op::Report(i, f, t)),
            3 => Just(Op::Cycle),
            1 => prop_oneof![
                Just(GROUP_ALL),
                any::<u32>(),
                (0..DTC_COUNT).prop_map(|i| Dtc::from_index(i).unwrap().number()),
                (0..DTC_COUNT).prop_map(|i| Dtc::from_index(i).unwrap().number() & !0xFF),
            ].prop_map(Op::Clear),
            1 => any::<bool>().prop_map(Op::Setting),
        ]
    }

    pub(crate) fn apply(m: &mut FaultMemory, o: &Op) {
        match *o {
            Op::Report(i, failed, t) => {
                let d = Dtc::from_index(i).unwrap();
                let r = if failed {
                    TestResult::Failed
                } else {
                    TestResult::Passed
                };
                m.report(d, r, &ff(t as f64 * 1e-9), t);
            }
            Op::Cycle => m.start_operation_cycle(),
            Op::Clear(g) => {
                let _ = m.clear(g);
            }
            Op::Setting(on) => m.set_dtc_setting(on),
        }
    }

    /// The status byte's consistency, whatever happened before.
    pub(crate) fn check_consistent(m: &FaultMemory) -> Result<(), TestCaseError> {
        for d in Dtc::all() {
            let s = m.status(d);
            let has = |b: u8| s & b != 0;
            let r = m.record(d);
            prop_assert!(
                !has(CONFIRMED_DTC) || has(TEST_FAILED_SINCE_LAST_CLEAR),
                "{d}: CDTC => TFSLC ({s:02X})"
            );
            prop_assert!(
                !has(PENDING_DTC) || has(TEST_FAILED_SINCE_LAST_CLEAR),
                "{d}: PDTC => TFSLC"
            );
            prop_assert!(
                !has(TEST_FAILED) || has(TEST_FAILED_SINCE_LAST_CLEAR),
                "{d}: TF => TFSLC"
            );
            prop_assert!(
                !has(TEST_FAILED_THIS_OPERATION_CYCLE) || has(PENDING_DTC),
                "{d}: TFTOC => PDTC"
            );
            prop_assert!(
                !has(WARNING_INDICATOR_REQUESTED) || has(CONFIRMED_DTC),
                "{d}: WIR => CDTC"
            );
            prop_assert!(
                !has(TEST_FAILED_THIS_OPERATION_CYCLE)
                    || !has(TEST_NOT_COMPLETED_THIS_OPERATION_CYCLE),
                "{d}: failed this cycle => completed this cycle"
            );
            prop_assert!(
                !has(TEST_FAILED_SINCE_LAST_CLEAR) || !has(TEST_NOT_COMPLETED_SINCE_LAST_CLEAR),
                "{d}: failed since clear => completed since clear"
            );
            prop_assert!(
                !has(TEST_NOT_COMPLETED_SINCE_LAST_CLEAR)
                    || has(TEST_NOT_COMPLETED_THIS_OPERATION_CYCLE),
                "{d}: TNCSLC => TNCTOC"
            );
            prop_assert_eq!(
                r.is_some(),
                has(TEST_FAILED_SINCE_LAST_CLEAR),
                "{}: record <=> TFSLC",
                d
            );
            if let Some(r) = r {
                prop_assert!(r.occurrences >= 1);
                prop_assert!(r.first_failure_cycle <= m.operation_cycle());
            }
            prop_assert!(m.debounce_count(d) <= CONFIRM_FAILED_REPORTS);
            prop_assert!(m.aging_count(d) < AGING_CLEAN_CYCLES);
        }
        Ok(())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// Random reports, cycles, clears and setting changes never panic
        /// and keep every status byte consistent.
        #[test]
        fn random_sequences_keep_statuses_consistent(ops in proptest::collection::vec(op(), 0..400)) {
            let mut m = FaultMemory::new();
            for o in &ops {
                let before = m.clone();
                apply(&mut m, o);
                check_consistent(&m)?;
                if let Op::Report(..) = o {
                    if !before.dtc_setting() {
                        prop_assert_eq!(&before, &m, "setting off: frozen");
                    }
                }
            }
            // Whatever the memory went through, the file holds it exactly
            // (the DTC setting is not stored: a loaded memory has it on).
            let mut stored = m.clone();
            stored.set_dtc_setting(true);
            prop_assert_eq!(super::super::store::decode(&super::super::store::encode(&m)), Ok(stored));
        }

        /// Many failed reports of one DTC confirm it, however interleaved
        /// with passes, within one cycle.
        #[test]
        fn enough_failures_confirm(passes in proptest::collection::vec(any::<bool>(), 0..20)) {
            let mut m = FaultMemory::new();
            m.start_operation_cycle();
            let d = wheel_lost();
            let mut fails = 0;
            for p in passes {
                let r = if p { TestResult::Passed } else { fails += 1; TestResult::Failed };
                m.report(d, r, &ff(1.0), 0);
            }
            prop_assert_eq!(m.status(d) & CONFIRMED_DTC != 0, fails >= CONFIRM_FAILED_REPORTS);
        }
    }
}
