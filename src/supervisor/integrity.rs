//! Message integrity beyond the CRC: is the frame stream of one input message
//! what a single, well-behaved sender produces?
//!
//! A CRC-8 and a 4-bit alive counter catch accidental corruption; they do not
//! catch a second transmitter on the same identifier. Random payloads pass the
//! pair about once in 4096 frames, a counter-only message (WHEEL_SPEEDS) once
//! in 16, so a flood gets forged values through at a steady rate; and a second
//! sender that starts its own counter sequence takes over after one rejection.
//! What such traffic looks like, and what this module watches for:
//!
//! - **Flood**: more frames (accepted or rejected: a rejected frame still shows
//!   that somebody sends on the identifier) than the configured cycle allows.
//!   [`RateBucket`] is a token bucket refilled at the nominal rate times
//!   (1 + tolerance), holding a burst of frames, so the jitter of a legitimate
//!   sender and of absd's own receive thread never trips it.
//! - **Interleaved sender**: alive-counter breaks (a repeated or skipped value
//!   that CRC rejections do not explain) close together. One break is a lost
//!   or repeated frame; two within `interleave_window_frames` frames are two
//!   sequences.
//! - **Sender change**: a single break after which the values jump (the first
//!   frame after the break fails the plausibility checks against the last
//!   trusted one). The caller decides the plausibility; the monitor holds the
//!   message on probation until it does.
//!
//! Any of these marks the message *compromised*: every input decoded from it
//! is treated as lost (the caller forces its monitors into a fault) and stays
//! so until the identifier has been silent for the message's timeout, i.e.
//! until the sender restarted. Why not recover after N clean frames like a
//! sensor fault: a lone spoofer produces clean frames; waiting for silence
//! means the spoofer has to stop to be trusted again. (What an attacker who
//! stops, waits and restarts can do is the limit of any unauthenticated
//! scheme; `e2e::secoc` is the answer to that.)
//!
//! Time is the caller's: loop time (steps x period) in frame mode, so that
//! lockstep runs stay deterministic, CLOCK_MONOTONIC receive stamps in timer
//! mode. Allocation-free.

/// Why an input message is no longer trusted.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Compromise {
    /// More frames than the cycle allows.
    Flood,
    /// Two alive-counter sequences interleaved.
    Interleaved,
    /// A counter break followed by a jump in the values.
    SenderChanged,
}

impl std::fmt::Display for Compromise {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Compromise::Flood => "more frames than its cycle allows (flood)",
            Compromise::Interleaved => "two interleaved alive-counter sequences (second sender)",
            Compromise::SenderChanged => "alive-counter break followed by a jump (sender changed)",
        })
    }
}

/// Token bucket over frame arrivals.
#[derive(Clone, Copy, Debug)]
pub struct RateBucket {
    tokens_per_ns: f64,
    capacity: f64,
    tokens: f64,
    last_ns: Option<u64>,
}

impl RateBucket {
    /// Allows `(1 + tolerance)` frames per `cycle_ns` on average and bursts of
    /// `burst_frames` (at least 2).
    pub fn new(cycle_ns: u64, tolerance: f64, burst_frames: f64) -> Self {
        let capacity = burst_frames.max(2.0);
        RateBucket {
            tokens_per_ns: (1.0 + tolerance.max(0.0)) / cycle_ns.max(1) as f64,
            capacity,
            tokens: capacity,
            last_ns: None,
        }
    }

    /// `n` frames seen at `t_ns`; returns how many of them exceed the rate.
    /// Time going backwards counts as no time passed.
    pub fn admit(&mut self, t_ns: u64, n: u64) -> u64 {
        if let Some(last) = self.last_ns {
            let dt = t_ns.saturating_sub(last) as f64;
            self.tokens = (self.tokens + dt * self.tokens_per_ns).min(self.capacity);
        }
        self.last_ns = Some(self.last_ns.map_or(t_ns, |l| l.max(t_ns)));
        let n = n as f64;
        if n <= self.tokens {
            self.tokens -= n;
            0
        } else {
            let excess = (n - self.tokens.max(0.0)).ceil() as u64;
            self.tokens = 0.0;
            excess
        }
    }

    /// Forgets the history (full bucket).
    pub fn reset(&mut self) {
        self.tokens = self.capacity;
        self.last_ns = None;
    }
}

/// Monotonic counters of one input message as the receive side publishes them.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StreamCounts {
    /// Frames received on the identifier (any verdict).
    pub frames: u64,
    /// Alive-counter breaks not explained by CRC rejections or a restart.
    pub breaks: u64,
    /// Frames over the rate, as judged by the receive side (timer mode).
    pub excess: u64,
    /// Frames that failed authentication (SecOC). Counted for the status,
    /// never a compromise: with SecOC a forged frame is rejected on its own
    /// and the sender's authentic frames stay usable.
    pub auth_failures: u64,
}

