//! The transmit path's deadlines: which of a step's frames may be queued,
//! so that a command never reaches the brakes late.
//!
//! Why a gate before the socket: the kernel cannot take back a frame once it
//! is queued (socket buffer, qdisc, the driver's TX buffer), so a port that
//! drains slower than the loop writes (a single TX buffer, a `tc` qdisc, a
//! bus loaded by others) turns every queued command into one that arrives
//! later and later, answering a wheel state long gone. The only place to
//! keep a command current is before it is queued. The rules:
//!
//! - **At most one step's frames in flight.** A frame is in flight from its
//!   `send` until its echo (the transmit socket's CAN_RAW_RECV_OWN_MSGS copy,
//!   `CanTx::poll_echo`). A command is queued only when nothing absd sent
//!   earlier is still in flight, so it never waits behind an older command or
//!   status page; otherwise it is dropped and counted (`commands_dropped`):
//!   the next step has a newer one.
//! - **Pacing a port that holds frames back.** A command queued on an idle
//!   port that still waited more than a quarter period before it left (a
//!   token bucket out of tokens, a bus busy with others) shows the port's
//!   own rate: the time between that echo and the one before is taken as the
//!   port's spacing, and nothing is queued until that long after the last
//!   echo. A command that leaves at once shrinks the spacing by an eighth,
//!   at most a quarter period, so that absd finds the port's full rate again
//!   when it drains (from 6.4 ms to every step in about 40 commands). On a
//!   port that keeps up the spacing stays 0 and every step's frames go.
//! - **Never more than a period early.** Each command's echo also proves the
//!   port needs at most the time since the echo before; the spacing never
//!   shrinks below the least such proof minus one period (and minus the
//!   port's echo delay, below). A command that
//!   leaves at once only because the loop tried late (a busy host, a missed
//!   step) says nothing about the port, and without this floor a run of them
//!   shrank the spacing until a try came several periods before the port was
//!   ready and that command left late (CI, 2026-12-24: 1.3 ms after it was
//!   queued). With it, a command waits at most one period for the port.
//! - **Queueing, not transmission.** What a command waited is counted from
//!   its `send` to its echo less the least such time seen on this port (a
//!   frame's own time on the wire and the echo's way back: about 0.25 ms at
//!   500 kbit/s), so a slow bit rate alone is not taken for a port that
//!   holds frames back.
//! - **The status yields.** Status pages are queued after the command of the
//!   same step (FIFO: they never delay it), only when that command went (or
//!   there was none and the port is free), and only while the port keeps up;
//!   under pacing only page 0, and only in a slot no command needs. Others
//!   are dropped and counted (`status_dropped`).
//! - **Refusals.** EAGAIN/ENOBUFS from `send` (a full socket buffer or
//!   qdisc) drop the frame like a closed gate; they are not I/O errors.
//! - **Persisting drops are a bus fault.** [`DROPS_FOR_FLT_BUS`] consecutive
//!   dropped commands (no command reached the bus for that many periods)
//!   latch FLT_BUS, as a send error does; a single drop does not.
//! - **Lost echoes.** A frame whose echo has not come back after
//!   [`ECHO_LOST_PERIODS`] periods (the controller dropped its TX buffer at a
//!   bus-off restart, the echo did not fit the socket) is forgotten and
//!   counted (`echoes_lost`), so a lost echo cannot close the gate for good.
//!
//! Everything here is fixed-size state updated in place: nothing allocates
//! or waits on the 1 kHz path.

use crate::can_io::Echo;

/// Most frames one step queues (a command and the status pages) and so the
/// most in flight at once.
pub(super) const IN_FLIGHT_MAX: usize = 8;
/// Consecutive dropped commands that latch FLT_BUS.
pub const DROPS_FOR_FLT_BUS: u32 = 10;
/// Periods after which a frame's echo is taken as lost.
pub const ECHO_LOST_PERIODS: u64 = 100;

/// What the gate decided for a command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Dropped {
    /// Dropped; the drops do not (yet) make a bus fault.
    Counted,
    /// Dropped, and [`DROPS_FOR_FLT_BUS`] or more in a row: latch FLT_BUS.
    Fault,
}

/// The gate's state: the frames in flight, the learned spacing, the drops.
pub(super) struct TxGate {
    period_ns: u64,
    /// In flight, oldest first: (raw id, queued at, trigger stamp or 0, is command).
    ring: [(u32, u64, u64, bool); IN_FLIGHT_MAX],
    head: usize,
    len: usize,
    /// The port's spacing learned from commands that waited (0: it keeps up).
    spacing_ns: u64,
    /// The least echo-to-echo time of a command since the spacing was
    /// learned: the port needs no more than that (0: not pacing).
    proven_ns: u64,
    /// The least time a command took from `send` to its echo: what leaving
    /// and echoing take on this port, queueing aside.
    echo_delay_ns: u64,
    /// When the last echo came back (0: none yet).
    last_echo_ns: u64,
    consecutive_drops: u32,
}

