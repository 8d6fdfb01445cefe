"""The vehicles of the test matrix, as data sheets: what a calibration engineer would be given.

Why three and why these: a controller tuned on one car can depend on its numbers without anyone
noticing, so the matrix brakes cars that differ where slip control is sensitive: wheel inertia
against tyre force (how fast slip moves per N m), load transfer (CG height over wheelbase: how
far the axle loads move from the static figures the controller is configured with), brake gain
per axle (torque per bar, and so what a rate limit in bar/s means in N m/s), and the driver's
pedal.

- ``hatchback``: the reference sheet's 1230 kg car the plant has always simulated
  (tests/BUS-CONTRACT.md "Plant defaults"); the driver reaches 150 bar in 0.2 s.
- ``suv``: issue 8's heavy high-CG SUV: 1850 kg, wheel radius 0.35 m, CG 0.65 m high, wheelbase
  2.85 m. Chosen to be plausible for a mid-size SUV: 54 % of the weight on the front axle
  (CG 1.30 m behind it), track 1.62 m, yaw inertia 0.95 m a b = 3500 kg m^2 (the hatchback's
  1800 is 0.89 m a b), wheel + disc + hub inertia 1.0 kg m^2 for 18-inch wheels. Brake gains
  28 / 12 N m/bar: the front wheels lock near 90 bar at 1 g with the dynamic load, the rear ones
  near 60 bar, the same balance as the hatchback's. The issue's driver reaches 150 bar in 0.15 s.
- ``van``: a loaded 3.5 t panel van (3300 kg laden). The third vehicle is this rather than a light
  car because it is the other extreme on every axis above: the heaviest, a long wheelbase
  (3.66 m) with the CG high (0.85 m, load on the floor) and far back (45 % front, CG 2.01 m
  behind the front axle: the rear axle carries the load, so unlike both cars its static rear
  load exceeds the front one), large inertia per wheel (1.2 kg m^2, twin-piston discs, 16-inch
  steel wheels, r 0.34 m), yaw inertia 0.95 m a b = 10400 kg m^2, track 1.72 m, and big
  gains (45 / 30 N m/bar) so that a given bar/s is a much faster torque rate than on the cars.
  A van driver's pedal stroke is longer: 150 bar in 0.25 s.
"""

from __future__ import annotations

from dataclasses import dataclass

from .car_dynamics import G, VehicleParams


@dataclass(frozen=True)
class DataSheet:
    name: str
    vehicle: VehicleParams
    ramp_s: float  # driver: time to the full master-cylinder pressure
    mc_max_bar: float = 150.0
    description: str = ""

    def static_loads(self) -> list[float]:
        return self.vehicle.static_loads()

    def lock_pressures(self, mu: float, decel_g: float | None = None) -> tuple[float, float]:
        """Line pressure (bar) at which a front / rear wheel's brake torque reaches mu times its
        dynamic load while the car decelerates at decel_g (default mu) g: a sanity figure of
        the brake balance, used in the data-sheet tests."""
        v = self.vehicle
        z = mu if decel_g is None else decel_g
        dl = v.mass_kg * G * z * v.cg_height_m / v.wheelbase_m / 2.0
        f, _, r, _ = v.static_loads()
        R = v.wheel_radius_m
        return ((f + dl) * mu * R / v.brake_gain_front_nm_per_bar,
                (r - dl) * mu * R / v.brake_gain_rear_nm_per_bar)


DATA_SHEETS: dict[str, DataSheet] = {
    "hatchback": DataSheet("hatchback", VehicleParams(), ramp_s=0.2,
                           description="1230 kg hatchback (the reference sheet's car)"),
    "suv": DataSheet("suv", VehicleParams(
        mass_kg=1850.0, wheel_radius_m=0.35, wheel_inertia_kgm2=1.0, cg_height_m=0.65,
        wheelbase_m=2.85, cg_to_front_m=1.30, track_m=1.62, yaw_inertia_kgm2=3500.0,
        brake_gain_front_nm_per_bar=28.0, brake_gain_rear_nm_per_bar=12.0, steering_ratio=16.0,
        load_transfer_lag_s=0.03), ramp_s=0.15,
        description="1850 kg SUV, CG 0.65 m (issue 8)"),
    "van": DataSheet("van", VehicleParams(
        mass_kg=3300.0, wheel_radius_m=0.34, wheel_inertia_kgm2=1.2, cg_height_m=0.85,
        wheelbase_m=3.66, cg_to_front_m=2.01, track_m=1.72, yaw_inertia_kgm2=10400.0,
        brake_gain_front_nm_per_bar=45.0, brake_gain_rear_nm_per_bar=30.0, steering_ratio=18.0,
        load_transfer_lag_s=0.04), ramp_s=0.25,
        description="3300 kg loaded van, rear-heavy, CG 0.85 m"),
}
