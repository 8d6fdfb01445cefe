//! Is a wheel-speed reading the wheel's, or a broken sensor's?
//!
//! A real wheel-speed sensor is a tone ring read by the brake or body ECU:
//! its speed changes only at tooth edges, carries the ring's fixed per-tooth
//! pitch error, lags a slowing wheel at low speed (one edge every 26 ms at
//! 5 rad/s on a 48-tooth ring) and drops to 0 below a minimum edge rate. A
//! check that judges one sample against the previous one trips on all of
//! that, and a false fault switches the ABS off for the wheel, which is as
//! bad as no ABS there. So this module declares a fault only on evidence a
//! brake engineer would accept:
//!
//! - **Signal** (at once): the sender says the value is not available (SNA)
//!   or it is outside the DBC's range or the plausible speed.
//! - **Erratic**: jumps beyond what a wheel can do, *persisting*: a change
//!   faster than `max_accel_mps2`, judged against the last accepted value and
//!   over the time since that value first appeared, up to one edge period of
//!   a ring with `min_teeth` teeth at that speed (a held value followed by an
//!   edge is one edge period's change, not one frame's; the edge period
//!   bound keeps a long-held value from excusing any jump), is rejected (not
//!   used, the last accepted value stands); `erratic_jumps` of them within
//!   `erratic_window_ns` are a fault. A single glitch costs one sample. An
//!   open or shorted sensor that drops to 0 at once is caught here within a
//!   few frames.
//! - **Open**: reading (almost) 0 while the other wheels turn and while its
//!   brake is released (absd commands it at most `RELEASED_SHARE` of the
//!   driver's pressure), for `open_ns`. A genuinely locked wheel reads 0
//!   too, but a released wheel spins up within tens of ms on any road; one
//!   that stays at 0 has no signal. (A sensor that drops to 0 at once is
//!   erratic first, within three frames.)
//! - **Stuck**: the value has not changed at all for `stuck_ns` while the
//!   other wheels' median changed by more than `stuck_change_mps`.
//! - **Offset**: off by more than `offset_share` for `offset_ns`: from the
//!   median of the other wheels either way while not braking (free rolling
//!   wheels agree within a few per cent, cornering included); only *above*
//!   the car's reference speed while braking (a braked wheel slips, it never
//!   runs faster than the car, while the others may all slip deeply on ice;
//!   a wheel reading low while braking cannot be told from slip).
//!
//! A faulted wheel recovers through the caller's [`super::InputMonitor`]
//! (consecutive good samples); while it recovers from a sensor fault, a
//! reading of 0 with the other wheels turning is never good (an open
//! sensor would otherwise read as a locked wheel again, be released, and
//! fault again, in a cycle). A wheel not yet seen, or back after a timeout,
//! that reads 0 is a locked wheel: it is used, and released.
//! Plain arithmetic on f64 and ns, no allocation.

/// Why a wheel-speed sensor is not trusted.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SensorFault {
    /// SNA, or outside the range.
    Signal,
    /// Repeated jumps beyond what a wheel can do.
    Erratic,
    /// No signal (0) while the other wheels turn.
    Open,
    /// Frozen at a value while the others change.
    Stuck,
    /// Off the other wheels by more than the stated share.
    Offset,
}

impl std::fmt::Display for SensorFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            SensorFault::Signal => "signal not available or out of range",
            SensorFault::Erratic => "erratic: repeated jumps beyond what a wheel can do",
            SensorFault::Open => "no signal while the other wheels turn (open or short)",
            SensorFault::Stuck => "stuck at a value while the other wheels change",
            SensorFault::Offset => "off the other wheels by more than the stated share",
        })
    }
}

/// Settings of a [`WheelSensor`] (the `[supervisor]` wheel_* keys).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WheelSensorSpec {
    pub max_speed_mps: f64,
    pub max_accel_mps2: f64,
    pub radius_m: f64,
    /// Frames further apart than this are not contiguous (lost frames).
    pub gap_ns: u64,
    /// The fewest teeth of a tone ring on this car: a change after a held
    /// value is judged over at most one edge period at the held speed.
    pub min_teeth: f64,
    /// The longest any sensor holds a value (its dropout time).
    pub hold_max_ns: u64,
    pub erratic_jumps: u32,
    pub erratic_window_ns: u64,
    pub open_ns: u64,
    /// Below this rim speed a wheel reads "no signal".
    pub open_speed_mps: f64,
    /// The other wheels "turn" above this median rim speed.
    pub turning_mps: f64,
    pub stuck_ns: u64,
    pub stuck_change_mps: f64,
    pub offset_share: f64,
    pub offset_ns: u64,
}

