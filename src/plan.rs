//! The plan the control loop runs: the fixed, allocation-free tables that
//! `config::resolve` compiles a configuration into against the DBC, and that
//! the receive thread (`runtime::rx`), the snapshot and the loop
//! (`runtime::core`) read: each input message's slot with its codecs, unit
//! conversions, integrity and rate checks; where each input sits; the command
//! and status frames' codecs.
//!
//! It exists so that runtime, capture, report and monitor can read what the
//! loop runs without reaching into the configuration's schema or its
//! resolver: `config` produces a plan, `runtime` runs it, and this module
//! sits below both (it uses only `dbc` and `protection`).

use crate::dbc::units::SpeedUnit;
use crate::dbc::{E2eSpec, SecOcSpec, SignalCodec};
use crate::protection::secoc::Authenticator;

/// Everything the receive thread and the loop run, compiled from one
/// configuration: the input slots, where each input sits, the outputs'
/// codecs, the period. `config::Resolved` carries it beside the
/// configuration it came from (whose controller, supervision and telemetry
/// sections `runtime::core` reads as they are).
#[derive(Clone, Debug)]
pub struct Plan {
    pub slots: Vec<RxMessage>,
    pub wheels: [InputRef; 4],
    pub reference_speed: Option<InputRef>,
    pub ax: Option<InputRef>,
    pub yaw_rate: Option<InputRef>,
    pub driver_pressure: InputRef,
    pub pedal: Option<InputRef>,
    /// Frame mode: the slot whose new samples trigger a step.
    pub trigger_slot: usize,
    pub command: CommandSpec,
    pub status: Option<StatusSpec>,
    pub period_ns: u64,
    /// The keyed authenticator when `[secoc]` is configured.
    pub secoc: Option<Authenticator>,
    /// Per wheel: its speed is held between frames (timer mode and a
    /// message cycle of at least 2 loop periods: a 50-100 Hz car).
    pub wheel_held: [bool; 4],
    /// Per wheel: a frame repeating the last value counts as held
    /// (`inputs.wheel_speed.<w>.held_on_repeat`).
    pub wheel_held_on_repeat: [bool; 4],
}

impl Plan {
    /// Identifiers to pass through the kernel filter.
    pub fn filters(&self) -> Vec<(u32, bool)> {
        self.slots.iter().map(|s| (s.id, s.extended)).collect()
    }

    /// The (raw id, extended) pairs absd sends: the command, then the
    /// status message if there is one.
    pub fn tx_ids(&self) -> Vec<(u32, bool)> {
        let mut ids = vec![(self.command.id, self.command.extended)];
        if let Some(s) = &self.status {
            ids.push((s.id, s.extended));
        }
        ids
    }
}

/// Most distinct input messages absd listens to.
pub const MAX_SLOTS: usize = 8;
/// Most values decoded from one input message.
pub const MAX_VALUES: usize = 8;

/// How a decoded physical value becomes the SI value the loop uses.
#[derive(Clone, Copy, Debug)]
pub enum Conversion {
    /// A wheel speed: unit to rad/s on this radius, then scale.
    WheelSpeed {
        unit: SpeedUnit,
        radius_m: f64,
        scale: f64,
    },
    /// Anything else: physical value times scale.
    Linear { scale: f64 },
}

/// One value decoded from an input message.
#[derive(Clone, Copy, Debug)]
pub struct ValueSpec {
    pub codec: SignalCodec,
    pub conv: Conversion,
    /// The all-ones raw value means "signal not available".
    pub sna_all_ones: bool,
    /// Multiplexor value this signal needs, with the multiplexor's codec.
    pub mux: Option<(SignalCodec, u64)>,
}

/// An input message: what the receive thread decodes into one snapshot slot.
#[derive(Clone, Debug)]
pub struct RxMessage {
    pub name: String,
    pub id: u32,
    pub extended: bool,
    /// Payload bytes the DBC declares; shorter frames are rejected.
    pub size: usize,
    pub e2e: Option<E2eSpec>,
    pub values: Vec<ValueSpec>,
    /// The message's cycle time.
    pub cycle_ns: u64,
    /// The shortest timeout of the inputs it carries: the silence that ends a
    /// compromise (a sender restart).
    pub silence_ns: u64,
    /// The rate the receive thread enforces per frame.
    pub rx_rate: Option<RxRate>,
    /// SecOC verification of this message (with `[secoc]`).
    pub secoc: Option<SecOcRx>,
}

