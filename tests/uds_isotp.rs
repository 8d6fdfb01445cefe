//! `absd::uds::spawn` on a real kernel's ISO-TP (vcan0, `can-isotp`): a
//! tester's own ISO-TP sockets (opened here, independently of the server's
//! code) send physical and functional requests, single- and multi-frame,
//! with 11- and 29-bit identifiers, and read the answers; then the thread
//! stops. Skipped, with the reason printed, where there is no vcan0 or no
//! ISO-TP (the host kernels without CAN: run it through `tests/with-vcan`).

use absd::diag::dtc::Dtc;
use absd::diag::memory::{FaultMemory, FreezeFrame, TestResult};
use absd::uds::{Backend, Identity, LiveData, UdsConfig};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

struct Bench {
    memory: Mutex<FaultMemory>,
}

impl Backend for Bench {
    fn with_memory(&self, f: &mut dyn FnMut(&mut FaultMemory) -> bool) {
        f(&mut self.memory.lock().unwrap());
    }
    fn live(&self) -> LiveData {
        LiveData::unknown()
    }
    fn identity(&self) -> Identity {
        Identity {
            software_version: "9.8.7".into(),
            config_digest: vec![1, 2, 3, 4],
        }
    }
    fn request_reset(&self) -> bool {
        false
    }
}

fn bench() -> Arc<Bench> {
    let mut m = FaultMemory::new();
    m.report(
        Dtc::from_number(0x501187).unwrap(),
        TestResult::Failed,
        &FreezeFrame::default(),
        1,
    );
    Arc::new(Bench {
        memory: Mutex::new(m),
    })
}

/// Why this kernel cannot run the test, if it cannot.
fn unavailable() -> Option<String> {
    // SAFETY: a NUL-terminated literal.
    if unsafe { libc::if_nametoindex(c"vcan0".as_ptr()) } == 0 {
        return Some("no vcan0 (run it through tests/with-vcan)".into());
    }
    // SAFETY: plain socket(2), closed at once.
    let fd = unsafe { libc::socket(libc::PF_CAN, libc::SOCK_DGRAM, libc::CAN_ISOTP) };
    if fd < 0 {
        return Some(format!(
            "no ISO-TP sockets ({}): modprobe can-isotp",
            std::io::Error::last_os_error()
        ));
    }
    // SAFETY: ours.
    unsafe { libc::close(fd) };
    None
}

macro_rules! need_isotp {
    () => {
        if let Some(why) = unavailable() {
            eprintln!("skipped: {why}");
            return;
        }
    };
}

/// The tester's ISO-TP socket on vcan0: receives on `rx`, sends on `tx`.
fn tester(rx: u32, tx: u32, extended: bool) -> OwnedFd {
    tester_on(c"vcan0", rx, tx, extended, false)
}

/// SOL_CAN_ISOTP and CAN_ISOTP_LL_OPTS (linux/can/isotp.h), and its
/// struct can_isotp_ll_options: written here from the kernel's header, not
/// taken from absd's transport.
const SOL_CAN_ISOTP: libc::c_int = libc::SOL_CAN_BASE + libc::CAN_ISOTP;
const CAN_ISOTP_LL_OPTS: libc::c_int = 5;
#[repr(C)]
struct LlOptions {
    mtu: u8,
    tx_dl: u8,
    tx_flags: u8,
}

/// The same on `iface`; with `fd`, ISO-TP over CAN FD frames (MTU 72,
/// 64-byte frames).
fn tester_on(iface: &std::ffi::CStr, rx: u32, tx: u32, extended: bool, fd_frames: bool) -> OwnedFd {
    let flag = if extended { libc::CAN_EFF_FLAG } else { 0 };
    // SAFETY: socket(2); the descriptor is owned at once.
    let fd = unsafe {
        OwnedFd::from_raw_fd(libc::socket(
            libc::PF_CAN,
            libc::SOCK_DGRAM,
            libc::CAN_ISOTP,
        ))
    };
    assert!(fd.as_raw_fd() >= 0);
    let timeout = libc::timeval {
        tv_sec: 5,
        tv_usec: 0,
    };
    assert_eq!(
        set_opt(&fd, libc::SOL_SOCKET, libc::SO_RCVTIMEO, &timeout),
        0
    );
    if fd_frames {
        let ll = LlOptions {
            mtu: libc::CANFD_MTU as u8,
            tx_dl: 64,
            tx_flags: 0,
        };
        let r = set_opt(&fd, SOL_CAN_ISOTP, CAN_ISOTP_LL_OPTS, &ll);
        assert_eq!(r, 0, "LL_OPTS: {}", std::io::Error::last_os_error());
    }
    bind_can(&fd, iface, Some((rx | flag, tx | flag)));
    fd
}

