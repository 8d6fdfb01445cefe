//! Toyota / Lexus (`toyota_checksum` in opendbc/car/toyota/toyotacan.py): the
//! payload length, the identifier's bytes and every payload byte but the last
//! (the checksum's), summed modulo 256.

#[inline]
pub(super) fn checksum(address: u32, data: &[u8]) -> u64 {
    let mut s = data.len() as u32;
    s += super::address_bytes(address).sum::<u32>();
    let n = data.len().saturating_sub(1);
    s += data[..n].iter().map(|&b| b as u32).sum::<u32>();
    (s & 0xFF) as u64
}

#[cfg(test)]
mod tests {
    #[test]
    fn by_hand() {
        // 8 + 0x02 + 0x24 + (1+2+3+4+5+6+7) = 8 + 2 + 36 + 28 = 74 = 0x4A.
        assert_eq!(super::checksum(0x224, &[1, 2, 3, 4, 5, 6, 7, 0xEE]), 0x4A);
    }
}
