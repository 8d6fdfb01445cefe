//! `absd monitor`'s view rendered to ratatui's TestBackend from the recorded e2e capture; each
//! checked cell is compared with the frames decoded independently here, by signal name with the
//! DBC, not with the monitor's own decoder.

use crate::support::test_config;
use absd::capture;
use absd::dbc::Database;
use absd::monitor::{ui, Model};
use embedded_can::Frame as _;
use ratatui::backend::TestBackend;
use ratatui::style::Color;
use ratatui::Terminal;

const CAPTURE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/data/wet_cobblestone-lockstep.log"
);

fn dbc() -> Database {
    Database::from_file(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("dbc/abs.dbc"))
        .unwrap()
}

/// The last value of `signal` in frames of `message` up to capture time `until` (relative to
/// the first frame); for multiplexed signals, only frames of their page.
fn last(cap: &capture::Capture, db: &Database, message: &str, signal: &str, until: f64) -> f64 {
    let m = db.message_by_name(message).unwrap();
    let i = m.signals.iter().position(|s| s.name == signal).unwrap();
    let s = &m.signals[i];
    let t0 = cap.frames[0].t.unwrap();
    let mut v = f64::NAN;
    for c in &cap.frames {
        if c.t.unwrap() - t0 > until {
            break;
        }
        if c.frame.raw_id() != m.id {
            continue;
        }
        let d = c.frame.data();
        if !m.is_present(i, d) {
            continue;
        }
        v = s.codec.decode(d).unwrap();
    }
    v
}

fn rendered(model: &mut Model) -> (Vec<String>, ratatui::buffer::Buffer) {
    let v = model.view();
    let mut term = Terminal::new(TestBackend::new(100, ui::height(&v))).unwrap();
    term.draw(|f| ui::draw(f, &v)).unwrap();
    let buf = term.backend().buffer().clone();
    let rows = (0..buf.area.height)
        .map(|y| {
            (0..buf.area.width)
                .map(|x| buf[(x, y)].symbol())
                .collect::<String>()
        })
        .collect();
    (rows, buf)
}

fn model_at(cap: &capture::Capture, at: f64) -> Model {
    let mut m = Model::new(&test_config(&[]), "test");
    let t0 = cap.frames[0].t.unwrap();
    for c in &cap.frames {
        if c.t.unwrap() - t0 > at {
            break;
        }
        m.feed(c.t.unwrap(), &c.frame);
    }
    m.tick(t0 + at);
    m
}

/// The cells of the wheel row `name` (FL, ...), split on the table's column spacing.
fn wheel_cells(rows: &[String], name: &str) -> Vec<String> {
    let row = rows
        .iter()
        .find(|r| r.trim_start_matches('│').starts_with(name))
        .unwrap_or_else(|| panic!("no row {name} in\n{}", rows.join("\n")));
    row.trim_matches(|c| c == '│' || c == ' ')
        .split_whitespace()
        .map(String::from)
        .collect()
}