/// setsockopt(2) of `val` on `fd`; its return value.
fn set_opt<T>(fd: &OwnedFd, level: libc::c_int, name: libc::c_int, val: &T) -> libc::c_int {
    // SAFETY: `val` is a readable T of the size passed.
    unsafe {
        libc::setsockopt(
            fd.as_raw_fd(),
            level,
            name,
            (val as *const T).cast(),
            std::mem::size_of::<T>() as libc::socklen_t,
        )
    }
}

/// Binds a CAN socket to `iface`; `tp`: the ISO-TP (rx, tx) identifiers.
fn bind_can(fd: &OwnedFd, iface: &std::ffi::CStr, tp: Option<(u32, u32)>) {
    // SAFETY: zeroed sockaddr_can is valid; fields set below.
    let mut addr: libc::sockaddr_can = unsafe { std::mem::zeroed() };
    addr.can_family = libc::AF_CAN as libc::sa_family_t;
    // SAFETY: a NUL-terminated string.
    addr.can_ifindex = unsafe { libc::if_nametoindex(iface.as_ptr()) } as libc::c_int;
    if let Some((rx_id, tx_id)) = tp {
        addr.can_addr.tp = libc::__c_anonymous_sockaddr_can_tp { rx_id, tx_id };
    }
    // SAFETY: a sockaddr_can of the size passed.
    let r = unsafe {
        libc::bind(
            fd.as_raw_fd(),
            (&addr as *const libc::sockaddr_can).cast(),
            std::mem::size_of::<libc::sockaddr_can>() as libc::socklen_t,
        )
    };
    assert_eq!(r, 0, "bind: {}", std::io::Error::last_os_error());
}

fn send(fd: &OwnedFd, req: &[u8]) {
    // SAFETY: `req` is readable for its length.
    let n = unsafe { libc::write(fd.as_raw_fd(), req.as_ptr().cast(), req.len()) };
    assert_eq!(n, req.len() as isize, "{}", std::io::Error::last_os_error());
}

/// The next PDU, or None after the socket's timeout.
fn recv(fd: &OwnedFd) -> Option<Vec<u8>> {
    let mut buf = vec![0u8; 4096];
    // SAFETY: `buf` is writable for its length.
    let n = unsafe { libc::read(fd.as_raw_fd(), buf.as_mut_ptr().cast(), buf.len()) };
    if n < 0 {
        return None;
    }
    buf.truncate(n as usize);
    Some(buf)
}

fn ask(fd: &OwnedFd, req: &[u8]) -> Vec<u8> {
    send(fd, req);
    recv(fd).unwrap_or_else(|| panic!("no answer to {req:02X?}"))
}

fn config(physical: u32, functional: u32, response: u32, extended: bool) -> UdsConfig {
    let c = UdsConfig {
        enabled: true,
        physical_request_id: Some(physical),
        functional_request_id: functional,
        response_id: Some(response),
        extended_ids: extended,
        ..UdsConfig::default()
    };
    c.validate(false).unwrap();
    c
}

