//! The CAN controller's state, as its error frames tell it.
//!
//! vcan has no controller; a real port (the kernel's sja1000 driver, a
//! gateway box's can0) reports what its controller sees as error frames
//! (`CAN_RAW_ERR_FILTER`, linux/can/error.h): the error class in the
//! identifier, details in the payload. absd needs two things from them. The
//! **state** (error-active → error-warning → error-passive → bus-off, and
//! back after a restart) says whether absd's commands can reach the brakes
//! at all: in bus-off they cannot, whatever absd computes. The **kinds**
//! (TX timeout, lost arbitration, controller problems such as an overflowed
//! buffer) are counted and reported. Both are decoded here, as plain data
//! the receive thread (`runtime::daemon::receive`) and the tests share.

/// Error classes (the error frame's identifier bits, `CAN_ERR_*`).
pub mod class {
    pub const TX_TIMEOUT: u32 = 0x001;
    pub const LOST_ARBITRATION: u32 = 0x002;
    pub const CONTROLLER: u32 = 0x004;
    pub const PROTOCOL: u32 = 0x008;
    pub const TRANSCEIVER: u32 = 0x010;
    pub const NO_ACK: u32 = 0x020;
    pub const BUS_OFF: u32 = 0x040;
    pub const BUS_ERROR: u32 = 0x080;
    pub const RESTARTED: u32 = 0x100;
}

/// Controller problems (payload byte 1 with [`class::CONTROLLER`], `CAN_ERR_CRTL_*`).
pub mod controller {
    pub const RX_OVERFLOW: u8 = 0x01;
    pub const TX_OVERFLOW: u8 = 0x02;
    pub const RX_WARNING: u8 = 0x04;
    pub const TX_WARNING: u8 = 0x08;
    pub const RX_PASSIVE: u8 = 0x10;
    pub const TX_PASSIVE: u8 = 0x20;
    /// Back to error-active.
    pub const ACTIVE: u8 = 0x40;
}

/// The error classes absd subscribes to: the state changes (controller,
/// bus-off, restarted) and the kinds it reports (TX timeout, lost
/// arbitration). Protocol, transceiver, ACK and bus errors are left out: on a
/// broken bus they come with every frame, and the state already says what
/// they add up to.
pub const SUBSCRIBED: u32 = class::TX_TIMEOUT
    | class::LOST_ARBITRATION
    | class::CONTROLLER
    | class::BUS_OFF
    | class::RESTARTED;

/// The controller's fault-confinement state (ISO 11898-1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Default)]
#[repr(u8)]
pub enum BusState {
    /// Error counters below 96: sends and receives normally.
    #[default]
    Active = 0,
    /// An error counter at 96 or more: still sends, a warning.
    Warning = 1,
    /// An error counter at 128 or more: sends, but may no longer flag
    /// others' errors; frames may be delayed.
    Passive = 2,
    /// Transmit errors above 255: the controller has left the bus. Nothing
    /// absd sends reaches the brakes until it is restarted.
    Off = 3,
}

impl BusState {
    /// The state stored as a `u8` (see [`BusState::as_u8`]); unknown values read as bus-off.
    pub fn from_u8(v: u8) -> BusState {
        match v {
            0 => BusState::Active,
            1 => BusState::Warning,
            2 => BusState::Passive,
            _ => BusState::Off,
        }
    }

    pub fn as_u8(self) -> u8 {
        self as u8
    }

    /// The name in logs and the journal (`ABSD_FAULT=`).
    pub fn name(self) -> &'static str {
        match self {
            BusState::Active => "error_active",
            BusState::Warning => "error_warning",
            BusState::Passive => "error_passive",
            BusState::Off => "bus_off",
        }
    }
}

/// One error frame: its class bits and payload.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ErrorFrame {
    pub class: u32,
    pub data: [u8; 8],
}

impl ErrorFrame {
    /// An error frame of `class` with an empty payload.
    pub fn of_class(class: u32) -> ErrorFrame {
        ErrorFrame {
            class,
            data: [0; 8],
        }
    }

    /// A controller-problem frame with `controller` bits (payload byte 1).
    pub fn controller(bits: u8) -> ErrorFrame {
        let mut data = [0; 8];
        data[1] = bits;
        ErrorFrame {
            class: class::CONTROLLER,
            data,
        }
    }

