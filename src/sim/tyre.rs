//! Burckhardt tyre friction and the seven surfaces of the reference sheet.
//!
//! The curve is extended as an odd function for negative slip (a wheel
//! driven faster than the vehicle pushes forward with the same law), so the
//! plant stays defined when a controller releases the brake so fast that the
//! wheel briefly overshoots free rolling. The peak is computed in closed form
//! (dμ/dλ = c1 c2 e^{-c2 λ} - c3 = 0) rather than by search, so the ideal
//! stopping distance used by tests is exact and independent of any grid.

use serde::Deserialize;

/// Burckhardt friction curve μ(λ) = c1 (1 - e^{-c2 λ}) - c3 λ.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Burckhardt {
    /// Asymptotic level.
    pub c1: f64,
    /// Rise rate (initial slope c1 c2).
    pub c2: f64,
    /// Linear decrease beyond the peak.
    pub c3: f64,
}

impl Burckhardt {
    /// Friction coefficient at `slip` (clamped to [-1, 1], odd in slip).
    #[inline]
    pub fn mu(&self, slip: f64) -> f64 {
        let s = slip.clamp(-1.0, 1.0);
        let a = s.abs();
        let m = self.c1 * (1.0 - (-self.c2 * a).exp()) - self.c3 * a;
        if s < 0.0 {
            -m
        } else {
            m
        }
    }

    /// dμ/dλ at `slip` >= 0.
    #[inline]
    pub fn slope(&self, slip: f64) -> f64 {
        self.c1 * self.c2 * (-self.c2 * slip.abs().min(1.0)).exp() - self.c3
    }

    /// The slip of peak friction in [0, 1] and the friction there.
    pub fn peak(&self) -> (f64, f64) {
        let s = if self.c3 > 0.0 && self.c1 * self.c2 > self.c3 {
            ((self.c1 * self.c2 / self.c3).ln() / self.c2).min(1.0)
        } else if self.c1 * self.c2 > self.c3 {
            1.0 // monotonic (c3 = 0): the peak is the locked wheel
        } else {
            0.0
        };
        (s, self.mu(s))
    }

    /// Largest |dμ/dλ| over [0, 1] (at λ = 0), for step-size control.
    pub fn max_slope(&self) -> f64 {
        (self.c1 * self.c2 - self.c3)
            .abs()
            .max(self.slope(1.0).abs())
    }
}

/// The surfaces of the reference sheet (Burckhardt parameters from the paper).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Surface {
    /// Dry asphalt, peak 1.17 at λ 0.17.
    DryAsphalt,
    /// Wet asphalt, peak 0.80 at λ 0.13.
    WetAsphalt,
    /// Dry concrete, peak 1.09 at λ 0.16.
    DryConcrete,
    /// Dry cobblestone, peak 1.00 at λ 0.40.
    CobblestoneDry,
    /// Wet cobblestone, peak 0.38 at λ 0.14.
    CobblestoneWet,
    /// Snow, peak 0.19 at λ 0.06.
    Snow,
    /// Ice, 0.05, flat above λ 0.02.
    Ice,
}

impl Surface {
    /// All seven, in the sheet's order.
    pub const ALL: [Surface; 7] = [
        Surface::DryAsphalt,
        Surface::WetAsphalt,
        Surface::DryConcrete,
        Surface::CobblestoneDry,
        Surface::CobblestoneWet,
        Surface::Snow,
        Surface::Ice,
    ];

    /// The Burckhardt parameters of this surface.
    pub fn curve(self) -> Burckhardt {
        let (c1, c2, c3) = match self {
            Surface::DryAsphalt => (1.2801, 23.99, 0.52),
            Surface::WetAsphalt => (0.857, 33.822, 0.347),
            Surface::DryConcrete => (1.1973, 25.168, 0.5373),
            Surface::CobblestoneDry => (1.3713, 6.4565, 0.6691),
            Surface::CobblestoneWet => (0.4004, 33.708, 0.1204),
            Surface::Snow => (0.1946, 94.129, 0.0646),
            Surface::Ice => (0.05, 306.39, 0.0),
        };
        Burckhardt { c1, c2, c3 }
    }

    /// The serde / scenario name.
    pub fn name(self) -> &'static str {
        match self {
            Surface::DryAsphalt => "dry_asphalt",
            Surface::WetAsphalt => "wet_asphalt",
            Surface::DryConcrete => "dry_concrete",
            Surface::CobblestoneDry => "cobblestone_dry",
            Surface::CobblestoneWet => "cobblestone_wet",
            Surface::Snow => "snow",
            Surface::Ice => "ice",
        }
    }
}

impl std::fmt::Display for Surface {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peaks_match_the_sheet_table() {
        // (λ at peak, peak μ) as printed in the sheet (2 decimals).
        let sheet = [
            (0.17, 1.17),
            (0.13, 0.80),
            (0.16, 1.09),
            (0.40, 1.00),
            (0.14, 0.38),
            (0.06, 0.19),
        ];
        for (s, (ls, ms)) in Surface::ALL.iter().zip(sheet) {
            let (l, m) = s.curve().peak();
            assert!((l - ls).abs() < 0.006, "{s}: slip {l}");
            assert!((m - ms).abs() < 0.006, "{s}: mu {m}");
            // A numerical scan finds nothing higher.
            let best = (0..=10000)
                .map(|i| s.curve().mu(i as f64 / 10000.0))
                .fold(f64::MIN, f64::max);
            assert!(best <= m + 1e-9, "{s}: scan {best} > {m}");
        }
        let (l, m) = Surface::Ice.curve().peak();
        assert_eq!(l, 1.0);
        assert!((m - 0.05).abs() < 1e-9);
    }

    #[test]
    fn wet_cobblestone_ideal_distance_is_the_sheets() {
        let (_, m) = Surface::CobblestoneWet.curve().peak();
        let d = 100.0 / (2.0 * crate::sim::G * m);
        assert!((d - 13.41).abs() < 0.005, "{d}");
    }

    #[test]
    fn curve_is_odd_and_clamped() {
        let c = Surface::DryAsphalt.curve();
        assert_eq!(c.mu(0.0), 0.0);
        assert_eq!(c.mu(-0.1), -c.mu(0.1));
        assert_eq!(c.mu(5.0), c.mu(1.0));
    }

    #[test]
    fn surface_names_deserialize() {
        #[derive(Deserialize)]
        struct T {
            s: Surface,
        }
        for s in Surface::ALL {
            let t: T = toml::from_str(&format!("s = \"{}\"", s.name())).unwrap();
            assert_eq!(t.s, s);
        }
        assert!(toml::from_str::<T>("s = \"gravel\"").is_err());
    }
}
