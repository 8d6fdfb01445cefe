//! The `[uds]` configuration section, typed and validated here so that the
//! config module only embeds it (`pub uds: crate::uds::config::UdsConfig`)
//! and adds the checks that need the rest of the configuration (the DBC's
//! identifiers).
//!
//! A switch that does nothing is an error, as elsewhere in absd's
//! configuration: with `enabled = false` no other key may be set (a key file
//! or identifiers that are never used are a mistake the user should hear
//! of), and `fd = true` on a bus opened without CAN FD (`[can] fd = false`)
//! is refused, since ISO-TP FD frames could not be sent there.

use super::routine::TEST_BAR_RANGE;
use crate::protection::secoc::KeySource;
use serde::Deserialize;
use std::path::PathBuf;

/// `[uds]`.
#[derive(Clone, Debug, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UdsConfig {
    /// Serve UDS (default false).
    pub enabled: bool,
    /// The tester's physically addressed requests (required when enabled).
    pub physical_request_id: Option<u32>,
    /// Functionally addressed requests (OBD's 0x7DF by default).
    pub functional_request_id: u32,
    /// absd's responses (required when enabled).
    pub response_id: Option<u32>,
    /// 29-bit identifiers (all three); default 11-bit.
    pub extended_ids: bool,
    /// ISO-TP over CAN FD frames (needs `[can] fd = true`).
    pub fd: bool,
    /// SecurityAccess secret: 32 hex digits or 16 bytes, no access for
    /// others (the rules of `[secoc] key_file`).
    pub security_key_file: Option<PathBuf>,
    /// The same from a systemd credential (`$CREDENTIALS_DIRECTORY/NAME`).
    pub security_key_credential: Option<String>,
    /// S3server: a non-default session ends after this long without a
    /// request (ms; ISO 14229-2's 5000 by default).
    pub s3_timeout_ms: u32,
    /// The actuator test's pressure (bar, whole; RoutineControl 0xF001,
    /// `uds::routine`): 20 by default, 1..=100. Setting it needs a
    /// SecurityAccess key, without which the test cannot run.
    pub actuator_test_bar: u16,
}

/// OBD's functional request identifier.
pub const DEFAULT_FUNCTIONAL_ID: u32 = 0x7DF;
/// Shortest and longest S3 accepted (ms).
pub const S3_RANGE_MS: (u32, u32) = (1000, 60_000);

impl Default for UdsConfig {
    fn default() -> Self {
        UdsConfig {
            enabled: false,
            physical_request_id: None,
            functional_request_id: DEFAULT_FUNCTIONAL_ID,
            response_id: None,
            extended_ids: false,
            fd: false,
            security_key_file: None,
            security_key_credential: None,
            s3_timeout_ms: super::server::DEFAULT_S3_MS,
            actuator_test_bar: super::routine::DEFAULT_TEST_BAR,
        }
    }
}

/// Why a `[uds]` section is refused; each names its key.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum UdsConfigError {
    #[error(
        "uds.{key}: set while uds.enabled = false (it would do nothing; remove it or enable UDS)"
    )]
    SetWhileDisabled { key: &'static str },
    #[error("uds.{key}: required when uds.enabled = true")]
    Missing { key: &'static str },
    #[error("uds.{key}: 0x{id:X} is not a {bits}-bit CAN identifier (at most 0x{max:X})")]
    IdOutOfRange {
        key: &'static str,
        id: u32,
        bits: u8,
        max: u32,
    },
    #[error("uds.{a} and uds.{b}: both 0x{id:X}; the three identifiers must differ")]
    SameId {
        a: &'static str,
        b: &'static str,
        id: u32,
    },
    #[error("uds.fd = true but [can] fd = false: ISO-TP FD frames cannot be sent on a classic CAN socket")]
    FdOnClassicBus,
    #[error("uds.security_key_file and uds.security_key_credential: set at most one")]
    TwoKeys,
    #[error("uds.security_key_file: must be an absolute path, not {0:?}")]
    RelativeKeyFile(PathBuf),
    #[error("uds.security_key_credential: {0:?} is not a credential name")]
    BadCredential(String),
    #[error("uds.s3_timeout_ms: {0} is outside {min}..={max}", min = S3_RANGE_MS.0, max = S3_RANGE_MS.1)]
    S3OutOfRange(u32),
    #[error("uds.actuator_test_bar: {0} is outside {min}..={max} bar", min = TEST_BAR_RANGE.0, max = TEST_BAR_RANGE.1)]
    TestBarOutOfRange(u16),
    #[error("uds.actuator_test_bar: set without a SecurityAccess key (it would do nothing: the actuator test runs only after SecurityAccess; set security_key_file or security_key_credential)")]
    TestBarWithoutKey,
}

/// The identifiers of an enabled, validated section.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Ids {
    pub physical: u32,
    pub functional: u32,
    pub response: u32,
    pub extended: bool,
}

