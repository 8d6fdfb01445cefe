//! One control step, as a plain struct the loop thread, the tests and the
//! benchmark all drive the same way: read the snapshot, supervise, estimate
//! the reference speed, run the four controllers, build the command frame
//! (and every status interval the status pages).
//!
//! The safety rules live here and nowhere else:
//! - a wheel's command is min(controller, driver): the controller already
//!   guarantees torque <= driver torque, and the pressure is clamped again
//!   after conversion, so no rounding or unit error can brake harder than
//!   the driver;
//! - a wheel whose speed is not usable gets the driver's pressure, flag 0;
//! - without a usable driver demand no command is built at all, so the brake
//!   system falls back to conventional braking by its own timeout; the
//!   status frames keep going out and report why;
//! - nor while a frame of the driver's message rejected for its alive
//!   counter is newer than the demand held (`Core::doubt_driver`): its
//!   value may be the real one, and lower;
//! - during shutdown hand-back, commands equal the driver's demand;
//! - an input whose message is compromised (flood, second sender, sender
//!   change, failed authentication: `supervisor::integrity`) is lost, in
//!   the step its evidence arrives: the receive thread counts a frame before
//!   it publishes the frame's values, and this step reads the values first
//!   and the counters after them.
//!
//! Time is an argument (`now_ns`): the loop passes CLOCK_MONOTONIC in timer
//! mode and step count x period in frame mode, which makes lockstep runs
//! independent of machine speed. A sample's own time is its arrival stamp in
//! timer mode (clamped to the step's time): a backlog read in one burst, or a
//! loop that ran late, must not turn the spacing of samples into a jump of
//! the wheel or of the driver's pressure. In frame mode it is the step's
//! time, so that results depend on the frames alone. Timeouts in timer mode
//! count a silence only as far as the receive thread has read (the
//! snapshot's horizon, `InputMonitor::update_read`): on one busy core the
//! loop can run while a frame that came in time still waits in the socket,
//! and that is not a lost sensor (measured in the QEMU guest: all four
//! wheels timed out mid-stop in 2 of 4 opposite-μ runs, with frames 3-4 ms
//! apart and a 5 ms timeout).

use super::actuator_test::{ActuatorTest, Conditions};
use super::snapshot::Snapshot;
use super::telemetry::{Counters, Event, InputId};
use crate::config::Resolved;
use crate::control::{Controller, CrossWheel, StepInput, StepOutput, WheelController, WheelParams};
use crate::dbc::{E2eSpec, SecOcSpec, SignalCodec};
use crate::diag::memory::LiveValues;
use crate::estimate::{BrakeGain, GainSample, RefSpeedInput, ReferenceSpeed};
use crate::frame::{make_id, Frame};
use crate::plan::{CommandSpec, InputRef, StatusSpec, MAX_SLOTS, MAX_VALUES};
use crate::protection::secoc::Authenticator;
use crate::supervisor::integrity::{IntegrityEvent, IntegrityMonitor, IntegritySpec, StreamCounts};
use crate::supervisor::wheel_sensor::{self, Verdict as WheelVerdict};
use crate::supervisor::{
    in_range, Compromise, DriverBounds, DriverPlausibility, FaultReason, InputMonitor, InputState,
    Sample, SensorFault, Transition, WheelSensor,
};
use crate::uds::routine::STANDSTILL_MPS;
use std::sync::atomic::Ordering::Relaxed;

/// The most steps in a row a wheel speed counts as held (64 ms at
/// 1 kHz: longer than a 50 Hz car's cycle and a tone ring's dropout).
pub const MAX_HELD_STEPS: u32 = 64;

/// Largest plausible yaw rate (rad/s; a car spinning at 2.5 turns/s).
const MAX_YAW_RATE: f64 = 16.0;

/// ABS_MODE values.
pub const MODE_STANDBY: u8 = 0;
pub const MODE_ACTIVE: u8 = 1;
pub const MODE_DEGRADED: u8 = 2;
pub const MODE_PASSIVE: u8 = 3;

/// The latches and totals a status page took when it was built.
#[derive(Clone, Copy, Debug)]
struct StatusTaken {
    bus: bool,
    overrun: bool,
    reject: bool,
    integrity: bool,
    auth_failures: u64,
    overruns: u64,
    rejects: u64,
}

/// Per-step context from the loop.
#[derive(Clone, Copy, Debug, Default)]
pub struct StepContext {
    /// A transmit half is available and the bus is believed up.
    pub bus_up: bool,
    /// Bus errors / reopen since the last status (latched by the receive side).
    pub bus_fault: bool,
    /// Hand the brakes back to the driver (shutdown).
    pub handback: bool,
    /// Missed periods so far (for status).
    pub overruns_total: u64,
    /// Rejected input frames so far (for status).
    pub rx_rejected_total: u64,
    /// The UDS tester's latest actuator-test request word
    /// (`uds::routine::Cell::request_word`; 0: none).
    pub routine_request: u32,
}

impl StepContext {
    /// The context of a step on a bus in this state, with the totals so far
    /// (missed periods, rejected input frames and implausible samples) from
    /// `counters`: built the same way by the daemon's loop and by
    /// `runtime::offline`, so that the two cannot drift apart.
    pub fn with_totals(
        counters: &Counters,
        bus_up: bool,
        bus_fault: bool,
        handback: bool,
    ) -> StepContext {
        StepContext {
            bus_up,
            bus_fault,
            handback,
            overruns_total: counters.overruns.load(Relaxed),
            rx_rejected_total: counters.rx_rejected(),
            routine_request: counters.routine.request_word(),
        }
    }
}

/// What a step produced.
#[derive(Clone, Copy, Debug, Default)]
pub struct StepOutputs {
    /// The command frame (None: withheld because the driver demand is
    /// unknown, or in doubt after a counter break of its message).
    pub command: Option<Frame>,
    /// Status pages to send after the command, in order.
    pub status: [Option<Frame>; 4],
    /// Whether the status pages were due (they were built) this step.
    pub status_due: bool,
    /// The actuator test's status word (`uds::routine::Status::to_word`),
    /// for `uds::routine::Cell::publish`.
    pub routine_status: u32,
}

/// The decision per wheel, kept for status and tests.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WheelReport {
    pub usable: bool,
    pub pressure_bar: f64,
    pub intervening: bool,
    pub slip: f64,
    pub mu_hat: f64,
}

/// The driver's demand after supervision, as the later stages take it.
#[derive(Clone, Copy, Debug)]
struct Demand {
    /// The driver's pressure is known and plausible.
    ok: bool,
    /// The driver's pressure (bar; NaN when not `ok`).
    bar: f64,
    /// The driver brakes (pedal switch, or pressure above 0.5 bar).
    braking: bool,
}

/// An input other than the wheel speeds, with its plausible range (the
/// driver's pressure is judged by `DriverPlausibility` instead).
#[derive(Clone, Copy, Debug)]
struct PlainInput {
    input: Option<InputRef>,
    id: InputId,
    lo: f64,
    hi: f64,
}

/// Plausibility bounds for the plain inputs.
#[derive(Clone, Copy, Debug)]
struct Bounds {
    ref_max: f64,
    ax_max: f64,
    pressure_max: f64,
}

