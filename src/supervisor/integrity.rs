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
//! - **Flood**: more frames than the configured cycle allows, counting every
//!   frame that does *not* continue the sender's alive-counter sequence
//!   (rejected ones too: a rejected frame still shows that somebody sends on
//!   the identifier; for a message without a counter, every frame).
//!   [`RateBucket`] is a token bucket refilled at the nominal rate times
//!   (1 + tolerance), holding a burst of frames, so the jitter of a legitimate
//!   sender and of absd's own receive thread never trips it. Frames in
//!   sequence are the sender's own, however they arrive: a bus that was live
//!   before absd started, or a receive thread that stalled, hands over a
//!   backlog at once, and that is not a flood.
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
//! is treated as lost (the caller forces its monitors into a fault). How it
//! ends depends on what the evidence was:
//!
//! - A flood or a second sender is traffic *beside* the sender's. When it
//!   stops, what remains is one sequence again, and the compromise **heals**
//!   after `heal_ns` of clean traffic: every frame accepted and in sequence
//!   (for a message without a counter: none rejected and none over the rate),
//!   at no more than the nominal rate, at least [`HEAL_MIN_FRAMES`] of them.
//!   As a DTC heals: the attack that goes on never gives that run, so it
//!   stays one compromise for as long as it lasts.
//! - A sender change has no such end: the evidence is the new sequence
//!   itself, and a lone spoofer produces clean frames. It ends only when the
//!   identifier has been silent for the message's timeout, i.e. when the
//!   sender restarted. Unless the old sequence shows up again (another
//!   counter break): then there are two senders, the compromise is an
//!   interleaved one, and it heals as one (a random flood whose first
//!   forged frame happened to fit the counter looks like a sender change
//!   for one frame). (What an attacker who stops, waits and restarts can do
//!   is the limit of any unauthenticated scheme; `protection::secoc` is the answer.)
//! - Silence for the timeout ends every compromise (the sender restarted),
//!   unless the frames that end it show the attack again: a restart
//!   explains one counter break, not more. (In frame mode a second sender
//!   on the trigger message gets every frame rejected; only idle steps run,
//!   each after a silence in loop time, and each is the same compromise.)
//!
//! Where each thing is judged: the rate per frame on the receive side (the
//! `excess` counter; `runtime::rx`, in bus time), everything else here, per
//! loop step, on the stream counters. Time is the caller's: loop time in
//! frame mode, so that lockstep runs stay deterministic, CLOCK_MONOTONIC in
//! timer mode. Allocation-free.

/// Clean frames a heal needs at least, however short `heal_ns` is: a whole
/// cycle of a 4-bit alive counter, so that a forged frame that happens to
/// fit the sequence cannot complete a run on its own.
pub const HEAL_MIN_FRAMES: u64 = 16;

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
    /// Frames that did not continue the alive-counter sequence: rejected, out
    /// of sequence, or every frame of a message without a counter.
    pub unsequenced: u64,
    /// Frames rejected (length, CRC, counter).
    pub rejected: u64,
    /// Alive-counter breaks not explained by CRC rejections or a restart.
    pub breaks: u64,
    /// Those of them that set the counter back (a repeat, or a skip of half
    /// the counter's range or more): frame loss never does.
    pub back_breaks: u64,
    /// Frames over the rate, as judged by the receive side (timer mode).
    pub excess: u64,
    /// Frames that failed authentication (SecOC). Counted for the status,
    /// never a compromise: with SecOC a forged frame is rejected on its own
    /// and the sender's authentic frames stay usable.
    pub auth_failures: u64,
    /// Frames after a silence longer than the timeout, on the receive
    /// side's clock (a sender restart).
    pub restarts: u64,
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
    /// A flood or second sender ended: clean traffic for the heal time.
    Healed,
}

