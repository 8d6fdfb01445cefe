//! An AUTOSAR SecOC-style authentication profile: AES-128-CMAC over the data
//! ID, the payload and a 64-bit freshness value, the MAC and the freshness
//! value carried truncated in signals the DBC marks (`AbsE2eRole`
//! "SecOcMac" / "SecOcFreshness", message attribute `AbsSecOcDataId`).
//!
//! What is authenticated, byte for byte (tests/BUS-CONTRACT.md has the same):
//!
//! ```text
//! MAC = CMAC-AES-128(key, data_id as 2 bytes big-endian
//!                         ++ payload with the MAC and CRC fields zeroed
//!                         ++ freshness value as 8 bytes big-endian)
//! ```
//! truncated to the MAC signal's length (the most significant bits of the
//! CMAC, as an unsigned raw value), and the freshness signal carries the
//! value's low bits. Why these choices:
//! - the *full* freshness value goes into the MAC, so a recorded frame
//!   replayed later fails even when its truncated bits come round again;
//! - the CRC field is zeroed because the CRC is computed last, over the MAC
//!   (a corrupted frame fails the cheap CRC before the CMAC is computed);
//! - a separate data ID per message (16 bits, AUTOSAR's width) makes a frame
//!   copied onto another identifier fail, like the CRC's data ID does.
//!
//! Freshness: the receiver reconstructs the full value from its last
//! accepted one and the transmitted bits, accepts only values newer than it
//! and at most `window` ahead, and keeps it for its lifetime (never reset on
//! silence: a sender that was silenced could otherwise be replayed). Limits:
//! on its first frame the receiver takes the transmitted bits as the whole
//! value (a sender whose counter has passed 2^bits cannot be synchronised
//! without a freshness-sync message, which this profile does not have), and
//! a sender must never restart its counter.
//!
//! The CMAC state is keyed once ([`Authenticator::new`]) and cloned per
//! frame: no allocation and one AES key schedule per start, not per frame.

use crate::dbc::{SecOcSpec, SignalCodec};
use aes::Aes128;
use cmac::{Cmac, Mac};
use std::path::{Path, PathBuf};

/// Largest key file (hex text with a newline, or 16 raw bytes).
const KEY_FILE_MAX_BYTES: u64 = 256;

/// A 128-bit key. Deliberately not `Debug`-printable with its bytes.
#[derive(Clone, Copy)]
pub struct SecOcKey([u8; 16]);

impl std::fmt::Debug for SecOcKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SecOcKey(<redacted>)")
    }
}

impl SecOcKey {
    pub fn from_bytes(b: [u8; 16]) -> Self {
        SecOcKey(b)
    }

    /// The key's bytes, for another AES-128-CMAC user in the crate (the UDS
    /// server's SecurityAccess keys: `uds::server`). Crate-private so that
    /// key material does not leave the library.
    pub(crate) fn as_bytes(&self) -> &[u8; 16] {
        &self.0
    }
}

/// Where the key comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum KeySource {
    /// A file (mode must not give any access to others).
    File(PathBuf),
    /// A systemd credential: `$CREDENTIALS_DIRECTORY/NAME` (`LoadCredential=`).
    Credential(String),
}

/// Why a key could not be had. Never contains key material.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    #[error("{path}: {source}")]
    Read {
        path: String,
        source: crate::files::ReadError,
    },
    #[error("{path}: readable or writable by others (mode {mode:o}); `chmod o-rwx` it or use a systemd credential")]
    WorldAccessible { path: String, mode: u32 },
    #[error("{path}: not a key: 32 hexadecimal digits (optionally followed by a newline) or 16 raw bytes expected")]
    Format { path: String },
    #[error(
        "credential `{name}`: $CREDENTIALS_DIRECTORY is not set (LoadCredential= in the unit)"
    )]
    NoCredentialsDirectory { name: String },
    #[error("credential name `{0}` must be a plain file name")]
    BadCredentialName(String),
}

/// Reads the key. The file must be a regular file without permissions for
/// others; its contents never appear in an error.
pub fn load_key(src: &KeySource) -> Result<SecOcKey, KeyError> {
    let path = match src {
        KeySource::File(p) => p.clone(),
        KeySource::Credential(name) => {
            if name.is_empty() || name.contains('/') || name == "." || name == ".." {
                return Err(KeyError::BadCredentialName(name.clone()));
            }
            let dir = std::env::var_os("CREDENTIALS_DIRECTORY")
                .ok_or_else(|| KeyError::NoCredentialsDirectory { name: name.clone() })?;
            Path::new(&dir).join(name)
        }
    };
    let shown = path.display().to_string();
    let bytes =
        crate::files::read_regular(&path, KEY_FILE_MAX_BYTES).map_err(|source| KeyError::Read {
            path: shown.clone(),
            source,
        })?;
    {
        use std::os::unix::fs::MetadataExt;
        let mode = std::fs::metadata(&path)
            .map_err(|e| KeyError::Read {
                path: shown.clone(),
                source: e.into(),
            })?
            .mode();
        if mode & 0o007 != 0 {
            return Err(KeyError::WorldAccessible {
                path: shown,
                mode: mode & 0o7777,
            });
        }
    }
    parse_key(&bytes).ok_or(KeyError::Format { path: shown })
}