impl TxGate {
    pub fn new(period_ns: u64) -> Self {
        TxGate {
            period_ns: period_ns.max(1),
            ring: [(0, 0, 0, false); IN_FLIGHT_MAX],
            head: 0,
            len: 0,
            spacing_ns: 0,
            proven_ns: 0,
            echo_delay_ns: u64::MAX,
            last_echo_ns: 0,
            consecutive_drops: 0,
        }
    }

    /// Forgets everything in flight (a new transmit half after a reopen).
    pub fn reset(&mut self) {
        *self = TxGate::new(self.period_ns);
    }

    /// Frames in flight.
    #[cfg(test)]
    pub fn in_flight(&self) -> usize {
        self.len
    }

    /// The learned spacing (0 while the port keeps up).
    #[cfg(test)]
    pub fn spacing_ns(&self) -> u64 {
        self.spacing_ns
    }

    /// True while absd paces a port that holds frames back.
    pub fn pacing(&self) -> bool {
        self.spacing_ns > 0
    }

    fn pop(&mut self) -> (u32, u64, u64, bool) {
        let e = self.ring[self.head];
        self.head = (self.head + 1) % IN_FLIGHT_MAX;
        self.len -= 1;
        e
    }

    /// Takes one echo. Returns the latency from the trigger frame's
    /// arrival to the echo when it is a command's echo that answered one.
    pub fn echo(&mut self, e: Echo) -> Option<u64> {
        // Echoes come back in the order the frames were queued; one whose
        // frame is not in flight (forgotten as lost) is ignored.
        let pos =
            (0..self.len).find(|&i| self.ring[(self.head + i) % IN_FLIGHT_MAX].0 == e.raw_id)?;
        for _ in 0..pos {
            self.pop();
        }
        let (_, queued_ns, trigger_ns, command) = self.pop();
        if command {
            self.echo_delay_ns = self.echo_delay_ns.min(e.mono_ns.saturating_sub(queued_ns));
        }
        if command && self.last_echo_ns != 0 {
            // Time queued behind the port, beyond what any frame takes to
            // leave and echo.
            let waited = e.mono_ns.saturating_sub(queued_ns) - self.echo_delay_ns;
            let gap = e.mono_ns.saturating_sub(self.last_echo_ns);
            if waited > self.period_ns / 4 {
                // Queued on an idle port and still held back: the port's rate.
                self.spacing_ns = gap;
                self.proven_ns = gap;
            } else if self.spacing_ns > 0 {
                // The port left this one `gap` after the one before.
                self.proven_ns = self.proven_ns.min(gap);
                self.spacing_ns -= (self.spacing_ns / 8).min(self.period_ns / 4);
                // A try at the floor waits at most a period (the port is
                // ready `proven - echo delay` after an echo).
                let floor = self
                    .proven_ns
                    .saturating_sub(self.echo_delay_ns + self.period_ns);
                self.spacing_ns = self.spacing_ns.max(floor);
                if self.spacing_ns < self.period_ns / 8 {
                    self.spacing_ns = 0;
                    self.proven_ns = 0;
                }
            }
        }
        self.last_echo_ns = e.mono_ns;
        (command && trigger_ns != 0).then(|| e.mono_ns.saturating_sub(trigger_ns))
    }

    /// Forgets the frames in flight when the oldest has waited more than
    /// [`ECHO_LOST_PERIODS`] for its echo; returns how many.
    pub fn expire(&mut self, now_ns: u64) -> u64 {
        if self.len == 0 {
            return 0;
        }
        let oldest = self.ring[self.head].1;
        if now_ns.saturating_sub(oldest) <= ECHO_LOST_PERIODS * self.period_ns {
            return 0;
        }
        let n = self.len as u64;
        self.head = 0;
        self.len = 0;
        n
    }

    /// True when a frame may be queued now: nothing in flight, and the
    /// learned spacing since the last echo has passed.
    pub fn free(&self, now_ns: u64) -> bool {
        self.len == 0 && (self.last_echo_ns == 0 || now_ns >= self.last_echo_ns + self.spacing_ns)
    }

    /// Room for one more frame of this step.
    pub fn has_room(&self) -> bool {
        self.len < IN_FLIGHT_MAX
    }

    /// A frame was queued at `now_ns`; a command with the arrival stamp of
    /// the trigger frame it answers (0: none).
    pub fn queued(&mut self, raw_id: u32, now_ns: u64, trigger_ns: u64, command: bool) {
        if self.len == IN_FLIGHT_MAX {
            // Callers check has_room; never overwrite what is in flight.
            return;
        }
        let i = (self.head + self.len) % IN_FLIGHT_MAX;
        self.ring[i] = (raw_id, now_ns, trigger_ns, command);
        self.len += 1;
        if command {
            self.consecutive_drops = 0;
        }
    }

