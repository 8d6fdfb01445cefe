//! Daemon configuration: a TOML file read with the `config` crate, every key
//! overridable from the environment as `ABSD__SECTION__KEY`. This module is
//! the schema, its loading and its validation; [`resolve`] compiles a valid
//! configuration against the DBC into the [`crate::plan`] the loop runs.
//!
//! One file a concept:
//! - `schema`: the typed sections and their defaults. Typed structs with
//!   `deny_unknown_fields` everywhere: a misspelt key is an error at start-up,
//!   never a silently ignored safety setting.
//! - `load`: file + environment → [`Config`]. Environment values arrive as
//!   strings. They are parsed (`try_parsing`) into bool / integer / float
//!   before deserialisation, because the `[controller]` table is an
//!   internally tagged enum, which serde buffers, and buffered content no
//!   longer converts "0.001" to f64 by itself. Keys that are lists
//!   (`realtime.cpu_affinity`) take comma-separated values.
//! - `validate`: [`Config::validate`] checks values that need no DBC (the
//!   bounds table of every numeric key, periods, controller gains).
//! - `resolve`: checks the mapping against the DBC (named messages and
//!   signals exist, payload lengths, units) and compiles it, one resolver a
//!   section. Both steps report the offending key and the reason.

mod load;
pub mod resolve;
mod schema;
mod validate;

pub use load::{load, parse, EnvSource, Loaded};
pub use resolve::{resolve, Resolved};
pub use schema::*;
pub use validate::{
    check_iface, CYCLE_MS_MAX, CYCLE_MS_MIN, HANDBACK_MAX_MS, SCALE_MAX, SCALE_MIN,
};

/// Default configuration path.
pub const DEFAULT_PATH: &str = "/etc/absd/absd.toml";

/// A configuration error, naming the key (dotted path) where known.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file or environment could not be read or deserialised.
    #[error("{origin}: {message}")]
    Load { origin: String, message: String },
    /// A value is invalid.
    #[error("{origin}: key `{key}`: {reason}")]
    Invalid {
        origin: String,
        key: String,
        reason: String,
    },
    /// A DBC named by `dbc.path` or `dbc.extra` could not be loaded; `key`
    /// names which (`dbc.path`, `dbc.extra[1]`, ...).
    #[error("{origin}: key `{key}`: {message}")]
    Dbc {
        origin: String,
        key: String,
        message: String,
    },
}
