//! What a bus capture says about absd, decoded per the configuration: the inputs absd was given
//! (through the daemon's own receive-side checks, so a frame the daemon would have rejected is
//! rejected here too), the commands it sent and its status pages.
//!
//! Why through the configuration and not a fixed DBC: the configuration names the command and
//! status messages and the input signals in whatever DBC the vehicle uses, so `absd report` and
//! `absd monitor` work on any bus absd runs on, with the same unit conversions the daemon uses.

use crate::config::Resolved;
use crate::dbc::SignalCodec;
use crate::frame::Frame;
use crate::plan::{InputRef, MAX_VALUES};
use crate::runtime::rx::{Reject, RxDecoder, Verdict};
use embedded_can::Frame as _;

/// A command frame, decoded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CommandObs {
    /// Commanded pressure per wheel (bar), FL FR RL RR.
    pub pressure_bar: [f64; 4],
    /// "ABS intervening" flags (false where the message has none).
    pub abs: [bool; 4],
    /// CRC and length as the DBC declares them (alive counter not judged).
    pub intact: bool,
}

/// Status page 0: mode, wheel states, fault bits and counters.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StateObs {
    pub mode: u8,
    /// 0 inactive, 1 controlling, 2 degraded.
    pub wheel_state: [u8; 4],
    pub faults: Faults,
    pub cnt_overrun: u32,
    pub cnt_rx_rejected: u32,
}

/// The fault bits of status page 0.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Faults {
    pub wss: [bool; 4],
    pub ref_speed: bool,
    pub driver: bool,
    pub bus: bool,
    pub overrun: bool,
    pub rx_reject: bool,
    pub shutdown: bool,
}

impl Faults {
    /// Names of the bits that are set, in DBC order.
    pub fn names(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        for (k, n) in ["WSS_FL", "WSS_FR", "WSS_RL", "WSS_RR"].iter().enumerate() {
            if self.wss[k] {
                v.push(*n);
            }
        }
        for (set, n) in [
            (self.ref_speed, "REF_SPEED"),
            (self.driver, "DRIVER_DEMAND"),
            (self.bus, "BUS"),
            (self.overrun, "OVERRUN"),
            (self.rx_reject, "RX_REJECT"),
            (self.shutdown, "SHUTDOWN"),
        ] {
            if set {
                v.push(n);
            }
        }
        v
    }

    /// Bit k set for fault k of [`Faults::ALL`].
    pub fn bits(&self) -> u16 {
        let f = [
            self.wss[0],
            self.wss[1],
            self.wss[2],
            self.wss[3],
            self.ref_speed,
            self.driver,
            self.bus,
            self.overrun,
            self.rx_reject,
            self.shutdown,
        ];
        f.iter()
            .enumerate()
            .fold(0, |b, (k, &s)| b | (u16::from(s) << k))
    }

    /// Every fault name, in bit order of [`Faults::bits`].
    pub const ALL: [&'static str; 10] = [
        "WSS_FL",
        "WSS_FR",
        "WSS_RL",
        "WSS_RR",
        "REF_SPEED",
        "DRIVER_DEMAND",
        "BUS",
        "OVERRUN",
        "RX_REJECT",
        "SHUTDOWN",
    ];
}

/// One status page.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StatusObs {
    State(StateObs),
    Slip([f64; 4]),
    Mu([f64; 4]),
    /// A page number the configuration does not know, or a frame failing its CRC.
    Bad,
}

/// What one frame was.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Observation {
    /// An input frame the daemon would accept; its values are in [`Observer::inputs`].
    Input {
        slot: usize,
    },
    /// An input frame the daemon would reject.
    InputRejected {
        slot: usize,
        reason: Reject,
    },
    Command(CommandObs),
    Status(StatusObs),
    /// Not a frame absd reads or sends.
    Other,
}

/// Decodes frames per one resolved configuration.
pub struct Observer {
    rx: RxDecoder,
    r: Resolved,
}

fn dec(c: &Option<SignalCodec>, d: &[u8]) -> f64 {
    c.as_ref().and_then(|c| c.decode(d)).unwrap_or(f64::NAN)
}

