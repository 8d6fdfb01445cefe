//! The transport: the kernel's ISO-TP (ISO 15765-2, `can-isotp`, mainline
//! since Linux 5.10) through two `SOCK_DGRAM` sockets, and the thread that
//! serves them.
//!
//! Why the kernel's ISO-TP and libc rather than a crate: segmentation, flow
//! control and the N_Bs/N_Cr timeouts then run in the kernel at the timing
//! ISO 15765-2 wants, whatever this thread is doing, and the socket API is
//! four calls (`socket`, two `setsockopt`, `bind`) that the `libc` crate
//! absd already uses describes completely (`sockaddr_can`'s `tp`); the
//! option structures below are `linux/can/isotp.h`'s.
//!
//! - The *physical* socket receives on the physical request id and sends on
//!   the response id, with TX padding (0xCC: many testers want 8-byte
//!   frames) and `CAN_ISOTP_WAIT_TX_DONE`, so that a write returns when the
//!   response is on the bus (the ECUReset response goes out before the
//!   restart).
//! - The *functional* socket receives on the functional id in listen mode
//!   (it never sends a flow control: ISO 15765-2 allows only single frames
//!   functionally); its answers go out on the physical socket.
//!
//! The thread polls both with a 50 ms timeout, runs the S3 timer between
//! requests, and stops within one timeout of [`UdsThread::stop`]. It shares
//! nothing with the control loop but the [`Backend`].

use super::config::UdsConfig;
use super::server::{Addressing, Server, ServerOptions};
use super::Backend;
use crate::protection::secoc::{load_key, KeyError};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

const SOL_CAN_ISOTP: libc::c_int = libc::SOL_CAN_BASE + libc::CAN_ISOTP;
const CAN_ISOTP_OPTS: libc::c_int = 1;
const CAN_ISOTP_LL_OPTS: libc::c_int = 5;
const CAN_ISOTP_LISTEN_MODE: u32 = 0x0001;
const CAN_ISOTP_TX_PADDING: u32 = 0x0004;
const CAN_ISOTP_WAIT_TX_DONE: u32 = 0x0400;
/// The pad byte (ISO 15765-2 recommends 0xCC for unused bytes).
pub const PAD: u8 = 0xCC;
/// How long a poll waits before the thread checks its stop flag and S3.
pub const POLL_MS: i32 = 50;
/// Largest request read (ISO-TP classic's 4095, FD's longer PDUs).
const RX_BUF: usize = 8192;

/// `struct can_isotp_options` (linux/can/isotp.h).
#[repr(C)]
struct IsotpOptions {
    flags: u32,
    frame_txtime: u32,
    ext_address: u8,
    txpad_content: u8,
    rxpad_content: u8,
    rx_ext_address: u8,
}

/// `struct can_isotp_ll_options`.
#[repr(C)]
struct IsotpLlOptions {
    mtu: u8,
    tx_dl: u8,
    tx_flags: u8,
}

/// Why the UDS server could not start.
#[derive(Debug, thiserror::Error)]
pub enum UdsError {
    #[error("UDS is not enabled, or its identifiers are not set ([uds] enabled, physical_request_id, response_id)")]
    NotEnabled,
    #[error("CAN interface {iface:?}: {source}")]
    NoInterface {
        iface: String,
        source: std::io::Error,
    },
    #[error("ISO-TP socket on {iface} ({what}): {source} (is the can-isotp module loaded? `modprobe can-isotp`)")]
    Socket {
        iface: String,
        what: &'static str,
        source: std::io::Error,
    },
    #[error("the SecurityAccess key: {0}")]
    Key(#[from] KeyError),
    #[error("starting the UDS thread: {0}")]
    Thread(std::io::Error),
}

/// What the thread has done.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct UdsStats {
    pub physical_requests: u64,
    pub functional_requests: u64,
    pub responses: u64,
    /// Requests that got no response (suppressed).
    pub silent: u64,
    /// Failed reads (an ISO-TP reception that timed out or was out of sequence).
    pub rx_errors: u64,
    /// Failed writes (no flow control from the tester, bus errors).
    pub tx_errors: u64,
}

#[derive(Default)]
struct Counters {
    physical_requests: AtomicU64,
    functional_requests: AtomicU64,
    responses: AtomicU64,
    silent: AtomicU64,
    rx_errors: AtomicU64,
    tx_errors: AtomicU64,
}

