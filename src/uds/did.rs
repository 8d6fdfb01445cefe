//! The data identifiers (DIDs) of ReadDataByIdentifier (0x22) and of the
//! freeze-frame records (0x19 0x04), as a table: number, length, layout.
//!
//! Why these encodings: the live values use the freeze frame's fixed point
//! (`diag::memory::FreezeFrame`: mm/s, 1e-4, 0.01 bar, as signed 32-bit
//! big-endian), so a snapshot record reads back exactly what the memory
//! stored and a live DID and a snapshot DID of the same number decode with
//! the same codec in a tester. "Not available" (NaN, or a value outside
//! i32 after scaling) is `0x7FFFFFFF`, the customary all-but-sign-bit
//! pattern; a stored value of exactly `i32::MAX` is sent as `0x7FFFFFFE`.
//! Unknown `u8`/`u64` values are all ones. Numbers: 0xF195 and 0xF197 are
//! ISO 14229-1's standard identification DIDs; the others are in the range
//! ISO 14229-1 leaves to the system supplier (0xFD00-0xFEFF).

use super::{Identity, LiveData};
use crate::diag::memory::{FreezeFrame, LiveValues};

/// Longest text or byte string sent in one DID.
pub const MAX_TEXT: usize = 64;
/// The "not available" pattern of a signed 32-bit value.
pub const NOT_AVAILABLE_I32: u32 = 0x7FFF_FFFF;

pub const SOFTWARE_VERSION: u16 = 0xF195;
pub const SYSTEM_NAME: u16 = 0xF197;
pub const WHEEL_SPEEDS: u16 = 0xFD00;
pub const REFERENCE_SPEED: u16 = 0xFD01;
pub const SLIP: u16 = 0xFD02;
pub const MU_HAT: u16 = 0xFD03;
pub const COMMAND_PRESSURE: u16 = 0xFD04;
pub const DRIVER_PRESSURE: u16 = 0xFD05;
pub const ABS_MODE: u16 = 0xFD06;
pub const FAULT_BITS: u16 = 0xFD07;
pub const COUNTERS: u16 = 0xFD08;
pub const CONFIG_DIGEST: u16 = 0xFD10;

/// One row of the table.
#[derive(Clone, Copy, Debug)]
pub struct DidInfo {
    pub id: u16,
    pub name: &'static str,
    /// Data length in bytes; `None`: variable (text, digest).
    pub len: Option<usize>,
    /// Byte layout and scaling, as docs/uds.md gives it.
    pub layout: &'static str,
}

/// Every DID the server reads, in number order.
pub const DIDS: &[DidInfo] = &[
    DidInfo {
        id: SOFTWARE_VERSION,
        name: "systemSupplierECUSoftwareVersionNumber",
        len: None,
        layout: "ASCII, the backend's version string (absd's crate version), at most 64 bytes",
    },
    DidInfo {
        id: SYSTEM_NAME,
        name: "systemNameOrEngineType",
        len: Some(4),
        layout: "ASCII `absd`",
    },
    DidInfo {
        id: WHEEL_SPEEDS,
        name: "wheel speeds FL, FR, RL, RR",
        len: Some(16),
        layout: "4 x i32 BE, mm/s",
    },
    DidInfo {
        id: REFERENCE_SPEED,
        name: "reference speed",
        len: Some(4),
        layout: "i32 BE, mm/s",
    },
    DidInfo {
        id: SLIP,
        name: "slip FL, FR, RL, RR",
        len: Some(16),
        layout: "4 x i32 BE, 1e-4",
    },
    DidInfo {
        id: MU_HAT,
        name: "friction estimate mu-hat FL, FR, RL, RR",
        len: Some(16),
        layout: "4 x i32 BE, 1e-4",
    },
    DidInfo {
        id: COMMAND_PRESSURE,
        name: "commanded pressure FL, FR, RL, RR",
        len: Some(16),
        layout: "4 x i32 BE, 0.01 bar",
    },
    DidInfo {
        id: DRIVER_PRESSURE,
        name: "driver pressure",
        len: Some(4),
        layout: "i32 BE, 0.01 bar",
    },
    DidInfo {
        id: ABS_MODE,
        name: "ABS mode",
        len: Some(1),
        layout: "u8, ABS_MODE; 0xFF unknown",
    },
    DidInfo {
        id: FAULT_BITS,
        name: "supervisor fault bits",
        len: Some(8),
        layout: "u64 BE; all ones unknown",
    },
    DidInfo {
        id: COUNTERS,
        name: "loop counters",
        len: Some(40),
        layout:
            "5 x u64 BE: steps, overruns, commands sent, TX errors, RX rejected; all ones unknown",
    },
    DidInfo {
        id: CONFIG_DIGEST,
        name: "configuration digest",
        len: None,
        layout: "bytes, the backend's digest of the configuration in force, at most 64 bytes",
    },
];

