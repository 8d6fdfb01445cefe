//! `absd report`: one self-contained HTML page with SVG plots of what absd did in a capture.
//!
//! Where each curve comes from, and why:
//! - wheel speeds and the driver's pressure: the input frames, decoded and checked exactly as
//!   the daemon's receive side does (a frame absd rejected is not plotted as if it had used it);
//! - commanded pressures, ABS flags, wheel states, slip, μ̂, mode and faults: absd's own command
//!   and status frames in the capture, as any tool on the bus sees them;
//! - absd's reference speed, which is not on the bus: the capture replayed through the daemon's
//!   own control step ([`crate::runtime::offline::FrameStepper`]; bit-identical to the live run
//!   for `trigger = "frame"`; in timer mode on the deadlines [`crate::capture::timer`]
//!   reconstructs). Its time axis is absd's clock: steps x period in frame mode, where the
//!   capture's wall-clock timestamps say nothing about the vehicle (a lockstep run in a slow
//!   VM), and the capture's timestamps in timer mode.
//!
//! The stop distance is the integral of that reference speed from brake onset (the driver's
//! pressure first above 0.5 bar or the pedal switch) until it falls below 0.1 m/s.

mod html;
mod plot;

use crate::capture::observe::{Faults, Observation, Observer, StatusObs};
use crate::capture::{timer, Capture};
use crate::config::resolve::Resolved;
use crate::config::Trigger;
use crate::control::ControllerConfig;
use crate::runtime::offline::FrameStepper;

pub use html::render;

/// Errors building a report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("the configuration cannot build absd's controllers: {0}")]
    Core(#[from] crate::runtime::core::CoreError),
    #[error("drawing the plots: {0}")]
    Plot(String),
    #[error(
        "the capture holds no frame absd reads or sends (wrong --config, or wrong interface?)"
    )]
    NothingOfAbsd,
    #[error(transparent)]
    Capture(#[from] crate::capture::CaptureError),
}

/// A time series (s, value).
pub type Series = Vec<(f64, f64)>;

/// Per-wheel curves.
#[derive(Clone, Debug, Default)]
pub struct WheelData {
    /// Wheel circumferential speed (m/s).
    pub speed: Series,
    /// Slip as absd reported it (status page 1).
    pub slip: Series,
    /// Commanded pressure (bar).
    pub cmd_bar: Series,
    /// μ̂ as absd reported it (status page 2).
    pub mu: Series,
    /// Command frames with this wheel's ABS flag set.
    pub intervening_cmds: u64,
    /// Status frames reporting this wheel CONTROLLING / DEGRADED.
    pub controlling_status: u64,
    pub degraded_status: u64,
}

/// A fault's history: (from, to) intervals in which it was reported set.
#[derive(Clone, Debug, Default)]
pub struct FaultHistory {
    pub name: &'static str,
    pub intervals: Vec<(f64, f64)>,
}

/// Everything the page shows.
#[derive(Clone, Debug, Default)]
pub struct ReportData {
    pub source: String,
    pub config: String,
    /// How the time axis was made.
    pub clock: String,
    pub wheels: [WheelData; 4],
    /// absd's reference speed (m/s), replayed.
    pub v_ref: Series,
    /// The ground-speed signal on the bus, if configured (m/s).
    pub ground: Series,
    /// Driver's pressure (bar).
    pub driver_bar: Series,
    /// Reference slip of a fixed-reference controller.
    pub slip_ref: Option<f64>,
    pub controller: String,
    /// ABS_MODE over time: (from, to, mode).
    pub modes: Vec<(f64, f64, u8)>,
    pub faults: Vec<FaultHistory>,
    /// Per wheel: (from, to) intervals with the command's ABS flag set.
    pub intervening: [Vec<(f64, f64)>; 4],
    pub t_end: f64,
    pub steps: u64,
    pub commands: u64,
    pub status_frames: u64,
    pub status_bad: u64,
    pub commands_bad: u64,
    /// absd's own counters from the last status page 0.
    pub cnt_rx_rejected: Option<u32>,
    pub cnt_overrun: Option<u32>,
    /// Input frames the daemon's receive checks reject, per message: (name, frames, rejected).
    pub inputs: Vec<(String, u64, u64)>,
    /// Lines of the capture that were not data frames.
    pub skipped_lines: usize,
    /// Frames of identifiers absd neither reads nor sends.
    pub other_frames: u64,
    pub summary: Summary,
    /// Period of the control loop (s).
    pub period_s: f64,
}

