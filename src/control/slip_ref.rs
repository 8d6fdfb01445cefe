//! The reference slip λr: a fixed number (the paper: 0.15) or `"adaptive"`.
//!
//! The adaptive reference is an extremum search for the slip of peak
//! friction that uses only the controller's own signals (measured λ and the
//! estimate μ̂). λr is a square wave of ±`slip_ref_dither` × centre around a
//! centre slip; each half-cycle (`slip_ref_half_period_s`, by default
//! 4 max(1/k1, ε) + modelled dead time: 4 ms with the paper's gains) the
//! means of λ and μ̂ over its settled last two thirds are taken, the secant
//! slope between consecutive half-cycles gives d ln μ/dλ, and the centre moves
//! by `slip_ref_gain` × that slope (at most `slip_ref_max_step` × centre per
//! half-cycle), within [`slip_ref_min`, `slip_ref_max`] (0.03..0.5). The
//! gain is per half-cycle, so a slower loop (longer half-cycles) also moves
//! the centre more slowly (deliberately: its slope estimates are slower too).
//!
//! Why this and not a model fit: μ̂ from the two-time-scale estimator follows
//! μ(λ) within a few control periods (the slip loop and the estimator both
//! act in about 1 ms with the paper's gains), so a fast dither gives a clean
//! slope every few milliseconds with no model of the tyre; a Burckhardt or
//! quadratic fit needs the same excitation and adds a least-squares state that
//! goes ill-conditioned when the slip sits still.
//!
//! Details that matter:
//! - the *relative* slope (dμ/dλ)/μ makes one gain fit ice (μ 0.05) and dry
//!   asphalt (1.17) alike, and the dither is relative to the centre because
//!   friction curves scale with their peak slip (±0.03 fixed would cost 1.4 %
//!   of μ on snow, peak at 0.06; ±3 % costs < 0.1 %);
//! - μ̂ contains the vehicle's own deceleration (μ̂ ≈ μ (1 + c (1 - λ)),
//!   c = J g/(r² Fz), 2 % for the paper's wheel): uncorrected, that bias alone
//!   drags the search down on flat curves, so it is removed from the slope;
//! - a small cost κ (`slip_ref_cost`, per unit slip) on flat curves (ice)
//!   prefers the lower slip, which keeps lateral grip for free.
//!
//! Limitation: tuned and verified on the noise-free quarter car; on the bus
//! the wheel-speed quantisation (0.01 rad/s) adds noise to μ̂ that a longer
//! half-period (or a smaller gain) must average out.

use serde::de::{self, Deserializer, Visitor};
use serde::Deserialize;
use std::fmt;

/// A fixed reference slip or the adaptive peak search.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SlipRef {
    /// Regulate to this slip.
    Fixed(f64),
    /// Search for the slip of peak friction online.
    Adaptive,
}

impl Default for SlipRef {
    fn default() -> Self {
        SlipRef::Fixed(super::PAPER_SLIP_REF)
    }
}