/// The DIDs a freeze-frame record carries (0x19 0x04), in this order.
pub const SNAPSHOT_DIDS: [u16; 7] = [
    REFERENCE_SPEED,
    WHEEL_SPEEDS,
    SLIP,
    MU_HAT,
    COMMAND_PRESSURE,
    DRIVER_PRESSURE,
    ABS_MODE,
];

/// The row of `id`.
pub fn info(id: u16) -> Option<&'static DidInfo> {
    DIDS.iter().find(|d| d.id == id)
}

fn put_i32(out: &mut Vec<u8>, v: Option<i32>) {
    let raw = match v {
        None => NOT_AVAILABLE_I32,
        Some(i32::MAX) => NOT_AVAILABLE_I32 - 1,
        Some(x) => x as u32,
    };
    out.extend_from_slice(&raw.to_be_bytes());
}

fn put_text(out: &mut Vec<u8>, b: &[u8]) {
    out.extend_from_slice(&b[..b.len().min(MAX_TEXT)]);
}

/// The live values in the freeze frame's fixed point.
pub fn fixed(live: &LiveData) -> FreezeFrame {
    FreezeFrame::capture(&LiveValues {
        v_ref_mps: live.v_ref_mps,
        wheel_mps: live.wheel_mps,
        slip: live.slip,
        mu_hat: live.mu_hat,
        command_bar: live.command_bar,
        driver_bar: live.driver_bar,
        mode: live.mode,
    })
}

/// Appends the data of a DID the freeze frame carries; false for any other.
pub fn put_frame(out: &mut Vec<u8>, id: u16, f: &FreezeFrame) -> bool {
    match id {
        WHEEL_SPEEDS => f.wheel_mm_s.iter().for_each(|&v| put_i32(out, v)),
        REFERENCE_SPEED => put_i32(out, f.v_ref_mm_s),
        SLIP => f.slip_e4.iter().for_each(|&v| put_i32(out, v)),
        MU_HAT => f.mu_e4.iter().for_each(|&v| put_i32(out, v)),
        COMMAND_PRESSURE => f.command_cbar.iter().for_each(|&v| put_i32(out, v)),
        DRIVER_PRESSURE => put_i32(out, f.driver_cbar),
        ABS_MODE => out.push(f.mode),
        _ => return false,
    }
    true
}

/// Appends the data of `id` (without the DID itself); false when the DID is
/// not in the table.
pub fn put(out: &mut Vec<u8>, id: u16, live: &LiveData, identity: &Identity) -> bool {
    match id {
        SOFTWARE_VERSION => put_text(out, identity.software_version.as_bytes()),
        SYSTEM_NAME => out.extend_from_slice(b"absd"),
        FAULT_BITS => out.extend_from_slice(&live.fault_bits.to_be_bytes()),
        COUNTERS => {
            for c in [
                live.steps,
                live.overruns,
                live.commands_sent,
                live.tx_errors,
                live.rx_rejected,
            ] {
                out.extend_from_slice(&c.to_be_bytes());
            }
        }
        CONFIG_DIGEST => put_text(out, &identity.config_digest),
        _ => return put_frame(out, id, &fixed(live)),
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixed_lengths_match_the_table() {
        let live = LiveData::unknown();
        let id = Identity {
            software_version: "x".into(),
            config_digest: vec![1, 2],
        };
        for d in DIDS {
            let mut out = Vec::new();
            assert!(put(&mut out, d.id, &live, &id), "{:04X}", d.id);
            if let Some(n) = d.len {
                assert_eq!(out.len(), n, "DID {:04X}", d.id);
            }
        }
        let mut out = Vec::new();
        assert!(!put(&mut out, 0xFD09, &live, &id));
        assert!(out.is_empty());
    }

    #[test]
    fn scaling_and_not_available() {
        let mut live = LiveData::unknown();
        live.wheel_mps = [1.0, -0.5, f64::NAN, 3e9];
        let mut out = Vec::new();
        assert!(put(
            &mut out,
            WHEEL_SPEEDS,
            &live,
            &Identity {
                software_version: String::new(),
                config_digest: vec![],
            }
        ));
        // 1000 mm/s, -500 mm/s (two's complement), NaN and 3e12 mm/s (outside i32): 0x7FFFFFFF.
        assert_eq!(
            out,
            [
                0x00, 0x00, 0x03, 0xE8, 0xFF, 0xFF, 0xFE, 0x0C, 0x7F, 0xFF, 0xFF, 0xFF, 0x7F, 0xFF,
                0xFF, 0xFF
            ]
        );
        let f = FreezeFrame {
            driver_cbar: Some(i32::MAX),
            ..FreezeFrame::default()
        };
        let mut out = Vec::new();
        assert!(put_frame(&mut out, DRIVER_PRESSURE, &f));
        assert_eq!(out, [0x7F, 0xFF, 0xFF, 0xFE]);
    }
}
