//! A hostile bus against the whole in-memory daemon (frame trigger, the e2e
//! test config): a flood of random frames on the three input identifiers, a
//! second sender interleaved with the legitimate one, a lone spoofer taking
//! over, forged driver demands, and the wheel-speed glitch after a gap. The
//! invariants checked on every command absd sends: never above the driver's
//! demand, never below it on a wheel that has no reason for ABS (the wheels
//! roll freely in these runs, so any reduced pressure was caused by forged
//! data).

use crate::support;

use absd::frame::Frame;
use embedded_can::Frame as _;
use std::time::{Duration, Instant};
use support::*;

const R: f64 = 0.31;
const V: f64 = 20.0;
const DRIVER: f64 = 100.0;

fn free() -> f64 {
    V / R
}

/// xorshift64*: a reproducible attacker.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn frame(&mut self) -> Frame {
        let id = [0x0A0, 0x0B0, 0x0C0][(self.next() % 3) as usize];
        let len = if id == 0x0C0 { 4 } else { 8 };
        let bytes = self.next().to_le_bytes();
        Frame::data_frame(absd::frame::make_id(id, false).unwrap(), &bytes[..len]).unwrap()
    }
}

/// What the daemon sent in one plant step, read after the loop went quiet.
#[derive(Default)]
struct Seen {
    commands: Vec<Command>,
    integrity_flag: Vec<bool>,
    integrity_count: Vec<u64>,
}

fn quiet(h: &Harness) -> Seen {
    let t = Instant::now();
    loop {
        let n = h.run().steps();
        std::thread::sleep(Duration::from_millis(3));
        if h.run().steps() == n || t.elapsed() > Duration::from_secs(2) {
            break;
        }
    }
    let mut s = Seen::default();
    for f in h.port.drain() {
        match f.raw_id() {
            0x100 => s.commands.push(decode_command(&f)),
            0x110 => {
                let d = f.data();
                if let (0, Some(_)) = decode_status(&f) {
                    s.integrity_flag.push(unpack(d, 22, 1) == 1);
                    s.integrity_count.push(unpack(d, 48, 4));
                }
            }
            _ => {}
        }
    }
    s
}

/// One plant step without waiting for exactly one command (an attacker's
/// accepted frames trigger steps of their own).
fn plant_step(h: &mut Harness, ws: Option<[Option<f64>; 4]>, extra: &[Frame]) -> Seen {
    let clean = (ws.is_some() && extra.is_empty()).then(|| h.run().steps());
    if h.k.is_multiple_of(10) {
        h.send_slow(Some(V), Some(DRIVER));
    }
    for f in extra {
        h.port.send(*f);
    }
    if let Some(w) = ws {
        let c = h.next_ws_counter();
        h.port.send(wheel_speeds(w, c));
    }
    h.k += 1;
    // A clean wheel-speed frame triggers a step: wait for it first (a loaded
    // host can delay it beyond the 3 ms that otherwise count as quiet).
    if let Some(n) = clean {
        h.wait_steps(n + 1);
    }
    quiet(h)
}

fn assert_never_above_nor_released(cmds: &[Command], what: &str) {
    for c in cmds {
        for k in 0..4 {
            assert!(
                c.bar[k] <= DRIVER + 1e-9,
                "{what}: {} bar above the driver's {DRIVER}",
                c.bar[k]
            );
            assert!(
                c.bar[k] >= DRIVER - 1e-9,
                "{what}: wheel {k} released to {} bar on free-rolling wheels",
                c.bar[k]
            );
        }
    }
}

#[test]
fn flood_on_all_inputs_never_raises_nor_releases_and_falls_back() {
    let mut h = Harness::start(&frame_config());
    for _ in 0..30 {
        let s = plant_step(&mut h, Some([Some(free()); 4]), &[]);
        assert_eq!(s.commands.len(), 1);
        assert_never_above_nor_released(&s.commands, "before the flood");
    }
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let mut all = vec![];
    let mut flagged_at = None;
    let mut last_command_step = 0;
    for k in 0..300 {
        let flood: Vec<Frame> = (0..40).map(|_| rng.frame()).collect();
        let s = plant_step(&mut h, Some([Some(free()); 4]), &flood);
        if flagged_at.is_none() && s.integrity_flag.iter().any(|&f| f) {
            flagged_at = Some(k);
        }
        if !s.commands.is_empty() {
            last_command_step = k;
        }
        all.extend(s.commands);
    }
    assert_never_above_nor_released(&all, "during the flood");
    let flagged_at = flagged_at.expect("FLT_RX_INTEGRITY never set");
    assert!(flagged_at <= 10, "flagged only at plant step {flagged_at}");
    // The driver's demand is compromised: absd withholds its commands (the
    // brake system falls back to conventional braking).
    assert!(
        last_command_step < 5,
        "commands until plant step {last_command_step} of the flood"
    );
    let c = &h.run().counters;
    assert!(
        c.commands_withheld
            .load(std::sync::atomic::Ordering::Relaxed)
            > 100
    );
    assert_eq!(
        c.fault_bits.load(std::sync::atomic::Ordering::Relaxed) & (1 << 6),
        1 << 6,
        "STATUS= fault bit 6 (input compromised)"
    );
}

