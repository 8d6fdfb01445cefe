//! Daemon configuration: a TOML file read with the `config` crate, every key
//! overridable from the environment as `ABSD__SECTION__KEY`.
//!
//! Design decisions:
//! - Typed structs with `deny_unknown_fields` everywhere: a misspelt key is an
//!   error at start-up, never a silently ignored safety setting.
//! - Environment values arrive as strings. They are parsed (`try_parsing`) into
//!   bool / integer / float before deserialisation, because the `[controller]`
//!   table is an internally tagged enum, which serde buffers, and buffered
//!   content no longer converts "0.001" to f64 by itself. Keys that are lists
//!   (`realtime.cpu_affinity`) take comma-separated values.
//! - Validation happens in two steps: [`Config::validate`] checks values that
//!   need no DBC (ranges, periods, controller gains); [`resolve`] then checks
//!   the mapping against the DBC (named messages and signals exist, payload
//!   lengths, units) and compiles it into the allocation-free form the loop
//!   uses. Both report the offending key and the reason.

pub mod resolve;

use serde::Deserialize;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

pub use resolve::{resolve, Resolved};

/// Default configuration path.
pub const DEFAULT_PATH: &str = "/etc/absd/absd.toml";

/// Longest shutdown hand-back (periods x period): well inside systemd's
/// default stop timeout, so a SIGTERM always ends.
pub const HANDBACK_MAX_MS: f64 = 5000.0;
/// Bounds of the magnitude of an input `scale`.
pub const SCALE_MIN: f64 = 1e-6;
pub const SCALE_MAX: f64 = 1e6;

/// A Linux interface name: 1-15 bytes of letters, digits, `_`, `-`, `.`,
/// not `.` or `..` (the kernel would take "../x" as a path in sysfs lookups
/// and a NUL cuts the name short).
pub fn check_iface(name: &str) -> Result<(), String> {
    let ok = !name.is_empty()
        && name.len() < libc::IFNAMSIZ
        && name != "."
        && name != ".."
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'_' | b'-' | b'.'));
    if ok {
        Ok(())
    } else {
        Err(format!(
            "{name:?} is not an interface name (1-{} bytes of letters, digits, '_', '-', '.')",
            libc::IFNAMSIZ - 1
        ))
    }
}

/// Bounds of a message cycle time (`cycle_ms`, or the DBC's GenMsgCycleTime).
pub const CYCLE_MS_MIN: f64 = 0.05;
pub const CYCLE_MS_MAX: f64 = 10_000.0;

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

/// Four per-wheel values, in the order FL, FR, RL, RR.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wheels<T> {
    pub fl: T,
    pub fr: T,
    pub rl: T,
    pub rr: T,
}

impl<T> Wheels<T> {
    /// The four values as an array, FL, FR, RL, RR.
    pub fn as_array(&self) -> [&T; 4] {
        [&self.fl, &self.fr, &self.rl, &self.rr]
    }
}

/// `[wheels.<w>]`: one wheel's data sheet.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WheelConfig {
    /// Rolling radius r (m).
    pub radius_m: f64,
    /// Wheel inertia J (kg m^2).
    pub inertia_kgm2: f64,
    /// Nominal vertical load Fz (N), for the friction estimate.
    pub normal_load_n: f64,
    /// Brake torque per bar (N m/bar).
    pub torque_per_bar: f64,
    /// The wheel's brake modulator (`[wheels.<w>.actuator]`), in bar/s;
    /// required by `controller.actuator_aware = true`.
    #[serde(default)]
    pub actuator: Option<crate::actuator::PressureActuatorConfig>,
}

impl WheelConfig {
    /// The controller's view of this wheel: the actuator converted to
    /// torque units with this wheel's brake gain.
    pub fn params(&self) -> crate::control::WheelParams {
        crate::control::WheelParams {
            radius_m: self.radius_m,
            inertia_kgm2: self.inertia_kgm2,
            normal_load_n: self.normal_load_n,
            torque_per_bar: self.torque_per_bar,
            actuator: self.actuator.map(|a| a.torque_model(self.torque_per_bar)),
        }
    }
}

/// Wheel names in index order, for messages and keys.
pub const WHEEL_NAMES: [&str; 4] = ["fl", "fr", "rl", "rr"];

