//! Alive counters and CRC-8 of protected messages (see tests/BUS-CONTRACT.md).
//!
//! Why CRC-8 SAE J1850 over `[data ID] ++ payload without the CRC byte`:
//! the data ID makes a frame that ended up under the wrong identifier (a
//! mis-routed or mis-configured sender) fail the check even when its payload
//! happens to be valid, at no bus cost; the CRC field's own bytes are left
//! out so the check is independent of where the DBC places the CRC. Which
//! fields play which role is data (the `AbsE2eDataId` and `AbsE2eRole` DBC
//! attributes compiled into [`E2eSpec`]), so the same code protects every
//! message. Everything here is allocation-free and runs in the 1 kHz loop.

use crate::dbc::E2eSpec;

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
    /// The payload is too short to hold the counter or CRC field.
    #[error("payload too short for the protection fields")]
    TooShort,
}

/// Writes the counter (modulo the field width), then the CRC. A payload too
/// short for a field (never the case for frames built at the message's DBC
/// length) leaves that field unwritten, so the frame fails verification
/// rather than carrying a wrong value.
#[inline]
pub fn protect(spec: &E2eSpec, data: &mut [u8], counter: u8) {
    if let Some(c) = spec.counter {
        let _ = c.encode_raw(data, counter as u64 & c.raw_max());
    }
    if let Some(c) = spec.crc {
        let crc = compute_crc(spec, data);
        let _ = c.encode_raw(data, crc as u64);
    }
}

/// Checks the CRC (if the spec has one) and returns the alive counter (if it has one).
#[inline]
pub fn verify(spec: &E2eSpec, data: &[u8]) -> Result<Option<u8>, E2eError> {
    if let Some(c) = spec.crc {
        let got = c.decode_raw(data).ok_or(E2eError::TooShort)? as u8;
        let expected = compute_crc(spec, data);
        if got != expected {
            return Err(E2eError::CrcMismatch { expected, got });
        }
    }
    match spec.counter {
        Some(c) => Ok(Some(c.decode_raw(data).ok_or(E2eError::TooShort)? as u8)),
        None => Ok(None),
    }
}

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
    Skipped(u8),
}

/// Tracks one sender's alive counter (4 bits, mod 16, unless told otherwise).
#[derive(Clone, Copy, Debug)]
pub struct AliveCheck {
    last: Option<u8>,
    modulus: u8,
}

impl Default for AliveCheck {
    fn default() -> Self {
        Self::new()
    }
}

impl AliveCheck {
    /// A checker for a 4-bit counter (mod 16).
    pub fn new() -> Self {
        Self::with_modulus(16)
    }

    /// A checker for a counter that counts 0..modulus-1 and wraps (modulus
    /// 2..=255; smaller values are raised to 2).
    pub fn with_modulus(modulus: u8) -> Self {
        AliveCheck {
            last: None,
            modulus: modulus.max(2),
        }
    }

    /// Classifies `counter` against the previous one and remembers it.
    pub fn check(&mut self, counter: u8) -> AliveVerdict {
        let counter = counter % self.modulus;
        let verdict = match self.last {
            None => AliveVerdict::First,
            Some(last) => {
                let step = (counter + self.modulus - last) % self.modulus;
                match step {
                    0 => AliveVerdict::Repeated,
                    1 => AliveVerdict::Ok,
                    n => AliveVerdict::Skipped(n - 1),
                }
            }
        };
        self.last = Some(counter);
        verdict
    }

    /// Forgets the last counter (next check is `First`).
    pub fn reset(&mut self) {
        self.last = None;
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
    }
}