#[test]
fn wheel_rows_show_what_the_frames_say() {
    let cap = capture::read_file(std::path::Path::new(CAPTURE), None).unwrap();
    let db = dbc();
    let at = 0.4;
    let mut m = model_at(&cap, at);
    let (rows, buf) = rendered(&mut m);
    let states = ["INACTIVE", "CONTROLLING", "DEGRADED"];
    for w in ["FL", "FR", "RL", "RR"] {
        let cells = wheel_cells(&rows, w);
        let state = last(&cap, &db, "ABS_STATUS", &format!("WHL_STATE_{w}"), at) as usize;
        let slip = last(&cap, &db, "ABS_STATUS", &format!("SLIP_{w}"), at);
        let mu = last(&cap, &db, "ABS_STATUS", &format!("MU_EST_{w}"), at);
        let cmd = last(&cap, &db, "BRAKE_PRESSURE_CMD", &format!("CMD_P_{w}"), at);
        let flag = last(&cap, &db, "BRAKE_PRESSURE_CMD", &format!("CMD_ABS_{w}"), at);
        let drv = last(&cap, &db, "DRIVER_BRAKE", "DRV_MC_PRESSURE", at);
        let omega = last(&cap, &db, "WHEEL_SPEEDS", &format!("WHL_SPD_{w}"), at);
        let flt = last(&cap, &db, "ABS_STATUS", &format!("FLT_WSS_{w}"), at);
        let want = [
            w.to_string(),
            states[state].to_string(),
            format!("{:.1}", omega * 0.31 * 3.6),
            format!("{slip:.3}"),
            format!("{mu:.3}"),
            format!("{cmd:.1}"),
            format!("{drv:.1}"),
            if flag == 1.0 { "on" } else { "off" }.to_string(),
            if flt == 1.0 { "WSS" } else { "ok" }.to_string(),
        ];
        assert_eq!(cells, want, "row {w}");
        // The stop is under control at this point: the test is not about idle rows.
        assert_eq!(states[state], "CONTROLLING");
        assert!(cmd < drv, "{w}: command {cmd} not below driver {drv}");
        // CONTROLLING is drawn green.
        let y = rows
            .iter()
            .position(|r| r.contains(&format!("│{w} ")))
            .unwrap() as u16;
        let x = rows[y as usize]
            .find("CONTROLLING")
            .map(|b| rows[y as usize][..b].chars().count())
            .unwrap() as u16;
        assert_eq!(buf[(x, y)].fg, Color::Green);
    }
    let text = rows.join("\n");
    assert!(text.contains("mode ACTIVE   faults: none"), "{text}");
    // Rates over the last second: count the frames in (at - 1, at].
    let t0 = cap.frames[0].t.unwrap();
    let n = |id: u32| {
        cap.frames
            .iter()
            .filter(|c| {
                let t = c.t.unwrap() - t0;
                c.frame.raw_id() == id && t > at - 1.0 && t <= at
            })
            .count()
    };
    assert!(
        text.contains(&format!("WHEEL_SPEEDS {}/s", n(0x0A0))),
        "{text}"
    );
    assert!(text.contains(&format!("commands {}/s", n(0x100))), "{text}");
    assert!(text.contains(&format!("status {}/s", n(0x110))), "{text}");
    let rej = last(&cap, &db, "ABS_STATUS", "CNT_RX_REJECTED", at);
    assert!(text.contains(&format!("rejected frames {rej}")), "{text}");
    assert!(!m.view().stale);
}

#[test]
fn shutdown_and_silence_show() {
    let cap = capture::read_file(std::path::Path::new(CAPTURE), None).unwrap();
    let db = dbc();
    let t0 = cap.frames[0].t.unwrap();
    let end = cap.frames.last().unwrap().t.unwrap() - t0;
    let mut m = model_at(&cap, end);
    let (rows, _) = rendered(&mut m);
    let text = rows.join("\n");
    let shutdown = last(&cap, &db, "ABS_STATUS", "FLT_SHUTDOWN", end);
    assert_eq!(shutdown, 1.0, "the capture ends in the hand-back");
    assert!(text.contains("SHUTDOWN"), "{text}");
    assert!(text.contains("mode PASSIVE"), "{text}");
    // A quiet bus: after 0.5 s without frames the view says so and draws the border yellow.
    m.tick(t0 + end + 0.5);
    let (rows, buf) = rendered(&mut m);
    assert!(
        rows.iter()
            .any(|r| r.contains("no ABS status frame for 0.5 s")),
        "{}",
        rows.join("\n")
    );
    assert!(rows.iter().any(|r| r.contains("WHEEL_SPEEDS 0/s")));
    assert_eq!(buf[(0, 0)].fg, Color::Yellow);
}

/// The controller's error frames, as the monitor's socket receives them on a real port: no line
/// until one comes (vcan has no controller), then the state they name and the kinds counted;
/// bus-off stays until the restart.
#[test]
fn the_controller_state_shows_from_error_frames() {
    use absd::can_io::bus_state::{class, controller, ErrorFrame};
    let cap = capture::read_file(std::path::Path::new(CAPTURE), None).unwrap();
    let mut m = model_at(&cap, 0.5);
    let line = |m: &mut Model| {
        let v = m.view();
        v.lines
            .iter()
            .find(|l| l.starts_with("CAN controller"))
            .cloned()
    };
    assert_eq!(line(&mut m), None, "no error frame, no line");
    m.bus_error(&ErrorFrame::controller(controller::TX_PASSIVE));
    let l = line(&mut m).unwrap();
    assert!(
        l.contains("ERROR-PASSIVE") && l.contains("error frames 1"),
        "{l}"
    );
    m.bus_error(&ErrorFrame::of_class(class::TX_TIMEOUT));
    m.bus_error(&ErrorFrame::of_class(class::BUS_OFF));
    m.bus_error(&ErrorFrame::controller(controller::TX_WARNING));
    let l = line(&mut m).unwrap();
    assert!(l.contains("BUS-OFF") && l.contains("tx timeouts 1"), "{l}");
    m.bus_error(&ErrorFrame::of_class(class::RESTARTED));
    let l = line(&mut m).unwrap();
    assert!(
        l.contains("ERROR-ACTIVE") && l.contains("restarts 1") && l.contains("error frames 5"),
        "{l}"
    );
}
