//! DBC loading and the compiled, allocation-free signal codec.
//!
//! Why compile instead of interpreting the parser's AST: the 1 kHz loop must
//! decode wheel speeds and encode pressure commands in well under a
//! microsecond without allocating. `can-dbc` gives a faithful AST full of
//! strings; [`Database`] turns it once, at load time, into [`Message`]s whose
//! [`SignalCodec`]s are small `Copy` values with the byte window, shift, mask
//! and scaling precomputed. Everything that can be wrong with a layout (length
//! 0 or over 64, a float of the wrong width, a field past the 64-byte FD
//! payload, a message over 64 bytes) is found at load, so that the hot path
//! has no error cases except "payload too short". Such a message is set aside,
//! not the file: real DBCs carry a J1939 transport-protocol message with a
//! 1600-bit "signal" among hundreds of ordinary ones. It keeps the signals
//! that compiled, gets [`Message::unsupported`] (the reason) and a
//! [`DbcWarning`] with the file and line; a config that uses it is refused.
//!
//! Identity: a message is its identifier and extended flag. Names need not
//! be unique (canmatrix's CANopen exports give one name to several
//! identifiers): lookups by name return every message of that name, the load
//! warns, and a config must then give the identifier.
//!
//! Names: Vector tools cut names at 32 characters in the `BO_`/`SG_`/`BU_`
//! lines and keep the real name in the attributes `SystemMessageLongSymbol`,
//! `SystemSignalLongSymbol` and `SystemNodeLongSymbol`. The long name is the
//! name (what the tool shows, what cantools reports, what a config is
//! written with); the short one is kept as `short_name` and still resolves.
//!
//! Multiplexing follows cantools, which follows the DBC specification: with
//! exactly one switch marked `M` (or `mNM`), every `mN` signal hangs under it
//! with the value N (plus the values `SG_MUL_VAL_` gives it); otherwise
//! (several switches, or a switch written as a lone `m`) each multiplexed
//! signal's switch and value ranges come from `SG_MUL_VAL_`, switches may
//! themselves be multiplexed (`mNM`), and a signal is present when its switch
//! is present and the switch's *raw* value lies in one of its ranges. A
//! signal whose switch chain is broken (an unknown switch or a cycle) is never
//! present, which is also what cantools does with it.
//!
//! Lengths: a frame may be longer than the DBC says when the sender pads it:
//! classic frames up to 8 bytes (as cantools decodes them), CAN FD frames to
//! the next length FD can carry (a 10-byte message travels in 12). Any other
//! length is refused ([`accepts_len`]), and so is a frame shorter than the
//! DBC length.
//!
//! End-to-end protection is data too: the `AbsE2eDataId` message attribute
//! and the `AbsE2eRole` signal attribute ("AliveCounter", "Crc8SaeJ1850")
//! compile into an [`E2eSpec`] that `absd::protection` applies; the roles
//! "SecOcFreshness" and "SecOcMac" with `AbsSecOcDataId` into a [`SecOcSpec`];
//! a real vehicle's checksum family is inferred from the DBC's file name and
//! its `CHECKSUM` / `COUNTER` signals, as opendbc's CANParser does (see
//! `absd::protection::vehicle`).

pub mod busload;
mod codec;
mod error;
pub mod integrity;
mod load;
pub mod units;

pub use codec::{ByteOrder, EncodeError, LayoutError, SignalCodec, ValueKind};
pub use error::{DbcError, DbcWarning};
pub use integrity::{Checksum, Family};

/// Payload lengths a CAN FD frame can have.
pub const FD_LENGTHS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// The length a frame carrying `dbc_len` bytes travels with on CAN FD: the
/// smallest FD length that holds it (`dbc_len` itself up to 8).
pub fn fd_padded_len(dbc_len: usize) -> usize {
    FD_LENGTHS
        .iter()
        .copied()
        .find(|&l| l >= dbc_len)
        .unwrap_or(dbc_len)
}

/// Whether a frame of `len` bytes carries a message the DBC declares with
/// `dbc_len` bytes: the exact length; a classic-sized frame (up to 8 bytes)
/// padded beyond it, as cantools decodes; or, over 8 bytes, the CAN FD
/// length the message is padded to. Shorter frames never qualify.
#[inline]
pub fn accepts_len(dbc_len: usize, len: usize) -> bool {
    len == dbc_len || (len > dbc_len && (len <= 8 || len == fd_padded_len(dbc_len)))
}

use std::collections::HashMap;
use std::path::Path;

