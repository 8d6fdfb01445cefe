//! The quarter-car plant of the reference sheet, closed around one controller.
//!
//! ```text
//! J dω/dt = r Fz μ(λ) - Tb      m dv/dt = -Fz μ(λ)      Fz = m g
//! ```
//!
//! Integration: classic RK4 at `[sim] plant_rate_hz` (10 kHz default) or
//! finer; the plant step divides the control period exactly, so the controller
//! samples (ω, v) on plant-step boundaries and its torque is held (zero-order
//! hold) for the period, as on the real bus. The wheel equation is stiff at
//! low speed (its eigenvalue is about -r² Fz μ'(λ)/(v J)), so each plant step
//! is split further whenever that bound times the step exceeds 1; without
//! this the free-rolling wheel goes unstable below about 0.5 m/s at 10 kHz.
//! The controller gets the true vehicle speed as v_ref ("full state", as in
//! the paper); estimating it from wheel speeds is the 4-wheel simulator's job.
//! The actuator, when configured, runs at the plant step between the held
//! command and the wheel.
//! The brake is a friction brake: it cannot turn the wheel backwards, so
//! ω stays >= 0 and a locked wheel stays locked while Tb exceeds r Fz μ(1).
//!
//! Stopping: the run ends when v falls below `[sim] stop_below_mps`
//! (0.05 m/s by default). The stopping distance is the distance travelled from
//! t = 0 (brake demand applied, wheel free-rolling) to that moment,
//! interpolated within the plant step; the unsimulated rest (at most
//! 0.05² / (2 g μ) = 0.3 mm on wet cobblestone) is left out, as in the
//! sheet's re-simulation. The ideal distance v0²/(2 g μ_peak) is the
//! physical limit for a uniform road.

use super::scenario::{RoadSegment, Scenario, ScenarioError, SegmentStart};
use super::tyre::Burckhardt;
use crate::actuator::Actuator;
use crate::control::{StepInput, StepOutput, WheelController};
use serde::Serialize;

/// Speed above which a locked wheel counts towards `lock_time_s` (15 km/h).
pub const LOCK_SPEED_MPS: f64 = 15.0 / 3.6;
/// Slip above which the wheel counts as locked.
pub const LOCK_SLIP: f64 = 0.95;
/// Statistics of μ̂ skip this long after a segment starts (s).
pub const MU_SETTLE_S: f64 = 0.1;
/// Statistics (slip RMSE, μ̂, utilisation) use samples above this speed (m/s).
pub const STATS_MIN_SPEED_MPS: f64 = 1.0;

/// One control-period sample of the run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct TraceRow {
    /// Time (s).
    pub t_s: f64,
    /// Vehicle speed (m/s).
    pub v_mps: f64,
    /// Wheel circumferential speed ω r (m/s).
    pub wheel_mps: f64,
    /// True slip of the plant.
    pub slip: f64,
    /// The controller's λ̂.
    pub slip_hat: f64,
    /// The controller's μ̂.
    pub mu_hat: f64,
    /// Torque at the wheel (N m): the command with an ideal actuator, else
    /// the actuator's output at the sample.
    pub torque_nm: f64,
    /// Distance travelled (m).
    pub distance_m: f64,
    /// Torque the controller commanded (N m).
    pub command_nm: f64,
    /// The controller's slip reference.
    pub slip_ref: f64,
}

/// μ̂ statistics over one road segment.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SegmentStats {
    /// Surface name or coefficients.
    pub surface: String,
    /// Time the segment became active (s); None if never reached.
    pub start_s: Option<f64>,
    /// Peak friction of the segment.
    pub mu_peak: f64,
    /// Mean μ̂ from 0.1 s after the segment starts while v > 1 m/s.
    pub mu_hat_mean: Option<f64>,
    /// Standard deviation of μ̂ over the same samples.
    pub mu_hat_std: Option<f64>,
    /// Mean true μ(λ) over the same samples.
    pub mu_mean: Option<f64>,
    /// Number of samples.
    pub samples: usize,
}

