//! The page: inline CSS, the summary table and the inline SVG figures. No script and no
//! external resource, so the file can be mailed, archived and opened offline.

use super::plot;
use super::{ReportData, ReportError};
use crate::config::WHEEL_NAMES;
use std::fmt::Write;

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn opt(x: Option<f64>, unit: &str, prec: usize) -> String {
    x.map_or("–".into(), |v| format!("{v:.prec$} {unit}"))
}

/// Renders the whole page.
pub fn render(d: &ReportData) -> Result<String, ReportError> {
    let mut h = String::with_capacity(1 << 20);
    let s = &d.summary;
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <title>absd report: {src}</title>\n<style>\
         body{{font-family:sans-serif;margin:16px;color:#222;background:#fff}}\
         h1{{font-size:20px}} h2{{font-size:16px;margin-top:22px}}\
         table{{border-collapse:collapse;font-size:13px;max-width:1260px}}\
         td,th{{border:1px solid #bbb;padding:3px 8px;text-align:left}}\
         th{{background:#f0f0f0}} td.n{{text-align:right}}\
         .grid{{display:grid;grid-template-columns:repeat(2,{w}px);gap:8px}}\
         .note{{font-size:12px;color:#555;max-width:1260px}}\
         </style></head><body>\n<h1>absd report: {src}</h1>\n\
         <p class=\"note\">configuration {cfg}; controller {ctl}; time axis: {clock}. \
         Wheel speeds and the driver's pressure are the input frames as absd's receive checks \
         accept them; commands, slip, μ̂, mode and faults are absd's own frames in the capture; \
         absd's reference speed is not on the bus and comes from replaying the capture through \
         its control step.</p>\n",
        src = esc(&d.source),
        cfg = esc(&d.config),
        ctl = esc(&d.controller),
        clock = esc(&d.clock),
        w = plot::WHEEL_SIZE.0
    );
    h.push_str("<h2>Summary</h2>\n<table id=\"summary\">\n");
    let mut row = |k: &str, v: String| {
        let _ = writeln!(
            h,
            "<tr><th>{}</th><td class=\"n\">{}</td></tr>",
            esc(k),
            esc(&v)
        );
    };
    row("brake onset (driver > 0.5 bar)", opt(s.onset_s, "s", 3));
    row(
        "reference speed at onset",
        s.v_onset_mps.map_or("–".into(), |v| {
            format!("{v:.2} m/s ({:.1} km/h)", v * 3.6)
        }),
    );
    row(
        "stop distance (absd's reference speed, onset to < 0.1 m/s)",
        opt(s.stop_distance_m, "m", 2),
    );
    if !d.ground.is_empty() {
        row(
            "stop distance (ground-speed signal)",
            opt(s.stop_distance_ground_m, "m", 2),
        );
    }
    row(
        "stop time",
        match (s.onset_s, s.stop_s) {
            (Some(a), Some(b)) => format!("{:.3} s", b - a),
            _ => "– (no stop in the capture)".into(),
        },
    );
    for (k, name) in WHEEL_NAMES.iter().enumerate() {
        row(
            &format!("time intervening {} (ABS flag set)", name.to_uppercase()),
            format!(
                "{:.3} s ({} commands)",
                s.intervening_s[k], d.wheels[k].intervening_cmds
            ),
        );
    }
    let faults = if d.faults.is_empty() {
        "none".to_string()
    } else {
        d.faults
            .iter()
            .map(|f| {
                let total: f64 = f.intervals.iter().map(|(a, b)| b - a).sum();
                format!(
                    "{} from {:.3} s ({:.3} s in all)",
                    f.name,
                    f.intervals.first().map_or(0.0, |i| i.0),
                    total
                )
            })
            .collect::<Vec<_>>()
            .join("; ")
    };
    row("faults reported", faults);
    row(
        "rejected frames (absd's CNT_RX_REJECTED, last status)",
        d.cnt_rx_rejected.map_or("–".into(), |c| c.to_string()),
    );
    row(
        "overruns (absd's CNT_OVERRUN, last status)",
        d.cnt_overrun.map_or("–".into(), |c| c.to_string()),
    );
    for (name, n, rej) in &d.inputs {
        row(
            &format!("input {name}: frames / rejected by the receive checks"),
            format!("{n} / {rej}"),
        );
    }
    row(
        "absd's frames: commands / status (failing CRC or length)",
        format!(
            "{} / {} ({} / {})",
            d.commands, d.status_frames, d.commands_bad, d.status_bad
        ),
    );
    row("control steps replayed", d.steps.to_string());
    if d.skipped_lines > 0 || d.other_frames > 0 {
        row(
            "left out: non-data lines / frames of other identifiers",
            format!("{} / {}", d.skipped_lines, d.other_frames),
        );
    }
    h.push_str("</table>\n<h2>Per wheel</h2>\n<div class=\"grid\">\n");
    for k in 0..4 {
        h.push_str("<div class=\"wheel\">");
        h.push_str(&plot::wheel_svg(d, k)?);
        h.push_str("</div>\n");
    }
    h.push_str("</div>\n<h2>Timeline</h2>\n<div class=\"timeline\">");
    h.push_str(&plot::timeline_svg(d)?);
    h.push_str("</div>\n<p class=\"note\">Generated by absd report.</p>\n</body></html>\n");
    Ok(h)
}
