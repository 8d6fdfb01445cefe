//! The hand-over of decoded inputs from the receive thread to the control loop.
//!
//! One slot per input message, each a seqlock over atomics: the receive thread
//! is the only writer, the loop only reads. Why not a mutex: the loop may run
//! SCHED_FIFO while the receive thread does not; a mutex held by a preempted
//! receiver would stall the loop (priority inversion). Why not a channel: the
//! loop wants the latest value, not a queue it has to drain. The reader retries
//! a torn read a bounded number of times and otherwise reports "no new sample"
//! for this step, so it can never spin behind a preempted writer.
//!
//! All fields are atomics (values as f64 bit patterns), so a torn read is
//! detected by the sequence number and is never undefined behaviour.
//!
//! Beside the values each slot carries monotonic stream counters (frames,
//! frames out of the alive-counter sequence, rejections, counter breaks,
//! frames over the rate, authentication failures) outside the seqlock: each is written by the receive thread only
//! and read on its own; the integrity monitor works on their differences, so
//! a counter read one frame early or late shifts a verdict by one frame and
//! never corrupts it.

use crate::plan::{MAX_SLOTS, MAX_VALUES};
use crate::supervisor::integrity::StreamCounts;
use std::sync::atomic::{fence, AtomicU64, Ordering};

/// One input message's latest decoded values.
pub struct Slot {
    seq: AtomicU64,
    samples: AtomicU64,
    stamp_ns: AtomicU64,
    values: [AtomicU64; MAX_VALUES],
    /// Stream counters (receive thread only).
    pub frames: AtomicU64,
    /// Frames that did not continue the alive-counter sequence (all frames
    /// of a message without a counter): what a flood is judged on.
    pub unsequenced: AtomicU64,
    pub rejected: AtomicU64,
    pub breaks: AtomicU64,
    /// Breaks that set the counter back (a repeat, or a skip of half the
    /// counter's range or more): never frame loss.
    pub back_breaks: AtomicU64,
    pub excess: AtomicU64,
    pub auth_failures: AtomicU64,
    /// Frames that came after a silence longer than the message's timeout
    /// (a sender restart), judged on the receive side's clock.
    pub restarts: AtomicU64,
}

/// What the loop reads from a slot.
#[derive(Clone, Copy, Debug, Default)]
pub struct SlotRead {
    /// Number of samples published so far (0: none yet).
    pub samples: u64,
    /// Receive time (CLOCK_MONOTONIC ns) of the latest sample.
    pub stamp_ns: u64,
    /// The values of the latest sample (NaN = rejected signal).
    pub values: [f64; MAX_VALUES],
}

impl Default for Slot {
    fn default() -> Self {
        Slot {
            seq: AtomicU64::new(0),
            samples: AtomicU64::new(0),
            stamp_ns: AtomicU64::new(0),
            values: std::array::from_fn(|_| AtomicU64::new(f64::NAN.to_bits())),
            frames: AtomicU64::new(0),
            unsequenced: AtomicU64::new(0),
            rejected: AtomicU64::new(0),
            breaks: AtomicU64::new(0),
            back_breaks: AtomicU64::new(0),
            excess: AtomicU64::new(0),
            auth_failures: AtomicU64::new(0),
            restarts: AtomicU64::new(0),
        }
    }
}

impl Slot {
    /// Publishes a new sample. Only one thread may call this.
    pub fn publish(&self, values: &[f64], stamp_ns: u64) {
        let s = self.seq.load(Ordering::Relaxed);
        self.seq.store(s + 1, Ordering::Relaxed);
        fence(Ordering::Release);
        for (a, v) in self.values.iter().zip(values) {
            a.store(v.to_bits(), Ordering::Relaxed);
        }
        self.stamp_ns.store(stamp_ns, Ordering::Relaxed);
        let n = self.samples.load(Ordering::Relaxed);
        self.samples.store(n + 1, Ordering::Relaxed);
        self.seq.store(s + 2, Ordering::Release);
    }

