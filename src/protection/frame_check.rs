//! The verdict on one received frame's protection fields: its CRC or vehicle
//! checksum, then its alive counter against the sequence so far. One rule, one
//! function ([`FrameCheck::check`]), called by the daemon's receive side
//! (`runtime::rx`, per input message) and by `absd decode --integrity` (per
//! identifier of a capture), so that what decode reports is what the daemon
//! would have done with the frame.
//!
//! The counter rule: a counter exactly one on (modulo the field's width)
//! continues the sequence; a repeated counter, or a skip of more values than
//! the frames lost account for, breaks it and rejects the frame. A frame
//! rejected for its checksum is taken to have used its counter value, and up
//! to [`MAX_LOST_FRAMES`] frames in a row may have been lost on the way (a busy
//! gateway): after k checksum failures a jump of k + 1 to k + 1 + 3 is in
//! order, so a burst of corrupted frames is k failures, not k + 1, and 1 %
//! to 20 % frame loss is not a second sender. The frame after such a gap is
//! accepted but not *in sequence* (the rate check of `runtime::rx` charges
//! it). A frame that fails its checksum never
//! moves the remembered counter (its counter field is as untrustworthy as the
//! rest of it); a counter rejection does (the next frame is judged against it).
//!
//! Allocation-free and `Copy`: the receive side runs it on the 1 kHz path.

use super::{verify, E2eError};
use crate::dbc::E2eSpec;

/// What a received alive counter says about the frames since the last one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AliveVerdict {
    /// First counter seen (after `new` or `reset`).
    First,
    /// Exactly one more than the last.
    Ok,
    /// Same as the last: a stale or repeated frame.
    Repeated,
    /// This many counter values were skipped (frames lost or a sender reset).
    Skipped(u64),
}

/// Tracks one sender's alive counter (4 bits, mod 16, unless told otherwise).
#[derive(Clone, Copy, Debug)]
pub struct AliveCheck {
    last: Option<u64>,
    /// Counter values 0..=mask, wrapping to 0 (mask = 2^bits - 1).
    mask: u64,
}

impl Default for AliveCheck {
    fn default() -> Self {
        Self::new()
    }
}

impl AliveCheck {
    /// A checker for a 4-bit counter (mod 16).
    pub fn new() -> Self {
        Self::for_bits(4)
    }

    /// A checker for a counter field of `bits` bits (mod 2^bits, 1..=64).
    pub fn for_bits(bits: u8) -> Self {
        let bits = bits.clamp(1, 64) as u32;
        AliveCheck {
            last: None,
            mask: u64::MAX >> (64 - bits),
        }
    }

    /// Classifies `counter` against the previous one and remembers it.
    pub fn check(&mut self, counter: u64) -> AliveVerdict {
        let counter = counter & self.mask;
        let verdict = match self.last {
            None => AliveVerdict::First,
            Some(last) => match counter.wrapping_sub(last) & self.mask {
                0 => AliveVerdict::Repeated,
                1 => AliveVerdict::Ok,
                n => AliveVerdict::Skipped(n - 1),
            },
        };
        self.last = Some(counter);
        verdict
    }

    /// Forgets the last counter (next check is `First`).
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// Whether a counter that skipped `skipped` values went forward (frames
    /// lost on the way) rather than back (a repeat, or another sender's
    /// sequence behind this one): less than half the counter's range.
    pub fn ahead(&self, skipped: u64) -> bool {
        skipped < self.mask / 2
    }

    /// How many frames in a row may be lost in transit and the next one
    /// still continue the sender's sequence: [`MAX_LOST_FRAMES`], or fewer
    /// for a narrow counter, so that a skip stays within a quarter of the
    /// counter's range (a 2-bit counter: none; 3-bit: 1; 4-bit and wider: 3)
    /// and never reads as a counter that went backwards.
    pub fn max_lost(&self) -> u64 {
        MAX_LOST_FRAMES.min(((self.mask >> 2) + 1).saturating_sub(1))
    }
}

