//! sd_notify(3) without ever blocking.
//!
//! The sd-notify crate sends on a blocking datagram socket, and a receiver
//! that stops reading (a test harness that only waits for READY=1, a stalled
//! manager) would then block the sender in sendto once its queue is full,
//! and with it SIGTERM handling. A notification that does not fit is dropped;
//! the next STATUS= or WATCHDOG=1 follows within a second.

use sd_notify::NotifyState;
use std::time::Duration;

/// Sends `states` to $NOTIFY_SOCKET, if set; never blocks, never fails.
pub fn notify(states: &[NotifyState]) {
    use std::os::linux::net::SocketAddrExt;
    use std::os::unix::net::{SocketAddr, UnixDatagram};
    let Some(path) = std::env::var_os("NOTIFY_SOCKET") else {
        return;
    };
    let msg: String = states.iter().map(|s| format!("{s}\n")).collect();
    let bytes = std::os::unix::ffi::OsStrExt::as_bytes(path.as_os_str());
    let addr = match bytes.strip_prefix(b"@") {
        Some(name) => SocketAddr::from_abstract_name(name),
        None => SocketAddr::from_pathname(&path),
    };
    if let (Ok(sock), Ok(addr)) = (UnixDatagram::unbound(), addr) {
        if sock.set_nonblocking(true).is_ok() {
            let _ = sock.send_to_addr(msg.as_bytes(), &addr);
        }
    }
}

/// READY=1 with a status text.
pub fn ready(status: &str) {
    notify(&[NotifyState::Ready, NotifyState::Status(status)]);
}

/// STATUS= alone.
pub fn status(status: &str) {
    notify(&[NotifyState::Status(status)]);
}

/// The watchdog interval systemd asks for (WATCHDOG_USEC for this PID), if any.
pub fn watchdog_interval() -> Option<Duration> {
    sd_notify::watchdog_enabled()
}