impl WheelSensorSpec {
    /// The defaults of the daemon's `[supervisor]` table for a wheel of
    /// `radius_m` sending every `cycle_ns`.
    pub fn defaults(radius_m: f64, cycle_ns: u64) -> Self {
        const MS: u64 = 1_000_000;
        WheelSensorSpec {
            max_speed_mps: 100.0,
            max_accel_mps2: 2500.0,
            radius_m,
            gap_ns: cycle_ns.saturating_mul(5) / 2,
            min_teeth: 40.0,
            hold_max_ns: 60 * MS,
            erratic_jumps: 3,
            erratic_window_ns: 100 * MS,
            open_ns: 100 * MS,
            open_speed_mps: 0.3,
            turning_mps: 3.0,
            stuck_ns: 100 * MS,
            stuck_change_mps: 0.2,
            offset_share: 0.25,
            offset_ns: 100 * MS,
        }
    }
}

/// Speed allowance of the "above the car" rule (m/s): the reference speed's
/// own error at low speed.
const OFFSET_SLACK_MPS: f64 = 0.5;

/// A wheel counts as released when absd commands it at most this share of
/// the driver's pressure (or 5 bar).
pub const RELEASED_SHARE: f64 = 0.2;

/// What the rest of the car says at this sample.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Context {
    /// Median rim speed of the other wheels (m/s); NaN when not known.
    pub others_mps: f64,
    /// The car's reference speed (m/s); NaN when not known.
    pub v_ref_mps: f64,
    /// The driver brakes (pedal or pressure).
    pub braking: bool,
    /// absd has this wheel's brake released (see [`RELEASED_SHARE`]).
    pub released: bool,
    /// The wheel recovers from a sensor fault (its monitor is faulted for
    /// one of [`SensorFault`]). Not at start-up and not after a timeout:
    /// a wheel first seen reading 0 while the others turn is a wheel the
    /// driver's pressure has locked (absd started or restarted mid-stop),
    /// and holding its samples would keep the ABS off it for the stop.
    pub recovering: bool,
}

/// The verdict on one sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// Use it.
    Good,
    /// Not used and not a fault: the first sample after a gap (the
    /// reference for the next one); the last accepted value stands.
    Hold,
    /// Not used and not yet a fault: a jump beyond what a wheel can do (the
    /// evidence a sender-change check weighs); the last accepted value stands.
    Rejected,
    /// The sensor is faulted.
    Fault(SensorFault),
}

/// How long a condition has held.
#[derive(Clone, Copy, Debug, Default)]
struct Since(Option<u64>);

impl Since {
    /// Tracks `cond` at `t`; true once it has held for `need`.
    fn held(&mut self, cond: bool, t: u64, need: u64) -> bool {
        if !cond {
            self.0 = None;
            return false;
        }
        t.saturating_sub(*self.0.get_or_insert(t)) >= need
    }
}

/// One wheel's sensor judgement.
#[derive(Clone, Copy, Debug)]
pub struct WheelSensor {
    s: WheelSensorSpec,
    /// Last accepted rim speed and when that value first appeared.
    accepted: Option<(f64, u64)>,
    /// Time of the previous sample (any verdict).
    last_t: Option<u64>,
    /// The previous sample came after a gap and was plausible (held as the
    /// reference, or used): the next one after a gap is judged against it.
    chained: bool,
    /// The latest raw value and when it first appeared (stuck detection),
    /// with the others' median then.
    raw: Option<(f64, u64, f64)>,
    /// Times of the recent rejected jumps (ring of the last `erratic_jumps`).
    jumps: [u64; 8],
    n_jumps: usize,
    open: Since,
    offset: Since,
}

