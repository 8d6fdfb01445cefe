//! Frame protection: what makes a frame checkable by its receiver (CRC-8,
//! vehicle checksums, alive counters, SecOC), and the verdict on each received
//! frame's fields ([`frame_check`]). See tests/BUS-CONTRACT.md.
//!
//! This is input integrity's one home for the per-frame part: `dbc` only says
//! which check a message carries (`dbc::integrity`), `runtime::rx` applies
//! what is here to every input frame, `absd decode --integrity` applies the
//! same to a capture, and `supervisor::integrity` weighs the resulting stream
//! counters over time. (Called end-to-end protection, E2E, in AUTOSAR and in
//! the DBC attributes' names; not `e2e` here, so that it is never confused with
//! the end-to-end tests under tests/e2e.)
//!
//! Why CRC-8 SAE J1850 over `[data ID] ++ payload without the CRC byte`:
//! the data ID makes a frame that ended up under the wrong identifier (a
//! mis-routed or mis-configured sender) fail the check even when its payload
//! happens to be valid, at no bus cost; the CRC field's own bytes are left
//! out so the check is independent of where the DBC places the CRC. Which
//! fields play which role is data (the `AbsE2eDataId` and `AbsE2eRole` DBC
//! attributes compiled into [`E2eSpec`]), so the same code protects every
//! message. Everything here is allocation-free and runs in the 1 kHz loop.
//!
//! Real vehicles protect their frames with their makers' checksums instead;
//! [`verify`] and [`protect`] dispatch on the message's [`Checksum`] to those
//! (`vehicle`, one file per family), and the alive counter works the same for
//! both, at the counter field's width (Honda's 2 bits to Chrysler's 16).
//!
//! What a received frame's fields add up to (checksum, then the counter
//! against the sequence so far) is [`frame_check`]: one rule for the daemon's
//! receive side and for `absd decode --integrity`.

pub mod frame_check;
pub mod secoc;
pub mod vehicle;

pub use frame_check::{AliveCheck, AliveVerdict, FrameCheck, FrameVerdict};

use crate::dbc::{Checksum, E2eSpec};

const CRC8: crc::Crc<u8> = crc::Crc::<u8>::new(&crc::CRC_8_SAE_J1850);

/// CRC-8 SAE J1850: polynomial 0x1D, initial value 0xFF, final XOR 0xFF, not reflected.
#[inline]
pub fn crc8_sae_j1850(bytes: &[u8]) -> u8 {
    CRC8.checksum(bytes)
}

/// The CRC of a protected payload: over the data ID byte followed by every
/// payload byte except the byte(s) of the CRC field (all bytes if the spec
/// has no CRC field).
#[inline]
pub fn compute_crc(spec: &E2eSpec, data: &[u8]) -> u8 {
    let mut d = CRC8.digest();
    d.update(&[spec.data_id]);
    match spec.crc {
        Some(c) => {
            let r = c.byte_range();
            let start = r.start.min(data.len());
            let end = r.end.min(data.len());
            d.update(&data[..start]);
            if end < data.len() {
                d.update(&data[end..]);
            }
        }
        None => d.update(data),
    }
    d.finalize()
}

/// Why a protected payload was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum E2eError {
    /// The CRC field does not match the payload.
    #[error("CRC mismatch: frame carries {got:#04x}, payload gives {expected:#04x}")]
    CrcMismatch {
        /// CRC computed over the payload.
        expected: u8,
        /// CRC found in the frame.
        got: u8,
    },
    /// A vehicle family's checksum does not match the payload.
    #[error("checksum mismatch: frame carries {got:#x}, payload gives {expected:#x}")]
    ChecksumMismatch {
        /// Checksum computed over the payload (the field's width applied).
        expected: u16,
        /// Checksum found in the frame.
        got: u16,
    },
    /// The payload is too short to hold the counter or CRC field.
    #[error("payload too short for the protection fields")]
    TooShort,
}

/// The value a vehicle family's checksum field must hold for this payload.
#[inline]
fn vehicle_checksum(
    spec: &E2eSpec,
    family: crate::dbc::Family,
    field: &crate::dbc::SignalCodec,
    data: &[u8],
) -> u64 {
    vehicle::checksum(family, spec.address, field, data) & field.raw_max()
}

/// Writes the counter (modulo the field width), then the CRC. A payload too
/// short for a field (never the case for frames built at the message's DBC
/// length) leaves that field unwritten, so the frame fails verification
/// rather than carrying a wrong value.
#[inline]
pub fn protect(spec: &E2eSpec, data: &mut [u8], counter: u8) {
    protect_counter(spec, data, counter);
    protect_crc(spec, data);
}

