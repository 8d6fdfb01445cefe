//! The compiled signal codec: one `Copy` value per signal with every layout
//! decision taken at load time.
//!
//! Why a bit-window over a `u128` instead of bit-by-bit loops: a signal of up
//! to 64 bits at any bit offset touches at most 9 bytes, so gathering those
//! bytes into one `u128` (little-endian order for Intel, big-endian for
//! Motorola) and shifting once is branch-light and allocation-free, which keeps
//! the 1 kHz path fast. When the field fits in 8 consecutive bytes and the
//! payload holds them (every classic 8-byte frame), a faster path reads those
//! 8 bytes as one `u64` and shifts once. The byte range, shifts, masks and
//! the accepted physical and raw ranges are precomputed from the DBC, so the
//! hot path does no layout arithmetic.
//!
//! DBC start-bit numbering: bit `b` is bit `b % 8` (0 = least significant) of
//! byte `b / 8`. Intel signals start at their least significant bit and grow
//! upwards through that numbering. Motorola signals start at their *most*
//! significant bit and continue towards less significant bits, then into the
//! most significant bit of the next byte (the "sawtooth"). Internally Motorola
//! positions are converted to a linear big-endian index where bit 0 is the
//! most significant bit of byte 0: `lin = (b / 8) * 8 + 7 - b % 8`.

use crate::frame::MAX_PAYLOAD;

/// Byte order of a signal.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ByteOrder {
    /// Little-endian (`@1` in DBC).
    Intel,
    /// Big-endian (`@0` in DBC), start bit is the most significant bit.
    Motorola,
}

/// How the raw bits are interpreted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ValueKind {
    /// Unsigned integer (`+`).
    Unsigned,
    /// Two's-complement integer (`-`).
    Signed,
    /// IEEE 754 binary32 (`SIG_VALTYPE_ ... : 1`), length 32.
    Float32,
    /// IEEE 754 binary64 (`SIG_VALTYPE_ ... : 2`), length 64.
    Float64,
}

/// Why a layout cannot be compiled.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum LayoutError {
    /// Length 0 or over 64 bits.
    #[error("signal length {0} is not in 1..=64")]
    BadLength(u64),
    /// The signal reaches beyond the 64-byte maximum payload.
    #[error("start bit {start} with length {len} reaches beyond the 64-byte maximum payload")]
    OutOfPayload { start: u64, len: u64 },
    /// Float signals must be exactly 32 or 64 bits.
    #[error("a {kind:?} signal must be {want} bits long, not {len}")]
    FloatLength { kind: ValueKind, want: u8, len: u64 },
    /// Factor is not finite (NaN or infinite) or offset is not finite.
    #[error("factor {factor} / offset {offset} must be finite")]
    BadScaling { factor: f64, offset: f64 },
}

/// Why a value could not be encoded. Nothing is written when an error is returned.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum EncodeError {
    /// NaN or infinite physical value.
    #[error("value {0} is not a finite number")]
    NotFinite(f64),
    /// Outside the DBC's [min|max] range.
    #[error("value {value} is outside the signal's range [{min}, {max}]")]
    OutOfRange { value: f64, min: f64, max: f64 },
    /// The raw value (after scaling and rounding) does not fit the bit field.
    #[error("value {value} needs raw {raw}, which does not fit in {len} bits ({kind:?})")]
    RawOutOfRange {
        value: f64,
        raw: f64,
        len: u8,
        kind: ValueKind,
    },
    /// Raw integer wider than the field.
    #[error("raw value {raw:#x} does not fit in {len} bits")]
    RawTooWide { raw: u64, len: u8 },
    /// The factor is zero, so no raw value maps to a given physical value.
    #[error("signal has factor 0; only its offset can be encoded")]
    ZeroFactor,
    /// The buffer is shorter than the signal's last byte.
    #[error("payload of {got} bytes is too short, the signal needs {needed}")]
    PayloadTooShort { needed: usize, got: usize },
}

