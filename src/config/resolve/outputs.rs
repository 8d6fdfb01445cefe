//! The output sections: `outputs.command` (one pressure signal per wheel
//! that reaches the driver's highest pressure, optional ABS flags) and
//! `outputs.status` (the page multiplexor and the status signals the DBC
//! has), and the rule that absd never reads a message it sends.

use super::lookup::{is_unit, label, Ctx};
use crate::config::{Config, ConfigError, StatusOutput, WHEEL_NAMES};
use crate::dbc::Message;
use crate::plan::{CommandSpec, StatusSpec};

/// absd never reads what it sends: an input on the command or status
/// message would be fed back from absd's own frames (or, the kernel filter
/// not passing own frames, never arrive at all).
pub(super) fn check_not_sent<'a>(
    cx: &mut Ctx<'a>,
    cfg: &Config,
    cm: &'a Message,
) -> Result<(), ConfigError> {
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
    Ok(())
}

/// `outputs.command`: a pressure signal in bar per wheel that reaches the
/// driver's highest pressure, and the optional ABS flags.
pub(super) fn command<'a>(
    cx: &mut Ctx<'a>,
    cfg: &Config,
    cm: &'a Message,
) -> Result<CommandSpec, ConfigError> {
    let c = &cfg.outputs.command;
    let sup = &cfg.supervisor;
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
    Ok(CommandSpec {
        id: cm.id,
        extended: cm.extended,
        size: cm.size,
        fd: cm.size > 8,
        e2e: cm.e2e,
        secoc: cm.secoc,
        pressure,
        abs_flag,
    })
}

/// `outputs.status`: the page multiplexor and whichever of dbc/abs.dbc's
/// status signals the message has, with the message itself.
pub(super) fn status<'a>(
    cx: &mut Ctx<'a>,
    st: &StatusOutput,
) -> Result<(StatusSpec, &'a Message), ConfigError> {
    let m = cx.message("outputs.status.message", &st.message)?;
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
    let spec = StatusSpec {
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
    };
    Ok((spec, m))
}
