//! Compiles a [`Config`] against the DBC into the fixed tables the receive
//! thread and the control loop use: message slots, signal codecs, unit
//! conversions, timeouts in nanoseconds. Everything is checked here, once, so
//! that nothing on the 1 kHz path can meet a missing signal or a bad length.

use super::{Config, ConfigError, Loaded, Trigger, WHEEL_NAMES};
use crate::dbc::integrity::FAMILIES;
use crate::dbc::units::SpeedUnit;
use crate::dbc::{Database, E2eSpec, Family, Message, MuxRole, SignalCodec};
use std::collections::HashMap;

/// m/s² per g (ISO 80000-3), for accelerometers that report in g.
const STANDARD_GRAVITY: f64 = 9.80665;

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
}

/// Where the loop finds one input.
#[derive(Clone, Copy, Debug)]
pub struct InputRef {
    pub slot: usize,
    pub value: usize,
    /// Timeout: configured periods times the message's cycle time.
    pub timeout_ns: u64,
}

/// The brake-pressure command message.
#[derive(Clone, Copy, Debug)]
pub struct CommandSpec {
    pub id: u32,
    pub extended: bool,
    pub size: usize,
    pub fd: bool,
    pub e2e: Option<E2eSpec>,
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
    pub cnt_overrun: Option<SignalCodec>,
    pub cnt_rx_rejected: Option<SignalCodec>,
    pub slip: [Option<SignalCodec>; 4],
    pub mu: [Option<SignalCodec>; 4],
}

/// The configuration compiled against the DBC.
#[derive(Clone, Debug)]
pub struct Resolved {
    pub config: Config,
    pub slots: Vec<RxMessage>,
    pub wheels: [InputRef; 4],
    pub reference_speed: Option<InputRef>,
    pub ax: Option<InputRef>,
    pub driver_pressure: InputRef,
    pub pedal: Option<InputRef>,
    /// Frame mode: the slot whose new samples trigger a step.
    pub trigger_slot: usize,
    pub command: CommandSpec,
    pub status: Option<StatusSpec>,
    pub period_ns: u64,
    /// Things the operator should know that are not errors (a short name
    /// used where the DBC has a long one, an integrity check switched off).
    pub notes: Vec<String>,
}

impl Resolved {
    /// Identifiers to pass through the kernel filter.
    pub fn filters(&self) -> Vec<(u32, bool)> {
        self.slots.iter().map(|s| (s.id, s.extended)).collect()
    }
}

struct Ctx<'a> {
    origin: &'a str,
    dbs: &'a [Database],
    fd: bool,
    slots: Vec<RxMessage>,
    cycles: Vec<Option<f64>>,
    notes: Vec<String>,
    checksum: &'a HashMap<String, String>,
    used_checksum_keys: Vec<String>,
}

impl<'a> Ctx<'a> {
    fn err(&self, key: &str, reason: impl Into<String>) -> ConfigError {
        ConfigError::Invalid {
            origin: self.origin.into(),
            key: key.into(),
            reason: reason.into(),
        }
    }

