//! SocketCAN implementation of [`CanBus`] with the `socketcan` 4.x crate.
//!
//! One raw socket per open, shared (Arc) by the transmit half (control loop)
//! and the receive half (receive thread): the kernel serialises the two
//! directions, so no user-space lock is needed. Kernel filters restrict
//! reception to the configured identifiers, so the receive thread never wakes
//! for traffic absd does not use; SO_TIMESTAMPNS gives the kernel's receive
//! time for each frame through `recvmsg` (one syscall, no race), which is
//! converted to CLOCK_MONOTONIC as the frame's arrival time. The receive
//! buffer is asked for [`RCVBUF_BYTES`] (the kernel caps it at
//! `net.core.rmem_max`) so that a stall of the receive thread, or the set-up
//! of a daemon started on a live bus, queues frames instead of dropping them
//! (a drop is a gap in the alive-counter sequence). Error frames
//! for bus-off, controller problems and restarts are subscribed to so the
//! supervisor can report them.
//!
//! The transmit half has a socket of its own, non-blocking, with
//! CAN_RAW_RECV_OWN_MSGS on, SO_TIMESTAMPNS and kernel filters for absd's own
//! output identifiers only: the loop reads the echoes of its frames from it
//! with `recvmsg(MSG_DONTWAIT)` (the echo is the frame absd sent, marked
//! MSG_CONFIRM in `msg_flags`; the same identifier from another sender has no
//! MSG_CONFIRM and is skipped). Why a second socket rather than the echo on the
//! receive socket: the loop needs the echo at its next step, and a hand-over
//! from the receive thread would add that thread's wake-up to every step; the
//! input socket's filters stay as they are, so nothing absd sends, and no
//! frame with absd's identifiers, ever reaches the input decoder. On a
//! controller that echoes on transmit completion (IFF_ECHO: the SJA1000
//! driver, real controllers) the echo means the frame is on the wire; vcan
//! without `echo=1` has the CAN core loop the frame back as it is queued, so
//! there the echo only means "accepted". SO_SNDBUF is set to the kernel's
//! minimum, so that, were echoes lost, the socket refuses (EAGAIN) after a
//! few frames instead of queueing hundreds; a full qdisc refuses with ENOBUFS.

use super::{
    arrival_ns, wall_mono_pair, BusError, CanBus, CanRx, CanTx, Echo, ErrorFrame, RxEvent, RxFrame,
};
use crate::frame::Frame;
use embedded_can::Frame as _;
use socketcan::{
    CanAnyFrame, CanDataFrame, CanFdFrame, CanFdSocket, CanFilter, CanFrame, CanSocket, Socket,
    SocketOptions,
};
use std::io::ErrorKind;
use std::os::fd::{AsRawFd, RawFd};
use std::sync::Arc;
use std::time::{Duration, UNIX_EPOCH};

/// Error classes subscribed to (`bus_state::SUBSCRIBED`): TX timeout, lost arbitration,
/// controller problems, bus-off, restarted.
pub const ERROR_MASK: u32 = super::bus_state::SUBSCRIBED;

/// Receive buffer asked for (SO_RCVBUF; the kernel doubles the value for its
/// bookkeeping and caps it at `net.core.rmem_max`, 208 KiB by default, room
/// for ~200 ms of a 1 kHz message and its 100 Hz companions).
pub const RCVBUF_BYTES: libc::c_int = 1 << 20;

/// Asks for a larger receive buffer; failure is not an error (the default
/// buffer works, it only holds a shorter stall).
fn grow_rcvbuf(fd: std::os::fd::RawFd) {
    let v: libc::c_int = RCVBUF_BYTES;
    // SAFETY: setsockopt reads `size_of::<c_int>()` bytes from a live local.
    unsafe {
        libc::setsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&v as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        );
    }
}