/// The control step state.
pub struct Core {
    slots_used: usize,
    seen: [u64; MAX_SLOTS],
    fresh: [bool; MAX_SLOTS],
    /// Arrival stamp (CLOCK_MONOTONIC) of each slot's latest sample.
    stamp: [u64; MAX_SLOTS],
    /// Timer mode: judge samples at their arrival stamps (see the module doc).
    stamped_samples: bool,
    /// The receive side's horizon as of the last `read_inputs`.
    horizon: u64,
    vals: [[f64; MAX_VALUES]; MAX_SLOTS],
    stream: [StreamCounts; MAX_SLOTS],
    rejected_seen: [u64; MAX_SLOTS],
    /// Frames of the slot were rejected since its last sample.
    lost: [bool; MAX_SLOTS],
    integrity: [IntegrityMonitor; MAX_SLOTS],
    /// Last accepted wheel speeds (rad/s) and driver demand (bar): an
    /// unconfirmed or rejected sample never replaces them.
    wheel_val: [f64; 4],
    driver_val: f64,
    driver_plaus: DriverPlausibility,
    /// Counter breaks of the driver's message seen so far, and whether one
    /// came since its last accepted sample (see `Core::doubt_driver`).
    driver_breaks_seen: u64,
    driver_doubt: bool,
    wheels: [InputRef; 4],
    reference: Option<InputRef>,
    ax: Option<InputRef>,
    driver: InputRef,
    pedal: Option<InputRef>,
    yaw: Option<InputRef>,
    params: [WheelParams; 4],
    wheel_mon: [InputMonitor; 4],
    wheel_sensor: [WheelSensor; 4],
    /// The latest raw rim speed of each wheel (m/s; NaN when unknown): the
    /// other wheels a sensor is judged against.
    wheel_raw_mps: [f64; 4],
    /// This step's wheel speed is an earlier step's (timer mode, no new
    /// sample accepted: a car that sends at 50-100 Hz; or the same value
    /// again: a tone ring between edges), for at most [`MAX_HELD_STEPS`]
    /// steps in a row.
    wheel_held: [bool; 4],
    held_steps: [u32; 4],
    /// Timer mode and the wheel's message cycle is >= 2 periods: its
    /// samples are held between frames by design (`wheel_held`).
    wheel_slow: [bool; 4],
    /// `inputs.wheel_speed.<w>.held_on_repeat`: a frame repeating the
    /// wheel's last value is held (never with `wheel_slow`).
    held_on_repeat: [bool; 4],
    ref_mon: InputMonitor,
    ax_mon: InputMonitor,
    driver_mon: InputMonitor,
    pedal_mon: InputMonitor,
    yaw_mon: InputMonitor,
    bounds: Bounds,
    /// Load moved to each front wheel (from each rear wheel) per m/s^2 of deceleration.
    load_shift_per_mps2: Option<f64>,
    controllers: [Controller; 4],
    cross_wheel: CrossWheel,
    refspeed: ReferenceSpeed,
    /// The brake gain the car really has (needs `[vehicle]` mass and ax),
    /// with each wheel's actuator model for the applied pressure.
    gain: BrakeGain,
    gain_actuators: [Option<crate::actuator::Actuator>; 4],
    mass_kg: Option<f64>,
    command: CommandSpec,
    status: Option<StatusSpec>,
    period_s: f64,
    /// The command's and the status's alive counters and freshness values.
    cmd_seq: TxSequence,
    status_seq: TxSequence,
    /// SecOC: the keyed authenticator.
    secoc: Option<Authenticator>,
    next_status_ns: Option<u64>,
    steps: u64,
    latched_overrun: bool,
    latched_reject: bool,
    latched_bus: bool,
    latched_integrity: bool,
    status_auth_failures: u64,
    status_overruns: u64,
    status_rejects: u64,
    /// What this step's status pages took from the latches, to give back
    /// when they could not be sent ([`Core::status_not_sent`]).
    status_taken: Option<StatusTaken>,
    /// The UDS actuator test (`runtime::actuator_test`).
    actuator_test: ActuatorTest,
    /// Latest decisions (status, tests).
    pub report: [WheelReport; 4],
    /// Latest reference speed (m/s).
    pub v_ref: f64,
    /// Latest driver pressure (bar; NaN when unknown).
    pub driver_bar: f64,
    /// Latest ABS_MODE.
    pub mode: u8,
    /// Samples the supervisor rejected as implausible (range, SNA, acceleration).
    pub rejected_samples: u64,
}

/// Errors building the core (controller construction).
#[derive(Debug, thiserror::Error)]
#[error("controller for wheel {wheel}: {message}")]
pub struct CoreError {
    pub wheel: &'static str,
    pub message: String,
}

