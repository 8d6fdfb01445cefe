//! What a config key names in the DBC files: a message by name or by
//! identifier ([`MessageRef`]), a signal by its long or short name; with the
//! resolver's context (the slots so far, the notes for the operator) that
//! every section's resolver carries, and the error texts they share.

use crate::config::ConfigError;
use crate::dbc::{Database, Message, SignalCodec};
use crate::plan::RxMessage;
use std::collections::HashMap;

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
pub(super) fn label(m: &Message) -> String {
    format!("`{}` ({})", m.name, m.id_text())
}

/// The resolver's state, section to section.
pub(super) struct Ctx<'a> {
    pub(super) origin: &'a str,
    pub(super) dbs: &'a [Database],
    pub(super) fd: bool,
    pub(super) slots: Vec<RxMessage>,
    /// The DBC message of each slot.
    pub(super) slot_msgs: Vec<&'a Message>,
    /// Every input key (`inputs.ax`, ...) with its slot, in config order.
    pub(super) inputs: Vec<(String, usize)>,
    pub(super) cycles: Vec<Option<f64>>,
    pub(super) notes: Vec<String>,
    pub(super) checksum: &'a HashMap<String, String>,
    pub(super) used_checksum_keys: Vec<String>,
}

impl<'a> Ctx<'a> {
    pub(super) fn err(&self, key: &str, reason: impl Into<String>) -> ConfigError {
        ConfigError::Invalid {
            origin: self.origin.into(),
            key: key.into(),
            reason: reason.into(),
        }
    }

    /// The message that the value `text` of config key `key` names (a name
    /// or an identifier, [`MessageRef`]), if absd can decode it.
    pub(super) fn message(&mut self, key: &str, text: &str) -> Result<&'a Message, ConfigError> {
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
    pub(super) fn message_by_id(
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
    pub(super) fn message_by_name(
        &mut self,
        key: &str,
        name: &str,
    ) -> Result<&'a Message, ConfigError> {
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
    pub(super) fn db_of(&self, m: &Message) -> &'a Database {
        self.dbs
            .iter()
            .find(|db| db.messages().iter().any(|x| std::ptr::eq(x, m)))
            .expect("messages come from the config's databases")
    }

    /// A signal by its long name, else by its short name with a note.
    pub(super) fn signal(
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

    pub(super) fn out_signal(
        &mut self,
        key: &str,
        m: &'a Message,
        name: &str,
    ) -> Result<SignalCodec, ConfigError> {
        self.signal(key, m, name).map(|s| s.codec)
    }
}

/// `` `NAME` names 2 messages in FILE: 0x301, 0x181 ``.
pub(super) fn ambiguous(db: &Database, name: &str, found: &[&Message]) -> String {
    let ids: Vec<String> = found.iter().map(|m| m.id_text()).collect();
    format!(
        "`{name}` names {} messages in {}: {}",
        found.len(),
        db.origin(),
        ids.join(", ")
    )
}

/// Whether a DBC unit is one of `allowed` (or empty); Vector's `Unit_`
/// prefix (`Unit_Bar`, as in VW's DBCs) is ignored.
pub(super) fn is_unit(u: &str, allowed: &[&str]) -> bool {
    let u = u.trim();
    let bare = u
        .get(..5)
        .filter(|p| p.eq_ignore_ascii_case("unit_"))
        .map_or(u, |_| &u[5..]);
    u.is_empty() || allowed.iter().any(|a| a.eq_ignore_ascii_case(bare))
}