impl WheelSensor {
    pub fn new(spec: WheelSensorSpec) -> Self {
        WheelSensor {
            s: spec,
            accepted: None,
            last_t: None,
            chained: false,
            raw: None,
            jumps: [0; 8],
            n_jumps: 0,
            open: Since::default(),
            offset: Since::default(),
        }
    }

    /// The settings.
    pub fn spec(&self) -> &WheelSensorSpec {
        &self.s
    }

    /// Forgets the reference (after a timeout or a fault: the next sample
    /// has none and only becomes one).
    pub fn reset(&mut self) {
        self.accepted = None;
        self.last_t = None;
        self.chained = false;
        self.raw = None;
        self.n_jumps = 0;
        self.open = Since::default();
        self.offset = Since::default();
    }

    /// Judges a sample `omega_radps` (NaN: rejected by the decoder) taken at
    /// `t_ns`; `lost_frames`: frames of the message were rejected since the
    /// previous sample.
    pub fn check(
        &mut self,
        omega_radps: f64,
        t_ns: u64,
        lost_frames: bool,
        cx: Context,
    ) -> Verdict {
        if !omega_radps.is_finite() {
            return Verdict::Fault(SensorFault::Signal);
        }
        let v = omega_radps * self.s.radius_m;
        if !(-0.01..=self.s.max_speed_mps).contains(&v) {
            return Verdict::Fault(SensorFault::Signal);
        }
        // The very first sample (or the first after `reset`) has no
        // predecessor to be a gap after: start-up is not a recovery.
        let gap = !(self
            .last_t
            .replace(t_ns)
            .is_none_or(|p| t_ns.saturating_sub(p) <= self.s.gap_ns)
            && !lost_frames);
        // Only the first sample after a gap is a mere reference. One that
        // follows it, plausible against it, is used even if it too came
        // after a gap: a sender whose frames come 3 ms apart for a while (a
        // busy gateway, the guest's plant) is alive, and holding every such
        // sample would time the wheel out on traffic that never stopped.
        let contiguous = !gap || std::mem::replace(&mut self.chained, false);
        // Conditions against the other wheels (each needs its time).
        let others = cx.others_mps;
        let turning = others.is_finite() && others > self.s.turning_mps;
        let zero = turning && v < self.s.open_speed_mps;
        if self.open.held(zero && cx.released, t_ns, self.s.open_ns) {
            return Verdict::Fault(SensorFault::Open);
        }
        let off = turning
            && if cx.braking {
                let car = if cx.v_ref_mps.is_finite() {
                    cx.v_ref_mps
                } else {
                    others
                };
                v > car * (1.0 + self.s.offset_share) + OFFSET_SLACK_MPS
            } else {
                (v - others).abs() > others * self.s.offset_share
            };
        if self.offset.held(off, t_ns, self.s.offset_ns) {
            return Verdict::Fault(SensorFault::Offset);
        }
        if self.stuck(v, t_ns, others, turning) {
            return Verdict::Fault(SensorFault::Stuck);
        }
        if zero && cx.recovering {
            return Verdict::Hold;
        }
        // The jump check against the last accepted value.
        let Some((pv, pt)) = self.accepted else {
            self.accepted = Some((v, t_ns));
            return self.after(gap, contiguous);
        };
        if v == pv {
            return self.after(gap, contiguous);
        }
        let dt = (t_ns.saturating_sub(pt).max(1) as f64 * 1e-9).min(self.edge_period_s(pv));
        if ((v - pv) / dt).abs() > self.s.max_accel_mps2 {
            return self.jump(t_ns);
        }
        self.accepted = Some((v, t_ns));
        self.after(gap, contiguous)
    }

    /// The verdict on a plausible sample: used where `contiguous`, else
    /// (after a gap the bound has grown with it: a single glitch would
    /// pass) only the reference for the next; a sample after a gap chains
    /// the next one to it.
    fn after(&mut self, gap: bool, contiguous: bool) -> Verdict {
        self.chained = gap;
        if contiguous {
            Verdict::Good
        } else {
            Verdict::Hold
        }
    }

    /// One edge period of a `min_teeth` ring at rim speed `v`, within
    /// [1 frame gap, `hold_max_ns`].
    fn edge_period_s(&self, v: f64) -> f64 {
        let hold_max = self.s.hold_max_ns as f64 * 1e-9;
        let lo = (self.s.gap_ns as f64 * 1e-9 * 0.4).min(hold_max);
        let t = std::f64::consts::TAU * self.s.radius_m
            / (self.s.min_teeth.max(1.0) * v.abs().max(1e-3));
        t.clamp(lo, hold_max)
    }

