//! The service lifecycle of `absd run` in-process, on the memory bus, with
//! real signals raised at this process: READY=1 on $NOTIFY_SOCKET, SIGHUP
//! reloads (applied; refused for an invalid file and for a setting read at
//! start, the old configuration kept), the other catchable terminating
//! signals are ignored, SIGTERM hands the brakes back and returns Ok.
//! One test function: signals and $NOTIFY_SOCKET are process-wide.

mod support;

use absd::can_io::memory;
use absd::runtime::service::{self, ServiceOptions};
use std::os::unix::net::UnixDatagram;
use std::sync::atomic::{AtomicBool, Ordering::*};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use support::*;

const V: f64 = 20.0;
const FREE: f64 = V / 0.31;

fn write_config(path: &std::path::Path, extra: &str) {
    let text = std::fs::read_to_string(test_toml()).unwrap();
    let dbc = root().join("dbc/abs.dbc");
    let text = text.replace(
        "path = \"dbc/abs.dbc\"",
        &format!("path = {:?}", dbc.display().to_string()),
    );
    assert!(
        text.contains(&dbc.display().to_string()),
        "dbc path replaced"
    );
    std::fs::write(path, format!("{text}\n{extra}")).unwrap();
}

/// Notifications received so far, one string per datagram.
struct Notes {
    sock: UnixDatagram,
    seen: Vec<String>,
}

impl Notes {
    /// Waits for a datagram containing all of `want`; returns it.
    fn wait_for(&mut self, want: &[&str], what: &str) -> String {
        let t = Instant::now();
        let mut buf = [0u8; 4096];
        loop {
            if let Some(m) = self
                .seen
                .iter()
                .find(|m| want.iter().all(|w| m.contains(w)))
            {
                let m = m.clone();
                self.seen.clear();
                return m;
            }
            assert!(
                t.elapsed() < Duration::from_secs(10),
                "{what}: no notification with {want:?}; got {:?}",
                self.seen
            );
            if let Ok(n) = self.sock.recv(&mut buf) {
                self.seen
                    .push(String::from_utf8_lossy(&buf[..n]).into_owned());
            }
        }
    }
}