/// The summary metrics of a run (`absd sim --json`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Metrics {
    /// Controller kind.
    pub controller: String,
    /// Distance from t = 0 until v < stop_below_mps (m).
    pub stopping_distance_m: f64,
    /// Time until v < stop_below_mps (s).
    pub stopping_time_s: f64,
    /// False when max_time_s ran out first.
    pub stopped: bool,
    /// v0^2/(2 g μ_peak) for a uniform road, else None (null).
    pub ideal_distance_m: Option<f64>,
    /// stopping / ideal distance.
    pub ratio: Option<f64>,
    /// RMS of (slip - slip_ref) over samples with v > 1 m/s (None for
    /// controllers without a slip reference).
    pub slip_rmse: Option<f64>,
    /// Time with v > 15 km/h and slip > 0.95 (s).
    pub lock_time_s: f64,
    /// Mean μ(λ)/μ_peak of the active segment over samples with v > 1 m/s
    /// (adhesion utilisation).
    pub mu_utilisation: f64,
    /// Mean slip reference over samples with v > 1 m/s.
    pub slip_ref_mean: f64,
    /// μ̂ per road segment.
    pub segments: Vec<SegmentStats>,
}

/// Metrics plus traces of a run.
#[derive(Clone, Debug)]
pub struct SimResult {
    /// Summary.
    pub metrics: Metrics,
    /// One row per control period.
    pub trace: Vec<TraceRow>,
}

#[derive(Clone, Copy)]
struct Plant {
    m: f64,
    r: f64,
    j: f64,
    fz: f64,
}

#[derive(Clone, Copy)]
struct State {
    v: f64,
    omega: f64,
    x: f64,
}

impl Plant {
    #[inline]
    fn slip(&self, v: f64, omega: f64) -> f64 {
        if v <= 1e-6 {
            0.0
        } else {
            ((v - omega * self.r) / v).clamp(-1.0, 1.0)
        }
    }

    #[inline]
    fn deriv(&self, s: State, tb: f64, road: &Burckhardt) -> State {
        let v = s.v.max(0.0);
        let omega = s.omega.max(0.0);
        let fx = self.fz * road.mu(self.slip(v, omega));
        let net = self.r * fx - tb;
        let domega = if omega <= 0.0 && net < 0.0 {
            0.0
        } else {
            net / self.j
        };
        let dv = if v <= 0.0 { 0.0 } else { -fx / self.m };
        State {
            v: dv,
            omega: domega,
            x: v,
        }
    }

    fn rk4(&self, s: State, tb: f64, road: &Burckhardt, h: f64) -> State {
        let add = |a: State, k: State, f: f64| State {
            v: a.v + f * k.v,
            omega: a.omega + f * k.omega,
            x: a.x + f * k.x,
        };
        let k1 = self.deriv(s, tb, road);
        let k2 = self.deriv(add(s, k1, h / 2.0), tb, road);
        let k3 = self.deriv(add(s, k2, h / 2.0), tb, road);
        let k4 = self.deriv(add(s, k3, h), tb, road);
        State {
            v: (s.v + h / 6.0 * (k1.v + 2.0 * k2.v + 2.0 * k3.v + k4.v)).max(0.0),
            omega: (s.omega + h / 6.0 * (k1.omega + 2.0 * k2.omega + 2.0 * k3.omega + k4.omega))
                .max(0.0),
            x: s.x + h / 6.0 * (k1.x + 2.0 * k2.x + 2.0 * k3.x + k4.x),
        }
    }
}

fn active_segment(road: &[RoadSegment], t: f64, x: f64) -> usize {
    let mut idx = 0;
    for (i, r) in road.iter().enumerate() {
        let on = match r.start {
            SegmentStart::Begin => true,
            SegmentStart::Time(t0) => t >= t0,
            SegmentStart::Distance(d0) => x >= d0,
        };
        if on {
            idx = i;
        }
    }
    idx
}

#[derive(Default, Clone, Copy)]
struct Acc {
    n: usize,
    mu_hat: f64,
    mu_hat2: f64,
    mu: f64,
}

/// Runs the scenario; fails only if it is invalid.
pub fn run(sc: &Scenario) -> Result<SimResult, ScenarioError> {
    run_with(sc, true)
}

