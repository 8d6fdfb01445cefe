//! The reference slip λr: a fixed number (the paper: 0.15) or `"adaptive"`.
//!
//! The adaptive reference is a perturb-and-observe search for the slip of
//! peak friction that uses only the controller's own signals (measured λ and
//! the estimate μ̂). Why this and not a model fit: μ̂ from the two-time-scale
//! estimator follows μ(λ) within a few control periods, so a square-wave dither
//! of λr gives a clean two-point slope estimate every dither cycle with no
//! model of the tyre; a Burckhardt or quadratic fit would need the same
//! excitation and adds a least-squares state that can go ill-conditioned when
//! the slip sits still.
//!
//! The search maximises μ(λ) - κ λ (κ = `slip_ref_cost`): on curves that are
//! flat beyond their knee (ice) the extra slip buys nothing, and without the
//! small cost the search would drift to the upper bound and lose lateral grip.
//! The dither amplitude is proportional to the centre slip (friction curves
//! scale with their peak slip: a fixed ±0.03 would cost 1.4 % of μ on snow,
//! whose peak is at 0.06), and the step adapts: halved when the slope changes
//! sign (we straddle the peak), doubled after repeated moves the same way.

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
        SlipRef::Fixed(0.15)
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
    /// Duration of one dither half-cycle (s).
    pub half_period_s: f64,
    /// Cost κ per unit slip in the objective μ - κ λ.
    pub cost: f64,
}

/// Running state of the reference: the fixed value or the peak search.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SlipRefState {
    fixed: Option<f64>,
    cfg: AdaptiveSlipConfig,
    centre: f64,
    step: f64,
    /// +1 while dithering high, -1 low.
    phase: f64,
    /// Time spent in the current half-cycle.
    t_in_half: f64,
    /// Sums over the settled part of the current half-cycle: λ, μ̂, count.
    acc: [f64; 3],
    /// Mean (λ, μ̂) of the previous half-cycle, if complete.
    prev: Option<(f64, f64)>,
    /// Sign of the previous slope step (0 = none yet).
    last_dir: f64,
    /// How many consecutive steps went the same way.
    same_dir: u32,
}

impl SlipRefState {
    pub(crate) fn new(slip_ref: SlipRef, cfg: AdaptiveSlipConfig) -> Self {
        let mut s = SlipRefState {
            fixed: match slip_ref {
                SlipRef::Fixed(x) => Some(x),
                SlipRef::Adaptive => None,
            },
            cfg,
            centre: 0.0,
            step: 0.0,
            phase: 1.0,
            t_in_half: 0.0,
            acc: [0.0; 3],
            prev: None,
            last_dir: 0.0,
            same_dir: 0,
        };
        s.reset();
        s
    }

    pub(crate) fn reset(&mut self) {
        self.centre = self.cfg.start;
        self.step = 0.25 * self.cfg.start;
        self.phase = 1.0;
        self.t_in_half = 0.0;
        self.acc = [0.0; 3];
        self.prev = None;
        self.last_dir = 0.0;
        self.same_dir = 0;
    }

    /// The centre of the search (the fixed value when not adaptive).
    pub(crate) fn centre(&self) -> f64 {
        self.fixed.unwrap_or(self.centre)
    }

    /// The reference for this step, given the measured slip and the current μ̂.
    pub(crate) fn update(&mut self, slip: f64, mu_hat: f64, dt: f64) -> f64 {
        if let Some(x) = self.fixed {
            return x;
        }
        let c = self.cfg;
        // Skip the first third of each half-cycle: the slip loop and the
        // estimator are still settling on the new level.
        if self.t_in_half >= c.half_period_s / 3.0 {
            self.acc[0] += slip;
            self.acc[1] += mu_hat;
            self.acc[2] += 1.0;
        }
        self.t_in_half += dt;
        if self.t_in_half >= c.half_period_s {
            if self.acc[2] > 0.0 {
                let cur = (self.acc[0] / self.acc[2], self.acc[1] / self.acc[2]);
                if let Some(prev) = self.prev {
                    self.move_centre(prev, cur);
                }
                self.prev = Some(cur);
            }
            self.phase = -self.phase;
            self.t_in_half = 0.0;
            self.acc = [0.0; 3];
        }
        let amp = (c.dither_rel * self.centre).min(0.5 * (c.max - c.min));
        (self.centre + self.phase * amp).clamp(c.min, c.max)
    }

    /// One perturb-and-observe move from two consecutive half-cycle means.
    fn move_centre(&mut self, a: (f64, f64), b: (f64, f64)) {
        let dl = b.0 - a.0;
        // Too little slip difference to estimate a slope (the loop did not
        // follow the dither, e.g. during the braking onset): no move.
        if dl.abs() < 0.25 * self.cfg.dither_rel * self.centre {
            return;
        }
        let slope = (b.1 - a.1) / dl - self.cfg.cost;
        if !slope.is_finite() {
            return;
        }
        let dir = if slope > 0.0 { 1.0 } else { -1.0 };
        if self.last_dir != 0.0 && dir != self.last_dir {
            self.step *= 0.5;
            self.same_dir = 0;
        } else {
            self.same_dir += 1;
            if self.same_dir >= 2 {
                self.step *= 2.0;
            }
        }
        let min_step = 0.01 * self.centre;
        let max_step = 0.3 * self.centre.max(0.05);
        self.step = self.step.clamp(min_step, max_step);
        self.last_dir = dir;
        self.centre = (self.centre + dir * self.step).clamp(self.cfg.min, self.cfg.max);
    }
}
