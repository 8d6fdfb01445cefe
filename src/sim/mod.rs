//! (module being written)

// Four-wheel straight-line braking (owner: refspeed).
pub mod vehicle4;
