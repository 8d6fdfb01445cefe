//! Bus load of the periodic messages of a database, classic CAN and CAN FD.
//!
//! Classic frames: the standard worst-case frame length (Davis, Burns, Bril,
//! Lukkien 2007): a frame with `n` data bytes has `g + 8n + 13` bits,
//! `g = 34` for 11-bit and `54` for 29-bit identifiers (so 47 + 8n and
//! 67 + 8n), plus at most `floor((g + 8n - 1) / 4)` stuff bits, all at the
//! nominal bit rate.
//!
//! CAN FD frames (ISO 11898-1:2015) switch to the data bit rate at the BRS
//! bit and back at the CRC delimiter, so a frame is two bit counts:
//! - nominal rate: SOF, identifier, RRS, IDE, FDF, res, BRS (17 bits for an
//!   11-bit identifier, 36 with SRR and the 18 extension bits of a 29-bit
//!   one), and after the CRC field its delimiter, ACK, ACK delimiter, 7 EOF
//!   and 3 intermission bits (13);
//! - data rate: ESI, the 4-bit DLC and the data (`5 + 8n`), the stuff count
//!   (4 bits), the CRC (17 bits up to 16 data bytes, 21 above) and the fixed
//!   stuff bits of the CRC field (one per 4 bits: 6 and 7).
//!
//! Dynamic stuffing covers SOF to the end of the data field: at most
//! `floor((a + 5 + 8n - 1) / 4)` bits (`a` = 17 or 36), of which
//! `floor((a - 1) / 4)` fall in the nominal-rate part and the rest in the
//! data-rate part. `n` is the length the frame travels with: the DBC length
//! padded to the next CAN FD length. The figures are upper bounds of the
//! same kind as the classic ones; the time a frame occupies the bus is
//! `nominal bits / nominal rate + data bits / data rate`.
//!
//! Multiplexed messages count one frame per value of their outermost switch
//! that selects signals, per cycle (every page sent each cycle), which is how
//! absd sends ABS_STATUS.

use super::{fd_padded_len, Database, MuxRole};

/// Bits of one classic frame: (without stuffing, with worst-case stuffing).
pub fn frame_bits(dlc: usize, extended: bool) -> (u32, u32) {
    let g: u32 = if extended { 54 } else { 34 };
    let n = dlc as u32;
    let plain = g + 8 * n + 13;
    let stuff = (g + 8 * n - 1) / 4;
    (plain, plain + stuff)
}

/// Bits of one CAN FD frame of `len` data bytes (a valid FD length):
/// `(nominal-rate bits, data-rate bits)`, each as (without stuffing, with
/// worst-case stuffing).
pub fn fd_frame_bits(len: usize, extended: bool) -> ((u32, u32), (u32, u32)) {
    let arb: u32 = if extended { 36 } else { 17 };
    let n = len as u32;
    let (crc, fixed) = if len <= 16 { (17, 6) } else { (21, 7) };
    let nominal = arb + 13;
    let data = 5 + 8 * n + 4 + crc + fixed;
    let stuff_total = (arb + 5 + 8 * n - 1) / 4;
    let stuff_nominal = (arb - 1) / 4;
    (
        (nominal, nominal + stuff_nominal),
        (data, data + stuff_total - stuff_nominal),
    )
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
    /// Payload bytes on the bus (the DBC length, padded for CAN FD).
    pub dlc: usize,
    /// A CAN FD frame (over 8 bytes).
    pub fd: bool,
    /// Cycle time in ms.
    pub cycle_ms: u32,
    /// Frames per cycle (multiplexor pages; 1 for plain messages).
    pub frames_per_cycle: u32,
    /// Bits per frame at the nominal rate, without / with worst-case stuffing
    /// (all of a classic frame).
    pub bits: (u32, u32),
    /// Bits per frame at the data rate (CAN FD; 0 for classic frames).
    pub data_bits: (u32, u32),
    /// Nominal-rate bit/s without / with worst-case stuffing.
    pub bit_rate: (f64, f64),
    /// Data-rate bit/s without / with worst-case stuffing.
    pub data_bit_rate: (f64, f64),
}