impl UdsConfig {
    /// Checks the section on its own; `bus_fd` is `[can] fd`.
    pub fn validate(&self, bus_fd: bool) -> Result<(), UdsConfigError> {
        use UdsConfigError::*;
        if !self.enabled {
            let d = UdsConfig::default();
            let set: [(&'static str, bool); 9] = [
                ("physical_request_id", self.physical_request_id.is_some()),
                (
                    "functional_request_id",
                    self.functional_request_id != d.functional_request_id,
                ),
                ("response_id", self.response_id.is_some()),
                ("extended_ids", self.extended_ids),
                ("fd", self.fd),
                ("security_key_file", self.security_key_file.is_some()),
                (
                    "security_key_credential",
                    self.security_key_credential.is_some(),
                ),
                ("s3_timeout_ms", self.s3_timeout_ms != d.s3_timeout_ms),
                (
                    "actuator_test_bar",
                    self.actuator_test_bar != d.actuator_test_bar,
                ),
            ];
            return match set.iter().find(|(_, s)| *s) {
                Some(&(key, _)) => Err(SetWhileDisabled { key }),
                None => Ok(()),
            };
        }
        let phys = self.physical_request_id.ok_or(Missing {
            key: "physical_request_id",
        })?;
        let resp = self.response_id.ok_or(Missing { key: "response_id" })?;
        let (bits, max) = if self.extended_ids {
            (29, 0x1FFF_FFFF)
        } else {
            (11, 0x7FF)
        };
        let ids = [
            ("physical_request_id", phys),
            ("functional_request_id", self.functional_request_id),
            ("response_id", resp),
        ];
        for (key, id) in ids {
            if id > max {
                return Err(IdOutOfRange { key, id, bits, max });
            }
        }
        for i in 0..ids.len() {
            for j in i + 1..ids.len() {
                if ids[i].1 == ids[j].1 {
                    return Err(SameId {
                        a: ids[i].0,
                        b: ids[j].0,
                        id: ids[i].1,
                    });
                }
            }
        }
        if self.fd && !bus_fd {
            return Err(FdOnClassicBus);
        }
        match (&self.security_key_file, &self.security_key_credential) {
            (Some(_), Some(_)) => return Err(TwoKeys),
            (Some(p), None) if !p.is_absolute() => return Err(RelativeKeyFile(p.clone())),
            (None, Some(n)) if n.is_empty() || n.contains('/') || n == "." || n == ".." => {
                return Err(BadCredential(n.clone()))
            }
            _ => {}
        }
        if !(S3_RANGE_MS.0..=S3_RANGE_MS.1).contains(&self.s3_timeout_ms) {
            return Err(S3OutOfRange(self.s3_timeout_ms));
        }
        if !(TEST_BAR_RANGE.0..=TEST_BAR_RANGE.1).contains(&self.actuator_test_bar) {
            return Err(TestBarOutOfRange(self.actuator_test_bar));
        }
        if self.actuator_test_bar != UdsConfig::default().actuator_test_bar
            && self.key_source().is_none()
        {
            return Err(TestBarWithoutKey);
        }
        Ok(())
    }

    /// The identifiers, when enabled and valid.
    pub fn ids(&self) -> Option<Ids> {
        Some(Ids {
            physical: self.physical_request_id?,
            functional: self.functional_request_id,
            response: self.response_id?,
            extended: self.extended_ids,
        })
        .filter(|_| self.enabled)
    }

    /// Where the SecurityAccess key comes from, if one is configured.
    pub fn key_source(&self) -> Option<KeySource> {
        match (&self.security_key_file, &self.security_key_credential) {
            (Some(p), None) => Some(KeySource::File(p.clone())),
            (None, Some(n)) => Some(KeySource::Credential(n.clone())),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<UdsConfig, toml::de::Error> {
        toml::from_str(text)
    }

    fn on() -> UdsConfig {
        parse("enabled = true\nphysical_request_id = 0x7E0\nresponse_id = 0x7E8\n").unwrap()
    }

    #[test]
    fn defaults_and_a_minimal_section() {
        let d = parse("").unwrap();
        assert_eq!(d, UdsConfig::default());
        assert!(!d.enabled);
        assert_eq!(d.functional_request_id, 0x7DF);
        assert_eq!(d.s3_timeout_ms, 5000);
        assert_eq!(d.validate(false), Ok(()));
        let c = on();
        assert_eq!(c.validate(false), Ok(()));
        assert_eq!(
            c.ids(),
            Some(Ids {
                physical: 0x7E0,
                functional: 0x7DF,
                response: 0x7E8,
                extended: false
            })
        );
        assert!(parse("enable = true").is_err(), "unknown keys are refused");
    }

    #[test]
    fn keys_while_disabled_are_errors() {
        let c = parse("response_id = 0x7E8").unwrap();
        assert_eq!(
            c.validate(true),
            Err(UdsConfigError::SetWhileDisabled { key: "response_id" })
        );
        let c = parse("security_key_file = \"/etc/absd/uds.key\"").unwrap();
        assert_eq!(
            c.validate(true),
            Err(UdsConfigError::SetWhileDisabled {
                key: "security_key_file"
            })
        );
        let c = parse("enabled = false\nfd = true").unwrap();
        assert_eq!(
            c.validate(true),
            Err(UdsConfigError::SetWhileDisabled { key: "fd" })
        );
    }

    #[test]
    fn ids_checked_for_width_presence_and_distinctness() {
        let mut c = on();
        c.physical_request_id = None;
        assert_eq!(
            c.validate(false),
            Err(UdsConfigError::Missing {
                key: "physical_request_id"
            })
        );
        let mut c = on();
        c.response_id = Some(0x800);
        assert_eq!(
            c.validate(false),
            Err(UdsConfigError::IdOutOfRange {
                key: "response_id",
                id: 0x800,
                bits: 11,
                max: 0x7FF
            })
        );
        c.extended_ids = true;
        c.functional_request_id = 0x18DB33F1;
        c.physical_request_id = Some(0x18DA28F1);
        c.response_id = Some(0x18DAF128);
        assert_eq!(c.validate(false), Ok(()));
        c.response_id = Some(0x2000_0000);
        assert!(matches!(
            c.validate(false),
            Err(UdsConfigError::IdOutOfRange { bits: 29, .. })
        ));
        let mut c = on();
        c.response_id = Some(0x7DF);
        assert_eq!(
            c.validate(false),
            Err(UdsConfigError::SameId {
                a: "functional_request_id",
                b: "response_id",
                id: 0x7DF
            })
        );
    }

    #[test]
    fn the_actuator_test_pressure_is_bounded_and_needs_a_key() {
        let mut c = on();
        assert_eq!(c.actuator_test_bar, 20);
        c.actuator_test_bar = 30;
        assert_eq!(c.validate(false), Err(UdsConfigError::TestBarWithoutKey));
        c.security_key_credential = Some("uds".into());
        assert_eq!(c.validate(false), Ok(()));
        for bad in [0, 101] {
            c.actuator_test_bar = bad;
            assert_eq!(
                c.validate(false),
                Err(UdsConfigError::TestBarOutOfRange(bad))
            );
        }
        let c = parse("actuator_test_bar = 30").unwrap();
        assert_eq!(
            c.validate(false),
            Err(UdsConfigError::SetWhileDisabled {
                key: "actuator_test_bar"
            })
        );
    }

    #[test]
    fn fd_keys_and_s3() {
        let mut c = on();
        c.fd = true;
        assert_eq!(c.validate(false), Err(UdsConfigError::FdOnClassicBus));
        assert_eq!(c.validate(true), Ok(()));
        let mut c = on();
        c.security_key_file = Some("uds.key".into());
        assert!(matches!(
            c.validate(false),
            Err(UdsConfigError::RelativeKeyFile(_))
        ));
        c.security_key_file = Some("/etc/absd/uds.key".into());
        assert_eq!(c.validate(false), Ok(()));
        assert_eq!(
            c.key_source(),
            Some(KeySource::File("/etc/absd/uds.key".into()))
        );
        c.security_key_credential = Some("uds".into());
        assert_eq!(c.validate(false), Err(UdsConfigError::TwoKeys));
        c.security_key_file = None;
        c.security_key_credential = Some("../x".into());
        assert!(matches!(
            c.validate(false),
            Err(UdsConfigError::BadCredential(_))
        ));
        let mut c = on();
        c.s3_timeout_ms = 999;
        assert_eq!(c.validate(false), Err(UdsConfigError::S3OutOfRange(999)));
        c.s3_timeout_ms = 60_000;
        assert_eq!(c.validate(false), Ok(()));
    }
}