/// Frames in a row a message may lose on the way and its sequence still
/// continue (see [`AliveCheck::max_lost`]). Frame loss of a few per cent on
/// a busy gateway is legitimate traffic; a second sender's counter, random
/// against the sender's, lands in that window 3 times in 16 and breaks the
/// sequence the other 13.
pub const MAX_LOST_FRAMES: u64 = 3;

/// The verdict of [`FrameCheck::check`] on one frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameVerdict {
    /// The frame passes. `in_sequence`: its counter continued (or started)
    /// the sequence with no checksum failure since the previous counter;
    /// false for a message without a counter, and for the frame that ends a
    /// burst of checksum failures.
    Accepted { in_sequence: bool },
    /// The CRC or checksum does not match, or the payload is too short for
    /// the protection fields.
    Checksum(E2eError),
    /// The counter repeats the previous one.
    Repeated { counter: u64 },
    /// The counter skipped this many values since the last counter taken
    /// (checksum failures since then included), and the checksum failures
    /// do not account for the skip.
    Skipped { counter: u64, skipped: u64 },
}

/// The per-frame integrity state of one message's sender: its alive counter
/// and the checksum failures since the last counter.
#[derive(Clone, Copy, Debug)]
pub struct FrameCheck {
    alive: AliveCheck,
    /// Frames rejected for their checksum since the last counter judged.
    crc_gap: u8,
}

impl FrameCheck {
    /// A check for the counter field of `spec` (its width), or a 4-bit
    /// counter when there is none.
    pub fn for_spec(spec: Option<&E2eSpec>) -> Self {
        FrameCheck {
            alive: match spec.and_then(|e| e.counter) {
                Some(c) => AliveCheck::for_bits(c.len()),
                None => AliveCheck::new(),
            },
            crc_gap: 0,
        }
    }

    /// Judges one frame of the message `spec` protects (see the module doc).
    pub fn check(&mut self, spec: &E2eSpec, data: &[u8]) -> FrameVerdict {
        match verify(spec, data) {
            Err(e) => {
                // The frame still took its counter value: the skip it leaves
                // in the sequence is this rejection, not a second one.
                self.crc_gap = self.crc_gap.wrapping_add(1);
                FrameVerdict::Checksum(e)
            }
            Ok(Some(counter)) => {
                let gap = std::mem::take(&mut self.crc_gap);
                match self.alive.check(counter) {
                    AliveVerdict::First | AliveVerdict::Ok => FrameVerdict::Accepted {
                        in_sequence: gap == 0,
                    },
                    // The checksum failures since, and up to
                    // `max_lost` frames lost on the way (a busy gateway):
                    // the sender's own sequence, not a break.
                    AliveVerdict::Skipped(n)
                        if n >= gap as u64 && n - gap as u64 <= self.alive.max_lost() =>
                    {
                        FrameVerdict::Accepted { in_sequence: false }
                    }
                    AliveVerdict::Repeated => FrameVerdict::Repeated { counter },
                    AliveVerdict::Skipped(skipped) => FrameVerdict::Skipped { counter, skipped },
                }
            }
            Ok(None) => FrameVerdict::Accepted { in_sequence: false },
        }
    }

    /// Whether a counter break (`Repeated` or `Skipped`) set the counter
    /// back: a repeat, or a skip of half the counter's range or more. Frames
    /// lost on the way only ever move it forward; of two interleaved
    /// senders, one's frames set the other's counter back.
    pub fn is_back(&self, v: FrameVerdict) -> bool {
        match v {
            FrameVerdict::Repeated { .. } => true,
            FrameVerdict::Skipped { skipped, .. } => !self.alive.ahead(skipped),
            _ => false,
        }
    }