/// The whole configuration file.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    pub can: CanConfig,
    pub dbc: DbcConfig,
    pub inputs: InputsConfig,
    pub outputs: OutputsConfig,
    pub wheels: Wheels<WheelConfig>,
    pub controller: crate::control::ControllerConfig,
    /// The reference-speed estimator (`[reference_speed]`; every key optional).
    #[serde(default)]
    pub reference_speed: crate::estimate::RefSpeedConfig,
    #[serde(rename = "loop", default)]
    pub loop_: LoopConfig,
    #[serde(default)]
    pub supervisor: SupervisorConfig,
    #[serde(default)]
    pub realtime: RealtimeConfig,
    #[serde(default)]
    pub telemetry: TelemetryConfig,
    /// Yaw-moment control across the wheels (`[yaw_control]`; every key optional).
    #[serde(default)]
    pub yaw_control: crate::control::CrossWheelConfig,
    /// Whole-vehicle data for the friction estimate's load transfer (optional).
    #[serde(default)]
    pub vehicle: Option<VehicleConfig>,
    /// SecOC-style authentication of every input and output (optional).
    #[serde(default)]
    pub secoc: Option<SecocConfig>,
    /// Things the loader accepted but the operator should know (keys of
    /// another controller kind that were ignored, an actuator model no
    /// controller uses); `absd run` logs them, `absd check-config` prints them.
    #[serde(skip)]
    pub warnings: Vec<String>,
}

/// `[secoc]`: the key of the AES-128-CMAC profile (`e2e::secoc`). With this
/// table every message absd reads or sends must carry SecOC fields in the
/// DBC; without it none may (no message is quietly left unverified).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SecocConfig {
    /// Key file: 32 hex digits or 16 bytes, no permissions for others.
    #[serde(default)]
    pub key_file: Option<PathBuf>,
    /// systemd credential name: the key is `$CREDENTIALS_DIRECTORY/NAME`.
    #[serde(default)]
    pub key_credential: Option<String>,
    /// Largest freshness step accepted, in frames (lost frames in between).
    #[serde(default = "d_fresh_window")]
    pub freshness_window: u32,
}

impl SecocConfig {
    /// Where the key comes from (validated: exactly one of the two keys).
    pub fn source(&self) -> Option<crate::e2e::secoc::KeySource> {
        use crate::e2e::secoc::KeySource;
        match (&self.key_file, &self.key_credential) {
            (Some(p), None) => Some(KeySource::File(p.clone())),
            (None, Some(n)) => Some(KeySource::Credential(n.clone())),
            _ => None,
        }
    }
}

fn d_fresh_window() -> u32 {
    64
}

/// `[vehicle]`: refers the reported friction estimate to the dynamic vertical
/// load. The paper's estimate (eq. 20) divides by the nominal load of
/// `[wheels.*]`; under braking the front wheels carry more and the rear less
/// (m * ax * h / L per axle), so without this the status page reports a
/// front mu too high and a rear mu too low by that ratio. The adaptive
/// reference searches on the same load-referred estimate; the braking law
/// (δ̂, in torque) is unaffected.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleConfig {
    pub mass_kg: f64,
    pub cg_height_m: f64,
    pub wheelbase_m: f64,
    /// Measure the brake gain while braking and convert the law's torques
    /// with it (`estimate::brake_gain`). Absent: on when `[inputs.ax]` is
    /// configured; `true` without `[inputs.ax]` is an error.
    #[serde(default)]
    pub learn_brake_gain: Option<bool>,
}

impl VehicleConfig {
    /// Whether the brake gain is learnt, given whether ax is an input.
    pub fn learns_brake_gain(&self, has_ax: bool) -> bool {
        self.learn_brake_gain.unwrap_or(has_ax)
    }
}

/// `[can]`: the interface.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CanConfig {
    /// Interface name (a string: `iface = 0` is a type error, not "0").
    #[serde(deserialize_with = "string_only")]
    pub iface: String,
    /// Open a CAN FD socket.
    #[serde(default)]
    pub fd: bool,
    /// Retry opening a missing interface (true) or exit with 69 (false).
    #[serde(default = "yes")]
    pub wait_for_interface: bool,
    /// First reopen delay after a failure; doubles up to the maximum.
    #[serde(default = "d_backoff_min")]
    pub reopen_backoff_min_ms: u64,
    /// Largest reopen delay.
    #[serde(default = "d_backoff_max")]
    pub reopen_backoff_max_ms: u64,
    /// Ask the kernel for receive timestamps (SO_TIMESTAMPNS): frames are
    /// judged on when they arrived, not when they were read.
    #[serde(default = "yes")]
    pub kernel_timestamps: bool,
}

