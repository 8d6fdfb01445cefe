//! Chrysler / Stellantis and FCA Giorgio (opendbc/car/chrysler/chryslercan.py).
//!
//! `chrysler_checksum` is written there as a bit loop; it is CRC-8 SAE J1850
//! (polynomial 0x1D, initial value and final XOR 0xFF) over every payload
//! byte but the last, which the unit test checks against a transcription of
//! that loop. `fca_giorgio_checksum` is the same polynomial with initial value
//! 0 and no final XOR (CRC-8/GSM-A), then XORed with a per-message constant.

const J1850: crc::Crc<u8> = crc::Crc::<u8>::new(&crc::CRC_8_SAE_J1850);
const GSM_A: crc::Crc<u8> = crc::Crc::<u8>::new(&crc::CRC_8_GSM_A);

#[inline]
fn all_but_last(data: &[u8]) -> &[u8] {
    &data[..data.len().saturating_sub(1)]
}

#[inline]
pub(super) fn chrysler(data: &[u8]) -> u64 {
    J1850.checksum(all_but_last(data)) as u64
}

#[inline]
pub(super) fn fca_giorgio(address: u32, data: &[u8]) -> u64 {
    let crc = GSM_A.checksum(all_but_last(data));
    let x = match address {
        0xDE => 0x10,
        0x106 => 0xF6,
        0x122 => 0xF1,
        _ => 0x0A,
    };
    (crc ^ x) as u64
}

#[cfg(test)]
mod tests {
    /// The reference's bit loop, transcribed.
    fn reference(d: &[u8]) -> u8 {
        let mut checksum: u8 = 0xFF;
        for &curr in &d[..d.len() - 1] {
            let mut shift = 0x80u8;
            for _ in 0..8 {
                let mut bit_sum = curr & shift;
                let mut temp_chk = checksum & 0x80;
                if bit_sum != 0 {
                    bit_sum = 0x1C;
                    if temp_chk != 0 {
                        bit_sum = 1;
                    }
                    checksum <<= 1;
                    temp_chk = checksum | 1;
                    bit_sum ^= temp_chk;
                } else {
                    if temp_chk != 0 {
                        bit_sum = 0x1D;
                    }
                    checksum <<= 1;
                    bit_sum ^= checksum;
                }
                checksum = bit_sum;
                shift >>= 1;
            }
        }
        !checksum
    }

    #[test]
    fn chrysler_is_j1850() {
        let mut x = 0x1234_5678u32;
        for n in 1..=8 {
            for _ in 0..200 {
                let d: Vec<u8> = (0..n)
                    .map(|_| {
                        x ^= x << 13;
                        x ^= x >> 17;
                        x ^= x << 5;
                        x as u8
                    })
                    .collect();
                assert_eq!(super::chrysler(&d), reference(&d) as u64, "{d:02x?}");
            }
        }
    }

    #[test]
    fn giorgio_constants() {
        let d = [1u8, 2, 3, 0];
        let base = super::GSM_A.checksum(&d[..3]);
        assert_eq!(super::fca_giorgio(0xDE, &d), (base ^ 0x10) as u64);
        assert_eq!(super::fca_giorgio(0x100, &d), (base ^ 0x0A) as u64);
    }
}