fn parse_key(b: &[u8]) -> Option<SecOcKey> {
    let text = std::str::from_utf8(b).ok().map(str::trim_end);
    if let Some(t) = text.filter(|t| t.len() == 32) {
        let mut k = [0u8; 16];
        for (i, out) in k.iter_mut().enumerate() {
            *out = u8::from_str_radix(t.get(2 * i..2 * i + 2)?, 16).ok()?;
        }
        return Some(SecOcKey(k));
    }
    <[u8; 16]>::try_from(b).ok().map(SecOcKey)
}

/// A keyed CMAC for one profile (shared by every message; the data ID tells
/// messages apart).
#[derive(Clone)]
pub struct Authenticator {
    mac: Cmac<Aes128>,
}

impl std::fmt::Debug for Authenticator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Authenticator(<keyed>)")
    }
}

impl Authenticator {
    pub fn new(key: &SecOcKey) -> Self {
        Authenticator {
            mac: <Cmac<Aes128> as cmac::digest::KeyInit>::new_from_slice(&key.0)
                .expect("16-byte key"),
        }
    }

    /// The truncated MAC of `data` (the MAC and CRC fields are zeroed on a
    /// copy) for freshness value `fv`, as the MAC signal's raw value.
    pub fn mac(&self, spec: &SecOcSpec, crc: Option<SignalCodec>, data: &[u8], fv: u64) -> u64 {
        let mut buf = [0u8; 64];
        let n = data.len().min(64);
        buf[..n].copy_from_slice(&data[..n]);
        let _ = spec.mac.encode_raw(&mut buf[..n], 0);
        if let Some(c) = crc {
            let _ = c.encode_raw(&mut buf[..n], 0);
        }
        let mut m = self.mac.clone();
        m.update(&spec.data_id.to_be_bytes());
        m.update(&buf[..n]);
        m.update(&fv.to_be_bytes());
        let tag = m.finalize().into_bytes();
        let bits = spec.mac.len() as u32;
        let mut top = [0u8; 8];
        top.copy_from_slice(&tag[..8]);
        u64::from_be_bytes(top) >> (64 - bits)
    }
}

/// Sender side: writes the truncated freshness value and the MAC. Call after
/// every other signal and the alive counter are written, before the CRC.
pub fn protect(
    auth: &Authenticator,
    spec: &SecOcSpec,
    crc: Option<SignalCodec>,
    data: &mut [u8],
    fv: u64,
) {
    let _ = spec
        .freshness
        .encode_raw(data, fv & spec.freshness.raw_max());
    let mac = auth.mac(spec, crc, data, fv);
    let _ = spec.mac.encode_raw(data, mac);
}

/// Why a frame failed authentication.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum AuthError {
    #[error("payload too short for the SecOC fields")]
    TooShort,
    #[error("freshness value not newer than the last accepted one (replay or stale)")]
    Stale,
    #[error("freshness value beyond the acceptance window")]
    BeyondWindow,
    #[error("MAC mismatch")]
    Mac,
}

/// Receiver side of one message: the last accepted freshness value.
#[derive(Clone, Copy, Debug, Default)]
pub struct FreshnessCheck {
    last: Option<u64>,
}

impl FreshnessCheck {
    /// The full value a frame carrying the low bits `trunc` stands for.
    fn candidate(&self, trunc: u64, bits: u32) -> u64 {
        let Some(last) = self.last else {
            return trunc;
        };
        if bits >= 64 {
            return trunc;
        }
        let m = 1u64 << bits;
        let c = (last & !(m - 1)) | trunc;
        if c <= last {
            c.wrapping_add(m)
        } else {
            c
        }
    }