/// The figures of the summary table.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Summary {
    /// Brake onset (s on the report's clock).
    pub onset_s: Option<f64>,
    /// Reference speed at onset (m/s).
    pub v_onset_mps: Option<f64>,
    /// When the reference speed fell below 0.1 m/s after onset.
    pub stop_s: Option<f64>,
    /// Integral of the reference speed from onset to stop (m).
    pub stop_distance_m: Option<f64>,
    /// The same from the ground-speed signal, if any.
    pub stop_distance_ground_m: Option<f64>,
    /// Time with the ABS flag set, per wheel (s).
    pub intervening_s: [f64; 4],
}

/// Reference speed below which the vehicle counts as stopped (m/s).
pub const STOPPED_MPS: f64 = 0.1;
/// Driver pressure above which the driver counts as braking (bar).
pub const BRAKING_BAR: f64 = 0.5;

fn fixed_slip_ref(c: &ControllerConfig) -> Option<f64> {
    match c {
        ControllerConfig::TwoTimeScale(t) => match t.slip_ref {
            crate::control::slip_ref::SlipRef::Fixed(x) => Some(x),
            crate::control::slip_ref::SlipRef::Adaptive => None,
        },
        ControllerConfig::Pid(p) => Some(p.slip_ref),
        _ => None,
    }
}

