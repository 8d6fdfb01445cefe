//! The checks of a configuration that need no DBC: the bounds of every
//! numeric key (a table, in file order, documented in systemd/absd.toml),
//! the interface name, the hand-back length, the actuator models and the
//! controller's and estimators' own keys. The first failure is reported
//! with its key.

use super::{
    CanConfig, Config, ConfigError, LoopConfig, SupervisorConfig, TelemetryConfig, VehicleConfig,
    WheelConfig, WHEEL_NAMES,
};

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
        let d = &self.diagnostics;
        if let Some(dir) = &d.state_directory {
            if !d.fault_memory {
                return bad(
                    "diagnostics.state_directory",
                    "is set, but diagnostics.fault_memory = false keeps no memory to store there; remove one of the two".into(),
                );
            }
            if !dir.is_absolute() {
                return bad(
                    "diagnostics.state_directory",
                    format!("{} is not an absolute path", dir.display()),
                );
            }
        }
        if let Err(e) = self.uds.validate(self.can.fd) {
            return bad("[uds]", e.to_string());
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
    /// module owns, in file order: the rows of the bounds tables below, with
    /// the keys that exist per wheel, per input or only when their section
    /// is configured.
    pub fn numeric_bounds(&self) -> Vec<(String, f64, f64, f64)> {
        let mut v: Vec<(String, f64, f64, f64)> = Vec::with_capacity(64);
        let mut add = |k: &str, x: f64, lo: f64, hi: f64| v.push((k.to_string(), x, lo, hi));
        rows(&mut add, "can.", CAN_BOUNDS, &self.can);
        // A scale may be negative (flips the sign): bound its magnitude.
        let input = |key: &str,
                     scale: f64,
                     cycle_ms: Option<f64>,
                     add: &mut dyn FnMut(&str, f64, f64, f64)| {
            add(&format!("{key}.scale"), scale.abs(), SCALE_MIN, SCALE_MAX);
            if let Some(cy) = cycle_ms {
                add(&format!("{key}.cycle_ms"), cy, CYCLE_MS_MIN, CYCLE_MS_MAX);
            }
        };
        for (i, w) in self.inputs.wheel_speed.as_array().into_iter().enumerate() {
            let key = format!("inputs.wheel_speed.{}", WHEEL_NAMES[i]);
            input(&key, w.scale, w.cycle_ms, &mut add);
        }
        for (key, s) in self.signal_refs() {
            input(key, s.scale, s.cycle_ms, &mut add);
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
            let prefix = format!("wheels.{}.", WHEEL_NAMES[i]);
            rows(&mut add, &prefix, WHEEL_BOUNDS, w);
        }
        if let Some(ve) = &self.vehicle {
            rows(&mut add, "vehicle.", VEHICLE_BOUNDS, ve);
        }
        rows(&mut add, "loop.", LOOP_BOUNDS, l);
        rows(&mut add, "supervisor.", SUPERVISOR_BOUNDS, &self.supervisor);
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
        rows(&mut add, "telemetry.", TELEMETRY_BOUNDS, &self.telemetry);
        v
    }
}