/// A compiled signal layout with its scaling: decode and encode without allocation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SignalCodec {
    start_bit: u16,
    len: u8,
    order: ByteOrder,
    kind: ValueKind,
    factor: f64,
    offset: f64,
    min: f64,
    max: f64,
    /// First byte of the window.
    first: u8,
    /// One past the last byte of the window; also the minimum payload length.
    end: u8,
    /// Right shift applied to the assembled window to bring the LSB to bit 0.
    shift: u8,
    mask: u64,
    /// Fast path: the field lies in the 8 bytes from `base`, read as one
    /// `u64` (little- or big-endian) and shifted right by `shift64`.
    word: bool,
    base: u8,
    shift64: u8,
    /// Accepted physical range (DBC min/max with a relative tolerance; infinite if unbounded).
    phys_lo: f64,
    phys_hi: f64,
    /// Raw integer range: `raw_lo <= r < raw_hi`.
    raw_lo: f64,
    raw_hi: f64,
}

impl SignalCodec {
    /// Compiles a layout. `start_bit` uses DBC numbering (see the module
    /// docs); `min == max == 0` means unbounded, as in DBC files.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        start_bit: u64,
        len: u64,
        order: ByteOrder,
        kind: ValueKind,
        factor: f64,
        offset: f64,
        min: f64,
        max: f64,
    ) -> Result<SignalCodec, LayoutError> {
        if len == 0 || len > 64 {
            return Err(LayoutError::BadLength(len));
        }
        match kind {
            ValueKind::Float32 if len != 32 => {
                return Err(LayoutError::FloatLength {
                    kind,
                    want: 32,
                    len,
                })
            }
            ValueKind::Float64 if len != 64 => {
                return Err(LayoutError::FloatLength {
                    kind,
                    want: 64,
                    len,
                })
            }
            _ => {}
        }
        if !factor.is_finite() || !offset.is_finite() {
            return Err(LayoutError::BadScaling { factor, offset });
        }
        let total_bits = (MAX_PAYLOAD * 8) as u64;
        let out = LayoutError::OutOfPayload {
            start: start_bit,
            len,
        };
        if start_bit >= total_bits {
            return Err(out);
        }
        let (first, end, shift) = match order {
            ByteOrder::Intel => {
                // Bits start_bit .. start_bit+len-1, LSB first.
                let last_bit = start_bit + len - 1;
                if last_bit >= total_bits {
                    return Err(out);
                }
                let first = start_bit / 8;
                let end = last_bit / 8 + 1;
                (first, end, start_bit % 8)
            }
            ByteOrder::Motorola => {
                let msb_lin = (start_bit / 8) * 8 + 7 - start_bit % 8;
                let lsb_lin = msb_lin + len - 1;
                if lsb_lin >= total_bits {
                    return Err(out);
                }
                let first = msb_lin / 8;
                let end = lsb_lin / 8 + 1;
                // The window holds bytes first..end big-endian; its bit 0 is the
                // least significant bit of byte end-1, which is lin index end*8-1.
                (first, end, end * 8 - 1 - lsb_lin)
            }
        };
        let mask = if len == 64 {
            u64::MAX
        } else {
            (1u64 << len) - 1
        };
        let word = end - first <= 8;
        let base = end.saturating_sub(8);
        let shift64 = match order {
            _ if !word => 0,
            ByteOrder::Intel => start_bit - 8 * base,
            // Bit 0 of the big-endian word is the LSB of byte base+7.
            ByteOrder::Motorola => {
                (base + 8) * 8 - 1 - (start_bit / 8 * 8 + 7 - start_bit % 8 + len - 1)
            }
        };
        let (phys_lo, phys_hi) = if min == 0.0 && max == 0.0 {
            (f64::NEG_INFINITY, f64::INFINITY)
        } else {
            // A relative tolerance absorbs decimal-to-binary noise in values
            // computed as e.g. 0.1 * 4095.
            let tol = 1e-9 * min.abs().max(max.abs()).max(f64::MIN_POSITIVE);
            (min - tol, max + tol)
        };
        // 2^len as f64 is exact for len <= 64; the upper bound is exclusive.
        let (raw_lo, raw_hi) = match kind {
            ValueKind::Signed => (-(2f64.powi(len as i32 - 1)), 2f64.powi(len as i32 - 1)),
            _ => (0.0, 2f64.powi(len as i32)),
        };
        Ok(SignalCodec {
            word,
            base: base as u8,
            shift64: shift64 as u8,
            phys_lo,
            phys_hi,
            raw_lo,
            raw_hi,
            start_bit: start_bit as u16,
            len: len as u8,
            order,
            kind,
            factor,
            offset,
            min,
            max,
            first: first as u8,
            end: end as u8,
            shift: shift as u8,
            mask,
        })
    }

    /// DBC start bit.
    pub fn start_bit(&self) -> u16 {
        self.start_bit
    }
    /// Length in bits.
    pub fn len(&self) -> u8 {
        self.len
    }
    /// Always false: a signal has at least one bit (for clippy's `len` convention).
    pub fn is_empty(&self) -> bool {
        false
    }
    /// Byte order.
    pub fn byte_order(&self) -> ByteOrder {
        self.order
    }
    /// Raw value interpretation.
    pub fn kind(&self) -> ValueKind {
        self.kind
    }
    /// Scale factor.
    pub fn factor(&self) -> f64 {
        self.factor
    }
    /// Offset.
    pub fn offset(&self) -> f64 {
        self.offset
    }
    /// DBC minimum (0 together with max 0 means unbounded).
    pub fn min(&self) -> f64 {
        self.min
    }
    /// DBC maximum.
    pub fn max(&self) -> f64 {
        self.max
    }
    /// All-ones raw value of the field (SNA detection).
    pub fn raw_max(&self) -> u64 {
        self.mask
    }
    /// Minimum payload length in bytes that holds the whole signal.
    pub fn min_payload(&self) -> usize {
        self.end as usize
    }
    /// The payload bytes the field touches.
    pub fn byte_range(&self) -> std::ops::Range<usize> {
        self.first as usize..self.end as usize
    }
    /// True when min/max bound the physical value (not both zero).
    pub fn has_range(&self) -> bool {
        !(self.min == 0.0 && self.max == 0.0)
    }

    #[inline]
    fn window(&self, data: &[u8]) -> Option<u128> {
        let bytes = data.get(self.first as usize..self.end as usize)?;
        let mut w: u128 = 0;
        match self.order {
            ByteOrder::Intel => {
                for (i, &b) in bytes.iter().enumerate() {
                    w |= (b as u128) << (8 * i);
                }
            }
            ByteOrder::Motorola => {
                for &b in bytes {
                    w = (w << 8) | b as u128;
                }
            }
        }
        Some(w)
    }

    /// The 8-byte word of the fast path, if the payload holds it.
    #[inline(always)]
    fn word_bytes(&self, data: &[u8]) -> Option<[u8; 8]> {
        if !self.word {
            return None;
        }
        let b = self.base as usize;
        data.get(b..b + 8).map(|w| w.try_into().unwrap_or([0; 8]))
    }

    #[inline(always)]
    fn load(&self, w: [u8; 8]) -> u64 {
        match self.order {
            ByteOrder::Intel => u64::from_le_bytes(w),
            ByteOrder::Motorola => u64::from_be_bytes(w),
        }
    }

    /// Raw bits of the field, zero-extended; `None` if the payload is too short.
    #[inline(always)]
    pub fn decode_raw(&self, data: &[u8]) -> Option<u64> {
        if let Some(w) = self.word_bytes(data) {
            return Some((self.load(w) >> self.shift64) & self.mask);
        }
        self.decode_raw_bytes(data)
    }

    /// The byte-loop path of `decode_raw` (short payloads, 9-byte fields).
    #[inline(never)]
    fn decode_raw_bytes(&self, data: &[u8]) -> Option<u64> {
        Some(((self.window(data)? >> self.shift) as u64) & self.mask)
    }

    /// The raw value as a number: sign-extended for signed fields, reinterpreted
    /// for float fields, before factor and offset.
    #[inline]
    pub fn raw_value(&self, raw: u64) -> f64 {
        match self.kind {
            ValueKind::Unsigned => raw as f64,
            ValueKind::Signed => sign_extend(raw, self.len) as f64,
            ValueKind::Float32 => f32::from_bits(raw as u32) as f64,
            ValueKind::Float64 => f64::from_bits(raw),
        }
    }

    /// Physical value `raw * factor + offset`; `None` if the payload is too short.
    #[inline]
    pub fn decode(&self, data: &[u8]) -> Option<f64> {
        let raw = self.decode_raw(data)?;
        Some(self.raw_value(raw) * self.factor + self.offset)
    }

    /// The physical value as an exact integer, when the field is an integer
    /// and factor and offset are whole numbers (so that 64-bit raw values are
    /// not rounded through `f64`). `None` otherwise or if the payload is too short.
    pub fn decode_exact_int(&self, data: &[u8]) -> Option<i128> {
        if !self.is_integer_scaled() {
            return None;
        }
        let raw = self.decode_raw(data)?;
        let r: i128 = match self.kind {
            ValueKind::Unsigned => raw as i128,
            _ => sign_extend(raw, self.len) as i128,
        };
        r.checked_mul(self.factor as i128)?
            .checked_add(self.offset as i128)
    }

    /// True for integer fields with whole-number factor and offset of
    /// magnitude below 2^63 (their physical values are integers).
    pub fn is_integer_scaled(&self) -> bool {
        let whole = |x: f64| x.fract() == 0.0 && x.abs() < 9.2e18;
        matches!(self.kind, ValueKind::Unsigned | ValueKind::Signed)
            && whole(self.factor)
            && whole(self.offset)
    }

    /// Writes raw bits into the field, leaving all other bits untouched.
    #[inline(always)]
    pub fn encode_raw(&self, data: &mut [u8], raw: u64) -> Result<(), EncodeError> {
        if raw & !self.mask != 0 {
            return Err(EncodeError::RawTooWide { raw, len: self.len });
        }
        self.write_field(data, raw)
    }

    /// `encode_raw` for a raw value known to fit the field.
    #[inline(always)]
    fn write_field(&self, data: &mut [u8], raw: u64) -> Result<(), EncodeError> {
        if self.word {
            let b = self.base as usize;
            if let Some(bytes) = data.get_mut(b..b + 8) {
                let w: [u8; 8] = (&*bytes).try_into().unwrap_or([0; 8]);
                let m = self.mask << self.shift64;
                let v = (self.load(w) & !m) | (raw << self.shift64);
                bytes.copy_from_slice(&match self.order {
                    ByteOrder::Intel => v.to_le_bytes(),
                    ByteOrder::Motorola => v.to_be_bytes(),
                });
                return Ok(());
            }
        }
        self.encode_raw_bytes(data, raw)
    }

    /// The byte-loop path of `encode_raw` (short payloads, 9-byte fields).
    #[inline(never)]
    fn encode_raw_bytes(&self, data: &mut [u8], raw: u64) -> Result<(), EncodeError> {
        let got = data.len();
        let bytes = data.get_mut(self.first as usize..self.end as usize).ok_or(
            EncodeError::PayloadTooShort {
                needed: self.end as usize,
                got,
            },
        )?;
        let field_mask = (self.mask as u128) << self.shift;
        let value = (raw as u128) << self.shift;
        let n = bytes.len();
        for (i, b) in bytes.iter_mut().enumerate() {
            // Window bit offset of this byte's least significant bit.
            let pos = match self.order {
                ByteOrder::Intel => 8 * i,
                ByteOrder::Motorola => 8 * (n - 1 - i),
            };
            let m = (field_mask >> pos) as u8;
            let v = (value >> pos) as u8;
            *b = (*b & !m) | (v & m);
        }
        Ok(())
    }

    /// Raw bits for a physical value: checks finiteness and the DBC range,
    /// rounds to the nearest raw step, refuses anything the field cannot hold.
    #[inline]
    pub fn physical_to_raw(&self, physical: f64) -> Result<u64, EncodeError> {
        if !physical.is_finite() {
            return Err(EncodeError::NotFinite(physical));
        }
        if physical < self.phys_lo || physical > self.phys_hi {
            return Err(EncodeError::OutOfRange {
                value: physical,
                min: self.min,
                max: self.max,
            });
        }
        if self.factor == 0.0 {
            return Err(EncodeError::ZeroFactor);
        }
        let scaled = (physical - self.offset) / self.factor;
        let bad = |raw: f64| EncodeError::RawOutOfRange {
            value: physical,
            raw,
            len: self.len,
            kind: self.kind,
        };
        match self.kind {
            ValueKind::Float32 => {
                let f = scaled as f32;
                if !f.is_finite() {
                    return Err(bad(scaled));
                }
                Ok(f.to_bits() as u64)
            }
            ValueKind::Float64 => {
                if !scaled.is_finite() {
                    return Err(bad(scaled));
                }
                Ok(scaled.to_bits())
            }
            ValueKind::Unsigned => {
                let r = round_half_away(scaled);
                if !(r >= self.raw_lo && r < self.raw_hi) {
                    return Err(bad(r));
                }
                Ok(r as u64)
            }
            ValueKind::Signed => {
                let r = round_half_away(scaled);
                if !(r >= self.raw_lo && r < self.raw_hi) {
                    return Err(bad(r));
                }
                Ok((r as i64 as u64) & self.mask)
            }
        }
    }

    /// Encodes a physical value (see [`SignalCodec::physical_to_raw`]) into
    /// the field; on error nothing is written.
    #[inline]
    pub fn encode(&self, data: &mut [u8], physical: f64) -> Result<(), EncodeError> {
        let raw = self.physical_to_raw(physical)?;
        // physical_to_raw only returns values within the field's width.
        self.write_field(data, raw)
    }
}