impl Core {
    /// Builds controllers, estimator and monitors from the resolved configuration.
    pub fn new(r: &Resolved) -> Result<Core, CoreError> {
        let cfg = &r.config;
        let sup = &cfg.supervisor;
        let period_s = cfg.period_s();
        let params: [WheelParams; 4] = {
            let w = cfg.wheels.as_array();
            [w[0].params(), w[1].params(), w[2].params(), w[3].params()]
        };
        let mut built = Vec::with_capacity(4);
        for (i, p) in params.iter().enumerate() {
            // A held wheel's law runs on its sample clock (held_sample_k1t).
            let ctl = if r.plan.wheel_held[i] {
                cfg.controller
                    .for_held_samples(r.plan.wheels[i].cycle_ns as f64 * 1e-9)
            } else {
                cfg.controller.clone()
            };
            built.push(ctl.build(*p, period_s).map_err(|e| CoreError {
                wheel: crate::config::WHEEL_NAMES[i],
                message: e.to_string(),
            })?);
        }
        let controllers: [Controller; 4] = built.try_into().map_err(|_| CoreError {
            wheel: "all",
            message: "four controllers expected".into(),
        })?;
        let rec = sup.recovery_samples;
        let frame_mode = cfg.loop_.trigger == crate::config::Trigger::Frame;
        let integrity = std::array::from_fn(|s| {
            let m = r.plan.slots.get(s);
            let cycle_ns = m.map_or(1_000_000, |m| m.cycle_ns.max(1));
            IntegrityMonitor::new(IntegritySpec {
                cycle_ns,
                silence_ns: m.map_or(u64::MAX, |m| m.silence_ns),
                loop_silence: frame_mode,
                rate_tolerance: sup.rate_tolerance,
                interleave_window_frames: u64::from(sup.interleave_window_frames),
                has_counter: m.is_some_and(|m| m.e2e.is_some_and(|e| e.counter.is_some())),
                heal_ns: (sup.integrity_heal_ms * 1e6) as u64,
            })
        });
        let mon =
            |ir: Option<InputRef>| InputMonitor::new(ir.map_or(u64::MAX, |i| i.timeout_ns), rec);
        Ok(Core {
            slots_used: r.plan.slots.len(),
            seen: [0; MAX_SLOTS],
            fresh: [false; MAX_SLOTS],
            stamp: [0; MAX_SLOTS],
            stamped_samples: !frame_mode,
            horizon: 0,
            vals: [[f64::NAN; MAX_VALUES]; MAX_SLOTS],
            stream: [StreamCounts::default(); MAX_SLOTS],
            rejected_seen: [0; MAX_SLOTS],
            lost: [false; MAX_SLOTS],
            integrity,
            wheel_val: [f64::NAN; 4],
            driver_val: f64::NAN,
            driver_breaks_seen: 0,
            driver_doubt: false,
            driver_plaus: DriverPlausibility::new(DriverBounds {
                max_bar: sup.max_driver_pressure_bar,
                rise_bar_per_s: sup.max_driver_rise_bar_per_s,
                fall_bar_per_s: sup.max_driver_fall_bar_per_s,
                pedal_released_max_bar: sup.max_pressure_pedal_released_bar,
            }),
            wheels: r.plan.wheels,
            reference: r.plan.reference_speed,
            ax: r.plan.ax,
            driver: r.plan.driver_pressure,
            pedal: r.plan.pedal,
            yaw: r.plan.yaw_rate,
            params,
            wheel_mon: std::array::from_fn(|i| InputMonitor::new(r.plan.wheels[i].timeout_ns, rec)),
            wheel_sensor: std::array::from_fn(|i| {
                WheelSensor::new(
                    sup.wheel_sensor_spec(params[i].radius_m, r.plan.wheels[i].cycle_ns),
                )
            }),
            wheel_raw_mps: [f64::NAN; 4],
            wheel_held: [false; 4],
            held_steps: [0; 4],
            wheel_slow: std::array::from_fn(|i| r.plan.wheel_held[i]),
            held_on_repeat: std::array::from_fn(|i| r.plan.wheel_held_on_repeat[i]),
            ref_mon: mon(r.plan.reference_speed),
            ax_mon: mon(r.plan.ax),
            driver_mon: mon(Some(r.plan.driver_pressure)),
            pedal_mon: mon(r.plan.pedal),
            yaw_mon: mon(r.plan.yaw_rate),
            load_shift_per_mps2: cfg
                .vehicle
                .as_ref()
                .map(|v| v.mass_kg * v.cg_height_m / (2.0 * v.wheelbase_m)),
            bounds: Bounds {
                ref_max: sup.max_reference_speed_mps,
                ax_max: sup.max_abs_ax_mps2,
                pressure_max: sup.max_driver_pressure_bar,
            },
            controllers,
            cross_wheel: CrossWheel::new(
                &cfg.yaw_control,
                params[0].torque_per_bar,
                params[2].torque_per_bar,
            ),
            refspeed: ReferenceSpeed::new(&cfg.reference_speed),
            gain: BrakeGain::default(),
            gain_actuators: std::array::from_fn(|k| {
                params[k]
                    .actuator
                    .and_then(|a| crate::actuator::Actuator::new(&a, period_s, 0.0).ok())
            }),
            mass_kg: cfg
                .vehicle
                .as_ref()
                .filter(|v| v.learns_brake_gain(r.plan.ax.is_some()))
                .map(|v| v.mass_kg),
            command: r.plan.command,
            status: r.plan.status,
            period_s,
            cmd_seq: TxSequence::START,
            status_seq: TxSequence::START,
            secoc: r.plan.secoc.clone(),
            next_status_ns: None,
            steps: 0,
            latched_overrun: false,
            latched_reject: false,
            latched_bus: false,
            latched_integrity: false,
            status_auth_failures: 0,
            status_overruns: 0,
            status_rejects: 0,
            status_taken: None,
            actuator_test: ActuatorTest::new(f64::from(cfg.uds.actuator_test_bar)),
            report: [WheelReport::default(); 4],
            v_ref: 0.0,
            driver_bar: f64::NAN,
            mode: MODE_PASSIVE,
            rejected_samples: 0,
        })
    }

    /// Counts what the step that produced `out` decided, the bookkeeping the
    /// daemon's loop and `runtime::offline` share: a withheld command, the
    /// supervisor's implausible samples (which the next step's rejection
    /// total includes), the mode and the fault bits (STATUS= lines). Frames
    /// sent are counted by whoever sends them, and the step count by the
    /// caller, last (the loop's watchdog progress).
    pub fn account(&self, counters: &Counters, out: &StepOutputs) {
        if out.command.is_none() {
            counters.commands_withheld.fetch_add(1, Relaxed);
        }
        counters.implausible.store(self.rejected_samples, Relaxed);
        counters.mode.store(u64::from(self.mode), Relaxed);
        counters.fault_bits.store(self.fault_bits(), Relaxed);
    }

    /// Takes this step's copy of the inputs. A torn read counts as "nothing new".
    pub fn read_inputs(&mut self, snap: &Snapshot) {
        // Before the slots: every sample that arrived before it is in them.
        self.horizon = snap.horizon();
        for s in 0..self.slots_used {
            self.fresh[s] = false;
            if let Some(r) = snap.slots[s].read(4) {
                if r.samples != self.seen[s] {
                    self.seen[s] = r.samples;
                    self.fresh[s] = true;
                    self.vals[s] = r.values;
                    self.stamp[s] = r.stamp_ns;
                }
            }
            // After the values: whatever evidence came with them is counted.
            let slot = &snap.slots[s];
            self.stream[s] = slot.stream();
            let rej = slot.rejected();
            if rej != self.rejected_seen[s] {
                self.rejected_seen[s] = rej;
                self.lost[s] = true;
            }
        }
    }

    /// Feeds decoded values directly (benchmark, no snapshot): marks `slot` fresh.
    pub fn set_inputs(&mut self, slot: usize, values: &[f64; MAX_VALUES]) {
        self.vals[slot] = *values;
        self.fresh[slot] = true;
    }

    fn value(&self, ir: InputRef) -> f64 {
        self.vals[ir.slot][ir.value]
    }

    /// The time a fresh sample of `slot` stands for, at a step at `now_ns`.
    fn sample_ns(&self, slot: usize, now_ns: u64) -> u64 {
        match self.stamp[slot] {
            t if self.stamped_samples && t > 0 => t.min(now_ns),
            _ => now_ns,
        }
    }

    /// How far the receive side has read, at a step at `now_ns`: its
    /// horizon in timer mode (a silence counts only as far as it is seen,
    /// see `InputMonitor::update_read`); in frame mode everything up to the
    /// step (loop time).
    fn read_ns(&self, now_ns: u64) -> u64 {
        if self.stamped_samples {
            self.horizon
        } else {
            now_ns
        }
    }

    /// Runs one step at `now_ns` on the inputs read last (see [`Core::read_inputs`]):
    /// supervise → estimate → control → mode → outputs, the stages of
    /// ARCHITECTURE.md's loop, in that order.
    pub fn step(
        &mut self,
        now_ns: u64,
        ctx: StepContext,
        events: &mut impl FnMut(Event),
    ) -> StepOutputs {
        let step = self.steps;
        self.steps += 1;
        let demand = self.supervise(now_ns, step, events);
        let ax = self.estimate(demand.braking);
        self.control(ctx, demand, ax);
        self.run_actuator_test(now_ns, ctx, demand, events);
        self.update_mode(ctx, demand.ok);
        let mut out = self.outputs(now_ns, ctx, demand.ok);
        out.routine_status = self.actuator_test.status().to_word();
        out
    }

