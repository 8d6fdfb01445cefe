//! Loop timing and real-time set-up of the control thread.
//!
//! The timer uses absolute deadlines (clock_nanosleep with TIMER_ABSTIME on
//! CLOCK_MONOTONIC), so a late wake-up never shifts later periods. A wake-up
//! more than one period late skips the missed deadlines (counted as overruns)
//! instead of running them back to back: a burst of stale steps would send a
//! burst of commands computed from the same inputs.

use crate::can_io::monotonic_ns;

/// Absolute-deadline periodic timer.
pub struct PeriodicTimer {
    period_ns: u64,
    next_ns: u64,
}

/// One wake-up of the timer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tick {
    /// The deadline this step belongs to.
    pub deadline_ns: u64,
    /// How late the thread woke after the deadline it slept for (ns); can
    /// exceed the period, in which case `missed` deadlines were skipped.
    pub lateness_ns: u64,
    /// Deadlines skipped before this one.
    pub missed: u64,
}

fn to_timespec(ns: u64) -> libc::timespec {
    libc::timespec {
        tv_sec: (ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (ns % 1_000_000_000) as _,
    }
}

impl PeriodicTimer {
    /// A timer whose first deadline is one period from now.
    pub fn new(period_ns: u64) -> Self {
        PeriodicTimer {
            period_ns,
            next_ns: monotonic_ns() + period_ns,
        }
    }

    /// Sleeps until the next deadline; see [`Tick`].
    pub fn wait(&mut self) -> Tick {
        let ts = to_timespec(self.next_ns);
        loop {
            // SAFETY: plain syscall with a valid timespec; the remainder is unused with TIMER_ABSTIME.
            let r = unsafe {
                libc::clock_nanosleep(
                    libc::CLOCK_MONOTONIC,
                    libc::TIMER_ABSTIME,
                    &ts,
                    std::ptr::null_mut(),
                )
            };
            if r != libc::EINTR {
                break;
            }
        }
        let now = monotonic_ns();
        self.advance(now)
    }

    /// The bookkeeping of `wait` for a wake-up at `now` (separate for tests).
    pub fn advance(&mut self, now: u64) -> Tick {
        let deadline = self.next_ns;
        let late = now.saturating_sub(deadline);
        let missed = late / self.period_ns;
        let deadline_ns = deadline + missed * self.period_ns;
        self.next_ns = deadline_ns + self.period_ns;
        Tick {
            deadline_ns,
            lateness_ns: late,
            missed,
        }
    }
}

/// Real-time options for the control thread.
#[derive(Clone, Debug, Default)]
pub struct RealtimeOptions {
    pub sched_fifo_priority: Option<u8>,
    pub cpu_affinity: Option<Vec<usize>>,
    pub mlockall: bool,
}

/// One malloc arena for the whole process instead of glibc's one per thread
/// (up to 8 per core), each of which reserves 64 MiB of address space.
///
/// mlockall(MCL_CURRENT) fails with ENOMEM when the mapped size (VmSize, not
/// what is resident) exceeds RLIMIT_MEMLOCK, and MCL_FUTURE holds every later
/// mapping to the same limit. With an arena per thread absd mapped about
/// 206 MiB and could never lock itself under the unit's LimitMEMLOCK=64M;
/// with one it maps a few tens of MiB (the figure is logged after the
/// real-time set-up). The loop never allocates, so the shared arena's lock
/// is never taken on the 1 kHz path. Call before any thread is spawned.
pub fn limit_malloc_arenas() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets an allocator parameter.
    unsafe {
        libc::mallopt(libc::M_ARENA_MAX, 1);
    }
}

/// Mapped size (VmSize) and RLIMIT_MEMLOCK in KiB, to explain a failed mlockall.
fn memlock_figures() -> String {
    let vm = std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("VmSize:"))
                .and_then(|v| v.split_whitespace().next()?.parse::<u64>().ok())
        });
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes into the struct we own.
    let ok = unsafe { libc::getrlimit(libc::RLIMIT_MEMLOCK, &mut lim) } == 0;
    match (vm, ok) {
        (Some(vm), true) if lim.rlim_cur != libc::RLIM_INFINITY => format!(
            " (mapped {vm} KiB, RLIMIT_MEMLOCK {} KiB: raise LimitMEMLOCK= in the unit)",
            lim.rlim_cur / 1024
        ),
        (Some(vm), _) => format!(" (mapped {vm} KiB)"),
        _ => String::new(),
    }
}

/// Applies the options to the calling thread; returns what failed (empty = all ok).
pub fn apply_realtime(o: &RealtimeOptions) -> Vec<String> {
    let mut failed = vec![];
    if o.mlockall {
        // SAFETY: plain syscall.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
            let e = std::io::Error::last_os_error();
            failed.push(format!("mlockall: {e}{}", memlock_figures()));
        }
    }
    if let Some(cpus) = &o.cpu_affinity {
        // SAFETY: cpu_set_t is plain data; CPU_SET bounds were checked by config validation.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            for &c in cpus {
                libc::CPU_SET(c, &mut set);
            }
            if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
                let e = std::io::Error::last_os_error();
                let hint = if e.raw_os_error() == Some(libc::EPERM) {
                    " (the unit must allow sched_setaffinity: see the realtime drop-in in the README)"
                } else {
                    ""
                };
                failed.push(format!("cpu affinity {cpus:?}: {e}{hint}"));
            }
        }
    }
    if let Some(p) = o.sched_fifo_priority {
        let param = libc::sched_param {
            sched_priority: p as i32,
        };
        // SAFETY: pthread_self is always valid; param lives across the call.
        let r =
            unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
        if r != 0 {
            let hint = if r == libc::EPERM {
                " (the unit must allow it: LimitRTPRIO= at least the priority, RestrictRealtime=no and sched_setscheduler: see the realtime drop-in in the README)"
            } else {
                ""
            };
            failed.push(format!(
                "SCHED_FIFO priority {p}: {}{hint}",
                std::io::Error::from_raw_os_error(r)
            ));
        }
    }
    failed
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn late_wakeups_skip_missed_deadlines() {
        let mut t = PeriodicTimer {
            period_ns: 1000,
            next_ns: 10_000,
        };
        assert_eq!(
            t.advance(10_050),
            Tick {
                deadline_ns: 10_000,
                lateness_ns: 50,
                missed: 0
            }
        );
        // Next deadline 11_000; wake at 13_400: deadlines 11_000 and 12_000 are missed,
        // this step is the 13_000 one; the wake-up was 2400 ns after the 11_000 deadline.
        assert_eq!(
            t.advance(13_400),
            Tick {
                deadline_ns: 13_000,
                lateness_ns: 2400,
                missed: 2
            }
        );
        assert_eq!(t.next_ns, 14_000);
        // Early (spurious) wake-up: no lateness, no skip.
        assert_eq!(
            t.advance(13_990),
            Tick {
                deadline_ns: 14_000,
                lateness_ns: 0,
                missed: 0
            }
        );
    }

    #[test]
    fn timer_keeps_absolute_schedule() {
        let mut t = PeriodicTimer::new(1_000_000);
        let first = t.wait();
        let mut last = first;
        for _ in 0..20 {
            last = t.wait();
        }
        // Deadlines lie on the grid no matter how late the wake-ups were.
        assert_eq!((last.deadline_ns - first.deadline_ns) % 1_000_000, 0);
        assert!(last.deadline_ns - first.deadline_ns >= 20_000_000);
    }
}