/// `[dbc]`: the CAN matrix.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DbcConfig {
    /// DBC file; a relative path is looked up beside the config file, then in
    /// the working directory.
    pub path: PathBuf,
    /// Further DBC files searched for message names after `path` (e.g. the
    /// vehicle's DBC for wheel speeds plus abs.dbc for the brake interface).
    #[serde(default)]
    pub extra: Vec<PathBuf>,
}

/// A signal in a message.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SignalRef {
    /// The message: its DBC name, or its identifier in hex
    /// (`resolve::MessageRef`; required where the DBC gives the name twice).
    pub message: String,
    pub signal: String,
    /// Multiplies the decoded physical value (after unit conversion); a
    /// negative value flips the sign.
    #[serde(default = "one")]
    pub scale: f64,
    /// Cycle time of the message in ms when the DBC gives none.
    #[serde(default)]
    pub cycle_ms: Option<f64>,
}

/// A wheel-speed signal.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WheelSpeedInput {
    /// The message: a name or an identifier, as in [`SignalRef`].
    pub message: String,
    pub signal: String,
    /// Speed unit, used when the DBC leaves the unit blank (or to confirm it).
    #[serde(default)]
    pub unit: Option<String>,
    #[serde(default = "one")]
    pub scale: f64,
    #[serde(default)]
    pub cycle_ms: Option<f64>,
    /// Treat the all-ones raw value as "signal not available".
    #[serde(default = "yes")]
    pub sna_all_ones: bool,
}

/// `[inputs]`: what feeds the controller.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputsConfig {
    pub wheel_speed: Wheels<WheelSpeedInput>,
    /// Ground speed in m/s (optional; without it the wheel-speed estimate is used).
    #[serde(default)]
    pub reference_speed: Option<SignalRef>,
    /// Longitudinal acceleration in m/s^2 (or g), positive forwards (optional).
    #[serde(default)]
    pub ax: Option<SignalRef>,
    /// Yaw rate in rad/s (or deg/s) (optional): `[yaw_control]` lets the
    /// yaw-moment allowance grow faster while the car does not turn.
    #[serde(default)]
    pub yaw_rate: Option<SignalRef>,
    pub driver: DriverInput,
    /// Integrity check per input message, by message name or identifier
    /// (`"0x301"`, as in [`SignalRef`]): a vehicle
    /// checksum family (`absd::dbc::integrity::FAMILIES`) or "none". Messages
    /// not named here get what the DBC declares (absd's AbsE2e attributes, or
    /// the family its file name implies, as opendbc infers it).
    #[serde(default)]
    pub checksum: HashMap<String, String>,
}

/// The driver's demand.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriverInput {
    /// Master-cylinder pressure in bar.
    pub pressure: SignalRef,
    /// Brake-pedal switch (optional): 1 = pressed.
    #[serde(default)]
    pub pedal: Option<SignalRef>,
}

/// `[outputs]`: what absd sends.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputsConfig {
    pub command: CommandOutput,
    #[serde(default)]
    pub status: Option<StatusOutput>,
}

/// The brake-pressure command message.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandOutput {
    pub message: String,
    /// Per-wheel pressure signals (bar).
    pub pressure: Wheels<String>,
    /// Per-wheel "ABS intervening" flag signals (optional).
    #[serde(default)]
    pub abs_flag: Option<Wheels<String>>,
}

/// The status message (pages as in dbc/abs.dbc).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StatusOutput {
    pub message: String,
    /// Interval between status bursts (all pages back to back).
    #[serde(default = "d_status_ms")]
    pub interval_ms: f64,
}

/// How control steps are triggered.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Trigger {
    /// Periodic, absolute deadlines on CLOCK_MONOTONIC.
    Timer,
    /// One step per new sample of the trigger message (wheel speeds).
    Frame,
}

/// `[loop]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoopConfig {
    #[serde(default = "d_period_ms")]
    pub period_ms: f64,
    #[serde(default = "d_trigger")]
    pub trigger: Trigger,
    /// Frame mode: the message whose arrival triggers a step (default: the
    /// front-left wheel speed's message).
    #[serde(default)]
    pub trigger_message: Option<String>,
    /// Frame mode: with no trigger frame for this many periods, run a step
    /// anyway so that timeouts are detected and the watchdog is fed.
    #[serde(default = "d_idle_periods")]
    pub idle_timeout_periods: u32,
    /// Periods of driver-demand commands sent after SIGTERM before exiting.
    #[serde(default = "d_handback")]
    pub shutdown_handback_periods: u32,
}