#[test]
fn signals_reload_ignore_and_stop() {
    let dir = tempfile::tempdir().unwrap();
    let cfg_path = dir.path().join("absd.toml");
    write_config(&cfg_path, "");
    let sock_path = dir.path().join("notify");
    let sock = UnixDatagram::bind(&sock_path).unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    // SAFETY: the only test of this binary; nothing else reads the environment concurrently.
    unsafe { std::env::set_var("NOTIFY_SOCKET", &sock_path) };
    let mut notes = Notes { sock, seen: vec![] };

    let (bus, port) = memory::pair();
    let bus = Mutex::new(Some(bus));
    let resolved = service::load(&cfg_path).expect("config loads");
    let opts = ServiceOptions {
        config_path: cfg_path.clone(),
        exit_on_missing_interface: true,
    };
    let service = std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(service::serve(opts, resolved, |_| {
            bus.lock().unwrap().take().expect("the bus is opened once")
        }))
    });

    // A feeder: frame-mode steps at about 1 kHz, driver at 60 bar, wheels free-rolling
    // (or the rear ones locked, once `lock` is set); it owns the test port and keeps what
    // absd sends.
    let stop_feed = Arc::new(AtomicBool::new(false));
    let lock = Arc::new(AtomicBool::new(false));
    let frames = Arc::new(Mutex::new(Vec::new()));
    let feeder = {
        let (stop, lock, frames) = (stop_feed.clone(), lock.clone(), frames.clone());
        std::thread::spawn(move || {
            let (mut k, mut ws, mut slow) = (0u64, 0u8, 0u8);
            while !stop.load(Acquire) {
                if k % 10 == 0 {
                    port.send(vehicle_motion(V, -1.0, slow));
                    port.send(driver_brake(60.0, true, slow));
                    slow = (slow + 1) & 15;
                }
                let rear = if lock.load(Relaxed) { 0.5 * FREE } else { FREE };
                port.send(wheel_speeds(
                    [Some(FREE), Some(FREE), Some(rear), Some(rear)],
                    ws,
                ));
                ws = (ws + 1) & 15;
                k += 1;
                std::thread::sleep(Duration::from_millis(1));
                frames.lock().unwrap().extend(port.drain());
            }
            frames.lock().unwrap().extend(port.drain());
        })
    };
    let commands = |frames: &Mutex<Vec<absd::frame::Frame>>| {
        frames
            .lock()
            .unwrap()
            .iter()
            .filter(|f| f.raw_id() == 0x100)
            .count()
    };
    notes.wait_for(&["READY=1", "STATUS="], "start");
    let t = Instant::now();
    while commands(&frames) < 50 {
        assert!(t.elapsed() < Duration::from_secs(10), "commands flow");
        std::thread::sleep(Duration::from_millis(5));
    }

    // Terminating by default, ignored here.
    for s in [
        libc::SIGUSR1,
        libc::SIGUSR2,
        libc::SIGALRM,
        libc::SIGPWR,
        libc::SIGRTMIN(),
        libc::SIGRTMAX(),
    ] {
        // SAFETY: raising a signal at our own process; absd's handlers are installed (READY came).
        assert_eq!(unsafe { libc::raise(s) }, 0);
    }
    let before = commands(&frames);
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        !service.is_finished(),
        "ignored signals do not end the service"
    );
    assert!(
        commands(&frames) > before + 20,
        "commands keep flowing after ignored signals"
    );

    // SIGHUP with a valid, reloadable change: applied.
    write_config(&cfg_path, "");
    let text = std::fs::read_to_string(&cfg_path)
        .unwrap()
        .replace("k1 = 300.0", "k1 = 250.0");
    assert!(text.contains("k1 = 250.0"));
    std::fs::write(&cfg_path, text).unwrap();
    unsafe { libc::raise(libc::SIGHUP) };
    notes.wait_for(&["RELOADING=1"], "reload 1 starts");
    let s = notes.wait_for(&["READY=1", "last reload applied"], "reload 1 applied");
    assert!(s.contains("STATUS="), "{s}");

    // SIGHUP with a broken file: refused, old configuration kept, still running.
    std::fs::write(&cfg_path, "[can\niface = ").unwrap();
    unsafe { libc::raise(libc::SIGHUP) };
    notes.wait_for(
        &["READY=1", "last reload refused: invalid configuration"],
        "reload 2 refused",
    );
    // SIGHUP changing a setting read at start: refused with the key named.
    write_config(&cfg_path, "");
    let text = std::fs::read_to_string(&cfg_path)
        .unwrap()
        .replace("iface = \"vcan0\"", "iface = \"can7\"");
    std::fs::write(&cfg_path, text).unwrap();
    unsafe { libc::raise(libc::SIGHUP) };
    notes.wait_for(
        &[
            "READY=1",
            "last reload refused: changing [can] needs a restart",
        ],
        "reload 3 refused",
    );
    let before = commands(&frames);
    std::thread::sleep(Duration::from_millis(200));
    assert!(!service.is_finished());
    assert!(
        commands(&frames) > before + 20,
        "commands keep flowing after refused reloads"
    );

    // SIGTERM while the rear wheels are controlled: the hand-back (the driver's 60 bar on
    // every wheel, no ABS flag, status with the shutdown fault), then serve returns Ok.
    lock.store(true, Relaxed);
    let t = Instant::now();
    loop {
        let abs = frames
            .lock()
            .unwrap()
            .iter()
            .rev()
            .filter(|f| f.raw_id() == 0x100)
            .take(5)
            .any(|f| decode_command(f).abs[2]);
        if abs {
            break;
        }
        assert!(
            t.elapsed() < Duration::from_secs(5),
            "the locked rear wheels get controlled"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    let sent_before = frames.lock().unwrap().len();
    unsafe { libc::raise(libc::SIGTERM) };
    let t = Instant::now();
    while !service.is_finished() {
        assert!(
            t.elapsed() < Duration::from_secs(5),
            "the service ends after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    std::thread::sleep(Duration::from_millis(20));
    stop_feed.store(true, Release);
    feeder.join().unwrap();
    service
        .join()
        .unwrap()
        .expect("SIGTERM ends the service without an error");
    let frames = frames.lock().unwrap();
    let after = &frames[sent_before..];
    assert!(
        after
            .iter()
            .any(|f| f.raw_id() == 0x110 && decode_status(f).1.is_some_and(|p| p.flt_shutdown)),
        "a status page reports the shutdown"
    );
    // The loop ends after exactly shutdown_handback_periods (10) hand-back steps.
    let cmds: Vec<Command> = after
        .iter()
        .filter(|f| f.raw_id() == 0x100)
        .map(decode_command)
        .collect();
    assert!(cmds.len() >= 10, "commands after SIGTERM: {}", cmds.len());
    for c in &cmds[cmds.len() - 10..] {
        assert_eq!(
            c.bar, [60.0; 4],
            "hand-back: the driver's demand on every wheel"
        );
        assert_eq!(c.abs, [false; 4]);
    }
    notes.wait_for(&["STOPPING=1"], "stop");
}