/// A loaded, compiled DBC file.
#[derive(Clone, Debug)]
pub struct Database {
    origin: String,
    messages: Vec<Message>,
    by_id: HashMap<u32, usize>,
    /// Message indices by name, in file order: a DBC may give one name to
    /// several identifiers (canmatrix's CANopen exports do).
    by_name: HashMap<String, Vec<usize>>,
    /// Network nodes (`BU_`).
    pub nodes: Vec<String>,
    /// The file-level comment (`CM_ "...";`), if any.
    pub comment: Option<String>,
    /// The vehicle checksum family the file name implies (as opendbc reads
    /// it), applied to messages with `CHECKSUM` / `COUNTER` signals.
    pub family: Option<Family>,
    by_short_name: HashMap<String, Vec<usize>>,
    warnings: Vec<DbcWarning>,
}

/// An identifier as `absd dbc` lists it and a config may give it:
/// `0x` and three hex digits for a standard one, eight for an extended one.
pub fn id_text(id: u32, extended: bool) -> String {
    if extended {
        format!("0x{id:08X}")
    } else {
        format!("0x{id:03X}")
    }
}

/// Key of the id map: raw id with bit 31 set for extended identifiers.
fn id_key(raw_id: u32, extended: bool) -> u32 {
    if extended {
        raw_id | 1 << 31
    } else {
        raw_id
    }
}

impl Database {
    /// Reads and compiles a DBC file (UTF-8, or Windows-1252 as many tools
    /// write). Errors name the file and, where possible, the line.
    pub fn from_file(path: &Path) -> Result<Database, DbcError> {
        let file = path.display().to_string();
        let bytes =
            crate::files::read_regular(path, crate::files::DBC_MAX_BYTES).map_err(|e| match e {
                crate::files::ReadError::Io(source) => DbcError::Io {
                    file: file.clone(),
                    source,
                },
                other => DbcError::Invalid {
                    file: file.clone(),
                    line: None,
                    message: other.to_string(),
                },
            })?;
        let text = match std::str::from_utf8(&bytes) {
            Ok(s) => std::borrow::Cow::Borrowed(s),
            Err(_) => can_dbc::decode_cp1252(&bytes).ok_or_else(|| DbcError::Invalid {
                file: file.clone(),
                line: None,
                message: "neither UTF-8 nor Windows-1252 text".into(),
            })?,
        };
        Self::parse(&text, &file)
    }

    /// Compiles DBC text; `origin` names it in errors (usually the path).
    pub fn parse(text: &str, origin: &str) -> Result<Database, DbcError> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        load::load(text, origin)
    }

    fn from_parts(
        origin: &str,
        messages: Vec<Message>,
        nodes: Vec<String>,
        comment: Option<String>,
        family: Option<Family>,
        warnings: Vec<DbcWarning>,
    ) -> Self {
        let mut by_id = HashMap::with_capacity(messages.len());
        let mut by_name: HashMap<String, Vec<usize>> = HashMap::with_capacity(messages.len());
        let mut by_short_name: HashMap<String, Vec<usize>> = HashMap::new();
        for (i, m) in messages.iter().enumerate() {
            // Later definitions of one identifier win, as in cantools.
            by_id.insert(id_key(m.id, m.extended), i);
            by_name.entry(m.name.clone()).or_default().push(i);
            if m.short_name != m.name {
                by_short_name
                    .entry(m.short_name.clone())
                    .or_default()
                    .push(i);
            }
        }
        Database {
            origin: origin.to_string(),
            messages,
            by_id,
            by_name,
            nodes,
            comment,
            family,
            by_short_name,
            warnings,
        }
    }

    /// What the load went around, in file order: messages absd does not
    /// decode (with the line and the reason) and names given to several
    /// messages. The file is usable; callers show these to the user.
    pub fn warnings(&self) -> &[DbcWarning] {
        &self.warnings
    }

    /// The file or origin name given when loading.
    pub fn origin(&self) -> &str {
        &self.origin
    }

    /// All messages in file order.
    pub fn messages(&self) -> &[Message] {
        &self.messages
    }

    /// Looks a message up by identifier (without the extended flag bit).
    pub fn message_by_id(&self, raw_id: u32, extended: bool) -> Option<&Message> {
        self.by_id
            .get(&id_key(raw_id, extended))
            .map(|&i| &self.messages[i])
    }

    /// Every message with this name (the long name where the DBC gives
    /// one), in file order: more than one where the DBC gives one name to
    /// several identifiers.
    pub fn messages_by_name(&self, name: &str) -> Vec<&Message> {
        self.indexed(&self.by_name, name)
    }

    /// The message with this name, if exactly one has it (see
    /// [`Database::messages_by_name`] for names given twice).
    pub fn message_by_name(&self, name: &str) -> Option<&Message> {
        only(self.messages_by_name(name))
    }

    /// Every message whose `BO_` line has this name when that differs from
    /// its long name (`SystemMessageLongSymbol`), in file order.
    pub fn messages_by_short_name(&self, name: &str) -> Vec<&Message> {
        self.indexed(&self.by_short_name, name)
    }

    /// The message whose `BO_` line has this name (differing from its long
    /// name), if exactly one has it.
    pub fn message_by_short_name(&self, name: &str) -> Option<&Message> {
        only(self.messages_by_short_name(name))
    }

    fn indexed(&self, map: &HashMap<String, Vec<usize>>, name: &str) -> Vec<&Message> {
        map.get(name)
            .map(|v| v.iter().map(|&i| &self.messages[i]).collect())
            .unwrap_or_default()
    }
}