#[test]
fn interleaved_second_sender_degrades_every_wheel_it_carries() {
    let mut h = Harness::start(&frame_config());
    for _ in 0..30 {
        plant_step(&mut h, Some([Some(free()); 4]), &[]);
    }
    // The attacker interleaves its own sequence (counter + 8) with a locked
    // front-left wheel.
    let mut atk = h.k as u8 + 8;
    let mut cmds = vec![];
    let mut flags = vec![];
    for _ in 0..60 {
        let f = wheel_speeds([Some(0.0), Some(free()), Some(free()), Some(free())], atk);
        atk = atk.wrapping_add(1);
        let s = plant_step(&mut h, Some([Some(free()); 4]), &[f]);
        cmds.extend(s.commands);
        flags.extend(s.integrity_flag);
    }
    assert_never_above_nor_released(&cmds, "second sender");
    // Each sequence breaks the other's, so every frame is rejected: in frame
    // mode no step runs and absd falls silent (the brake system's fallback);
    // in timer mode (hostile_timer.rs) the wheels degrade and commands go on.
    assert!(cmds.len() <= 1, "{} commands", cmds.len());
    // Silent means no status page either: no step, no page. (This read
    // `flags.iter().all(..)` until 2026-12-25, which passed on the empty
    // list it always had. FLT_RX_INTEGRITY comes with the idle step 1 s
    // later, where the e2e suite's second sender sees it.)
    assert!(
        flags.is_empty(),
        "status pages while no step runs: {flags:?}"
    );
}

#[test]
fn lone_spoofer_with_a_locked_wheel_is_a_sender_change() {
    let mut h = Harness::start(&frame_config());
    for _ in 0..30 {
        plant_step(&mut h, Some([Some(free()); 4]), &[]);
    }
    // The legitimate sender is gone; the attacker starts its own sequence.
    let mut atk = h.k as u8 + 8;
    let mut cmds = vec![];
    let mut counts = vec![];
    for _ in 0..200 {
        let f = wheel_speeds([Some(0.0), Some(free()), Some(free()), Some(free())], atk);
        atk = atk.wrapping_add(1);
        let s = plant_step(&mut h, None, &[f]);
        cmds.extend(s.commands);
        counts.extend(s.integrity_count);
    }
    assert_never_above_nor_released(&cmds, "lone spoofer");
    assert!(cmds.len() >= 190, "driver demand fine: commands go on");
    assert_eq!(
        counts.last(),
        Some(&1),
        "one compromise, latched: {counts:?}"
    );
    // The fault memory's freeze frame (the event's values, from the step
    // that judged the sender change) shows the car's FL speed, the last
    // trusted one, not the spoofer's locked wheel that was the evidence.
    let frames: Vec<_> = h
        .run()
        .events
        .try_iter()
        .filter_map(|e| match e {
            absd::runtime::telemetry::Event::Input {
                input: absd::runtime::telemetry::InputId::Wheel(0),
                transition: absd::supervisor::Transition::Fault(_),
                live,
                ..
            } => Some(live.wheel_mps),
            _ => None,
        })
        .collect();
    let fl = frames.first().expect("FL's fault event");
    let car = V;
    assert!(
        (fl[0] - car).abs() < 0.01 * car,
        "FL in the freeze frame: {fl:?}, the car {car} m/s"
    );
}

#[test]
fn seamless_spoofer_is_the_limit_without_authentication() {
    // An attacker who continues the counter sequence with values the wheel
    // could physically have is indistinguishable from the sensor: the README
    // says so, and SecOC (tests/hostile_secoc.rs) is what rejects it.
    let mut h = Harness::start(&frame_config());
    for _ in 0..30 {
        plant_step(&mut h, Some([Some(free()); 4]), &[]);
    }
    let mut fl = free();
    let mut released = false;
    for _ in 0..200 {
        fl = (fl - 2000.0 * 0.001 / R).max(0.0); // -2000 m/s^2 at the rim: below the bound
        let s = plant_step(
            &mut h,
            Some([Some(fl), Some(free()), Some(free()), Some(free())]),
            &[],
        );
        released |= s.commands.iter().any(|c| c.bar[0] < DRIVER - 1.0);
    }
    assert!(released, "a plausible forged lock-up is acted on");
}

fn driver_frame(bar: f64, pedal: bool, counter: u8) -> Frame {
    driver_brake(bar, pedal, counter)
}

#[test]
fn forged_driver_demands_are_implausible() {
    for (forged, pedal, what) in [
        (281.6, true, "a jump above the driver"),
        (0.0, true, "a drop to nothing"),
        (60.0, false, "pressure with the pedal released"),
    ] {
        let mut h = Harness::start(&frame_config());
        for _ in 0..25 {
            plant_step(&mut h, Some([Some(free()); 4]), &[]);
        }
        // Seamless: the forged frame takes the legitimate sender's next
        // counter and the sender continues after it, so no counter breaks;
        // only the value gives it away.
        let f = driver_frame(forged, pedal, h.db_counter);
        h.db_counter = (h.db_counter + 1) & 15;
        let mut cmds = vec![];
        cmds.extend(plant_step(&mut h, Some([Some(free()); 4]), &[f]).commands);
        for _ in 0..60 {
            cmds.extend(plant_step(&mut h, Some([Some(free()); 4]), &[]).commands);
        }
        assert_never_above_nor_released(&cmds, what);
        assert!(cmds.len() < 61, "{what}: some commands withheld");
    }
}

