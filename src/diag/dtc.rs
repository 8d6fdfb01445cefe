//! The DTC table: one diagnostic trouble code per fault absd can detect (or
//! will detect: the rows whose `evidence` says so), as data.
//!
//! # Numbering
//!
//! A DTC is the 3-byte number ISO 14229-1 carries in `DTCAndStatusRecord`
//! (the SAE J2012 / ISO 15031-6 format with a failure-type byte):
//!
//! - bytes 1-2, the base code, as a workshop reads it: the top two bits are
//!   the system (00 P, **01 C chassis**, 10 B, 11 U network), the next two
//!   the first digit (0 SAE-defined, **1 manufacturer**), then three hex
//!   digits. `0x5011` is `C1011`. absd's own faults are chassis,
//!   manufacturer-specific codes `C1xxx` (`0x5xxx`), one base code per
//!   component (a wheel-speed sensor, an input, the command path, the loop,
//!   the configuration); the one SAE-defined code is `U0001` (`0xC001`,
//!   "High Speed CAN Communication Bus") for bus-off, as J2012 defines it.
//! - byte 3, the failure-type byte (FTB), the SAE J2012-DA category that
//!   says how the component failed; each kind of fault uses one FTB whatever
//!   the component ([`InputFault::ftb`]):
//!
//! | FTB | J2012-DA meaning | absd's fault |
//! |---|---|---|
//! | 0x87 | missing message | input lost (no sample within its timeout) |
//! | 0x64 | signal plausibility failure | implausible value (SNA, range, rate, pedal) |
//! | 0x2F | signal erratic | wheel speed erratic (repeated impossible jumps) |
//! | 0x31 | no signal | wheel speed open (0 while the other wheels turn) |
//! | 0x2A | signal stuck in range | wheel speed frozen while the others change |
//! | 0x62 | signal compare failure | wheel speed off the other wheels |
//! | 0x82 | alive / sequence counter incorrect | input message integrity (second sender, sender change) |
//! | 0x8F | erratic (bus signal / message) | input message rate (more frames than its cycle allows) |
//! | 0x93 | no operation | brake-pressure commands withheld |
//! | 0x92 | performance or incorrect operation | command transmit errors, control-loop overruns |
//! | 0x88 | bus off | the CAN controller went bus-off |
//! | 0x47 | watchdog / safety µC failure | control loop stalled (watchdog not fed) |
//! | 0x52 | not activated | real-time set-up requested but not applied |
//!
//! The full number is `base << 8 | ftb`: `0x501187` is `C1011-87`, wheel
//! speed FL lost. Group numbers for `ClearDiagnosticInformation` follow from
//! it: `base << 8` (FTB 0x00, which no DTC uses) is every FTB of that
//! component, `0xFFFFFF` everything ([`crate::diag::memory::FaultMemory::clear`]).
//!
//! # What a row is about
//!
//! Inputs are named by their role (the wheel-speed sensor FL, the driver's
//! brake pressure, ...), not by the CAN message that carries them: which
//! message carries which input is the configuration's, and a DTC number has
//! to mean the same thing on every car. A message found compromised
//! (`supervisor::integrity`) makes every input it carries lost with
//! [`crate::supervisor::FaultReason::Compromised`]; each of those inputs gets
//! its own integrity or rate DTC, so that the tester sees which functions
//! the fault took away.
//!
//! The wheel speeds have the sensor DTCs of `supervisor::wheel_sensor`
//! (open, stuck, erratic, offset) besides the ones every input has (lost,
//! implausible, integrity, rate). The actuator-path, loop and configuration
//! rows are judged by the daemon's wiring from counters
//! (`runtime::service::diagnostics`: the `evidence` column says which);
//! [`DtcInfo::detected`] is false for the two it does not judge (commands
//! withheld follow from the driver input's own DTC; a watchdog kill ends
//! the process that would record it).

use crate::supervisor::{Compromise, FaultReason, SensorFault};

/// An input absd supervises, by role.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Input {
    WheelFl,
    WheelFr,
    WheelRl,
    WheelRr,
    /// The ground (reference) speed input, when configured.
    ReferenceSpeed,
    /// Longitudinal acceleration.
    Ax,
    YawRate,
    /// The driver's brake pressure (the driver demand).
    Driver,
    /// The brake pedal switch.
    Pedal,
}