    /// Supervision: which of this step's samples are trusted. Every sample
    /// is judged before any is applied, so that a message on probation is
    /// judged on all of its values; a compromised message's inputs are lost
    /// in this same step. Returns the driver's demand as it now stands.
    fn supervise(&mut self, now_ns: u64, step: u64, events: &mut impl FnMut(Event)) -> Demand {
        self.update_integrity(now_ns);
        let trusted_mps = self.wheel_raw_mps;
        let wverdict = self.judge_wheels(now_ns);
        let plain = self.plain_inputs();
        let psample = self.judge_plain(&plain, now_ns);
        self.judge_probation(&wverdict, &plain, &psample);
        // A compromised message's wheels keep their last trusted speed in
        // this step: the freeze frame of the step that judges a forgery
        // (a sender change, a flood) must show the car, not the forged
        // sample that was its evidence; from the next sample on they are
        // unknown (judge_wheels).
        for (k, &trusted) in trusted_mps.iter().enumerate() {
            if self.input_compromised(self.wheels[k]).is_some() {
                self.wheel_raw_mps[k] = trusted;
            }
        }
        self.apply_wheels(&wverdict, now_ns, step, events);
        self.apply_plain(&plain, &psample, now_ns, step, events);
        self.doubt_driver();
        for sl in 0..self.slots_used {
            if self.fresh[sl] {
                self.lost[sl] = false;
            }
        }
        self.demand()
    }

    /// Integrity of every input message, on the receive side's counters
    /// read with this step's values.
    fn update_integrity(&mut self, now_ns: u64) {
        for sl in 0..self.slots_used {
            if let IntegrityEvent::Compromised(_) =
                self.integrity[sl].update(self.stream[sl], now_ns)
            {
                self.latched_integrity = true;
            }
        }
    }

    /// The compromise of the message that carries `ir`, if any.
    fn input_compromised(&self, ir: InputRef) -> Option<Compromise> {
        self.integrity[ir.slot].compromised()
    }

    /// This step's wheel-speed samples, judged but not yet applied: each
    /// wheel's sensor against the other wheels' latest readings.
    fn judge_wheels(&mut self, now_ns: u64) -> [Option<WheelVerdict>; 4] {
        for k in 0..4 {
            let ir = self.wheels[k];
            if self.fresh[ir.slot] {
                let v = self.value(ir) * self.params[k].radius_m;
                self.wheel_raw_mps[k] = if v.is_finite() && self.input_compromised(ir).is_none() {
                    v
                } else {
                    f64::NAN
                };
            }
        }
        let braking_before = self.driver_mon.usable() && self.driver_val > 0.5;
        let mut wverdict = [None::<WheelVerdict>; 4];
        for (k, wv) in wverdict.iter_mut().enumerate() {
            let ir = self.wheels[k];
            if self.fresh[ir.slot] && self.input_compromised(ir).is_none() {
                let t = self.sample_ns(ir.slot, now_ns);
                let r = self.wheel_raw_mps;
                let others = wheel_sensor::median3(std::array::from_fn(|j| r[(k + 1 + j) % 4]));
                let released = self.report[k].pressure_bar
                    <= (wheel_sensor::RELEASED_SHARE * self.driver_bar).max(5.0);
                let cx = wheel_sensor::Context {
                    others_mps: others,
                    v_ref_mps: if self.v_ref > 0.0 {
                        self.v_ref
                    } else {
                        f64::NAN
                    },
                    braking: braking_before,
                    released: braking_before && released,
                    // Recovering from a sensor fault only: a wheel not seen
                    // yet (a start or restart mid-stop), or back after a
                    // timeout, that reads 0 while the others turn is a wheel
                    // the driver's pressure has locked, to be released.
                    recovering: matches!(
                        self.wheel_mon[k].state(),
                        InputState::Faulted {
                            reason: FaultReason::Sensor(_),
                            ..
                        }
                    ),
                };
                *wv = Some(self.wheel_sensor[k].check(self.value(ir), t, self.lost[ir.slot], cx));
            }
        }
        wverdict
    }

    /// The inputs other than the wheel speeds, with their plausible ranges,
    /// in the order their samples are judged and applied.
    fn plain_inputs(&self) -> [PlainInput; 5] {
        let b = self.bounds;
        let plain = |input, id, lo, hi| PlainInput { input, id, lo, hi };
        [
            plain(self.reference, InputId::ReferenceSpeed, 0.0, b.ref_max),
            plain(self.ax, InputId::Ax, -b.ax_max, b.ax_max),
            plain(Some(self.driver), InputId::Driver, 0.0, b.pressure_max),
            plain(self.pedal, InputId::Pedal, 0.0, 1.0),
            plain(self.yaw, InputId::YawRate, -MAX_YAW_RATE, MAX_YAW_RATE),
        ]
    }

    /// This step's samples of the plain inputs, judged but not yet applied:
    /// the range, and the driver's pressure against its rates and the pedal.
    fn judge_plain(&mut self, plain: &[PlainInput; 5], now_ns: u64) -> [Sample; 5] {
        let pedal_now = self
            .pedal
            .filter(|&p| self.input_compromised(p).is_none())
            .map(|p| self.value(p))
            .filter(|v| v.is_finite() && (0.0..=1.0).contains(v))
            .map(|v| v >= 0.5);
        let mut psample = [Sample::Nothing; 5];
        for (i, p) in plain.iter().enumerate() {
            let Some(ir) = p.input else { continue };
            if !self.fresh[ir.slot] || self.input_compromised(ir).is_some() {
                continue;
            }
            let v = self.value(ir);
            psample[i] = if p.id == InputId::Driver {
                let t = self.sample_ns(ir.slot, now_ns);
                self.driver_plaus.check(v, pedal_now, t)
            } else {
                in_range(v, p.lo, p.hi)
            };
        }
        psample
    }

    /// A single counter break puts a message on probation: its next sample
    /// must be plausible against the last trusted one, or the sender changed.
    fn judge_probation(
        &mut self,
        wverdict: &[Option<WheelVerdict>; 4],
        plain: &[PlainInput; 5],
        psample: &[Sample; 5],
    ) {
        for sl in 0..self.slots_used {
            if self.integrity[sl].on_probation() && self.fresh[sl] {
                let bad_wheel = (0..4).any(|k| {
                    self.wheels[k].slot == sl
                        && matches!(
                            wverdict[k],
                            Some(WheelVerdict::Rejected) | Some(WheelVerdict::Fault(_))
                        )
                });
                let bad_plain = plain
                    .iter()
                    .zip(psample)
                    .any(|(p, &smp)| p.input.is_some_and(|ir| ir.slot == sl) && smp == Sample::Bad);
                if let IntegrityEvent::Compromised(_) =
                    self.integrity[sl].judge_probation(!(bad_wheel || bad_plain))
                {
                    self.latched_integrity = true;
                }
            }
        }
    }