fn only(v: Vec<&Message>) -> Option<&Message> {
    match v[..] {
        [m] => Some(m),
        _ => None,
    }
}

/// One frame definition (`BO_`).
#[derive(Clone, Debug)]
pub struct Message {
    /// Message name: `SystemMessageLongSymbol` if given, else the `BO_` name.
    pub name: String,
    /// The name on the `BO_` line (at most 32 characters in Vector's tools).
    pub short_name: String,
    /// Identifier without the extended flag.
    pub id: u32,
    /// 29-bit identifier.
    pub extended: bool,
    /// The identifier as the DBC writes it (bit 31 set for extended ones).
    pub dbc_id: u32,
    /// Payload length in bytes (over 8: CAN FD).
    pub size: usize,
    /// `GenMsgCycleTime` in ms; `None` when absent or 0.
    pub cycle_time_ms: Option<u32>,
    /// Signals in file order.
    pub signals: Vec<Signal>,
    /// End-to-end protection declared by attributes.
    pub e2e: Option<E2eSpec>,
    /// SecOC-style authentication declared by attributes.
    pub secoc: Option<SecOcSpec>,
    /// Sending nodes (`BO_` transmitter and `BO_TX_BU_`).
    pub senders: Vec<String>,
    /// Message comment.
    pub comment: Option<String>,
    /// Why this message cannot be decoded (a signal absd cannot represent,
    /// such as one over 64 bits, a length over 64 bytes, a standard
    /// identifier over 11 bits, multiplexed signals without any switch), if
    /// so; the load warns about it, `absd decode` prints its frames raw with
    /// that reason and the config refuses it. Its signals are those that
    /// compiled.
    pub unsupported: Option<String>,
}

impl Message {
    /// The identifier as `absd dbc` lists it ([`id_text`]).
    pub fn id_text(&self) -> String {
        id_text(self.id, self.extended)
    }

    /// A signal by name (the long name where the DBC gives one).
    pub fn signal(&self, name: &str) -> Option<&Signal> {
        self.signals.iter().find(|s| s.name == name)
    }

    /// A signal by the name of its `SG_` line, when that differs from its
    /// long name (`SystemSignalLongSymbol`).
    pub fn signal_by_short_name(&self, name: &str) -> Option<&Signal> {
        self.signals
            .iter()
            .find(|s| s.short_name == name && s.short_name != s.name)
    }

    /// The one switch nothing else selects, for plainly multiplexed
    /// messages (`None` without a switch or with several).
    pub fn multiplexor(&self) -> Option<&Signal> {
        let mut it = self
            .signals
            .iter()
            .filter(|s| s.mux == MuxRole::Multiplexor);
        match (it.next(), it.next()) {
            (Some(s), None) => Some(s),
            _ => None,
        }
    }

    /// True for CAN FD messages (payload over 8 bytes).
    pub fn is_fd(&self) -> bool {
        self.size > 8
    }

    /// Whether a frame of `len` bytes carries this message ([`accepts_len`]).
    pub fn accepts_len(&self, len: usize) -> bool {
        accepts_len(self.size, len)
    }

    /// The integrity check of a vehicle checksum family for this message:
    /// its checksum and counter signals named as that family names them
    /// (`CHECKSUM` / `COUNTER`; Tesla: `…Checksum` / `…Counter`), or `None`
    /// when it has neither.
    pub fn vehicle_e2e(&self, family: Family) -> Option<E2eSpec> {
        let find = |role| {
            self.signals
                .iter()
                .find(|s| family.role_of(&s.short_name) == Some(role))
                .map(|s| s.codec)
        };
        let crc = find(integrity::Role::Checksum);
        let counter = find(integrity::Role::Counter);
        (crc.is_some() || counter.is_some()).then_some(E2eSpec {
            data_id: 0,
            counter,
            crc,
            checksum: Checksum::Vehicle(family),
            address: self.dbc_id,
        })
    }

