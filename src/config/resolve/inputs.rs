//! The input sections: `inputs.*` (each message gets a slot, each signal a
//! value with its unit conversion, integrity check and timeout), the
//! settings that need an input, `inputs.checksum`, and the loop's trigger
//! with the receive-side rate clock it gives.

use super::held;
use super::lookup::{ambiguous, is_unit, label, Ctx, MessageRef};
use crate::config::{
    Config, ConfigError, SignalRef, Trigger, CYCLE_MS_MAX, CYCLE_MS_MIN, WHEEL_NAMES,
};
use crate::dbc::integrity::FAMILIES;
use crate::dbc::units::SpeedUnit;
use crate::dbc::{E2eSpec, Family, Message, MuxRole, SignalCodec};
use crate::plan::{
    Conversion, InputRef, RateClock, RxMessage, RxRate, ValueSpec, MAX_SLOTS, MAX_VALUES,
};

/// m/s² per g (ISO 80000-3), for accelerometers that report in g.
const STANDARD_GRAVITY: f64 = 9.80665;

impl<'a> Ctx<'a> {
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
        let m = self.message(&format!("{key}.message"), msg_name)?;
        let sig = self.signal(&format!("{key}.signal"), m, signal)?;
        // A value absd acts on must be data: a counter, CRC, MAC or freshness
        // field "decodes" to numbers that change every frame (the driver's
        // pressure read from a CRC byte commands 4-241 bar at random).
        if let Some(role) = protection_role(m, sig) {
            return Err(self.err(
                &format!("{key}.signal"),
                format!(
                    "`{signal}` is the {role} of {}, not a data signal; map the value itself",
                    label(m)
                ),
            ));
        }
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
                if self.slots.len() == MAX_SLOTS {
                    return Err(self.err(key, format!("more than {MAX_SLOTS} input messages")));
                }
                let e2e = self.integrity(m)?;
                self.slot_msgs.push(m);
                self.slots.push(RxMessage {
                    name,
                    id,
                    extended: ext,
                    size,
                    e2e,
                    values: vec![],
                    cycle_ns: 0,
                    silence_ns: u64::MAX,
                    rx_rate: None,
                    secoc: None,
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
                format!("more than {MAX_VALUES} inputs from {}", label(m)),
            ));
        }
        values.push(spec);
        let value = values.len() - 1;
        self.inputs.push((key.to_string(), slot));
        Ok((slot, value))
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
        // A key is a message name or an identifier (`0x301 = "none"`).
        let names = [m.name.as_str(), m.short_name.as_str()];
        let by_id = |k: &str| {
            MessageRef::parse(k)
                == Ok(MessageRef::Id {
                    id: m.id,
                    extended: m.extended,
                })
        };
        let mut matching: Vec<(&str, &str)> = self
            .checksum
            .iter()
            .filter(|(k, _)| by_id(k) || names.iter().any(|n| n.eq_ignore_ascii_case(k)))
            .map(|(k, v)| (k.as_str(), v.as_str()))
            .collect();
        matching.sort_by_key(|(k, _)| (!names.contains(k), *k == k.to_ascii_lowercase()));
        for (k, _) in &matching {
            self.used_checksum_keys.push(k.to_string());
        }
        // A name the DBC gives to several messages names none of them.
        let db = self.db_of(m);
        for (k, v) in matching.iter().filter(|(k, _)| !by_id(k)) {
            let same: Vec<&Message> = db
                .messages()
                .iter()
                .filter(|o| o.name.eq_ignore_ascii_case(k) || o.short_name.eq_ignore_ascii_case(k))
                .collect();
            if same.len() > 1 {
                return Err(self.err(
                    &format!("inputs.checksum.{k}"),
                    format!(
                        "{}; key the message by its identifier instead: [inputs.checksum] {} = \"{v}\"",
                        ambiguous(db, k, &same),
                        m.id_text()
                    ),
                ));
            }
        }
        let chosen = matching.last().copied();
        let Some((written, value)) = chosen else {
            if m.e2e.is_none() {
                if let Some(s) = m
                    .signals
                    .iter()
                    .find(|s| looks_like_integrity(&s.short_name))
                {
                    let key = if db.messages_by_name(&m.name).len() > 1 {
                        m.id_text()
                    } else {
                        m.name.clone()
                    };
                    return Err(self.err(
                        &format!("inputs.checksum.{key}"),
                        format!(
                            "{} has a signal `{}` but its DBC names no checksum family \
                             (absd infers it from the file name as opendbc does); set \
                             inputs.checksum.{key} to a family or \"none\"",
                            label(m),
                            s.name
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

    /// (timeout, cycle) in ns for an input of `slot`; records the timeout as
    /// the slot's silence if it is the shortest so far.
    fn timeout(&mut self, key: &str, slot: usize, periods: u32) -> Result<(u64, u64), ConfigError> {
        let cycle = self.cycles[slot].ok_or_else(|| {
            self.err(
                &format!("{key}.cycle_ms"),
                format!(
                    "the DBC gives `{}` no cycle time; set it here",
                    self.slots[slot].name
                ),
            )
        })?;
        if !(cycle.is_finite() && (CYCLE_MS_MIN..=CYCLE_MS_MAX).contains(&cycle)) {
            return Err(self.err(
                &format!("{key}.cycle_ms"),
                format!(
                    "cycle time {cycle} ms of `{}` is outside {}..={} ms",
                    self.slots[slot].name, CYCLE_MS_MIN, CYCLE_MS_MAX
                ),
            ));
        }
        let timeout = (cycle * 1e6 * periods as f64) as u64;
        let cycle_ns = (cycle * 1e6).round() as u64;
        let s = &mut self.slots[slot];
        s.cycle_ns = cycle_ns;
        s.silence_ns = s.silence_ns.min(timeout);
        Ok((timeout, cycle_ns))
    }
}

/// The protection role of a signal (alive counter, CRC, SecOC MAC or
/// freshness), if it has one.
fn protection_role(m: &Message, sig: &crate::dbc::Signal) -> Option<&'static str> {
    let same = |c: Option<SignalCodec>| c.is_some_and(|c| c == sig.codec);
    if let Some(e) = &m.e2e {
        if same(e.counter) {
            return Some("alive counter");
        }
        if same(e.crc) {
            return Some("CRC");
        }
    }
    if let Some(sec) = &m.secoc {
        if same(Some(sec.mac)) {
            return Some("SecOC MAC");
        }
        if same(Some(sec.freshness)) {
            return Some("SecOC freshness value");
        }
    }
    None
}

/// Signal names that carry a checksum or counter in the vehicle families
/// absd knows (`CHECKSUM`, `COUNTER`, Tesla's `…Checksum` / `…Counter`).
fn looks_like_integrity(name: &str) -> bool {
    [Family::Toyota, Family::Tesla]
        .iter()
        .any(|f| f.role_of(name).is_some())
}

/// `inputs.wheel_speed.*`: a slot and value for each wheel, its speed unit
/// checked against the DBC's and converted to rad/s on the wheel's radius.
pub(super) fn wheel_speeds(cx: &mut Ctx, cfg: &Config) -> Result<[(usize, usize); 4], ConfigError> {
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
    Ok(wheel_slots)
}

/// The inputs other than the wheel speeds.
pub(super) struct OtherInputs {
    pub(super) driver_pressure: InputRef,
    pub(super) pedal: Option<InputRef>,
    pub(super) reference_speed: Option<InputRef>,
    pub(super) ax: Option<InputRef>,
    pub(super) yaw_rate: Option<InputRef>,
}

/// A linear input's conversion: its DBC unit must be one of `allowed`; an
/// accelerometer in standard gravities (Hyundai's IMU) or a yaw rate in
/// degrees per second is converted to SI.
fn linear(
    allowed: &'static [&'static str],
    scale: f64,
    key: String,
) -> impl FnOnce(&Ctx, &crate::dbc::Signal) -> Result<Conversion, ConfigError> {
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
        let unit = sig.unit.trim();
        let g = allowed.contains(&"g") && unit.eq_ignore_ascii_case("g");
        let deg =
            allowed.contains(&"deg/s") && (unit.eq_ignore_ascii_case("deg/s") || unit == "°/s");
        Ok(Conversion::Linear {
            scale: if g {
                scale * STANDARD_GRAVITY
            } else if deg {
                scale * std::f64::consts::PI / 180.0
            } else {
                scale
            },
        })
    }
}

/// A linear input (`key`) with its timeout of `periods` cycles.
fn plain(
    cx: &mut Ctx,
    key: &str,
    s: &SignalRef,
    units: &'static [&'static str],
    periods: u32,
) -> Result<InputRef, ConfigError> {
    let (slot, value) = cx.input(
        key,
        &s.message,
        &s.signal,
        s.cycle_ms,
        linear(units, s.scale, key.into()),
        false,
    )?;
    let (timeout_ns, cycle_ns) = cx.timeout(key, slot, periods)?;
    Ok(InputRef {
        slot,
        value,
        timeout_ns,
        cycle_ns,
    })
}

/// `inputs.driver.*`, `inputs.reference_speed`, `inputs.ax`, `inputs.yaw_rate`.
pub(super) fn others(cx: &mut Ctx, cfg: &Config) -> Result<OtherInputs, ConfigError> {
    let sup = &cfg.supervisor;
    let i = &cfg.inputs;
    let driver_pressure = plain(
        cx,
        "inputs.driver.pressure",
        &i.driver.pressure,
        &["bar"],
        sup.driver_timeout_periods,
    )?;
    // The optional ones, in this order (the first error is the one reported).
    let mut optional = |key, s: &Option<SignalRef>, units, periods| {
        s.as_ref()
            .map(|s| plain(cx, key, s, units, periods))
            .transpose()
    };
    let pedal = optional(
        "inputs.driver.pedal",
        &i.driver.pedal,
        &[],
        sup.driver_timeout_periods,
    )?;
    let reference_speed = optional(
        "inputs.reference_speed",
        &i.reference_speed,
        &["m/s"],
        sup.reference_speed_timeout_periods,
    )?;
    let ax = optional(
        "inputs.ax",
        &i.ax,
        // Vector's spelling, as in VW's DBCs: Unit_MeterPerSeconSquar.
        &["m/s^2", "m/s2", "m/s²", "MeterPerSeconSquar", "g"],
        sup.ax_timeout_periods,
    )?;
    let yaw_rate = optional(
        "inputs.yaw_rate",
        &i.yaw_rate,
        &["rad/s", "deg/s", "°/s"],
        sup.ax_timeout_periods,
    )?;
    Ok(OtherInputs {
        driver_pressure,
        pedal,
        reference_speed,
        ax,
        yaw_rate,
    })
}

/// Settings that need an input which is not configured.
pub(super) fn check_uses(cx: &Ctx, cfg: &Config, inputs: &OtherInputs) -> Result<(), ConfigError> {
    if cfg.yaw_control.uses_yaw_rate() && inputs.yaw_rate.is_none() {
        return Err(cx.err(
            "yaw_control",
            "yaw_rate_ok_radps, yaw_rate_max_radps and fast_build_factor need [inputs.yaw_rate] \
             (without a measured yaw rate they would do nothing)",
        ));
    }
    if cfg
        .vehicle
        .as_ref()
        .is_some_and(|v| v.learn_brake_gain == Some(true))
        && inputs.ax.is_none()
    {
        return Err(cx.err(
            "vehicle.learn_brake_gain",
            "needs [inputs.ax]: the car's deceleration is what measures the brake gain \
             (configure inputs.ax, or set learn_brake_gain = false)",
        ));
    }
    Ok(())
}

/// Where the loop finds each wheel's speed, with its timeout; a
/// held-sample gain where no wheel speed is held is refused.
pub(super) fn wheel_refs(
    cx: &mut Ctx,
    cfg: &Config,
    wheel_slots: [(usize, usize); 4],
) -> Result<[InputRef; 4], ConfigError> {
    let mut wheels = [InputRef {
        slot: 0,
        value: 0,
        timeout_ns: 0,
        cycle_ns: 0,
    }; 4];
    for (k, &(slot, value)) in wheel_slots.iter().enumerate() {
        let key = format!("inputs.wheel_speed.{}", WHEEL_NAMES[k]);
        let periods = cfg.supervisor.wheel_speed_timeout_periods;
        let (timeout_ns, cycle_ns) = cx.timeout(&key, slot, periods)?;
        wheels[k] = InputRef {
            slot,
            value,
            timeout_ns,
            cycle_ns,
        };
    }
    for (k, w) in cfg.inputs.wheel_speed.as_array().into_iter().enumerate() {
        if w.held_on_repeat && held(cfg, &wheels[k]) {
            return Err(cx.err(
                &format!("inputs.wheel_speed.{}.held_on_repeat", WHEEL_NAMES[k]),
                "this wheel's speed is already held between its frames (timer mode, a message \
                 cycle of 2 loop periods or more), so it would do nothing; remove it",
            ));
        }
    }
    if let crate::control::ControllerConfig::TwoTimeScale(t) = &cfg.controller {
        if t.held_sample_k1t.is_some() && !wheels.iter().any(|w| held(cfg, w)) {
            return Err(cx.err(
                "controller.held_sample_k1t",
                "no wheel speed is held between frames here (frame mode, or every wheel \
                 message's cycle is under 2 loop periods), so it would do nothing; remove it",
            ));
        }
    }
    Ok(wheels)
}

/// `inputs.checksum` keys that name no input message.
pub(super) fn check_checksum_keys(cx: &Ctx, cfg: &Config) -> Result<(), ConfigError> {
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
    Ok(())
}

/// The slot whose samples trigger a step in frame mode, and each slot's
/// receive-side rate limit on the clock the trigger mode gives.
pub(super) fn trigger(
    cx: &mut Ctx,
    cfg: &Config,
    wheels: &[InputRef; 4],
) -> Result<usize, ConfigError> {
    let trigger_slot = match &cfg.loop_.trigger_message {
        None => wheels[0].slot,
        Some(text) => {
            let m = cx.message("loop.trigger_message", text)?;
            cx.slot_msgs
                .iter()
                .position(|s| std::ptr::eq(*s, m))
                .ok_or_else(|| {
                    cx.err(
                        "loop.trigger_message",
                        format!("{} is not an input message", label(m)),
                    )
                })?
        }
    };
    if cfg.loop_.trigger == Trigger::Frame && !wheels.iter().any(|w| w.slot == trigger_slot) {
        return Err(cx.err("loop.trigger_message", "must carry a wheel speed"));
    }
    let clock = match cfg.loop_.trigger {
        Trigger::Timer => RateClock::Arrival,
        Trigger::Frame => RateClock::Triggers {
            trigger_slot,
            period_ns: (cfg.period_s() * 1e9).round().max(1.0) as u64,
        },
    };
    let sup = &cfg.supervisor;
    for s in &mut cx.slots {
        s.rx_rate = Some(RxRate {
            cycle_ns: s.cycle_ns,
            tolerance: sup.rate_tolerance,
            burst_frames: sup.burst_frames(s.cycle_ns),
            clock,
        });
    }
    Ok(trigger_slot)
}