    /// Applies the wheels' verdicts to their monitors: a compromised
    /// message's wheels are lost, whatever they say; an accepted sample
    /// becomes the wheel's speed; a slow message's wheel is held.
    fn apply_wheels(
        &mut self,
        wverdict: &[Option<WheelVerdict>; 4],
        now_ns: u64,
        step: u64,
        events: &mut impl FnMut(Event),
    ) {
        for (k, &verdict) in wverdict.iter().enumerate() {
            let ir = self.wheels[k];
            let mut accepted = false;
            let mut repeat = false;
            let t = if let Some(c) = self.input_compromised(ir) {
                self.wheel_sensor[k].reset();
                self.wheel_mon[k].force_fault(FaultReason::Compromised(c))
            } else {
                self.rejected_samples += u64::from(matches!(
                    verdict,
                    Some(WheelVerdict::Rejected) | Some(WheelVerdict::Fault(_))
                ));
                let at = self.sample_ns(ir.slot, now_ns);
                let read = self.read_ns(now_ns);
                match verdict {
                    // The sender says so, or out of range: as any input.
                    Some(WheelVerdict::Fault(SensorFault::Signal)) => {
                        self.wheel_mon[k].update_read(Sample::Bad, at, now_ns, read)
                    }
                    Some(WheelVerdict::Fault(f)) => {
                        self.wheel_mon[k].force_fault(FaultReason::Sensor(f))
                    }
                    Some(WheelVerdict::Good) => {
                        accepted = true;
                        let v = self.value(ir);
                        repeat = self.held_on_repeat[k] && v != 0.0 && v == self.wheel_val[k];
                        self.wheel_val[k] = v;
                        self.wheel_mon[k].update_read(Sample::Good, at, now_ns, read)
                    }
                    // The first sample after a gap: not used, but the sensor is alive.
                    Some(WheelVerdict::Hold) => {
                        self.wheel_mon[k].update_read(Sample::Held, at, now_ns, read)
                    }
                    _ => self.wheel_mon[k].update_read(Sample::Nothing, at, now_ns, read),
                }
            };
            // Held, for at most MAX_HELD_STEPS in a row:
            // - no new sample accepted this step from a wheel whose message's
            //   cycle is at least two periods (a car that sends at 50-100 Hz).
            //   Where the cycle is the period, a step without a frame is the
            //   jitter of two clocks, and the last value stands as a sample;
            // - with `held_on_repeat` (a sender that times tone-ring edges and
            //   sends at the loop's rate): a frame that repeats the wheel's
            //   last value exactly while it turns, i.e. between two edges.
            //   The law then regulates the slip its wheel model predicts from
            //   the last new value instead of a staircase, and the estimator
            //   updates over the whole interval at the next new value
            //   (control::two_time_scale). Off by default: on an ideal sensor
            //   a slowly turning wheel repeats under the signal's resolution
            //   too, and holding that lengthened the base matrix's stops
            //   (docs/results.md, "A tone ring read at 1 kHz").
            let held = ((self.wheel_slow[k] && !accepted) || repeat)
                && self.held_steps[k] < MAX_HELD_STEPS;
            self.held_steps[k] = if held { self.held_steps[k] + 1 } else { 0 };
            self.wheel_held[k] = held;
            if t == Transition::Fault(FaultReason::Timeout) {
                self.wheel_sensor[k].reset();
            }
            if t != Transition::None {
                events(Event::Input {
                    input: InputId::Wheel(k as u8),
                    transition: t,
                    at_step: step,
                    live: self.live(),
                });
            }
        }
    }

    /// Applies the plain inputs' samples to their monitors (a compromised
    /// message's inputs are lost); an accepted driver sample becomes the
    /// driver's demand.
    fn apply_plain(
        &mut self,
        plain: &[PlainInput; 5],
        psample: &[Sample; 5],
        now_ns: u64,
        step: u64,
        events: &mut impl FnMut(Event),
    ) {
        for (i, p) in plain.iter().enumerate() {
            let Some(ir) = p.input else { continue };
            let id = p.id;
            let (at, read) = (self.sample_ns(ir.slot, now_ns), self.read_ns(now_ns));
            let mon = match id {
                InputId::ReferenceSpeed => &mut self.ref_mon,
                InputId::Ax => &mut self.ax_mon,
                InputId::Driver => &mut self.driver_mon,
                InputId::YawRate => &mut self.yaw_mon,
                _ => &mut self.pedal_mon,
            };
            let t = if let Some(c) = self.integrity[ir.slot].compromised() {
                let t = mon.force_fault(FaultReason::Compromised(c));
                if id == InputId::Driver {
                    self.driver_plaus.reset();
                }
                t
            } else {
                let sample = psample[i];
                self.rejected_samples += u64::from(sample == Sample::Bad);
                let t = mon.update_read(sample, at, now_ns, read);
                if id == InputId::Driver {
                    if sample == Sample::Good {
                        self.driver_val = self.vals[ir.slot][ir.value];
                    }
                    if t == Transition::Fault(FaultReason::Timeout) {
                        self.driver_plaus.reset();
                    }
                }
                t
            };
            if t != Transition::None {
                events(Event::Input {
                    input: id,
                    transition: t,
                    at_step: step,
                    live: self.live(),
                });
            }
        }
    }

    /// A frame of the driver's message rejected for its alive counter (its
    /// CRC was right) may carry the driver's real demand, lower than the one
    /// held: after a corrupted frame that passed the CRC by chance, or a
    /// second sender's, the sender's next frames break the counter. Until
    /// the next sample is accepted in a step without a new break, no command
    /// is built (the controllers keep running): a command is never bounded
    /// by a demand that newer evidence may contradict. A frame lost or
    /// failing its CRC is no such evidence.
    fn doubt_driver(&mut self) {
        let sl = self.driver.slot;
        let breaks = self.stream[sl].breaks;
        if breaks != self.driver_breaks_seen {
            self.driver_breaks_seen = breaks;
            self.driver_doubt = true;
        } else if self.fresh[sl] {
            self.driver_doubt = false;
        }
    }

    /// The driver's demand after supervision (kept in `driver_bar` for the
    /// next step's wheel-sensor checks and for tests).
    fn demand(&mut self) -> Demand {
        let driver_ok = self.driver_mon.usable();
        let driver_bar = if driver_ok { self.driver_val } else { f64::NAN };
        self.driver_bar = driver_bar;
        let pedal = self
            .pedal
            .filter(|_| self.pedal_mon.usable())
            .map(|p| self.value(p) >= 0.5);
        let braking = pedal.unwrap_or(false) || (driver_ok && driver_bar > 0.5);
        Demand {
            ok: driver_ok,
            bar: driver_bar,
            braking,
        }
    }

    /// Estimation: the reference speed from the usable wheels, ground speed
    /// and longitudinal acceleration. Returns the usable acceleration, which
    /// the control stage and the brake-gain estimator use too.
    fn estimate(&mut self, braking: bool) -> Option<f64> {
        let mut wheel_mps = [None; 4];
        for (k, w) in wheel_mps.iter_mut().enumerate() {
            if self.wheel_mon[k].usable() {
                *w = Some(self.wheel_val[k] * self.params[k].radius_m);
            }
        }
        let ground = self
            .reference
            .filter(|_| self.ref_mon.usable())
            .map(|r| self.value(r));
        let ax = self
            .ax
            .filter(|_| self.ax_mon.usable())
            .map(|r| self.value(r));
        let rs = self.refspeed.update(&RefSpeedInput {
            wheel_mps,
            ax_mps2: ax,
            ground_mps: ground,
            braking,
            dt_s: self.period_s,
        });
        self.v_ref = if rs.v_mps.is_finite() {
            rs.v_mps.max(0.0)
        } else {
            0.0
        };
        ax
    }

    /// Control: each wheel's law proposes, the cross-wheel (yaw-moment)
    /// rules may lower the proposals, each controller is told what was
    /// commanded (its estimator integrates that torque) and the decisions
    /// become the wheels' reports; then the brake-gain estimator learns.
    fn control(&mut self, ctx: StepContext, demand: Demand, ax: Option<f64>) {
        let (mut outs, controlled) = self.propose(ctx, demand, ax);
        self.limit_yaw_moment(&mut outs, controlled);
        self.commit(&outs, controlled, demand);
        self.update_gain(demand.ok, demand.bar, ax, ctx.handback);
    }

