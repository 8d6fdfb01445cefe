//! The one frame type used across absd.
//!
//! Why our own type: the codec, the supervisor and the in-memory test bus must
//! handle classic and CAN FD payloads (up to 64 bytes) the same way, without
//! allocating, and without depending on the kernel's socket types. The type
//! implements `embedded_can::Frame`, so anything written against that trait
//! (including socketcan's frames, converted at the I/O edge) interoperates.

use embedded_can::{ExtendedId, Id, StandardId};

/// Largest payload of a CAN FD frame.
pub const MAX_PAYLOAD: usize = 64;

/// Payload lengths a CAN FD frame may have.
const FD_LENGTHS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// A classic or FD data frame (or a classic remote frame), stored inline.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Frame {
    id: Id,
    len: u8,
    fd: bool,
    remote: bool,
    data: [u8; MAX_PAYLOAD],
}

impl Frame {
    /// A data frame. Payloads over 8 bytes make an FD frame; lengths that FD
    /// cannot carry (e.g. 9) or over 64 bytes give `None`.
    pub fn data_frame(id: impl Into<Id>, payload: &[u8]) -> Option<Self> {
        let len = payload.len();
        if len > 8 && !FD_LENGTHS.contains(&len) {
            return None;
        }
        let mut data = [0u8; MAX_PAYLOAD];
        data[..len].copy_from_slice(payload);
        Some(Frame {
            id: id.into(),
            len: len as u8,
            fd: len > 8,
            remote: false,
            data,
        })
    }

    /// An FD frame even when the payload is 8 bytes or less.
    pub fn fd_frame(id: impl Into<Id>, payload: &[u8]) -> Option<Self> {
        let mut f = Self::data_frame(id, payload)?;
        if !FD_LENGTHS.contains(&payload.len()) {
            return None;
        }
        f.fd = true;
        Some(f)
    }

    /// True for CAN FD frames.
    pub fn is_fd(&self) -> bool {
        self.fd
    }

    /// The identifier as a raw number, without the extended flag.
    pub fn raw_id(&self) -> u32 {
        raw_id(self.id)
    }

    /// Mutable payload, for encoders that fill a frame in place.
    pub fn data_mut(&mut self) -> &mut [u8] {
        &mut self.data[..self.len as usize]
    }
}

/// The numeric value of an identifier, without the extended flag.
pub fn raw_id(id: Id) -> u32 {
    match id {
        Id::Standard(s) => s.as_raw() as u32,
        Id::Extended(e) => e.as_raw(),
    }
}

/// Builds an identifier from a raw number; `None` if out of range.
pub fn make_id(raw: u32, extended: bool) -> Option<Id> {
    if extended {
        ExtendedId::new(raw).map(Id::Extended)
    } else {
        u16::try_from(raw)
            .ok()
            .and_then(StandardId::new)
            .map(Id::Standard)
    }
}

impl embedded_can::Frame for Frame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        Self::data_frame(id, data)
    }

    fn new_remote(id: impl Into<Id>, dlc: usize) -> Option<Self> {
        if dlc > 8 {
            return None;
        }
        Some(Frame {
            id: id.into(),
            len: dlc as u8,
            fd: false,
            remote: true,
            data: [0; MAX_PAYLOAD],
        })
    }

    fn is_extended(&self) -> bool {
        matches!(self.id, Id::Extended(_))
    }

    fn is_remote_frame(&self) -> bool {
        self.remote
    }

    fn id(&self) -> Id {
        self.id
    }

    fn dlc(&self) -> usize {
        self.len as usize
    }

    fn data(&self) -> &[u8] {
        if self.remote {
            &[]
        } else {
            &self.data[..self.len as usize]
        }
    }
}

impl core::fmt::Debug for Frame {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        use embedded_can::Frame as _;
        let width = if self.is_extended() { 8 } else { 3 };
        write!(
            f,
            "{:0width$X}{}",
            self.raw_id(),
            if self.fd { "##" } else { "#" }
        )?;
        for b in self.data() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use embedded_can::Frame as _;

    #[test]
    fn classic_and_fd_lengths() {
        let id = make_id(0x123, false).unwrap();
        assert!(!Frame::data_frame(id, &[1; 8]).unwrap().is_fd());
        assert!(Frame::data_frame(id, &[1; 12]).unwrap().is_fd());
        assert!(Frame::data_frame(id, &[1; 9]).is_none());
        assert!(Frame::data_frame(id, &[1; 65]).is_none());
        assert_eq!(
            Frame::data_frame(id, &[1, 2, 3]).unwrap().data(),
            &[1, 2, 3]
        );
    }

    #[test]
    fn ids_round_trip() {
        assert_eq!(raw_id(make_id(0x7FF, false).unwrap()), 0x7FF);
        assert!(make_id(0x800, false).is_none());
        assert_eq!(raw_id(make_id(0x1FFF_FFFF, true).unwrap()), 0x1FFF_FFFF);
        assert!(make_id(0x2000_0000, true).is_none());
        let f = Frame::data_frame(make_id(0x18DAF110, true).unwrap(), &[0xDE, 0xAD]).unwrap();
        assert!(f.is_extended());
        assert_eq!(format!("{f:?}"), "18DAF110#DEAD");
    }
}