impl Counters {
    fn snapshot(&self) -> UdsStats {
        let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
        UdsStats {
            physical_requests: g(&self.physical_requests),
            functional_requests: g(&self.functional_requests),
            responses: g(&self.responses),
            silent: g(&self.silent),
            rx_errors: g(&self.rx_errors),
            tx_errors: g(&self.tx_errors),
        }
    }
}

fn bump(a: &AtomicU64) {
    a.fetch_add(1, Ordering::Relaxed);
}

/// The running server; stopping (or dropping) it joins the thread.
pub struct UdsThread {
    stop: Arc<AtomicBool>,
    counters: Arc<Counters>,
    handle: Option<std::thread::JoinHandle<()>>,
}

impl UdsThread {
    /// What it has done so far.
    pub fn stats(&self) -> UdsStats {
        self.counters.snapshot()
    }

    /// Stops the thread (within [`POLL_MS`] plus a request being answered)
    /// and returns its figures.
    pub fn stop(mut self) -> UdsStats {
        self.join();
        self.counters.snapshot()
    }

    fn join(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

impl Drop for UdsThread {
    fn drop(&mut self) {
        self.join();
    }
}

fn sockopt<T>(fd: RawFd, name: libc::c_int, v: &T) -> std::io::Result<()> {
    // SAFETY: `v` is a live value of the size passed.
    let r = unsafe {
        libc::setsockopt(
            fd,
            SOL_CAN_ISOTP,
            name,
            (v as *const T).cast(),
            std::mem::size_of::<T>() as libc::socklen_t,
        )
    };
    if r < 0 {
        Err(std::io::Error::last_os_error())
    } else {
        Ok(())
    }
}

/// One ISO-TP socket bound to `ifindex`, receiving on `rx`, sending on `tx`.
fn open(
    ifindex: libc::c_int,
    rx: u32,
    tx: u32,
    extended: bool,
    fd_frames: bool,
    listen: bool,
) -> std::io::Result<OwnedFd> {
    // SAFETY: plain socket(2); the descriptor is owned below.
    let raw = unsafe {
        libc::socket(
            libc::PF_CAN,
            libc::SOCK_DGRAM | libc::SOCK_CLOEXEC,
            libc::CAN_ISOTP,
        )
    };
    if raw < 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: `raw` is a new descriptor nobody else owns.
    let fd = unsafe { OwnedFd::from_raw_fd(raw) };
    let opts = IsotpOptions {
        flags: CAN_ISOTP_TX_PADDING
            | if listen {
                CAN_ISOTP_LISTEN_MODE
            } else {
                CAN_ISOTP_WAIT_TX_DONE
            },
        frame_txtime: 0,
        ext_address: 0,
        txpad_content: PAD,
        rxpad_content: PAD,
        rx_ext_address: 0,
    };
    sockopt(fd.as_raw_fd(), CAN_ISOTP_OPTS, &opts)?;
    if fd_frames {
        let ll = IsotpLlOptions {
            mtu: libc::CANFD_MTU as u8,
            tx_dl: 64,
            tx_flags: 0,
        };
        sockopt(fd.as_raw_fd(), CAN_ISOTP_LL_OPTS, &ll)?;
    }
    let flag = if extended { libc::CAN_EFF_FLAG } else { 0 };
    // SAFETY: an all-zero sockaddr_can is valid; the fields are set below.
    let mut addr: libc::sockaddr_can = unsafe { std::mem::zeroed() };
    addr.can_family = libc::AF_CAN as libc::sa_family_t;
    addr.can_ifindex = ifindex;
    addr.can_addr.tp = libc::__c_anonymous_sockaddr_can_tp {
        rx_id: rx | flag,
        tx_id: tx | flag,
    };
    // SAFETY: `addr` is a sockaddr_can of the size passed.
    let r = unsafe {
        libc::bind(
            fd.as_raw_fd(),
            (&addr as *const libc::sockaddr_can).cast(),
            std::mem::size_of::<libc::sockaddr_can>() as libc::socklen_t,
        )
    };
    if r < 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(fd)
}

/// Starts the UDS server on `iface` with the (validated) `cfg`: opens both
/// sockets, loads the SecurityAccess key, and spawns the thread.
pub fn spawn(
    cfg: &UdsConfig,
    iface: &str,
    backend: Arc<dyn Backend>,
) -> Result<UdsThread, UdsError> {
    let ids = cfg.ids().ok_or(UdsError::NotEnabled)?;
    let security_key = match cfg.key_source() {
        Some(src) => Some(*load_key(&src)?.as_bytes()),
        None => None,
    };
    let name = std::ffi::CString::new(iface).map_err(|_| UdsError::NoInterface {
        iface: iface.into(),
        source: std::io::ErrorKind::InvalidInput.into(),
    })?;
    // SAFETY: a NUL-terminated name.
    let ifindex = unsafe { libc::if_nametoindex(name.as_ptr()) };
    if ifindex == 0 {
        return Err(UdsError::NoInterface {
            iface: iface.into(),
            source: std::io::Error::last_os_error(),
        });
    }
    let sock_err = |what| {
        let iface = iface.to_string();
        move |source| UdsError::Socket {
            iface,
            what,
            source,
        }
    };
    let ifindex = ifindex as libc::c_int;
    let physical = open(
        ifindex,
        ids.physical,
        ids.response,
        ids.extended,
        cfg.fd,
        false,
    )
    .map_err(sock_err("physical requests"))?;
    let functional = open(
        ifindex,
        ids.functional,
        ids.response,
        ids.extended,
        cfg.fd,
        true,
    )
    .map_err(sock_err("functional requests"))?;
    let server = Server::new(
        backend,
        ServerOptions {
            s3_timeout_ms: cfg.s3_timeout_ms,
            security_key,
        },
    );
    let stop = Arc::new(AtomicBool::new(false));
    let counters = Arc::new(Counters::default());
    let (s, c) = (stop.clone(), counters.clone());
    let handle = std::thread::Builder::new()
        .name("absd-uds".into())
        .spawn(move || serve(server, physical, functional, &s, &c))
        .map_err(UdsError::Thread)?;
    Ok(UdsThread {
        stop,
        counters,
        handle: Some(handle),
    })
}

fn serve(
    mut server: Server,
    physical: OwnedFd,
    functional: OwnedFd,
    stop: &AtomicBool,
    c: &Counters,
) {
    let start = Instant::now();
    let now = || start.elapsed().as_nanos().min(u128::from(u64::MAX)) as u64;
    let mut buf = vec![0u8; RX_BUF];
    let socks = [
        (physical.as_raw_fd(), Addressing::Physical),
        (functional.as_raw_fd(), Addressing::Functional),
    ];
    while !stop.load(Ordering::Relaxed) {
        let mut fds = socks.map(|(fd, _)| libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        });
        // SAFETY: `fds` is an array of two pollfd.
        let r = unsafe { libc::poll(fds.as_mut_ptr(), fds.len() as libc::nfds_t, POLL_MS) };
        if r < 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() == std::io::ErrorKind::Interrupted {
                continue;
            }
            tracing::error!("uds: poll failed: {e}; the UDS server stops");
            return;
        }
        server.tick(now());
        for (pfd, &(fd, addressing)) in fds.iter().zip(&socks) {
            if pfd.revents == 0 {
                continue;
            }
            // SAFETY: `buf` is writable for its length.
            let n = unsafe { libc::read(fd, buf.as_mut_ptr().cast(), buf.len()) };
            if n < 0 {
                let e = std::io::Error::last_os_error();
                if e.kind() != std::io::ErrorKind::Interrupted
                    && e.kind() != std::io::ErrorKind::WouldBlock
                {
                    bump(&c.rx_errors);
                    tracing::debug!("uds: receive ({addressing:?}): {e}");
                    if pfd.revents & (libc::POLLERR | libc::POLLNVAL) != 0
                        && pfd.revents & libc::POLLIN == 0
                    {
                        // Do not spin on a socket that only reports an error.
                        std::thread::sleep(Duration::from_millis(POLL_MS as u64));
                    }
                }
                continue;
            }
            bump(match addressing {
                Addressing::Physical => &c.physical_requests,
                Addressing::Functional => &c.functional_requests,
            });
            let Some(resp) = server.handle(&buf[..n as usize], addressing, now()) else {
                bump(&c.silent);
                continue;
            };
            // SAFETY: `resp` is readable for its length.
            let w = unsafe { libc::write(socks[0].0, resp.as_ptr().cast(), resp.len()) };
            if w < 0 || w as usize != resp.len() {
                bump(&c.tx_errors);
                tracing::debug!("uds: send: {}", std::io::Error::last_os_error());
            } else {
                bump(&c.responses);
            }
        }
    }
}
