//! DBC loading and the compiled, allocation-free signal codec.
//!
//! Why compile instead of interpreting the parser's AST: the 1 kHz loop must
//! decode wheel speeds and encode pressure commands in well under a
//! microsecond without allocating. `can-dbc` gives a faithful AST full of
//! strings; [`Database`] turns it once, at load time, into [`Message`]s whose
//! [`SignalCodec`]s are small `Copy` values with the byte window, shift, mask
//! and scaling precomputed. Everything that can be wrong with a layout (length
//! 0 or over 64, a float of the wrong width, a field past the 64-byte FD
//! payload) is rejected at load with the file and line, so that the hot path
//! has no error cases except "payload too short".
//!
//! Multiplexing: plain multiplexing (one `M` switch, `mN` signals) is
//! supported. Extended multiplexing (`mNM`, `SG_MUL_VAL_`) or several
//! switches in one message do not fail the load (real vehicle DBCs contain
//! them in messages absd never reads); such a message is marked
//! [`Message::unsupported`] and only its plain signals are decoded.
//! The multiplexor's *raw* value selects the group, as DBC semantics say.
//!
//! End-to-end protection is data too: the `AbsE2eDataId` message attribute
//! and the `AbsE2eRole` signal attribute ("AliveCounter", "Crc8SaeJ1850")
//! compile into an [`E2eSpec`] that `absd::e2e` applies; the roles
//! "SecOcFreshness" and "SecOcMac" with `AbsSecOcDataId` into a [`SecOcSpec`].

pub mod busload;
mod codec;
mod error;
mod load;
pub mod units;

pub use codec::{ByteOrder, EncodeError, LayoutError, SignalCodec, ValueKind};
pub use error::DbcError;

use std::collections::HashMap;
use std::path::Path;

/// A loaded, compiled DBC file.
#[derive(Clone, Debug)]
pub struct Database {
    origin: String,
    messages: Vec<Message>,
    by_id: HashMap<u32, usize>,
    by_name: HashMap<String, usize>,
    /// Network nodes (`BU_`).
    pub nodes: Vec<String>,
    /// The file-level comment (`CM_ "...";`), if any.
    pub comment: Option<String>,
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
    ) -> Self {
        let mut by_id = HashMap::with_capacity(messages.len());
        let mut by_name = HashMap::with_capacity(messages.len());
        for (i, m) in messages.iter().enumerate() {
            // Later definitions win, as in cantools.
            by_id.insert(id_key(m.id, m.extended), i);
            by_name.insert(m.name.clone(), i);
        }
        Database {
            origin: origin.to_string(),
            messages,
            by_id,
            by_name,
            nodes,
            comment,
        }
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

    /// Looks a message up by name.
    pub fn message_by_name(&self, name: &str) -> Option<&Message> {
        self.by_name.get(name).map(|&i| &self.messages[i])
    }
}

/// One frame definition (`BO_`).
#[derive(Clone, Debug)]
pub struct Message {
    /// Message name.
    pub name: String,
    /// Identifier without the extended flag.
    pub id: u32,
    /// 29-bit identifier.
    pub extended: bool,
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
    /// Why this message cannot be fully decoded (extended multiplexing, a
    /// standard identifier over 11 bits), if so; only its plain signals are
    /// then decoded, and `absd decode` skips it with a message.
    pub unsupported: Option<String>,
    mux: Option<usize>,
}

impl Message {
    /// A signal by name.
    pub fn signal(&self, name: &str) -> Option<&Signal> {
        self.signals.iter().find(|s| s.name == name)
    }

    /// The multiplexor switch, for plainly multiplexed messages.
    pub fn multiplexor(&self) -> Option<&Signal> {
        self.mux.map(|i| &self.signals[i])
    }

    /// True for CAN FD messages (payload over 8 bytes).
    pub fn is_fd(&self) -> bool {
        self.size > 8
    }

    /// Calls `f` for every signal present in `data` (plain + those the
    /// multiplexor selects), in file order, with its physical value.
    /// Signals that do not fit in a short payload are skipped. No allocation.
    #[inline]
    pub fn for_each_decoded(&self, data: &[u8], mut f: impl FnMut(&Signal, f64)) {
        self.for_each_present(data, |s| {
            if let Some(v) = s.codec.decode(data) {
                f(s, v)
            }
        })
    }

    /// Calls `f` for every signal present in `data` (plain + those the
    /// multiplexor selects), without decoding them.
    pub fn for_each_present(&self, data: &[u8], mut f: impl FnMut(&Signal)) {
        let selected = self.multiplexor().and_then(|m| m.codec.decode_raw(data));
        for s in &self.signals {
            match s.mux {
                MuxRole::Plain | MuxRole::Multiplexor => f(s),
                MuxRole::Multiplexed(v) => {
                    if Some(v) == selected {
                        f(s)
                    }
                }
            }
        }
    }
}

/// One signal (`SG_`).
#[derive(Clone, Debug)]
pub struct Signal {
    /// Signal name.
    pub name: String,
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

/// Where a signal stands in plain multiplexing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MuxRole {
    /// Always present.
    Plain,
    /// The switch (`M`).
    Multiplexor,
    /// Present when the switch's raw value equals this (`mN`).
    Multiplexed(u64),
}

/// End-to-end protection a message declares: DBC attributes AbsE2eDataId (BO_)
/// and AbsE2eRole (SG_: "AliveCounter" | "Crc8SaeJ1850").
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct E2eSpec {
    /// Data ID prepended to the CRC input (0 when not declared).
    pub data_id: u8,
    /// The alive counter field.
    pub counter: Option<SignalCodec>,
    /// The CRC-8 field (8 bits).
    pub crc: Option<SignalCodec>,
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
