//! `absd report` on the recorded e2e capture: the page is self-contained, has its five figures
//! with the curves' colours, and its summary figures agree with the frames decoded
//! independently here (the ground-speed signal integrated over absd's clock, the ABS flags).
//! The page as a browser draws it is tests/report/test_browser.py.

use absd::capture;
use absd::dbc::Database;
use embedded_can::Frame as _;
use std::process::Command;

const CAPTURE: &str = "tests/data/wet_cobblestone-lockstep.log";
const CONFIG: &str = "tests/e2e/absd-test.toml";

fn report() -> (String, String) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.html");
    let o = Command::new(env!("CARGO_BIN_EXE_absd"))
        .args(["report", CAPTURE, "--config", CONFIG, "-o"])
        .arg(&out)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{err}");
    (std::fs::read_to_string(&out).unwrap(), err)
}

/// A summary row's value.
fn row<'a>(html: &'a str, key: &str) -> &'a str {
    let k = html
        .find(&format!("<th>{key}</th>"))
        .unwrap_or_else(|| panic!("no row {key}"));
    let rest = &html[k..];
    let a = rest.find("<td class=\"n\">").unwrap() + "<td class=\"n\">".len();
    let b = rest[a..].find("</td>").unwrap();
    &rest[a..a + b]
}

fn number(s: &str) -> f64 {
    s.split_whitespace().next().unwrap().parse().unwrap()
}

#[test]
fn page_is_self_contained_with_five_figures() {
    let (html, err) = report();
    assert!(err.contains("stop distance"), "{err}");
    assert_eq!(html.matches("<svg").count(), 5);
    for w in ["FL", "FR", "RL", "RR"] {
        for panel in [
            "wheel speed and reference speed",
            "slip",
            "brake pressure",
            "friction estimate μ̂",
        ] {
            assert!(html.contains(&format!("{w}: {panel}")), "{w}: {panel}");
        }
    }
    assert!(html.contains("ABS mode, interventions and faults over time"));
    // Self-contained: nothing to fetch, nothing to run.
    for bad in ["<script", "src=", "href=", "<link", "url("] {
        assert!(!html.contains(bad), "{bad}");
    }
    let without_ns = html.replace("xmlns=\"http://www.w3.org/2000/svg\"", "");
    assert!(!without_ns.contains("http"), "an external reference");
    // Each curve's colour is drawn (plotters writes it as the stroke or fill).
    for c in [
        "#1F77B4", "#000000", "#D62728", "#2CA02C", "#FF7F0E", "#9467BD",
    ] {
        assert!(html.contains(c), "colour {c} absent");
    }
}

#[test]
fn summary_agrees_with_the_frames() {
    let (html, _) = report();
    let cap = capture::read_file(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(CAPTURE),
        None,
    )
    .unwrap();
    let db =
        Database::from_file(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("dbc/abs.dbc"))
            .unwrap();
    let sig = |m: &str, s: &str| db.message_by_name(m).unwrap().signal(s).unwrap().codec;
    let (vref, drv, flag) = (
        sig("VEHICLE_MOTION", "VEH_SPD_REF"),
        sig("DRIVER_BRAKE", "DRV_MC_PRESSURE"),
        sig("BRAKE_PRESSURE_CMD", "CMD_ABS_FL"),
    );
    // absd's clock in frame mode: one ms per WHEEL_SPEEDS frame (the first at 0).
    let (mut steps, mut t) = (0u64, 0.0);
    let (mut ground, mut onset, mut flagged) = (Vec::new(), None, 0u64);
    for c in &cap.frames {
        let d = c.frame.data();
        match c.frame.raw_id() {
            0x0A0 => {
                t = steps as f64 * 1e-3;
                steps += 1;
            }
            0x0B0 => ground.push((t, vref.decode(d).unwrap())),
            0x0C0 if onset.is_none() && drv.decode(d).unwrap() > 0.5 => onset = Some(t),
            0x100 => flagged += flag.decode_raw(d).unwrap(),
            _ => {}
        }
    }
    let onset = onset.unwrap();
    let stop = ground.iter().find(|p| p.0 > onset && p.1 < 0.1).unwrap().0;
    let dist: f64 = ground
        .windows(2)
        .filter(|w| w[1].0 > onset && w[0].0 < stop)
        .map(|w| (w[1].0.min(stop) - w[0].0.max(onset)) * 0.5 * (w[0].1 + w[1].1))
        .sum();
    let ground_row = number(row(&html, "stop distance (ground-speed signal)"));
    assert!((ground_row - dist).abs() < 0.006, "{ground_row} vs {dist}");
    // absd's own reference speed (replayed) gives nearly the same distance: the estimator works.
    let absd_row = number(row(
        &html,
        "stop distance (absd's reference speed, onset to &lt; 0.1 m/s)",
    ));
    assert!(
        (absd_row / dist - 1.0).abs() < 0.02,
        "absd {absd_row} m vs ground {dist} m"
    );
    assert_eq!(number(row(&html, "control steps replayed")), steps as f64);
    assert!((number(row(&html, "brake onset (driver &gt; 0.5 bar)")) - onset).abs() < 5e-4);
    // Time intervening on FL: one period per flagged command, to within one period per episode.
    let fl = row(&html, "time intervening FL (ABS flag set)");
    assert!(fl.contains(&format!("({flagged} commands)")), "{fl}");
    assert!(
        (number(fl) - flagged as f64 * 1e-3).abs() < 3e-3,
        "{fl} vs {flagged}"
    );
}