/// Runs the scenario, recording traces only if `trace` (faster for sweeps).
pub fn run_with(sc: &Scenario, trace: bool) -> Result<SimResult, ScenarioError> {
    sc.validate("scenario")?;
    let params = sc.wheel_params();
    let mut ctl =
        sc.controller
            .build(params, sc.period_s)
            .map_err(|source| ScenarioError::Controller {
                origin: "scenario".into(),
                source,
            })?;
    let h = sc.plant_step_s();
    let mut act = scenario_actuator(sc, h)?;
    let plant = Plant {
        m: sc.vehicle.mass_kg,
        r: sc.vehicle.wheel_radius_m,
        j: sc.vehicle.wheel_inertia_kgm2,
        fz: sc.vehicle.normal_load_n(),
    };
    let max_slope = sc
        .road
        .iter()
        .map(|r| r.curve.max_slope())
        .fold(0.0, f64::max);
    let mut plant_run = PlantRun {
        sc,
        plant,
        h,
        n_sub: sc.substeps(),
        stiff_num: plant.r * plant.r * plant.fz * max_slope / plant.j,
        st: State {
            v: sc.initial_speed_mps,
            omega: sc.initial_speed_mps / plant.r,
            x: 0.0,
        },
        t: 0.0,
        plant_steps: 0,
    };
    let mut rows = Vec::new();
    let mut stats = RunStats::new(sc.road.len());
    let mut stop: Option<(f64, f64)> = None;
    let steps_max = (sc.sim.max_time_s / sc.period_s).ceil() as usize;

    for _ in 0..steps_max {
        let (t, st) = (plant_run.t, plant_run.st);
        let seg = active_segment(&sc.road, t, st.x);
        if stats.seg_start[seg].is_none() {
            stats.seg_start[seg] = Some(t);
        }
        let driver = sc.driver.demand(t);
        let out = ctl.step(&StepInput {
            omega_radps: st.omega,
            v_ref_mps: st.v,
            driver_torque_nm: driver,
            dt_s: sc.period_s,
            load_ratio: 0.0,
            slip_ref_max: 0.0,
            held: false,
        });
        let slip = plant.slip(st.v, st.omega);
        if trace {
            rows.push(TraceRow {
                t_s: t,
                v_mps: st.v,
                wheel_mps: st.omega * plant.r,
                slip,
                slip_hat: out.slip_hat,
                mu_hat: out.mu_hat,
                torque_nm: act.as_ref().map_or(out.torque_nm, |a| a.applied()),
                distance_m: st.x,
                command_nm: out.torque_nm,
                slip_ref: out.slip_ref,
            });
        }
        stats.sample(sc, seg, t, st.v, slip, &out);
        stop = plant_run.hold_period(&mut act, out.torque_nm);
        if stop.is_some() {
            break;
        }
    }
    let (dist, time, stopped) = match stop {
        Some((x, t)) => (x, t, true),
        None => (plant_run.st.x, plant_run.t, false),
    };
    Ok(SimResult {
        metrics: stats.metrics(sc, dist, time, stopped),
        trace: rows,
    })
}

/// The scenario's actuator, or None for an ideal one (the command is the wheel's torque).
fn scenario_actuator(sc: &Scenario, h: f64) -> Result<Option<Actuator>, ScenarioError> {
    Ok(match &sc.actuator {
        Some(a) if !a.is_ideal() => {
            Some(
                Actuator::new(a, h, 0.0).map_err(|source| ScenarioError::Actuator {
                    origin: "scenario".into(),
                    source,
                })?,
            )
        }
        _ => None,
    })
}

/// The plant's side of a run: its state and clock, advanced one control period at a time.
struct PlantRun<'a> {
    sc: &'a Scenario,
    plant: Plant,
    /// Plant step (s).
    h: f64,
    /// Plant steps per control period.
    n_sub: usize,
    /// r² Fz max μ'(λ) / J: the stiffness bound before dividing by v.
    stiff_num: f64,
    st: State,
    t: f64,
    plant_steps: u64,
}

