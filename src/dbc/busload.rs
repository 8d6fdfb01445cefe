//! Bus load of the periodic messages of a database.
//!
//! Why this formula: it is the standard worst-case frame length of classic
//! CAN (Davis, Burns, Bril, Lukkien 2007): a frame with `n` data bytes has
//! `g + 8n + 13` bits, `g = 34` for 11-bit and `54` for 29-bit identifiers
//! (so 47 + 8n and 67 + 8n), plus at most `floor((g + 8n - 1) / 4)` stuff
//! bits. Nominal figures leave stuffing out; the worst case includes it.
//! Multiplexed messages count one frame per defined multiplexor value per
//! cycle (every page sent each cycle), which is how absd sends ABS_STATUS.
//! CAN FD frames need a different formula (two bit rates) and are reported
//! separately, not counted.

use super::{Database, MuxRole};

/// Bits of one classic frame: (without stuffing, with worst-case stuffing).
pub fn frame_bits(dlc: usize, extended: bool) -> (u32, u32) {
    let g: u32 = if extended { 54 } else { 34 };
    let n = dlc as u32;
    let plain = g + 8 * n + 13;
    let stuff = (g + 8 * n - 1) / 4;
    (plain, plain + stuff)
}

/// One message's contribution.
#[derive(Clone, Debug, PartialEq)]
pub struct MessageLoad {
    /// Message name.
    pub name: String,
    /// Identifier.
    pub id: u32,
    /// Extended identifier.
    pub extended: bool,
    /// Payload bytes.
    pub dlc: usize,
    /// Cycle time in ms.
    pub cycle_ms: u32,
    /// Frames per cycle (multiplexor pages; 1 for plain messages).
    pub frames_per_cycle: u32,
    /// Bits per frame without / with worst-case stuffing.
    pub bits: (u32, u32),
    /// Bit/s without / with worst-case stuffing.
    pub bit_rate: (f64, f64),
}

/// The load of a database.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BusLoad {
    /// Periodic classic messages, counted.
    pub messages: Vec<MessageLoad>,
    /// Messages without a cycle time (not counted).
    pub aperiodic: Vec<String>,
    /// Periodic CAN FD messages (not counted).
    pub fd: Vec<String>,
    /// Total bit/s without / with worst-case stuffing.
    pub total: (f64, f64),
}

/// Computes the bus load from the messages' cycle times.
pub fn bus_load(db: &Database) -> BusLoad {
    let mut out = BusLoad::default();
    for m in db.messages() {
        let Some(cycle_ms) = m.cycle_time_ms else {
            out.aperiodic.push(m.name.clone());
            continue;
        };
        if m.is_fd() {
            out.fd.push(m.name.clone());
            continue;
        }
        let mut pages: Vec<u64> = m
            .signals
            .iter()
            .filter_map(|s| match s.mux {
                MuxRole::Multiplexed(v) => Some(v),
                _ => None,
            })
            .collect();
        pages.sort_unstable();
        pages.dedup();
        let frames_per_cycle = pages.len().max(1) as u32;
        let bits = frame_bits(m.size, m.extended);
        let per_s = frames_per_cycle as f64 * 1000.0 / cycle_ms as f64;
        let bit_rate = (bits.0 as f64 * per_s, bits.1 as f64 * per_s);
        out.total.0 += bit_rate.0;
        out.total.1 += bit_rate.1;
        out.messages.push(MessageLoad {
            name: m.name.clone(),
            id: m.id,
            extended: m.extended,
            dlc: m.size,
            cycle_ms,
            frames_per_cycle,
            bits,
            bit_rate,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_bits_by_hand() {
        // 8 bytes, 11-bit: 34 + 64 + 13 = 111; stuff floor(97 / 4) = 24.
        assert_eq!(frame_bits(8, false), (111, 135));
        // 4 bytes: 34 + 32 + 13 = 79; stuff floor(65 / 4) = 16.
        assert_eq!(frame_bits(4, false), (79, 95));
        // 8 bytes, 29-bit: 54 + 64 + 13 = 131; stuff floor(117 / 4) = 29.
        assert_eq!(frame_bits(8, true), (131, 160));
        // 0 bytes, 11-bit: 47; stuff floor(33 / 4) = 8.
        assert_eq!(frame_bits(0, false), (47, 55));
    }

    #[test]
    fn abs_matrix_load() {
        let db = Database::parse(include_str!("../../dbc/abs.dbc"), "abs.dbc").unwrap();
        let l = bus_load(&db);
        // 1 kHz x 111 (WHEEL_SPEEDS) + 1 kHz x 111 (CMD) + 100 Hz x 111 (MOTION)
        // + 100 Hz x 79 (DRIVER_BRAKE) + 3 pages x 100 Hz x 111 (STATUS) = 274300 bit/s;
        // with stuffing 135000 + 135000 + 13500 + 9500 + 40500 = 333500 bit/s.
        assert!((l.total.0 - 274_300.0).abs() < 1e-6, "{l:?}");
        assert!((l.total.1 - 333_500.0).abs() < 1e-6, "{l:?}");
        let st = l.messages.iter().find(|m| m.name == "ABS_STATUS").unwrap();
        assert_eq!(st.frames_per_cycle, 3);
        assert!(l.aperiodic.is_empty() && l.fd.is_empty());
    }
}
