//! `[secoc]` across every message absd reads or sends: all or nothing, the
//! freshness window against each message's freshness field, the key loaded
//! once and a verifier per input slot.

use super::lookup::Ctx;
use crate::config::{Config, ConfigError};
use crate::dbc::{Message, SecOcSpec};
use crate::plan::{SecOcRx, StatusSpec};
use crate::protection::secoc::Authenticator;

/// SecOC: all or nothing. With [secoc] every message absd reads or sends
/// must carry the fields, and each input slot gets the keyed verifier;
/// without it, a DBC that declares them would be read unverified, which is
/// refused too.
pub(super) fn resolve<'a>(
    cx: &mut Ctx<'a>,
    cfg: &Config,
    cm: &'a Message,
    status: Option<(&StatusSpec, &'a Message)>,
) -> Result<Option<Authenticator>, ConfigError> {
    let mut msgs: Vec<(String, &str, Option<SecOcSpec>)> = cx
        .inputs
        .iter()
        .map(|(k, slot)| {
            let m = cx.slot_msgs[*slot];
            (format!("{k}.message"), m.name.as_str(), m.secoc)
        })
        .collect();
    msgs.push(("outputs.command.message".into(), &cm.name, cm.secoc));
    if let Some((st, m)) = status {
        msgs.push(("outputs.status.message".into(), &m.name, st.secoc));
    }
    let Some(sc) = &cfg.secoc else {
        if let Some((key, name, _)) = msgs.iter().find(|m| m.2.is_some()) {
            return Err(cx.err(
                key,
                format!("`{name}` carries SecOC fields in the DBC: configure [secoc] with a key, or use a DBC without them"),
            ));
        }
        return Ok(None);
    };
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
        crate::protection::secoc::KeySource::File(_) => "secoc.key_file",
        crate::protection::secoc::KeySource::Credential(_) => "secoc.key_credential",
    };
    let key =
        crate::protection::secoc::load_key(&src).map_err(|e| cx.err(key_name, e.to_string()))?;
    let auth = Authenticator::new(&key);
    for (slot, m) in cx.slots.iter_mut().zip(&cx.slot_msgs) {
        let spec = m.secoc.expect("checked above");
        slot.secoc = Some(SecOcRx {
            spec,
            auth: auth.clone(),
            window: u64::from(sc.freshness_window),
        });
    }
    Ok(Some(auth))
}