/// Intervals where `on(i)` holds along `times`, closing at `end`.
fn intervals(times: &[f64], on: impl Fn(usize) -> bool, end: f64) -> Vec<(f64, f64)> {
    let mut v = Vec::new();
    let mut start = None;
    for (i, &t) in times.iter().enumerate() {
        match (on(i), start) {
            (true, None) => start = Some(t),
            (false, Some(s)) => {
                v.push((s, t));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        v.push((s, end));
    }
    v
}

/// Builds the report data from a capture and the configuration absd ran with.
pub fn collect(
    r: &Resolved,
    cap: &Capture,
    source: &str,
    config: &str,
) -> Result<ReportData, ReportError> {
    let frame_mode = r.config.loop_.trigger == Trigger::Frame;
    let period_s = r.plan.period_ns as f64 * 1e-9;
    let mut stepper = FrameStepper::new(r)?;
    let mut obs = Observer::new(r);
    let radius: [f64; 4] = std::array::from_fn(|k| r.config.wheels.as_array()[k].radius_m);
    let t0 = cap.frames.iter().find_map(|c| c.t).unwrap_or(0.0);
    let mut d = report_header(r, source, config, frame_mode, period_s);
    if !frame_mode {
        replay_on_deadlines(r, cap, source, t0, &mut d)?;
    }
    let mut tl = Timelines {
        input_counts: vec![(0u64, 0u64); r.plan.slots.len()],
        ..Default::default()
    };
    let mut t = 0.0;
    let mut steps = 0u64;
    for c in &cap.frames {
        if frame_mode {
            if let Some(_out) = stepper.feed(&c.frame, 0, &mut |_| {}) {
                t = steps as f64 * period_s;
                steps += 1;
                d.v_ref.push((t, stepper.core().v_ref));
            }
        } else {
            t = c.t.unwrap_or(t0) - t0;
        }
        let observation = obs.observe(&c.frame);
        record(r, &obs, observation, t, &radius, &mut d, &mut tl);
    }
    if !tl.seen_absd && tl.input_counts.iter().all(|c| c.0 == 0) {
        return Err(ReportError::NothingOfAbsd);
    }
    d.t_end = t.max(d.v_ref.last().map_or(0.0, |p| p.0));
    if frame_mode {
        d.steps = steps;
    }
    d.skipped_lines = cap.skipped.len();
    d.inputs = r
        .plan
        .slots
        .iter()
        .zip(&tl.input_counts)
        .map(|(s, c)| (s.name.clone(), c.0, c.1))
        .collect();
    fill_timelines(&mut d, &tl);
    d.summary = summarise(&d);
    Ok(d)
}

/// What the frame loop gathers beside [`ReportData`]'s curves: per input slot (frames,
/// rejected), whether absd's own frames were seen, and the status page 0 and command
/// histories the mode, fault and intervention timelines are made from.
#[derive(Default)]
struct Timelines {
    input_counts: Vec<(u64, u64)>,
    seen_absd: bool,
    state_t: Vec<f64>,
    state_mode: Vec<u8>,
    state_faults: Vec<Faults>,
    cmd_t: Vec<f64>,
    cmd_flags: Vec<[bool; 4]>,
}

/// The report's fixed fields (source, clock, controller, period) before any frame is read.
fn report_header(
    r: &Resolved,
    source: &str,
    config: &str,
    frame_mode: bool,
    period_s: f64,
) -> ReportData {
    ReportData {
        source: source.into(),
        config: config.into(),
        clock: if frame_mode {
            format!(
                "absd's clock in trigger = \"frame\": one control step of {} ms per {} frame",
                r.config.loop_.period_ms,
                r.plan
                    .slots
                    .get(r.plan.trigger_slot)
                    .map_or("trigger", |s| s.name.as_str())
            )
        } else {
            "the capture's timestamps (trigger = \"timer\"), from its first frame".into()
        },
        slip_ref: fixed_slip_ref(&r.config.controller),
        controller: r.config.controller.kind().into(),
        period_s,
        ..Default::default()
    }
}

/// Timer mode: the deadlines from absd's own frames, the reference speed from replaying
/// the inputs on them (receive delay 0: a report does not fit it to the commands).
fn replay_on_deadlines(
    r: &Resolved,
    cap: &Capture,
    source: &str,
    t0: f64,
    d: &mut ReportData,
) -> Result<(), ReportError> {
    let is = |f: &crate::frame::Frame, id: u32, ext: bool| {
        use embedded_can::Frame as _;
        f.raw_id() == id && f.is_extended() == ext
    };
    let outputs: Vec<timer::Output> = cap
        .frames
        .iter()
        .filter_map(|c| {
            let command = is(&c.frame, r.plan.command.id, r.plan.command.extended);
            let status = r
                .plan
                .status
                .is_some_and(|s| is(&c.frame, s.id, s.extended));
            (command || status).then(|| timer::Output {
                line: c.line,
                t: c.t.unwrap_or(t0),
                command,
            })
        })
        .collect();
    if !outputs.is_empty() {
        let plan = timer::Plan::new(&outputs, r.plan.period_ns, source)?;
        let filters = r.plan.filters();
        let inputs: Vec<&crate::capture::Captured> = cap
            .frames
            .iter()
            .filter(|c| {
                use embedded_can::Frame as _;
                filters.contains(&(c.frame.raw_id(), c.frame.is_extended()))
            })
            .collect();
        let mut st = FrameStepper::new(r)?;
        let v_ref = &mut d.v_ref;
        let mut n = 0u64;
        timer::replay(
            &mut st,
            &inputs,
            &plan,
            0.0,
            &mut |_| {},
            |step, _, s, _| {
                v_ref.push((step.read_t - t0, s.core().v_ref));
                n += 1;
            },
        );
        d.steps = n;
    }
    Ok(())
}

/// One observed frame at report time `t` into the curves and counters it feeds.
fn record(
    r: &Resolved,
    obs: &Observer,
    observation: Observation,
    t: f64,
    radius: &[f64; 4],
    d: &mut ReportData,
    tl: &mut Timelines,
) {
    match observation {
        Observation::Input { slot } => {
            tl.input_counts[slot].0 += 1;
            record_input(r, obs, slot, t, radius, d);
        }
        Observation::InputRejected { slot, .. } => {
            tl.input_counts[slot].0 += 1;
            tl.input_counts[slot].1 += 1;
        }
        Observation::Command(cmd) => {
            tl.seen_absd = true;
            d.commands += 1;
            if !cmd.intact {
                d.commands_bad += 1;
                return;
            }
            tl.cmd_t.push(t);
            tl.cmd_flags.push(cmd.abs);
            for k in 0..4 {
                d.wheels[k].cmd_bar.push((t, cmd.pressure_bar[k]));
                d.wheels[k].intervening_cmds += u64::from(cmd.abs[k]);
            }
        }
        Observation::Status(s) => {
            tl.seen_absd = true;
            d.status_frames += 1;
            match s {
                StatusObs::State(st) => {
                    tl.state_t.push(t);
                    tl.state_mode.push(st.mode);
                    tl.state_faults.push(st.faults);
                    d.cnt_overrun = Some(st.cnt_overrun);
                    d.cnt_rx_rejected = Some(st.cnt_rx_rejected);
                    for k in 0..4 {
                        d.wheels[k].controlling_status += u64::from(st.wheel_state[k] == 1);
                        d.wheels[k].degraded_status += u64::from(st.wheel_state[k] == 2);
                    }
                }
                StatusObs::Slip(s) => (0..4).for_each(|k| d.wheels[k].slip.push((t, s[k]))),
                StatusObs::Mu(m) => (0..4).for_each(|k| d.wheels[k].mu.push((t, m[k]))),
                StatusObs::Bad => d.status_bad += 1,
            }
        }
        Observation::Other => d.other_frames += 1,
    }
}

/// An accepted input frame of `slot`: the wheel speeds, driver's pressure and ground speed it
/// carries (finite values only).
fn record_input(
    r: &Resolved,
    obs: &Observer,
    slot: usize,
    t: f64,
    radius: &[f64; 4],
    d: &mut ReportData,
) {
    for (k, w) in r.plan.wheels.iter().enumerate() {
        if w.slot == slot {
            let v = obs.input(*w) * radius[k];
            if v.is_finite() {
                d.wheels[k].speed.push((t, v));
            }
        }
    }
    if slot == r.plan.driver_pressure.slot {
        let p = obs.input(r.plan.driver_pressure);
        if p.is_finite() {
            d.driver_bar.push((t, p));
        }
    }
    if let Some(g) = r.plan.reference_speed.filter(|g| g.slot == slot) {
        let v = obs.input(g);
        if v.is_finite() {
            d.ground.push((t, v));
        }
    }
}

/// Mode and fault timelines from status page 0, and the ABS-flag intervals from the commands,
/// each closing at the report's end.
fn fill_timelines(d: &mut ReportData, tl: &Timelines) {
    let end = d.t_end;
    for m in 0..4u8 {
        for (a, b) in intervals(&tl.state_t, |i| tl.state_mode[i] == m, end) {
            d.modes.push((a, b, m));
        }
    }
    d.modes.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (bit, name) in Faults::ALL.iter().enumerate() {
        let iv = intervals(
            &tl.state_t,
            |i| tl.state_faults[i].bits() >> bit & 1 == 1,
            end,
        );
        if !iv.is_empty() {
            d.faults.push(FaultHistory {
                name,
                intervals: iv,
            });
        }
    }
    d.intervening = std::array::from_fn(|k| intervals(&tl.cmd_t, |i| tl.cmd_flags[i][k], end));
}

/// Integral of `v` over [from, to] (trapezoids), `v` sorted by time.
fn distance(v: &Series, from: f64, to: f64) -> f64 {
    v.windows(2)
        .filter(|w| w[1].0 > from && w[0].0 < to)
        .map(|w| {
            let (a, b) = (w[0].0.max(from), w[1].0.min(to));
            (b - a).max(0.0) * 0.5 * (w[0].1 + w[1].1)
        })
        .sum()
}

fn summarise(d: &ReportData) -> Summary {
    let mut s = Summary::default();
    let onset = d.driver_bar.iter().find(|p| p.1 > BRAKING_BAR).map(|p| p.0);
    s.onset_s = onset;
    for k in 0..4 {
        s.intervening_s[k] = d.intervening[k].iter().map(|(a, b)| b - a).sum();
    }
    let Some(t_on) = onset else { return s };
    let speed = if d.v_ref.is_empty() {
        &d.ground
    } else {
        &d.v_ref
    };
    s.v_onset_mps = speed.iter().find(|p| p.0 >= t_on).map(|p| p.1);
    s.stop_s = speed
        .iter()
        .find(|p| p.0 > t_on && p.1 < STOPPED_MPS)
        .map(|p| p.0);
    if let Some(stop) = s.stop_s {
        s.stop_distance_m = Some(distance(speed, t_on, stop));
        if !d.ground.is_empty() && !d.v_ref.is_empty() {
            let g_stop = d
                .ground
                .iter()
                .find(|p| p.0 > t_on && p.1 < STOPPED_MPS)
                .map(|p| p.0);
            s.stop_distance_ground_m = g_stop.map(|gs| distance(&d.ground, t_on, gs));
        }
    }
    s
}

/// Builds the page from a capture: [`collect`] then [`render`].
pub fn build(
    r: &Resolved,
    cap: &Capture,
    source: &str,
    config: &str,
) -> Result<String, ReportError> {
    let d = collect(r, cap, source, config)?;
    render(&d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_and_intervals() {
        let v: Series = vec![(0.0, 10.0), (1.0, 10.0), (2.0, 0.0)];
        assert!((distance(&v, 0.0, 2.0) - 15.0).abs() < 1e-12);
        assert!((distance(&v, 0.5, 1.0) - 5.0).abs() < 1e-12);
        let t = [0.0, 1.0, 2.0, 3.0];
        assert_eq!(
            intervals(&t, |i| i == 1 || i == 3, 4.0),
            vec![(1.0, 2.0), (3.0, 4.0)]
        );
    }
}
