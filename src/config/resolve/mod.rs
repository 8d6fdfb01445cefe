//! Compiles a [`Config`] against the DBC into the [`crate::plan`] the
//! receive thread and the control loop run: message slots, signal codecs,
//! unit conversions, timeouts in nanoseconds. Everything is checked here,
//! once, so that nothing on the 1 kHz path can meet a missing signal or a bad
//! length.
//!
//! [`resolve_with`] runs one resolver a section, in the order their errors
//! are reported: `inputs` (the input messages and signals, what they are
//! used for, the trigger), `outputs` (command and status) and `secoc` (over
//! all of them); `lookup` finds what a key names in the DBC.

mod inputs;
mod lookup;
mod outputs;
mod secoc;

pub use lookup::MessageRef;

use super::{Config, ConfigError, Loaded};
use crate::dbc::Database;
use crate::plan::{InputRef, Plan};
use lookup::Ctx;

/// The configuration compiled against the DBC: the plan the loop runs,
/// beside the configuration it came from.
#[derive(Clone, Debug)]
pub struct Resolved {
    pub config: Config,
    pub plan: Plan,
    /// Things the operator should know that are not errors (a short name
    /// used where the DBC has a long one, an integrity check switched off).
    pub notes: Vec<String>,
}

/// Whether a wheel's speed is held between its frames: timer mode and a
/// message cycle of at least 2 loop periods (a 50-100 Hz car).
fn held(cfg: &Config, wheel: &InputRef) -> bool {
    cfg.loop_.trigger != super::Trigger::Frame
        && wheel.cycle_ns as f64 >= 2.0 * cfg.loop_.period_ms * 1e6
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
///
/// Section by section, in the order their errors are reported: the inputs
/// (wheel speeds, then the others), what they are used for, the wheels'
/// timeouts, the checksum keys, the trigger and rate clock, the outputs,
/// and SecOC over all of them.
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
    let wheel_slots = inputs::wheel_speeds(&mut cx, cfg)?;
    let others = inputs::others(&mut cx, cfg)?;
    inputs::check_uses(&cx, cfg, &others)?;
    let wheels = inputs::wheel_refs(&mut cx, cfg, wheel_slots)?;
    inputs::check_checksum_keys(&cx, cfg)?;
    let trigger_slot = inputs::trigger(&mut cx, cfg, &wheels)?;
    let cm = cx.message("outputs.command.message", &cfg.outputs.command.message)?;
    outputs::check_not_sent(&mut cx, cfg, cm)?;
    let command = outputs::command(&mut cx, cfg, cm)?;
    let (status, status_msg) = match &cfg.outputs.status {
        None => (None, None),
        Some(st) => {
            let (spec, m) = outputs::status(&mut cx, st)?;
            (Some(spec), Some(m))
        }
    };
    let secoc = secoc::resolve(&mut cx, cfg, cm, status.as_ref().zip(status_msg))?;
    let held_on_repeat = cfg.inputs.wheel_speed.as_array().map(|w| w.held_on_repeat);
    let plan = Plan {
        secoc,
        slots: cx.slots,
        wheel_held: wheels.map(|w| held(cfg, &w)),
        wheel_held_on_repeat: held_on_repeat,
        wheels,
        reference_speed: others.reference_speed,
        ax: others.ax,
        yaw_rate: others.yaw_rate,
        driver_pressure: others.driver_pressure,
        pedal: others.pedal,
        trigger_slot,
        command,
        status,
        period_ns: (cfg.loop_.period_ms * 1e6).round() as u64,
    };
    check_uds_ids(cfg, &plan, origin)?;
    Ok(Resolved {
        config: cfg.clone(),
        plan,
        notes: cx.notes,
    })
}

/// `[uds]`: its identifiers are none of the frames absd reads or sends (a
/// tester's request would be taken for an input, or absd's own frames for a
/// request).
fn check_uds_ids(cfg: &Config, plan: &Plan, origin: &str) -> Result<(), ConfigError> {
    let Some(ids) = cfg.uds.ids() else {
        return Ok(());
    };
    let used: Vec<(u32, bool)> = plan
        .filters()
        .into_iter()
        .chain([(plan.command.id, plan.command.extended)])
        .chain(plan.status.as_ref().map(|s| (s.id, s.extended)))
        .collect();
    for (key, id) in [
        ("uds.physical_request_id", ids.physical),
        ("uds.functional_request_id", ids.functional),
        ("uds.response_id", ids.response),
    ] {
        if used.contains(&(id, ids.extended)) {
            return Err(ConfigError::Invalid {
                origin: origin.into(),
                key: key.into(),
                reason: format!(
                    "0x{id:X} is the identifier of a frame absd already reads or sends (an input, the command or the status message)"
                ),
            });
        }
    }
    Ok(())
}