/// One row of a bounds table: the key within its section, how to read its
/// value from the section, its minimum and maximum.
type Bound<T> = (&'static str, fn(&T) -> f64, f64, f64);

/// Adds the rows of `table` read from `section`, keyed `{prefix}{key}`.
fn rows<T>(
    add: &mut dyn FnMut(&str, f64, f64, f64),
    prefix: &str,
    table: &[Bound<T>],
    section: &T,
) {
    for &(key, get, lo, hi) in table {
        add(&format!("{prefix}{key}"), get(section), lo, hi);
    }
}

#[rustfmt::skip]
const CAN_BOUNDS: &[Bound<CanConfig>] = &[
    ("reopen_backoff_min_ms", |c| c.reopen_backoff_min_ms as f64, 1.0, 60_000.0),
    ("reopen_backoff_max_ms", |c| c.reopen_backoff_max_ms as f64, 1.0, 600_000.0),
];

/// `[wheels.<w>]`.
#[rustfmt::skip]
const WHEEL_BOUNDS: &[Bound<WheelConfig>] = &[
    ("radius_m",       |w| w.radius_m,       0.05,  2.0),
    ("inertia_kgm2",   |w| w.inertia_kgm2,   0.001, 100.0),
    ("normal_load_n",  |w| w.normal_load_n,  1.0,   1e6),
    ("torque_per_bar", |w| w.torque_per_bar, 0.01,  1000.0),
];

#[rustfmt::skip]
const VEHICLE_BOUNDS: &[Bound<VehicleConfig>] = &[
    ("mass_kg",     |v| v.mass_kg,     50.0, 100_000.0),
    ("cg_height_m", |v| v.cg_height_m, 0.05, 5.0),
    ("wheelbase_m", |v| v.wheelbase_m, 0.3,  20.0),
];

#[rustfmt::skip]
const LOOP_BOUNDS: &[Bound<LoopConfig>] = &[
    ("idle_timeout_periods",      |l| f64::from(l.idle_timeout_periods),      1.0, 100_000.0),
    ("shutdown_handback_periods", |l| f64::from(l.shutdown_handback_periods), 1.0, 10_000.0),
];

#[rustfmt::skip]
const SUPERVISOR_BOUNDS: &[Bound<SupervisorConfig>] = &[
    ("wheel_speed_timeout_periods",     |s| f64::from(s.wheel_speed_timeout_periods),     1.0,  1000.0),
    ("reference_speed_timeout_periods", |s| f64::from(s.reference_speed_timeout_periods), 1.0,  1000.0),
    ("ax_timeout_periods",              |s| f64::from(s.ax_timeout_periods),              1.0,  1000.0),
    ("driver_timeout_periods",          |s| f64::from(s.driver_timeout_periods),          1.0,  1000.0),
    ("recovery_samples",                |s| f64::from(s.recovery_samples),                1.0,  10_000.0),
    ("max_wheel_speed_mps",             |s| s.max_wheel_speed_mps,                        1.0,  200.0),
    ("max_wheel_accel_mps2",            |s| s.max_wheel_accel_mps2,                       10.0, 100_000.0),
    ("max_reference_speed_mps",         |s| s.max_reference_speed_mps,                    1.0,  200.0),
    ("max_abs_ax_mps2",                 |s| s.max_abs_ax_mps2,                            1.0,  100.0),
    ("max_driver_pressure_bar",         |s| s.max_driver_pressure_bar,                    1.0,  1000.0),
    ("max_driver_rise_bar_per_s",       |s| s.max_driver_rise_bar_per_s,                  10.0, 100_000.0),
    ("max_driver_fall_bar_per_s",       |s| s.max_driver_fall_bar_per_s,                  10.0, 100_000.0),
    ("max_pressure_pedal_released_bar", |s| s.max_pressure_pedal_released_bar,            0.0,  100.0),
    ("rate_tolerance",                  |s| s.rate_tolerance,                             0.0,  10.0),
    ("rate_burst_ms",                   |s| s.rate_burst_ms,                              0.0,  1000.0),
    ("interleave_window_frames",        |s| f64::from(s.interleave_window_frames),        2.0,  100_000.0),
    ("integrity_heal_ms",               |s| s.integrity_heal_ms,                          10.0, 60_000.0),
    ("wheel_erratic_jumps",             |s| f64::from(s.wheel_erratic_jumps),             1.0,  8.0),
    ("wheel_erratic_window_ms",         |s| s.wheel_erratic_window_ms,                    5.0,  10_000.0),
    ("wheel_open_ms",                   |s| s.wheel_open_ms,                              5.0,  10_000.0),
    ("wheel_stuck_ms",                  |s| s.wheel_stuck_ms,                             5.0,  10_000.0),
    ("wheel_offset_ms",                 |s| s.wheel_offset_ms,                            5.0,  10_000.0),
    ("wheel_offset_share",              |s| s.wheel_offset_share,                         0.05, 1.0),
    ("wheel_min_teeth",                 |s| f64::from(s.wheel_min_teeth),                 4.0,  1000.0),
];

#[rustfmt::skip]
const TELEMETRY_BOUNDS: &[Bound<TelemetryConfig>] = &[
    ("interval_s",           |t| t.interval_s,           0.0,   86_400.0),
    ("fault_log_interval_s", |t| t.fault_log_interval_s, 0.001, 3600.0),
];
