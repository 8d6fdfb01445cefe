//! Yaw-moment control across the wheels, applied after the four per-wheel
//! laws: what production ABS adds so that a car braking on split μ stays
//! straight, and what the paper's per-wheel law has nothing of.
//!
//! With each wheel at its own friction limit, a split-μ road (one side
//! icy) gives the high-μ side several times the braking force of the other
//! side, and that yaw moment turns the car faster than a driver can
//! counter-steer. Two rules, both of which only ever *lower* a torque:
//! - **Yaw-moment build-up limit per axle**: the torque difference across
//!   an axle may exceed a free margin (`free_ratio` of the lower torque)
//!   only by an allowance that grows at `front_build_rate_bar_per_s` /
//!   `rear_build_rate_bar_per_s` (times that axle's brake gain). The high-μ
//!   wheel's pressure so builds up slowly while the driver counter-steers;
//!   on a uniform road the two wheels of an axle propose about the same
//!   torque and the limit never acts. The allowance follows the proposed
//!   difference downwards at once, so a later split (a μ jump under one
//!   side) starts from the difference then in force.
//! - **Rear axle select-low** is the rear limit with a build rate of 0: the
//!   rear wheels then differ by at most the free margin, the rear axle adds
//!   almost no yaw moment and keeps its lateral grip. Production ABS does
//!   that; on the test matrix it costs 18-25 % of stopping distance on
//!   split μ 0.9/0.3 (the high-μ rear wheel brakes at 0.3), so the default
//!   lets the rear difference build up slowly instead (measured figures in
//!   the README).
//!
//! - **The car's yaw rate, where it publishes one** (`[inputs.yaw_rate]`):
//!   the build rates above are what a driver needs when nothing says how
//!   the car responds. With the yaw rate measured, the allowance grows
//!   `fast_build_factor` times faster while the car does not turn
//!   (|yaw rate| below `yaw_rate_ok_radps`: the moments cancel, as on a
//!   checkerboard of patches, or the driver holds the car), at the base rate
//!   up to `yaw_rate_max_radps`, and not at all beyond (the car turns: only
//!   the driver's counter-steer and time help). Measured over the test
//!   matrix (`tests/matrix/run --compare` with and without the input): split
//!   μ 3 % shorter (1.116 against 1.151 × the oracle, geometric mean of 18
//!   cells) at a heading change of at most 7.7° (6.7° without), the
//!   checkerboard 1 % shorter (1.297 against 1.310 ×); it is no cure for
//!   patchy roads (README).
//!
//! - **A split needs evidence on one side** (`split_evidence_s`): the limit
//!   acts, and the split state (every wheel's reference slip bounded to
//!   `split_slip_max` for `SPLIT_HOLD_S`) starts, only while the axle's
//!   proposed torque difference, signed and low-pass filtered (1 s),
//!   exceeds the free margin. On a uniform road with a noisy sensor or a
//!   tone ring the two wheels of an axle are no longer exact twins: their
//!   law cycles drift out of phase, their proposals differ by more than the
//!   free margin by turns, left then right, and each such step used to be
//!   cut (so the adaptive search lost that half-cycle) and to start the
//!   split state, bounding λr to 0.15 under a friction peak at 0.31-0.40
//!   (1.12-1.34 × the oracle on those roads, docs/results.md). Their
//!   filtered difference stays near zero; a split road's stays on one side
//!   and passes the margin within 40-60 ms (split 0.9/0.3), while the high
//!   side's pressure is still building. The time constant was chosen over
//!   the test matrix with the evidence gating the split state alone: 0.1,
//!   0.3, 0.5, 1 and 2 s shortened the noisy and tone-ring stops more the
//!   longer it was, left the exact-sensor cells as they were, and moved
//!   two split-μ cells' steering (hatchback, magic-formula tyres, 10 ms and
//!   15+3 ms hydraulics) over 112-138° and 96-124° with no order in τ
//!   (113.2° and 119.5° at 0): those cells are at the edge of the 120°
//!   limit whatever the key. Gating the limit too, at 1 s, then shortened
//!   the noisy and tone-ring stops further and lowered the split cells'
//!   steering (figures in docs/results.md).
//!
//! The allowance follows a smaller wish at once. Tried and measured the other
//! way (issue 23: the wish through a 3-50 ms low pass, so that the high
//! wheel's dips in its law's cycle did not reset it): split μ got 6-8 %
//! shorter, but the heading change rose from at most 7.7° to 14-15° and the
//! steering from 96° to about 190° (`tests/matrix/run --road "split 0.9/0.3"
//! --road "mf split 0.9/0.3"`), over the limits of 10° and 120°: the collapse
//! at a dip is part of what holds the car straight.
//!
//! Why torques and not μ̂: every controller kind proposes a torque, and a
//! torque difference is what makes the yaw moment. The module keeps one
//! allowed difference per axle as its state and is stepped once per control
//! period.