/// Settings of an [`IntegrityMonitor`].
#[derive(Clone, Copy, Debug)]
pub struct IntegritySpec {
    /// The message's nominal cycle.
    pub cycle_ns: u64,
    /// Silence that ends a compromise (the message's timeout).
    pub silence_ns: u64,
    /// Also judge silence in loop time (frame mode: the trigger message's
    /// own silence shows only as idle steps). In timer mode only the
    /// receive side's `restarts` count, judged on arrival stamps, so that a
    /// late loop or receive thread never makes up a silence.
    pub loop_silence: bool,
    /// The rate tolerance (a heal run must stay within it).
    pub rate_tolerance: f64,
    /// Two breaks closer than this many frames are two senders.
    pub interleave_window_frames: u64,
    /// The message carries an alive counter (its frames can be in sequence).
    pub has_counter: bool,
    /// Clean traffic that heals a flood or second-sender compromise.
    pub heal_ns: u64,
}

/// Integrity state of one input message.
#[derive(Clone, Copy, Debug)]
pub struct IntegrityMonitor {
    spec: IntegritySpec,
    seen: StreamCounts,
    state: Option<Compromise>,
    probation: bool,
    last_frame_ns: Option<u64>,
    /// `restarts` as of the last step with frames.
    seen_restarts: u64,
    last_break_at_frame: Option<u64>,
    /// The last break set the counter back.
    last_break_back: bool,
    /// While compromised: the start of the current run of clean traffic and
    /// its frames.
    clean_since_ns: Option<u64>,
    clean_frames: u64,
    /// Compromises since start (status counter).
    pub compromises: u64,
    /// Compromises healed by clean traffic since start.
    pub heals: u64,
}

impl IntegrityMonitor {
    pub fn new(spec: IntegritySpec) -> Self {
        IntegrityMonitor {
            spec,
            seen: StreamCounts::default(),
            state: None,
            probation: false,
            last_frame_ns: None,
            seen_restarts: 0,
            last_break_at_frame: None,
            last_break_back: false,
            clean_since_ns: None,
            clean_frames: 0,
            compromises: 0,
            heals: 0,
        }
    }

    /// Takes over `old`'s history (compromise, counters seen, breaks) for a
    /// reload, keeping this monitor's settings.
    pub fn continue_from(&mut self, old: &IntegrityMonitor) {
        let spec = self.spec;
        *self = *old;
        self.spec = spec;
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
        self.clean_since_ns = None;
        self.clean_frames = 0;
        if self.state.is_some() {
            return IntegrityEvent::None;
        }
        self.state = Some(c);
        self.compromises += 1;
        IntegrityEvent::Compromised(c)
    }

    /// Ends the compromise (and any history that belonged to it).
    fn clear(&mut self) {
        self.state = None;
        self.last_break_at_frame = None;
        self.last_break_back = false;
        self.probation = false;
        self.clean_since_ns = None;
        self.clean_frames = 0;
    }

    /// While compromised by a flood or a second sender: extends or breaks the
    /// run of clean traffic with this step's `frames` (`dirty`: any of them
    /// was rejected, out of sequence, a break or over the rate), and heals
    /// once the run is long enough at no more than the nominal rate.
    fn heal_step(&mut self, frames: u64, dirty: bool, now_ns: u64) -> IntegrityEvent {
        if !matches!(
            self.state,
            Some(Compromise::Flood) | Some(Compromise::Interleaved)
        ) {
            return IntegrityEvent::None;
        }
        if dirty {
            self.clean_since_ns = None;
            self.clean_frames = 0;
            return IntegrityEvent::None;
        }
        let since = *self.clean_since_ns.get_or_insert(now_ns);
        self.clean_frames += frames;
        let elapsed = now_ns.saturating_sub(since);
        // At the nominal rate: no more frames than the cycle allows over the
        // run (with the tolerance and one cycle of phase on either end).
        let allowed =
            (1.0 + self.spec.rate_tolerance) * elapsed as f64 / self.spec.cycle_ns as f64 + 2.0;
        if self.clean_frames as f64 > allowed {
            self.clean_since_ns = Some(now_ns);
            self.clean_frames = frames;
            return IntegrityEvent::None;
        }
        if elapsed >= self.spec.heal_ns && self.clean_frames > HEAL_MIN_FRAMES {
            self.clear();
            self.heals += 1;
            return IntegrityEvent::Healed;
        }
        IntegrityEvent::None
    }

