//! Receive side: turns frames into published input samples.
//!
//! Everything a single frame can be judged by is judged here, before the loop
//! sees it: payload length (the DBC's, or padded as `dbc::accepts_len`
//! allows), CRC or vehicle checksum and alive counter (where the DBC or the
//! config declares them), SNA and the DBC's value range. A frame failing a message-level check
//! (length, CRC, counter) is dropped and counted; a signal failing a value
//! check is published as NaN so that the other signals of the frame (the other
//! wheels) stay usable and the loop's supervisor counts the bad sample for
//! that one input. The decoder allocates nothing per frame.
//!
//! Checksum and alive counter: [`protection::FrameCheck`], the one per-frame rule
//! that `absd decode --integrity` applies too (a repeated or skipped counter
//! rejects the frame, except that frames rejected for their CRC are taken to
//! have used their counter values). Every counter rejection is also a
//! *break* of the sequence, which the loop's integrity monitor weighs (one
//! break: a lost frame or a new sender; two close together: two senders).
//!
//! Every frame on an input identifier, whatever its verdict, is counted in
//! the slot's stream counters before its sample is published, so the loop
//! never sees a forged sample without the evidence that came with it.
//!
//! Rate: a frame that continues its sender's alive-counter sequence (accepted,
//! counter exactly one on) is the sender's own traffic and never counts
//! towards a flood, in whatever burst it arrives: a bus that was live before
//! absd started, or a receive thread that stalled, hands over a backlog of
//! such frames at once. Every other frame (rejected, out of sequence, or of a
//! message without a counter) is charged to the rate. The rate is judged
//! here, per frame, never by the loop (a loop that runs late would see a
//! burst where there was none): in timer mode on the frames' arrival stamps,
//! in frame mode on bus time as the trigger message counts it
//! ([`RateClock::Triggers`]), which a backlog keeps and a lockstep plant of
//! any speed cannot change. On the same clock a frame that follows a silence
//! longer than the message's timeout counts as a sender restart (`restarts`),
//! so that a loop or receive thread that runs late never makes one up.

use super::snapshot::{Slot, Snapshot};
use super::telemetry::Counters;
use crate::frame::Frame;
use crate::plan::{Conversion, RateClock, RxMessage, ValueSpec, MAX_VALUES};
use crate::protection::{self, FrameCheck, FrameVerdict};
use crate::supervisor::integrity::RateBucket;
use embedded_can::Frame as _;
use std::sync::atomic::Ordering::Relaxed;

/// Why a frame was dropped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reject {
    Length,
    Crc,
    Counter,
    /// SecOC: MAC or freshness (replay, stale, forged).
    Auth,
}

/// Result of decoding one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Verdict {
    /// Values decoded into the output buffer for this slot; `bad_values` of
    /// them NaN. `in_sequence`: the frame continued (or started) its
    /// message's alive-counter sequence; false for a message without one.
    Accepted {
        slot: usize,
        bad_values: usize,
        in_sequence: bool,
    },
    /// Dropped.
    Rejected { slot: usize, reason: Reject },
    /// Not an input message (filtered out normally).
    Unknown,
}

struct MsgState {
    spec: RxMessage,
    /// Checksum and alive counter, per frame.
    check: FrameCheck,
    last: [f64; MAX_VALUES],
    rate: Option<(RateBucket, RateClock)>,
    /// The rate clock's time of the previous frame (restart detection).
    last_t: Option<u64>,
    /// The last frame rejected for its counter set the counter back
    /// (`FrameCheck::is_back`).
    counter_back: bool,
    fresh: crate::protection::secoc::FreshnessCheck,
}

/// Decoder for all input messages (one per receive thread).
pub struct RxDecoder {
    msgs: Vec<MsgState>,
}