use serde::Deserialize;

use super::ControlConfigError;

/// `[yaw_control]` of the daemon (every key optional; the defaults are the
/// recommended configuration).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CrossWheelConfig {
    /// Both rules on (true) or the four wheels independent (false).
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Largest growth rate of the front torque difference (bar/s of front
    /// brake pressure), 0..=100 000.
    #[serde(default = "d_front")]
    pub front_build_rate_bar_per_s: f64,
    /// Largest growth rate of the rear torque difference (bar/s of rear
    /// brake pressure), 0..=100 000; 0 = strict select-low.
    #[serde(default = "d_rear")]
    pub rear_build_rate_bar_per_s: f64,
    /// Difference across an axle always allowed, as a fraction of the lower
    /// torque (0..=1): the axle counts as split beyond it.
    #[serde(default = "d_free")]
    pub free_ratio: f64,
    /// While an axle is split (and for `SPLIT_HOLD_S` after), every wheel's
    /// reference slip is at most this (0.02..=1; 1 = no bound): past the
    /// friction peak a tyre trades lateral grip for little braking, and on
    /// split friction the low side's lateral grip is what keeps the car
    /// straight.
    #[serde(default = "d_split_slip")]
    pub split_slip_max: f64,
    /// Time constant (s) of the evidence that an axle is split (0..=2): the
    /// axle's proposed torque difference, signed and low-pass filtered, must
    /// exceed the free margin before the limit acts and the split state
    /// (`split_slip_max`) starts. Twin wheels whose cycles run out of
    /// phase on a uniform road differ by turns, left then right, and their
    /// filtered difference stays small; a split road's stays on one side.
    /// 0: no evidence needed (the limit on every step, as before this key).
    #[serde(default = "d_split_evidence")]
    pub split_evidence_s: f64,
    /// With `[inputs.yaw_rate]`: below this yaw rate (rad/s) the allowance
    /// grows `fast_build_factor` times faster (0.001..=1; default 0.03).
    #[serde(default)]
    pub yaw_rate_ok_radps: Option<f64>,
    /// With `[inputs.yaw_rate]`: above this yaw rate the allowance does not
    /// grow (0.001..=2, above `yaw_rate_ok_radps`; default 0.10).
    #[serde(default)]
    pub yaw_rate_max_radps: Option<f64>,
    /// With `[inputs.yaw_rate]`: the growth factor while the car does not
    /// turn (1..=100; default 8).
    #[serde(default)]
    pub fast_build_factor: Option<f64>,
}

/// Defaults of the yaw-rate keys.
pub const D_YAW_OK: f64 = 0.03;
pub const D_YAW_MAX: f64 = 0.10;
pub const D_FAST: f64 = 8.0;

fn yes() -> bool {
    true
}
fn d_front() -> f64 {
    600.0
}
fn d_rear() -> f64 {
    100.0
}
fn d_free() -> f64 {
    0.2
}
fn d_split_slip() -> f64 {
    crate::control::PAPER_SLIP_REF
}
fn d_split_evidence() -> f64 {
    1.0
}

/// How long an axle counts as split after its limit last acted (s).
pub const SPLIT_HOLD_S: f64 = 0.5;