impl PlantRun<'_> {
    /// One control period with `torque_nm` held: the plant steps (each split further where the
    /// wheel equation is stiff), the actuator between; Some((x, t)) at the stop crossing.
    fn hold_period(&mut self, act: &mut Option<Actuator>, torque_nm: f64) -> Option<(f64, f64)> {
        let sc = self.sc;
        let h = self.h;
        for _ in 0..self.n_sub {
            let seg = active_segment(&sc.road, self.t, self.st.x);
            let curve = sc.road[seg].curve;
            let applied = match act.as_mut() {
                Some(a) => a.step(torque_nm),
                None => torque_nm,
            };
            let k = self.stiff_num / self.st.v.max(0.01);
            let n = ((h * k).ceil() as usize).clamp(1, 1000);
            let hh = h / n as f64;
            let before = self.st;
            for _ in 0..n {
                self.st = self.plant.rk4(self.st, applied, &curve, hh);
            }
            self.plant_steps += 1;
            // From the step count, not by summing h: segment switches by time
            // then happen on the exact step, not one step late after rounding.
            self.t = self.plant_steps as f64 * h;
            let st = self.st;
            if st.v < sc.sim.stop_below_mps {
                // Linear interpolation to the crossing within this step.
                let f = ((before.v - sc.sim.stop_below_mps) / (before.v - st.v)).clamp(0.0, 1.0);
                let tc = self.t - h + f * h;
                let xc = before.x + f * (st.x - before.x);
                return Some((xc, tc));
            }
        }
        None
    }
}

/// The running sums the metrics are made from, sampled once per control period.
struct RunStats {
    /// When each road segment became active.
    seg_start: Vec<Option<f64>>,
    seg_acc: Vec<Acc>,
    n_stats: usize,
    se: f64,
    n_ref: usize,
    util: f64,
    ref_sum: f64,
    lock_time: f64,
}

impl RunStats {
    /// Empty sums for a road of `segments` segments, the first active from t = 0.
    fn new(segments: usize) -> RunStats {
        let mut seg_start: Vec<Option<f64>> = vec![None; segments];
        seg_start[0] = Some(0.0);
        RunStats {
            seg_start,
            seg_acc: vec![Acc::default(); segments],
            n_stats: 0,
            se: 0.0,
            n_ref: 0,
            util: 0.0,
            ref_sum: 0.0,
            lock_time: 0.0,
        }
    }

    /// One control-period sample: lock time, utilisation, slip error and the segment's μ̂.
    fn sample(&mut self, sc: &Scenario, seg: usize, t: f64, v: f64, slip: f64, out: &StepOutput) {
        let road = &sc.road[seg];
        if v > LOCK_SPEED_MPS && slip > LOCK_SLIP {
            self.lock_time += sc.period_s;
        }
        if v > STATS_MIN_SPEED_MPS {
            self.n_stats += 1;
            self.util += road.curve.mu(slip) / road.curve.peak().1;
            if out.slip_ref > 0.0 {
                self.n_ref += 1;
                self.se += (slip - out.slip_ref).powi(2);
                self.ref_sum += out.slip_ref;
            }
            if self.seg_start[seg].is_some_and(|t0| t - t0 >= MU_SETTLE_S) {
                let a = &mut self.seg_acc[seg];
                a.n += 1;
                a.mu_hat += out.mu_hat;
                a.mu_hat2 += out.mu_hat * out.mu_hat;
                a.mu += road.curve.mu(slip);
            }
        }
    }

    /// The run's summary from the sums and where (and whether) it stopped.
    fn metrics(&self, sc: &Scenario, dist: f64, time: f64, stopped: bool) -> Metrics {
        let ideal = sc.ideal_distance_m();
        let segments = sc
            .road
            .iter()
            .zip(&self.seg_acc)
            .zip(&self.seg_start)
            .map(|((r, a), start)| {
                let n = a.n as f64;
                let mean = (a.n > 0).then(|| a.mu_hat / n);
                SegmentStats {
                    surface: r.label(),
                    start_s: *start,
                    mu_peak: r.curve.peak().1,
                    mu_hat_mean: mean,
                    mu_hat_std: mean.map(|m| (a.mu_hat2 / n - m * m).max(0.0).sqrt()),
                    mu_mean: (a.n > 0).then(|| a.mu / n),
                    samples: a.n,
                }
            })
            .collect();
        Metrics {
            controller: sc.controller.kind().to_string(),
            stopping_distance_m: dist,
            stopping_time_s: time,
            stopped,
            ideal_distance_m: ideal,
            ratio: ideal.map(|i| dist / i),
            slip_rmse: (self.n_ref > 0).then(|| (self.se / self.n_ref as f64).sqrt()),
            lock_time_s: self.lock_time,
            mu_utilisation: if self.n_stats > 0 {
                self.util / self.n_stats as f64
            } else {
                0.0
            },
            slip_ref_mean: if self.n_ref > 0 {
                self.ref_sum / self.n_ref as f64
            } else {
                0.0
            },
            segments,
        }
    }
}