/// The load of a database.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BusLoad {
    /// Periodic messages, counted.
    pub messages: Vec<MessageLoad>,
    /// Messages without a cycle time (not counted).
    pub aperiodic: Vec<String>,
    /// Messages over 64 bytes, which no CAN frame carries (not counted).
    pub oversized: Vec<String>,
    /// Total nominal-rate bit/s without / with worst-case stuffing.
    pub total: (f64, f64),
    /// Total data-rate bit/s (CAN FD data phases) without / with stuffing.
    pub total_data: (f64, f64),
}

impl BusLoad {
    /// True when CAN FD frames are counted.
    pub fn has_fd(&self) -> bool {
        self.messages.iter().any(|m| m.fd)
    }

    /// Fraction of bus time used at these bit rates, without / with
    /// worst-case stuffing (1.0 = a saturated bus).
    pub fn utilisation(&self, nominal_bps: f64, data_bps: f64) -> (f64, f64) {
        (
            self.total.0 / nominal_bps + self.total_data.0 / data_bps,
            self.total.1 / nominal_bps + self.total_data.1 / data_bps,
        )
    }
}

/// Distinct values of the outermost switch that select a signal.
fn pages(m: &super::Message) -> u32 {
    let Some(root) = m.signals.iter().position(|s| s.mux == MuxRole::Multiplexor) else {
        return 1;
    };
    let mut ranges: Vec<(u64, u64)> = m
        .signals
        .iter()
        .filter_map(|s| match &s.mux {
            MuxRole::Multiplexed { switch, values, .. } if *switch == root => Some(values.iter()),
            _ => None,
        })
        .flatten()
        .copied()
        .collect();
    ranges.sort_unstable();
    let mut count: u64 = 0;
    let mut end: Option<u64> = None; // last value counted
    for (lo, hi) in ranges {
        let from = match end {
            Some(e) if e >= hi => continue,
            Some(e) if e >= lo => e + 1,
            _ => lo,
        };
        count += hi - from + 1;
        end = Some(hi);
    }
    count.clamp(1, u32::MAX as u64) as u32
}