/// `[supervisor]`: timeouts, plausibility, recovery.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupervisorConfig {
    /// Timeouts in cycle periods of each input.
    #[serde(default = "d_wheel_timeout")]
    pub wheel_speed_timeout_periods: u32,
    #[serde(default = "d_slow_timeout")]
    pub reference_speed_timeout_periods: u32,
    #[serde(default = "d_slow_timeout")]
    pub ax_timeout_periods: u32,
    #[serde(default = "d_slow_timeout")]
    pub driver_timeout_periods: u32,
    /// Consecutive good samples before a faulted input is used again.
    #[serde(default = "d_recovery")]
    pub recovery_samples: u32,
    /// Largest plausible wheel circumferential speed (m/s).
    #[serde(default = "d_max_speed")]
    pub max_wheel_speed_mps: f64,
    /// Largest plausible wheel circumferential acceleration (m/s^2).
    #[serde(default = "d_max_wheel_acc")]
    pub max_wheel_accel_mps2: f64,
    #[serde(default = "d_max_speed")]
    pub max_reference_speed_mps: f64,
    #[serde(default = "d_max_ax")]
    pub max_abs_ax_mps2: f64,
    #[serde(default = "d_max_pressure")]
    pub max_driver_pressure_bar: f64,
    /// Fastest rise of the driver's demand a master cylinder produces (bar/s).
    #[serde(default = "d_rise")]
    pub max_driver_rise_bar_per_s: f64,
    /// Fastest fall (bar/s).
    #[serde(default = "d_fall")]
    pub max_driver_fall_bar_per_s: f64,
    /// Largest master-cylinder pressure with the pedal switch released (bar).
    #[serde(default = "d_pedal_released")]
    pub max_pressure_pedal_released_bar: f64,
    /// Frames per cycle an input message may exceed its nominal rate by (0.5 = 50 %).
    #[serde(default = "d_rate_tolerance")]
    pub rate_tolerance: f64,
    /// Burst a message may send ahead of its rate, in ms of its frames (at least 4 frames).
    #[serde(default = "d_rate_burst")]
    pub rate_burst_ms: f64,
    /// Two alive-counter breaks within this many frames of a message are two senders.
    #[serde(default = "d_interleave")]
    pub interleave_window_frames: u32,
    /// Clean traffic (every frame accepted, in sequence, at no more than the
    /// nominal rate) that heals a flood or second-sender compromise (ms).
    #[serde(default = "d_heal_ms")]
    pub integrity_heal_ms: f64,
    /// Wheel-speed sensor faults (`supervisor::wheel_sensor`): this many
    /// jumps beyond `max_wheel_accel_mps2` ...
    #[serde(default = "d_erratic_jumps")]
    pub wheel_erratic_jumps: u32,
    /// ... within this window (ms) are an erratic sensor.
    #[serde(default = "d_sensor_ms")]
    pub wheel_erratic_window_ms: f64,
    /// Reading 0 while the other wheels turn for this long (ms): open or short.
    #[serde(default = "d_sensor_ms")]
    pub wheel_open_ms: f64,
    /// Frozen while the other wheels change, for this long (ms): stuck.
    #[serde(default = "d_sensor_ms")]
    pub wheel_stuck_ms: f64,
    /// Off the other wheels' median by more than this share ...
    #[serde(default = "d_offset_share")]
    pub wheel_offset_share: f64,
    /// ... for this long (ms): an offset sensor.
    #[serde(default = "d_sensor_ms")]
    pub wheel_offset_ms: f64,
    /// The fewest teeth of a tone ring on this car (a change after a held
    /// value is judged over one edge period).
    #[serde(default = "d_min_teeth")]
    pub wheel_min_teeth: u32,
}

impl SupervisorConfig {
    /// The sensor judgement of a wheel of `radius_m` sending every `cycle_ns`.
    pub fn wheel_sensor_spec(
        &self,
        radius_m: f64,
        cycle_ns: u64,
    ) -> crate::supervisor::WheelSensorSpec {
        let ms = |x: f64| (x * 1e6) as u64;
        crate::supervisor::WheelSensorSpec {
            max_speed_mps: self.max_wheel_speed_mps,
            max_accel_mps2: self.max_wheel_accel_mps2,
            erratic_jumps: self.wheel_erratic_jumps,
            erratic_window_ns: ms(self.wheel_erratic_window_ms),
            open_ns: ms(self.wheel_open_ms),
            stuck_ns: ms(self.wheel_stuck_ms),
            offset_share: self.wheel_offset_share,
            offset_ns: ms(self.wheel_offset_ms),
            min_teeth: f64::from(self.wheel_min_teeth),
            ..crate::supervisor::WheelSensorSpec::defaults(radius_m, cycle_ns)
        }
    }

