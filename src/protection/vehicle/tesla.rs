//! Tesla Model 3 party bus (`tesla_checksum` in opendbc/car/tesla/teslacan.py):
//! the identifier's low two bytes and every payload byte but the checksum's,
//! summed modulo 256.

#[inline]
pub(super) fn checksum(address: u32, checksum_byte: usize, data: &[u8]) -> u64 {
    let mut s = (address & 0xFF) + ((address >> 8) & 0xFF);
    for (i, &b) in data.iter().enumerate() {
        if i != checksum_byte {
            s += b as u32;
        }
    }
    (s & 0xFF) as u64
}

#[cfg(test)]
mod tests {
    #[test]
    fn by_hand() {
        // 0x55 + 0x01 + (0x10 + 0x20) = 0x86, byte 1 (0x99) left out.
        assert_eq!(super::checksum(0x155, 1, &[0x10, 0x99, 0x20]), 0x86);
    }
}