impl<'de> Deserialize<'de> for SlipRef {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = SlipRef;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a slip between 0 and 1 or the string \"adaptive\"")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<SlipRef, E> {
                Ok(SlipRef::Fixed(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<SlipRef, E> {
                Ok(SlipRef::Fixed(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<SlipRef, E> {
                Ok(SlipRef::Fixed(v as f64))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<SlipRef, E> {
                if v == "adaptive" {
                    Ok(SlipRef::Adaptive)
                } else if let Ok(x) = v.trim().parse::<f64>() {
                    // Environment overrides arrive as strings.
                    Ok(SlipRef::Fixed(x))
                } else {
                    Err(E::invalid_value(de::Unexpected::Str(v), &self))
                }
            }
        }
        d.deserialize_any(V)
    }
}

/// Tuning of the adaptive search (keys of the two-time-scale `[controller]`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptiveSlipConfig {
    /// Lower bound of λr.
    pub min: f64,
    /// Upper bound of λr.
    pub max: f64,
    /// Where the search starts.
    pub start: f64,
    /// Dither amplitude as a fraction of the centre slip.
    pub dither_rel: f64,
    /// Duration of one dither half-cycle (s) near the peak (fine search).
    pub half_period_s: f64,
    /// Duration of one half-cycle while the slope is steep (coarse search;
    /// at most `half_period_s`).
    pub coarse_half_period_s: f64,
    /// Cost κ per unit slip, relative to μ: the objective is ln μ - κ λ.
    pub cost: f64,
    /// Gradient gain: centre move per half-cycle per unit relative slope.
    pub gain: f64,
    /// Largest move per half-cycle, relative to the centre.
    pub max_step_rel: f64,
    /// c = J g / (r² Fz): the part of μ̂ that is vehicle deceleration
    /// (μ̂ ≈ μ (1 + c (1 - λ))); set from the wheel parameters.
    pub decel_coupling: f64,
}

/// Running state of the reference: the fixed value or the peak search.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SlipRefState {
    fixed: Option<f64>,
    cfg: AdaptiveSlipConfig,
    centre: f64,
    /// +1 while dithering high, -1 low.
    phase: f64,
    /// Time spent in the current half-cycle.
    t_in_half: f64,
    /// Sums over the settled part of the current half-cycle: λ, μ̂, count,
    /// steps with the controller intervening.
    acc: [f64; 4],
    /// Mean (λ, μ̂) and reference of the previous half-cycle, if it was
    /// usable (see [`SlipRefState::update`]).
    prev: Option<(f64, f64, f64)>,
    /// Coarse search (short half-cycles) while far from the peak.
    coarse: bool,
    /// Consecutive unusable pairs of coarse half-cycles.
    coarse_misses: u8,
    /// The braking onset, before the first intervention: the driver's ramp
    /// takes the wheel through the lower part of its friction curve, and
    /// the controller's own (λ, μ̂) there place the first centre.
    onset: Onset,
}

/// What the onset scan keeps: least-squares sums of μ̂ against λ over the
/// upper part of the scanned range, and the highest μ̂ with its slip.
#[derive(Clone, Copy, Debug, Default)]
struct Onset {
    /// The first intervention has happened (the scan is over).
    done: bool,
    /// n, Σλ, Σμ̂, Σλ², Σλμ̂ over λ in [ONSET_FROM × start, start].
    sums: [f64; 5],
    /// Highest μ̂ seen and the slip where it was.
    best: (f64, f64),
}

/// Lower end of the onset regression, relative to the starting slip.
const ONSET_FROM: f64 = 0.6;

impl Onset {
    fn add(&mut self, slip: f64, mu: f64, start: f64) {
        if mu > self.best.0 {
            self.best = (mu, slip);
        }
        if slip >= ONSET_FROM * start && slip <= start {
            let s = &mut self.sums;
            s[0] += 1.0;
            s[1] += slip;
            s[2] += mu;
            s[3] += slip * slip;
            s[4] += slip * mu;
        }
    }

    /// The first centre, from the scan and the slip and μ̂ now: the slip of
    /// the highest μ̂ if the curve has clearly fallen since; two coarse steps
    /// up if it still rose steeply at the end of the scan; else `start`.
    fn first_centre(&self, slip: f64, mu: f64, cfg: &AdaptiveSlipConfig) -> f64 {
        let (best_mu, best_slip) = self.best;
        if best_mu > 1e-3 && mu < ONSET_FALL * best_mu && slip > 1.3 * best_slip {
            return super::clampf(best_slip, cfg.min, cfg.max);
        }
        let [n, sl, sm, sll, slm] = self.sums;
        let den = n * sll - sl * sl;
        if n >= 5.0 && den > 0.0 && sm > 0.0 {
            let slope = (n * slm - sl * sm) / den;
            // Relative to μ̂ at the top of the range (the mean would
            // overstate it on a concave curve).
            let mu_top = sm / n + slope * (cfg.start - sl / n);
            if mu_top > 1e-3 && slope / mu_top > COARSE_ENTER {
                let up = (1.0 + cfg.max_step_rel) * (1.0 + cfg.max_step_rel);
                return super::clampf(cfg.start * up, cfg.min, cfg.max);
            }
        }
        cfg.start
    }
}

/// μ̂ below this fraction of the onset's highest counts as past the peak.
const ONSET_FALL: f64 = 0.98;

/// Relative slope |d ln μ/dλ| above which the search is coarse (enter) and
/// below which it turns fine (leave). Far from the peak the slope is steep
/// and a short half-cycle's transient bias (about 0.4 in relative slope,
/// measured on the matrix with 15 + 3 ms hydraulics) cannot change the
/// direction of the move; near the peak only the long half-cycle is unbiased.
const COARSE_ENTER: f64 = 2.0;
/// Relative change of the half-cycle mean of μ̂ that counts as a friction
/// jump (a ±3 % dither moves μ̂ by a few per cent at most).
const JUMP_REL: f64 = 0.25;
const COARSE_LEAVE: f64 = 1.0;

impl SlipRefState {
    pub(crate) fn new(slip_ref: SlipRef, cfg: AdaptiveSlipConfig) -> Self {
        let mut s = SlipRefState {
            fixed: match slip_ref {
                SlipRef::Fixed(x) => Some(x),
                SlipRef::Adaptive => None,
            },
            cfg,
            centre: 0.0,
            phase: 1.0,
            t_in_half: 0.0,
            acc: [0.0; 4],
            prev: None,
            coarse: true,
            coarse_misses: 0,
            onset: Onset::default(),
        };
        s.reset();
        s
    }

    pub(crate) fn reset(&mut self) {
        self.centre = self.cfg.start;
        self.phase = 1.0;
        self.t_in_half = 0.0;
        self.acc = [0.0; 4];
        self.prev = None;
        self.coarse = true;
        self.coarse_misses = 0;
        self.onset = Onset::default();
    }

    /// The centre of the search (the fixed value when not adaptive).
    pub(crate) fn centre(&self) -> f64 {
        self.fixed.unwrap_or(self.centre)
    }

    /// The reference this half-cycle.
    fn level(&self) -> f64 {
        let c = &self.cfg;
        let amp = (c.dither_rel * self.centre).min(0.5 * (c.max - c.min));
        super::clampf(self.centre + self.phase * amp, c.min, c.max)
    }

    /// The reference for this step, given the measured slip, the current μ̂
    /// and whether the controller's last torque was below the driver's
    /// demand (`intervening`).
    ///
    /// A half-cycle is used for the slope only if the controller intervened
    /// throughout its settled part: otherwise the slip is the driver's (the
    /// pedal ramp at brake onset raises slip and μ̂ together whatever the
    /// reference does, which reads as a rising friction curve and, before
    /// this rule, drove the centre to its upper bound before the first
    /// intervention).
    ///
    /// `max` bounds the reference (and the search's centre) this step: the
    /// cross-wheel logic lowers it on split friction.
    pub(crate) fn update(
        &mut self,
        slip: f64,
        mu_hat: f64,
        dt: f64,
        intervening: bool,
        max: f64,
    ) -> f64 {
        if let Some(x) = self.fixed {
            return x.min(max);
        }
        let c = self.cfg;
        if self.centre > max {
            self.centre = max.max(c.min);
        }
        if !self.onset.done {
            if intervening {
                self.onset.done = true;
                self.centre = self.onset.first_centre(slip, mu_hat, &c);
            } else if slip.is_finite() && mu_hat.is_finite() {
                self.onset.add(slip, mu_hat, c.start);
            }
        }
        let half = if self.coarse {
            c.coarse_half_period_s
        } else {
            c.half_period_s
        };
        // Skip the first third of each half-cycle: the slip loop and the
        // estimator are still settling on the new level.
        if self.t_in_half >= half / 3.0 {
            self.acc[0] += slip;
            self.acc[1] += mu_hat;
            self.acc[2] += 1.0;
            self.acc[3] += f64::from(u8::from(intervening));
        }
        self.t_in_half += dt;
        if self.t_in_half >= half {
            let n = self.acc[2];
            let cur = (n > 0.0 && self.acc[3] >= 0.9 * n)
                .then(|| (self.acc[0] / n, self.acc[1] / n, self.level()));
            // A friction jump (μ̂ of consecutive usable half-cycles differs by
            // more than a dither could make it): the curve under the wheel is
            // another one; search again from the start, coarsely.
            if let (Some(p), Some(c)) = (self.prev, cur) {
                if (c.1 - p.1).abs() > JUMP_REL * p.1.abs().max(c.1.abs()) {
                    self.centre = self.cfg.start;
                    self.coarse = true;
                    self.coarse_misses = 0;
                    self.prev = None;
                    self.phase = -self.phase;
                    self.t_in_half = 0.0;
                    self.acc = [0.0; 4];
                    return self.level();
                }
            }
            let used = match (self.prev, cur) {
                (Some(prev), Some(cur)) => self.move_centre(prev, cur),
                _ => false,
            };
            // Half-cycles too short for this wheel's hydraulics (the slip did
            // not follow the dither three times running, after the first
            // intervention): search with the long ones.
            if self.coarse && self.prev.is_some() {
                self.coarse_misses = if used { 0 } else { self.coarse_misses + 1 };
                if self.coarse_misses >= 3 {
                    self.coarse = false;
                }
            }
            self.prev = cur;
            self.phase = -self.phase;
            self.t_in_half = 0.0;
            self.acc = [0.0; 4];
        }
        self.level()
    }

    /// One move from two consecutive half-cycle means: a gradient step on
    /// the relative slope (dμ/dλ - κ)/μ̂, bounded to ±`max_step_rel` of the
    /// centre per half-cycle.
    /// Returns false if the pair was unusable (no move).
    fn move_centre(&mut self, a: (f64, f64, f64), b: (f64, f64, f64)) -> bool {
        let dl = b.0 - a.0;
        // The slip must have followed the dither (moved the way and about
        // as far as the reference did); otherwise the difference is the
        // loop's own transient, not a point pair on the friction curve.
        let dref = b.2 - a.2;
        if dref == 0.0 || !(0.5..=1.5).contains(&(dl / dref)) {
            return false;
        }
        let mu = 0.5 * (a.1 + b.1);
        if mu <= 1e-3 {
            return false;
        }
        // μ̂ = μ (1 + c (1 - λ)) (the degraded model drops the vehicle
        // deceleration term of dλ/dt), so d ln μ̂/dλ is biased by about -c.
        let c = self.cfg.decel_coupling;
        let lam = 0.5 * (a.0 + b.0);
        let slope = (b.1 - a.1) / dl / mu + c / (1.0 + c * (1.0 - lam)) - self.cfg.cost;
        if !slope.is_finite() {
            return false;
        }
        if self.coarse && slope.abs() < COARSE_LEAVE {
            self.coarse = false;
        } else if !self.coarse && slope.abs() > COARSE_ENTER {
            self.coarse = true;
        }
        let limit = self.cfg.max_step_rel * self.centre;
        let step = (self.cfg.gain * slope).clamp(-limit, limit);
        self.centre = (self.centre + step).clamp(self.cfg.min, self.cfg.max);
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> AdaptiveSlipConfig {
        AdaptiveSlipConfig {
            min: 0.03,
            max: 0.5,
            start: 0.15,
            dither_rel: 0.03,
            half_period_s: 0.06,
            coarse_half_period_s: 0.016,
            cost: 0.005,
            gain: 0.04,
            max_step_rel: 0.3,
            decel_coupling: 0.0,
        }
    }

    /// A wheel that follows its reference exactly on the curve `mu`.
    fn follow(s: &mut SlipRefState, mu: impl Fn(f64) -> f64, seconds: f64, intervening: bool) {
        let mut lr = s.centre();
        for _ in 0..(seconds * 1000.0) as usize {
            lr = s.update(lr, mu(lr), 0.001, intervening, f64::INFINITY);
        }
    }

    #[test]
    fn the_pedal_ramp_does_not_move_the_search() {
        // Before the first intervention slip and μ̂ rise together with the
        // driver's pedal whatever the reference does: no move (this drove the
        // centre to its upper bound before the rule).
        let mut s = SlipRefState::new(SlipRef::Adaptive, cfg());
        for k in 0..300 {
            let slip = 0.0005 * k as f64;
            s.update(slip, 8.0 * slip, 0.001, false, f64::INFINITY);
        }
        assert_eq!(s.centre(), 0.15);
    }

    #[test]
    fn finds_the_peak_and_stays_there() {
        // A parabola peaking at 0.25: the onset scan and the coarse search
        // climb, the fine search settles within the dither of the peak.
        let mu = |l: f64| 1.0 - 8.0 * (l - 0.25) * (l - 0.25);
        let mut s = SlipRefState::new(SlipRef::Adaptive, cfg());
        follow(&mut s, mu, 3.0, true);
        assert!((s.centre() - 0.25).abs() < 0.02, "{}", s.centre());
        let mu = |l: f64| 1.0 - 8.0 * (l - 0.08) * (l - 0.08);
        let mut s = SlipRefState::new(SlipRef::Adaptive, cfg());
        follow(&mut s, mu, 3.0, true);
        assert!((s.centre() - 0.08).abs() < 0.01, "{}", s.centre());
    }

    #[test]
    fn no_learning_while_something_else_holds_the_wheel() {
        // The cross-wheel limit (or the driver) holds the torque: the slip
        // does not answer to the reference and the centre stays.
        let mut s = SlipRefState::new(SlipRef::Adaptive, cfg());
        follow(&mut s, |l| 1.0 - 8.0 * (l - 0.25) * (l - 0.25), 0.05, true);
        let c = s.centre();
        for _ in 0..2000 {
            s.update(0.05, 0.6, 0.001, false, f64::INFINITY);
        }
        assert_eq!(s.centre(), c);
        // The slip ignores the dither (intervening, but something else holds it).
        for _ in 0..2000 {
            s.update(0.12, 0.9, 0.001, true, f64::INFINITY);
        }
        assert_eq!(s.centre(), c);
    }

    #[test]
    fn the_onset_scan_places_the_first_centre() {
        // Past the peak during the ramp (peak at 0.08, slip now 0.15).
        let peaked = |l: f64| 1.0 - 8.0 * (l - 0.08) * (l - 0.08);
        let mut s = SlipRefState::new(SlipRef::Adaptive, cfg());
        for k in 0..=150 {
            let l = 0.001 * k as f64;
            s.update(l, peaked(l), 0.001, false, f64::INFINITY);
        }
        s.update(0.15, peaked(0.15), 0.001, true, f64::INFINITY);
        assert!((s.centre() - 0.08).abs() < 0.002, "{}", s.centre());
        // Still rising steeply at the end of the ramp: two coarse steps up.
        let rising = |l: f64| 4.0 * l;
        let mut s = SlipRefState::new(SlipRef::Adaptive, cfg());
        for k in 0..=150 {
            let l = 0.001 * k as f64;
            s.update(l, rising(l), 0.001, false, f64::INFINITY);
        }
        s.update(0.15, rising(0.15), 0.001, true, f64::INFINITY);
        assert!(
            (s.centre() - 0.15 * 1.3 * 1.3).abs() < 1e-9,
            "{}",
            s.centre()
        );
        // Near the peak (gentle slope): the configured start.
        let gentle = |l: f64| 1.0 - 8.0 * (l - 0.18) * (l - 0.18);
        let mut s = SlipRefState::new(SlipRef::Adaptive, cfg());
        for k in 0..=150 {
            let l = 0.001 * k as f64;
            s.update(l, gentle(l), 0.001, false, f64::INFINITY);
        }
        s.update(0.15, gentle(0.15), 0.001, true, f64::INFINITY);
        assert_eq!(s.centre(), 0.15);
    }

    #[test]
    fn a_friction_jump_restarts_the_search_and_the_bound_holds() {
        let mut s = SlipRefState::new(SlipRef::Adaptive, cfg());
        follow(&mut s, |l| 1.0 - 8.0 * (l - 0.3) * (l - 0.3), 2.0, true);
        assert!(s.centre() > 0.25, "{}", s.centre());
        // μ drops to a fifth: back to the start, then down to the new peak.
        follow(
            &mut s,
            |l| 0.2 * (1.0 - 8.0 * (l - 0.1) * (l - 0.1)),
            0.2,
            true,
        );
        assert!(s.centre() <= 0.15 + 1e-9, "{}", s.centre());
        // The split-friction bound caps reference and centre.
        let r = s.update(0.1, 0.2, 0.001, true, 0.05);
        assert!(
            r <= 0.05 * (1.0 + 0.03) + 1e-12 && s.centre() <= 0.05,
            "{r}"
        );
        let mut fixed = SlipRefState::new(SlipRef::Fixed(0.2), cfg());
        assert_eq!(fixed.update(0.1, 0.5, 0.001, true, 0.15), 0.15);
        assert_eq!(fixed.update(0.1, 0.5, 0.001, true, f64::INFINITY), 0.2);
    }
}