/// What changed in one step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IntegrityEvent {
    None,
    /// The message is compromised from this step on.
    Compromised(Compromise),
    /// One counter break: the next sample decides (see [`IntegrityMonitor::judge_probation`]).
    Probation,
    /// The identifier fell silent for the timeout: no longer compromised.
    Cleared,
}

/// Settings of an [`IntegrityMonitor`].
#[derive(Clone, Copy, Debug)]
pub struct IntegritySpec {
    /// The message's nominal cycle.
    pub cycle_ns: u64,
    /// Silence that ends a compromise (the message's timeout).
    pub silence_ns: u64,
    /// Judge the rate here (frame mode) rather than on the receive side.
    pub local_rate: bool,
    pub rate_tolerance: f64,
    pub burst_frames: f64,
    /// Two breaks closer than this many frames are two senders.
    pub interleave_window_frames: u64,
}

/// Integrity state of one input message.
#[derive(Clone, Copy, Debug)]
pub struct IntegrityMonitor {
    spec: IntegritySpec,
    bucket: RateBucket,
    seen: StreamCounts,
    state: Option<Compromise>,
    probation: bool,
    last_frame_ns: Option<u64>,
    last_break_at_frame: Option<u64>,
    /// Compromises since start (status counter).
    pub compromises: u64,
}

impl IntegrityMonitor {
    pub fn new(spec: IntegritySpec) -> Self {
        IntegrityMonitor {
            bucket: RateBucket::new(spec.cycle_ns, spec.rate_tolerance, spec.burst_frames),
            spec,
            seen: StreamCounts::default(),
            state: None,
            probation: false,
            last_frame_ns: None,
            last_break_at_frame: None,
            compromises: 0,
        }
    }

    /// Takes over `old`'s history (compromise, counters seen, breaks) for a
    /// reload, keeping this monitor's settings; the rate bucket starts full
    /// under the new settings.
    pub fn continue_from(&mut self, old: &IntegrityMonitor) {
        let (spec, bucket) = (self.spec, self.bucket);
        *self = *old;
        self.spec = spec;
        self.bucket = bucket;
    }

    /// The current compromise, if any.
    pub fn compromised(&self) -> Option<Compromise> {
        self.state
    }

    /// True while a single break waits for the next sample's verdict.
    pub fn on_probation(&self) -> bool {
        self.probation
    }

    fn compromise(&mut self, c: Compromise) -> IntegrityEvent {
        self.probation = false;
        if self.state.is_some() {
            return IntegrityEvent::None;
        }
        self.state = Some(c);
        self.compromises += 1;
        IntegrityEvent::Compromised(c)
    }

    /// Feeds this step's counters at loop time `now_ns`.
    pub fn update(&mut self, c: StreamCounts, now_ns: u64) -> IntegrityEvent {
        let d = |a: u64, b: u64| a.saturating_sub(b);
        let frames = d(c.frames, self.seen.frames);
        let breaks = d(c.breaks, self.seen.breaks);
        let excess = d(c.excess, self.seen.excess);
        self.seen = c;
        // Silence long enough for a restart, judged in loop time before this
        // step's frames (wall time would let a pause of the lockstep plant
        // count as a restart).
        let silent = match self.last_frame_ns {
            Some(t) => now_ns.saturating_sub(t) > self.spec.silence_ns,
            None => true,
        };
        if frames == 0 {
            if self.state.is_some() && silent && self.last_frame_ns.is_some() {
                self.state = None;
                self.bucket.reset();
                self.last_break_at_frame = None;
                return IntegrityEvent::Cleared;
            }
            return IntegrityEvent::None;
        }
        let restarted = silent && self.last_frame_ns.is_some();
        self.last_frame_ns = Some(now_ns);
        if restarted {
            self.bucket.reset();
            self.last_break_at_frame = None;
            self.probation = false;
            if self.state.is_some() {
                self.state = None;
                return IntegrityEvent::Cleared;
            }
        }
        let local_excess = if self.spec.local_rate {
            self.bucket.admit(now_ns, frames)
        } else {
            0
        };
        if excess + local_excess > 0 {
            return self.compromise(Compromise::Flood);
        }
        // Breaks of a restart are the new sender's first frames, not a break.
        let breaks = if restarted { 0 } else { breaks };
        if breaks > 0 {
            let close = breaks >= 2
                || self.last_break_at_frame.is_some_and(|f| {
                    c.frames.saturating_sub(f) <= self.spec.interleave_window_frames
                });
            self.last_break_at_frame = Some(c.frames);
            if close {
                return self.compromise(Compromise::Interleaved);
            }
            if self.state.is_none() {
                self.probation = true;
                return IntegrityEvent::Probation;
            }
        }
        IntegrityEvent::None
    }

