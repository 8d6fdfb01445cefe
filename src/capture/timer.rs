//! The control deadlines of a `trigger = "timer"` run, reconstructed from a capture of it.
//!
//! Why this is needed and what it can do: in timer mode the daemon steps on its own
//! CLOCK_MONOTONIC deadlines, which no capture holds. What a capture does hold is when absd's
//! command and status frames left, a few microseconds after their step's deadline. Their times
//! modulo the period therefore cluster just after the deadlines' phase; the grid of deadlines
//! follows, and every frame of absd's belongs to the deadline before it. A grid point with
//! nothing recorded while absd was sending a command every period is a missed deadline (an
//! overrun: the daemon skips it); elsewhere it is a step whose command was withheld. Each step
//! reads the inputs captured before its first recorded frame (or, without one, before the
//! deadline plus the median latency). What stays unknown is how long after candump saw a frame
//! absd's receive thread had published it: callers try a few receive delays.

use super::{CaptureError, Captured};
use crate::runtime::core::StepOutputs;
use crate::runtime::offline::FrameStepper;
use crate::runtime::telemetry::Event;

/// One frame of absd's in the capture.
#[derive(Clone, Copy, Debug)]
pub struct Output {
    pub line: u64,
    pub t: f64,
    pub command: bool,
}

/// One reconstructed step.
#[derive(Clone, Copy, Debug)]
pub struct Step {
    /// Index of the deadline on the grid.
    pub n: i64,
    /// Virtual time of the deadline (ns, 0 at the first).
    pub now_ns: u64,
    /// Inputs captured before this time are visible to the step.
    pub read_t: f64,
    /// Deadlines missed just before this step.
    pub missed: u64,
}

/// The reconstructed deadlines.
#[derive(Clone, Debug)]
pub struct Plan {
    pub steps: Vec<Step>,
    period_s: f64,
    /// Time of grid point 0 (a deadline).
    phase: f64,
    /// Phase relative to the first recorded frame (s).
    pub phase_s: f64,
    /// Median time from a deadline to its first recorded frame (s).
    pub latency_s: f64,
    pub missed: u64,
}

/// The longest silence of absd's in one timer-mode run (s): it sends its status at least every
/// interval, so longer means a restart or a broken timestamp.
pub const MAX_GAP_S: f64 = 1.0;

impl Plan {
    /// Builds the grid from absd's frames (in capture order) and the control period.
    /// `origin` names the capture in errors.
    pub fn new(outputs: &[Output], period_ns: u64, origin: &str) -> Result<Plan, CaptureError> {
        let period = period_ns.max(1) as f64 * 1e-9;
        let (Some(first), Some(last)) = (outputs.first(), outputs.last()) else {
            return Err(CaptureError::Empty {
                origin: origin.into(),
            });
        };
        for w in outputs.windows(2) {
            if w[1].t - w[0].t > MAX_GAP_S {
                return Err(CaptureError::Line {
                    origin: origin.into(),
                    line: w[1].line,
                    message: format!(
                        "{:.3} s without a frame of absd's since line {}: not one timer-mode run \
                         (absd restarted, or a broken timestamp)",
                        w[1].t - w[0].t,
                        w[0].line
                    ),
                });
            }
        }
        let (t_first, t_last) = (first.t, last.t);
        let basis: Vec<f64> = if outputs.iter().any(|o| o.command) {
            outputs.iter().filter(|o| o.command).map(|o| o.t).collect()
        } else {
            outputs.iter().map(|o| o.t).collect()
        };
        // The cluster of (t mod period) starts after the longest circular run of empty 10-us bins.
        let bins = ((period / 10e-6).round() as usize).clamp(2, 100_000);
        let mut hist = vec![0usize; bins];
        for t in &basis {
            let x = ((t - t_first) / period).rem_euclid(1.0);
            hist[((x * bins as f64) as usize).min(bins - 1)] += 1;
        }
        let (mut best_len, mut best_end, mut run) = (0, 0, 0);
        for i in 0..2 * bins {
            if hist[i % bins] == 0 {
                run += 1;
                if run > best_len {
                    (best_len, best_end) = (run, i % bins);
                }
            } else {
                run = 0;
            }
        }
        let first_bin = (best_end + 1) % bins;
        let phase = t_first + (first_bin as f64 / bins as f64) * period;
        let index = |t: f64| ((t - phase) / period).floor() as i64;
        let mut read_at = std::collections::HashMap::<i64, f64>::new();
        let mut has_cmd = std::collections::HashSet::<i64>::new();
        for o in outputs {
            let n = index(o.t);
            let e = read_at.entry(n).or_insert(o.t);
            *e = e.min(o.t);
            if o.command {
                has_cmd.insert(n);
            }
        }
        let mut lat: Vec<f64> = read_at
            .iter()
            .map(|(&n, &t)| t - (phase + n as f64 * period))
            .collect();
        lat.sort_by(f64::total_cmp);
        let latency = lat.get(lat.len() / 2).copied().unwrap_or(0.0);
        let (n0, n1) = (index(t_first), index(t_last));
        let mut steps = Vec::new();
        let (mut missed_total, mut pending, mut last_had_cmd) = (0, 0, false);
        for n in n0..=n1 {
            let recorded = read_at.get(&n).copied();
            if recorded.is_none() && last_had_cmd {
                let next_cmd = (n + 1..=n1)
                    .find(|m| read_at.contains_key(m))
                    .is_some_and(|m| has_cmd.contains(&m));
                if next_cmd {
                    pending += 1;
                    continue;
                }
            }
            let missed = std::mem::take(&mut pending);
            missed_total += missed;
            steps.push(Step {
                n,
                now_ns: ((n - n0) as u64).saturating_mul(period_ns),
                read_t: recorded.unwrap_or(phase + n as f64 * period + latency),
                missed,
            });
            last_had_cmd = has_cmd.contains(&n);
        }
        Ok(Plan {
            steps,
            period_s: period,
            phase,
            phase_s: (phase - t_first).rem_euclid(period),
            latency_s: latency,
            missed: missed_total,
        })
    }