    /// Feeds this step's counters at loop time `now_ns`.
    pub fn update(&mut self, c: StreamCounts, now_ns: u64) -> IntegrityEvent {
        let d = |a: u64, b: u64| a.saturating_sub(b);
        let frames = d(c.frames, self.seen.frames);
        let unsequenced = d(c.unsequenced, self.seen.unsequenced);
        let rejected = d(c.rejected, self.seen.rejected);
        let breaks = d(c.breaks, self.seen.breaks);
        let back = d(c.back_breaks, self.seen.back_breaks);
        let excess = d(c.excess, self.seen.excess);
        self.seen = c;
        // Silence long enough for a restart: on the receive side's clock
        // (a frame after a gap), and in frame mode also in loop time before
        // this step's frames (wall time would let a pause of the lockstep
        // plant count as a restart).
        let silent = self.spec.loop_silence
            && match self.last_frame_ns {
                Some(t) => now_ns.saturating_sub(t) > self.spec.silence_ns,
                None => true,
            };
        if frames == 0 {
            if self.state.is_some() && silent && self.last_frame_ns.is_some() {
                self.clear();
                return IntegrityEvent::Cleared;
            }
            return IntegrityEvent::None;
        }
        let restarted = (silent && self.last_frame_ns.is_some()) || c.restarts > self.seen_restarts;
        self.seen_restarts = c.restarts;
        self.last_frame_ns = Some(now_ns);
        // A restart explains one break, the new sender's first frame; the
        // rest of the step is judged as any other. In frame mode a second
        // sender on the trigger message gets every frame rejected, so only
        // idle steps run, each after a silence in loop time: the breaks it
        // brings are the attack's, not a restart's.
        let (breaks, back) = if restarted {
            (breaks.saturating_sub(1), back.saturating_sub(1))
        } else {
            (breaks, back)
        };
        if restarted {
            let attack_again = excess + breaks > 0;
            if self.state.is_some() && attack_again {
                // The same compromise goes on (no clear and raise again at
                // every idle step).
            } else {
                let was = self.state.is_some();
                self.clear();
                if was {
                    return IntegrityEvent::Cleared;
                }
            }
        }
        if self.state == Some(Compromise::SenderChanged) && back > 0 {
            // The old sequence goes on beside the new one: two senders, not
            // a change of sender; that heals once one sequence is left.
            self.state = Some(Compromise::Interleaved);
        }
        if self.state.is_some() {
            let dirty =
                excess + breaks + rejected > 0 || (self.spec.has_counter && unsequenced > 0);
            return self.heal_step(frames, dirty, now_ns);
        }
        if excess + breaks == 0 {
            return IntegrityEvent::None;
        }
        // Two breaks close together are two senders when one of them set
        // the counter back: frames lost on the way only move it forward
        // (20 % random loss loses 4 in a row now and then, twice within a
        // window too), while of two interleaved sequences one always sets
        // the other back.
        let prev_near = breaks > 0
            && self
                .last_break_at_frame
                .is_some_and(|f| c.frames.saturating_sub(f) <= self.spec.interleave_window_frames);
        let close = (breaks >= 2 && back > 0) || (prev_near && (back > 0 || self.last_break_back));
        if breaks > 0 {
            self.last_break_at_frame = Some(c.frames);
            self.last_break_back = back > 0;
        }
        if excess > 0 {
            // Over the rate and two sequences in one step: a second sender
            // when most of the frames that left the sequence broke it (each
            // sender's frames break the other's counter); a flood when most
            // failed their CRC or carried no counter.
            let second = close && 2 * breaks > unsequenced;
            return self.compromise(if second {
                Compromise::Interleaved
            } else {
                Compromise::Flood
            });
        }
        if close {
            return self.compromise(Compromise::Interleaved);
        }
        self.probation = true;
        IntegrityEvent::Probation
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

    fn spec() -> IntegritySpec {
        IntegritySpec {
            cycle_ns: MS,
            silence_ns: 5 * MS,
            loop_silence: true,
            rate_tolerance: 0.5,
            interleave_window_frames: 64,
            has_counter: true,
            heal_ns: 100 * MS,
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

    /// `frames` in all, `breaks` of them counter rejections (out of sequence).
    /// `frames` in all, `breaks` of them breaks that set the counter back
    /// (what a second sender's frames do).
    fn counts(frames: u64, breaks: u64) -> StreamCounts {
        StreamCounts {
            frames,
            unsequenced: breaks,
            rejected: breaks,
            breaks,
            back_breaks: breaks,
            ..Default::default()
        }
    }

    /// `frames` in all, `junk` of them rejected for their CRC (no break).
    fn with_junk(frames: u64, junk: u64) -> StreamCounts {
        StreamCounts {
            frames,
            unsequenced: junk,
            rejected: junk,
            ..Default::default()
        }
    }

    #[test]
    fn one_break_is_probation_two_close_breaks_are_a_second_sender() {
        let mut m = IntegrityMonitor::new(spec());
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
        // Still compromised while the second sender goes on (a break every
        // other frame), for as long as it does: one compromise.
        for k in 12..400u64 {
            let ev = m.update(counts(k + 1, 2 + (k - 11) / 2), k * MS);
            assert_eq!(ev, IntegrityEvent::None, "step {k}");
            assert!(m.compromised().is_some());
        }
        assert_eq!(m.compromises, 1);
        // Silence for more than the timeout: cleared.
        let b = 2 + (399 - 11) / 2;
        assert_eq!(m.update(counts(400, b), 403 * MS), IntegrityEvent::None);
        assert_eq!(m.update(counts(400, b), 406 * MS), IntegrityEvent::Cleared);
        assert_eq!(m.compromised(), None);
    }

    /// A monitor whose message just changed sender: one break (frame 2),
    /// then a jump in the values.
    fn sender_changed() -> IntegrityMonitor {
        let mut m = IntegrityMonitor::new(spec());
        m.update(counts(1, 0), 0);
        assert_eq!(m.update(counts(2, 1), MS), IntegrityEvent::Probation);
        assert_eq!(
            m.judge_probation(false),
            IntegrityEvent::Compromised(Compromise::SenderChanged)
        );
        m
    }

    #[test]
    fn a_jump_after_a_break_is_a_sender_change_that_clean_frames_do_not_heal() {
        let mut m = sender_changed();
        // The new sender's clean, in-sequence frames at the nominal rate for
        // ten heal times: still compromised (a lone spoofer is clean).
        for k in 2..1000u64 {
            assert_eq!(m.update(counts(k + 1, 1), k * MS), IntegrityEvent::None);
        }
        assert_eq!(m.compromised(), Some(Compromise::SenderChanged));
        // A break after a silence is a restart, not a break.
        let mut m = IntegrityMonitor::new(spec());
        m.update(counts(1, 0), 0);
        assert_eq!(m.update(counts(2, 1), 20 * MS), IntegrityEvent::None);
        assert!(!m.on_probation());
    }

    #[test]
    fn a_sender_change_whose_old_sequence_goes_on_is_two_senders_and_heals() {
        let mut m = sender_changed();
        // The old sender's next frame breaks the new sequence: two senders.
        assert_eq!(m.update(counts(3, 2), 2 * MS), IntegrityEvent::None);
        assert_eq!(m.compromised(), Some(Compromise::Interleaved));
        // One sequence again from step 3: healed after the heal time, once.
        let healed =
            (3..400u64).find(|&k| m.update(counts(k + 1, 2), k * MS) != IntegrityEvent::None);
        assert_eq!(healed, Some(103));
        assert_eq!((m.compromises, m.heals), (1, 1));
        assert_eq!(m.compromised(), None);
    }

    #[test]
    fn timer_mode_takes_restarts_from_the_receive_side_not_from_a_late_loop() {
        let timer = IntegritySpec {
            loop_silence: false,
            ..spec()
        };
        let mut m = IntegrityMonitor::new(timer);
        m.update(counts(1, 0), 0);
        assert!(matches!(
            m.update(counts(3, 2), MS),
            IntegrityEvent::Compromised(Compromise::Interleaved)
        ));
        // The loop saw nothing for 20 ms (it or the receive thread ran
        // late): not a silence of the sender, still compromised.
        assert_eq!(m.update(counts(4, 2), 21 * MS), IntegrityEvent::None);
        assert!(m.compromised().is_some());
        // The receive side saw a real gap before a frame: a restart.
        let c = StreamCounts {
            restarts: 1,
            ..counts(5, 2)
        };
        assert_eq!(m.update(c, 22 * MS), IntegrityEvent::Cleared);
        assert_eq!(m.compromised(), None);
    }

    #[test]
    fn frames_over_the_rate_are_a_flood() {
        let mut m = IntegrityMonitor::new(spec());
        m.update(counts(1, 0), 0);
        assert_eq!(
            m.update(with_junk(40, 39), MS),
            IntegrityEvent::None,
            "the receive side judges the rate, not the count per step"
        );
        let c = StreamCounts {
            excess: 1,
            ..with_junk(41, 40)
        };
        assert_eq!(
            m.update(c, 2 * MS),
            IntegrityEvent::Compromised(Compromise::Flood)
        );
    }

    /// A flood on a counter message from step 1 to `until` (10 junk frames
    /// per step beside the sender's one, 8 of them over the rate), then the
    /// sender alone for `after` steps at `per_step` frames each; returns the
    /// step of each event.
    fn flood_then(until: u64, after: u64, per_step: u64) -> Vec<(u64, IntegrityEvent)> {
        let mut m = IntegrityMonitor::new(spec());
        let (mut frames, mut junk, mut excess, mut ev) = (0, 0, 0, vec![]);
        for k in 0..until + after {
            frames += if k < until { 11 } else { per_step };
            if k < until && k > 0 {
                junk += 10;
                excess += 8;
            }
            let c = StreamCounts {
                excess,
                ..with_junk(frames, junk)
            };
            let e = m.update(c, k * MS);
            if e != IntegrityEvent::None {
                ev.push((k, e));
            }
        }
        ev
    }

    #[test]
    fn a_flood_that_ends_heals_after_the_heal_time_of_clean_traffic() {
        let ev = flood_then(300, 300, 1);
        assert_eq!(ev[0], (1, IntegrityEvent::Compromised(Compromise::Flood)));
        // Clean from step 300: healed 100 ms later, once.
        assert_eq!(ev[1..], [(400, IntegrityEvent::Healed)]);
        // Going on: one compromise for the whole flood, however long.
        assert_eq!(flood_then(2000, 50, 1).len(), 1);
        // After the flood the frames come at twice the cycle, in sequence:
        // not the nominal rate of one sender, no heal.
        assert_eq!(flood_then(300, 1000, 2).len(), 1);
    }

    #[test]
    fn one_dirty_frame_restarts_the_heal_run() {
        let mut m = IntegrityMonitor::new(spec());
        m.update(counts(1, 0), 0);
        assert!(matches!(
            m.update(counts(3, 2), MS),
            IntegrityEvent::Compromised(Compromise::Interleaved)
        ));
        let mut healed = None;
        let mut breaks = 2;
        for k in 2..400u64 {
            if k == 60 {
                breaks += 1; // the second sender once more
            }
            if m.update(counts(k + 2, breaks), k * MS) == IntegrityEvent::Healed {
                healed = Some(k);
                break;
            }
        }
        assert_eq!(
            healed,
            Some(161),
            "100 ms after the first clean step after the last break (60)"
        );
        assert_eq!(m.heals, 1);
        assert_eq!(m.compromised(), None);
    }

    /// Frame mode, a second sender on the trigger message: every frame is
    /// rejected for its counter, so only idle steps run, 20 ms apart, each
    /// after a silence longer than the timeout, each with the frames since
    /// the last over the rate.
    #[test]
    fn a_second_sender_seen_only_at_idle_steps_is_one_second_sender() {
        let mut m = IntegrityMonitor::new(spec());
        for k in 0..10u64 {
            m.update(counts(k + 1, 0), k * MS);
        }
        let mut c = counts(10, 0);
        let mut events = vec![];
        for idle in 1..=10u64 {
            // 40 frames since the last step, every one a break, 20 over the rate.
            c.frames += 40;
            c.unsequenced += 40;
            c.rejected += 40;
            c.breaks += 40;
            c.back_breaks += 20;
            c.excess += 20;
            events.push(m.update(c, (10 + 20 * idle) * MS));
        }
        assert_eq!(
            events[0],
            IntegrityEvent::Compromised(Compromise::Interleaved)
        );
        assert!(
            events[1..].iter().all(|e| *e == IntegrityEvent::None),
            "{events:?}"
        );
        assert_eq!(m.compromises, 1);
        // The same with a flood of CRC failures: a flood.
        let mut m = IntegrityMonitor::new(spec());
        for k in 0..10u64 {
            m.update(counts(k + 1, 0), k * MS);
        }
        let mut c = counts(10, 0);
        c.frames += 40;
        c.unsequenced += 40;
        c.rejected += 40;
        c.breaks += 3;
        c.back_breaks += 2;
        c.excess += 20;
        assert_eq!(
            m.update(c, 30 * MS),
            IntegrityEvent::Compromised(Compromise::Flood)
        );
        // A restart with one break, then silence and a clean restart: cleared.
        let mut m = IntegrityMonitor::new(spec());
        m.update(counts(1, 0), 0);
        assert_eq!(m.update(counts(2, 1), 20 * MS), IntegrityEvent::None);
        assert_eq!(m.compromised(), None);
    }

    /// 20 % random frame loss: now and then 4 frames or more lost in a row,
    /// which breaks the counter forward (not back), twice within the window.
    /// Each is probation on its own, never two senders; a break that sets
    /// the counter back within the window still is.
    #[test]
    fn breaks_forward_close_together_are_frame_loss_not_a_second_sender() {
        let mut m = IntegrityMonitor::new(spec());
        let lost = |frames, breaks| StreamCounts {
            back_breaks: 0,
            ..counts(frames, breaks)
        };
        m.update(counts(1, 0), 0);
        assert_eq!(m.update(lost(2, 1), MS), IntegrityEvent::Probation);
        assert_eq!(m.judge_probation(true), IntegrityEvent::None);
        for k in 3..20u64 {
            assert_eq!(m.update(lost(k, 1), (k - 1) * MS), IntegrityEvent::None);
        }
        assert_eq!(m.update(lost(20, 2), 19 * MS), IntegrityEvent::Probation);
        assert_eq!(m.judge_probation(true), IntegrityEvent::None);
        assert_eq!(m.compromised(), None);
        // A third break, 10 frames on, that sets the counter back: two senders.
        let back = StreamCounts {
            back_breaks: 1,
            ..lost(30, 3)
        };
        assert_eq!(
            m.update(back, 20 * MS),
            IntegrityEvent::Compromised(Compromise::Interleaved)
        );
    }
}
