//! Honda / Acura (`honda_checksum` in opendbc/car/honda/hondacan.py): 8 minus
//! the sum of the identifier's nibbles and the payload's nibbles, leaving out
//! the last byte's low nibble (the checksum's place), plus 3 for identifiers
//! above 11 bits, modulo 16.

#[inline]
pub(super) fn checksum(address: u32, data: &[u8]) -> u64 {
    let mut s: i64 = 0;
    let mut a = address;
    while a != 0 {
        s += (a & 0xF) as i64;
        a >>= 4;
    }
    let last = data.len().wrapping_sub(1);
    for (i, &b) in data.iter().enumerate() {
        let x = if i == last { b >> 4 } else { b };
        s += (x & 0xF) as i64 + (x >> 4) as i64;
    }
    let mut s = 8 - s;
    if address > 0x7FF {
        s += 3;
    }
    (s & 0xF) as u64
}

#[cfg(test)]
mod tests {
    #[test]
    fn by_hand() {
        // 0x1A6 nibbles 1+10+6 = 17; payload 0x12 0x30: 1+2 + (0x30 >> 4 = 3) = 6.
        // 8 - 23 = -15 -> & 0xF = 1.
        assert_eq!(super::checksum(0x1A6, &[0x12, 0x30]), 1);
        // The last byte's low nibble (the checksum itself) does not count.
        assert_eq!(super::checksum(0x1A6, &[0x12, 0x3F]), 1);
    }
}
