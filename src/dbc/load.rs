//! From the `can-dbc` AST to compiled [`Message`]s.
//!
//! Why attribute and comment lookups go through hash maps built once: real
//! DBCs have thousands of signals and thousands of attributes, and the AST's
//! linear lookups would make loading quadratic.

use super::error::{line_of_signal, line_of_token};
use super::integrity::{Checksum, Family};
use super::{
    id_text, ByteOrder, Database, DbcError, DbcWarning, E2eSpec, LayoutError, Message, MuxRole,
    SecOcSpec, Signal, SignalCodec, ValueKind,
};
use can_dbc::{
    AttributeDefinition, AttributeValue, AttributeValueType, Comment, MessageId,
    MultiplexIndicator, NumericValue, SignalExtendedValueType,
};
use std::collections::{HashMap, VecDeque};

const ATTR_CYCLE: &str = "GenMsgCycleTime";
const ATTR_DATA_ID: &str = "AbsE2eDataId";
const ATTR_ROLE: &str = "AbsE2eRole";
const ATTR_SECOC_DATA_ID: &str = "AbsSecOcDataId";
const ATTR_MSG_LONG: &str = "SystemMessageLongSymbol";
const ATTR_SIG_LONG: &str = "SystemSignalLongSymbol";
const ATTR_NODE_LONG: &str = "SystemNodeLongSymbol";
/// Pseudo-message that holds signals not assigned to any frame.
const INDEPENDENT: &str = "VECTOR__INDEPENDENT_SIG_MSG";

/// Compiles a DBC's text: every message it can decode, and a warning (not an error) for each
/// it cannot.
pub(super) fn load(text: &str, origin: &str) -> Result<Database, DbcError> {
    let dbc = parse_ast(text, origin)?;
    let (ld, db_comment) = Loader::index(text, origin, &dbc);
    let mut bo_lines = bo_lines_in_text(text);
    let family = Family::for_dbc_name(dbc_name(origin));

    let mut messages = Vec::with_capacity(dbc.messages.len());
    // The BO_ line of each message, parallel to `messages`.
    let mut lines = Vec::with_capacity(dbc.messages.len());
    let mut warnings = Vec::new();
    for m in &dbc.messages {
        // Each message's own BO_ line (names and can-dbc's truncated ids may
        // repeat: the n-th message with a key takes the n-th line with it).
        let bo = bo_lines
            .get_mut(&(m.name.as_str(), m.id))
            .and_then(VecDeque::pop_front);
        if m.name == INDEPENDENT {
            continue;
        }
        let (bo_line, written) = match bo {
            Some((line, written)) => (Some(line), written),
            None => (None, u64::from(m.id.raw())),
        };
        messages.push(ld.message(m, bo_line, written, family, &mut warnings)?);
        lines.push(bo_line);
    }
    warnings.extend(shared_names_and_ids(origin, &messages, &lines));
    warnings.sort_by_key(|w| w.line.unwrap_or(usize::MAX));
    let nodes = dbc.nodes.iter().map(|n| ld.node_name(&n.0)).collect();
    Ok(Database::from_parts(
        origin, messages, nodes, db_comment, family, warnings,
    ))
}

/// Why absd cannot decode a message, with the line that says so.
type Problem = Option<(Option<usize>, String)>;