impl Input {
    /// The wheel input of index `k` (0 fl, 1 fr, 2 rl, 3 rr, as
    /// `config::WHEEL_NAMES`); None for any other index.
    pub fn wheel(k: usize) -> Option<Input> {
        [
            Input::WheelFl,
            Input::WheelFr,
            Input::WheelRl,
            Input::WheelRr,
        ]
        .get(k)
        .copied()
    }
}

/// How an input failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum InputFault {
    /// No sample within the timeout (`FaultReason::Timeout`).
    Lost,
    /// SNA, out of range, or an impossible change (`FaultReason::Implausible`,
    /// `SensorFault::Signal`).
    Implausible,
    /// Wheel speed: repeated jumps beyond what a wheel can do.
    Erratic,
    /// Wheel speed: no signal while the other wheels turn.
    Open,
    /// Wheel speed: frozen while the other wheels change.
    Stuck,
    /// Wheel speed: off the other wheels.
    Offset,
    /// Its message shows a second sender or a sender change.
    Integrity,
    /// Its message comes faster than its cycle allows (flood).
    Rate,
}

impl InputFault {
    /// Every kind, in the table's order (a wheel has a DTC of each).
    pub const ALL: [InputFault; 8] = [
        InputFault::Lost,
        InputFault::Implausible,
        InputFault::Erratic,
        InputFault::Open,
        InputFault::Stuck,
        InputFault::Offset,
        InputFault::Integrity,
        InputFault::Rate,
    ];

    /// The kind of a supervisor fault.
    pub fn from_reason(r: FaultReason) -> InputFault {
        match r {
            FaultReason::Timeout => InputFault::Lost,
            FaultReason::Implausible => InputFault::Implausible,
            FaultReason::Sensor(SensorFault::Signal) => InputFault::Implausible,
            FaultReason::Sensor(SensorFault::Erratic) => InputFault::Erratic,
            FaultReason::Sensor(SensorFault::Open) => InputFault::Open,
            FaultReason::Sensor(SensorFault::Stuck) => InputFault::Stuck,
            FaultReason::Sensor(SensorFault::Offset) => InputFault::Offset,
            FaultReason::Compromised(Compromise::Flood) => InputFault::Rate,
            FaultReason::Compromised(Compromise::Interleaved | Compromise::SenderChanged) => {
                InputFault::Integrity
            }
        }
    }

    /// The failure-type byte (see the module doc's table).
    pub const fn ftb(self) -> u8 {
        match self {
            InputFault::Lost => 0x87,
            InputFault::Implausible => 0x64,
            InputFault::Erratic => 0x2F,
            InputFault::Open => 0x31,
            InputFault::Stuck => 0x2A,
            InputFault::Offset => 0x62,
            InputFault::Integrity => 0x82,
            InputFault::Rate => 0x8F,
        }
    }
}

/// A fault absd detects, or will.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Fault {
    Input(Input, InputFault),
    /// Brake-pressure commands withheld (driver demand unknown).
    CommandsWithheld,
    /// Command frames the socket refused.
    TxErrors,
    /// The CAN controller went bus-off.
    BusOff,
    /// Control periods missed.
    LoopOverrun,
    /// The control loop made no progress for the watchdog's interval.
    Watchdog,
    /// `[realtime]` asked for mlockall / SCHED_FIFO / affinity and did not get it.
    RealtimeNotApplied,
}

impl Fault {
    /// The fault of `input` for a supervisor reason.
    pub fn of_input(input: Input, r: FaultReason) -> Fault {
        Fault::Input(input, InputFault::from_reason(r))
    }
}

/// A component group, for listings and documentation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Group {
    WheelSensors,
    Inputs,
    ActuatorPath,
    ControlLoop,
    Configuration,
}

/// One row of the table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DtcInfo {
    /// The 3-byte DTC number (`base << 8 | ftb`).
    pub number: u32,
    pub fault: Fault,
    pub group: Group,
    /// What a tester shows.
    pub name: &'static str,
    /// Where absd finds the evidence today.
    pub evidence: &'static str,
    /// The evidence is a judged fault today (a supervisor transition), not
    /// only a counter the daemon's wiring has yet to judge.
    pub detected: bool,
}