    /// The deadline a frame captured at `t` follows.
    pub fn index(&self, t: f64) -> i64 {
        ((t - self.phase) / self.period_s).floor() as i64
    }

    /// One line for a summary.
    pub fn describe(&self) -> String {
        format!(
            "timer trigger, the capture's timestamps as the clock: {} deadlines reconstructed from \
             absd's recorded frames (median latency {:.0} us after the deadline, {} missed \
             deadlines inferred; phase {:.0} us)",
            self.steps.len(),
            self.latency_s * 1e6,
            self.missed,
            self.phase_s * 1e6
        )
    }
}

/// Runs the plan: before each step every input captured more than `delay_s` before its read
/// time is published; missed deadlines are counted as overruns, as the daemon counts them.
/// `each` sees every step's outputs, the stepper after it and the line of the last input
/// published.
pub fn replay(
    stepper: &mut FrameStepper,
    inputs: &[&Captured],
    plan: &Plan,
    delay_s: f64,
    events: &mut impl FnMut(Event),
    mut each: impl FnMut(&Step, &StepOutputs, &FrameStepper, u64),
) {
    let mut next = 0;
    let mut line = 0;
    for st in &plan.steps {
        while next < inputs.len() && inputs[next].t.unwrap_or(0.0) + delay_s < st.read_t {
            let c = inputs[next];
            stepper.publish(&c.frame, c.t.map_or(0, |t| (t.max(0.0) * 1e9) as u64));
            line = c.line;
            next += 1;
        }
        if st.missed > 0 {
            stepper
                .counters()
                .overruns
                .fetch_add(st.missed, std::sync::atomic::Ordering::Relaxed);
        }
        let out = stepper.step_at(st.now_ns, events);
        each(st, &out, stepper, line);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn out(line: u64, t: f64, command: bool) -> Output {
        Output { line, t, command }
    }

    #[test]
    fn grid_from_jittered_commands() {
        // Deadlines at 10.0005 + k ms; commands 5-80 us late; deadline 3 missed; 7-8 withheld
        // (status only at 9).
        let mut o = Vec::new();
        let late = [5e-6, 80e-6, 12e-6, 0.0, 40e-6, 7e-6, 30e-6];
        for k in 0..7u64 {
            if k == 3 {
                continue;
            }
            o.push(out(k, 10.0005 + k as f64 * 1e-3 + late[k as usize], true));
        }
        o.push(out(9, 10.0005 + 9e-3 + 20e-6, false));
        let p = Plan::new(&o, 1_000_000, "c").unwrap();
        let ns: Vec<i64> = p.steps.iter().map(|s| s.n - p.steps[0].n).collect();
        assert_eq!(ns, vec![0, 1, 2, 4, 5, 6, 7, 8, 9], "{:?}", p.steps);
        assert_eq!(p.missed, 1);
        assert_eq!(p.steps[3].missed, 1);
        assert_eq!(p.steps[3].now_ns, 4_000_000);
        assert!((p.phase_s - 0.0).abs() < 11e-6 || (p.phase_s - 1e-3).abs() < 11e-6);
    }

    #[test]
    fn a_long_silence_names_its_line() {
        let o = [out(3, 1.0, true), out(9, 1.001, true), out(12, 5.0, true)];
        let e = Plan::new(&o, 1_000_000, "cap.log").unwrap_err().to_string();
        assert!(
            e.starts_with("cap.log: line 12: 3.999 s without a frame"),
            "{e}"
        );
    }
}