#[test]
fn driver_ramp_of_a_real_master_cylinder_is_accepted() {
    // 0 -> 150 bar in 0.2 s (the plant's ramp, 750 bar/s): every step commands.
    let mut h = Harness::start(&frame_config());
    let mut n = 0;
    for k in 0..300u64 {
        let p = (k as f64 * 0.75).min(150.0);
        if k % 10 == 0 {
            h.send_slow(Some(V), Some(p));
        }
        let c = h.next_ws_counter();
        h.port.send(wheel_speeds([Some(free()); 4], c));
        h.k += 1;
        h.wait_steps(k + 1);
        n += usize::from(h.collect().command.is_some());
    }
    assert_eq!(n, 300);
}

/// The e2e second sender, in memory: frame mode with a short idle timeout,
/// so that the attack spans many idle steps (each after a silence in loop
/// time). It is one compromise of each wheel, a second sender (DTC 0x82),
/// not a flood, and it is not cleared and raised again at each idle step.
#[test]
fn a_second_sender_past_the_idle_steps_is_one_second_sender_compromise() {
    use absd::runtime::telemetry::{Event, InputId};
    use absd::supervisor::integrity::Compromise;
    use absd::supervisor::{FaultReason, Transition};
    let mut h = Harness::start(&test_config(&[("loop.idle_timeout_periods", "20")]));
    for _ in 0..30 {
        plant_step(&mut h, Some([Some(free()); 4]), &[]);
    }
    let _ = h.run().events.try_iter().count();
    let steps_before = h.run().steps();
    let mut atk = h.k as u8 + 8;
    for _ in 0..80 {
        let f = wheel_speeds([Some(0.0), Some(free()), Some(free()), Some(free())], atk);
        atk = atk.wrapping_add(1);
        plant_step(&mut h, Some([Some(free()); 4]), &[f]);
    }
    let idle_steps = h.run().steps() - steps_before;
    assert!(idle_steps >= 4, "{idle_steps} steps during the attack");
    let mut per_wheel = [const { Vec::new() }; 4];
    for e in h.run().events.try_iter() {
        if let Event::Input {
            input: InputId::Wheel(k),
            transition,
            ..
        } = e
        {
            per_wheel[k as usize].push(transition);
        }
    }
    for (k, t) in per_wheel.iter().enumerate() {
        assert_eq!(
            t,
            &[Transition::Fault(FaultReason::Compromised(
                Compromise::Interleaved
            ))],
            "wheel {k} over {idle_steps} steps"
        );
    }
}

/// 20 % random loss on a busy gateway loses 4 wheel-speed frames in a row
/// now and then, and twice within the interleave window too. Each gap
/// breaks the counter forward; the frame after it is rejected and the one
/// after that continues the sequence. Single-threaded (receive decoder and
/// core, frame trigger), so that the count is exact: no compromise, every
/// wheel usable, and every frame the core takes answered with a command.
#[test]
fn frames_lost_in_a_row_twice_close_together_are_no_second_sender() {
    // A wheel-speed timeout of 20 ms: with the e2e config's 5 ms a gap of 4
    // frames plus the rejected one is a silence, which a restart explains.
    let r = test_config(&[
        ("loop.idle_timeout_periods", "5000"),
        ("supervisor.wheel_speed_timeout_periods", "20"),
    ]);
    let mut rig = CoreRig::new(&r);
    let ws_slot = r.plan.wheels[0].slot;
    // Frames 100-103 and 120-124 are lost: two gaps 16 frames apart.
    let lost = |k: u64| (100..104).contains(&k) || (120..125).contains(&k);
    let (mut steps, mut commands) = (0, 0);
    for k in 0..400u64 {
        let now = k * r.plan.period_ns;
        let mut frames = vec![];
        if k % 10 == 0 {
            frames.push(vehicle_motion(V, -5.0, (k / 10) as u8 & 15));
            frames.push(driver_brake(DRIVER, true, (k / 10) as u8 & 15));
        }
        if !lost(k) {
            frames.push(wheel_speeds([Some(free()); 4], k as u8 & 15));
        }
        let mut triggered = false;
        for f in &frames {
            triggered |= rig.receive(f, now) == Some(ws_slot);
        }
        if triggered {
            let out = rig.step(now);
            steps += 1;
            commands += u64::from(out.command.is_some());
        }
    }
    assert_eq!(rig.core.compromises(), 0, "no second sender");
    assert!(
        rig.core.report.iter().all(|w| w.usable),
        "every wheel usable"
    );
    // 400 frames, 9 lost, 2 rejected (the first after each gap).
    assert_eq!(steps, 400 - 9 - 2);
    assert_eq!(commands, steps);
}
