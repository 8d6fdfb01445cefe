//! Compiles a [`Config`] against the DBC into the fixed tables the receive
//! thread and the control loop use: message slots, signal codecs, unit
//! conversions, timeouts in nanoseconds. Everything is checked here, once, so
//! that nothing on the 1 kHz path can meet a missing signal or a bad length.

use super::{Config, ConfigError, Loaded, Trigger, WHEEL_NAMES};
use crate::dbc::integrity::FAMILIES;
use crate::dbc::units::SpeedUnit;
use crate::dbc::{Database, E2eSpec, Family, Message, MuxRole, SecOcSpec, SignalCodec};
use crate::e2e::secoc::Authenticator;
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

/// The configuration compiled against the DBC.
#[derive(Clone, Debug)]
pub struct Resolved {
    pub config: Config,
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
    /// Things the operator should know that are not errors (a short name
    /// used where the DBC has a long one, an integrity check switched off).
    pub notes: Vec<String>,
}

impl Resolved {
    /// Identifiers to pass through the kernel filter.
    pub fn filters(&self) -> Vec<(u32, bool)> {
        self.slots.iter().map(|s| (s.id, s.extended)).collect()
    }

    /// Whether wheel `k`'s speed is held between its frames: timer mode and
    /// a message cycle of at least 2 loop periods (a 50-100 Hz car).
    pub fn wheel_held(&self, k: usize) -> bool {
        held(&self.config, &self.wheels[k])
    }
}

fn held(cfg: &Config, wheel: &InputRef) -> bool {
    cfg.loop_.trigger != super::Trigger::Frame
        && wheel.cycle_ns as f64 >= 2.0 * cfg.loop_.period_ms * 1e6
}

/// How a config names a message: by its DBC name, or by its identifier in
/// hex as `absd dbc` lists it (needed for a name the DBC gives to several
/// messages). DBC names are C identifiers, which cannot start with a digit,
/// so `0x…` is always an identifier.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MessageRef<'s> {
    /// The long name (`SystemMessageLongSymbol`) or the `BO_` name.
    Name(&'s str),
    /// `0x` and hex digits: eight digits (`0x00000301`, as `absd dbc` and
    /// candump write extended identifiers) or a number over 0x7FF name an
    /// extended identifier, anything else a standard one (`0x301`).
    Id { id: u32, extended: bool },
}

impl<'s> MessageRef<'s> {
    /// Reads a config's message value; an error says how to write an
    /// identifier.
    pub fn parse(text: &'s str) -> Result<MessageRef<'s>, String> {
        let Some(hex) = text.strip_prefix("0x").or_else(|| text.strip_prefix("0X")) else {
            return Ok(MessageRef::Name(text));
        };
        let id = (hex.len() <= 8 && hex.bytes().all(|b| b.is_ascii_hexdigit()))
            .then(|| u32::from_str_radix(hex, 16).ok())
            .flatten()
            .filter(|&id| id <= 0x1FFF_FFFF)
            .ok_or_else(|| {
                format!(
                    "`{text}` is not an identifier: write it in hex as `absd dbc` lists it, \
                     \"0x301\" for a standard one, eight digits (\"0x00000301\", \"0x18FEF100\") \
                     for an extended one (29 bits at most)"
                )
            })?;
        Ok(MessageRef::Id {
            id,
            extended: hex.len() == 8 || id > 0x7FF,
        })
    }
}

/// A message and its identifier, for error texts: `` `NAME` (0x301) ``.
fn label(m: &Message) -> String {
    format!("`{}` ({})", m.name, m.id_text())
}

struct Ctx<'a> {
    origin: &'a str,
    dbs: &'a [Database],
    fd: bool,
    slots: Vec<RxMessage>,
    /// The DBC message of each slot.
    slot_msgs: Vec<&'a Message>,
    /// Every input key (`inputs.ax`, ...) with its slot, in config order.
    inputs: Vec<(String, usize)>,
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