/// Writes the traces as CSV with the columns
/// `t_s,v_mps,wheel_mps,slip,slip_hat,mu_hat,torque_nm,distance_m`.
pub fn write_csv(rows: &[TraceRow], mut w: impl std::io::Write) -> std::io::Result<()> {
    writeln!(
        w,
        "t_s,v_mps,wheel_mps,slip,slip_hat,mu_hat,torque_nm,distance_m"
    )?;
    for r in rows {
        writeln!(
            w,
            "{:.4},{:.6},{:.6},{:.6},{:.6},{:.6},{:.3},{:.6}",
            r.t_s, r.v_mps, r.wheel_mps, r.slip, r.slip_hat, r.mu_hat, r.torque_nm, r.distance_m
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::{ConstantTorqueConfig, ControllerConfig};
    use crate::sim::tyre::Surface;

    #[test]
    fn free_rolling_wheel_without_brake_keeps_its_speed() {
        let mut sc = Scenario::paper(
            Surface::DryAsphalt,
            ControllerConfig::ConstantTorque(ConstantTorqueConfig { torque_nm: 0.0 }),
        );
        sc.sim.max_time_s = 0.5;
        let r = run(&sc).unwrap();
        assert!(!r.metrics.stopped);
        let last = r.trace.last().unwrap();
        assert!((last.v_mps - 10.0).abs() < 1e-9, "{last:?}");
        assert!((last.distance_m - 10.0 * last.t_s).abs() < 1e-6, "{last:?}");
    }

    /// The adaptive reference moves in steps, and an actuator-aware law
    /// under control must not answer a step's feed-forward impulse with the
    /// driver's torque for one period (a one-step release to conventional
    /// braking, seen on the e2e fault stop as RR at the driver's 150 bar
    /// between two controlled commands). Counted over the controlled part of
    /// a stop on each road: with the impulse passed through, 5-10 per second
    /// of control (dry 6, wet 12, wet cobblestone 13, snow 28); with the
    /// rule, 0-2.4 per second (2, 0, 3, 8): those left come after a large
    /// step (the onset scan, a friction jump's restart), where the feedback
    /// alone asks for the driver's torque.
    #[test]
    fn a_reference_step_is_no_one_step_release_to_the_driver() {
        use crate::actuator::ActuatorConfig;
        use crate::control::{SlipRef, TwoTimeScaleConfig};
        for surface in [
            Surface::DryAsphalt,
            Surface::WetAsphalt,
            Surface::CobblestoneWet,
            Surface::Snow,
        ] {
            let law = TwoTimeScaleConfig {
                slip_ref: SlipRef::Adaptive,
                actuator_aware: true,
                ..TwoTimeScaleConfig::default()
            };
            let mut sc = Scenario::paper(surface, ControllerConfig::TwoTimeScale(law));
            sc.actuator = Some(ActuatorConfig {
                lag_s: 0.010,
                dead_time_s: 0.0,
                rise_rate_nm_per_s: Some(20_000.0),
                fall_rate_nm_per_s: Some(30_000.0),
                min_torque_nm: 0.0,
                max_torque_nm: None,
            });
            let r = run_with(&sc, true).unwrap();
            let driver = sc.driver.torque_nm;
            let tr = &r.trace;
            let first = tr
                .iter()
                .position(|x| x.command_nm < driver - 1.0)
                .expect("never controlled");
            let ends = tr
                .iter()
                .rposition(|x| x.command_nm < driver - 1.0)
                .unwrap();
            let releases: Vec<f64> = (first + 1..ends)
                .filter(|&i| {
                    tr[i].command_nm >= driver - 1e-9
                        && tr[i - 1].command_nm < driver - 1.0
                        && tr[i + 1].command_nm < driver - 1.0
                })
                .map(|i| tr[i].t_s)
                .collect();
            let per_s = releases.len() as f64 / (tr[ends].t_s - tr[first].t_s);
            assert!(
                per_s < 3.0,
                "{surface:?}: {per_s:.1} one-step releases per second of control, at {releases:?} s"
            );
        }
    }
}
