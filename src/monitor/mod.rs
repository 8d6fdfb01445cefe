//! The model behind `absd monitor`: what absd's command and status frames (and its inputs) on a
//! bus say, reduced to the text of a terminal view.
//!
//! Why a pure model: the monitor is judged by what it shows, so the whole path from frames to
//! the text of each cell is plain code (`Model::feed`, `Model::view`) that tests drive from a
//! recorded capture; [`ui`] only lays the [`View`] out with ratatui, and the binary only reads a
//! socket or a file and redraws. The model never sends: it has no transmit half to send with.
//!
//! Everything is read the way the configuration maps it (see [`crate::capture::observe`]); the
//! counters shown are absd's own (CNT_RX_REJECTED and CNT_OVERRUN of status page 0), beside the
//! frames this monitor itself saw fail their CRC, length or alive counter; on a real port, the
//! controller's state from the error frames its own socket receives (bus-off, error-passive...).

pub mod ui;

use crate::can_io::bus_state::{class as bus_class, BusState, ErrorFrame};
use crate::capture::observe::{
    mode_name, wheel_state_name, CommandObs, Faults, Observation, Observer, StatusObs,
};
use crate::config::resolve::Resolved;
use crate::config::WHEEL_NAMES;
use crate::frame::Frame;
use std::collections::VecDeque;

/// Window over which rates are counted (s).
pub const RATE_WINDOW_S: f64 = 1.0;
/// Status older than this is shown as stale (s): ten missed status bursts at 10 ms.
pub const STALE_S: f64 = 0.1;

#[derive(Clone, Copy, Debug, Default)]
struct WheelState {
    state: Option<u8>,
    slip: Option<f64>,
    mu: Option<f64>,
    fault: bool,
}

/// Frames per stream over the last [`RATE_WINDOW_S`].
#[derive(Clone, Debug, Default)]
struct Rate {
    times: VecDeque<f64>,
    total: u64,
}

impl Rate {
    fn hit(&mut self, t: f64) {
        self.times.push_back(t);
        self.total += 1;
    }
    fn per_s(&mut self, now: f64) -> f64 {
        while self
            .times
            .front()
            .is_some_and(|&x| x <= now - RATE_WINDOW_S)
        {
            self.times.pop_front();
        }
        self.times.len() as f64 / RATE_WINDOW_S
    }
}

/// The monitor's state, fed frame by frame.
pub struct Model {
    obs: Observer,
    source: String,
    now: Option<f64>,
    t0: Option<f64>,
    wheels: [WheelState; 4],
    command: Option<CommandObs>,
    mode: Option<u8>,
    faults: Faults,
    cnt_overrun: Option<u32>,
    cnt_rx_rejected: Option<u32>,
    input_rates: Vec<Rate>,
    input_bad: Vec<u64>,
    command_rate: Rate,
    command_bad: u64,
    status_rate: Rate,
    status_bad: u64,
    last_status: Option<f64>,
    fault_memory: FaultMemoryView,
    bus: BusSeen,
}

/// The controller's error frames as this monitor's socket receives them
/// (vcan sends none: the line shows only once one came).
#[derive(Clone, Copy, Debug, Default)]
struct BusSeen {
    state: BusState,
    frames: u64,
    tx_timeouts: u64,
    lost_arbitration: u64,
    overflows: u64,
    restarts: u64,
}

/// The state as `ip -details link` spells it.
fn bus_state_name(s: BusState) -> &'static str {
    match s {
        BusState::Active => "ERROR-ACTIVE",
        BusState::Warning => "ERROR-WARNING",
        BusState::Passive => "ERROR-PASSIVE",
        BusState::Off => "BUS-OFF",
    }
}

/// Confirmed DTCs listed one a line; the rest are counted.
const MAX_DTC_LINES: usize = 6;

/// What the monitor was told of the fault memory stored on this box (the
/// caller reads the file: the model does no I/O).
#[derive(Clone, Debug, Default, PartialEq)]
pub enum FaultMemoryView {
    /// Not read (a capture, or the memory is off): no line.
    #[default]
    NotRead,
    /// Read from `dir`: the confirmed DTCs, one text each.
    Read { dir: String, confirmed: Vec<String> },
    /// `dir` could not be read, and why.
    Unreadable { dir: String, error: String },
}