    /// The message that the value `text` of config key `key` names (a name
    /// or an identifier, [`MessageRef`]), if absd can decode it.
    fn message(&mut self, key: &str, text: &str) -> Result<&'a Message, ConfigError> {
        let m = match MessageRef::parse(text).map_err(|e| self.err(key, e))? {
            MessageRef::Id { id, extended } => self.message_by_id(key, id, extended)?,
            MessageRef::Name(name) => self.message_by_name(key, name)?,
        };
        if let Some(why) = &m.unsupported {
            return Err(self.err(key, format!("{} cannot be decoded: {why}", label(m))));
        }
        if m.size > 64 || (m.size > 8 && !self.fd) {
            return Err(self.err(
                key,
                format!(
                    "{} has {} bytes; frames over 8 bytes need can.fd = true",
                    label(m),
                    m.size
                ),
            ));
        }
        Ok(m)
    }

    /// Files are searched in order: the first that has the identifier wins.
    fn message_by_id(
        &self,
        key: &str,
        id: u32,
        extended: bool,
    ) -> Result<&'a Message, ConfigError> {
        let dbs = self.dbs;
        if let Some(m) = dbs.iter().find_map(|db| db.message_by_id(id, extended)) {
            return Ok(m);
        }
        let kind = |ext| if ext { "extended" } else { "standard" };
        let mut reason = format!(
            "no {} message {} in the DBC file(s)",
            kind(extended),
            crate::dbc::id_text(id, extended)
        );
        if let Some(o) = dbs.iter().find_map(|db| db.message_by_id(id, !extended)) {
            reason += &format!(
                "; {} is the {} one: write \"{}\"",
                label(o),
                kind(!extended),
                o.id_text()
            );
        }
        Err(self.err(key, reason))
    }

    /// Files are searched in order: the first that defines the name wins;
    /// long names (SystemMessageLongSymbol) before short ones. A name the
    /// file gives to several messages is an error listing their identifiers.
    fn message_by_name(&mut self, key: &str, name: &str) -> Result<&'a Message, ConfigError> {
        let dbs = self.dbs;
        for short in [false, true] {
            for db in dbs {
                let found = if short {
                    db.messages_by_short_name(name)
                } else {
                    db.messages_by_name(name)
                };
                match found[..] {
                    [] => continue,
                    [m] => {
                        if short {
                            self.notes.push(format!(
                                "{key}: `{name}` is the short name of `{}` \
                                 (SystemMessageLongSymbol); absd reports it by the long name",
                                m.name
                            ));
                        }
                        return Ok(m);
                    }
                    _ => {
                        let field = key.rsplit('.').next().unwrap_or(key);
                        return Err(self.err(
                            key,
                            format!(
                                "{}; give the identifier instead, e.g. {field} = \"{}\"",
                                ambiguous(db, name, &found),
                                found[0].id_text()
                            ),
                        ));
                    }
                }
            }
        }
        let hint = if name.parse::<u64>().is_ok() {
            " (an identifier is written in hex, as `absd dbc` lists it: \"0x301\")"
        } else {
            ""
        };
        Err(self.err(
            key,
            format!("message `{name}` is not in the DBC file(s){hint}"),
        ))
    }

    /// The database that holds `m`.
    fn db_of(&self, m: &Message) -> &'a Database {
        self.dbs
            .iter()
            .find(|db| db.messages().iter().any(|x| std::ptr::eq(x, m)))
            .expect("messages come from the config's databases")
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
                if self.slots.len() == super::resolve::MAX_SLOTS {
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
        if !(cycle.is_finite() && (super::CYCLE_MS_MIN..=super::CYCLE_MS_MAX).contains(&cycle)) {
            return Err(self.err(
                &format!("{key}.cycle_ms"),
                format!(
                    "cycle time {cycle} ms of `{}` is outside {}..={} ms",
                    self.slots[slot].name,
                    super::CYCLE_MS_MIN,
                    super::CYCLE_MS_MAX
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
            .ok_or_else(|| self.err(key, format!("message {} has no signal `{name}`", label(m))))?;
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

/// `` `NAME` names 2 messages in FILE: 0x301, 0x181 ``.
fn ambiguous(db: &Database, name: &str, found: &[&Message]) -> String {
    let ids: Vec<String> = found.iter().map(|m| m.id_text()).collect();
    format!(
        "`{name}` names {} messages in {}: {}",
        found.len(),
        db.origin(),
        ids.join(", ")
    )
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

/// The config key of the `i`-th DBC file: `dbc.path`, then `dbc.extra[..]`.
fn dbc_key(i: usize) -> String {
    if i == 0 {
        "dbc.path".to_string()
    } else {
        format!("dbc.extra[{}]", i - 1)
    }
}

/// Loads the DBC files named by the config and compiles the mapping.
pub fn resolve(loaded: &Loaded) -> Result<Resolved, ConfigError> {
    let mut dbs = Vec::with_capacity(loaded.dbc_paths.len());
    for (i, p) in loaded.dbc_paths.iter().enumerate() {
        dbs.push(Database::from_file(p).map_err(|e| ConfigError::Dbc {
            origin: loaded.origin.clone(),
            key: dbc_key(i),
            message: e.to_string(),
        })?);
    }
    resolve_with(&loaded.config, &dbs, &loaded.origin)
}

/// Compiles the mapping against already loaded DBCs (searched in order).
/// What a DBC's load went around (messages absd does not decode, names
/// given twice) becomes a note; it is an error only where the config uses
/// such a message.
pub fn resolve_with(cfg: &Config, dbs: &[Database], origin: &str) -> Result<Resolved, ConfigError> {
    let notes = dbs
        .iter()
        .enumerate()
        .flat_map(|(i, db)| {
            db.warnings()
                .iter()
                .map(move |w| format!("{}: {w}", dbc_key(i)))
        })
        .collect();
    let mut cx = Ctx {
        origin,
        dbs,
        fd: cfg.can.fd,
        slots: vec![],
        slot_msgs: vec![],
        inputs: vec![],
        cycles: vec![],
        notes,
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
            // An accelerometer in standard gravities (Hyundai's IMU), a yaw
            // rate in degrees per second.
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
        let (timeout_ns, cycle_ns) = cx.timeout(key, slot, periods)?;
        Ok::<_, ConfigError>(InputRef {
            slot,
            value,
            timeout_ns,
            cycle_ns,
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
    let yaw_rate = match &i.yaw_rate {
        Some(s) => Some(plain(
            &mut cx,
            "inputs.yaw_rate",
            s,
            &["rad/s", "deg/s", "°/s"],
            sup.ax_timeout_periods,
        )?),
        None => None,
    };
    if cfg.yaw_control.uses_yaw_rate() && yaw_rate.is_none() {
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
        && ax.is_none()
    {
        return Err(cx.err(
            "vehicle.learn_brake_gain",
            "needs [inputs.ax]: the car's deceleration is what measures the brake gain \
             (configure inputs.ax, or set learn_brake_gain = false)",
        ));
    }
    let mut wheels = [InputRef {
        slot: 0,
        value: 0,
        timeout_ns: 0,
        cycle_ns: 0,
    }; 4];
    for (k, &(slot, value)) in wheel_slots.iter().enumerate() {
        let key = format!("inputs.wheel_speed.{}", WHEEL_NAMES[k]);
        let (timeout_ns, cycle_ns) = cx.timeout(&key, slot, sup.wheel_speed_timeout_periods)?;
        wheels[k] = InputRef {
            slot,
            value,
            timeout_ns,
            cycle_ns,
        };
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
    for s in &mut cx.slots {
        s.rx_rate = Some(RxRate {
            cycle_ns: s.cycle_ns,
            tolerance: sup.rate_tolerance,
            burst_frames: sup.burst_frames(s.cycle_ns),
            clock,
        });
    }

    // Outputs.
    let c = &cfg.outputs.command;
    let cm = cx.message("outputs.command.message", &c.message)?;
    // absd never reads what it sends: an input on the command or status
    // message would be fed back from absd's own frames (or, the kernel
    // filter not passing own frames, never arrive at all).
    let sent = std::iter::once(("outputs.command.message", cm)).chain(
        cfg.outputs
            .status
            .as_ref()
            .and_then(|st| cx.message("outputs.status.message", &st.message).ok())
            .map(|m| ("outputs.status.message", m)),
    );
    for (out_key, om) in sent {
        if let Some(i) = cx
            .slots
            .iter()
            .position(|s| s.id == om.id && s.extended == om.extended)
        {
            let key = cx
                .inputs
                .iter()
                .find(|(_, slot)| *slot == i)
                .map_or("inputs".to_string(), |(k, _)| format!("{k}.message"));
            return Err(cx.err(
                &key,
                format!(
                    "{} is a message absd sends ({out_key} = `{}`); an input must come from another node",
                    label(cx.slot_msgs[i]),
                    om.name
                ),
            ));
        }
    }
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
        secoc: cm.secoc,
        pressure,
        abs_flag,
    };
    let mut status_msg = None;
    let status = match &cfg.outputs.status {
        None => None,
        Some(st) => {
            let m = cx.message("outputs.status.message", &st.message)?;
            status_msg = Some(m);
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
                secoc: m.secoc,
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
                flt_rx_integrity: g("FLT_RX_INTEGRITY"),
                flt_rx_auth: g("FLT_RX_AUTH"),
                cnt_rx_integrity: g("CNT_RX_INTEGRITY"),
                cnt_overrun: g("CNT_OVERRUN"),
                cnt_rx_rejected: g("CNT_RX_REJECTED"),
                slip: w("SLIP"),
                mu: w("MU_EST"),
                gain: w("GAIN_EST"),
            })
        }
    };
    // SecOC: all or nothing. With [secoc] every message absd reads or sends
    // must carry the fields; without it, a DBC that declares them would be
    // read unverified, which is refused too.
    let mut msgs: Vec<(String, &str, Option<SecOcSpec>)> = cx
        .inputs
        .iter()
        .map(|(k, slot)| {
            let m = cx.slot_msgs[*slot];
            (format!("{k}.message"), m.name.as_str(), m.secoc)
        })
        .collect();
    msgs.push(("outputs.command.message".into(), &cm.name, cm.secoc));
    if let Some((st, m)) = status.as_ref().zip(status_msg) {
        msgs.push(("outputs.status.message".into(), &m.name, st.secoc));
    }
    let secoc = match &cfg.secoc {
        None => {
            if let Some((key, name, _)) = msgs.iter().find(|m| m.2.is_some()) {
                return Err(cx.err(
                    key,
                    format!("`{name}` carries SecOC fields in the DBC: configure [secoc] with a key, or use a DBC without them"),
                ));
            }
            None
        }
        Some(sc) => {
            if let Some((key, name, _)) = msgs.iter().find(|m| m.2.is_none()) {
                return Err(cx.err(
                    key,
                    format!("[secoc] is configured but `{name}` has no SecOC fields (AbsE2eRole SecOcFreshness / SecOcMac) in the DBC"),
                ));
            }
            for (key, name, sec) in &msgs {
                let bits = sec.expect("checked").freshness.len();
                if bits < 64 && u64::from(sc.freshness_window) >= 1u64 << bits {
                    return Err(cx.err(
                        "secoc.freshness_window",
                        format!(
                            "{} does not fit the {bits}-bit freshness field of `{name}` ({key})",
                            sc.freshness_window
                        ),
                    ));
                }
            }
            let src = sc.source().ok_or_else(|| {
                cx.err(
                    "secoc.key_file",
                    "set exactly one of secoc.key_file and secoc.key_credential",
                )
            })?;
            let key_name = match src {
                crate::e2e::secoc::KeySource::File(_) => "secoc.key_file",
                crate::e2e::secoc::KeySource::Credential(_) => "secoc.key_credential",
            };
            let key =
                crate::e2e::secoc::load_key(&src).map_err(|e| cx.err(key_name, e.to_string()))?;
            let auth = Authenticator::new(&key);
            for (slot, m) in cx.slots.iter_mut().zip(&cx.slot_msgs) {
                let spec = m.secoc.expect("checked above");
                slot.secoc = Some(SecOcRx {
                    spec,
                    auth: auth.clone(),
                    window: u64::from(sc.freshness_window),
                });
            }
            Some(auth)
        }
    };
    Ok(Resolved {
        config: cfg.clone(),
        secoc,
        slots: cx.slots,
        wheels,
        reference_speed,
        ax,
        yaw_rate,
        driver_pressure,
        pedal,
        trigger_slot,
        command,
        status,
        period_ns: (cfg.loop_.period_ms * 1e6).round() as u64,
        notes: cx.notes,
    })
}