    /// Reads a consistent copy, or `None` after `tries` torn reads.
    pub fn read(&self, tries: u32) -> Option<SlotRead> {
        for _ in 0..tries {
            let s1 = self.seq.load(Ordering::Acquire);
            if s1 & 1 == 1 {
                std::hint::spin_loop();
                continue;
            }
            let mut out = SlotRead {
                samples: self.samples.load(Ordering::Relaxed),
                stamp_ns: self.stamp_ns.load(Ordering::Relaxed),
                ..Default::default()
            };
            for (o, a) in out.values.iter_mut().zip(&self.values) {
                *o = f64::from_bits(a.load(Ordering::Relaxed));
            }
            fence(Ordering::Acquire);
            if self.seq.load(Ordering::Relaxed) == s1 {
                return Some(out);
            }
        }
        None
    }

    /// Receive time of the latest sample (may be torn against the values; for telemetry only).
    pub fn stamp(&self) -> u64 {
        self.stamp_ns.load(Ordering::Acquire)
    }

    /// Counts one more on a stream counter (receive thread only: a plain
    /// load and store, no read-modify-write needed).
    pub fn bump(c: &AtomicU64) {
        c.store(c.load(Ordering::Relaxed) + 1, Ordering::Release);
    }

    /// The stream counters as the integrity monitor takes them.
    pub fn stream(&self) -> StreamCounts {
        let l = |c: &AtomicU64| c.load(Ordering::Acquire);
        StreamCounts {
            frames: l(&self.frames),
            unsequenced: l(&self.unsequenced),
            rejected: l(&self.rejected),
            breaks: l(&self.breaks),
            back_breaks: l(&self.back_breaks),
            excess: l(&self.excess),
            auth_failures: l(&self.auth_failures),
            restarts: l(&self.restarts),
        }
    }

    /// Frames rejected so far.
    pub fn rejected(&self) -> u64 {
        self.rejected.load(Ordering::Acquire)
    }

    /// Samples published so far (a cheap check for "anything new?").
    pub fn samples(&self) -> u64 {
        self.samples.load(Ordering::Acquire)
    }
}

/// All slots, shared between the receive thread and the loop.
pub struct Snapshot {
    pub slots: [Slot; MAX_SLOTS],
    /// The receive side's horizon: the arrival stamp of the newest frame it
    /// has read and published (any identifier). Every frame that arrived
    /// before it is in the slots.
    horizon_ns: AtomicU64,
}

impl Default for Snapshot {
    fn default() -> Self {
        Snapshot {
            slots: std::array::from_fn(|_| Slot::default()),
            horizon_ns: AtomicU64::new(0),
        }
    }
}

impl Snapshot {
    /// Moves the horizon on to `t_ns` (never back); after the frame's
    /// sample is published, so that a reader that sees the horizon sees the
    /// sample.
    pub fn advance_horizon(&self, t_ns: u64) {
        self.horizon_ns.fetch_max(t_ns, Ordering::Release);
    }

    /// The horizon; read it before the slots (see [`Snapshot::advance_horizon`]).
    pub fn horizon(&self) -> u64 {
        self.horizon_ns.load(Ordering::Acquire)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn reader_never_sees_a_mixed_sample() {
        // The writer publishes samples whose values are all equal; a torn read
        // would show two different values in one copy.
        let snap = Arc::new(Snapshot::default());
        let w = snap.clone();
        let writer = std::thread::spawn(move || {
            for i in 1..=200_000u64 {
                w.slots[0].publish(&[i as f64; MAX_VALUES], i);
            }
        });
        let mut last = 0.0;
        let mut reads = 0;
        while !writer.is_finished() || reads == 0 {
            if let Some(r) = snap.slots[0].read(8) {
                if r.samples > 0 {
                    assert!(
                        r.values.iter().all(|&v| v == r.values[0]),
                        "torn: {:?}",
                        r.values
                    );
                    assert!(r.values[0] >= last, "went backwards");
                    assert_eq!(r.values[0] as u64, r.samples, "count matches values");
                    assert_eq!(r.stamp_ns, r.samples, "stamp matches values");
                    last = r.values[0];
                }
                reads += 1;
            }
        }
        writer.join().unwrap();
        assert_eq!(snap.slots[0].read(8).unwrap().samples, 200_000);
    }
}
