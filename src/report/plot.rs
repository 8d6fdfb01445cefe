//! The report's SVG figures, drawn with plotters' SVG backend (text stays `<text>`, so no font
//! files or system libraries are involved; the browser renders it).
//!
//! Long series are thinned per horizontal pixel to their first, minimum, maximum and last
//! point, so a 1 kHz slip oscillation keeps its envelope in a figure of a few hundred pixels.

use super::{ReportData, ReportError, Series};
use crate::capture::observe::mode_name;
use plotters::prelude::*;

/// Colours of the curves (the browser test looks for them in the screenshot).
pub const WHEEL_SPEED: RGBColor = RGBColor(0x1f, 0x77, 0xb4);
pub const REF_SPEED: RGBColor = RGBColor(0x00, 0x00, 0x00);
pub const GROUND_SPEED: RGBColor = RGBColor(0x7f, 0x7f, 0x7f);
pub const SLIP: RGBColor = RGBColor(0xd6, 0x27, 0x28);
pub const SLIP_REF: RGBColor = RGBColor(0x7f, 0x7f, 0x7f);
pub const CMD: RGBColor = RGBColor(0x2c, 0xa0, 0x2c);
pub const DRIVER: RGBColor = RGBColor(0xff, 0x7f, 0x0e);
pub const MU: RGBColor = RGBColor(0x94, 0x67, 0xbd);
/// ABS_MODE bands: STANDBY, ACTIVE, DEGRADED, PASSIVE.
pub const MODES: [RGBColor; 4] = [
    RGBColor(0xc7, 0xc7, 0xc7),
    RGBColor(0x98, 0xdf, 0x8a),
    RGBColor(0xff, 0x7f, 0x0e),
    RGBColor(0xd6, 0x27, 0x28),
];
pub const FAULT: RGBColor = RGBColor(0xd6, 0x27, 0x28);
pub const INTERVENING: RGBColor = RGBColor(0x17, 0xbe, 0xcf);

/// Size of a wheel figure and of the timeline (px).
pub const WHEEL_SIZE: (u32, u32) = (620, 760);
pub const TIMELINE_WIDTH: u32 = 1260;

fn err<E: std::fmt::Debug>(e: E) -> ReportError {
    ReportError::Plot(format!("{e:?}"))
}

/// At most about `4 * buckets` points with each bucket's first, min, max and last.
pub fn thin(s: &Series, buckets: usize) -> Series {
    if s.len() <= 4 * buckets || s.len() < 2 {
        return s.clone();
    }
    let (t0, t1) = (s[0].0, s[s.len() - 1].0);
    let width = (t1 - t0).max(f64::MIN_POSITIVE) / buckets as f64;
    let mut out = Vec::with_capacity(4 * buckets + 2);
    let mut i = 0;
    while i < s.len() {
        let b = ((s[i].0 - t0) / width).floor();
        let mut j = i;
        let (mut lo, mut hi) = (i, i);
        while j < s.len() && ((s[j].0 - t0) / width).floor() == b {
            if s[j].1 < s[lo].1 {
                lo = j;
            }
            if s[j].1 > s[hi].1 {
                hi = j;
            }
            j += 1;
        }
        let mut idx = [i, lo, hi, j - 1];
        idx.sort_unstable();
        let mut last = usize::MAX;
        for k in idx {
            if k != last {
                out.push(s[k]);
                last = k;
            }
        }
        i = j;
    }
    out
}

struct Curve<'a> {
    label: &'a str,
    data: Series,
    color: RGBColor,
    dashed: bool,
}

fn range(curves: &[Curve], floor0: bool) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for c in curves {
        for &(_, v) in &c.data {
            if v.is_finite() {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if floor0 {
        lo = lo.min(0.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-3);
    (lo - if floor0 && lo == 0.0 { 0.0 } else { pad }, hi + pad)
}

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    y_label: &str,
    t_end: f64,
    curves: Vec<Curve>,
    floor0: bool,
) -> Result<(), ReportError> {
    let (y0, y1) = range(&curves, floor0);
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 15))
        .margin(6)
        .x_label_area_size(26)
        .y_label_area_size(52)
        .build_cartesian_2d(0.0..t_end.max(1e-3), y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc(y_label)
        .label_style(("sans-serif", 11))
        .light_line_style(RGBColor(0xee, 0xee, 0xee))
        .draw()
        .map_err(err)?;
    for c in curves {
        let color = c.color;
        let style = ShapeStyle::from(&color).stroke_width(2);
        let pts = thin(&c.data, 600);
        if c.dashed {
            chart
                .draw_series(DashedLineSeries::new(pts, 6, 4, style))
                .map_err(err)?
                .label(c.label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color));
        } else {
            chart
                .draw_series(LineSeries::new(pts, style))
                .map_err(err)?
                .label(c.label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color));
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font(("sans-serif", 11))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(0xaa, 0xaa, 0xaa))
        .draw()
        .map_err(err)?;
    Ok(())
}