    /// Each controlled wheel's proposal (a wheel is controlled when the
    /// driver's demand and its speed are usable and no hand-back runs; the
    /// others' controllers are reset).
    fn propose(
        &mut self,
        ctx: StepContext,
        demand: Demand,
        ax: Option<f64>,
    ) -> ([StepOutput; 4], [bool; 4]) {
        let mut outs = [StepOutput::default(); 4];
        let split_slip_max = self.cross_wheel.slip_ref_max().unwrap_or(0.0);
        let mut controlled = [false; 4];
        for k in 0..4 {
            let p = self.params[k];
            let usable = self.wheel_mon[k].usable();
            let omega = self.wheel_val[k];
            if !demand.ok || !usable || ctx.handback {
                self.controllers[k].reset();
                continue;
            }
            controlled[k] = true;
            // The dynamic vertical load over the nominal one: m ax h / L
            // moves from the rear wheels to the front ones.
            let load_ratio = match (self.load_shift_per_mps2, ax) {
                (Some(per), Some(ax)) => {
                    let fz0 = p.normal_load_n;
                    let shift = per * -ax * if k < 2 { 1.0 } else { -1.0 };
                    ((fz0 + shift) / fz0).max(0.1)
                }
                _ => 1.0,
            };
            outs[k] = self.controllers[k].propose(&StepInput {
                omega_radps: omega,
                v_ref_mps: self.v_ref,
                // The configured gain, not the learnt one: fed into the law,
                // the learnt gain's wander during its first second moved the
                // adaptive search (measured over the gain sweep: 148 of 297
                // cells within 1 % of the true-gain stop against 199 with the
                // gain used only for μ̂ below).
                driver_torque_nm: demand.bar * p.torque_per_bar,
                dt_s: self.period_s,
                load_ratio,
                slip_ref_max: split_slip_max,
                held: self.wheel_held[k],
            });
        }
        (outs, controlled)
    }

    /// The yaw-moment limit across each axle (`control::CrossWheel`): it
    /// only lowers the controlled wheels' proposals, and a lowered one
    /// counts as an intervention.
    fn limit_yaw_moment(&mut self, outs: &mut [StepOutput; 4], controlled: [bool; 4]) {
        if controlled.iter().any(|&c| c) {
            let mut torque = outs.map(|o| o.torque_nm);
            let yaw = self
                .yaw
                .filter(|_| self.yaw_mon.usable())
                .map(|r| self.value(r));
            self.cross_wheel
                .apply(&mut torque, controlled, self.period_s, yaw);
            for k in 0..4 {
                if controlled[k] && torque[k] < outs[k].torque_nm {
                    outs[k].torque_nm = torque[k];
                    outs[k].intervening = true;
                }
            }
        } else {
            self.cross_wheel.reset();
        }
    }

    /// Commits each controlled wheel's torque to its controller and turns
    /// it into the wheel's pressure, min(controller, driver); a wheel not
    /// controlled gets the driver's pressure (NaN when unknown), flag 0.
    fn commit(&mut self, outs: &[StepOutput; 4], controlled: [bool; 4], demand: Demand) {
        let driver_bar = demand.bar;
        for k in 0..4 {
            let p = self.params[k];
            let usable = self.wheel_mon[k].usable();
            let rep = &mut self.report[k];
            rep.usable = usable;
            if !controlled[k] {
                *rep = WheelReport {
                    usable,
                    pressure_bar: if demand.ok { driver_bar } else { f64::NAN },
                    ..Default::default()
                };
                continue;
            }
            let out = outs[k];
            self.controllers[k].commit(out.torque_nm);
            let ctrl_bar = out.torque_nm / p.torque_per_bar;
            let pressure = if ctrl_bar.is_finite() {
                ctrl_bar.clamp(0.0, driver_bar)
            } else {
                driver_bar
            };
            rep.pressure_bar = pressure;
            rep.intervening = out.intervening && pressure < driver_bar;
            rep.slip = out.slip;
            // The law's estimate is in the configured torques: a brake that
            // gives k times the configured torque makes it about μ / k (the
            // brake torque dominates the wheel's balance while it is held
            // near the peak), so the reported μ̂ is scaled by the learnt k.
            rep.mu_hat = out.mu_hat * self.gain.factor(k);
        }
    }

    /// The UDS actuator test (`runtime::actuator_test`), after the laws: on
    /// this step's inputs, the tested wheel gets the test's pressure with
    /// its ABS flag, the one command above the driver's that absd sends;
    /// any broken condition ends the test in this step and the wheel keeps
    /// what `commit` gave it. A change of the test's state is an event.
    fn run_actuator_test(
        &mut self,
        now_ns: u64,
        ctx: StepContext,
        demand: Demand,
        events: &mut impl FnMut(Event),
    ) {
        let before = self.actuator_test.status();
        let wheels_ok = self.wheel_mon.iter().all(InputMonitor::usable);
        let still = |v: f64| v.abs() <= STANDSTILL_MPS;
        let cond = Conditions {
            controlling: ctx.bus_up && !ctx.handback,
            inputs_usable: demand.ok && wheels_ok,
            standstill: wheels_ok
                && still(self.v_ref)
                && (0..4).all(|k| still(self.wheel_val[k] * self.params[k].radius_m)),
            released: !demand.braking,
        };
        if let Some((k, bar)) = self.actuator_test.step(ctx.routine_request, now_ns, cond) {
            self.report[k].pressure_bar = bar;
            self.report[k].intervening = true;
        }
        let after = self.actuator_test.status();
        // A start, an end, or a start taken and ended in the same step (a
        // condition broken from the first step: its pulses are still 0).
        let refused_at_start = after.seq != before.seq && after.pulses == 0;
        if (after.state, after.wheel) != (before.state, before.wheel) || refused_at_start {
            events(Event::ActuatorTest(after));
        }
    }

    /// The reference speed's input is configured but not usable.
    fn ref_bad(&self) -> bool {
        self.reference.is_some() && !self.ref_mon.usable()
    }

    /// Some input message is compromised now.
    fn any_compromised(&self) -> bool {
        self.integrity[..self.slots_used]
            .iter()
            .any(|m| m.compromised().is_some())
    }

    /// Mode: ABS_MODE from this step's decisions.
    fn update_mode(&mut self, ctx: StepContext, driver_ok: bool) {
        let any_wheel_bad = self.report.iter().any(|r| !r.usable);
        self.mode = if !driver_ok || !ctx.bus_up || ctx.handback {
            MODE_PASSIVE
        } else if any_wheel_bad || self.ref_bad() {
            MODE_DEGRADED
        } else if self.report.iter().any(|r| r.intervening) {
            MODE_ACTIVE
        } else {
            MODE_STANDBY
        };
    }

