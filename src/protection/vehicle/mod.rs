//! Real vehicles' checksums, one file per family, as opendbc's CANParser
//! computes them (`opendbc/can/dbc.py` and the `*can.py` files it imports).
//!
//! Why reimplement rather than generalise: each family's check is a small,
//! idiosyncratic function (sums of nibbles or bytes with the identifier
//! mixed in, CRCs with per-message constants), and the only specification
//! is the reference implementation. Each function here follows one
//! reference function line for line in meaning, uses the `crc` crate where
//! the algorithm is a catalogued CRC, and allocates nothing: per-message
//! constants are static tables searched by identifier. The differential test
//! (`tests/differential/test_checksums.py`) packs frames with opendbc's
//! `CANPacker` and checks that absd accepts every one and rejects every
//! single-bit corruption the reference rejects.
//!
//! `address` is the identifier as the DBC writes it, which is what opendbc
//! mixes in; `field` is the checksum signal (some families skip its byte);
//! `data` is the whole received payload, padding included, since the
//! reference sums over the frame's length.

mod body;
mod chrysler;
mod honda;
mod hyundai;
mod psa;
mod subaru;
mod tesla;
mod toyota;
mod vw;

use crate::dbc::{Family, SignalCodec};

/// The checksum `family` expects in `field` for this payload (before the
/// field's width is applied).
#[inline]
pub fn checksum(family: Family, address: u32, field: &SignalCodec, data: &[u8]) -> u64 {
    let byte = field.start_bit() as usize / 8;
    match family {
        Family::Honda => honda::checksum(address, data),
        Family::Toyota => toyota::checksum(address, data),
        Family::CommaBody => body::checksum(data),
        Family::VwMqbMeb => vw::mqb_meb(address, data),
        Family::VwMlb => vw::mlb(address, byte, data),
        Family::VwPq => vw::xor(0, byte, data),
        Family::Subaru => subaru::checksum(address, data),
        Family::Chrysler => chrysler::chrysler(data),
        Family::FcaGiorgio => chrysler::fca_giorgio(address, data),
        Family::HyundaiCanFd => hyundai::can_fd(address, data),
        Family::Tesla => tesla::checksum(address, byte, data),
        Family::Psa => psa::checksum(address, field.start_bit() as usize, data),
    }
}

/// Bytes of an identifier, least significant first, up to its highest
/// non-zero byte (how the reference loops `while addr: ...; addr >>= 8`).
#[inline]
fn address_bytes(address: u32) -> impl Iterator<Item = u32> {
    let mut a = address;
    std::iter::from_fn(move || {
        (a != 0).then(|| {
            let b = a & 0xFF;
            a >>= 8;
            b
        })
    })
}
