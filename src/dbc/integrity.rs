//! Which integrity check a message carries: absd's own CRC-8 profile or a
//! real vehicle family's checksum and counter.
//!
//! Why the family is read off the DBC's file name: that is how opendbc's
//! CANParser, the reference every vehicle family here is verified against,
//! decides it (`get_checksum_state` in `opendbc/can/dbc.py`): a DBC named
//! `toyota_…` has Toyota's checksum in every signal called `CHECKSUM`, and a
//! `COUNTER` signal counts +1 per frame. Real vehicle DBCs carry no attribute
//! that says so. A config can override the choice per message when a file has
//! been renamed (`inputs.checksum`). The algorithms themselves are in
//! `absd::protection::vehicle`; this module only names them, so that `dbc`
//! stays free of the `protection` layer that uses it.

/// The algorithm behind a message's checksum field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Checksum {
    /// absd's profile: CRC-8 SAE J1850 over the data ID and every payload
    /// byte but the CRC's (tests/BUS-CONTRACT.md).
    AbsCrc8,
    /// A vehicle family's checksum (opendbc's CANParser families).
    Vehicle(Family),
}

/// The checksum families of opendbc's CANParser.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Family {
    /// Honda and Acura: 4-bit nibble sum over identifier and payload.
    Honda,
    /// Toyota and Lexus: 8-bit byte sum over length, identifier and payload.
    Toyota,
    /// comma body: CRC-8 polynomial 0xD5 over the payload backwards.
    CommaBody,
    /// VW MQB, MQB Evo and MEB: CRC-8 0x2F (AUTOSAR) over the payload after
    /// the checksum byte, then a per-message, per-counter data ID.
    VwMqbMeb,
    /// VW MLB: MQB's CRC, but an XOR with a per-message start value on some messages.
    VwMlb,
    /// VW PQ: XOR of every payload byte but the checksum's.
    VwPq,
    /// Subaru global platform: byte sum over identifier and payload after byte 0.
    Subaru,
    /// Chrysler / Stellantis: CRC-8 SAE J1850 over the payload but the last byte.
    Chrysler,
    /// Hyundai / Kia CAN FD: CRC-16 XMODEM over payload and identifier, XORed
    /// with a constant per frame length.
    HyundaiCanFd,
    /// FCA Giorgio (Alfa Romeo): CRC-8 0x1D with a per-message final XOR.
    FcaGiorgio,
    /// Tesla Model 3 party bus: byte sum over identifier and payload.
    Tesla,
    /// PSA (Peugeot, Citroën): 4-bit nibble sum with a per-message start.
    Psa,
}

/// Which field a signal is for its family.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    Checksum,
    Counter,
}

/// Every family, with its config name, in the order of opendbc's table.
pub const FAMILIES: [(Family, &str); 12] = [
    (Family::Honda, "honda"),
    (Family::Toyota, "toyota"),
    (Family::CommaBody, "comma-body"),
    (Family::VwMqbMeb, "vw-mqb-meb"),
    (Family::VwPq, "vw-pq"),
    (Family::Subaru, "subaru"),
    (Family::Chrysler, "chrysler"),
    (Family::FcaGiorgio, "fca-giorgio"),
    (Family::HyundaiCanFd, "hyundai-canfd"),
    (Family::Tesla, "tesla"),
    (Family::Psa, "psa"),
    (Family::VwMlb, "vw-mlb"),
];

