//! Subaru global platform (`subaru_checksum` in opendbc/car/subaru/subarucan.py):
//! the identifier's bytes and every payload byte after byte 0 (the checksum's),
//! summed modulo 256.

#[inline]
pub(super) fn checksum(address: u32, data: &[u8]) -> u64 {
    let s = super::address_bytes(address).sum::<u32>()
        + data.iter().skip(1).map(|&b| b as u32).sum::<u32>();
    (s & 0xFF) as u64
}

#[cfg(test)]
mod tests {
    #[test]
    fn by_hand() {
        // 0x01 + 0x19 + (1 + 2 + 0xFF) = 26 + 258 = 284 -> 0x1C.
        assert_eq!(super::checksum(0x119, &[0xAA, 1, 2, 0xFF]), 0x1C);
    }
}