    /// Forgets the sequence (after a reopen it restarts).
    pub fn reset(&mut self) {
        self.alive.reset();
        self.crc_gap = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dbc::Database;
    use crate::protection::protect;

    #[test]
    fn a_break_forward_is_frame_loss_a_break_back_is_not() {
        let c = FrameCheck::for_spec(None); // a 4-bit counter
        let skip = |skipped| FrameVerdict::Skipped {
            counter: 0,
            skipped,
        };
        assert!(c.is_back(FrameVerdict::Repeated { counter: 0 }));
        assert!(!c.is_back(skip(4)), "5 ahead: 4 frames lost");
        assert!(!c.is_back(skip(6)));
        assert!(c.is_back(skip(7)), "8 ahead is half the range: back");
        assert!(c.is_back(skip(13)), "3 behind");
        assert!(!c.is_back(FrameVerdict::Accepted { in_sequence: false }));
    }

    #[test]
    fn alive_counter() {
        let mut a = AliveCheck::new();
        assert_eq!(a.check(14), AliveVerdict::First);
        assert_eq!(a.check(15), AliveVerdict::Ok);
        assert_eq!(a.check(0), AliveVerdict::Ok);
        assert_eq!(a.check(0), AliveVerdict::Repeated);
        assert_eq!(a.check(3), AliveVerdict::Skipped(2));
        assert_eq!(a.check(2), AliveVerdict::Skipped(14)); // went backwards: 15 steps ahead mod 16
        a.reset();
        assert_eq!(a.check(9), AliveVerdict::First);
        // A 16-bit counter (Chrysler's TRIP) wraps at 65536, not at 256.
        let mut w = AliveCheck::for_bits(16);
        w.check(0x01FF);
        assert_eq!(w.check(0x0200), AliveVerdict::Ok);
        assert_eq!(w.check(0x0301), AliveVerdict::Skipped(0x100));
        w.check(0xFFFF);
        assert_eq!(w.check(0), AliveVerdict::Ok);
        let mut b = AliveCheck::for_bits(2);
        b.check(3);
        assert_eq!(b.check(0), AliveVerdict::Ok);
        assert_eq!(b.check(2), AliveVerdict::Skipped(1));
        // Frames that may be lost in a row: a quarter of the counter's range, at most 3.
        let lost = |bits| AliveCheck::for_bits(bits).max_lost();
        assert_eq!(
            [lost(1), lost(2), lost(3), lost(4), lost(8), lost(16)],
            [0, 0, 1, 3, 3, 3]
        );
    }

    /// The rule the daemon and `absd decode --integrity` share, frame by
    /// frame, on VEHICLE_MOTION (CRC-8 in byte 7, 4-bit counter). Each
    /// expected verdict follows from the module doc's rule, not from a run.
    #[test]
    fn counter_rule_with_skips_repeats_wraps_and_checksum_failures() {
        let db = Database::parse(include_str!("../../dbc/abs.dbc"), "abs.dbc").unwrap();
        let spec = db.message_by_name("VEHICLE_MOTION").unwrap().e2e.unwrap();
        let good = |c: u8| {
            let mut d = [0x12, 0x34, 0x56, 0x78, 0x9A, 0xBC, 0x0E, 0];
            protect(&spec, &mut d, c);
            d
        };
        let corrupt = |c: u8| {
            let mut d = good(c);
            d[0] ^= 0x01; // the CRC no longer matches
            d
        };
        // A corrupted frame whose counter field was hit too (counter 9 instead of 13).
        let mut counter_hit = good(13);
        counter_hit[6] = (counter_hit[6] & 0x0F) | (9 << 4);
        let ok = FrameVerdict::Accepted { in_sequence: true };
        let ends_burst = FrameVerdict::Accepted { in_sequence: false };
        let crc = |d: &[u8; 8]| FrameVerdict::Checksum(verify(&spec, d).unwrap_err());
        let steps: Vec<([u8; 8], FrameVerdict)> = vec![
            (good(14), ok), // the first counter starts the sequence
            (good(15), ok),
            (good(0), ok), // 15 -> 0: the 4-bit wrap is one on
            (good(0), FrameVerdict::Repeated { counter: 0 }),
            (good(1), ok),         // judged against the repeated 0
            (good(3), ends_burst), // 1 -> 3: one frame lost on the way
            // 3 -> 8: four lost, more than MAX_LOST_FRAMES: a counter break
            (
                good(8),
                FrameVerdict::Skipped {
                    counter: 8,
                    skipped: 4,
                },
            ),
            (corrupt(9), crc(&corrupt(9))),
            (corrupt(10), crc(&corrupt(10))),
            (good(11), ends_burst), // 8 -> 11 skips 2 = the two checksum failures
            (good(12), ok),
            (corrupt(13), crc(&corrupt(13))),
            (good(15), ends_burst), // 12 -> 15 skips 2: one failure, one frame lost
            // 15 -> 4 skips 4, one failure explains one, three lost: still in order
            (corrupt(0), crc(&corrupt(0))),
            (good(4), ends_burst),
            // 4 -> 10 skips 5, one failure and four lost: a break
            (corrupt(5), crc(&corrupt(5))),
            (
                good(10),
                FrameVerdict::Skipped {
                    counter: 10,
                    skipped: 5,
                },
            ),
            (good(11), ok), // the break's counter is the one judged against
            // A corrupted copy, then the frame itself: the copy's counter
            // was never taken, so 11 -> 12 is in order (not a repeat).
            (corrupt(12), crc(&corrupt(12))),
            (good(12), ends_burst),
            // A corrupted frame with a corrupted counter: its counter is
            // not remembered, 12 -> 14 is one failure's skip.
            (counter_hit, crc(&counter_hit)),
            (good(14), ends_burst),
            (good(15), ok),
            (good(15), FrameVerdict::Repeated { counter: 15 }),
            // Went backwards by 4: 15 -> 11 is 12 ahead mod 16, 11 skipped.
            (
                good(11),
                FrameVerdict::Skipped {
                    counter: 11,
                    skipped: 11,
                },
            ),
            (good(12), ok),
            // Backwards by 13 reads as 3 ahead (two lost): the limit of a
            // 4-bit counter, and why the window is a quarter of its range.
            (good(15), ends_burst),
        ];
        let mut check = FrameCheck::for_spec(Some(&spec));
        for (i, (data, want)) in steps.iter().enumerate() {
            assert_eq!(check.check(&spec, data), *want, "frame {i}");
        }
        assert!(matches!(
            check.check(&spec, &good(3)[..4]),
            FrameVerdict::Checksum(E2eError::TooShort)
        ));
        // After a reset the next counter starts a new sequence, and the
        // checksum failure before it is forgotten.
        check.reset();
        assert_eq!(check.check(&spec, &good(9)), ok);
        // A message without a counter is never in sequence.
        let no_counter = E2eSpec {
            counter: None,
            ..spec
        };
        let mut plain = FrameCheck::for_spec(Some(&no_counter));
        assert_eq!(plain.check(&no_counter, &good(1)), ends_burst);
        assert_eq!(plain.check(&no_counter, &good(1)), ends_burst);
        // The counter's width is the field's: WHEEL_SPEEDS' 4 bits wrap at 16.
        let ws = db.message_by_name("WHEEL_SPEEDS").unwrap().e2e.unwrap();
        let mut wheels = FrameCheck::for_spec(Some(&ws));
        for (c, want) in [
            (15u8, ok),
            (0, ok),
            (2, ends_burst),
            (
                7,
                FrameVerdict::Skipped {
                    counter: 7,
                    skipped: 4,
                },
            ),
        ] {
            let mut d = [0u8; 8];
            protect(&ws, &mut d, c);
            assert_eq!(wheels.check(&ws, &d), want, "counter {c}");
        }
    }
}