/// What the terminal shows, as text.
#[derive(Clone, Debug, PartialEq)]
pub struct View {
    pub title: String,
    /// Column headings of the wheel table.
    pub header: Vec<String>,
    /// One row per wheel, FL FR RL RR.
    pub wheels: Vec<Vec<String>>,
    /// Lines under the table: mode and faults, counters, rates.
    pub lines: Vec<String>,
    /// True when the status frames are stale or absent (the view draws a warning colour).
    pub stale: bool,
}

fn num(x: Option<f64>, prec: usize) -> String {
    match x {
        Some(v) if v.is_finite() => format!("{v:.prec$}"),
        _ => "–".into(),
    }
}

impl Model {
    /// A model for the buses `r` describes; `source` names the interface or file in the title.
    pub fn new(r: &Resolved, source: &str) -> Self {
        let n = r.plan.slots.len();
        Model {
            obs: Observer::new(r),
            source: source.into(),
            now: None,
            t0: None,
            wheels: [WheelState::default(); 4],
            command: None,
            mode: None,
            faults: Faults::default(),
            cnt_overrun: None,
            cnt_rx_rejected: None,
            input_rates: vec![Rate::default(); n],
            input_bad: vec![0; n],
            command_rate: Rate::default(),
            command_bad: 0,
            status_rate: Rate::default(),
            status_bad: 0,
            last_status: None,
            fault_memory: FaultMemoryView::NotRead,
            bus: BusSeen::default(),
        }
    }

    /// One error frame of the controller this monitor reads from (the
    /// state it names, and the kinds counted).
    pub fn bus_error(&mut self, e: &ErrorFrame) {
        let b = &mut self.bus;
        b.state = e.state_after(b.state);
        b.frames += 1;
        b.tx_timeouts += u64::from(e.tx_timeout());
        b.lost_arbitration += u64::from(e.lost_arbitration());
        b.overflows += u64::from(e.overflow());
        b.restarts += u64::from(e.class & bus_class::RESTARTED != 0);
    }

    /// The stored fault memory as last read.
    pub fn set_fault_memory(&mut self, v: FaultMemoryView) {
        self.fault_memory = v;
    }

    /// One frame received at `t` seconds (any clock, as long as it is one clock throughout).
    pub fn feed(&mut self, t: f64, f: &Frame) {
        self.t0.get_or_insert(t);
        self.now = Some(self.now.map_or(t, |n| n.max(t)));
        match self.obs.observe(f) {
            Observation::Input { slot } => self.input_rates[slot].hit(t),
            Observation::InputRejected { slot, .. } => {
                self.input_rates[slot].hit(t);
                self.input_bad[slot] += 1;
            }
            Observation::Command(c) => {
                self.command_rate.hit(t);
                if c.intact {
                    self.command = Some(c);
                } else {
                    self.command_bad += 1;
                }
            }
            Observation::Status(s) => {
                self.status_rate.hit(t);
                self.last_status = Some(t);
                match s {
                    StatusObs::State(st) => {
                        self.mode = Some(st.mode);
                        self.faults = st.faults;
                        self.cnt_overrun = Some(st.cnt_overrun);
                        self.cnt_rx_rejected = Some(st.cnt_rx_rejected);
                        for k in 0..4 {
                            self.wheels[k].state = Some(st.wheel_state[k]);
                            self.wheels[k].fault = st.faults.wss[k];
                        }
                    }
                    StatusObs::Slip(s) => (0..4).for_each(|k| self.wheels[k].slip = Some(s[k])),
                    StatusObs::Mu(m) => (0..4).for_each(|k| self.wheels[k].mu = Some(m[k])),
                    StatusObs::Bad => self.status_bad += 1,
                }
            }
            Observation::Other => {}
        }
    }

    /// Advances the clock without a frame (a quiet bus), so rates fall and staleness shows.
    pub fn tick(&mut self, now: f64) {
        self.now = Some(self.now.map_or(now, |n| n.max(now)));
    }