    fn message(&mut self, key: &str, name: &str) -> Result<&'a Message, ConfigError> {
        // Files are searched in order: the first that defines the name wins;
        // long names (SystemMessageLongSymbol) before short ones.
        let dbs = self.dbs;
        let m = match dbs.iter().find_map(|db| db.message_by_name(name)) {
            Some(m) => m,
            None => {
                let m = dbs
                    .iter()
                    .find_map(|db| db.message_by_short_name(name))
                    .ok_or_else(|| {
                        self.err(
                            &format!("{key}.message"),
                            format!("message `{name}` is not in the DBC file(s)"),
                        )
                    })?;
                self.notes.push(format!(
                    "{key}.message: `{name}` is the short name of `{}` \
                     (SystemMessageLongSymbol); absd reports it by the long name",
                    m.name
                ));
                m
            }
        };
        if let Some(why) = &m.unsupported {
            return Err(self.err(
                &format!("{key}.message"),
                format!("`{}` cannot be decoded: {why}", m.name),
            ));
        }
        if m.size > 64 || (m.size > 8 && !self.fd) {
            return Err(self.err(
                &format!("{key}.message"),
                format!(
                    "`{name}` has {} bytes; frames over 8 bytes need can.fd = true",
                    m.size
                ),
            ));
        }
        Ok(m)
    }

    /// Adds (or reuses) a slot for `msg` and a value for `signal` in it.
    fn input(
        &mut self,
        key: &str,
        msg_name: &str,
        signal: &str,
        cycle_ms: Option<f64>,
        conv: impl FnOnce(&Self, &crate::dbc::Signal) -> Result<Conversion, ConfigError>,
        sna_all_ones: bool,
    ) -> Result<(usize, usize), ConfigError> {
        let m = self.message(key, msg_name)?;
        let sig = self.signal(&format!("{key}.signal"), m, signal)?;
        let plain_switch = match &sig.mux {
            MuxRole::Multiplexed { switch, .. } => {
                let sw = &m.signals[*switch];
                (sw.mux == MuxRole::Multiplexor).then_some(sw.codec)
            }
            _ => None,
        };
        let mux = match (&sig.mux, plain_switch, sig.mux.single_value()) {
            (MuxRole::Plain | MuxRole::Multiplexor, _, _) => None,
            (MuxRole::Multiplexed { .. }, Some(codec), Some(v)) => Some((codec, v)),
            _ => {
                return Err(self.err(
                    &format!("{key}.signal"),
                    format!(
                        "`{}` is under extended multiplexing (a nested switch or value ranges); \
                         absd's inputs take plain or plainly multiplexed signals",
                        sig.name
                    ),
                ))
            }
        };
        let spec = ValueSpec {
            codec: sig.codec,
            conv: conv(self, sig)?,
            sna_all_ones,
            mux,
        };
        let cycle = cycle_ms.or(m.cycle_time_ms.filter(|&c| c > 0).map(f64::from));
        let (id, ext, size, name) = (m.id, m.extended, m.size, m.name.clone());
        let slot = match self
            .slots
            .iter()
            .position(|s| s.id == id && s.extended == ext)
        {
            Some(i) if self.slots[i].name != name => {
                return Err(self.err(
                    &format!("{key}.message"),
                    format!(
                        "`{name}` and `{}` share identifier 0x{id:X}",
                        self.slots[i].name
                    ),
                ))
            }
            Some(i) => i,
            None => {
                if self.slots.len() == super::resolve::MAX_SLOTS {
                    return Err(self.err(key, format!("more than {MAX_SLOTS} input messages")));
                }
                let e2e = self.integrity(m)?;
                self.slots.push(RxMessage {
                    name,
                    id,
                    extended: ext,
                    size,
                    e2e,
                    values: vec![],
                });
                self.cycles.push(None);
                self.slots.len() - 1
            }
        };
        if let Some(c) = cycle {
            self.cycles[slot] = Some(c);
        }
        let values = &mut self.slots[slot].values;
        if values.len() == MAX_VALUES {
            return Err(self.err(
                key,
                format!("more than {MAX_VALUES} inputs from `{msg_name}`"),
            ));
        }
        values.push(spec);
        Ok((slot, values.len() - 1))
    }

    /// The integrity check of an input message: `inputs.checksum.<name>`
    /// if given, else what the DBC declares. A message with checksum or
    /// counter signals but no known family is an error: absd would otherwise
    /// accept anything in them without saying so.
    fn integrity(&mut self, m: &Message) -> Result<Option<E2eSpec>, ConfigError> {
        // Keys set from the environment (ABSD__INPUTS__CHECKSUM__NAME) arrive
        // lowercased, beside the file's key in its own case: keys match
        // ignoring ASCII case, and the lowercased one (the environment's
        // override) wins over the file's.
        let names = [m.name.as_str(), m.short_name.as_str()];
        let mut matching: Vec<(&str, &str)> = self
            .checksum
            .iter()
            .filter(|(k, _)| names.iter().any(|n| n.eq_ignore_ascii_case(k)))
            .map(|(k, v)| (k.as_str(), v.as_str()))
            .collect();
        matching.sort_by_key(|(k, _)| (!names.contains(k), *k == k.to_ascii_lowercase()));
        for (k, _) in &matching {
            self.used_checksum_keys.push(k.to_string());
        }
        let chosen = matching.last().copied();
        let Some((written, value)) = chosen else {
            if m.e2e.is_none() {
                if let Some(s) = m
                    .signals
                    .iter()
                    .find(|s| looks_like_integrity(&s.short_name))
                {
                    return Err(self.err(
                        &format!("inputs.checksum.{}", m.name),
                        format!(
                            "`{}` has a signal `{}` but its DBC names no checksum family \
                             (absd infers it from the file name as opendbc does); set \
                             inputs.checksum.{} to a family or \"none\"",
                            m.name, s.name, m.name
                        ),
                    ));
                }
            }
            return Ok(m.e2e);
        };
        let key = format!("inputs.checksum.{written}");
        if value == "none" {
            self.notes.push(format!(
                "{key} = \"none\": frames of `{}` are taken without an integrity check",
                m.name
            ));
            return Ok(None);
        }
        let family = Family::parse(value).ok_or_else(|| {
            let names: Vec<&str> = FAMILIES.iter().map(|(_, n)| *n).collect();
            self.err(
                &key,
                format!("`{value}` is not one of \"none\", {}", names.join(", ")),
            )
        })?;
        m.vehicle_e2e(family).map(Some).ok_or_else(|| {
            self.err(
                &key,
                format!(
                    "`{}` has no checksum or counter signal as the {value} family names them",
                    m.name
                ),
            )
        })
    }

    fn timeout(&self, key: &str, slot: usize, periods: u32) -> Result<u64, ConfigError> {
        let cycle = self.cycles[slot].ok_or_else(|| {
            self.err(
                &format!("{key}.cycle_ms"),
                format!(
                    "the DBC gives `{}` no cycle time; set it here",
                    self.slots[slot].name
                ),
            )
        })?;
        if !(cycle.is_finite() && cycle > 0.0) {
            return Err(self.err(&format!("{key}.cycle_ms"), "must be a positive number"));
        }
        Ok((cycle * 1e6 * periods as f64) as u64)
    }

    /// A signal by its long name, else by its short name with a note.
    fn signal(
        &mut self,
        key: &str,
        m: &'a Message,
        name: &str,
    ) -> Result<&'a crate::dbc::Signal, ConfigError> {
        if let Some(s) = m.signal(name) {
            return Ok(s);
        }
        let s = m
            .signal_by_short_name(name)
            .ok_or_else(|| self.err(key, format!("message `{}` has no signal `{name}`", m.name)))?;
        self.notes.push(format!(
            "{key}: `{name}` is the short name of `{}` (SystemSignalLongSymbol); \
             absd reports it by the long name",
            s.name
        ));
        Ok(s)
    }

    fn out_signal(
        &mut self,
        key: &str,
        m: &'a Message,
        name: &str,
    ) -> Result<SignalCodec, ConfigError> {
        self.signal(key, m, name).map(|s| s.codec)
    }
}