    /// From a received error frame's identifier bits and payload (shorter
    /// payloads are zero-padded, longer ones cut).
    pub fn from_parts(class: u32, payload: &[u8]) -> ErrorFrame {
        let mut data = [0; 8];
        let n = payload.len().min(8);
        data[..n].copy_from_slice(&payload[..n]);
        ErrorFrame { class, data }
    }

    fn ctrl(&self) -> u8 {
        if self.class & class::CONTROLLER != 0 {
            self.data[1]
        } else {
            0
        }
    }

    /// The state after this frame, from `prev`. Bus-off wins; a restart or
    /// a controller back to error-active is active; otherwise the worst
    /// state the controller bits name. A frame that names no state (a TX
    /// timeout, lost arbitration, an overflow) leaves it as it was, and so
    /// does anything but a restart while bus-off (the controller is off
    /// the bus until restarted).
    pub fn state_after(&self, prev: BusState) -> BusState {
        let c = self.ctrl();
        if self.class & class::BUS_OFF != 0 {
            BusState::Off
        } else if self.class & class::RESTARTED != 0 || c & controller::ACTIVE != 0 {
            BusState::Active
        } else if prev == BusState::Off {
            BusState::Off
        } else if c & (controller::RX_PASSIVE | controller::TX_PASSIVE) != 0 {
            BusState::Passive
        } else if c & (controller::RX_WARNING | controller::TX_WARNING) != 0 {
            BusState::Warning
        } else {
            prev
        }
    }

    pub fn tx_timeout(&self) -> bool {
        self.class & class::TX_TIMEOUT != 0
    }

    pub fn lost_arbitration(&self) -> bool {
        self.class & class::LOST_ARBITRATION != 0
    }

    /// A receive or transmit buffer of the controller overflowed (frames lost).
    pub fn overflow(&self) -> bool {
        self.ctrl() & (controller::RX_OVERFLOW | controller::TX_OVERFLOW) != 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_states_follow_the_controller_bits_and_bus_off_waits_for_a_restart() {
        use BusState::*;
        let warn = ErrorFrame::controller(controller::TX_WARNING);
        let passive = ErrorFrame::controller(controller::RX_PASSIVE);
        let off = ErrorFrame::of_class(class::BUS_OFF);
        let restarted = ErrorFrame::of_class(class::RESTARTED);
        assert_eq!(warn.state_after(Active), Warning);
        assert_eq!(passive.state_after(Warning), Passive);
        assert_eq!(off.state_after(Passive), Off);
        // Off the bus until restarted: a warning or a timeout changes nothing.
        assert_eq!(warn.state_after(Off), Off);
        assert_eq!(
            ErrorFrame::of_class(class::TX_TIMEOUT).state_after(Off),
            Off
        );
        assert_eq!(restarted.state_after(Off), Active);
        assert_eq!(
            ErrorFrame::controller(controller::ACTIVE).state_after(Passive),
            Active
        );
        // Kinds that name no state leave it.
        let lost = ErrorFrame::from_parts(class::LOST_ARBITRATION, &[5]);
        assert_eq!(lost.state_after(Warning), Warning);
        assert!(lost.lost_arbitration() && !lost.tx_timeout() && !lost.overflow());
        assert!(ErrorFrame::controller(controller::RX_OVERFLOW).overflow());
        // Both directions' bits in one frame: the worst.
        let both = ErrorFrame::controller(controller::RX_WARNING | controller::TX_PASSIVE);
        assert_eq!(both.state_after(Active), Passive);
        // Controller bits without the controller class are not read.
        let stray = ErrorFrame::from_parts(class::TX_TIMEOUT, &[0, controller::TX_PASSIVE]);
        assert_eq!(stray.state_after(Active), Active);
    }

    #[test]
    fn the_stored_state_reads_back_and_unknown_values_are_bus_off() {
        for s in [
            BusState::Active,
            BusState::Warning,
            BusState::Passive,
            BusState::Off,
        ] {
            assert_eq!(BusState::from_u8(s.as_u8()), s);
        }
        assert_eq!(BusState::from_u8(200), BusState::Off);
        assert_eq!(ErrorFrame::from_parts(1, &[1; 12]).data, [1; 8]);
    }
}