    /// The verdict on the first sample after a single break: `plausible` is
    /// whether every input of the message passed its checks against the last
    /// trusted values.
    pub fn judge_probation(&mut self, plausible: bool) -> IntegrityEvent {
        if !self.probation {
            return IntegrityEvent::None;
        }
        self.probation = false;
        if plausible {
            IntegrityEvent::None
        } else {
            self.compromise(Compromise::SenderChanged)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    const MS: u64 = 1_000_000;

    fn spec(local_rate: bool) -> IntegritySpec {
        IntegritySpec {
            cycle_ns: MS,
            silence_ns: 5 * MS,
            local_rate,
            rate_tolerance: 0.5,
            burst_frames: 5.0,
            interleave_window_frames: 64,
        }
    }

    #[test]
    fn bucket_allows_the_cycle_with_jitter_and_catches_a_doubled_rate() {
        let mut b = RateBucket::new(MS, 0.5, 5.0);
        // 10 000 frames at the nominal rate, each up to 0.9 ms early or late.
        let mut excess = 0;
        for k in 0..10_000u64 {
            let jitter = (k * 7919 % 1800) as i64 - 900;
            excess += b.admit((k as i64 * MS as i64 + jitter * 1000).max(0) as u64, 1);
        }
        assert_eq!(excess, 0);
        // Doubled rate: every 0.5 ms. The bucket (5 frames) is gone within ~10 ms.
        let mut b = RateBucket::new(MS, 0.5, 5.0);
        let first = (0..100u64).find(|k| b.admit(k * MS / 2, 1) > 0);
        assert!(matches!(first, Some(k) if k <= 20), "{first:?}");
    }

    #[test]
    fn bucket_counts_a_batch_and_tolerates_time_going_backwards() {
        let mut b = RateBucket::new(10 * MS, 0.5, 4.0);
        assert_eq!(b.admit(0, 4), 0);
        assert_eq!(b.admit(0, 3), 3, "no time passed: all three over");
        assert_eq!(b.admit(100 * MS, 1), 0, "refilled to the cap, not beyond");
        assert_eq!(b.admit(50 * MS, 1), 0, "backwards: no refill, no panic");
        assert_eq!(b.admit(50 * MS, 10), 8);
    }

    fn counts(frames: u64, breaks: u64) -> StreamCounts {
        StreamCounts {
            frames,
            breaks,
            ..Default::default()
        }
    }

    #[test]
    fn one_break_is_probation_two_close_breaks_are_a_second_sender() {
        let mut m = IntegrityMonitor::new(spec(true));
        for k in 0..10 {
            assert_eq!(m.update(counts(k + 1, 0), k * MS), IntegrityEvent::None);
        }
        assert_eq!(m.update(counts(11, 1), 10 * MS), IntegrityEvent::Probation);
        assert_eq!(m.judge_probation(true), IntegrityEvent::None);
        assert_eq!(m.compromised(), None);
        assert_eq!(
            m.update(counts(12, 2), 11 * MS),
            IntegrityEvent::Compromised(Compromise::Interleaved)
        );
        assert_eq!(m.compromises, 1);
        // Still compromised while frames keep coming, however clean.
        for k in 12..100 {
            assert_eq!(m.update(counts(k + 1, 2), k * MS), IntegrityEvent::None);
            assert!(m.compromised().is_some());
        }
        // Silence for more than the timeout: cleared.
        assert_eq!(m.update(counts(100, 2), 103 * MS), IntegrityEvent::None);
        assert_eq!(m.update(counts(100, 2), 106 * MS), IntegrityEvent::Cleared);
        assert_eq!(m.compromised(), None);
    }

    #[test]
    fn a_jump_after_a_break_is_a_sender_change() {
        let mut m = IntegrityMonitor::new(spec(true));
        m.update(counts(1, 0), 0);
        assert_eq!(m.update(counts(2, 1), MS), IntegrityEvent::Probation);
        assert_eq!(
            m.judge_probation(false),
            IntegrityEvent::Compromised(Compromise::SenderChanged)
        );
        // A break after a silence is a restart, not a break.
        let mut m = IntegrityMonitor::new(spec(true));
        m.update(counts(1, 0), 0);
        assert_eq!(m.update(counts(2, 1), 20 * MS), IntegrityEvent::None);
        assert!(!m.on_probation());
    }

    #[test]
    fn flood_in_loop_time_and_from_the_receive_side() {
        let mut m = IntegrityMonitor::new(spec(true));
        m.update(counts(1, 0), 0);
        assert_eq!(
            m.update(counts(40, 0), MS),
            IntegrityEvent::Compromised(Compromise::Flood)
        );
        let mut m = IntegrityMonitor::new(spec(false));
        m.update(counts(1, 0), 0);
        assert_eq!(
            m.update(counts(40, 0), MS),
            IntegrityEvent::None,
            "rx judges"
        );
        let c = StreamCounts {
            frames: 41,
            excess: 1,
            ..Default::default()
        };
        assert_eq!(
            m.update(c, 2 * MS),
            IntegrityEvent::Compromised(Compromise::Flood)
        );
    }
}