    /// A rejected jump; a fault once they persist.
    fn jump(&mut self, t_ns: u64) -> Verdict {
        let n = (self.s.erratic_jumps as usize).clamp(1, self.jumps.len());
        self.jumps.copy_within(0..n - 1, 1);
        self.jumps[0] = t_ns;
        self.n_jumps = (self.n_jumps + 1).min(n);
        if self.n_jumps >= n && t_ns.saturating_sub(self.jumps[n - 1]) <= self.s.erratic_window_ns {
            // Faulted: the next sample is the new reference, so that a
            // sensor that is consistent again recovers (through the
            // monitor's good samples) instead of being judged against a
            // value from before the fault forever.
            self.accepted = None;
            self.n_jumps = 0;
            return Verdict::Fault(SensorFault::Erratic);
        }
        Verdict::Rejected
    }

    /// True when the raw value has not moved for `stuck_ns` while the other
    /// wheels' median moved by more than `stuck_change_mps` (0 is the open
    /// rule's, not this one's).
    fn stuck(&mut self, v: f64, t_ns: u64, others: f64, turning: bool) -> bool {
        match self.raw {
            Some((rv, since, o0)) if rv == v => {
                turning
                    && v > self.s.open_speed_mps
                    && t_ns.saturating_sub(since) >= self.s.stuck_ns
                    && o0.is_finite()
                    && (others - o0).abs() > self.s.stuck_change_mps
            }
            _ => {
                self.raw = Some((v, t_ns, others));
                false
            }
        }
    }
}

