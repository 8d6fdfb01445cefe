//! Physics checks of the four-wheel plant against hand computation.

use super::*;

use crate::sim::tyre::Surface;

const WET_COBBLE: Surface = Surface::CobblestoneWet;
const DRY_ASPHALT: Surface = Surface::DryAsphalt;

fn uniform(c: Surface) -> Vec<RoadSegment> {
    vec![RoadSegment {
        from_m: 0.0,
        curve: c.curve(),
    }]
}

#[test]
fn static_loads_match_the_bus_contract() {
    // tests/BUS-CONTRACT.md: 3480 N per front wheel, 2552 N per rear wheel.
    let l = VehicleParams::default().static_loads_n();
    assert!((l[0] - 3480.0).abs() < 1.0 && l[0] == l[1], "{l:?}");
    assert!((l[2] - 2552.0).abs() < 1.0 && l[2] == l[3], "{l:?}");
}

#[test]
fn load_transfer_is_consistent_with_the_deceleration() {
    let p = VehicleParams::default();
    for mu in [
        [0.8, 0.8, 0.8, 0.8],
        [1.1, 1.0, 0.4, 0.3],
        [0.2, 0.2, 1.2, 1.2],
    ] {
        let d = p.deceleration(&mu);
        let fz = p.loads_n(d);
        let force: f64 = (0..4).map(|i| mu[i] * fz[i]).sum();
        assert!((force - p.mass_kg * d).abs() < 1e-6, "{mu:?}");
        assert!((fz.iter().sum::<f64>() - p.mass_kg * G).abs() < 1e-6);
    }
    // Equal friction everywhere: D = g mu whatever the geometry.
    assert!((p.deceleration(&[0.5; 4]) - 0.5 * G).abs() < 1e-12);
    // 1 g moves m g h / L = 1230 * 9.81 * 0.55 / 2.6 = 2552.5 N to the front axle.
    let shift = p.loads_n(G)[0] - p.loads_n(0.0)[0];
    assert!((2.0 * shift - 1230.0 * G * 0.55 / 2.6).abs() < 1e-6);
}

#[test]
fn free_rolling_keeps_its_speed() {
    let cfg = Vehicle4Config {
        v0_mps: 12.0,
        max_time_s: 1.0,
        feed: SpeedFeed::True,
        ..Default::default()
    };
    let r = run(&cfg, &uniform(DRY_ASPHALT), |_| 0.0).unwrap();
    assert!(!r.stopped);
    assert!((r.stopping_distance_m - 12.0).abs() < 1e-6, "{r:?}");
}

#[test]
fn locked_wheels_stop_in_v0_squared_over_two_g_mu_of_one() {
    // No ABS, full demand at once: the wheels lock within ~10 ms and the car slides on mu(1)
    // (equal on all four wheels, so load transfer does not matter).
    for (c, v0) in [(WET_COBBLE, 10.0), (DRY_ASPHALT, 27.8)] {
        let cfg = Vehicle4Config {
            v0_mps: v0,
            driver_ramp_s: 0.0,
            feed: SpeedFeed::True,
            ..Default::default()
        };
        let r = run(&cfg, &uniform(c), |i| i.driver_torque_nm).unwrap();
        let want = v0 * v0 / (2.0 * G * c.curve().mu(1.0));
        assert!(r.stopped);
        assert!(
            (r.stopping_distance_m / want - 1.0).abs() < 0.01,
            "{} vs {want}",
            r.stopping_distance_m
        );
        assert!(r.lock_time_s > 0.9 * (v0 - 15.0 / 3.6) / (G * c.curve().mu(1.0)));
    }
}

#[test]
fn mu_jump_is_crossed_by_the_front_axle_first() {
    // 300 N m per wheel (3.1 m/s^2, far from lock on dry asphalt); ice from 3.1 m: the front
    // axle (1.1 m ahead of the CG) gets there after 2.0 m, about 0.21 s, the rear axle 2.6 m
    // later, at 8.5-10 m/s: 0.26-0.31 s after the front.
    let road = vec![
        RoadSegment {
            from_m: 0.0,
            curve: DRY_ASPHALT.curve(),
        },
        RoadSegment {
            from_m: 3.1,
            curve: Surface::Ice.curve(),
        },
    ];
    let cfg = Vehicle4Config {
        v0_mps: 10.0,
        max_time_s: 1.0,
        feed: SpeedFeed::True,
        ..Default::default()
    };
    let mut front_locked_at = None;
    let mut rear_locked_at = None;
    let mut t = 0.0;
    run(&cfg, &road, |i| {
        if i.wheel == 0 {
            t += i.dt_s;
        }
        let locked = i.omega_radps * 0.31 < 0.5 * i.v_ref_mps;
        if locked && i.wheel == 0 && front_locked_at.is_none() {
            front_locked_at = Some(t);
        }
        if locked && i.wheel == 2 && rear_locked_at.is_none() {
            rear_locked_at = Some(t);
        }
        300.0
    })
    .unwrap();
    let (f, r) = (front_locked_at.unwrap(), rear_locked_at.unwrap());
    assert!((0.2..0.3).contains(&f), "front {f}");
    assert!((0.26..0.31).contains(&(r - f)), "rear {r} front {f}");
}

#[test]
fn bad_settings_are_refused() {
    let cfg = Vehicle4Config {
        plant_dt_s: 0.0,
        ..Default::default()
    };
    assert!(run(&cfg, &uniform(DRY_ASPHALT), |_| 0.0).is_none());
    assert!(run(&Vehicle4Config::default(), &[], |_| 0.0).is_none());
}