    /// The text of every cell at the current time.
    pub fn view(&mut self) -> View {
        let r = self.obs.resolved();
        let now = self.now.unwrap_or(0.0);
        let since = self.t0.map_or(0.0, |t0| now - t0);
        let driver = self.obs.input(r.plan.driver_pressure);
        let radius: [f64; 4] = {
            let w = r.config.wheels.as_array();
            [w[0].radius_m, w[1].radius_m, w[2].radius_m, w[3].radius_m]
        };
        let speeds: [f64; 4] =
            std::array::from_fn(|k| self.obs.input(r.plan.wheels[k]) * radius[k]);
        let header = [
            "wheel",
            "state",
            "km/h",
            "slip",
            "μ̂",
            "cmd bar",
            "driver bar",
            "ABS",
            "fault",
        ]
        .map(String::from)
        .to_vec();
        let wheels = (0..4)
            .map(|k| {
                let w = self.wheels[k];
                let c = self.command;
                vec![
                    WHEEL_NAMES[k].to_uppercase(),
                    w.state.map_or("–", wheel_state_name).to_string(),
                    num(speeds[k].is_finite().then_some(speeds[k] * 3.6), 1),
                    num(w.slip, 3),
                    num(w.mu, 3),
                    num(c.map(|c| c.pressure_bar[k]), 1),
                    num(driver.is_finite().then_some(driver), 1),
                    c.map_or("–", |c| if c.abs[k] { "on" } else { "off" })
                        .to_string(),
                    if w.state.is_none() {
                        "–".into()
                    } else if w.fault {
                        "WSS".into()
                    } else {
                        "ok".into()
                    },
                ]
            })
            .collect();
        let stale = self.last_status.is_none_or(|t| now - t > STALE_S);
        let mut lines = Vec::new();
        let faults = self.faults.names();
        lines.push(format!(
            "mode {}   faults: {}",
            self.mode.map_or("–", mode_name),
            if self.mode.is_none() {
                "–".to_string()
            } else if faults.is_empty() {
                "none".to_string()
            } else {
                faults.join(" ")
            }
        ));
        lines.push(format!(
            "absd counters: rejected frames {}   overruns {}",
            self.cnt_rx_rejected.map_or("–".into(), |c| c.to_string()),
            self.cnt_overrun.map_or("–".into(), |c| c.to_string()),
        ));
        let mut rates = Vec::new();
        for (k, s) in r.plan.slots.iter().enumerate() {
            rates.push(format!(
                "{} {:.0}/s",
                s.name,
                self.input_rates[k].per_s(now)
            ));
        }
        lines.push(format!("inputs: {}", rates.join("   ")));
        lines.push(format!(
            "outputs: commands {:.0}/s   status {:.0}/s",
            self.command_rate.per_s(now),
            self.status_rate.per_s(now)
        ));
        let bad: u64 = self.input_bad.iter().sum();
        lines.push(format!(
            "seen failing CRC/length/counter here: inputs {bad}   commands {}   status {}",
            self.command_bad, self.status_bad
        ));
        if self.bus.frames > 0 {
            let b = self.bus;
            lines.push(format!(
                "CAN controller (error frames here): {}   error frames {}   tx timeouts {}   lost arbitration {}   overflows {}   restarts {}",
                bus_state_name(b.state),
                b.frames,
                b.tx_timeouts,
                b.lost_arbitration,
                b.overflows,
                b.restarts
            ));
        }
        match &self.fault_memory {
            FaultMemoryView::NotRead => {}
            FaultMemoryView::Read { dir, confirmed } => {
                lines.push(format!(
                    "fault memory ({dir}): confirmed DTCs: {}",
                    if confirmed.is_empty() {
                        "none".to_string()
                    } else {
                        confirmed.len().to_string()
                    }
                ));
                for c in confirmed.iter().take(MAX_DTC_LINES) {
                    lines.push(format!("  {c}"));
                }
                if confirmed.len() > MAX_DTC_LINES {
                    lines.push(format!(
                        "  and {} more (absd dtc --state-dir {dir})",
                        confirmed.len() - MAX_DTC_LINES
                    ));
                }
            }
            FaultMemoryView::Unreadable { dir, error } => {
                lines.push(format!("fault memory ({dir}): not read: {error}"))
            }
        }
        if stale {
            lines.push(match self.last_status {
                None => "no ABS status frame seen yet".into(),
                Some(t) => format!("no ABS status frame for {:.1} s", now - t),
            });
        }
        View {
            title: format!(
                " absd monitor: {}   t = {since:.3} s   (read only) ",
                self.source
            ),
            header,
            wheels,
            lines,
            stale,
        }
    }
}