impl Default for CrossWheelConfig {
    fn default() -> Self {
        CrossWheelConfig {
            enabled: true,
            front_build_rate_bar_per_s: d_front(),
            rear_build_rate_bar_per_s: d_rear(),
            free_ratio: d_free(),
            split_slip_max: d_split_slip(),
            split_evidence_s: d_split_evidence(),
            yaw_rate_ok_radps: None,
            yaw_rate_max_radps: None,
            fast_build_factor: None,
        }
    }
}

/// Largest build rate accepted (bar/s).
pub const MAX_BUILD_RATE_BAR_PER_S: f64 = 100_000.0;

impl CrossWheelConfig {
    /// Checks the bounds; the error names the key.
    pub fn validate(&self) -> Result<(), ControlConfigError> {
        if !(self.split_slip_max.is_finite() && (0.02..=1.0).contains(&self.split_slip_max)) {
            return Err(super::invalid(
                "split_slip_max",
                self.split_slip_max,
                "must be a slip in 0.02..=1",
            ));
        }
        if !(self.split_evidence_s.is_finite() && (0.0..=2.0).contains(&self.split_evidence_s)) {
            return Err(super::invalid(
                "split_evidence_s",
                self.split_evidence_s,
                "must be a time in 0..=2 s",
            ));
        }
        if !(self.free_ratio.is_finite() && (0.0..=1.0).contains(&self.free_ratio)) {
            return Err(super::invalid(
                "free_ratio",
                self.free_ratio,
                "must be a number in 0..=1",
            ));
        }
        for (key, r) in [
            (
                "front_build_rate_bar_per_s",
                self.front_build_rate_bar_per_s,
            ),
            ("rear_build_rate_bar_per_s", self.rear_build_rate_bar_per_s),
        ] {
            if !(r.is_finite() && (0.0..=MAX_BUILD_RATE_BAR_PER_S).contains(&r)) {
                return Err(super::invalid(
                    key,
                    r,
                    format!("must be a number in 0..={MAX_BUILD_RATE_BAR_PER_S} bar/s"),
                ));
            }
        }
        let (ok, max, fast) = self.yaw();
        for (key, v, lo, hi) in [
            ("yaw_rate_ok_radps", ok, 0.001, 1.0),
            ("yaw_rate_max_radps", max, 0.001, 2.0),
            ("fast_build_factor", fast, 1.0, 100.0),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(super::invalid(
                    key,
                    v,
                    format!("must be a number in {lo}..={hi}"),
                ));
            }
        }
        if max <= ok {
            return Err(super::invalid(
                "yaw_rate_max_radps",
                max,
                "must be above yaw_rate_ok_radps",
            ));
        }
        Ok(())
    }

    /// True when a yaw-rate key is given (they need `[inputs.yaw_rate]`).
    pub fn uses_yaw_rate(&self) -> bool {
        self.yaw_rate_ok_radps.is_some()
            || self.yaw_rate_max_radps.is_some()
            || self.fast_build_factor.is_some()
    }

    /// (yaw_rate_ok, yaw_rate_max, fast_build_factor), defaults filled in.
    pub fn yaw(&self) -> (f64, f64, f64) {
        (
            self.yaw_rate_ok_radps.unwrap_or(D_YAW_OK),
            self.yaw_rate_max_radps.unwrap_or(D_YAW_MAX),
            self.fast_build_factor.unwrap_or(D_FAST),
        )
    }

    /// The allowance's growth factor at a measured yaw rate (none: 1).
    pub fn growth(&self, yaw_rate_radps: Option<f64>) -> f64 {
        let Some(r) = yaw_rate_radps.filter(|r| r.is_finite()) else {
            return 1.0;
        };
        let (ok, max, fast) = self.yaw();
        match r.abs() {
            a if a < ok => fast,
            a if a < max => 1.0,
            _ => 0.0,
        }
    }
}