#[test]
fn classic_11_bit_physical_and_functional() {
    need_isotp!();
    let cfg = config(0x7E0, 0x7DF, 0x7E8, false);
    let t = absd::uds::spawn(&cfg, "vcan0", bench()).unwrap();
    let phys = tester(0x7E8, 0x7E0, false);
    // The tester sends functional requests on 0x7DF; it never receives there.
    let func = tester(0x7FF, 0x7DF, false);

    assert_eq!(
        ask(&phys, &[0x22, 0xF1, 0x95]),
        [0x62, 0xF1, 0x95, b'9', b'.', b'8', b'.', b'7']
    );
    // A multi-frame request (21 bytes: first frame, flow control from the
    // server's socket, consecutive frames) and a multi-frame response.
    let mut req = vec![0x22];
    for _ in 0..5 {
        req.extend_from_slice(&[0xFD, 0x10, 0xF1, 0x97]);
    }
    let mut want = vec![0x62];
    for _ in 0..5 {
        want.extend_from_slice(&[0xFD, 0x10, 1, 2, 3, 4, 0xF1, 0x97, b'a', b'b', b's', b'd']);
    }
    assert_eq!(ask(&phys, &req), want);
    // 58 DTCs x 4 bytes + 3: a 235-byte response in 34 frames.
    let all = ask(&phys, &[0x19, 0x0A]);
    assert_eq!(all.len(), 3 + 58 * 4);
    assert_eq!(all[..7], [0x59, 0x0A, 0xFF, 0x50, 0x11, 0x87, 0x27]);
    assert_eq!(ask(&phys, &[0x10, 0x02]), [0x7F, 0x10, 0x12]);

    // Functional: answered on the physical response id; suppressed answers
    // and NRCs are not sent.
    send(&func, &[0x3E, 0x00]);
    assert_eq!(recv(&phys).unwrap(), [0x7E, 0x00]);
    send(&func, &[0x3E, 0x80]);
    send(&func, &[0x10, 0x02]);
    send(&func, &[0x22, 0xF1, 0x97]);
    assert_eq!(
        recv(&phys).unwrap(),
        [0x62, 0xF1, 0x97, b'a', b'b', b's', b'd'],
        "nothing before the third request's answer"
    );

    let t0 = Instant::now();
    let stats = t.stop();
    assert!(t0.elapsed() < Duration::from_secs(2), "{:?}", t0.elapsed());
    assert_eq!(stats.physical_requests, 4);
    assert_eq!(stats.functional_requests, 4);
    assert_eq!(stats.responses, 6);
    assert_eq!(stats.silent, 2);
    assert_eq!(stats.tx_errors, 0);
}

#[test]
fn classic_29_bit() {
    need_isotp!();
    let cfg = config(0x18DA28F1, 0x18DB33F1, 0x18DAF128, true);
    let t = absd::uds::spawn(&cfg, "vcan0", bench()).unwrap();
    let phys = tester(0x18DAF128, 0x18DA28F1, true);
    let func = tester(0x18DAF1FF, 0x18DB33F1, true);
    assert_eq!(
        ask(&phys, &[0x10, 0x03]),
        [0x50, 0x03, 0x00, 0x32, 0x01, 0xF4]
    );
    assert_eq!(
        ask(&phys, &[0x19, 0x02, 0x01]),
        [0x59, 0x02, 0xFF, 0x50, 0x11, 0x87, 0x27]
    );
    assert_eq!(ask(&phys, &[0x14, 0xFF, 0xFF, 0xFF]), [0x54]);
    assert_eq!(ask(&phys, &[0x19, 0x02, 0x01]), [0x59, 0x02, 0xFF]);
    assert_eq!(ask(&phys, &[0x11, 0x03]), [0x7F, 0x11, 0x22]);
    send(&func, &[0x19, 0x01, 0xFF]);
    assert_eq!(recv(&phys).unwrap(), [0x59, 0x01, 0xFF, 0x00, 0x00, 58]);
    let stats = t.stop();
    assert_eq!((stats.physical_requests, stats.responses), (5, 6));
}

/// A raw CAN FD socket on `iface` that sees every frame (the ISO-TP
/// frames' lengths tell classic from FD).
fn raw_fd_listener(iface: &std::ffi::CStr) -> OwnedFd {
    // SAFETY: socket(2); the descriptor is owned at once.
    let fd = unsafe {
        OwnedFd::from_raw_fd(libc::socket(
            libc::PF_CAN,
            libc::SOCK_RAW | libc::SOCK_NONBLOCK,
            libc::CAN_RAW,
        ))
    };
    assert!(fd.as_raw_fd() >= 0);
    let on: libc::c_int = 1;
    assert_eq!(
        set_opt(&fd, libc::SOL_CAN_RAW, libc::CAN_RAW_FD_FRAMES, &on),
        0
    );
    bind_can(&fd, iface, None);
    fd
}