    /// Verifies freshness and MAC; on success remembers the value.
    pub fn verify(
        &mut self,
        auth: &Authenticator,
        spec: &SecOcSpec,
        crc: Option<SignalCodec>,
        data: &[u8],
        window: u64,
    ) -> Result<u64, AuthError> {
        let trunc = spec.freshness.decode_raw(data).ok_or(AuthError::TooShort)?;
        let got = spec.mac.decode_raw(data).ok_or(AuthError::TooShort)?;
        let fv = self.candidate(trunc, spec.freshness.len() as u32);
        if let Some(last) = self.last {
            if fv <= last {
                return Err(AuthError::Stale);
            }
            if fv - last > window {
                return Err(AuthError::BeyondWindow);
            }
        }
        // Constant-time comparison is not needed here: a timing side channel
        // on a bus receiver that answers nothing per frame leaks nothing.
        if auth.mac(spec, crc, data, fv) != got {
            return Err(AuthError::Mac);
        }
        self.last = Some(fv);
        Ok(fv)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dbc::{ByteOrder, ValueKind};

    /// An unsigned Intel field of `len` bits at `start`, raw value = physical.
    fn raw(start: u64, len: u64) -> SignalCodec {
        SignalCodec::new(
            start,
            len,
            ByteOrder::Intel,
            ValueKind::Unsigned,
            1.0,
            0.0,
            0.0,
            0.0,
        )
        .unwrap()
    }

    fn spec(fresh_bits: u64, mac_bits: u64) -> SecOcSpec {
        SecOcSpec {
            data_id: 0x0A0,
            freshness: raw(64, fresh_bits),
            mac: raw(96, mac_bits),
        }
    }

    #[test]
    fn cmac_matches_rfc_4493() {
        // RFC 4493, example 2 (16-byte message).
        let key = SecOcKey(*b"\x2b\x7e\x15\x16\x28\xae\xd2\xa6\xab\xf7\x15\x88\x09\xcf\x4f\x3c");
        let mut m = Authenticator::new(&key).mac;
        m.update(&[
            0x6b, 0xc1, 0xbe, 0xe2, 0x2e, 0x40, 0x9f, 0x96, 0xe9, 0x3d, 0x7e, 0x11, 0x73, 0x93,
            0x17, 0x2a,
        ]);
        let tag = m.finalize().into_bytes();
        assert_eq!(
            tag[..],
            [
                0x07, 0x0a, 0x16, 0xb4, 0x6b, 0x4d, 0x41, 0x44, 0xf7, 0x9b, 0xdd, 0x9d, 0xd0, 0x4a,
                0x28, 0x7c
            ]
        );
    }

    #[test]
    fn protect_then_verify_and_replays_fail() {
        let auth = Authenticator::new(&SecOcKey([7; 16]));
        let s = spec(8, 32);
        let mut rx = FreshnessCheck::default();
        let mut recorded = vec![];
        for fv in 1..=600u64 {
            let mut d = [0u8; 16];
            d[0] = fv as u8;
            protect(&auth, &s, None, &mut d, fv);
            assert_eq!(rx.verify(&auth, &s, None, &d, 16), Ok(fv), "fv {fv}");
            if fv <= 300 {
                recorded.push(d);
            }
        }
        // Every recorded frame, replayed: stale or a MAC mismatch, never accepted.
        for d in &recorded {
            assert!(rx.verify(&auth, &s, None, d, 16).is_err());
        }
        // A changed payload or a frame under another data ID fails.
        let mut d = [0u8; 16];
        protect(&auth, &s, None, &mut d, 601);
        let mut bad = d;
        bad[1] ^= 1;
        assert_eq!(rx.verify(&auth, &s, None, &bad, 16), Err(AuthError::Mac));
        let other = SecOcSpec {
            data_id: 0x0B0,
            ..s
        };
        assert_eq!(rx.verify(&auth, &other, None, &d, 16), Err(AuthError::Mac));
        assert_eq!(rx.verify(&auth, &s, None, &d, 16), Ok(601));
        // A wrong key fails.
        let mut d = [0u8; 16];
        protect(
            &Authenticator::new(&SecOcKey([8; 16])),
            &s,
            None,
            &mut d,
            602,
        );
        assert_eq!(rx.verify(&auth, &s, None, &d, 16), Err(AuthError::Mac));
        // Beyond the window.
        let mut d = [0u8; 16];
        protect(&auth, &s, None, &mut d, 620);
        assert_eq!(
            rx.verify(&auth, &s, None, &d, 16),
            Err(AuthError::BeyondWindow)
        );
    }

    #[test]
    fn mac_lengths_24_to_64() {
        let auth = Authenticator::new(&SecOcKey([1; 16]));
        for bits in [24u64, 32, 48, 64] {
            let s = SecOcSpec {
                mac: raw(64, bits),
                freshness: raw(0, 8),
                data_id: 1,
            };
            let mut d = [0u8; 16];
            protect(&auth, &s, None, &mut d, 5);
            let mac = s.mac.decode_raw(&d).unwrap();
            assert!(bits == 64 || mac < 1 << bits);
            let mut rx = FreshnessCheck::default();
            assert_eq!(rx.verify(&auth, &s, None, &d, 16), Ok(5));
        }
    }

    #[test]
    fn key_files_world_readable_refused_never_echoed() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("k");
        std::fs::write(&p, "00112233445566778899aabbccddeeff\n").unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = load_key(&KeySource::File(p.clone()))
            .unwrap_err()
            .to_string();
        assert!(e.contains("readable or writable by others"), "{e}");
        assert!(!e.contains("0011"), "{e}");
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
        let k = load_key(&KeySource::File(p.clone())).unwrap();
        assert_eq!(k.0[15], 0xff);
        assert_eq!(format!("{k:?}"), "SecOcKey(<redacted>)");
        std::fs::write(&p, "not a key, but secret words\n").unwrap();
        let e = load_key(&KeySource::File(p.clone()))
            .unwrap_err()
            .to_string();
        assert!(!e.contains("secret"), "{e}");
        std::fs::write(&p, [9u8; 16]).unwrap();
        assert_eq!(load_key(&KeySource::File(p)).unwrap().0, [9; 16]);
        assert!(matches!(
            load_key(&KeySource::Credential("../k".into())),
            Err(KeyError::BadCredentialName(_))
        ));
    }
}