/// Decodes and checks one value; NaN when SNA or out of the DBC range.
pub fn decode_value(v: &ValueSpec, data: &[u8]) -> f64 {
    let (Some(raw), Some(phys)) = (v.codec.decode_raw(data), v.codec.decode(data)) else {
        return f64::NAN;
    };
    if v.sna_all_ones && raw == v.codec.raw_max() {
        return f64::NAN;
    }
    let (lo, hi) = (v.codec.min(), v.codec.max());
    if lo < hi {
        let tol = 1e-9 * lo.abs().max(hi.abs()).max(1.0);
        if phys < lo - tol || phys > hi + tol {
            return f64::NAN;
        }
    }
    match v.conv {
        Conversion::WheelSpeed {
            unit,
            radius_m,
            scale,
        } => unit.to_rad_per_s(phys, radius_m) * scale,
        Conversion::Linear { scale } => phys * scale,
    }
}

impl RxDecoder {
    /// A decoder for the resolved input messages (slot i = `slots[i]`).
    pub fn new(slots: &[RxMessage]) -> Self {
        RxDecoder {
            msgs: slots
                .iter()
                .map(|s| MsgState {
                    spec: s.clone(),
                    check: FrameCheck::for_spec(s.e2e.as_ref()),
                    last: [f64::NAN; MAX_VALUES],
                    rate: s.rx_rate.map(|r| {
                        (
                            RateBucket::new(r.cycle_ns, r.tolerance, r.burst_frames),
                            r.clock,
                        )
                    }),
                    fresh: Default::default(),
                    last_t: None,
                    counter_back: false,
                })
                .collect(),
        }
    }

    /// Forgets alive-counter history (after a reopen the sequence restarts).
    pub fn reset(&mut self) {
        for m in &mut self.msgs {
            m.check.reset();
            m.last_t = None;
            if let Some((b, _)) = &mut m.rate {
                b.reset();
            }
        }
    }

    /// Checks and decodes `frame`; on acceptance the values are in `values(slot)`.
    pub fn decode(&mut self, frame: &Frame) -> Verdict {
        let (id, ext) = (frame.raw_id(), frame.is_extended());
        let Some(slot) = self
            .msgs
            .iter()
            .position(|m| m.spec.id == id && m.spec.extended == ext)
        else {
            return Verdict::Unknown;
        };
        let m = &mut self.msgs[slot];
        let data = frame.data();
        if !crate::dbc::accepts_len(m.spec.size, data.len()) || frame.is_remote_frame() {
            return Verdict::Rejected {
                slot,
                reason: Reject::Length,
            };
        }
        // SecOC after the CRC (cheap first) and before the alive counter, so
        // that a forged or replayed frame never moves the counter sequence.
        // The freshness state survives `reset`: it must never go back.
        let crc_ok = m
            .spec
            .e2e
            .as_ref()
            .is_none_or(|spec| spec.crc.is_none() || protection::verify(spec, data).is_ok());
        if crc_ok {
            if let Some(sec) = &m.spec.secoc {
                let crc = m.spec.e2e.and_then(|e| e.crc);
                if m.fresh
                    .verify(&sec.auth, &sec.spec, crc, data, sec.window)
                    .is_err()
                {
                    return Verdict::Rejected {
                        slot,
                        reason: Reject::Auth,
                    };
                }
            }
        }
        let mut in_sequence = false;
        if let Some(spec) = &m.spec.e2e {
            match m.check.check(spec, data) {
                FrameVerdict::Accepted { in_sequence: s } => in_sequence = s,
                FrameVerdict::Checksum(_) => {
                    return Verdict::Rejected {
                        slot,
                        reason: Reject::Crc,
                    };
                }
                v @ (FrameVerdict::Repeated { .. } | FrameVerdict::Skipped { .. }) => {
                    m.counter_back = m.check.is_back(v);
                    return Verdict::Rejected {
                        slot,
                        reason: Reject::Counter,
                    };
                }
            }
        }
        let mut bad = 0;
        for (i, v) in m.spec.values.iter().enumerate() {
            if let Some((mx, sel)) = v.mux {
                if mx.decode_raw(data) != Some(sel) {
                    continue; // another page: keep the previous value
                }
            }
            let x = decode_value(v, data);
            bad += usize::from(x.is_nan());
            m.last[i] = x;
        }
        Verdict::Accepted {
            slot,
            bad_values: bad,
            in_sequence,
        }
    }