/// The (identifier, data length) of every frame the listener has.
fn frames_seen(fd: &OwnedFd) -> Vec<(u32, usize)> {
    let mut out = vec![];
    loop {
        // SAFETY: a canfd_frame-sized, writable buffer.
        let mut f: libc::canfd_frame = unsafe { std::mem::zeroed() };
        let n = unsafe {
            libc::read(
                fd.as_raw_fd(),
                (&mut f as *mut libc::canfd_frame).cast(),
                std::mem::size_of::<libc::canfd_frame>(),
            )
        };
        if n <= 0 {
            return out;
        }
        out.push((f.can_id & libc::CAN_SFF_MASK, usize::from(f.len)));
    }
}

/// `[uds] fd = true` (issue 19: "CAN FD optional") on an FD-capable vcan of
/// its own (MTU 72, made here; skipped where it cannot be): a request of 61
/// bytes in one FD frame, and a 235-byte response in 64-byte FD frames
/// (4 of them, against 34 classic ones), read by an FD tester, with the
/// frame lengths checked on a raw socket.
#[test]
fn iso_tp_over_can_fd_frames() {
    need_isotp!();
    let iface = c"vcanfd0";
    let made = std::process::Command::new("sh")
        .args([
            "-c",
            "ip link show vcanfd0 >/dev/null 2>&1 || ip link add dev vcanfd0 type vcan; \
             ip link set vcanfd0 mtu 72 && ip link set vcanfd0 up",
        ])
        .status()
        .is_ok_and(|s| s.success());
    if !made {
        eprintln!("skipped: cannot make an FD-capable vcanfd0 (needs root and ip)");
        return;
    }
    let mut cfg = config(0x7E0, 0x7DF, 0x7E8, false);
    cfg.fd = true;
    cfg.validate(true).unwrap();
    let listen = raw_fd_listener(iface);
    let t = absd::uds::spawn(&cfg, "vcanfd0", bench()).unwrap();
    let phys = tester_on(iface, 0x7E8, 0x7E0, false, true);
    // 0x22 with 30 DIDs: 61 bytes, one FD single frame; 12 of the DIDs
    // supported, 6 each of F197 ("absd") and FD10 (4 bytes).
    let mut req = vec![0x22];
    let mut want = vec![0x62];
    for k in 0..30 {
        let did: [u8; 2] = if k % 5 == 0 {
            [0xF1, 0x97]
        } else if k % 5 == 1 {
            [0xFD, 0x10]
        } else {
            [0xF1, 0x90]
        };
        req.extend_from_slice(&did);
        match did {
            [0xF1, 0x97] => want.extend_from_slice(&[0xF1, 0x97, b'a', b'b', b's', b'd']),
            [0xFD, 0x10] => want.extend_from_slice(&[0xFD, 0x10, 1, 2, 3, 4]),
            _ => {}
        }
    }
    assert_eq!(req.len(), 61);
    assert_eq!(ask(&phys, &req), want);
    let all = ask(&phys, &[0x19, 0x0A]);
    assert_eq!(all.len(), 3 + 58 * 4);
    let stats = t.stop();
    assert_eq!(stats.tx_errors, 0);
    let seen = frames_seen(&listen);
    let request: Vec<_> = seen.iter().filter(|f| f.0 == 0x7E0).collect();
    let response: Vec<_> = seen.iter().filter(|f| f.0 == 0x7E8).collect();
    assert_eq!(
        request[0].1, 64,
        "the 61-byte request in one FD frame: {seen:?}"
    );
    // 73 bytes: a first frame and one consecutive frame; 235 bytes: a
    // first frame and three (62 + 3 x 63 bytes). Classic frames would take
    // 11 and 34.
    assert_eq!(response.len(), 6, "{seen:?}");
    assert_eq!((response[0].1, response[2].1), (64, 64), "{seen:?}");
}

#[test]
fn a_missing_interface_is_a_typed_error() {
    let cfg = config(0x7E0, 0x7DF, 0x7E8, false);
    match absd::uds::spawn(&cfg, "nosuchcan9", bench()) {
        Err(absd::uds::UdsError::NoInterface { iface, .. }) => assert_eq!(iface, "nosuchcan9"),
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("spawned on a missing interface"),
    }
}