impl Family {
    /// The family opendbc gives a DBC of this name (file name without
    /// `.dbc`), as in `get_checksum_state`.
    pub fn for_dbc_name(name: &str) -> Option<Family> {
        let p = |prefixes: &[&str]| prefixes.iter().any(|x| name.starts_with(x));
        Some(if p(&["honda_", "acura_"]) {
            Family::Honda
        } else if p(&["toyota_", "lexus_"]) {
            Family::Toyota
        } else if p(&["hyundai_canfd_generated"]) {
            Family::HyundaiCanFd
        } else if p(&["vw_mqb", "vw_mqbevo", "vw_meb"]) {
            Family::VwMqbMeb
        } else if p(&["vw_mlb"]) {
            Family::VwMlb
        } else if p(&["vw_pq"]) {
            Family::VwPq
        } else if p(&["subaru_global_"]) {
            Family::Subaru
        } else if p(&["chrysler_"]) {
            Family::Chrysler
        } else if p(&["fca_giorgio"]) {
            Family::FcaGiorgio
        } else if p(&["comma_body"]) {
            Family::CommaBody
        } else if p(&["tesla_model3_party"]) {
            Family::Tesla
        } else if p(&["psa_"]) {
            Family::Psa
        } else {
            return None;
        })
    }

    /// The config name (`inputs.checksum`).
    pub fn name(self) -> &'static str {
        FAMILIES
            .iter()
            .find(|(f, _)| *f == self)
            .map_or("?", |(_, n)| n)
    }

    /// Parses a config name.
    pub fn parse(name: &str) -> Option<Family> {
        FAMILIES.iter().find(|(_, n)| *n == name).map(|(f, _)| *f)
    }

    /// The role a signal (by its `SG_` name) plays in this family: opendbc
    /// marks `CHECKSUM` and `COUNTER`; the Tesla family every name ending
    /// in `Checksum` or `Counter`.
    pub fn role_of(self, signal: &str) -> Option<Role> {
        match self {
            Family::Tesla if signal.ends_with("Counter") => Some(Role::Counter),
            Family::Tesla if signal.ends_with("Checksum") => Some(Role::Checksum),
            _ if signal == "CHECKSUM" => Some(Role::Checksum),
            _ if signal == "COUNTER" => Some(Role::Counter),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn families_by_dbc_name_as_opendbc() {
        let cases = [
            ("toyota_prius_2010_pt", Some(Family::Toyota)),
            ("lexus_x", Some(Family::Toyota)),
            (
                "honda_civic_touring_2016_can_generated",
                Some(Family::Honda),
            ),
            ("acura_ilx_2016_can_generated", Some(Family::Honda)),
            ("hyundai_canfd_generated", Some(Family::HyundaiCanFd)),
            ("hyundai_kia_generic", None),
            ("vw_mqb", Some(Family::VwMqbMeb)),
            ("vw_mqbevo", Some(Family::VwMqbMeb)),
            ("vw_meb", Some(Family::VwMqbMeb)),
            ("vw_mlb", Some(Family::VwMlb)),
            ("vw_pq", Some(Family::VwPq)),
            ("subaru_global_2017_generated", Some(Family::Subaru)),
            ("subaru_outback_2015_generated", None),
            ("chrysler_cusw", Some(Family::Chrysler)),
            ("fca_giorgio", Some(Family::FcaGiorgio)),
            ("comma_body", Some(Family::CommaBody)),
            ("tesla_model3_party", Some(Family::Tesla)),
            ("tesla_can", None),
            ("psa_aee2010_r3", Some(Family::Psa)),
            ("abs", None),
            ("ford_lincoln_base_pt", None),
        ];
        for (name, want) in cases {
            assert_eq!(Family::for_dbc_name(name), want, "{name}");
        }
        for (f, n) in FAMILIES {
            assert_eq!(Family::parse(n), Some(f));
            assert_eq!(f.name(), n);
        }
        assert_eq!(Family::parse("Toyota"), None);
    }

    #[test]
    fn roles() {
        assert_eq!(Family::Toyota.role_of("CHECKSUM"), Some(Role::Checksum));
        assert_eq!(Family::Toyota.role_of("COUNTER"), Some(Role::Counter));
        assert_eq!(Family::Toyota.role_of("DI_torqueChecksum"), None);
        assert_eq!(
            Family::Tesla.role_of("DI_torqueChecksum"),
            Some(Role::Checksum)
        );
        assert_eq!(
            Family::Tesla.role_of("DI_torqueCounter"),
            Some(Role::Counter)
        );
        assert_eq!(Family::Tesla.role_of("CHECKSUM"), Some(Role::Checksum));
    }
}