/// Options of the SocketCAN bus.
#[derive(Clone, Debug)]
pub struct SocketCanOptions {
    /// Interface name, e.g. "vcan0".
    pub iface: String,
    /// Open a CAN FD socket (receives and sends classic and FD frames).
    pub fd: bool,
    /// Ask the kernel for receive timestamps.
    pub kernel_timestamps: bool,
    /// The (raw id, extended) pairs absd sends: the transmit socket's
    /// filters, so that it receives the echoes of these and nothing else
    /// (empty: a transmit half that sees no echo, as `absd monitor` needs).
    pub tx_ids: Vec<(u32, bool)>,
}

/// A SocketCAN interface that can be (re)opened.
pub struct SocketCanBus {
    opts: SocketCanOptions,
}

impl SocketCanBus {
    /// A bus on the given interface (not opened yet).
    pub fn new(opts: SocketCanOptions) -> Self {
        SocketCanBus { opts }
    }
}

enum Sock {
    Classic(CanSocket),
    Fd(CanFdSocket),
}

/// Transmit half: a socket of its own that also reads its echoes.
pub struct SocketCanTx {
    sock: Sock,
    iface: String,
}

/// Receive half of a SocketCAN socket.
pub struct SocketCanRx {
    sock: Arc<Sock>,
    iface: String,
    timeout: Option<Duration>,
}

/// The kernel filter that passes exactly one identifier.
pub fn filter_for(raw_id: u32, extended: bool) -> CanFilter {
    if extended {
        CanFilter::new(
            raw_id | libc::CAN_EFF_FLAG,
            libc::CAN_EFF_MASK | libc::CAN_EFF_FLAG | libc::CAN_RTR_FLAG,
        )
    } else {
        CanFilter::new(
            raw_id,
            libc::CAN_SFF_MASK | libc::CAN_EFF_FLAG | libc::CAN_RTR_FLAG,
        )
    }
}

impl CanBus for SocketCanBus {
    type Tx = SocketCanTx;
    type Rx = SocketCanRx;

    fn open(&mut self, filters: &[(u32, bool)]) -> Result<(SocketCanTx, SocketCanRx), BusError> {
        let o = &self.opts;
        let err = |source| BusError::Open {
            iface: o.iface.clone(),
            source,
        };
        let sock = if o.fd {
            Sock::Fd(CanFdSocket::open(&o.iface).map_err(err)?)
        } else {
            Sock::Classic(CanSocket::open(&o.iface).map_err(err)?)
        };
        let kf: Vec<CanFilter> = filters
            .iter()
            .map(|&(id, ext)| filter_for(id, ext))
            .collect();
        macro_rules! setup {
            ($s:expr) => {{
                if kf.is_empty() {
                    $s.set_filter_drop_all().map_err(err)?;
                } else {
                    $s.set_filters(&kf).map_err(err)?;
                }
                $s.set_error_filter(ERROR_MASK).map_err(err)?;
                if o.kernel_timestamps {
                    $s.set_recv_timestamp(true).map_err(err)?;
                }
                grow_rcvbuf(std::os::fd::AsRawFd::as_raw_fd($s));
            }};
        }
        match &sock {
            Sock::Classic(s) => setup!(s),
            Sock::Fd(s) => setup!(s),
        }
        let sock = Arc::new(sock);
        let tx = open_tx(o).map_err(err)?;
        Ok((
            SocketCanTx {
                sock: tx,
                iface: o.iface.clone(),
            },
            SocketCanRx {
                sock,
                iface: o.iface.clone(),
                timeout: None,
            },
        ))
    }

    fn name(&self) -> &str {
        &self.opts.iface
    }
}

