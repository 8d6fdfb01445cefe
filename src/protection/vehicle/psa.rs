//! PSA (`psa_checksum` in opendbc/car/psa/psacan.py): a per-message start
//! value minus the sum of every payload nibble, the checksum's own nibble
//! taken as zero, modulo 16.

#[inline]
pub(super) fn checksum(address: u32, start_bit: usize, data: &[u8]) -> u64 {
    let start: i32 = match address {
        0x452 => 0x4,
        0x38D => 0x7,
        0x42D => 0xC,
        _ => 0xB,
    };
    let byte = start_bit / 8;
    // The checksum occupies the high nibble when its start bit is 4..7.
    let keep = if start_bit % 8 >= 4 { 0x0F } else { 0xF0 };
    let mut sum = 0i32;
    for (i, &b) in data.iter().enumerate() {
        let b = if i == byte { b & keep } else { b };
        sum += (b >> 4) as i32 + (b & 0xF) as i32;
    }
    ((start - sum) & 0xF) as u64
}

#[cfg(test)]
mod tests {
    #[test]
    fn by_hand() {
        // 0x3AD (default start 0xB); checksum in byte 0's high nibble (start 7):
        // nibbles 0x5 (low of byte 0) + 1 + 2 = 8 -> 0xB - 8 = 3.
        assert_eq!(super::checksum(0x3AD, 7, &[0xF5, 0x12]), 3);
        // 0x452 starts at 4; low nibble of byte 1 (start 11 % 8 = 3): 0xF + 0x1 = 16 -> 4 - 16 & 0xF = 4.
        assert_eq!(super::checksum(0x452, 11, &[0xF0, 0x1E]), 4);
    }
}