const fn wheel_rows(base: u32, input: Input, names: [&'static str; 8]) -> [DtcInfo; 8] {
    let kinds = InputFault::ALL;
    let evidence = [
        "supervisor: InputMonitor timeout of the wheel's speed",
        "supervisor: wheel_sensor Signal (SNA, range) or an implausible sample",
        "supervisor: wheel_sensor Erratic",
        "supervisor: wheel_sensor Open",
        "supervisor: wheel_sensor Stuck",
        "supervisor: wheel_sensor Offset",
        "supervisor::integrity: Interleaved or SenderChanged on the wheel's message",
        "supervisor::integrity: Flood on the wheel's message",
    ];
    let mut out = [DtcInfo {
        number: 0,
        fault: Fault::Watchdog,
        group: Group::WheelSensors,
        name: "",
        evidence: "",
        detected: true,
    }; 8];
    let mut i = 0;
    while i < 8 {
        out[i] = DtcInfo {
            number: base << 8 | kinds[i].ftb() as u32,
            fault: Fault::Input(input, kinds[i]),
            group: Group::WheelSensors,
            name: names[i],
            evidence: evidence[i],
            detected: true,
        };
        i += 1;
    }
    out
}

const fn input_rows(base: u32, input: Input, names: [&'static str; 4]) -> [DtcInfo; 4] {
    let kinds = [
        InputFault::Lost,
        InputFault::Implausible,
        InputFault::Integrity,
        InputFault::Rate,
    ];
    let evidence = [
        "supervisor: InputMonitor timeout",
        "supervisor: range/SNA check (the driver's pressure: DriverPlausibility rates and pedal)",
        "supervisor::integrity: Interleaved or SenderChanged on the input's message",
        "supervisor::integrity: Flood on the input's message",
    ];
    let mut out = [DtcInfo {
        number: 0,
        fault: Fault::Watchdog,
        group: Group::Inputs,
        name: "",
        evidence: "",
        detected: true,
    }; 4];
    let mut i = 0;
    while i < 4 {
        out[i] = DtcInfo {
            number: base << 8 | kinds[i].ftb() as u32,
            fault: Fault::Input(input, kinds[i]),
            group: Group::Inputs,
            name: names[i],
            evidence: evidence[i],
            detected: true,
        };
        i += 1;
    }
    out
}

macro_rules! wheel {
    ($base:expr, $input:expr, $w:literal) => {
        wheel_rows(
            $base,
            $input,
            [
                concat!("wheel speed ", $w, ": lost (no sample within the timeout)"),
                concat!("wheel speed ", $w, ": implausible (SNA or out of range)"),
                concat!("wheel speed ", $w, ": erratic (repeated impossible jumps)"),
                concat!(
                    "wheel speed ",
                    $w,
                    ": no signal while the other wheels turn"
                ),
                concat!("wheel speed ", $w, ": stuck while the other wheels change"),
                concat!("wheel speed ", $w, ": off the other wheels"),
                concat!(
                    "wheel speed ",
                    $w,
                    ": message integrity (second sender or sender change)"
                ),
                concat!(
                    "wheel speed ",
                    $w,
                    ": message rate (more frames than its cycle allows)"
                ),
            ],
        )
    };
}

macro_rules! input {
    ($base:expr, $input:expr, $what:literal) => {
        input_rows(
            $base,
            $input,
            [
                concat!($what, ": lost (no sample within the timeout)"),
                concat!($what, ": implausible value"),
                concat!(
                    $what,
                    ": message integrity (second sender or sender change)"
                ),
                concat!($what, ": message rate (more frames than its cycle allows)"),
            ],
        )
    };
}

const WHEEL_FL: [DtcInfo; 8] = wheel!(0x5011, Input::WheelFl, "FL");
const WHEEL_FR: [DtcInfo; 8] = wheel!(0x5012, Input::WheelFr, "FR");
const WHEEL_RL: [DtcInfo; 8] = wheel!(0x5013, Input::WheelRl, "RL");
const WHEEL_RR: [DtcInfo; 8] = wheel!(0x5014, Input::WheelRr, "RR");
const REFERENCE: [DtcInfo; 4] = input!(0x5021, Input::ReferenceSpeed, "reference (ground) speed");
const AX: [DtcInfo; 4] = input!(0x5022, Input::Ax, "longitudinal acceleration");
const YAW: [DtcInfo; 4] = input!(0x5023, Input::YawRate, "yaw rate");
const DRIVER: [DtcInfo; 4] = input!(0x5031, Input::Driver, "driver brake pressure");
const PEDAL: [DtcInfo; 4] = input!(0x5032, Input::Pedal, "brake pedal switch");

const SYSTEM: [DtcInfo; 6] = [
    DtcInfo {
        number: 0x504193,
        fault: Fault::CommandsWithheld,
        group: Group::ActuatorPath,
        name: "brake pressure command: withheld (driver demand unknown)",
        evidence: "Counters::commands_withheld (counted, not judged yet)",
        detected: false,
    },
    DtcInfo {
        number: 0x504192,
        fault: Fault::TxErrors,
        group: Group::ActuatorPath,
        name: "brake pressure command: transmit errors",
        evidence: "Counters::tx_errors: any refused command frame in a report interval",
        detected: true,
    },
    DtcInfo {
        number: 0xC00188,
        fault: Fault::BusOff,
        group: Group::ActuatorPath,
        name: "CAN bus: bus-off",
        evidence: "error frames: the controller bus-off (Counters::bus_state, bus_off)",
        detected: true,
    },
    DtcInfo {
        number: 0x505192,
        fault: Fault::LoopOverrun,
        group: Group::ControlLoop,
        name: "control loop: periods missed (overruns)",
        evidence: "Counters::overruns: more than 5 missed periods in a report interval",
        detected: true,
    },
    DtcInfo {
        number: 0x505147,
        fault: Fault::Watchdog,
        group: Group::ControlLoop,
        name: "control loop: no progress within the watchdog interval",
        evidence: "service: WATCHDOG=1 withheld when Counters::steps did not move (not judged yet)",
        detected: false,
    },
    DtcInfo {
        number: 0x506152,
        fault: Fault::RealtimeNotApplied,
        group: Group::Configuration,
        name: "configuration: real-time set-up requested but not applied",
        evidence: "timing::apply_realtime's failures (requested, not applied)",
        detected: true,
    },
];

/// Number of DTCs in the table.
pub const DTC_COUNT: usize = 4 * 8 + 5 * 4 + 6;

const fn build() -> [DtcInfo; DTC_COUNT] {
    let parts: [&[DtcInfo]; 10] = [
        &WHEEL_FL, &WHEEL_FR, &WHEEL_RL, &WHEEL_RR, &REFERENCE, &AX, &YAW, &DRIVER, &PEDAL, &SYSTEM,
    ];
    let mut out = [SYSTEM[0]; DTC_COUNT];
    let mut n = 0;
    let mut p = 0;
    while p < parts.len() {
        let mut i = 0;
        while i < parts[p].len() {
            out[n] = parts[p][i];
            n += 1;
            i += 1;
        }
        p += 1;
    }
    assert!(n == DTC_COUNT, "DTC_COUNT matches the rows");
    out
}

/// Every DTC absd defines, in table order (wheel sensors FL, FR, RL, RR,
/// the other inputs, the actuator path, the loop, the configuration).
pub static DTC_TABLE: [DtcInfo; DTC_COUNT] = build();

/// A DTC of the table (its index; only the table makes one, so every `Dtc`
/// has a row).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Dtc(u8);

impl Dtc {
    /// The DTC of a fault; None for a combination the table does not have
    /// (an erratic acceleration).
    pub fn of(fault: Fault) -> Option<Dtc> {
        DTC_TABLE
            .iter()
            .position(|r| r.fault == fault)
            .map(|i| Dtc(i as u8))
    }

    /// The DTC with this 3-byte number.
    pub fn from_number(number: u32) -> Option<Dtc> {
        DTC_TABLE
            .iter()
            .position(|r| r.number == number)
            .map(|i| Dtc(i as u8))
    }

    /// The DTC at table index `i`.
    pub fn from_index(i: usize) -> Option<Dtc> {
        (i < DTC_COUNT).then_some(Dtc(i as u8))
    }

    /// Every DTC in table order.
    pub fn all() -> impl Iterator<Item = Dtc> {
        (0..DTC_COUNT).map(|i| Dtc(i as u8))
    }

    /// The table index.
    pub fn index(self) -> usize {
        self.0 as usize
    }

    /// The row.
    pub fn info(self) -> &'static DtcInfo {
        &DTC_TABLE[self.index() % DTC_COUNT]
    }

    /// The 3-byte number.
    pub fn number(self) -> u32 {
        self.info().number
    }

    /// The name a tester shows.
    pub fn name(self) -> &'static str {
        self.info().name
    }
}

