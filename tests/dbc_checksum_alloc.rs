//! The vehicle checksum families verify a frame, and the per-frame check
//! (checksum + alive counter) judges it, without allocating (they run in the
//! receive path): counted with a global allocator, per thread.

mod alloc_count;

use absd::dbc::integrity::FAMILIES;
use absd::dbc::Database;
use alloc_count::allocations;

#[test]
fn every_family_verifies_without_allocating() {
    // One message per frame length absd's families meet (8 and 64 bytes).
    // Whether a family accepts its checksum in this place does not matter
    // here (Honda's belongs in the last byte); the work is the same.
    let text = "VERSION \"\"\nNS_ :\nBS_:\nBU_: A\n\
        BO_ 262 M8: 8 A\n SG_ CHECKSUM : 0|8@1+ (1,0) [0|255] \"\" A\n SG_ COUNTER : 8|4@1+ (1,0) [0|15] \"\" A\n\
        BO_ 160 M64: 64 A\n SG_ CHECKSUM : 0|16@1+ (1,0) [0|65535] \"\" A\n SG_ COUNTER : 16|8@1+ (1,0) [0|255] \"\" A\n";
    let db = Database::parse(text, "plain.dbc").unwrap();
    let mut data = [0x5Au8; 64];
    for (family, name) in FAMILIES {
        for m in db.messages() {
            let spec = m.vehicle_e2e(family).unwrap();
            let payload = &mut data[..m.size];
            absd::protection::protect(&spec, payload, 3);
            let mut check = absd::protection::FrameCheck::for_spec(Some(&spec));
            let before = allocations();
            let first = absd::protection::verify(&spec, payload);
            for _ in 0..100 {
                assert_eq!(
                    absd::protection::verify(&spec, payload),
                    first,
                    "{name} {}",
                    m.name
                );
                payload[m.size - 1] ^= 1;
                let _ = absd::protection::verify(&spec, payload);
                let _ = check.check(&spec, payload);
                payload[m.size - 1] ^= 1;
                let _ = check.check(&spec, payload);
            }
            assert_eq!(allocations(), before, "{name} {} allocated", m.name);
        }
    }
}