/// Signal names that carry a checksum or counter in the vehicle families
/// absd knows (`CHECKSUM`, `COUNTER`, Tesla's `…Checksum` / `…Counter`).
fn looks_like_integrity(name: &str) -> bool {
    [Family::Toyota, Family::Tesla]
        .iter()
        .any(|f| f.role_of(name).is_some())
}

/// Whether a DBC unit is one of `allowed` (or empty); Vector's `Unit_`
/// prefix (`Unit_Bar`, as in VW's DBCs) is ignored.
fn is_unit(u: &str, allowed: &[&str]) -> bool {
    let u = u.trim();
    let bare = u
        .get(..5)
        .filter(|p| p.eq_ignore_ascii_case("unit_"))
        .map_or(u, |_| &u[5..]);
    u.is_empty() || allowed.iter().any(|a| a.eq_ignore_ascii_case(bare))
}

/// Loads the DBC files named by the config and compiles the mapping.
pub fn resolve(loaded: &Loaded) -> Result<Resolved, ConfigError> {
    let mut dbs = Vec::with_capacity(loaded.dbc_paths.len());
    for p in &loaded.dbc_paths {
        dbs.push(Database::from_file(p).map_err(|e| ConfigError::Dbc {
            origin: loaded.origin.clone(),
            message: e.to_string(),
        })?);
    }
    resolve_with(&loaded.config, &dbs, &loaded.origin)
}