/// One wheel: speeds, slip, pressures, μ̂, stacked.
pub fn wheel_svg(d: &ReportData, k: usize) -> Result<String, ReportError> {
    let w = &d.wheels[k];
    let name = crate::config::WHEEL_NAMES[k].to_uppercase();
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, WHEEL_SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let areas = root.split_evenly((4, 1));
        let mut speeds = vec![Curve {
            label: "wheel (ω·r)",
            data: w.speed.clone(),
            color: WHEEL_SPEED,
            dashed: false,
        }];
        if !d.v_ref.is_empty() {
            speeds.push(Curve {
                label: "absd reference",
                data: d.v_ref.clone(),
                color: REF_SPEED,
                dashed: false,
            });
        }
        if !d.ground.is_empty() {
            speeds.push(Curve {
                label: "ground speed signal",
                data: d.ground.clone(),
                color: GROUND_SPEED,
                dashed: true,
            });
        }
        panel(
            &areas[0],
            &format!("{name}: wheel speed and reference speed"),
            "m/s",
            d.t_end,
            speeds,
            true,
        )?;
        let mut slip = vec![Curve {
            label: "slip (absd)",
            data: w.slip.clone(),
            color: SLIP,
            dashed: false,
        }];
        if let Some(r) = d.slip_ref {
            slip.push(Curve {
                label: "reference slip",
                data: vec![(0.0, r), (d.t_end, r)],
                color: SLIP_REF,
                dashed: true,
            });
        }
        panel(
            &areas[1],
            &format!("{name}: slip"),
            "slip",
            d.t_end,
            slip,
            true,
        )?;
        panel(
            &areas[2],
            &format!("{name}: brake pressure"),
            "bar",
            d.t_end,
            vec![
                Curve {
                    label: "commanded",
                    data: w.cmd_bar.clone(),
                    color: CMD,
                    dashed: false,
                },
                Curve {
                    label: "driver",
                    data: d.driver_bar.clone(),
                    color: DRIVER,
                    dashed: true,
                },
            ],
            true,
        )?;
        panel(
            &areas[3],
            &format!("{name}: friction estimate μ̂"),
            "μ̂",
            d.t_end,
            vec![Curve {
                label: "μ̂ (absd)",
                data: w.mu.clone(),
                color: MU,
                dashed: false,
            }],
            true,
        )?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// A timeline row: label, intervals, colour.
type Row = (String, Vec<(f64, f64)>, RGBColor);

/// Mode bands, fault rows and per-wheel intervention rows.
pub fn timeline_svg(d: &ReportData) -> Result<String, ReportError> {
    let mut rows: Vec<Row> = Vec::new();
    for k in 0..4 {
        rows.push((
            format!("ABS {}", crate::config::WHEEL_NAMES[k].to_uppercase()),
            d.intervening[k].clone(),
            INTERVENING,
        ));
    }
    for f in &d.faults {
        rows.push((format!("FLT {}", f.name), f.intervals.clone(), FAULT));
    }
    let n = rows.len() + 1;
    let height = 70 + 26 * n as u32;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (TIMELINE_WIDTH, height)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let labels: Vec<String> = std::iter::once("mode".to_string())
            .chain(rows.iter().map(|r| r.0.clone()))
            .collect();
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "ABS mode, interventions and faults over time",
                ("sans-serif", 15),
            )
            .margin(6)
            .x_label_area_size(26)
            .y_label_area_size(150)
            .build_cartesian_2d(0.0..d.t_end.max(1e-3), 0.0..n as f64)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("t (s)")
            .y_labels(n * 2 + 1)
            .y_label_formatter(&|y: &f64| {
                let f = y.fract();
                if (f - 0.5).abs() < 1e-6 {
                    let row = n - 1 - y.floor() as usize;
                    labels.get(row).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            })
            .label_style(("sans-serif", 11))
            .disable_y_mesh()
            .draw()
            .map_err(err)?;
        let y_of = |row: usize| (n - 1 - row) as f64;
        chart
            .draw_series(d.modes.iter().map(|&(a, b, m)| {
                let min_w = d.t_end.max(1e-3) * 0.003;
                let a = a.min(d.t_end - min_w).max(0.0);
                let b = b.max(a + min_w);
                Rectangle::new(
                    [(a, y_of(0) + 0.1), (b, y_of(0) + 0.9)],
                    MODES[usize::from(m.min(3))].filled(),
                )
            }))
            .map_err(err)?;
        for (i, (_, iv, color)) in rows.iter().enumerate() {
            let y = y_of(i + 1);
            chart
                .draw_series(iv.iter().map(|&(a, b)| {
                    // One status frame's worth still shows: at least 0.3 % of the axis.
                    let min_w = d.t_end.max(1e-3) * 0.003;
                    let a = a.min(d.t_end - min_w).max(0.0);
                    Rectangle::new([(a, y + 0.2), (b.max(a + min_w), y + 0.8)], color.filled())
                }))
                .map_err(err)?;
        }
        // Legend of the mode colours.
        for (m, c) in MODES.iter().enumerate() {
            let x = TIMELINE_WIDTH as i32 - 460 + 110 * m as i32;
            root.draw(&Rectangle::new([(x, 8), (x + 14, 20)], c.filled()))
                .map_err(err)?;
            root.draw(&Text::new(
                mode_name(m as u8),
                (x + 18, 8),
                ("sans-serif", 11),
            ))
            .map_err(err)?;
        }
        root.present().map_err(err)?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thinning_keeps_the_envelope() {
        let s: Series = (0..100_000)
            .map(|i| (i as f64 * 1e-4, if i % 2 == 0 { 1.0 } else { -1.0 }))
            .collect();
        let t = thin(&s, 100);
        assert!(t.len() <= 4 * 100 + 4, "{}", t.len());
        assert!(t.iter().any(|p| p.1 == 1.0) && t.iter().any(|p| p.1 == -1.0));
        assert_eq!(t.first(), s.first());
        assert_eq!(t.last(), s.last());
        assert!(t.windows(2).all(|w| w[0].0 <= w[1].0));
    }
}