    /// The burst of a message with this cycle, in frames.
    pub fn burst_frames(&self, cycle_ns: u64) -> f64 {
        (self.rate_burst_ms * 1e6 / cycle_ns.max(1) as f64).max(4.0)
    }
}

/// `[realtime]`.
#[derive(Clone, Debug, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct RealtimeConfig {
    /// SCHED_FIFO priority of the control thread (1-99); absent = normal scheduling.
    #[serde(default)]
    pub sched_fifo_priority: Option<u8>,
    /// CPUs the control thread may run on.
    #[serde(default)]
    pub cpu_affinity: Option<Vec<usize>>,
    /// Lock all memory (mlockall) so the loop never page-faults.
    #[serde(default)]
    pub mlockall: bool,
    /// Refuse to start when any of the above cannot be had (otherwise a warning).
    #[serde(default)]
    pub require_realtime: bool,
}

/// Log output format.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum LogFormat {
    /// journald under systemd (JOURNAL_STREAM set), else text.
    Auto,
    Journald,
    Text,
    Json,
}

/// `[telemetry]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TelemetryConfig {
    /// Seconds between statistics log lines (0 = only at exit).
    #[serde(default = "d_telemetry_s")]
    pub interval_s: f64,
    #[serde(default = "d_log_format")]
    pub log_format: LogFormat,
    /// Minimum seconds between two log lines about the same fault.
    #[serde(default = "d_rate_limit")]
    pub fault_log_interval_s: f64,
}

/// A string and nothing else: the config crate would turn an integer into
/// its decimal text, so `iface = 0` would silently open an interface "0".
fn string_only<'de, D: serde::Deserializer<'de>>(d: D) -> Result<String, D::Error> {
    struct V;
    impl serde::de::Visitor<'_> for V {
        type Value = String;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a string")
        }
        fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<String, E> {
            Ok(v.to_string())
        }
    }
    // deserialize_any: the config crate's deserialize_string converts numbers.
    d.deserialize_any(V)
}

fn yes() -> bool {
    true
}
fn one() -> f64 {
    1.0
}
fn d_backoff_min() -> u64 {
    100
}
fn d_backoff_max() -> u64 {
    5000
}
fn d_status_ms() -> f64 {
    10.0
}
fn d_period_ms() -> f64 {
    1.0
}
fn d_trigger() -> Trigger {
    Trigger::Timer
}
fn d_idle_periods() -> u32 {
    50
}
fn d_handback() -> u32 {
    10
}
fn d_wheel_timeout() -> u32 {
    5
}
fn d_slow_timeout() -> u32 {
    3
}
fn d_recovery() -> u32 {
    10
}
fn d_max_speed() -> f64 {
    100.0
}
fn d_max_wheel_acc() -> f64 {
    2500.0
}
fn d_max_ax() -> f64 {
    20.0
}
fn d_max_pressure() -> f64 {
    300.0
}
fn d_rise() -> f64 {
    3000.0
}
fn d_fall() -> f64 {
    5000.0
}
fn d_pedal_released() -> f64 {
    5.0
}
fn d_rate_tolerance() -> f64 {
    0.5
}
fn d_rate_burst() -> f64 {
    50.0
}
fn d_interleave() -> u32 {
    64
}
fn d_heal_ms() -> f64 {
    250.0
}
fn d_erratic_jumps() -> u32 {
    3
}
fn d_sensor_ms() -> f64 {
    100.0
}
fn d_offset_share() -> f64 {
    0.25
}
fn d_min_teeth() -> u32 {
    40
}
fn d_telemetry_s() -> f64 {
    10.0
}
fn d_log_format() -> LogFormat {
    LogFormat::Auto
}
fn d_rate_limit() -> f64 {
    1.0
}