/// Time constant of the low wheel's torque as the reference of the cap (s).
/// The low wheel's own law modulates its torque (dither, limit cycles) at
/// 10-60 ms; a cap that followed it would modulate the high wheel in phase,
/// and the adaptive search of the low wheel would see its own dither in the
/// car's deceleration and load transfer and drift.
pub const LOW_FILTER_S: f64 = 0.05;

/// One axle's allowed torque difference.
#[derive(Clone, Copy, Debug, Default)]
struct Axle {
    /// Growth of the allowed difference per second (N m/s).
    rate_nm_per_s: f64,
    /// Allowed difference beyond the free margin (N m).
    allowed: f64,
    /// The lower torque of the axle, low-pass filtered (N m); None = not yet.
    low: Option<f64>,
    /// Time constant of the split evidence (s; 0: none needed).
    evidence_s: f64,
    /// The proposed difference (first wheel minus second), low-pass
    /// filtered with the evidence time constant (N m).
    diff: f64,
}

impl Axle {
    /// Limits the higher of `torque[a]`, `torque[b]` to the (filtered)
    /// lower plus the free margin plus the allowance; grows the allowance at
    /// the rate limit, lets it follow a smaller wish at once; only while
    /// the filtered difference says the axle is split. True when the limit
    /// acted (the axle is split).
    fn apply(
        &mut self,
        torque: &mut [f64; 4],
        a: usize,
        b: usize,
        free_ratio: f64,
        dt: f64,
        growth: f64,
    ) -> bool {
        let evidence_s = self.evidence_s;
        let kd = if evidence_s > 0.0 {
            dt / (evidence_s + dt)
        } else {
            1.0
        };
        self.diff += kd * ((torque[a] - torque[b]) - self.diff);
        let (lo, hi) = if torque[a] <= torque[b] {
            (a, b)
        } else {
            (b, a)
        };
        let now = torque[lo].max(0.0);
        let k = dt / (LOW_FILTER_S + dt);
        let low = self.low.map_or(now, |f| f + k * (now - f));
        self.low = Some(low);
        let free = free_ratio * low;
        let wanted = (torque[hi] - low - free).max(0.0);
        self.allowed = wanted.min(self.allowed + growth * self.rate_nm_per_s * dt);
        // Never below the low wheel's own torque: the cap only evens out.
        let cap = (low + free + self.allowed).max(torque[lo]);
        let one_sided = evidence_s == 0.0 || self.diff.abs() > free;
        let capped = one_sided && torque[hi] > cap;
        if capped {
            torque[hi] = cap;
        }
        capped
    }

    fn reset(&mut self) {
        self.allowed = 0.0;
        self.low = None;
        self.diff = 0.0;
    }
}

/// The cross-wheel state: the allowed torque difference of each axle.
#[derive(Clone, Debug)]
pub struct CrossWheel {
    cfg: CrossWheelConfig,
    enabled: bool,
    free_ratio: f64,
    split_slip_max: f64,
    front: Axle,
    rear: Axle,
    /// Time left in the split state (s).
    split_left: f64,
}

/// Wheel indices, FL FR RL RR as everywhere.
const FL: usize = 0;
const FR: usize = 1;
const RL: usize = 2;
const RR: usize = 3;

impl CrossWheel {
    /// For a car whose front and rear brakes give `front_torque_per_bar`
    /// and `rear_torque_per_bar` N m/bar.
    pub fn new(
        cfg: &CrossWheelConfig,
        front_torque_per_bar: f64,
        rear_torque_per_bar: f64,
    ) -> CrossWheel {
        let axle = |rate: f64, gain: f64| Axle {
            rate_nm_per_s: rate * gain,
            evidence_s: cfg.split_evidence_s,
            ..Axle::default()
        };
        CrossWheel {
            cfg: *cfg,
            enabled: cfg.enabled,
            free_ratio: cfg.free_ratio,
            split_slip_max: cfg.split_slip_max,
            split_left: 0.0,
            front: axle(cfg.front_build_rate_bar_per_s, front_torque_per_bar),
            rear: axle(cfg.rear_build_rate_bar_per_s, rear_torque_per_bar),
        }
    }

