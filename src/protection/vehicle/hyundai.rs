//! Hyundai / Kia CAN FD (`hkg_can_fd_checksum` in
//! opendbc/car/hyundai/hyundaicanfd.py): CRC-16 XMODEM (polynomial 0x1021,
//! initial value 0, no reflection, no final XOR) over the payload after the
//! 16-bit checksum, then the identifier's low and second byte, XORed with a
//! constant chosen by the frame length (none for 12, 20, 48 or 64 bytes).

const XMODEM: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_XMODEM);

#[inline]
pub(super) fn can_fd(address: u32, data: &[u8]) -> u64 {
    let mut d = XMODEM.digest();
    d.update(data.get(2..).unwrap_or(&[]));
    d.update(&[(address & 0xFF) as u8, ((address >> 8) & 0xFF) as u8]);
    let crc = d.finalize();
    let x = match data.len() {
        8 => 0x5F29,
        16 => 0x041D,
        24 => 0x819D,
        32 => 0x9F5B,
        _ => 0,
    };
    (crc ^ x) as u64
}

#[cfg(test)]
mod tests {
    #[test]
    fn xmodem_check_value() {
        // The catalogue's check value of CRC-16/XMODEM over "123456789".
        assert_eq!(super::XMODEM.checksum(b"123456789"), 0x31C3);
        // Two checksum bytes, then "1234567" and the identifier 0x3938 = "89":
        // the CRC is the check value; 9 bytes get no length constant.
        let mut d = vec![0u8, 0];
        d.extend_from_slice(b"1234567");
        assert_eq!(super::can_fd(0x3938, &d), 0x31C3);
    }
}
