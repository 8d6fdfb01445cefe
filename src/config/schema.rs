//! The configuration's schema: one typed struct per TOML section, with the
//! defaults of every optional key. It holds no logic beyond small views of
//! its own values (a wheel's controller parameters, the loop period in
//! seconds); reading it is `load`, checking it `validate`.

use serde::Deserialize;
use std::collections::HashMap;
use std::path::PathBuf;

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
    /// The fault memory (`[diagnostics]`; every key optional).
    #[serde(default)]
    pub diagnostics: DiagnosticsConfig,
    /// The UDS server over ISO-TP (`[uds]`, off by default; docs/uds.md).
    #[serde(default)]
    pub uds: crate::uds::UdsConfig,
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

/// `[secoc]`: the key of the AES-128-CMAC profile (`protection::secoc`). With this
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
    pub fn source(&self) -> Option<crate::protection::secoc::KeySource> {
        use crate::protection::secoc::KeySource;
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
    /// A frame that repeats this wheel's last value exactly, while the wheel
    /// turns, is an earlier sample held, not a new one: set it for a sender
    /// that computes the speed from tone-ring edges and sends it at the
    /// loop's rate (the value changes only at an edge). The law then
    /// regulates the slip its wheel model predicts between new values
    /// (`control::two_time_scale`, held samples). Off (the default): every
    /// frame is a new sample. Refused where the wheel's message is already
    /// held between frames (timer mode, a cycle of 2 loop periods or more).
    #[serde(default)]
    pub held_on_repeat: bool,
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
    /// Two alive-counter breaks within this many frames of a message, one of
    /// them setting the counter back, are two senders.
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

/// `[diagnostics]`: the fault memory (`diag`, docs/diagnostics.md).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DiagnosticsConfig {
    /// Keep a fault memory (DTCs with status, freeze frames). Off: absd
    /// keeps none, in memory or on disk.
    #[serde(default = "yes")]
    pub fault_memory: bool,
    /// Where the memory's file lives. Unset: systemd's `$STATE_DIRECTORY`
    /// (`StateDirectory=absd`: /var/lib/absd); with neither, the memory is
    /// kept in RAM only, and absd says so at start.
    #[serde(default)]
    pub state_directory: Option<PathBuf>,
}

impl Default for DiagnosticsConfig {
    fn default() -> Self {
        DiagnosticsConfig {
            fault_memory: true,
            state_directory: None,
        }
    }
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

impl Config {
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