/// Computes the bus load from the messages' cycle times.
pub fn bus_load(db: &Database) -> BusLoad {
    let mut out = BusLoad::default();
    for m in db.messages() {
        if m.size > super::FD_LENGTHS[super::FD_LENGTHS.len() - 1] {
            out.oversized.push(m.name.clone());
            continue;
        }
        let Some(cycle_ms) = m.cycle_time_ms else {
            out.aperiodic.push(m.name.clone());
            continue;
        };
        let frames_per_cycle = pages(m);
        let (dlc, bits, data_bits) = if m.is_fd() {
            let len = fd_padded_len(m.size);
            let (n, d) = fd_frame_bits(len, m.extended);
            (len, n, d)
        } else {
            (m.size, frame_bits(m.size, m.extended), (0, 0))
        };
        let per_s = frames_per_cycle as f64 * 1000.0 / cycle_ms as f64;
        let rate = |b: (u32, u32)| (b.0 as f64 * per_s, b.1 as f64 * per_s);
        let (bit_rate, data_bit_rate) = (rate(bits), rate(data_bits));
        out.total.0 += bit_rate.0;
        out.total.1 += bit_rate.1;
        out.total_data.0 += data_bit_rate.0;
        out.total_data.1 += data_bit_rate.1;
        out.messages.push(MessageLoad {
            name: m.name.clone(),
            id: m.id,
            extended: m.extended,
            dlc,
            fd: m.is_fd(),
            cycle_ms,
            frames_per_cycle,
            bits,
            data_bits,
            bit_rate,
            data_bit_rate,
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
    fn fd_frame_bits_by_hand() {
        // 64 bytes, 11-bit: nominal 17 + 13 = 30, stuff floor(16/4) = 4;
        // data 5 + 512 + 4 + 21 + 7 = 549, stuff floor((17+5+512-1)/4) - 4 = 133 - 4 = 129.
        assert_eq!(fd_frame_bits(64, false), ((30, 34), (549, 678)));
        // 12 bytes, 11-bit: data 5 + 96 + 4 + 17 + 6 = 128; stuff floor(117/4) - 4 = 25.
        assert_eq!(fd_frame_bits(12, false), ((30, 34), (128, 153)));
        // 16 bytes keeps CRC-17, 20 bytes takes CRC-21.
        assert_eq!(fd_frame_bits(16, false).1 .0, 5 + 128 + 4 + 17 + 6);
        assert_eq!(fd_frame_bits(20, false).1 .0, 5 + 160 + 4 + 21 + 7);
        // 29-bit, 8 bytes: nominal 36 + 13 = 49, stuff floor(35/4) = 8;
        // data 5 + 64 + 4 + 17 + 6 = 96, stuff floor((36+5+64-1)/4) - 8 = 26 - 8 = 18.
        assert_eq!(fd_frame_bits(8, true), ((49, 57), (96, 114)));
    }

    #[test]
    fn abs_matrix_load() {
        let db = Database::parse(include_str!("../../dbc/abs.dbc"), "abs.dbc").unwrap();
        let l = bus_load(&db);
        // 1 kHz x 111 (WHEEL_SPEEDS) + 1 kHz x 111 (CMD) + 100 Hz x 111 (MOTION)
        // + 100 Hz x 79 (DRIVER_BRAKE) + 4 pages x 100 Hz x 111 (STATUS) = 285400 bit/s;
        // with stuffing 135000 + 135000 + 13500 + 9500 + 54000 = 347000 bit/s.
        assert!((l.total.0 - 285_400.0).abs() < 1e-6, "{l:?}");
        assert!((l.total.1 - 347_000.0).abs() < 1e-6, "{l:?}");
        assert_eq!(l.total_data, (0.0, 0.0));
        let st = l.messages.iter().find(|m| m.name == "ABS_STATUS").unwrap();
        assert_eq!(st.frames_per_cycle, 4);
        assert!(l.aperiodic.is_empty() && !l.has_fd());
        let u = l.utilisation(500_000.0, 2_000_000.0);
        assert!((u.0 - 0.5708).abs() < 1e-9, "{u:?}");
    }

    #[test]
    fn fd_message_load() {
        let text = "VERSION \"\"\nNS_ :\nBS_:\nBU_: A\nBO_ 256 FD10: 10 A\n SG_ S : 0|8@1+ (1,0) [0|0] \"\" A\nBA_DEF_ BO_ \"GenMsgCycleTime\" INT 0 10000;\nBA_ \"GenMsgCycleTime\" BO_ 256 10;\n";
        let db = Database::parse(text, "fd.dbc").unwrap();
        let l = bus_load(&db);
        let m = &l.messages[0];
        // 10 bytes travel as 12: 100 frames/s x (30 | 34) nominal, (128 | 153) data.
        assert!(m.fd && m.dlc == 12);
        assert_eq!(
            (l.total, l.total_data),
            ((3000.0, 3400.0), (12800.0, 15300.0))
        );
        // 500 kbit/s + 2 Mbit/s: 3000/5e5 + 12800/2e6 = 0.006 + 0.0064.
        let u = l.utilisation(500_000.0, 2_000_000.0);
        assert!((u.0 - 0.0124).abs() < 1e-12 && (u.1 - (0.0068 + 0.00765)).abs() < 1e-12);
        // A message over 64 bytes (which absd does not decode) travels in no
        // frame: listed, not counted.
        let text = text.replace("FD10: 10", "FD10: 100");
        let l = bus_load(&Database::parse(&text, "fd.dbc").unwrap());
        assert_eq!((l.messages.len(), l.total), (0, (0.0, 0.0)));
        assert_eq!(l.oversized, ["FD10"]);
    }
}