impl Default for LoopConfig {
    fn default() -> Self {
        LoopConfig {
            period_ms: d_period_ms(),
            trigger: d_trigger(),
            trigger_message: None,
            idle_timeout_periods: d_idle_periods(),
            shutdown_handback_periods: d_handback(),
        }
    }
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        SupervisorConfig {
            wheel_speed_timeout_periods: d_wheel_timeout(),
            reference_speed_timeout_periods: d_slow_timeout(),
            ax_timeout_periods: d_slow_timeout(),
            driver_timeout_periods: d_slow_timeout(),
            recovery_samples: d_recovery(),
            max_wheel_speed_mps: d_max_speed(),
            max_wheel_accel_mps2: d_max_wheel_acc(),
            max_reference_speed_mps: d_max_speed(),
            max_abs_ax_mps2: d_max_ax(),
            max_driver_pressure_bar: d_max_pressure(),
            max_driver_rise_bar_per_s: d_rise(),
            max_driver_fall_bar_per_s: d_fall(),
            max_pressure_pedal_released_bar: d_pedal_released(),
            rate_tolerance: d_rate_tolerance(),
            rate_burst_ms: d_rate_burst(),
            interleave_window_frames: d_interleave(),
            integrity_heal_ms: d_heal_ms(),
            wheel_erratic_jumps: d_erratic_jumps(),
            wheel_erratic_window_ms: d_sensor_ms(),
            wheel_open_ms: d_sensor_ms(),
            wheel_stuck_ms: d_sensor_ms(),
            wheel_offset_share: d_offset_share(),
            wheel_offset_ms: d_sensor_ms(),
            wheel_min_teeth: d_min_teeth(),
        }
    }
}

impl Default for TelemetryConfig {
    fn default() -> Self {
        TelemetryConfig {
            interval_s: d_telemetry_s(),
            log_format: d_log_format(),
            fault_log_interval_s: d_rate_limit(),
        }
    }
}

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