    /// A command was dropped.
    pub fn command_dropped(&mut self) -> Dropped {
        self.consecutive_drops = self.consecutive_drops.saturating_add(1);
        if self.consecutive_drops >= DROPS_FOR_FLT_BUS {
            Dropped::Fault
        } else {
            Dropped::Counted
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    const MS: u64 = 1_000_000;
    const CMD: u32 = 0x100;
    const ST: u32 = 0x110;

    fn echo(raw_id: u32, at: u64) -> Echo {
        Echo {
            raw_id,
            mono_ns: at,
        }
    }

    #[test]
    fn one_step_in_flight_and_latency_from_the_trigger() {
        let mut g = TxGate::new(MS);
        assert!(g.free(10 * MS));
        g.queued(CMD, 10 * MS, 9 * MS + MS / 2, true);
        g.queued(ST, 10 * MS, 0, false);
        // The next step: the status page has not left, so no command may go.
        assert!(!g.free(11 * MS));
        assert_eq!(g.echo(echo(CMD, 10 * MS + 100_000)), Some(600_000));
        assert!(!g.free(11 * MS), "the status page is still in flight");
        assert_eq!(g.echo(echo(ST, 10 * MS + 200_000)), None);
        assert!(g.free(11 * MS));
        assert!(!g.pacing(), "frames that left at once teach no spacing");
    }

    #[test]
    fn a_held_back_command_teaches_the_port_spacing_and_it_decays() {
        let mut g = TxGate::new(MS);
        // Every frame takes 10 us from send to echo on this port.
        g.queued(CMD, MS - 10_000, 0, true);
        g.echo(echo(CMD, MS));
        // Queued on an idle port at 2 ms, left at 7.4 ms: a 6.4 ms port.
        g.queued(CMD, 2 * MS, 0, true);
        g.echo(echo(CMD, 7_400_000));
        assert_eq!(g.spacing_ns(), 6_400_000);
        assert!(
            !g.free(13 * MS),
            "not before the last echo plus the spacing"
        );
        assert!(g.free(13_800_000));
        // The port drains: a 1 kHz loop tries at the first step the gate
        // is free, every command leaves at once, and the spacing shrinks
        // back to 0 within 60 commands.
        let mut t = 14 * MS;
        let mut sent = 0;
        while g.pacing() {
            assert!(sent < 60, "still pacing after {sent} commands");
            if g.free(t) {
                g.queued(CMD, t, 0, true);
                g.echo(echo(CMD, t + 10_000));
                sent += 1;
            }
            t += MS;
        }
        assert_eq!(g.spacing_ns(), 0);
    }

    /// A port still at 6.4 ms and a loop that tries late every time (a busy
    /// host): the commands leave at once, and the spacing still never
    /// shrinks so far that a try on time would wait more than a period.
    #[test]
    fn late_tries_on_a_slow_port_never_bring_a_try_more_than_a_period_early() {
        let port = 6_400_000;
        let mut g = TxGate::new(MS);
        g.queued(CMD, MS, 0, true);
        g.echo(echo(CMD, MS));
        g.queued(CMD, 2 * MS, 0, true);
        g.echo(echo(CMD, MS + port));
        assert_eq!(g.spacing_ns(), port);
        let mut last = MS + port;
        for _ in 0..100 {
            // Three periods after the gate opened: the port is ready.
            let t = last + g.spacing_ns() + 3 * MS;
            assert!(g.free(t));
            g.queued(CMD, t, 0, true);
            g.echo(echo(CMD, t));
            last = t;
        }
        assert!(
            g.spacing_ns() >= port - MS,
            "spacing {} ns: a try on time would wait {} ns",
            g.spacing_ns(),
            port - g.spacing_ns()
        );
        // A try on time now waits (here 1 ms) and so is no proof the port
        // got faster: the spacing holds.
        let t = last + g.spacing_ns();
        g.queued(CMD, t, 0, true);
        g.echo(echo(CMD, last + port));
        assert!(g.spacing_ns() >= port - MS);
    }

    #[test]
    fn drops_make_a_fault_only_when_they_persist() {
        let mut g = TxGate::new(MS);
        for _ in 1..DROPS_FOR_FLT_BUS {
            assert_eq!(g.command_dropped(), Dropped::Counted);
        }
        assert_eq!(g.command_dropped(), Dropped::Fault);
        g.queued(CMD, 0, 0, true);
        assert_eq!(
            g.command_dropped(),
            Dropped::Counted,
            "a sent command resets"
        );
    }

    #[test]
    fn a_lost_echo_opens_the_gate_after_its_limit() {
        let mut g = TxGate::new(MS);
        g.queued(CMD, 5 * MS, 0, true);
        g.queued(ST, 5 * MS, 0, false);
        assert_eq!(g.expire(5 * MS + ECHO_LOST_PERIODS * MS), 0);
        assert!(!g.free(5 * MS + ECHO_LOST_PERIODS * MS));
        assert_eq!(g.expire(5 * MS + ECHO_LOST_PERIODS * MS + 1), 2);
        assert!(g.free(5 * MS + ECHO_LOST_PERIODS * MS + 1));
        // A late echo of a forgotten frame changes nothing.
        assert_eq!(g.echo(echo(CMD, 200 * MS)), None);
        assert_eq!(g.in_flight(), 0);
    }
}