/// The counter half of [`protect`] (a SecOC MAC goes between the two halves).
#[inline]
pub fn protect_counter(spec: &E2eSpec, data: &mut [u8], counter: u8) {
    if let Some(c) = spec.counter {
        let _ = c.encode_raw(data, counter as u64 & c.raw_max());
    }
}

/// The CRC half of [`protect`]: computed last, over everything else.
#[inline]
pub fn protect_crc(spec: &E2eSpec, data: &mut [u8]) {
    if let Some(c) = spec.crc {
        let crc = match spec.checksum {
            Checksum::AbsCrc8 => compute_crc(spec, data) as u64,
            Checksum::Vehicle(f) => vehicle_checksum(spec, f, &c, data),
        };
        let _ = c.encode_raw(data, crc);
    }
}

/// Checks the CRC (if the spec has one) and returns the alive counter (if it has one).
#[inline]
pub fn verify(spec: &E2eSpec, data: &[u8]) -> Result<Option<u64>, E2eError> {
    if let Some(c) = spec.crc {
        let raw = c.decode_raw(data).ok_or(E2eError::TooShort)?;
        match spec.checksum {
            Checksum::AbsCrc8 => {
                let (got, expected) = (raw as u8, compute_crc(spec, data));
                if got != expected {
                    return Err(E2eError::CrcMismatch { expected, got });
                }
            }
            Checksum::Vehicle(f) => {
                let expected = vehicle_checksum(spec, f, &c, data);
                if raw != expected {
                    return Err(E2eError::ChecksumMismatch {
                        expected: expected as u16,
                        got: raw as u16,
                    });
                }
            }
        }
    }
    match spec.counter {
        Some(c) => Ok(Some(c.decode_raw(data).ok_or(E2eError::TooShort)?)),
        None => Ok(None),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dbc::Database;

    /// Independent bit-by-bit CRC: shift left, XOR 0x1D when the top bit falls out.
    fn crc_bitwise(bytes: &[u8]) -> u8 {
        let mut crc = 0xFFu8;
        for &b in bytes {
            crc ^= b;
            for _ in 0..8 {
                crc = if crc & 0x80 != 0 {
                    (crc << 1) ^ 0x1D
                } else {
                    crc << 1
                };
            }
        }
        crc ^ 0xFF
    }

    #[test]
    fn check_value_and_reference() {
        assert_eq!(crc8_sae_j1850(b"123456789"), 0x4B);
        assert_eq!(crc_bitwise(b"123456789"), 0x4B);
        // No data: 0xFF ^ 0xFF.
        assert_eq!(crc8_sae_j1850(&[]), 0x00);
        for data in [
            &[0x10u8, 0, 0, 0, 0, 0, 0, 0][..],
            &[0x10, 0xDE, 0xAD, 0xBE, 0xEF],
            &[0xFF; 9],
        ] {
            assert_eq!(crc8_sae_j1850(data), crc_bitwise(data));
        }
    }

    #[test]
    fn protect_verify_command_frame() {
        let db = Database::parse(include_str!("../../dbc/abs.dbc"), "abs.dbc").unwrap();
        let cmd = db.message_by_name("BRAKE_PRESSURE_CMD").unwrap();
        let spec = cmd.e2e.unwrap();
        let mut data = [0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x00, 0x00];
        protect(&spec, &mut data, 0x17); // 0x17 mod 16 = 7 in bits 52..55 (byte6 high nibble)
        assert_eq!(data[6], 0x70);
        let expected = crc_bitwise(&[0x10, 0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x70]);
        assert_eq!(data[7], expected);
        assert_eq!(verify(&spec, &data), Ok(Some(7)));
        data[0] ^= 1;
        assert!(matches!(
            verify(&spec, &data),
            Err(E2eError::CrcMismatch { .. })
        ));
        // A different data ID over the same payload fails too.
        data[0] ^= 1;
        let other = E2eSpec {
            data_id: 0x11,
            ..spec
        };
        assert!(verify(&other, &data).is_err());
        assert_eq!(verify(&spec, &data[..4]), Err(E2eError::TooShort));
        // Wheel speeds: counter only.
        let ws = db.message_by_name("WHEEL_SPEEDS").unwrap().e2e.unwrap();
        assert_eq!(verify(&ws, &[0, 0, 0, 0, 0, 0, 0, 0xA0]), Ok(Some(0xA)));
    }
}
