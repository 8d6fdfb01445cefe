//! Reading a configuration: TOML text plus `ABSD__SECTION__KEY` overrides
//! from the environment, deserialised into [`Config`] and validated, with
//! error messages of absd's own (the key up front; never the file's text).

use super::{Config, ConfigError, WHEEL_NAMES};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// A loaded configuration and where it came from.
#[derive(Clone, Debug)]
pub struct Loaded {
    pub config: Config,
    /// The file it was read from (for messages).
    pub origin: String,
    /// `dbc.path` then `dbc.extra`, resolved against the file's directory.
    pub dbc_paths: Vec<PathBuf>,
}

/// Where environment overrides come from: the process environment, or an
/// explicit map (tests; avoids racing on the process-wide environment).
pub enum EnvSource {
    Process,
    Map(HashMap<String, String>),
    None,
}

/// Reads `path`, applies `ABSD__SECTION__KEY` overrides and validates the values.
pub fn load(path: &Path, env: EnvSource) -> Result<Loaded, ConfigError> {
    let origin = path.display().to_string();
    let text =
        crate::files::read_regular_text(path, crate::files::CONFIG_MAX_BYTES).map_err(|e| {
            ConfigError::Load {
                origin: origin.clone(),
                message: e.to_string(),
            }
        })?;
    let config = parse(&text, &origin, env)?;
    let dir = path.parent().unwrap_or(Path::new("."));
    // Relative DBC paths: beside the config file first, else the working
    // directory (so a copy of a config in /tmp still finds the repo's DBC
    // when run from the repo root). Absolute paths are used as they are.
    let locate = |p: &PathBuf| {
        let beside = dir.join(p);
        if p.is_relative() && !beside.exists() && p.exists() {
            p.clone()
        } else {
            beside
        }
    };
    let dbc_paths = std::iter::once(&config.dbc.path)
        .chain(&config.dbc.extra)
        .map(locate)
        .collect();
    Ok(Loaded {
        config,
        origin,
        dbc_paths,
    })
}

/// Parses TOML text plus environment overrides into a validated [`Config`].
pub fn parse(text: &str, origin: &str, env: EnvSource) -> Result<Config, ConfigError> {
    // Syntax first, with a message of our own: the TOML parser's quotes the
    // offending line, and a config that is a symlink to another file (or any
    // file given as --config) must not have that file's contents echoed.
    if let Err(e) = text.parse::<toml::Table>() {
        let at = e.span().map_or(String::new(), |sp| {
            let before = &text[..sp.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
            format!("line {line}, column {col}: ")
        });
        return Err(ConfigError::Load {
            origin: origin.to_string(),
            message: format!("not valid TOML: {at}{}", e.message().trim()),
        });
    }
    let mut b = config::Config::builder()
        .add_source(config::File::from_str(text, config::FileFormat::Toml));
    let envsrc = config::Environment::with_prefix("ABSD")
        .separator("__")
        .try_parsing(true)
        .list_separator(",")
        .with_list_parse_key("realtime.cpu_affinity")
        .with_list_parse_key("dbc.extra");
    match env {
        EnvSource::Process => b = b.add_source(envsrc),
        EnvSource::Map(m) => b = b.add_source(envsrc.source(Some(m.into_iter().collect()))),
        EnvSource::None => {}
    }
    let load_err = |e: config::ConfigError| ConfigError::Load {
        origin: origin.to_string(),
        message: describe(&e),
    };
    let raw = b.build().map_err(load_err)?;
    let ignored = raw
        .get_table("controller")
        .ok()
        .and_then(|t| {
            let kind = t.get("kind")?.clone().into_string().ok()?;
            Some(crate::control::ControllerConfig::foreign_keys(
                &kind,
                t.keys().map(String::as_str),
            ))
        })
        .unwrap_or_default();
    let mut config: Config = raw.clone().try_deserialize().map_err(|e| {
        // serde buffers the internally tagged `[controller]` table, so its
        // errors lose the field: find it by trying the keys one at a time.
        match controller_key(&raw, &e) {
            Some(key) => ConfigError::Load {
                origin: origin.to_string(),
                message: format!("key `{key}`: {}", strip_key(&describe(&e))),
            },
            None => load_err(e),
        }
    })?;
    config.validate(origin)?;
    if !ignored.is_empty() {
        config.warnings.push(format!(
            "{origin}: [controller] keys of other kinds ignored for kind = \"{}\": {}",
            config.controller.kind(),
            ignored.join(", ")
        ));
    }
    let aware = matches!(&config.controller,
        crate::control::ControllerConfig::TwoTimeScale(t) if t.actuator_aware);
    let modelled: Vec<&str> = config
        .wheels
        .as_array()
        .iter()
        .zip(WHEEL_NAMES)
        .filter(|(w, _)| w.actuator.is_some())
        .map(|(_, n)| n)
        .collect();
    if !aware && !modelled.is_empty() {
        config.warnings.push(format!(
            "{origin}: [wheels.{{{}}}.actuator] is not used: the controller is not actuator-aware \
             (kind = \"two-time-scale\" with actuator_aware = true uses it)",
            modelled.join(",")
        ));
    }
    Ok(config)
}

/// The `controller.KEY` whose value alone reproduces a type error `e` that
/// the config crate attributed to `controller` as a whole.
fn controller_key(raw: &config::Config, e: &config::ConfigError) -> Option<String> {
    let text = e.to_string();
    if !text.contains("controller") || text.contains("controller.") {
        return None;
    }
    let table = raw.get_table("controller").ok()?;
    let kind = table.get("kind")?.clone();
    let mut keys: Vec<&String> = table.keys().filter(|k| *k != "kind").collect();
    keys.sort();
    keys.into_iter().find_map(|k| {
        let mut m = config::Map::new();
        m.insert("kind".to_string(), kind.clone());
        m.insert(k.clone(), table[k].clone());
        let one = config::Config::builder()
            .set_override(
                "controller",
                config::Value::new(None, config::ValueKind::Table(m)),
            )
            .ok()?
            .build()
            .ok()?;
        match one.get::<crate::control::ControllerConfig>("controller") {
            Err(e) if !e.to_string().contains("missing field") => Some(format!("controller.{k}")),
            _ => None,
        }
    })
}

/// The message without a leading "key `...`: ".
fn strip_key(m: &str) -> &str {
    match m.strip_prefix("key `") {
        Some(rest) => rest.split_once("`: ").map_or(m, |(_, tail)| tail),
        None => m,
    }
}

/// The config crate's messages, with the key up front where it has one.
fn describe(e: &config::ConfigError) -> String {
    match e {
        config::ConfigError::Type { key: Some(k), .. } => format!("key `{k}`: {e}"),
        config::ConfigError::At {
            key: Some(k),
            error,
            ..
        } => {
            format!("key `{k}`: {}", describe(error))
        }
        other => other.to_string(),
    }
}