impl Config {
    /// Checks values that need no DBC; the error names the key. Every
    /// numeric key has the bounds of [`Config::numeric_bounds`] (documented in
    /// systemd/absd.toml); the controller and the reference-speed estimator
    /// check their own keys.
    pub fn validate(&self, origin: &str) -> Result<(), ConfigError> {
        let bad = |key: &str, reason: String| {
            Err(ConfigError::Invalid {
                origin: origin.into(),
                key: key.into(),
                reason,
            })
        };
        for (key, v, lo, hi) in self.numeric_bounds() {
            if !(v.is_finite() && v >= lo && v <= hi) {
                return bad(&key, format!("{v} is outside {lo}..={hi}"));
            }
        }
        let l = &self.loop_;
        let handback_ms = f64::from(l.shutdown_handback_periods) * l.period_ms;
        if handback_ms > HANDBACK_MAX_MS {
            return bad(
                "loop.shutdown_handback_periods",
                format!(
                    "{} periods of {} ms are {handback_ms} ms; the hand-back must end within {HANDBACK_MAX_MS} ms",
                    l.shutdown_handback_periods, l.period_ms
                ),
            );
        }
        if let Err(why) = check_iface(&self.can.iface) {
            return bad("can.iface", why);
        }
        if self.can.reopen_backoff_max_ms < self.can.reopen_backoff_min_ms {
            return bad(
                "can.reopen_backoff_max_ms",
                format!(
                    "{} is below can.reopen_backoff_min_ms = {}",
                    self.can.reopen_backoff_max_ms, self.can.reopen_backoff_min_ms
                ),
            );
        }
        if let Some(sc) = &self.secoc {
            if sc.source().is_none() {
                return bad(
                    "secoc.key_file",
                    "set exactly one of secoc.key_file and secoc.key_credential".into(),
                );
            }
        }
        if let Some(cpus) = &self.realtime.cpu_affinity {
            if cpus.is_empty() || cpus.iter().any(|&c| c >= libc::CPU_SETSIZE as usize) {
                return bad(
                    "realtime.cpu_affinity",
                    "needs 1+ CPU numbers below 1024".into(),
                );
            }
        }
        let aware = match &self.controller {
            crate::control::ControllerConfig::TwoTimeScale(t) => {
                if t.has_own_model() {
                    return bad(
                        "controller.actuator_lag_s",
                        "the daemon models each wheel's actuator from [wheels.<w>.actuator] \
                         (lag_s, dead_time_s, build_rate_bar_per_s, dump_rate_bar_per_s); \
                         remove the actuator_* keys from [controller]"
                            .into(),
                    );
                }
                t.actuator_aware
            }
            _ => false,
        };
        for (i, w) in self.wheels.as_array().into_iter().enumerate() {
            let key = |f: &str| format!("wheels.{}.{f}", WHEEL_NAMES[i]);
            for (f, v) in [
                ("radius_m", w.radius_m),
                ("inertia_kgm2", w.inertia_kgm2),
                ("normal_load_n", w.normal_load_n),
                ("torque_per_bar", w.torque_per_bar),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    return bad(&key(f), format!("{v} must be a positive number"));
                }
            }
            match &w.actuator {
                Some(a) => {
                    if let Err(e) = a.validate() {
                        return bad(&key(&format!("actuator.{}", e.key)), e.to_string());
                    }
                    if (a.dead_time_s / self.period_s()).round()
                        > crate::actuator::MAX_DELAY_STEPS as f64
                    {
                        return bad(
                            &key("actuator.dead_time_s"),
                            format!(
                                "{} s is longer than the model's delay line ({} periods)",
                                a.dead_time_s,
                                crate::actuator::MAX_DELAY_STEPS
                            ),
                        );
                    }
                }
                None if aware => {
                    return bad(
                        &key("actuator"),
                        "controller.actuator_aware = true needs every wheel's actuator model: \
                         [wheels.<w>.actuator] with lag_s, dead_time_s, build_rate_bar_per_s, \
                         dump_rate_bar_per_s"
                            .into(),
                    )
                }
                None => {}
            }
        }
        self.controller
            .validate(self.period_s())
            .or_else(|e| match e {
                crate::control::ControlConfigError::Invalid { key, .. } => {
                    bad(&format!("controller.{key}"), e.to_string())
                }
            })?;
        if let Err(e) = self.yaw_control.validate() {
            return bad("yaw_control", e.to_string());
        }
        if let Err(e) = self.reference_speed.validate() {
            return bad(&format!("reference_speed.{}", e.key), e.reason.to_string());
        }
        Ok(())
    }

    /// `(key, value, min, max)` of every numeric key of the sections this
    /// module owns, in file order.
    pub fn numeric_bounds(&self) -> Vec<(String, f64, f64, f64)> {
        let mut v: Vec<(String, f64, f64, f64)> = Vec::with_capacity(64);
        let mut add = |k: &str, x: f64, lo: f64, hi: f64| v.push((k.to_string(), x, lo, hi));
        let c = &self.can;
        add(
            "can.reopen_backoff_min_ms",
            c.reopen_backoff_min_ms as f64,
            1.0,
            60_000.0,
        );
        add(
            "can.reopen_backoff_max_ms",
            c.reopen_backoff_max_ms as f64,
            1.0,
            600_000.0,
        );
        let scale = |k: String, x: f64, add: &mut dyn FnMut(&str, f64, f64, f64)| {
            // A scale may be negative (flips the sign): bound its magnitude.
            add(&k, x.abs(), SCALE_MIN, SCALE_MAX);
        };
        for (i, w) in self.inputs.wheel_speed.as_array().into_iter().enumerate() {
            let key = format!("inputs.wheel_speed.{}", WHEEL_NAMES[i]);
            scale(format!("{key}.scale"), w.scale, &mut add);
            if let Some(cy) = w.cycle_ms {
                add(&format!("{key}.cycle_ms"), cy, CYCLE_MS_MIN, CYCLE_MS_MAX);
            }
        }
        for (key, s) in self.signal_refs() {
            scale(format!("{key}.scale"), s.scale, &mut add);
            if let Some(cy) = s.cycle_ms {
                add(&format!("{key}.cycle_ms"), cy, CYCLE_MS_MIN, CYCLE_MS_MAX);
            }
        }
        let l = &self.loop_;
        add("loop.period_ms", l.period_ms, 0.05, 100.0);
        if let Some(st) = &self.outputs.status {
            // At least one loop period (status goes out with a step), at most 1 s.
            let lo = if l.period_ms.is_finite() {
                l.period_ms
            } else {
                0.05
            };
            add("outputs.status.interval_ms", st.interval_ms, lo, 1000.0);
        }
        for (i, w) in self.wheels.as_array().into_iter().enumerate() {
            let key = |f: &str| format!("wheels.{}.{f}", WHEEL_NAMES[i]);
            add(&key("radius_m"), w.radius_m, 0.05, 2.0);
            add(&key("inertia_kgm2"), w.inertia_kgm2, 0.001, 100.0);
            add(&key("normal_load_n"), w.normal_load_n, 1.0, 1e6);
            add(&key("torque_per_bar"), w.torque_per_bar, 0.01, 1000.0);
        }
        if let Some(ve) = &self.vehicle {
            add("vehicle.mass_kg", ve.mass_kg, 50.0, 100_000.0);
            add("vehicle.cg_height_m", ve.cg_height_m, 0.05, 5.0);
            add("vehicle.wheelbase_m", ve.wheelbase_m, 0.3, 20.0);
        }
        add(
            "loop.idle_timeout_periods",
            f64::from(l.idle_timeout_periods),
            1.0,
            100_000.0,
        );
        add(
            "loop.shutdown_handback_periods",
            f64::from(l.shutdown_handback_periods),
            1.0,
            10_000.0,
        );
        let s = &self.supervisor;
        for (k, x) in [
            (
                "supervisor.wheel_speed_timeout_periods",
                s.wheel_speed_timeout_periods,
            ),
            (
                "supervisor.reference_speed_timeout_periods",
                s.reference_speed_timeout_periods,
            ),
            ("supervisor.ax_timeout_periods", s.ax_timeout_periods),
            (
                "supervisor.driver_timeout_periods",
                s.driver_timeout_periods,
            ),
        ] {
            add(k, f64::from(x), 1.0, 1000.0);
        }
        add(
            "supervisor.recovery_samples",
            f64::from(s.recovery_samples),
            1.0,
            10_000.0,
        );
        add(
            "supervisor.max_wheel_speed_mps",
            s.max_wheel_speed_mps,
            1.0,
            200.0,
        );
        add(
            "supervisor.max_wheel_accel_mps2",
            s.max_wheel_accel_mps2,
            10.0,
            100_000.0,
        );
        add(
            "supervisor.max_reference_speed_mps",
            s.max_reference_speed_mps,
            1.0,
            200.0,
        );
        add("supervisor.max_abs_ax_mps2", s.max_abs_ax_mps2, 1.0, 100.0);
        add(
            "supervisor.max_driver_pressure_bar",
            s.max_driver_pressure_bar,
            1.0,
            1000.0,
        );
        add(
            "supervisor.max_driver_rise_bar_per_s",
            s.max_driver_rise_bar_per_s,
            10.0,
            100_000.0,
        );
        add(
            "supervisor.max_driver_fall_bar_per_s",
            s.max_driver_fall_bar_per_s,
            10.0,
            100_000.0,
        );
        add(
            "supervisor.max_pressure_pedal_released_bar",
            s.max_pressure_pedal_released_bar,
            0.0,
            100.0,
        );
        add("supervisor.rate_tolerance", s.rate_tolerance, 0.0, 10.0);
        add("supervisor.rate_burst_ms", s.rate_burst_ms, 0.0, 1000.0);
        add(
            "supervisor.interleave_window_frames",
            f64::from(s.interleave_window_frames),
            2.0,
            100_000.0,
        );
        add(
            "supervisor.integrity_heal_ms",
            s.integrity_heal_ms,
            10.0,
            60_000.0,
        );
        add(
            "supervisor.wheel_erratic_jumps",
            f64::from(s.wheel_erratic_jumps),
            1.0,
            8.0,
        );
        for (k, v) in [
            (
                "supervisor.wheel_erratic_window_ms",
                s.wheel_erratic_window_ms,
            ),
            ("supervisor.wheel_open_ms", s.wheel_open_ms),
            ("supervisor.wheel_stuck_ms", s.wheel_stuck_ms),
            ("supervisor.wheel_offset_ms", s.wheel_offset_ms),
        ] {
            add(k, v, 5.0, 10_000.0);
        }
        add(
            "supervisor.wheel_offset_share",
            s.wheel_offset_share,
            0.05,
            1.0,
        );
        add(
            "supervisor.wheel_min_teeth",
            f64::from(s.wheel_min_teeth),
            4.0,
            1000.0,
        );
        if let Some(p) = self.realtime.sched_fifo_priority {
            add("realtime.sched_fifo_priority", f64::from(p), 1.0, 99.0);
        }
        if let Some(sc) = &self.secoc {
            add(
                "secoc.freshness_window",
                f64::from(sc.freshness_window),
                1.0,
                65_535.0,
            );
        }
        let t = &self.telemetry;
        add("telemetry.interval_s", t.interval_s, 0.0, 86_400.0);
        add(
            "telemetry.fault_log_interval_s",
            t.fault_log_interval_s,
            0.001,
            3600.0,
        );
        v
    }

    /// The optional and required plain signal inputs with their keys.
    pub fn signal_refs(&self) -> Vec<(&'static str, &SignalRef)> {
        let i = &self.inputs;
        let mut v = vec![("inputs.driver.pressure", &i.driver.pressure)];
        if let Some(s) = &i.driver.pedal {
            v.push(("inputs.driver.pedal", s));
        }
        if let Some(s) = &i.reference_speed {
            v.push(("inputs.reference_speed", s));
        }
        if let Some(s) = &i.ax {
            v.push(("inputs.ax", s));
        }
        if let Some(s) = &i.yaw_rate {
            v.push(("inputs.yaw_rate", s));
        }
        v
    }

    /// The loop period in seconds.
    pub fn period_s(&self) -> f64 {
        self.loop_.period_ms * 1e-3
    }
}