/// What the receive side needs to verify one message's SecOC fields.
#[derive(Clone, Debug)]
pub struct SecOcRx {
    pub spec: SecOcSpec,
    pub auth: Authenticator,
    pub window: u64,
}

/// The rate limit of an input message (see `supervisor::integrity`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RxRate {
    pub cycle_ns: u64,
    pub tolerance: f64,
    pub burst_frames: f64,
    /// The time the rate is judged in.
    pub clock: RateClock,
}

/// The time base of the receive-side rate check.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RateClock {
    /// Timer mode: each frame's arrival stamp (the kernel's receive time).
    Arrival,
    /// Frame mode: bus time as the trigger message counts it, one period per
    /// accepted sample of slot `trigger_slot` published before the frame.
    /// Deterministic (a lockstep plant may run at any wall-clock pace), and
    /// a backlog read in one burst keeps the ratio of the messages in it.
    Triggers { trigger_slot: usize, period_ns: u64 },
}

/// Where the loop finds one input.
#[derive(Clone, Copy, Debug)]
pub struct InputRef {
    pub slot: usize,
    pub value: usize,
    /// Timeout: configured periods times the message's cycle time.
    pub timeout_ns: u64,
    /// The message's cycle time.
    pub cycle_ns: u64,
}

/// The brake-pressure command message.
#[derive(Clone, Copy, Debug)]
pub struct CommandSpec {
    pub id: u32,
    pub extended: bool,
    pub size: usize,
    pub fd: bool,
    pub e2e: Option<E2eSpec>,
    pub secoc: Option<SecOcSpec>,
    pub pressure: [SignalCodec; 4],
    pub abs_flag: Option<[SignalCodec; 4]>,
}

/// The status message (signal names as in dbc/abs.dbc; missing ones are skipped).
#[derive(Clone, Copy, Debug)]
pub struct StatusSpec {
    pub id: u32,
    pub extended: bool,
    pub size: usize,
    pub fd: bool,
    pub e2e: Option<E2eSpec>,
    pub secoc: Option<SecOcSpec>,
    pub interval_ns: u64,
    pub page: SignalCodec,
    pub mode: Option<SignalCodec>,
    pub wheel_state: [Option<SignalCodec>; 4],
    pub flt_wss: [Option<SignalCodec>; 4],
    pub flt_ref_speed: Option<SignalCodec>,
    pub flt_driver: Option<SignalCodec>,
    pub flt_bus: Option<SignalCodec>,
    pub flt_overrun: Option<SignalCodec>,
    pub flt_rx_reject: Option<SignalCodec>,
    pub flt_shutdown: Option<SignalCodec>,
    /// An input message compromised (now or since the last status).
    pub flt_rx_integrity: Option<SignalCodec>,
    /// A frame failed authentication since the last status (SecOC).
    pub flt_rx_auth: Option<SignalCodec>,
    /// Input messages found compromised since start, mod 16.
    pub cnt_rx_integrity: Option<SignalCodec>,
    pub cnt_overrun: Option<SignalCodec>,
    pub cnt_rx_rejected: Option<SignalCodec>,
    pub slip: [Option<SignalCodec>; 4],
    pub mu: [Option<SignalCodec>; 4],
    /// Page 3 (when the DBC has it): the brake-gain estimate per wheel.
    pub gain: [Option<SignalCodec>; 4],
}

impl StatusSpec {
    /// Pages sent per status interval: 0 state, 1 slip, 2 μ̂, and 3 the
    /// brake-gain estimate when the DBC declares its signals.
    pub fn pages(&self) -> usize {
        if self.gain.iter().any(Option::is_some) {
            4
        } else {
            3
        }
    }
}
