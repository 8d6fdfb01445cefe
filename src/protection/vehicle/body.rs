//! comma body (`body_checksum` in opendbc/car/body/bodycan.py): CRC-8 with
//! polynomial 0xD5, initial value 0xFF, no final XOR, over the payload from
//! the second-to-last byte back to the first.

const BODY: crc::Algorithm<u8> = crc::Algorithm {
    width: 8,
    poly: 0xD5,
    init: 0xFF,
    refin: false,
    refout: false,
    xorout: 0x00,
    check: 0x00,
    residue: 0x00,
};
const CRC: crc::Crc<u8> = crc::Crc::<u8>::new(&BODY);

#[inline]
pub(super) fn checksum(data: &[u8]) -> u64 {
    let mut d = CRC.digest();
    let n = data.len().saturating_sub(1);
    for b in data[..n].iter().rev() {
        d.update(std::slice::from_ref(b));
    }
    d.finalize() as u64
}

#[cfg(test)]
mod tests {
    /// Bit by bit: shift left, XOR 0xD5 when the top bit falls out.
    fn bitwise(bytes: &[u8]) -> u8 {
        let mut c = 0xFFu8;
        for &b in bytes.iter().rev() {
            c ^= b;
            for _ in 0..8 {
                c = if c & 0x80 != 0 {
                    (c << 1) ^ 0xD5
                } else {
                    c << 1
                };
            }
        }
        c
    }

    #[test]
    fn against_bitwise() {
        for d in [&[1u8, 2, 3, 4, 5, 6, 7, 8][..], &[0xFF; 8], &[0x00, 0x42]] {
            assert_eq!(super::checksum(d), bitwise(&d[..d.len() - 1]) as u64);
        }
    }
}