    /// Calls `f` for every signal present in `data` (plain + those the
    /// multiplexors select), in file order, with its physical value.
    /// Signals that do not fit in a short payload are skipped. No allocation.
    #[inline]
    pub fn for_each_decoded(&self, data: &[u8], mut f: impl FnMut(&Signal, f64)) {
        self.for_each_present(data, |s| {
            if let Some(v) = s.codec.decode(data) {
                f(s, v)
            }
        })
    }

    /// Calls `f` for every signal present in `data`, without decoding them.
    pub fn for_each_present(&self, data: &[u8], mut f: impl FnMut(&Signal)) {
        for (i, s) in self.signals.iter().enumerate() {
            if self.is_present(i, data) {
                f(s)
            }
        }
    }

    /// Whether signal `i` is present in `data`: every switch up its chain
    /// is present and holds a raw value its child is selected by. The load
    /// guarantees that chains end (cycles are `Unreachable`).
    pub fn is_present(&self, i: usize, data: &[u8]) -> bool {
        let mut i = i;
        loop {
            match &self.signals[i].mux {
                MuxRole::Plain | MuxRole::Multiplexor => return true,
                MuxRole::Unreachable => return false,
                MuxRole::Multiplexed { switch, values, .. } => {
                    let Some(raw) = self.signals[*switch].codec.decode_raw(data) else {
                        return false;
                    };
                    if !values.iter().any(|&(lo, hi)| lo <= raw && raw <= hi) {
                        return false;
                    }
                    i = *switch;
                }
            }
        }
    }
}

/// One signal (`SG_`).
#[derive(Clone, Debug)]
pub struct Signal {
    /// Signal name: `SystemSignalLongSymbol` if given, else the `SG_` name.
    pub name: String,
    /// The name on the `SG_` line.
    pub short_name: String,
    /// Compiled layout and scaling.
    pub codec: SignalCodec,
    /// Multiplexing role.
    pub mux: MuxRole,
    /// Unit string as written in the DBC (may be empty).
    pub unit: String,
    /// Signal comment.
    pub comment: Option<String>,
    /// Receiving nodes.
    pub receivers: Vec<String>,
}

/// Where a signal stands in the message's multiplexing.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum MuxRole {
    /// Always present, selects nothing.
    Plain,
    /// Always present, selects other signals (`M`, or the switch that
    /// `SG_MUL_VAL_` lines name).
    Multiplexor,
    /// Present when signal `switch` (an index into the message's signals) is
    /// present and its raw value lies in one of `values` (inclusive ranges,
    /// sorted); `is_switch` when it selects further signals itself (`mNM`).
    Multiplexed {
        switch: usize,
        values: Box<[(u64, u64)]>,
        is_switch: bool,
    },
    /// Never present: its switch chain names an unknown signal or loops.
    Unreachable,
}

impl MuxRole {
    /// The single value of a plainly multiplexed signal (`mN` under the
    /// message's one switch, no ranges), for callers that support only that.
    pub fn single_value(&self) -> Option<u64> {
        match self {
            MuxRole::Multiplexed { values, .. }
                if values.len() == 1 && values[0].0 == values[0].1 =>
            {
                Some(values[0].0)
            }
            _ => None,
        }
    }
}

/// End-to-end protection of a message: absd's own profile (DBC attributes
/// AbsE2eDataId (BO_) and AbsE2eRole (SG_: "AliveCounter" | "Crc8SaeJ1850"))
/// or a vehicle family's checksum and counter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct E2eSpec {
    /// Data ID prepended to the CRC input (0 when not declared; absd's profile only).
    pub data_id: u8,
    /// The alive counter field.
    pub counter: Option<SignalCodec>,
    /// The CRC / checksum field.
    pub crc: Option<SignalCodec>,
    /// The algorithm that computes `crc`.
    pub checksum: Checksum,
    /// The identifier as the DBC writes it, which vehicle checksums include.
    pub address: u32,
}

/// SecOC-style authentication a message declares: the message attribute
/// AbsSecOcDataId (16 bits) and the AbsE2eRole values "SecOcFreshness" (the
/// truncated freshness value) and "SecOcMac" (the truncated MAC, 24-64 bits).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SecOcSpec {
    pub data_id: u16,
    pub freshness: SignalCodec,
    pub mac: SignalCodec,
}

#[cfg(test)]
mod tests;