/// The median of the finite values among `xs` (NaN when none).
pub fn median3(xs: [f64; 3]) -> f64 {
    let mut v = [f64::NAN; 3];
    let mut n = 0;
    for x in xs {
        if x.is_finite() {
            v[n] = x;
            n += 1;
        }
    }
    let v = &mut v[..n];
    v.sort_unstable_by(f64::total_cmp);
    match n {
        0 => f64::NAN,
        1 => v[0],
        2 => 0.5 * (v[0] + v[1]),
        _ => v[1],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    const MS: u64 = 1_000_000;
    const R: f64 = 0.3;

    fn sensor() -> WheelSensor {
        WheelSensor::new(WheelSensorSpec::defaults(R, MS))
    }

    /// The others at `others`, the car at the same speed, the brake released.
    fn cx(others: f64, braking: bool) -> Context {
        Context {
            others_mps: others,
            v_ref_mps: others,
            braking,
            released: true,
            recovering: false,
        }
    }

    /// Feeds a rim-speed sequence one sample per `period` ms; returns the verdicts.
    fn feed(
        s: &mut WheelSensor,
        v: impl Fn(u64) -> f64,
        others: impl Fn(u64) -> f64,
        n: u64,
        braking: bool,
    ) -> Vec<Verdict> {
        (0..n)
            .map(|k| s.check(v(k) / R, k * MS, false, cx(others(k), braking)))
            .collect()
    }

    fn first_fault(vs: &[Verdict]) -> Option<(usize, SensorFault)> {
        vs.iter().enumerate().find_map(|(k, v)| match v {
            Verdict::Fault(f) => Some((k, *f)),
            _ => None,
        })
    }

    #[test]
    fn a_held_value_then_an_edge_is_one_edge_period_not_one_frame() {
        // A wheel decelerating at 100 m/s^2 seen by an edge every 26 ms: the
        // value holds, then changes by 2.6 m/s in one 1 ms frame (2600 m/s^2
        // frame to frame, beyond the 2500 bound) and must not be a jump.
        let mut s = sensor();
        let v = |k: u64| 10.0 - 0.1 * (26 * (k / 26)) as f64;
        let vs = feed(&mut s, v, |k| 10.0 - 0.1 * k as f64 * 0.2, 90, true);
        assert!(vs.iter().all(|v| *v == Verdict::Good), "{vs:?}");
    }

    #[test]
    fn a_single_glitch_costs_one_sample_repeated_ones_are_erratic() {
        let mut s = sensor();
        // 10 m/s in one frame at 20 m/s: far beyond 2500 m/s^2 over the
        // 2.4 ms edge period of a 40-tooth ring.
        let glitch = |k: u64| if k == 50 { 30.0 } else { 20.0 };
        let vs = feed(&mut s, glitch, |_| 20.0, 100, false);
        assert_eq!(vs[50], Verdict::Rejected);
        assert_eq!(vs.iter().filter(|v| **v != Verdict::Good).count(), 1);
        // Three glitches within 100 ms: erratic, on the third.
        let mut s = sensor();
        let often = |k: u64| if k % 20 == 10 { 30.0 } else { 20.0 };
        let vs = feed(&mut s, often, |_| 20.0, 100, false);
        assert_eq!(first_fault(&vs), Some((50, SensorFault::Erratic)));
        // Three spread over more than the window: never a fault.
        let mut s = sensor();
        let rare = |k: u64| if k % 60 == 10 { 30.0 } else { 20.0 };
        assert_eq!(first_fault(&feed(&mut s, rare, |_| 20.0, 400, false)), None);
    }

    #[test]
    fn after_an_erratic_fault_a_consistent_signal_is_good_again() {
        let mut s = sensor();
        let vs = feed(
            &mut s,
            |k| if k < 10 { 20.0 } else { 10.0 },
            |_| 20.0,
            40,
            true,
        );
        assert_eq!(first_fault(&vs), Some((12, SensorFault::Erratic)));
        assert!(vs[13..].iter().all(|v| *v == Verdict::Good), "{vs:?}");
    }

    #[test]
    fn an_open_sensor_dropping_to_zero_is_erratic_within_three_frames() {
        let mut s = sensor();
        let vs = feed(
            &mut s,
            |k| if k < 100 { 20.0 } else { 0.0 },
            |_| 20.0,
            120,
            true,
        );
        assert_eq!(first_fault(&vs), Some((102, SensorFault::Erratic)));
    }

    #[test]
    fn zero_while_the_others_turn_is_open_a_locked_wheel_that_recovers_is_not() {
        // Decelerating to 0 at a wheel's pace (no jump), then staying there
        // while the others turn: open after 100 ms.
        let mut s = sensor();
        let v = |k: u64| (20.0 - 0.5 * k as f64).max(0.0);
        let vs = feed(&mut s, v, |_| 18.0, 300, true);
        assert_eq!(first_fault(&vs), Some((40 + 100, SensorFault::Open)));
        // A wheel that locks for 60 ms and spins up again: no fault.
        let mut s = sensor();
        let v = |k: u64| match k {
            0..=39 => 20.0 - 0.5 * k as f64,
            40..=99 => 0.0,
            _ => (0.5 * (k - 100) as f64).min(18.0),
        };
        assert_eq!(first_fault(&feed(&mut s, v, |_| 18.0, 300, true)), None);
        // A wheel locked under the driver's pressure (absd not releasing it,
        // e.g. after another fault): no signal is not the verdict.
        let mut s = sensor();
        let locked = Context {
            released: false,
            ..cx(18.0, true)
        };
        let vs: Vec<_> = (0..400u64)
            .map(|k| s.check((20.0 - 0.5 * k as f64).max(0.0) / R, k * MS, false, locked))
            .collect();
        assert_eq!(first_fault(&vs), None);
        // While recovering from a fault, 0 with the others turning is never good.
        let mut s = sensor();
        let rec = Context {
            recovering: true,
            ..cx(18.0, true)
        };
        assert_eq!(s.check(0.0, 0, false, rec), Verdict::Hold);
    }

    #[test]
    fn stuck_while_the_others_change_but_not_when_all_cruise() {
        let mut s = sensor();
        let vs = feed(&mut s, |_| 20.0, |k| 20.0 - 0.008 * k as f64, 400, true);
        // The others moved 0.2 m/s after 25 ms, but the value must be frozen 100 ms.
        assert_eq!(first_fault(&vs), Some((100, SensorFault::Stuck)));
        let mut s = sensor();
        assert_eq!(
            first_fault(&feed(&mut s, |_| 20.0, |_| 20.0, 2000, false)),
            None
        );
    }

    #[test]
    fn thirty_per_cent_off_the_others() {
        // Free rolling, reading 30 % low from the start (a wrong ring, a
        // damaged sensor): offset after 100 ms.
        let mut s = sensor();
        let vs = feed(&mut s, |_| 14.0, |_| 20.0, 300, false);
        assert_eq!(first_fault(&vs), Some((100, SensorFault::Offset)));
        // Braking: 30 % above the others is a fault...
        let mut s = sensor();
        let vs = feed(&mut s, |_| 26.0, |_| 20.0, 300, true);
        assert_eq!(first_fault(&vs), Some((100, SensorFault::Offset)));
        // ...30 % below them is slip, not a fault...
        let mut s = sensor();
        assert_eq!(
            first_fault(&feed(
                &mut s,
                |k| 14.0 + 1e-3 * k as f64,
                |_| 20.0,
                300,
                true
            )),
            None
        );
        // ...and so is a wheel near free rolling while the others slip deeply
        // (ice): above the others, not above the car.
        let mut s = sensor();
        let deep = Context {
            v_ref_mps: 20.0,
            ..cx(13.0, true)
        };
        let vs: Vec<_> = (0..300u64)
            .map(|k| s.check(19.5 / R, k * MS, false, deep))
            .collect();
        assert_eq!(first_fault(&vs), None);
    }

    #[test]
    fn sna_and_range_are_signal_faults_at_once() {
        let mut s = sensor();
        assert_eq!(
            s.check(f64::NAN, 0, false, cx(20.0, false)),
            Verdict::Fault(SensorFault::Signal)
        );
        assert_eq!(
            s.check(1000.0 / R, MS, false, cx(20.0, false)),
            Verdict::Fault(SensorFault::Signal)
        );
    }

    #[test]
    fn after_a_gap_the_sample_is_only_a_reference() {
        let mut s = sensor();
        assert_eq!(
            s.check(20.0 / R, 0, false, cx(20.0, false)),
            Verdict::Good,
            "start-up"
        );
        assert_eq!(s.check(20.0 / R, MS, false, cx(20.0, false)), Verdict::Good);
        assert_eq!(
            s.check(20.1 / R, 10 * MS, false, cx(20.0, false)),
            Verdict::Hold
        );
        assert_eq!(
            s.check(20.1 / R, 11 * MS, false, cx(20.0, false)),
            Verdict::Good
        );
        assert_eq!(
            s.check(20.2 / R, 12 * MS, true, cx(20.0, false)),
            Verdict::Hold
        );
    }

    #[test]
    fn frames_that_keep_coming_after_gaps_are_used_after_the_first() {
        // 1 kHz cycle (gap 2.5 ms), frames 3 ms apart for a while: the first
        // is the reference, the rest are used; the monitor never times out.
        let mut s = sensor();
        let mut m = crate::supervisor::InputMonitor::new(5 * MS, 3);
        assert_eq!(s.check(20.0 / R, 0, false, cx(20.0, false)), Verdict::Good);
        m.update(crate::supervisor::Sample::Good, 0);
        let mut verdicts = vec![];
        for k in 1..=10u64 {
            let v = s.check(
                (20.0 - 0.01 * k as f64) / R,
                3 * k * MS,
                false,
                cx(20.0, false),
            );
            verdicts.push(v);
            let sample = if v == Verdict::Good {
                crate::supervisor::Sample::Good
            } else {
                crate::supervisor::Sample::Nothing
            };
            assert_eq!(
                m.update(sample, 3 * k * MS),
                crate::supervisor::Transition::None
            );
        }
        assert_eq!(verdicts[0], Verdict::Hold);
        assert!(
            verdicts[1..].iter().all(|&v| v == Verdict::Good),
            "{verdicts:?}"
        );
        // (After a contiguous sample the next gap is a first one again:
        // `after_a_gap_the_sample_is_only_a_reference`.)
    }

    #[test]
    fn median_of_the_finite_others() {
        assert_eq!(median3([3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median3([3.0, f64::NAN, 1.0]), 2.0);
        assert_eq!(median3([f64::NAN, 5.0, f64::NAN]), 5.0);
        assert!(median3([f64::NAN; 3]).is_nan());
    }
}
