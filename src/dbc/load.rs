//! From the `can-dbc` AST to compiled [`Message`]s.
//!
//! Why attribute and comment lookups go through hash maps built once: real
//! DBCs have thousands of signals and thousands of attributes, and the AST's
//! linear lookups would make loading quadratic.

use super::error::{line_of_definition, line_of_token};
use super::{
    ByteOrder, Database, DbcError, E2eSpec, Message, MuxRole, SecOcSpec, Signal, SignalCodec,
    ValueKind,
};
use can_dbc::{
    AttributeDefinition, AttributeValue, AttributeValueType, Comment, MessageId,
    MultiplexIndicator, NumericValue, SignalExtendedValueType,
};
use std::collections::HashMap;

const ATTR_CYCLE: &str = "GenMsgCycleTime";
const ATTR_DATA_ID: &str = "AbsE2eDataId";
const ATTR_ROLE: &str = "AbsE2eRole";
const ATTR_SECOC_DATA_ID: &str = "AbsSecOcDataId";
/// Pseudo-message that holds signals not assigned to any frame.
const INDEPENDENT: &str = "VECTOR__INDEPENDENT_SIG_MSG";

pub(super) fn load(text: &str, origin: &str) -> Result<Database, DbcError> {
    let dbc = parse_ast(text, origin)?;
    let invalid = |line: Option<usize>, message: String| DbcError::Invalid {
        file: origin.to_string(),
        line,
        message,
    };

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
    let text_ids = bo_ids_in_text(text);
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
    let cycle_default = dbc.attribute_default(ATTR_CYCLE);

    let mut messages = Vec::with_capacity(dbc.messages.len());
    for m in &dbc.messages {
        if m.name == INDEPENDENT {
            continue;
        }
        let dbc_id = m.id.raw();
        let (id, extended) = match m.id {
            MessageId::Standard(s) => (s as u32, false),
            MessageId::Extended(e) => (e, true),
        };
        let msg_line = || line_of_definition(text, dbc_id, None);
        if m.size > 64 {
            return Err(invalid(
                msg_line(),
                format!("message {}: length {} exceeds 64 bytes", m.name, m.size),
            ));
        }
        let mut signals = Vec::with_capacity(m.signals.len());
        let mut mux_count = 0;
        let mut unsupported = None;
        // can-dbc truncates standard ids to 16 bits: check the number as written.
        let written = text_ids
            .get(m.name.as_str())
            .copied()
            .unwrap_or(dbc_id as u64);
        if !extended && (id > 0x7FF || (written & 0x8000_0000 == 0 && written != id as u64)) {
            // Such a frame cannot exist on the bus. Keep the file usable
            // (other messages may be fine), flag the message.
            unsupported = Some(format!("standard identifier {written:#x} exceeds 11 bits"));
        }
        let mut counter = None;
        let mut crc = None;
        let mut freshness = None;
        let mut mac = None;
        for s in &m.signals {
            let sig_line = || line_of_definition(text, dbc_id, Some(&s.name));
            let kind = match value_types.get(&(m.id, s.name.as_str())) {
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
            let codec = SignalCodec::new(
                s.start_bit,
                s.size,
                order,
                kind,
                s.factor,
                s.offset,
                numeric(s.min),
                numeric(s.max),
            )
            .map_err(|e| invalid(sig_line(), format!("signal {}.{}: {e}", m.name, s.name)))?;
            let mux = match s.multiplexer_indicator {
                MultiplexIndicator::Plain => MuxRole::Plain,
                MultiplexIndicator::Multiplexor => {
                    mux_count += 1;
                    MuxRole::Multiplexor
                }
                MultiplexIndicator::MultiplexedSignal(v) => MuxRole::Multiplexed(v),
                MultiplexIndicator::MultiplexorAndMultiplexedSignal(v) => {
                    unsupported.get_or_insert_with(|| {
                        format!("extended multiplexing ({} is m{v}M)", s.name)
                    });
                    MuxRole::Multiplexed(v)
                }
            };
            match sig_attrs.get(&(m.id, s.name.as_str(), ATTR_ROLE)) {
                None => {}
                Some(v) => {
                    let role = match v {
                        AttributeValue::String(s) => s.clone(),
                        AttributeValue::Uint(i) => {
                            role_names.get(*i as usize).cloned().unwrap_or_default()
                        }
                        AttributeValue::Int(i) => {
                            role_names.get(*i as usize).cloned().unwrap_or_default()
                        }
                        AttributeValue::Double(_) => String::new(),
                    };
                    let slot = match role.as_str() {
                        "None" => None,
                        "AliveCounter" => Some(&mut counter),
                        "Crc8SaeJ1850" => {
                            if codec.len() != 8 {
                                return Err(invalid(
                                    sig_line(),
                                    format!(
                                        "signal {}.{}: a Crc8SaeJ1850 field must be 8 bits",
                                        m.name, s.name
                                    ),
                                ));
                            }
                            Some(&mut crc)
                        }
                        "SecOcFreshness" => Some(&mut freshness),
                        "SecOcMac" => {
                            if !(24..=64).contains(&codec.len()) {
                                return Err(invalid(
                                    sig_line(),
                                    format!(
                                        "signal {}.{}: a SecOcMac field must be 24 to 64 bits, not {}",
                                        m.name, s.name, codec.len()
                                    ),
                                ));
                            }
                            Some(&mut mac)
                        }
                        _ => {
                            return Err(invalid(
                                line_of_token(text, ATTR_ROLE),
                                format!(
                                    "signal {}.{}: unknown {ATTR_ROLE} value {v:?}",
                                    m.name, s.name
                                ),
                            ))
                        }
                    };
                    if let Some(slot) = slot {
                        if slot.replace(codec).is_some() {
                            return Err(invalid(
                                sig_line(),
                                format!("message {}: two signals with {ATTR_ROLE} {role}", m.name),
                            ));
                        }
                    }
                }
            }
            signals.push(Signal {
                name: s.name.clone(),
                codec,
                mux,
                unit: s.unit.clone(),
                comment: sig_comments
                    .get(&(m.id, s.name.as_str()))
                    .map(|c| c.to_string()),
                receivers: s.receivers.clone(),
            });
        }
        let entries = ext_mux.get(&m.id).map(Vec::as_slice).unwrap_or(&[]);
        if mux_count == 0 {
            // A switch written as a lone `m` parses as a plain signal; the
            // SG_MUL_VAL_ lines still name it as the multiplexor (vw_pq.dbc).
            if let Some(first) = entries.first() {
                let name = &first.multiplexor_signal_name;
                if entries.iter().all(|e| &e.multiplexor_signal_name == name) {
                    if let Some(sw) = signals
                        .iter_mut()
                        .find(|s| &s.name == name && s.mux == MuxRole::Plain)
                    {
                        sw.mux = MuxRole::Multiplexor;
                        mux_count = 1;
                    }
                }
            }
        }
        let has_multiplexed = signals
            .iter()
            .any(|s| matches!(s.mux, MuxRole::Multiplexed(_)));
        if mux_count > 1 {
            unsupported.get_or_insert_with(|| format!("{mux_count} multiplexor switches"));
        } else if mux_count == 0 && has_multiplexed {
            unsupported
                .get_or_insert_with(|| "multiplexed signals without a multiplexor".to_string());
        }
        let mux = signals.iter().position(|s| s.mux == MuxRole::Multiplexor);
        // SG_MUL_VAL_ that only restates plain multiplexing (the one switch,
        // single values equal to the mN of each signal) is fine.
        let switch = mux.map(|i| signals[i].name.as_str());
        let plain = entries.iter().all(|e| {
            let role = signals
                .iter()
                .find(|s| s.name == e.signal_name)
                .map(|s| s.mux);
            match (role, switch) {
                (Some(MuxRole::Multiplexed(v)), Some(sw)) => {
                    sw == e.multiplexor_signal_name
                        && e.mappings.len() == 1
                        && e.mappings[0].min_value == v
                        && e.mappings[0].max_value == v
                }
                _ => false,
            }
        });
        if !plain {
            unsupported.get_or_insert_with(|| "extended multiplexing (SG_MUL_VAL_)".to_string());
        }
        let mux = if unsupported.is_none() { mux } else { None };

        let data_id =
            match msg_attrs.get(&(m.id, ATTR_DATA_ID)) {
                None => None,
                Some(v) => Some(attr_u64(v).and_then(|x| u8::try_from(x).ok()).ok_or_else(
                    || {
                        invalid(
                            line_of_token(text, ATTR_DATA_ID),
                            format!("message {}: {ATTR_DATA_ID} {v:?} is not 0..=255", m.name),
                        )
                    },
                )?),
            };
        if crc.is_some() && data_id.is_none() {
            return Err(invalid(
                msg_line(),
                format!(
                    "message {}: a Crc8SaeJ1850 signal needs an {ATTR_DATA_ID}",
                    m.name
                ),
            ));
        }
        let secoc = match (freshness, mac) {
            (None, None) => None,
            (Some(freshness), Some(mac)) => {
                let v = msg_attrs.get(&(m.id, ATTR_SECOC_DATA_ID)).ok_or_else(|| {
                    invalid(
                        msg_line(),
                        format!(
                            "message {}: SecOC fields need an {ATTR_SECOC_DATA_ID}",
                            m.name
                        ),
                    )
                })?;
                let data_id = attr_u64(v)
                    .and_then(|x| u16::try_from(x).ok())
                    .ok_or_else(|| {
                        invalid(
                            line_of_token(text, ATTR_SECOC_DATA_ID),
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
                return Err(invalid(
                    msg_line(),
                    format!(
                        "message {}: SecOC needs both a SecOcFreshness and a SecOcMac signal",
                        m.name
                    ),
                ))
            }
        };
        let e2e = (data_id.is_some() || counter.is_some() || crc.is_some()).then_some(E2eSpec {
            data_id: data_id.unwrap_or(0),
            counter,
            crc,
        });

        let cycle_time_ms = msg_attrs
            .get(&(m.id, ATTR_CYCLE))
            .copied()
            .or(cycle_default)
            .and_then(attr_u64)
            .and_then(|c| u32::try_from(c).ok())
            .filter(|&c| c > 0);
        let mut senders: Vec<String> = m.transmitter.iter().cloned().collect();
        for t in tx.get(&m.id).into_iter().flatten() {
            if !senders.contains(t) {
                senders.push(t.clone());
            }
        }
        messages.push(Message {
            name: m.name.clone(),
            id,
            extended,
            size: m.size as usize,
            cycle_time_ms,
            signals,
            e2e,
            secoc,
            senders,
            comment: msg_comments.get(&m.id).map(|c| c.to_string()),
            unsupported,
            mux,
        });
    }
    let nodes = dbc.nodes.iter().map(|n| n.0.clone()).collect();
    Ok(Database::from_parts(origin, messages, nodes, db_comment))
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

/// The identifier number written after `BO_` for each message name (the
/// AST may have truncated it).
fn bo_ids_in_text(text: &str) -> HashMap<&str, u64> {
    let mut out = HashMap::new();
    for l in text.lines() {
        let mut t = l.split_whitespace();
        if t.next() != Some("BO_") {
            continue;
        }
        if let (Some(Ok(id)), Some(name)) = (t.next().map(str::parse::<u64>), t.next()) {
            out.insert(name.trim_end_matches(':'), id);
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
