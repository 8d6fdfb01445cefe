//! (module being written)
pub const WHEEL_NAMES: [&str; 4] = ["fl", "fr", "rl", "rr"];
pub mod resolve {
    pub const MAX_SLOTS: usize = 8;
    pub const MAX_VALUES: usize = 8;
}