    /// The latest accepted values of a slot.
    pub fn values(&self, slot: usize) -> &[f64; MAX_VALUES] {
        &self.msgs[slot].last
    }

    /// Decodes, counts and publishes one received frame; returns the slot
    /// published. Then moves the snapshot's horizon on to the frame's stamp
    /// (any frame, on any identifier: it shows that everything before it
    /// has been read).
    pub fn handle(
        &mut self,
        frame: &Frame,
        stamp_ns: u64,
        snap: &Snapshot,
        counters: &Counters,
    ) -> Option<usize> {
        let slot = self.handle_frame(frame, stamp_ns, snap, counters);
        snap.advance_horizon(stamp_ns);
        slot
    }

    fn handle_frame(
        &mut self,
        frame: &Frame,
        stamp_ns: u64,
        snap: &Snapshot,
        counters: &Counters,
    ) -> Option<usize> {
        let verdict = self.decode(frame);
        let slot = match verdict {
            Verdict::Unknown => return None,
            Verdict::Rejected { slot, .. } | Verdict::Accepted { slot, .. } => slot,
        };
        let ss = &snap.slots[slot];
        // With SecOC only authentic frames count as the sender's traffic: a
        // flood of forged ones is noise that cannot get in (and must not make
        // absd drop the real sender); its frames count as failures only.
        let authentic = self.msgs[slot].spec.secoc.is_none()
            || matches!(
                verdict,
                Verdict::Accepted { .. }
                    | Verdict::Rejected {
                        reason: Reject::Counter,
                        ..
                    }
            );
        if !authentic {
            counters.slots[slot].received.fetch_add(1, Relaxed);
            if let Verdict::Rejected { reason, .. } = verdict {
                Slot::bump(&ss.auth_failures);
                match reason {
                    Reject::Length => &counters.slots[slot].rejected_length,
                    Reject::Crc => &counters.slots[slot].rejected_crc,
                    _ => &counters.slots[slot].rejected_auth,
                }
                .fetch_add(1, Relaxed);
            }
            return None;
        }
        Slot::bump(&ss.frames);
        let in_sequence = matches!(
            verdict,
            Verdict::Accepted {
                in_sequence: true,
                ..
            }
        );
        let m = &mut self.msgs[slot];
        let t = match m.rate {
            Some((
                _,
                RateClock::Triggers {
                    trigger_slot,
                    period_ns,
                },
            )) => snap.slots[trigger_slot].samples().saturating_mul(period_ns),
            _ => stamp_ns,
        };
        if m.last_t
            .replace(t)
            .is_some_and(|p| t.saturating_sub(p) > m.spec.silence_ns)
        {
            Slot::bump(&ss.restarts);
        }
        if !in_sequence {
            Slot::bump(&ss.unsequenced);
            if let Some((b, _)) = &mut m.rate {
                if b.admit(t, 1) > 0 {
                    Slot::bump(&ss.excess);
                    counters.slots[slot].over_rate.fetch_add(1, Relaxed);
                }
            }
        }
        match verdict {
            Verdict::Unknown => None,
            Verdict::Rejected { slot, reason } => {
                Slot::bump(&ss.rejected);
                if reason == Reject::Counter {
                    Slot::bump(&ss.breaks);
                    if self.msgs[slot].counter_back {
                        Slot::bump(&ss.back_breaks);
                    }
                }
                let c = &counters.slots[slot];
                c.received.fetch_add(1, Relaxed);
                match reason {
                    Reject::Length => &c.rejected_length,
                    Reject::Crc => &c.rejected_crc,
                    Reject::Counter => &c.rejected_counter,
                    Reject::Auth => &c.rejected_auth,
                }
                .fetch_add(1, Relaxed);
                None
            }
            Verdict::Accepted {
                slot, bad_values, ..
            } => {
                let c = &counters.slots[slot];
                c.received.fetch_add(1, Relaxed);
                if bad_values > 0 {
                    c.rejected_value.fetch_add(1, Relaxed);
                }
                snap.slots[slot].publish(self.values(slot), stamp_ns);
                Some(slot)
            }
        }
    }
}