fn bit(c: &Option<SignalCodec>, d: &[u8]) -> bool {
    c.as_ref().and_then(|c| c.decode_raw(d)).unwrap_or(0) != 0
}

impl Observer {
    pub fn new(r: &Resolved) -> Self {
        Observer {
            rx: RxDecoder::new(&r.plan.slots),
            r: r.clone(),
        }
    }

    /// The configuration in use.
    pub fn resolved(&self) -> &Resolved {
        &self.r
    }

    /// The latest accepted values of an input slot (NaN for a rejected signal).
    pub fn inputs(&self, slot: usize) -> &[f64; MAX_VALUES] {
        self.rx.values(slot)
    }

    /// A configured input's latest value.
    pub fn input(&self, ir: InputRef) -> f64 {
        self.rx.values(ir.slot)[ir.value]
    }

    /// Decodes one frame.
    pub fn observe(&mut self, f: &Frame) -> Observation {
        match self.rx.decode(f) {
            Verdict::Accepted { slot, .. } => return Observation::Input { slot },
            Verdict::Rejected { slot, reason } => {
                return Observation::InputRejected { slot, reason }
            }
            Verdict::Unknown => {}
        }
        let (id, ext, d) = (f.raw_id(), f.is_extended(), f.data());
        let c = &self.r.plan.command;
        if id == c.id && ext == c.extended {
            let intact = d.len() >= c.size
                && c.e2e
                    .as_ref()
                    .is_none_or(|e| crate::protection::verify(e, d).is_ok());
            let mut o = CommandObs {
                pressure_bar: [f64::NAN; 4],
                abs: [false; 4],
                intact,
            };
            if d.len() >= c.size {
                for k in 0..4 {
                    o.pressure_bar[k] = c.pressure[k].decode(d).unwrap_or(f64::NAN);
                    if let Some(flags) = &c.abs_flag {
                        o.abs[k] = flags[k].decode_raw(d).unwrap_or(0) != 0;
                    }
                }
            }
            return Observation::Command(o);
        }
        let Some(st) = &self.r.plan.status else {
            return Observation::Other;
        };
        if id != st.id || ext != st.extended {
            return Observation::Other;
        }
        let intact = d.len() >= st.size
            && st
                .e2e
                .as_ref()
                .is_none_or(|e| crate::protection::verify(e, d).is_ok());
        if !intact {
            return Observation::Status(StatusObs::Bad);
        }
        let per_wheel = |c: &[Option<SignalCodec>; 4]| std::array::from_fn(|k| dec(&c[k], d));
        Observation::Status(match st.page.decode_raw(d) {
            Some(0) => StatusObs::State(StateObs {
                mode: dec(&st.mode, d) as u8,
                wheel_state: std::array::from_fn(|k| dec(&st.wheel_state[k], d) as u8),
                faults: Faults {
                    wss: std::array::from_fn(|k| bit(&st.flt_wss[k], d)),
                    ref_speed: bit(&st.flt_ref_speed, d),
                    driver: bit(&st.flt_driver, d),
                    bus: bit(&st.flt_bus, d),
                    overrun: bit(&st.flt_overrun, d),
                    rx_reject: bit(&st.flt_rx_reject, d),
                    shutdown: bit(&st.flt_shutdown, d),
                },
                cnt_overrun: dec(&st.cnt_overrun, d) as u32,
                cnt_rx_rejected: dec(&st.cnt_rx_rejected, d) as u32,
            }),
            Some(1) => StatusObs::Slip(per_wheel(&st.slip)),
            Some(2) => StatusObs::Mu(per_wheel(&st.mu)),
            _ => StatusObs::Bad,
        })
    }
}

/// The mode names of ABS_MODE.
pub fn mode_name(m: u8) -> &'static str {
    match m {
        0 => "STANDBY",
        1 => "ACTIVE",
        2 => "DEGRADED",
        3 => "PASSIVE",
        _ => "?",
    }
}

/// The wheel state names of WHL_STATE_*.
pub fn wheel_state_name(s: u8) -> &'static str {
    match s {
        0 => "INACTIVE",
        1 => "CONTROLLING",
        2 => "DEGRADED",
        _ => "?",
    }
}