    /// Outputs: the command frame (withheld while the driver's demand is
    /// unknown or in doubt), the faults the status latches until it is sent, and the
    /// status pages when they are due.
    fn outputs(&mut self, now_ns: u64, ctx: StepContext, driver_ok: bool) -> StepOutputs {
        let mut out = StepOutputs::default();
        if driver_ok && !self.driver_doubt {
            out.command = self.build_command();
        }
        self.status_taken = None;
        self.latched_bus |= ctx.bus_fault || !ctx.bus_up;
        self.latched_overrun |= ctx.overruns_total != self.status_overruns;
        self.latched_reject |= ctx.rx_rejected_total != self.status_rejects;
        self.latched_integrity |= self.any_compromised();
        if let Some(st) = self.status {
            if self.status_due(now_ns, st.interval_ns) {
                out.status = self.build_status(&st, ctx, driver_ok, self.ref_bad());
                out.status_due = true;
                self.status_taken = Some(StatusTaken {
                    bus: self.latched_bus,
                    overrun: self.latched_overrun,
                    reject: self.latched_reject,
                    integrity: self.latched_integrity,
                    auth_failures: self.status_auth_failures,
                    overruns: self.status_overruns,
                    rejects: self.status_rejects,
                });
                self.latched_bus = false;
                self.latched_overrun = false;
                self.latched_reject = false;
                self.latched_integrity = false;
                self.status_auth_failures = self.auth_failures();
                self.status_overruns = ctx.overruns_total;
                self.status_rejects = ctx.rx_rejected_total;
            }
        }
        out
    }

    /// The status pages this step built did not go (the transmit gate
    /// dropped them, the port refused): what they latched is kept for the
    /// next pages, so an overrun, a rejected frame, an integrity or a bus
    /// fault is never lost with a dropped page. Call it only in the step
    /// whose outputs had `status_due`; otherwise it does nothing.
    pub fn status_not_sent(&mut self) {
        if let Some(t) = self.status_taken.take() {
            self.latched_bus |= t.bus;
            self.latched_overrun |= t.overrun;
            self.latched_reject |= t.reject;
            self.latched_integrity |= t.integrity;
            self.status_auth_failures = t.auth_failures;
            self.status_overruns = t.overruns;
            self.status_rejects = t.rejects;
        }
    }

    /// Whether the status pages are due at `now_ns`; when they are, the
    /// schedule moves on by one interval (restarting after a long gap
    /// instead of bursting).
    fn status_due(&mut self, now_ns: u64, interval_ns: u64) -> bool {
        let due = self.next_status_ns.is_none_or(|t| now_ns >= t);
        if due {
            let next = self.next_status_ns.unwrap_or(now_ns) + interval_ns.max(1);
            // After a long gap, restart the schedule instead of bursting.
            self.next_status_ns = Some(if next <= now_ns {
                now_ns + interval_ns
            } else {
                next
            });
        }
        due
    }

    /// Feeds the brake-gain estimator this step's pressures (through each
    /// wheel's actuator model), wheel speeds and deceleration.
    fn update_gain(&mut self, driver_ok: bool, driver_bar: f64, ax: Option<f64>, handback: bool) {
        let Some(mass_kg) = self.mass_kg else { return };
        let mut torque_nom_nm = [0.0; 4];
        for (k, t) in torque_nom_nm.iter_mut().enumerate() {
            let p = self.params[k];
            let cmd = if driver_ok {
                self.report[k].pressure_bar * p.torque_per_bar
            } else {
                0.0
            };
            *t = match self.gain_actuators[k].as_mut() {
                Some(a) => {
                    let before = a.applied();
                    0.5 * (before + a.step(cmd))
                }
                None => cmd,
            };
        }
        let usable = (0..4).all(|k| self.wheel_mon[k].usable());
        let valid = driver_ok
            && !handback
            && usable
            && driver_bar >= crate::estimate::brake_gain::MIN_DRIVER_BAR
            && self.v_ref >= crate::estimate::brake_gain::MIN_SPEED_MPS;
        self.gain.update(&GainSample {
            mass_kg,
            ax_mps2: ax.map_or(f64::NAN, |a| a - self.refspeed.ax_offset_mps2()),
            omega: self.wheel_val,
            radius_m: self.params.map(|p| p.radius_m),
            inertia: self.params.map(|p| p.inertia_kgm2),
            torque_nom_nm,
            valid,
            dt_s: self.period_s,
        });
    }

    /// Which wheels' speeds were held this step (timer mode, a slow
    /// message between its frames; see `wheel_slow`).
    pub fn wheels_held(&self) -> [bool; 4] {
        self.wheel_held
    }

    /// The brake-gain factors (actual over configured) per wheel.
    pub fn gain_factors(&self) -> [f64; 4] {
        std::array::from_fn(|k| self.gain.factor(k))
    }

    /// The command frame: each wheel's pressure (rounded down, never above
    /// what was decided) and ABS flag, sealed.
    fn build_command(&mut self) -> Option<Frame> {
        let c = self.command;
        let mut f = blank_frame(c.id, c.extended, c.size, c.fd)?;
        let data = f.data_mut();
        for k in 0..4 {
            put(&c.pressure[k], data, self.report[k].pressure_bar, true);
            if let Some(flags) = &c.abs_flag {
                put(
                    &flags[k],
                    data,
                    f64::from(u8::from(self.report[k].intervening)),
                    false,
                );
            }
        }
        self.cmd_seq.seal(c.e2e, c.secoc, self.secoc.as_ref(), data);
        Some(f)
    }

    /// The status pages, each filled (`fill_status_page`) and sealed; the
    /// alive counter counts frames, not pages.
    fn build_status(
        &mut self,
        st: &StatusSpec,
        ctx: StepContext,
        driver_ok: bool,
        ref_bad: bool,
    ) -> [Option<Frame>; 4] {
        let mut pages = [None; 4];
        let n = st.pages();
        let Some(blank) = blank_frame(st.id, st.extended, st.size, st.fd) else {
            return pages;
        };
        for (page, slot) in pages.iter_mut().enumerate().take(n) {
            let mut f = blank;
            let d = f.data_mut();
            self.fill_status_page(st, page, d, ctx, driver_ok, ref_bad);
            self.status_seq
                .seal(st.e2e, st.secoc, self.secoc.as_ref(), d);
            *slot = Some(f);
        }
        pages
    }

    /// Writes status page `page`'s signals into `d`: 0 state, faults and
    /// counters, 1 slip, 2 μ̂, 3 the brake-gain factors.
    fn fill_status_page(
        &self,
        st: &StatusSpec,
        page: usize,
        d: &mut [u8],
        ctx: StepContext,
        driver_ok: bool,
        ref_bad: bool,
    ) {
        put(&st.page, d, page as f64, false);
        let opt = |c: &Option<SignalCodec>, d: &mut [u8], v: f64| {
            if let Some(c) = c {
                put(c, d, v, false);
            }
        };
        let b = |x: bool| f64::from(u8::from(x));
        match page {
            0 => {
                opt(&st.mode, d, f64::from(self.mode));
                for k in 0..4 {
                    let r = self.report[k];
                    let state = if !r.usable {
                        2.0
                    } else if r.intervening {
                        1.0
                    } else {
                        0.0
                    };
                    opt(&st.wheel_state[k], d, state);
                    opt(&st.flt_wss[k], d, b(!r.usable));
                }
                opt(&st.flt_ref_speed, d, b(ref_bad));
                opt(&st.flt_driver, d, b(!driver_ok));
                opt(&st.flt_bus, d, b(self.latched_bus));
                opt(&st.flt_overrun, d, b(self.latched_overrun));
                opt(&st.flt_rx_reject, d, b(self.latched_reject));
                opt(&st.flt_shutdown, d, b(ctx.handback));
                opt(&st.flt_rx_integrity, d, b(self.latched_integrity));
                opt(
                    &st.flt_rx_auth,
                    d,
                    b(self.auth_failures() != self.status_auth_failures),
                );
                opt(&st.cnt_rx_integrity, d, (self.compromises() % 16) as f64);
                opt(&st.cnt_overrun, d, (ctx.overruns_total % 4096) as f64);
                opt(
                    &st.cnt_rx_rejected,
                    d,
                    (ctx.rx_rejected_total % 4096) as f64,
                );
            }
            1 => (0..4).for_each(|k| opt(&st.slip[k], d, self.report[k].slip)),
            2 => (0..4).for_each(|k| opt(&st.mu[k], d, self.report[k].mu_hat)),
            _ => (0..4).for_each(|k| opt(&st.gain[k], d, self.gain.factor(k))),
        }
    }