/// Compiles the mapping against already loaded DBCs (searched in order).
pub fn resolve_with(cfg: &Config, dbs: &[Database], origin: &str) -> Result<Resolved, ConfigError> {
    let mut cx = Ctx {
        origin,
        dbs,
        fd: cfg.can.fd,
        slots: vec![],
        cycles: vec![],
        notes: vec![],
        checksum: &cfg.inputs.checksum,
        used_checksum_keys: vec![],
    };
    let sup = &cfg.supervisor;
    let params = cfg.wheels.as_array();
    let mut wheel_slots = [(0usize, 0usize); 4];
    for (i, w) in cfg.inputs.wheel_speed.as_array().into_iter().enumerate() {
        let key = format!("inputs.wheel_speed.{}", WHEEL_NAMES[i]);
        let radius_m = params[i].radius_m;
        let (scale, cfg_unit) = (w.scale, w.unit.clone());
        wheel_slots[i] = cx.input(
            &key,
            &w.message,
            &w.signal,
            w.cycle_ms,
            |cx, sig| {
                let dbc_unit = sig.unit.trim();
                let unit = match (dbc_unit.is_empty(), &cfg_unit) {
                    (true, None) => {
                        return Err(cx.err(
                            &format!("{key}.unit"),
                            format!("signal `{}` has no unit in the DBC; set one", sig.name),
                        ))
                    }
                    (true, Some(u)) => (u.as_str(), format!("{key}.unit")),
                    (false, Some(u)) => {
                        let (a, b) = (SpeedUnit::parse(u), SpeedUnit::parse(dbc_unit));
                        if a.is_some() && b.is_some() && a != b {
                            return Err(cx.err(
                                &format!("{key}.unit"),
                                format!("`{u}` contradicts the DBC unit `{dbc_unit}`"),
                            ));
                        }
                        (u.as_str(), format!("{key}.unit"))
                    }
                    (false, None) => (dbc_unit, format!("{key}.signal")),
                };
                let parsed = SpeedUnit::parse(unit.0)
                    .ok_or_else(|| cx.err(&unit.1, format!("`{}` is not a speed unit", unit.0)))?;
                Ok(Conversion::WheelSpeed {
                    unit: parsed,
                    radius_m,
                    scale,
                })
            },
            w.sna_all_ones,
        )?;
    }
    let linear = |allowed: &'static [&'static str], scale: f64, key: String| {
        move |cx: &Ctx, sig: &crate::dbc::Signal| {
            if !is_unit(&sig.unit, allowed) {
                return Err(cx.err(
                    &format!("{key}.signal"),
                    format!(
                        "unit `{}` of `{}` is not one of {allowed:?}",
                        sig.unit, sig.name
                    ),
                ));
            }
            // An accelerometer in standard gravities (Hyundai's IMU).
            let g = allowed.contains(&"g") && sig.unit.trim().eq_ignore_ascii_case("g");
            Ok(Conversion::Linear {
                scale: if g { scale * STANDARD_GRAVITY } else { scale },
            })
        }
    };
    let plain = |cx: &mut Ctx,
                 key: &str,
                 s: &super::SignalRef,
                 units: &'static [&'static str],
                 periods: u32| {
        let (slot, value) = cx.input(
            key,
            &s.message,
            &s.signal,
            s.cycle_ms,
            linear(units, s.scale, key.into()),
            false,
        )?;
        Ok::<_, ConfigError>(InputRef {
            slot,
            value,
            timeout_ns: cx.timeout(key, slot, periods)?,
        })
    };
    let i = &cfg.inputs;
    let driver_pressure = plain(
        &mut cx,
        "inputs.driver.pressure",
        &i.driver.pressure,
        &["bar"],
        sup.driver_timeout_periods,
    )?;
    let pedal = match &i.driver.pedal {
        Some(s) => Some(plain(
            &mut cx,
            "inputs.driver.pedal",
            s,
            &[],
            sup.driver_timeout_periods,
        )?),
        None => None,
    };
    let reference_speed = match &i.reference_speed {
        Some(s) => Some(plain(
            &mut cx,
            "inputs.reference_speed",
            s,
            &["m/s"],
            sup.reference_speed_timeout_periods,
        )?),
        None => None,
    };
    let ax = match &i.ax {
        Some(s) => Some(plain(
            &mut cx,
            "inputs.ax",
            s,
            // Vector's spelling, as in VW's DBCs: Unit_MeterPerSeconSquar.
            &["m/s^2", "m/s2", "m/s²", "MeterPerSeconSquar", "g"],
            sup.ax_timeout_periods,
        )?),
        None => None,
    };
    let mut wheels = [InputRef {
        slot: 0,
        value: 0,
        timeout_ns: 0,
    }; 4];
    for (k, &(slot, value)) in wheel_slots.iter().enumerate() {
        let key = format!("inputs.wheel_speed.{}", WHEEL_NAMES[k]);
        wheels[k] = InputRef {
            slot,
            value,
            timeout_ns: cx.timeout(&key, slot, sup.wheel_speed_timeout_periods)?,
        };
    }
    let mut unused: Vec<&String> = cfg
        .inputs
        .checksum
        .keys()
        .filter(|k| !cx.used_checksum_keys.contains(k))
        .collect();
    unused.sort();
    if let Some(k) = unused.first() {
        return Err(cx.err(
            &format!("inputs.checksum.{k}"),
            format!("`{k}` is not an input message"),
        ));
    }
    let trigger_slot = match &cfg.loop_.trigger_message {
        None => wheels[0].slot,
        Some(name) => cx
            .slots
            .iter()
            .position(|s| &s.name == name)
            .ok_or_else(|| {
                cx.err(
                    "loop.trigger_message",
                    format!("`{name}` is not an input message"),
                )
            })?,
    };
    if cfg.loop_.trigger == Trigger::Frame && !wheels.iter().any(|w| w.slot == trigger_slot) {
        return Err(cx.err("loop.trigger_message", "must carry a wheel speed"));
    }

    // Outputs.
    let c = &cfg.outputs.command;
    let cm = cx.message("outputs.command", &c.message)?;
    let mut pressure =
        [cm.signals
            .first()
            .map(|s| s.codec)
            .ok_or_else(|| cx.err("outputs.command.message", "has no signals"))?; 4];
    for (k, name) in c.pressure.as_array().into_iter().enumerate() {
        let key = format!("outputs.command.pressure.{}", WHEEL_NAMES[k]);
        let sig = cx.signal(&key, cm, name)?;
        if !is_unit(&sig.unit, &["bar"]) {
            return Err(cx.err(&key, format!("unit `{}` is not bar", sig.unit)));
        }
        // A command that cannot reach the driver's pressure would brake less
        // than no ABS at all.
        let top = if sig.codec.min() < sig.codec.max() {
            sig.codec.max()
        } else {
            sig.codec.raw_value(sig.codec.raw_max())
        };
        if top < sup.max_driver_pressure_bar {
            return Err(cx.err(
                &key,
                format!(
                    "`{name}` reaches only {top} bar, below supervisor.max_driver_pressure_bar = {}",
                    sup.max_driver_pressure_bar
                ),
            ));
        }
        pressure[k] = sig.codec;
    }
    let abs_flag = match &c.abs_flag {
        None => None,
        Some(f) => {
            let mut out = pressure;
            for (k, name) in f.as_array().into_iter().enumerate() {
                out[k] = cx.out_signal(
                    &format!("outputs.command.abs_flag.{}", WHEEL_NAMES[k]),
                    cm,
                    name,
                )?;
            }
            Some(out)
        }
    };
    let command = CommandSpec {
        id: cm.id,
        extended: cm.extended,
        size: cm.size,
        fd: cm.size > 8,
        e2e: cm.e2e,
        pressure,
        abs_flag,
    };
    let status = match &cfg.outputs.status {
        None => None,
        Some(st) => {
            let m = cx.message("outputs.status", &st.message)?;
            let page = m.multiplexor().map(|s| s.codec).ok_or_else(|| {
                cx.err(
                    "outputs.status.message",
                    format!("`{}` has no page multiplexor", m.name),
                )
            })?;
            let g = |n: &str| m.signal(n).map(|s| s.codec);
            let w = |p: &str| {
                [
                    g(&format!("{p}_FL")),
                    g(&format!("{p}_FR")),
                    g(&format!("{p}_RL")),
                    g(&format!("{p}_RR")),
                ]
            };
            Some(StatusSpec {
                id: m.id,
                extended: m.extended,
                size: m.size,
                fd: m.size > 8,
                e2e: m.e2e,
                interval_ns: (st.interval_ms * 1e6) as u64,
                page,
                mode: g("ABS_MODE"),
                wheel_state: w("WHL_STATE"),
                flt_wss: w("FLT_WSS"),
                flt_ref_speed: g("FLT_REF_SPEED"),
                flt_driver: g("FLT_DRIVER_DEMAND"),
                flt_bus: g("FLT_BUS"),
                flt_overrun: g("FLT_OVERRUN"),
                flt_rx_reject: g("FLT_RX_REJECT"),
                flt_shutdown: g("FLT_SHUTDOWN"),
                cnt_overrun: g("CNT_OVERRUN"),
                cnt_rx_rejected: g("CNT_RX_REJECTED"),
                slip: w("SLIP"),
                mu: w("MU_EST"),
            })
        }
    };
    Ok(Resolved {
        config: cfg.clone(),
        slots: cx.slots,
        wheels,
        reference_speed,
        ax,
        driver_pressure,
        pedal,
        trigger_slot,
        command,
        status,
        period_ns: (cfg.loop_.period_ms * 1e6).round() as u64,
        notes: cx.notes,
    })
}