/// Sets an int socket option; returns the OS error.
fn set_int(
    fd: RawFd,
    level: libc::c_int,
    name: libc::c_int,
    v: libc::c_int,
) -> std::io::Result<()> {
    // SAFETY: setsockopt reads `size_of::<c_int>()` bytes from a live local.
    let r = unsafe {
        libc::setsockopt(
            fd,
            level,
            name,
            (&v as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// The transmit socket: non-blocking, its own frames echoed, filters for
/// absd's output identifiers, no error frames, the smallest send buffer.
fn open_tx(o: &SocketCanOptions) -> std::io::Result<Sock> {
    let sock = if o.fd {
        Sock::Fd(CanFdSocket::open(&o.iface)?)
    } else {
        Sock::Classic(CanSocket::open(&o.iface)?)
    };
    let kf: Vec<CanFilter> = o
        .tx_ids
        .iter()
        .map(|&(id, ext)| filter_for(id, ext))
        .collect();
    macro_rules! setup {
        ($s:expr) => {{
            if kf.is_empty() {
                $s.set_filter_drop_all()?;
            } else {
                $s.set_filters(&kf)?;
            }
            $s.set_error_filter(0)?;
            $s.set_recv_own_msgs(true)?;
            $s.set_recv_timestamp(true)?;
            $s.set_nonblocking(true)?;
            // The kernel raises a smaller value to its minimum.
            set_int($s.as_raw_fd(), libc::SOL_SOCKET, libc::SO_SNDBUF, 0)?;
        }};
    }
    match &sock {
        Sock::Classic(s) => setup!(s),
        Sock::Fd(s) => setup!(s),
    }
    Ok(sock)
}

/// One echo from the transmit socket, without waiting: `Ok(None)` when its
/// queue is empty. Frames with absd's identifiers from other senders (no
/// MSG_CONFIRM) are skipped.
fn read_echo(fd: RawFd) -> std::io::Result<Option<Echo>> {
    loop {
        // Room for a canfd_frame; only its identifier is read.
        let mut buf = [0u8; 72];
        // Aligned room for one SCM_TIMESTAMPNS (CMSG_SPACE(16) = 32 on 64-bit).
        let mut ctrl = [0u64; 8];
        let mut iov = libc::iovec {
            iov_base: buf.as_mut_ptr().cast(),
            iov_len: buf.len(),
        };
        // SAFETY: an all-zero msghdr is valid; the pointers set below live
        // for the call.
        let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
        msg.msg_iov = &mut iov;
        msg.msg_iovlen = 1;
        msg.msg_control = ctrl.as_mut_ptr().cast();
        msg.msg_controllen = std::mem::size_of_val(&ctrl) as _;
        // SAFETY: recvmsg writes at most iov_len and msg_controllen bytes
        // into the buffers above.
        let n = unsafe { libc::recvmsg(fd, &mut msg, libc::MSG_DONTWAIT) };
        if n < 0 {
            let e = std::io::Error::last_os_error();
            return match e.kind() {
                ErrorKind::WouldBlock | ErrorKind::Interrupted => Ok(None),
                _ => Err(e),
            };
        }
        let (read_wall, read_ns) = wall_mono_pair();
        if n < 4 || msg.msg_flags & libc::MSG_CONFIRM == 0 {
            continue;
        }
        let raw = u32::from_ne_bytes([buf[0], buf[1], buf[2], buf[3]]);
        let raw_id = if raw & libc::CAN_EFF_FLAG != 0 {
            raw & libc::CAN_EFF_MASK
        } else {
            raw & libc::CAN_SFF_MASK
        };
        let mut mono_ns = read_ns;
        // SAFETY: the CMSG_* walk stays within msg_controllen of `ctrl`.
        unsafe {
            let mut c = libc::CMSG_FIRSTHDR(&msg);
            while !c.is_null() {
                if (*c).cmsg_level == libc::SOL_SOCKET && (*c).cmsg_type == libc::SCM_TIMESTAMPNS {
                    let ts = std::ptr::read_unaligned(libc::CMSG_DATA(c) as *const libc::timespec);
                    let wall = ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64;
                    mono_ns = arrival_ns(wall, read_wall, read_ns);
                }
                c = libc::CMSG_NXTHDR(&msg, c);
            }
        }
        return Ok(Some(Echo { raw_id, mono_ns }));
    }
}

impl CanTx for SocketCanTx {
    fn poll_echo(&mut self) -> Option<Echo> {
        let fd = match &self.sock {
            Sock::Classic(s) => s.as_raw_fd(),
            Sock::Fd(s) => s.as_raw_fd(),
        };
        // A read error (the interface went away) is the receive thread's
        // to act on; here it only means no echo.
        read_echo(fd).ok().flatten()
    }

    fn send(&mut self, frame: &Frame) -> Result<(), BusError> {
        // A refusal is the loop's normal case on a busy port: no allocation.
        let io = |source: std::io::Error| match source.raw_os_error() {
            Some(errno @ (libc::EAGAIN | libc::ENOBUFS)) => BusError::Busy { errno },
            _ => BusError::Io {
                iface: self.iface.clone(),
                source,
            },
        };
        match &self.sock {
            Sock::Classic(s) => {
                if frame.is_fd() {
                    return Err(BusError::Unsendable(*frame));
                }
                let f = CanDataFrame::new(frame.id(), frame.data())
                    .ok_or(BusError::Unsendable(*frame))?;
                s.write_frame(&CanFrame::Data(f)).map_err(io)
            }
            Sock::Fd(s) => {
                let any = if frame.is_fd() {
                    CanAnyFrame::Fd(
                        CanFdFrame::new(frame.id(), frame.data())
                            .ok_or(BusError::Unsendable(*frame))?,
                    )
                } else {
                    CanAnyFrame::Normal(
                        CanDataFrame::new(frame.id(), frame.data())
                            .ok_or(BusError::Unsendable(*frame))?,
                    )
                };
                s.write_frame(&any).map_err(io)
            }
        }
    }
}

fn convert(any: CanAnyFrame) -> Option<RxEvent> {
    let frame = match any {
        CanAnyFrame::Normal(d) => Frame::data_frame(d.id(), d.data())?,
        CanAnyFrame::Fd(d) => Frame::fd_frame(d.id(), d.data())?,
        CanAnyFrame::Remote(_) => return None,
        CanAnyFrame::Error(e) => {
            return Some(RxEvent::BusError(ErrorFrame::from_parts(
                e.error_bits(),
                e.data(),
            )))
        }
    };
    Some(RxEvent::Frame(RxFrame {
        frame,
        mono_ns: 0,
        read_ns: 0,
    }))
}

impl CanRx for SocketCanRx {
    fn recv(&mut self, timeout: Duration) -> Result<Option<RxEvent>, BusError> {
        let timeout = timeout.max(Duration::from_micros(1));
        let iface = &self.iface;
        let io = |source| BusError::Io {
            iface: iface.clone(),
            source,
        };
        if self.timeout != Some(timeout) {
            match &*self.sock {
                Sock::Classic(s) => s.set_read_timeout(timeout).map_err(io)?,
                Sock::Fd(s) => s.set_read_timeout(timeout).map_err(io)?,
            }
            self.timeout = Some(timeout);
        }
        let read = match &*self.sock {
            Sock::Classic(s) => s
                .read_frame_with_timestamps()
                .map(|(f, t)| (CanAnyFrame::from(f), t)),
            Sock::Fd(s) => s.read_frame_with_timestamps(),
        };
        match read {
            Ok((any, ts)) => {
                let (read_wall, read_ns) = wall_mono_pair();
                let mono_ns = ts
                    .socket
                    .and_then(|t| t.duration_since(UNIX_EPOCH).ok())
                    .map_or(read_ns, |d| {
                        arrival_ns(d.as_nanos() as u64, read_wall, read_ns)
                    });
                Ok(convert(any).map(|ev| match ev {
                    RxEvent::Frame(f) => RxEvent::Frame(RxFrame {
                        mono_ns,
                        read_ns,
                        ..f
                    }),
                    other => other,
                }))
            }
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                ) =>
            {
                Ok(None)
            }
            // A malformed read (wrong MTU) is not a reason to reopen.
            Err(e) if e.kind() == ErrorKind::InvalidData => Ok(None),
            Err(e) => Err(io(e)),
        }
    }
}