    /// Continues the sequences of `old` in this freshly built core, for a
    /// reload: the alive counters of the command and status frames (so that
    /// receivers see no jump), the step count, the status schedule and the
    /// counters the status and the log accumulate. Everything else starts as
    /// at start-up; since `seen` starts at zero, the next `read_inputs` takes
    /// the latest sample of every input as fresh, so inputs are acquired
    /// again in that same step and commands do not pause.
    pub fn carry_over(&mut self, old: &Core) {
        // The alive counters, and with them the SecOC freshness values: those
        // never go back (receivers would take the next frames for replays).
        self.cmd_seq = old.cmd_seq;
        self.status_seq = old.status_seq;
        self.steps = old.steps;
        self.next_status_ns = old.next_status_ns;
        self.status_overruns = old.status_overruns;
        self.status_rejects = old.status_rejects;
        self.latched_overrun = old.latched_overrun;
        self.latched_reject = old.latched_reject;
        self.latched_bus = old.latched_bus;
        self.rejected_samples = old.rejected_samples;
        // Integrity state outlives a reload (the slots cannot change
        // without a restart): a compromised message stays so, and the
        // receive side's counters are continued rather than seen anew.
        for s in 0..self.slots_used {
            self.integrity[s].continue_from(&old.integrity[s]);
        }
        self.stream = old.stream;
        self.driver_breaks_seen = old.driver_breaks_seen;
        self.driver_doubt = old.driver_doubt;
        self.actuator_test.continue_from(&old.actuator_test);
        self.rejected_seen = old.rejected_seen;
        self.lost = old.lost;
        self.latched_integrity = old.latched_integrity;
        self.status_auth_failures = old.status_auth_failures;
        // What was learnt of the car's brakes is the car's, not the
        // config's, as long as the configured gains it is relative to stay.
        if self.params.map(|p| p.torque_per_bar) == old.params.map(|p| p.torque_per_bar) {
            self.gain = old.gain;
        }
    }

    /// Input messages found compromised since start (all slots).
    pub fn compromises(&self) -> u64 {
        self.integrity[..self.slots_used]
            .iter()
            .map(|m| m.compromises)
            .sum()
    }

    /// The compromise of input message `slot`, if any.
    pub fn compromised(&self, slot: usize) -> Option<Compromise> {
        self.integrity.get(slot).and_then(|m| m.compromised())
    }

    fn auth_failures(&self) -> u64 {
        self.stream[..self.slots_used]
            .iter()
            .map(|c| c.auth_failures)
            .sum()
    }

    /// Steps run so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The live values as they stand: the wheels' latest rim speeds (m/s,
    /// NaN while unknown), the reference speed, and the last step's slip,
    /// μ̂ and commands (the fault memory's freeze frame, `LiveBoard`).
    pub fn live(&self) -> LiveValues {
        LiveValues {
            v_ref_mps: self.v_ref,
            wheel_mps: self.wheel_raw_mps,
            slip: self.report.map(|r| r.slip),
            mu_hat: self.report.map(|r| r.mu_hat),
            command_bar: self.report.map(|r| r.pressure_bar),
            driver_bar: self.driver_bar,
            mode: self.mode,
        }
    }

    /// Fault bits for STATUS= lines: bit k = wheel k unusable, 4 ref, 5
    /// driver, 6 an input message compromised.
    pub fn fault_bits(&self) -> u64 {
        let mut bits = 0;
        for (k, r) in self.report.iter().enumerate() {
            bits |= u64::from(!r.usable) << k;
        }
        bits |= u64::from(self.ref_bad()) << 4;
        bits |= u64::from(!self.driver_mon.usable()) << 5;
        bits |= u64::from(self.any_compromised()) << 6;
        bits
    }
}

/// Encodes `v` clamped into the codec's range. With `round_down` the raw
/// value is stepped down when rounding to nearest raised it, so quantisation
/// never raises a pressure above what was decided. Never fails: an
/// unencodable value (NaN) is written as the lowest value of the range.
fn put(codec: &SignalCodec, data: &mut [u8], v: f64, round_down: bool) {
    let (lo, hi) = (codec.min(), codec.max());
    let floor = if lo < hi { lo } else { 0.0 };
    let mut x = if v.is_finite() { v } else { floor };
    if lo < hi {
        x = x.clamp(lo, hi);
    }
    if codec.encode(data, x).is_err() {
        let _ = codec.encode(data, floor);
        return;
    }
    if round_down {
        if let (Some(y), Some(raw)) = (codec.decode(data), codec.decode_raw(data)) {
            if y > x + 1e-9 && raw > 0 {
                let _ = codec.encode_raw(data, raw - 1);
            }
        }
    }
}

/// One output message's sequence: its alive counter and SecOC freshness
/// value, both continued across a reload (`Core::carry_over`).
#[derive(Clone, Copy, Debug)]
struct TxSequence {
    counter: u8,
    fv: u64,
}

impl TxSequence {
    const START: TxSequence = TxSequence { counter: 0, fv: 1 };

    /// Seals one output frame's payload, the same way for every message
    /// absd sends: the alive counter, then the SecOC authenticator (the MAC
    /// covers the counter; the CRC, which the MAC leaves out, comes last),
    /// then the CRC over everything; the counter and freshness value move
    /// on. A message without an `e2e` spec gets no counter or CRC, one
    /// without SecOC (or without a key) no MAC and no freshness step.
    fn seal(
        &mut self,
        e2e: Option<E2eSpec>,
        secoc: Option<SecOcSpec>,
        auth: Option<&Authenticator>,
        data: &mut [u8],
    ) {
        if let Some(spec) = &e2e {
            crate::protection::protect_counter(spec, data, self.counter);
        }
        if let (Some(sec), Some(auth)) = (&secoc, auth) {
            crate::protection::secoc::protect(auth, sec, e2e.and_then(|e| e.crc), data, self.fv);
            self.fv += 1;
        }
        if let Some(spec) = &e2e {
            crate::protection::protect_crc(spec, data);
        }
        self.counter = (self.counter + 1) & 0x0F;
    }
}

/// An all-zero frame of the output message's identifier, size and kind
/// (CAN FD when the message is FD or longer than 8 bytes); None when they
/// make no frame (resolve rules that out).
fn blank_frame(id: u32, extended: bool, size: usize, fd: bool) -> Option<Frame> {
    let id = make_id(id, extended)?;
    let zeros = &[0u8; 64][..size];
    if fd {
        Frame::fd_frame(id, zeros)
    } else {
        Frame::data_frame(id, zeros)
    }
}