/// Rounds half away from zero, like `f64::round`, but inline: without SSE4.1
/// in the target baseline `round` is a libm call, which doubled the cost of
/// encoding a command frame. Exact: the fraction `x - trunc(x)` is computed
/// without rounding error, and beyond 2^52 every f64 is already an integer.
#[inline(always)]
fn round_half_away(x: f64) -> f64 {
    if x.abs() < 4_503_599_627_370_496.0 {
        let i = x as i64;
        let frac = x - i as f64;
        (i + (frac >= 0.5) as i64 - (frac <= -0.5) as i64) as f64
    } else {
        x
    }
}

/// Two's-complement sign extension of the low `len` bits.
#[inline]
fn sign_extend(raw: u64, len: u8) -> i64 {
    let unused = 64 - len as u32;
    ((raw << unused) as i64) >> unused
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(start: u64, len: u64, order: ByteOrder, kind: ValueKind) -> SignalCodec {
        SignalCodec::new(start, len, order, kind, 1.0, 0.0, 0.0, 0.0).unwrap()
    }

    #[test]
    fn intel_wheel_speed_vectors() {
        // WHL_SPD_FL 0|15@1+ (0.01,0): raw 10000 = 0x2710 in bits 0..14:
        //   byte0 = 0x10, byte1 bits 0..6 = 0x27 (0b010_0111).
        // WHL_SPD_FR 15|15@1+: raw 1 puts a 1 in bit 15 = byte1 bit 7:
        //   byte1 = 0x80 | 0x27 = 0xA7.
        // WHL_SPD_ALIVE 60|4@1+: raw 0xA in bits 60..63 = byte7 bits 4..7: byte7 = 0xA0.
        let data = [0x10, 0xA7, 0, 0, 0, 0, 0, 0xA0];
        let speed = |start| {
            let (o, k) = (ByteOrder::Intel, ValueKind::Unsigned);
            SignalCodec::new(start, 15, o, k, 0.01, 0.0, 0.0, 327.66).unwrap()
        };
        let (fl, fr) = (speed(0), speed(15));
        let alive = c(60, 4, ByteOrder::Intel, ValueKind::Unsigned);
        assert_eq!(fl.decode_raw(&data), Some(0x2710));
        assert!((fl.decode(&data).unwrap() - 100.0).abs() < 1e-12);
        assert_eq!(fr.decode_raw(&data), Some(1));
        assert_eq!(alive.decode_raw(&data), Some(0xA));
        let mut out = [0u8; 8];
        fl.encode(&mut out, 100.0).unwrap();
        fr.encode(&mut out, 0.01).unwrap();
        alive.encode_raw(&mut out, 0xA).unwrap();
        assert_eq!(out, data);
    }

    #[test]
    fn intel_signed_across_bytes() {
        // 12|12@1-: bits 12..23 = byte1 high nibble (raw bits 0..3) and byte2 (raw bits 4..11).
        // -2 as 12 bits = 0xFFE: byte1 high nibble = 0xE, byte2 = 0xFF.
        let s = c(12, 12, ByteOrder::Intel, ValueKind::Signed);
        let data = [0x00, 0xE0, 0xFF];
        assert_eq!(s.decode_raw(&data), Some(0xFFE));
        assert_eq!(s.decode(&data), Some(-2.0));
        let mut out = [0x5A, 0x05, 0x00];
        s.encode(&mut out, -2.0).unwrap();
        // Neighbouring bits (byte0, byte1 low nibble) are preserved.
        assert_eq!(out, [0x5A, 0xE5, 0xFF]);
    }

    #[test]
    fn motorola_vectors() {
        // 7|16@0+: MSB is byte0 bit7, continues through byte0 then byte1: raw = b0<<8 | b1.
        let s = c(7, 16, ByteOrder::Motorola, ValueKind::Unsigned);
        assert_eq!(s.decode_raw(&[0x12, 0x34]), Some(0x1234));
        // 3|12@0+: MSB byte0 bit3; bits byte0 3..0 (4 bits) then byte1 7..0:
        // raw = (b0 & 0x0F) << 8 | b1 = 0xB << 8 | 0xCD = 0xBCD.
        let s = c(3, 12, ByteOrder::Motorola, ValueKind::Unsigned);
        assert_eq!(s.decode_raw(&[0xAB, 0xCD]), Some(0xBCD));
        let mut out = [0xA0, 0x00];
        s.encode_raw(&mut out, 0xBCD).unwrap();
        assert_eq!(out, [0xAB, 0xCD]);
        // 12|6@0-: MSB byte1 bit4; byte1 bits 4..0 (5 bits) then byte2 bit 7:
        // b1 = 0b0001_0110 gives 10110, b2 = 0b1000_0000 gives 1 -> 0b101101 = 45,
        // as signed 6-bit: 45 - 64 = -19.
        let s = c(12, 6, ByteOrder::Motorola, ValueKind::Signed);
        let data = [0x00, 0b0001_0110, 0b1000_0000];
        assert_eq!(s.decode_raw(&data), Some(45));
        assert_eq!(s.decode(&data), Some(-19.0));
        let mut out = [0xFF, 0xE9, 0x7F];
        s.encode(&mut out, -19.0).unwrap();
        assert_eq!(out, [0xFF, 0xF6, 0xFF]);
        assert_eq!(s.min_payload(), 3);
        // The same vectors in 8-byte payloads take the u64-word path.
        let mut d8 = [0u8; 8];
        d8[..3].copy_from_slice(&data);
        assert_eq!(s.decode(&d8), Some(-19.0));
        let mut o8 = [0xFF, 0xE9, 0x7F, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF];
        s.encode(&mut o8, -19.0).unwrap();
        assert_eq!(o8, [0xFF, 0xF6, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF]);
        let s = c(3, 12, ByteOrder::Motorola, ValueKind::Unsigned);
        assert_eq!(s.decode_raw(&[0xAB, 0xCD, 0, 0, 0, 0, 0, 0]), Some(0xBCD));
        // 63|8@0+: MSB byte7 bit7 -> raw is byte 7.
        let s = c(63, 8, ByteOrder::Motorola, ValueKind::Unsigned);
        assert_eq!(s.decode_raw(&[0, 0, 0, 0, 0, 0, 0, 0x5C]), Some(0x5C));
    }

    #[test]
    fn sixty_four_bit_and_floats() {
        // Intel 4|64 spans 9 bytes: raw bit k is payload bit 4+k.
        let s = c(4, 64, ByteOrder::Intel, ValueKind::Unsigned);
        let mut d = [0u8; 9];
        s.encode_raw(&mut d, u64::MAX).unwrap();
        assert_eq!(d, [0xF0, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0x0F]);
        assert_eq!(s.decode_raw(&d), Some(u64::MAX));
        // Motorola float32 7|32@0: bytes 0..3 big-endian; 1.5f32 = 0x3FC00000.
        let f = c(7, 32, ByteOrder::Motorola, ValueKind::Float32);
        assert_eq!(f.decode(&[0x3F, 0xC0, 0, 0]), Some(1.5));
        // Intel float64 0|64@1: 1.0 = 0x3FF0_0000_0000_0000 little-endian.
        let f = c(0, 64, ByteOrder::Intel, ValueKind::Float64);
        assert_eq!(f.decode(&[0, 0, 0, 0, 0, 0, 0xF0, 0x3F]), Some(1.0));
        assert!(SignalCodec::new(
            0,
            16,
            ByteOrder::Intel,
            ValueKind::Float32,
            1.0,
            0.0,
            0.0,
            0.0
        )
        .is_err());
    }

    #[test]
    fn encode_rounds_and_refuses() {
        let p = SignalCodec::new(
            0,
            12,
            ByteOrder::Intel,
            ValueKind::Unsigned,
            0.1,
            0.0,
            0.0,
            409.5,
        )
        .unwrap();
        let mut d = [0u8; 2];
        p.encode(&mut d, 12.34).unwrap(); // 123.4 -> 123
        assert_eq!(p.decode_raw(&d), Some(123));
        p.encode(&mut d, 12.36).unwrap(); // 123.6 -> 124
        assert_eq!(p.decode_raw(&d), Some(124));
        assert!(matches!(
            p.encode(&mut d, 409.6),
            Err(EncodeError::OutOfRange { .. })
        ));
        assert!(matches!(
            p.encode(&mut d, -0.1),
            Err(EncodeError::OutOfRange { .. })
        ));
        assert!(matches!(
            p.encode(&mut d, f64::NAN),
            Err(EncodeError::NotFinite(_))
        ));
        assert_eq!(p.decode_raw(&d), Some(124), "failed encodes write nothing");
        // Unbounded (0|0) field: the raw range still applies, no wrap.
        let u = c(0, 4, ByteOrder::Intel, ValueKind::Unsigned);
        assert!(matches!(
            u.encode(&mut d, 16.0),
            Err(EncodeError::RawOutOfRange { .. })
        ));
        u.encode(&mut d, 15.4).unwrap();
        assert_eq!(u.decode_raw(&d), Some(15));
        let s = c(0, 4, ByteOrder::Intel, ValueKind::Signed);
        assert!(s.encode(&mut d, -8.0).is_ok());
        assert!(s.encode(&mut d, -9.0).is_err());
        assert!(s.encode(&mut d, 8.0).is_err());
        assert!(matches!(
            u.encode_raw(&mut d, 16),
            Err(EncodeError::RawTooWide { .. })
        ));
        assert!(matches!(
            p.encode(&mut [0u8; 1], 1.0),
            Err(EncodeError::PayloadTooShort { .. })
        ));
        assert_eq!(p.decode(&[0u8; 1]), None);
    }

    #[test]
    fn rounding_matches_std() {
        for x in [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.5,
            -1.5,
            2.5,
            0.49999999999999994,
            -0.49999999999999994,
            123.4,
            123.6,
            -123.5,
            4503599627370495.5,
            4503599627370497.0,
            1e300,
            -1e300,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ] {
            assert_eq!(round_half_away(x), x.round(), "{x}");
        }
    }

    proptest::proptest! {
        #[test]
        fn rounding_matches_std_random(x in proptest::num::f64::NORMAL | proptest::num::f64::SUBNORMAL | proptest::num::f64::ZERO,
                                       small in -1e6f64..1e6) {
            proptest::prop_assert_eq!(round_half_away(x), x.round());
            proptest::prop_assert_eq!(round_half_away(small), small.round());
        }
    }

    #[test]
    fn layout_errors() {
        let e = |s, l, o| SignalCodec::new(s, l, o, ValueKind::Unsigned, 1.0, 0.0, 0.0, 0.0);
        assert_eq!(e(0, 0, ByteOrder::Intel), Err(LayoutError::BadLength(0)));
        assert_eq!(e(0, 65, ByteOrder::Intel), Err(LayoutError::BadLength(65)));
        assert!(e(505, 8, ByteOrder::Intel).is_err()); // 505..512
        assert!(e(504, 8, ByteOrder::Intel).is_ok());
        // Motorola 504|8: MSB is byte63 bit 0 -> lin 511, LSB would be lin 518.
        assert!(e(504, 8, ByteOrder::Motorola).is_err());
        assert!(e(511, 8, ByteOrder::Motorola).is_ok());
    }
}