/// The AST's comments, attributes and side tables indexed once by message and signal (the
/// module docs say why), with the text and origin that errors and warnings name.
struct Loader<'a> {
    text: &'a str,
    origin: &'a str,
    msg_comments: HashMap<MessageId, &'a str>,
    sig_comments: HashMap<(MessageId, &'a str), &'a str>,
    msg_attrs: HashMap<(MessageId, &'a str), &'a AttributeValue>,
    sig_attrs: HashMap<(MessageId, &'a str, &'a str), &'a AttributeValue>,
    /// Node long names: every place a node is named (BU_, transmitters, receivers).
    node_long: HashMap<&'a str, String>,
    value_types: HashMap<(MessageId, &'a str), SignalExtendedValueType>,
    tx: HashMap<MessageId, Vec<String>>,
    ext_mux: HashMap<MessageId, Vec<&'a can_dbc::ExtendedMultiplex>>,
    /// The values of the AbsE2eRole enum, for roles given by index.
    role_names: Vec<String>,
    cycle_default: Option<&'a AttributeValue>,
}

/// The signals a message gives an E2E or SecOC role, by role.
#[derive(Default)]
struct Roles {
    counter: Option<SignalCodec>,
    crc: Option<SignalCodec>,
    freshness: Option<SignalCodec>,
    mac: Option<SignalCodec>,
}

impl<'a> Loader<'a> {
    /// Builds the lookups from the AST; also returns the database's own comment.
    fn index(text: &'a str, origin: &'a str, dbc: &'a can_dbc::Dbc) -> (Self, Option<String>) {
        let mut msg_comments: HashMap<MessageId, &str> = HashMap::new();
        let mut sig_comments: HashMap<(MessageId, &str), &str> = HashMap::new();
        let mut db_comment = None;
        for c in &dbc.comments {
            match c {
                Comment::Message { id, comment } => {
                    msg_comments.insert(*id, comment);
                }
                Comment::Signal {
                    message_id,
                    name,
                    comment,
                } => {
                    sig_comments.insert((*message_id, name.as_str()), comment);
                }
                Comment::Plain { comment } => db_comment = Some(comment.clone()),
                _ => {}
            }
        }
        let mut msg_attrs: HashMap<(MessageId, &str), &AttributeValue> = HashMap::new();
        for a in &dbc.attribute_values_message {
            msg_attrs.insert((a.message_id, a.name.as_str()), &a.value);
        }
        let mut sig_attrs: HashMap<(MessageId, &str, &str), &AttributeValue> = HashMap::new();
        for a in &dbc.attribute_values_signal {
            sig_attrs.insert(
                (a.message_id, a.signal_name.as_str(), a.name.as_str()),
                &a.value,
            );
        }
        let mut node_long: HashMap<&str, String> = HashMap::new();
        for a in &dbc.attribute_values_node {
            if a.name == ATTR_NODE_LONG {
                if let Some(n) = attr_string(&a.value) {
                    node_long.insert(a.node_name.as_str(), n);
                }
            }
        }
        let mut value_types: HashMap<(MessageId, &str), SignalExtendedValueType> = HashMap::new();
        for v in &dbc.signal_extended_value_type_list {
            value_types.insert(
                (v.message_id, v.signal_name.as_str()),
                v.signal_extended_value_type,
            );
        }
        let mut tx: HashMap<MessageId, Vec<String>> = HashMap::new();
        for t in &dbc.message_transmitters {
            tx.entry(t.message_id)
                .or_default()
                .extend(t.transmitter.iter().cloned());
        }
        let mut ext_mux: HashMap<MessageId, Vec<&can_dbc::ExtendedMultiplex>> = HashMap::new();
        for e in &dbc.extended_multiplex {
            ext_mux.entry(e.message_id).or_default().push(e);
        }
        let role_names: Vec<String> = dbc
            .attribute_definitions
            .iter()
            .find_map(|d| match d {
                AttributeDefinition::Signal(n, AttributeValueType::Enum(v)) if n == ATTR_ROLE => {
                    Some(v.clone())
                }
                _ => None,
            })
            .unwrap_or_default();
        let ld = Loader {
            text,
            origin,
            msg_comments,
            sig_comments,
            msg_attrs,
            sig_attrs,
            node_long,
            value_types,
            tx,
            ext_mux,
            role_names,
            cycle_default: dbc.attribute_default(ATTR_CYCLE),
        };
        (ld, db_comment)
    }

    /// A node's long name if it has one, else its name.
    fn node_name(&self, n: &str) -> String {
        self.node_long
            .get(n)
            .cloned()
            .unwrap_or_else(|| n.to_string())
    }

    /// An error that stops the load, at `line` of this file.
    fn invalid(&self, line: Option<usize>, message: String) -> DbcError {
        DbcError::Invalid {
            file: self.origin.to_string(),
            line,
            message,
        }
    }

    /// The line of signal `s` under its message's `BO_` line.
    fn sig_line(&self, bo_line: Option<usize>, s: &can_dbc::Signal) -> Option<usize> {
        bo_line.and_then(|l| line_of_signal(self.text, l, &s.name))
    }

    /// Compiles one message (`written`: its identifier as the `BO_` line writes it). What
    /// absd cannot decode becomes a warning and the message's `unsupported`; what the DBC
    /// gets wrong about E2E or SecOC is an error.
    fn message(
        &self,
        m: &'a can_dbc::Message,
        bo_line: Option<usize>,
        written: u64,
        family: Option<Family>,
        warnings: &mut Vec<DbcWarning>,
    ) -> Result<Message, DbcError> {
        // can-dbc truncates standard ids to 16 bits: the id is the number as
        // written (under 2^31, bit 31 being the extended flag).
        let (id, extended) = match m.id {
            MessageId::Standard(s) => (u32::try_from(written).unwrap_or(u32::from(s)), false),
            MessageId::Extended(e) => (e, true),
        };
        let dbc_id = if extended { m.id.raw() } else { id };
        // Why absd cannot decode this message, with the line that says so;
        // the first reason found is kept. The rest of the file loads.
        let mut problem: Problem = None;
        if !extended && id > 0x7FF {
            // Such a frame cannot exist on the bus.
            problem = Some((
                bo_line,
                format!("standard identifier 0x{written:X} exceeds 11 bits"),
            ));
        }
        if m.size > 64 {
            problem.get_or_insert((bo_line, format!("length {} exceeds 64 bytes", m.size)));
        }
        let mut roles = Roles::default();
        let signals = self.signals(m, bo_line, &mut problem, &mut roles)?;
        let (e2e, secoc) = self.protection(m, bo_line, roles, dbc_id)?;

        let cycle_time_ms = self
            .msg_attrs
            .get(&(m.id, ATTR_CYCLE))
            .copied()
            .or(self.cycle_default)
            .and_then(attr_u64)
            .and_then(|c| u32::try_from(c).ok())
            .filter(|&c| c > 0);
        let mut senders: Vec<String> = m.transmitter.iter().map(|t| self.node_name(t)).collect();
        for t in self.tx.get(&m.id).into_iter().flatten() {
            let t = self.node_name(t);
            if !senders.contains(&t) {
                senders.push(t);
            }
        }
        let name = self
            .msg_attrs
            .get(&(m.id, ATTR_MSG_LONG))
            .and_then(|v| attr_string(v))
            .unwrap_or_else(|| m.name.clone());
        let unsupported = problem.map(|(line, why)| {
            warnings.push(DbcWarning {
                file: self.origin.to_string(),
                line,
                message: format!(
                    "message {name} ({}): {why}; absd does not decode this message",
                    id_text(id, extended)
                ),
            });
            why
        });
        let mut msg = Message {
            name,
            short_name: m.name.clone(),
            id,
            extended,
            dbc_id,
            size: m.size as usize,
            cycle_time_ms,
            signals,
            e2e,
            secoc,
            senders,
            comment: self.msg_comments.get(&m.id).map(|c| c.to_string()),
            unsupported,
        };
        if msg.e2e.is_none() {
            if let Some(f) = family {
                msg.e2e = msg.vehicle_e2e(f);
            }
        }
        Ok(msg)
    }

    /// A message's signals with their roles and multiplexing; a signal absd cannot lay out
    /// (or a broken multiplex) is the message's problem, the rest still compile.
    fn signals(
        &self,
        m: &'a can_dbc::Message,
        bo_line: Option<usize>,
        problem: &mut Problem,
        roles: &mut Roles,
    ) -> Result<Vec<Signal>, DbcError> {
        let mut signals = Vec::with_capacity(m.signals.len());
        // The AST of each compiled signal, parallel to `signals`.
        let mut compiled = Vec::with_capacity(m.signals.len());
        for s in &m.signals {
            let codec = match self.codec(m, s) {
                Ok(c) => c,
                Err(e) => {
                    problem.get_or_insert((
                        self.sig_line(bo_line, s),
                        format!("signal {}: {e}", s.name),
                    ));
                    continue;
                }
            };
            self.assign_role(m, s, bo_line, codec, roles)?;
            let name = self
                .sig_attrs
                .get(&(m.id, s.name.as_str(), ATTR_SIG_LONG))
                .and_then(|v| attr_string(v))
                .unwrap_or_else(|| s.name.clone());
            signals.push(Signal {
                name,
                short_name: s.name.clone(),
                codec,
                mux: MuxRole::Plain,
                unit: s.unit.clone(),
                comment: self
                    .sig_comments
                    .get(&(m.id, s.name.as_str()))
                    .map(|c| c.to_string()),
                receivers: s.receivers.iter().map(|r| self.node_name(r)).collect(),
            });
            compiled.push(s);
        }
        let entries = self.ext_mux.get(&m.id).map(Vec::as_slice).unwrap_or(&[]);
        if let Err(why) = assign_mux(&compiled, entries, &mut signals) {
            problem.get_or_insert((bo_line, why));
        }
        Ok(signals)
    }

    /// A signal's layout: bits, byte order, and value type (SIG_VALTYPE_ over the sign).
    fn codec(&self, m: &can_dbc::Message, s: &can_dbc::Signal) -> Result<SignalCodec, LayoutError> {
        let kind = match self.value_types.get(&(m.id, s.name.as_str())) {
            Some(SignalExtendedValueType::IEEEfloat32Bit) => ValueKind::Float32,
            Some(SignalExtendedValueType::IEEEdouble64bit) => ValueKind::Float64,
            _ => match s.value_type {
                can_dbc::ValueType::Signed => ValueKind::Signed,
                can_dbc::ValueType::Unsigned => ValueKind::Unsigned,
            },
        };
        let order = match s.byte_order {
            can_dbc::ByteOrder::LittleEndian => ByteOrder::Intel,
            can_dbc::ByteOrder::BigEndian => ByteOrder::Motorola,
        };
        SignalCodec::new(
            s.start_bit,
            s.size,
            order,
            kind,
            s.factor,
            s.offset,
            numeric(s.min),
            numeric(s.max),
        )
    }

    /// The signal's AbsE2eRole, if any, into its slot of `roles`: a wrong width, an unknown
    /// role or a role given twice in one message is an error.
    fn assign_role(
        &self,
        m: &can_dbc::Message,
        s: &can_dbc::Signal,
        bo_line: Option<usize>,
        codec: SignalCodec,
        roles: &mut Roles,
    ) -> Result<(), DbcError> {
        let Some(v) = self.sig_attrs.get(&(m.id, s.name.as_str(), ATTR_ROLE)) else {
            return Ok(());
        };
        let by_index = |i: usize| self.role_names.get(i).cloned().unwrap_or_default();
        let role = match v {
            AttributeValue::String(s) => s.clone(),
            AttributeValue::Uint(i) => by_index(*i as usize),
            AttributeValue::Int(i) => by_index(*i as usize),
            AttributeValue::Double(_) => String::new(),
        };
        let slot = match role.as_str() {
            "None" => None,
            "AliveCounter" => Some(&mut roles.counter),
            "Crc8SaeJ1850" => {
                if codec.len() != 8 {
                    return Err(self.invalid(
                        self.sig_line(bo_line, s),
                        format!(
                            "signal {}.{}: a Crc8SaeJ1850 field must be 8 bits",
                            m.name, s.name
                        ),
                    ));
                }
                Some(&mut roles.crc)
            }
            "SecOcFreshness" => Some(&mut roles.freshness),
            "SecOcMac" => {
                if !(24..=64).contains(&codec.len()) {
                    return Err(self.invalid(
                        self.sig_line(bo_line, s),
                        format!(
                            "signal {}.{}: a SecOcMac field must be 24 to 64 bits, not {}",
                            m.name,
                            s.name,
                            codec.len()
                        ),
                    ));
                }
                Some(&mut roles.mac)
            }
            _ => {
                return Err(self.invalid(
                    line_of_token(self.text, ATTR_ROLE),
                    format!(
                        "signal {}.{}: unknown {ATTR_ROLE} value {v:?}",
                        m.name, s.name
                    ),
                ))
            }
        };
        if let Some(slot) = slot {
            if slot.replace(codec).is_some() {
                return Err(self.invalid(
                    self.sig_line(bo_line, s),
                    format!("message {}: two signals with {ATTR_ROLE} {role}", m.name),
                ));
            }
        }
        Ok(())
    }

    /// The message's E2E (AbsE2eDataId, counter, CRC) and SecOC specs from its roles; a
    /// missing or out-of-range data id, or half of SecOC, is an error.
    fn protection(
        &self,
        m: &can_dbc::Message,
        bo_line: Option<usize>,
        roles: Roles,
        dbc_id: u32,
    ) -> Result<(Option<E2eSpec>, Option<SecOcSpec>), DbcError> {
        let Roles {
            counter,
            crc,
            freshness,
            mac,
        } = roles;
        let data_id =
            match self.msg_attrs.get(&(m.id, ATTR_DATA_ID)) {
                None => None,
                Some(v) => Some(attr_u64(v).and_then(|x| u8::try_from(x).ok()).ok_or_else(
                    || {
                        self.invalid(
                            line_of_token(self.text, ATTR_DATA_ID),
                            format!("message {}: {ATTR_DATA_ID} {v:?} is not 0..=255", m.name),
                        )
                    },
                )?),
            };
        if crc.is_some() && data_id.is_none() {
            return Err(self.invalid(
                bo_line,
                format!(
                    "message {}: a Crc8SaeJ1850 signal needs an {ATTR_DATA_ID}",
                    m.name
                ),
            ));
        }
        let secoc = self.secoc(m, bo_line, freshness, mac)?;
        let e2e = (data_id.is_some() || counter.is_some() || crc.is_some()).then_some(E2eSpec {
            data_id: data_id.unwrap_or(0),
            counter,
            crc,
            checksum: Checksum::AbsCrc8,
            address: dbc_id,
        });
        Ok((e2e, secoc))
    }

    /// The SecOC spec when the message has both a freshness and a MAC signal (and its
    /// AbsSecOcDataId); one without the other is an error.
    fn secoc(
        &self,
        m: &can_dbc::Message,
        bo_line: Option<usize>,
        freshness: Option<SignalCodec>,
        mac: Option<SignalCodec>,
    ) -> Result<Option<SecOcSpec>, DbcError> {
        Ok(match (freshness, mac) {
            (None, None) => None,
            (Some(freshness), Some(mac)) => {
                let v = self
                    .msg_attrs
                    .get(&(m.id, ATTR_SECOC_DATA_ID))
                    .ok_or_else(|| {
                        self.invalid(
                            bo_line,
                            format!(
                                "message {}: SecOC fields need an {ATTR_SECOC_DATA_ID}",
                                m.name
                            ),
                        )
                    })?;
                let data_id = attr_u64(v)
                    .and_then(|x| u16::try_from(x).ok())
                    .ok_or_else(|| {
                        self.invalid(
                            line_of_token(self.text, ATTR_SECOC_DATA_ID),
                            format!(
                                "message {}: {ATTR_SECOC_DATA_ID} {v:?} is not 0..=65535",
                                m.name
                            ),
                        )
                    })?;
                Some(SecOcSpec {
                    data_id,
                    freshness,
                    mac,
                })
            }
            _ => {
                return Err(self.invalid(
                    bo_line,
                    format!(
                        "message {}: SecOC needs both a SecOcFreshness and a SecOcMac signal",
                        m.name
                    ),
                ))
            }
        })
    }
}

/// The messages that share a key, in file order, each group once (by its
/// first message).
fn groups<K: std::hash::Hash + Eq>(
    messages: &[Message],
    key: impl Fn(&Message) -> K,
) -> Vec<Vec<usize>> {
    let mut by_key: HashMap<K, Vec<usize>> = HashMap::new();
    for (i, m) in messages.iter().enumerate() {
        by_key.entry(key(m)).or_default().push(i);
    }
    let mut shared: Vec<Vec<usize>> = by_key.into_values().filter(|v| v.len() > 1).collect();
    shared.sort_unstable();
    shared
}

/// A warning per name given to several messages and per identifier given
/// to several (`lines`: each message's `BO_` line), on the line of the
/// second.
fn shared_names_and_ids(
    origin: &str,
    messages: &[Message],
    lines: &[Option<usize>],
) -> Vec<DbcWarning> {
    let at = |i: usize, what: String| match lines[i] {
        Some(l) => format!("{what} (line {l})"),
        None => what,
    };
    let warning = |v: &[usize], message: String| DbcWarning {
        file: origin.to_string(),
        line: lines[v[1]],
        message,
    };
    let names = groups(messages, |m| m.name.clone()).into_iter().map(|v| {
        let ids: Vec<String> = v.iter().map(|&i| at(i, messages[i].id_text())).collect();
        warning(
            &v,
            format!(
                "{} messages are named {}: {}; absd tells them apart by identifier \
                 (a config names one by it, e.g. message = \"{}\")",
                v.len(),
                messages[v[0]].name,
                ids.join(", "),
                messages[v[0]].id_text()
            ),
        )
    });
    let ids = groups(messages, |m| (m.id, m.extended))
        .into_iter()
        .map(|v| {
            let names: Vec<String> = v.iter().map(|&i| at(i, messages[i].name.clone())).collect();
            let last = &messages[v[v.len() - 1]];
            warning(
                &v,
                format!(
                    "{} messages have the identifier {}: {}; absd decodes its frames as {}, \
                 the last (as cantools does)",
                    v.len(),
                    last.id_text(),
                    names.join(", "),
                    last.name
                ),
            )
        });
    names.chain(ids).collect()
}

/// The DBC's name as opendbc uses it to pick a checksum family: the file
/// name without directory and `.dbc`.
fn dbc_name(origin: &str) -> &str {
    let base = origin.rsplit(['/', '\\']).next().unwrap_or(origin);
    base.strip_suffix(".dbc")
        .or_else(|| base.strip_suffix(".DBC"))
        .unwrap_or(base)
}

/// The `SG_MUL_VAL_` lines under one switch: (signal, its value ranges).
type SwitchEntries<'a> = Vec<(&'a str, &'a [can_dbc::ExtendedMultiplexMapping])>;
/// A signal's switch (an index; `None` when the named switch does not exist)
/// and the value ranges that select it.
type Parent = (Option<usize>, Vec<(u64, u64)>);

/// Gives every signal its multiplexing role, as cantools builds its
/// decoding tree (see the module docs of `dbc`). `ast` and `signals` are
/// parallel. An error makes the message undecodable (its reason).
fn assign_mux(
    ast: &[&can_dbc::Signal],
    entries: &[&can_dbc::ExtendedMultiplex],
    signals: &mut [Signal],
) -> Result<(), String> {
    use MultiplexIndicator as MI;
    let index = |name: &str| ast.iter().position(|s| s.name == name);
    let marked_switch = |s: &can_dbc::Signal| {
        matches!(
            s.multiplexer_indicator,
            MI::Multiplexor | MI::MultiplexorAndMultiplexedSignal(_)
        )
    };
    let switches: Vec<usize> = (0..ast.len()).filter(|&i| marked_switch(ast[i])).collect();
    // SG_MUL_VAL_ by switch, then by signal; a later line for the same pair
    // replaces the earlier one, and a signal listed under several switches
    // belongs to the last switch (in order of first mention), as in cantools.
    let mut by_switch: Vec<(&str, SwitchEntries)> = Vec::new();
    for e in entries {
        let sw = e.multiplexor_signal_name.as_str();
        let pos = match by_switch.iter().position(|(n, _)| *n == sw) {
            Some(p) => p,
            None => {
                by_switch.push((sw, Vec::new()));
                by_switch.len() - 1
            }
        };
        let list = &mut by_switch[pos].1;
        match list.iter_mut().find(|(n, _)| *n == e.signal_name) {
            Some(x) => x.1 = &e.mappings,
            None => list.push((e.signal_name.as_str(), &e.mappings)),
        }
    }
    let mut switch_of: HashMap<&str, &str> = HashMap::new();
    for (sw, list) in &by_switch {
        for (n, _) in list {
            switch_of.insert(n, sw);
        }
    }
    let ranges_of = |sw: &str, sig: &str| -> Vec<(u64, u64)> {
        by_switch
            .iter()
            .find(|(n, _)| *n == sw)
            .and_then(|(_, l)| l.iter().find(|(n, _)| *n == sig))
            .map(|(_, r)| r.iter().map(|m| (m.min_value, m.max_value)).collect())
            .unwrap_or_default()
    };

    // Parent (switch index, value ranges) per signal; None = always present.
    let mut parent: Vec<Option<Parent>> = vec![None; ast.len()];
    if switches.len() == 1 {
        let root = switches[0];
        let root_name = ast[root].name.as_str();
        for (i, s) in ast.iter().enumerate() {
            if i == root {
                continue;
            }
            let n = match s.multiplexer_indicator {
                MI::MultiplexedSignal(n) | MI::MultiplexorAndMultiplexedSignal(n) => n,
                _ => continue,
            };
            let mut r = vec![(n, n)];
            r.extend(ranges_of(root_name, &s.name));
            parent[i] = Some((Some(root), r));
        }
    } else {
        for (i, s) in ast.iter().enumerate() {
            // Any marked signal (M, mN, mNM) takes its switch from SG_MUL_VAL_
            // (a nested switch is often written plain `M`); an mN signal that
            // no line assigns is always present (cantools' reading: the DBC
            // gives it no switch).
            if s.multiplexer_indicator == MI::Plain {
                continue;
            }
            if let Some(sw) = switch_of.get(s.name.as_str()) {
                parent[i] = Some((index(sw), ranges_of(sw, &s.name)));
            }
        }
        if switches.is_empty()
            && entries.is_empty()
            && ast
                .iter()
                .any(|s| matches!(s.multiplexer_indicator, MI::MultiplexedSignal(_)))
        {
            return Err("multiplexed signals without a multiplexor".into());
        }
    }
    // Which signals select others.
    let mut is_switch: Vec<bool> = ast.iter().map(|s| marked_switch(s)).collect();
    for p in parent.iter().flatten() {
        if let (Some(sw), false) = (p.0, p.1.is_empty()) {
            is_switch[sw] = true;
        }
    }
    // Reachability: walk each chain; a chain that loops or names an unknown
    // switch never reaches an always-present signal.
    let reachable = |start: usize| -> bool {
        let mut i = start;
        for _ in 0..=ast.len() {
            match &parent[i] {
                None => return true,
                Some((None, _)) => return false,
                Some((Some(_), r)) if r.is_empty() => return false,
                Some((Some(sw), _)) => i = *sw,
            }
        }
        false
    };
    let ok: Vec<bool> = (0..ast.len()).map(reachable).collect();
    for (i, sig) in signals.iter_mut().enumerate() {
        sig.mux = match &parent[i] {
            None if is_switch[i] => MuxRole::Multiplexor,
            None => MuxRole::Plain,
            Some(_) if !ok[i] => MuxRole::Unreachable,
            Some((Some(sw), ranges)) => {
                let mut r = ranges.clone();
                r.sort_unstable();
                r.dedup();
                MuxRole::Multiplexed {
                    switch: *sw,
                    values: r.into_boxed_slice(),
                    is_switch: is_switch[i],
                }
            }
            Some((None, _)) => MuxRole::Unreachable,
        };
    }
    Ok(())
}

/// Runs the parser, turning its errors into located [`DbcError`]s.
fn parse_ast(text: &str, origin: &str) -> Result<can_dbc::Dbc, DbcError> {
    can_dbc::Dbc::try_from(text).map_err(|e| match e {
        can_dbc::DbcError::Pest(p) => {
            let (line, column) = match p.line_col {
                pest::error::LineColLocation::Pos(lc) => lc,
                pest::error::LineColLocation::Span(lc, _) => lc,
            };
            DbcError::Syntax {
                file: origin.to_string(),
                line,
                column,
                message: p.variant.message().into_owned(),
            }
        }
        other => {
            // The AST builder's errors carry the offending token, not its
            // position: find the first line that contains it.
            let token = match &other {
                can_dbc::DbcError::InvalidFloat(s)
                | can_dbc::DbcError::InvalidInt(s)
                | can_dbc::DbcError::InvalidUint(s)
                | can_dbc::DbcError::UnknownMultiplexIndicator(s)
                | can_dbc::DbcError::InvalidNumericValue(s) => s.clone(),
                can_dbc::DbcError::MessageIdOutOfRange(v) => v.to_string(),
                _ => String::new(),
            };
            DbcError::Invalid {
                file: origin.to_string(),
                line: line_of_token(text, &token),
                message: other.to_string(),
            }
        }
    })
}

/// Every `BO_` line, keyed as the AST keys its messages (the name and the
/// identifier as can-dbc stores it, truncated to 16 bits for standard ones),
/// in file order: (1-based line, the identifier number as written).
fn bo_lines_in_text(text: &str) -> HashMap<(&str, MessageId), VecDeque<(usize, u64)>> {
    let mut out: HashMap<(&str, MessageId), VecDeque<(usize, u64)>> = HashMap::new();
    for (i, l) in text.lines().enumerate() {
        let mut t = l.split_whitespace();
        if t.next() != Some("BO_") {
            continue;
        }
        if let (Some(Ok(id)), Some(name)) = (t.next().map(str::parse::<u64>), t.next()) {
            if let Ok(key) = MessageId::try_from(id) {
                out.entry((name.trim_end_matches(':'), key))
                    .or_default()
                    .push_back((i + 1, id));
            }
        }
    }
    out
}

fn numeric(v: NumericValue) -> f64 {
    match v {
        NumericValue::Uint(u) => u as f64,
        NumericValue::Int(i) => i as f64,
        NumericValue::Double(d) => d,
    }
}

fn attr_string(v: &AttributeValue) -> Option<String> {
    match v {
        AttributeValue::String(s) if !s.is_empty() => Some(s.clone()),
        _ => None,
    }
}

fn attr_u64(v: &AttributeValue) -> Option<u64> {
    match v {
        AttributeValue::Uint(u) => Some(*u),
        AttributeValue::Int(i) => u64::try_from(*i).ok(),
        AttributeValue::Double(d) if *d >= 0.0 && d.fract() == 0.0 && *d < 1.8e19 => {
            Some(*d as u64)
        }
        _ => None,
    }
}