    /// Back to the state at construction.
    pub fn reset(&mut self) {
        self.front.reset();
        self.rear.reset();
        self.split_left = 0.0;
    }

    /// The bound of every wheel's reference slip for the next period
    /// (`None` unless an axle was split within the last `SPLIT_HOLD_S`).
    pub fn slip_ref_max(&self) -> Option<f64> {
        (self.enabled && self.split_left > 0.0 && self.split_slip_max < 1.0)
            .then_some(self.split_slip_max)
    }

    /// Limits the proposed torques (N m, FL FR RL RR) of one period `dt_s`
    /// in place. `controlled[k]` is false for a wheel that is not under
    /// control (unusable sensor, hand-back): such a wheel is neither changed
    /// nor used as a reference, and its axle is left alone. Never raises a
    /// torque, never lowers one below the lower of its axle.
    pub fn apply(
        &mut self,
        torque: &mut [f64; 4],
        controlled: [bool; 4],
        dt_s: f64,
        yaw_rate_radps: Option<f64>,
    ) {
        if !self.enabled {
            return;
        }
        let growth = self.cfg.growth(yaw_rate_radps);
        let dt = if dt_s.is_finite() && dt_s > 0.0 {
            dt_s
        } else {
            0.0
        };
        let mut split = false;
        for (axle, a, b) in [(&mut self.front, FL, FR), (&mut self.rear, RL, RR)] {
            if controlled[a] && controlled[b] {
                split |= axle.apply(torque, a, b, self.free_ratio, dt, growth);
            } else {
                axle.reset();
            }
        }
        self.split_left = if split {
            SPLIT_HOLD_S
        } else {
            (self.split_left - dt).max(0.0)
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The limit's own rules, every step (no evidence needed: the tests
    /// of `split_evidence_s` build their own).
    fn cw(front: f64, rear: f64) -> CrossWheel {
        cw_evidence(front, rear, 0.0)
    }

    fn cw_evidence(front: f64, rear: f64, evidence_s: f64) -> CrossWheel {
        CrossWheel::new(
            &CrossWheelConfig {
                front_build_rate_bar_per_s: front,
                rear_build_rate_bar_per_s: rear,
                split_evidence_s: evidence_s,
                ..CrossWheelConfig::default()
            },
            20.0,
            12.0,
        )
    }

    #[test]
    fn uniform_road_is_left_alone() {
        let mut c = cw(300.0, 50.0);
        for k in 0..1000 {
            let t = 1500.0 + 10.0 * (k % 7) as f64;
            let mut q = [t, t + 30.0, 900.0, 880.0 + (k % 3) as f64];
            let before = q;
            c.apply(&mut q, [true; 4], 0.001, None);
            assert_eq!(q, before);
        }
    }

    #[test]
    fn rate_zero_is_select_low_within_the_free_margin() {
        let mut c = cw(300.0, 0.0);
        for _ in 0..100 {
            let mut q = [1000.0, 1000.0, 300.0, 900.0];
            c.apply(&mut q, [true; 4], 0.001, None);
            assert_eq!([q[2], q[3]], [300.0, 360.0]);
            let mut q = [1000.0, 1000.0, 900.0, 300.0];
            c.apply(&mut q, [true; 4], 0.001, None);
            assert_eq!([q[2], q[3]], [360.0, 300.0]);
        }
        // A wheel not under control is neither a reference nor limited.
        let mut q = [1000.0, 1000.0, 300.0, 900.0];
        c.apply(&mut q, [true, true, false, true], 0.001, None);
        assert_eq!([q[2], q[3]], [300.0, 900.0]);
    }

    #[test]
    fn the_difference_builds_at_the_rate_limit() {
        let mut c = cw(100.0, 50.0);
        // Split from the start: left (FL, RL) low, right high.
        let mut last = 0.0;
        for k in 1..=500 {
            let mut q = [500.0, 3000.0, 300.0, 1800.0];
            c.apply(&mut q, [true; 4], 0.001, None);
            assert_eq!(
                (q[0], q[2]),
                (500.0, 300.0),
                "the low wheels are never changed"
            );
            let t = 0.001 * k as f64;
            let front = 500.0 + 0.2 * 500.0 + 100.0 * 20.0 * t;
            let rear = 300.0 + 0.2 * 300.0 + 50.0 * 12.0 * t;
            assert!((q[1] - front).abs() < 1e-9, "step {k}: {} vs {front}", q[1]);
            assert!((q[3] - rear).abs() < 1e-9, "step {k}: {} vs {rear}", q[3]);
            assert!(q[1] >= last);
            last = q[1];
        }
        // The wish shrinks: the allowance follows it down at once...
        let mut q = [500.0, 700.0, 300.0, 300.0];
        c.apply(&mut q, [true; 4], 0.001, None);
        assert_eq!(q[1], 700.0);
        // ...and grows again only at the rate limit.
        let mut q = [500.0, 3000.0, 300.0, 300.0];
        c.apply(&mut q, [true; 4], 0.001, None);
        assert!((q[1] - (700.0 + 2.0)).abs() < 1e-9, "{}", q[1]);
    }

    #[test]
    fn the_yaw_rate_sets_how_fast_the_difference_may_grow() {
        let cfg = CrossWheelConfig {
            front_build_rate_bar_per_s: 100.0,
            ..CrossWheelConfig::default()
        };
        let run = |yaw: Option<f64>| {
            let mut c = CrossWheel::new(&cfg, 20.0, 12.0);
            let mut q = [0.0; 4];
            for _ in 0..100 {
                q = [500.0, 3000.0, 900.0, 900.0];
                c.apply(&mut q, [true; 4], 0.001, yaw);
            }
            q[1] - (500.0 + 0.2 * 500.0)
        };
        // 100 ms at 100 bar/s x 20 N m/bar: 200 N m without a yaw rate or at
        // a moderate one; 8 x that while the car does not turn; nothing
        // while it turns.
        assert!((run(None) - 200.0).abs() < 1e-6);
        assert!((run(Some(0.05)) - 200.0).abs() < 1e-6);
        assert!((run(Some(-0.01)) - 1600.0).abs() < 1e-6);
        assert!(run(Some(0.2)).abs() < 1e-6);
        assert_eq!(
            cfg.growth(Some(f64::NAN)),
            1.0,
            "a bad sample is no yaw rate"
        );
        assert!(!cfg.uses_yaw_rate());
        let bad = CrossWheelConfig {
            yaw_rate_ok_radps: Some(0.2),
            yaw_rate_max_radps: Some(0.1),
            ..cfg
        };
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .contains("yaw_rate_max_radps"));
    }

    #[test]
    fn never_raises_a_torque_and_can_be_disabled() {
        let mut c = cw(300.0, 0.0);
        for k in 0..2000u32 {
            let x = |i: u32| f64::from((k * 7919 + i * 104_729) % 3000);
            let mut q = [x(1), x(2), x(3), x(4)];
            let before = q;
            c.apply(&mut q, [k % 3 != 0, true, k % 5 != 0, true], 0.001, None);
            for (i, pair) in [(0, 1), (1, 0), (2, 3), (3, 2)] {
                assert!(q[i] <= before[i], "{k}: {q:?} vs {before:?}");
                assert!(
                    q[i] >= before[i].min(before[pair]),
                    "{k}: {q:?} vs {before:?}"
                );
            }
        }
        let mut off = CrossWheel::new(
            &CrossWheelConfig {
                enabled: false,
                ..CrossWheelConfig::default()
            },
            20.0,
            12.0,
        );
        let mut q = [500.0, 3000.0, 300.0, 1800.0];
        off.apply(&mut q, [true; 4], 0.001, None);
        assert_eq!(q, [500.0, 3000.0, 300.0, 1800.0]);
    }

    #[test]
    fn a_split_axle_bounds_the_reference_slip_for_a_while() {
        let mut c = cw_evidence(100.0, 50.0, CrossWheelConfig::default().split_evidence_s);
        let mut q = [1000.0, 1000.0, 900.0, 880.0];
        c.apply(&mut q, [true; 4], 0.001, None);
        assert_eq!(c.slip_ref_max(), None);
        // A split road: one side's proposal far above the other's. The
        // filtered difference passes the free margin within 60 ms here
        // (where the lower side's torque also halves at the split).
        for k in 0..80 {
            if k == 40 {
                assert_eq!(c.slip_ref_max(), None, "not yet after 40 ms");
            }
            let mut q = [500.0, 3000.0, 300.0, 1800.0];
            c.apply(&mut q, [true; 4], 0.001, None);
        }
        assert_eq!(c.slip_ref_max(), Some(0.15));
        for _ in 0..((SPLIT_HOLD_S / 0.001) as usize - 2) {
            let mut q = [1000.0, 1000.0, 900.0, 880.0];
            c.apply(&mut q, [true; 4], 0.001, None);
        }
        assert_eq!(c.slip_ref_max(), Some(0.15));
        // It ends SPLIT_HOLD_S after the limit last acted; the limit acts on
        // while the filtered lower torque climbs back (0.05 s time constant).
        let mut more = 0;
        while c.slip_ref_max().is_some() {
            let mut q = [1000.0, 1000.0, 900.0, 880.0];
            c.apply(&mut q, [true; 4], 0.001, None);
            more += 1;
            assert!(more < 300, "still split 0.3 s after the hold");
        }
    }

    /// Twin wheels on a uniform road whose law cycles run out of phase (35 ms,
    /// half a cycle apart): their proposals differ by far more than the free
    /// margin by turns, but the filtered difference stays small: the limit
    /// leaves them alone and the axle is not taken for split. With the
    /// evidence off (`split_evidence_s = 0`) the same proposals are cut and
    /// start the split state.
    #[test]
    fn out_of_phase_twins_are_not_a_split_road() {
        let twins = |k: usize| {
            let phase = (k % 35) as f64 / 35.0 * std::f64::consts::TAU;
            let a = 1500.0 + 600.0 * phase.sin();
            let b = 1500.0 - 600.0 * phase.sin();
            [a, b, 0.6 * a, 0.6 * b]
        };
        let run = |evidence_s: f64| {
            let mut c = cw_evidence(d_front(), d_rear(), evidence_s);
            let (mut capped, mut split) = (0, 0);
            for k in 0..2000 {
                let mut q = twins(k);
                let before = q;
                c.apply(&mut q, [true; 4], 0.001, None);
                capped += usize::from(q != before);
                split += usize::from(c.slip_ref_max().is_some());
            }
            (capped, split)
        };
        let (capped, split) = run(CrossWheelConfig::default().split_evidence_s);
        assert_eq!((capped, split), (0, 0), "out-of-phase twins are left alone");
        let (capped_off, split_off) = run(0.0);
        assert!(
            capped_off > 100,
            "without the evidence: {capped_off} steps cut"
        );
        assert!(
            split_off > 1500,
            "without the evidence: {split_off} steps split"
        );
    }

    #[test]
    fn bounds_are_checked() {
        let ok = CrossWheelConfig::default();
        assert!(ok.validate().is_ok());
        for (bad, key) in [
            (
                CrossWheelConfig {
                    free_ratio: 1.5,
                    ..ok
                },
                "free_ratio",
            ),
            (
                CrossWheelConfig {
                    front_build_rate_bar_per_s: -1.0,
                    ..ok
                },
                "front_build_rate_bar_per_s",
            ),
            (
                CrossWheelConfig {
                    rear_build_rate_bar_per_s: f64::NAN,
                    ..ok
                },
                "rear_build_rate_bar_per_s",
            ),
            (
                CrossWheelConfig {
                    split_evidence_s: 3.0,
                    ..ok
                },
                "split_evidence_s",
            ),
        ] {
            assert!(bad.validate().unwrap_err().to_string().contains(key));
        }
    }
}
