//! The 1 kHz path allocates nothing (ARCHITECTURE.md's invariants): what the
//! control thread does per step, from the received frame to the command and status frames. The
//! receive decoder, `Core::read_inputs`, `Core::step` (supervision, the four two-time-scale laws
//! with their adaptive references, the cross-wheel limit, the command and status encoding), the
//! accounting and the live board, on the e2e test config, single-threaded, in a braking stop
//! where absd controls. `control_props` proves the same of the laws alone; this test proves it
//! of the step they sit in. Its own test binary: `alloc_count` replaces the global allocator
//! and counts per thread.
//!
//! Not covered here: the daemon's send gate and socket (`runtime::daemon::tx_path`, private to
//! the daemon) and the receive thread.

mod alloc_count;
mod support;

use alloc_count::allocations;
use support::{decode_command, driver_brake, test_config, vehicle_motion, wheel_speeds, CoreRig};

const R: f64 = 0.31;
const DRIVER_BAR: f64 = 120.0;

#[test]
fn a_braking_stop_allocates_nothing_from_frame_to_command() {
    // The counter works: an allocation on this thread is seen.
    let seen = allocations();
    drop(std::hint::black_box(Vec::<u8>::with_capacity(16)));
    assert!(allocations() > seen);

    let r = test_config(&[("loop.idle_timeout_periods", "5000")]);
    let mut rig = CoreRig::new(&r);
    let ws_slot = r.plan.wheels[0].slot;
    // A car decelerating at 8 m/s² from 25 m/s, its wheels' slip sweeping 0.02 → 0.30 every
    // 100 ms (front and rear out of phase): absd sees slip past any reference and intervenes.
    let warm_up = 1000u64;
    let (mut counted_steps, mut allocs, mut abs_commands, mut status_pages) = (0u64, 0, 0, 0);
    for k in 0..3000u64 {
        let t = k as f64 * 1e-3;
        let v = 25.0 - 8.0 * t;
        let slip = |phase: f64| 0.02 + 0.28 * ((t * 10.0 + phase).fract());
        let omega = [
            Some(v * (1.0 - slip(0.0)) / R),
            Some(v * (1.0 - slip(0.0)) / R),
            Some(v * (1.0 - slip(0.5)) / R),
            Some(v * (1.0 - slip(0.5)) / R),
        ];
        let c10 = (k / 10) as u8 & 15;
        let frames = [
            (k % 10 == 0).then(|| vehicle_motion(v, -8.0, c10)),
            (k % 10 == 0).then(|| driver_brake(DRIVER_BAR, true, c10)),
            Some(wheel_speeds(omega, k as u8 & 15)),
        ];
        let now = k * r.plan.period_ns;
        let before = allocations();
        let mut triggered = false;
        for f in frames.iter().flatten() {
            triggered |= rig.receive(f, now) == Some(ws_slot);
        }
        assert!(triggered, "step {k}: the wheel-speed frame did not trigger");
        let out = rig.step(now);
        rig.core.account(&rig.counters, &out);
        rig.counters.live.publish(&rig.core.live());
        let after = allocations();
        if k < warm_up {
            continue;
        }
        counted_steps += 1;
        allocs += after - before;
        let cmd = decode_command(out.command.as_ref().expect("a command every step"));
        abs_commands += u64::from(cmd.abs.iter().any(|&a| a));
        status_pages += out.status.iter().flatten().count();
    }
    // The stop exercised what it claims to: absd controlled and reported.
    assert!(
        abs_commands > counted_steps / 5,
        "absd intervened in only {abs_commands} of {counted_steps} steps"
    );
    assert!(
        status_pages >= 150,
        "{status_pages} status pages in {counted_steps} steps"
    );
    assert_eq!(
        allocs, 0,
        "{allocs} allocations in {counted_steps} steps from frame to command"
    );
}