impl std::fmt::Display for Dtc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} {}", code_text(self.number()), self.name())
    }
}

/// The workshop form of a 3-byte DTC number: `0x501187` is `C1011-87`.
pub fn code_text(number: u32) -> String {
    let system = ['P', 'C', 'B', 'U'][((number >> 22) & 3) as usize];
    format!(
        "{system}{}{:03X}-{:02X}",
        (number >> 20) & 3,
        (number >> 8) & 0xFFF,
        number & 0xFF
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_unique_three_byte_and_group_free() {
        for (i, a) in DTC_TABLE.iter().enumerate() {
            assert!(a.number <= 0xFF_FFFF, "{:06X}", a.number);
            assert_ne!(a.number & 0xFF, 0, "FTB 0x00 is a group number");
            assert!(!a.name.is_empty() && !a.evidence.is_empty());
            for b in &DTC_TABLE[i + 1..] {
                assert_ne!(a.number, b.number, "{}", a.name);
                assert_ne!(a.fault, b.fault, "{}", a.name);
            }
        }
    }

    #[test]
    fn every_supervisor_fault_of_every_wheel_has_a_dtc() {
        let reasons = [
            FaultReason::Timeout,
            FaultReason::Implausible,
            FaultReason::Sensor(SensorFault::Signal),
            FaultReason::Sensor(SensorFault::Erratic),
            FaultReason::Sensor(SensorFault::Open),
            FaultReason::Sensor(SensorFault::Stuck),
            FaultReason::Sensor(SensorFault::Offset),
            FaultReason::Compromised(Compromise::Flood),
            FaultReason::Compromised(Compromise::Interleaved),
            FaultReason::Compromised(Compromise::SenderChanged),
        ];
        for k in 0..4 {
            let w = Input::wheel(k).unwrap();
            for r in reasons {
                let d = Dtc::of(Fault::of_input(w, r)).expect("wheel DTC");
                assert!(d.info().detected);
            }
        }
        assert_eq!(Input::wheel(4), None);
        // The other inputs: what their monitors can report.
        for i in [
            Input::ReferenceSpeed,
            Input::Ax,
            Input::YawRate,
            Input::Driver,
            Input::Pedal,
        ] {
            for r in [
                FaultReason::Timeout,
                FaultReason::Implausible,
                FaultReason::Compromised(Compromise::Flood),
                FaultReason::Compromised(Compromise::SenderChanged),
            ] {
                assert!(Dtc::of(Fault::of_input(i, r)).is_some(), "{i:?} {r:?}");
            }
        }
        assert_eq!(Dtc::of(Fault::Input(Input::Ax, InputFault::Erratic)), None);
    }

    #[test]
    fn workshop_text_and_lookup() {
        let d = Dtc::of(Fault::Input(Input::WheelFl, InputFault::Lost)).unwrap();
        assert_eq!(d.number(), 0x501187);
        assert_eq!(code_text(d.number()), "C1011-87");
        assert_eq!(code_text(0xC00188), "U0001-88");
        assert_eq!(Dtc::from_number(0x501187), Some(d));
        assert_eq!(Dtc::from_number(0x123456), None);
        assert_eq!(Dtc::from_index(DTC_COUNT), None);
        assert_eq!(Dtc::all().count(), DTC_COUNT);
        let e = Dtc::of(Fault::Input(Input::WheelRr, InputFault::Offset)).unwrap();
        assert_eq!(code_text(e.number()), "C1014-62");
        assert!(e.to_string().contains("RR: off the other wheels"));
    }

    /// docs/diagnostics.md lists every row as the table has it.
    #[test]
    fn the_documented_table_is_this_table() {
        let doc = include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/diagnostics.md"));
        let rows = doc
            .lines()
            .filter(|l| l.starts_with("| C") || l.starts_with("| U"));
        assert_eq!(rows.count(), DTC_COUNT, "one row per DTC");
        for d in &DTC_TABLE {
            let row = format!(
                "| {} | 0x{:06X} | {} |",
                code_text(d.number),
                d.number,
                d.name
            );
            assert!(doc.contains(&row), "docs/diagnostics.md lacks {row}");
        }
    }
}
