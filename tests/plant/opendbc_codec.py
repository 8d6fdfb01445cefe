"""The plant's frames as a real vehicle sends them: packed by opendbc's CANPacker from the
vehicle's own DBC, checksums and counters included.

Why opendbc's packer and not cantools: it is the reference implementation of the vehicle
checksum families absd checks (tests/differential/test_checksums.py compares absd with it), and
it packs every DBC of the opendbc package, including those cantools cannot load. Each car maps
the plant's quantities onto its messages (Car); what a car's bus does not carry (the driver's
master-cylinder pressure on most of them) is sent from abs.dbc as before, and absd's config for
that car reads it from there (systemd/examples/*.toml say which). The brake command and the
status frames stay on abs.dbc, decoded by the base Codec.

The plant hands this codec its whole step (Plant.sensor_frames calls `sensor_frames(plant)`):
every 10th step the car's slow messages (acceleration, driver demand), then its wheel-speed
message, which triggers absd's step in lockstep. Values are clamped to what the field can carry
without reaching the all-ones raw value (absd's "signal not available").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from opendbc.can.dbc import DBC
from opendbc.can.packer import CANPacker

from . import codec as cc

G = 9.80665
KMH_PER_MPS = 3.6


@dataclass(frozen=True)
class Car:
    """How one vehicle's DBC carries what the plant measures."""

    config: str  # systemd/examples/<config>.toml
    dbc: str  # opendbc name (file name without .dbc)
    wheels: tuple[str, tuple[str, str, str, str], str]  # message, signals FL FR RL RR, unit
    ax: tuple[str, str, float] | None  # message, signal, field units per m/s^2
    driver: tuple[str, str] | None  # message, signal in bar, when the car's bus carries it
    fd: bool = False


CARS = {
    "ford_fusion_2018": Car(
        "ford_fusion_2018", "ford_fusion_2018_pt",
        ("WheelSpeed_CG1", ("WhlFl_W_Meas", "WhlFr_W_Meas", "WhlRl_W_Meas", "WhlRr_W_Meas"), "rad/s"),
        ("Accel_Data", "VehLong_A_Actl", 1.0), None),
    "hyundai_kia_generic": Car(
        "hyundai_kia_generic", "hyundai_kia_generic",
        ("WHL_SPD11", ("WHL_SPD_FL", "WHL_SPD_FR", "WHL_SPD_RL", "WHL_SPD_RR"), "km/h"),
        ("ESP12", "LONG_ACCEL", 1.0), ("ESP12", "CYL_PRES")),
    "hyundai_canfd": Car(
        "hyundai_canfd", "hyundai_canfd_generated",
        ("WHEEL_SPEEDS", ("WHL_SpdFLVal", "WHL_SpdFRVal", "WHL_SpdRLVal", "WHL_SpdRRVal"), "km/h"),
        ("IMU_01_10ms", "IMU_LongAccelVal", 1.0 / G), None, fd=True),
}


class VehicleCodec(cc.Codec):
    """abs.dbc's Codec (commands, status, DRIVER_BRAKE) plus one car's sensor frames."""

    def __init__(self, car: Car, wheel_radius_m: float):
        super().__init__()
        self.car = car
        self.radius = wheel_radius_m
        self.packer = CANPacker(car.dbc)
        self.vdbc = DBC(car.dbc)
        self.ID_WHEEL_SPEEDS = self.vdbc.name_to_msg[car.wheels[0]].address
        self.frames_packed = 0

    def _limits(self, msg: str, sig: str) -> tuple[float, float]:
        s = self.vdbc.name_to_msg[msg].sigs[sig]
        if s.is_signed:
            lo, hi = -(1 << (s.size - 1)), (1 << (s.size - 1)) - 2
        else:
            lo, hi = 0, (1 << s.size) - 2
        a, b = lo * s.factor + s.offset, hi * s.factor + s.offset
        return min(a, b), max(a, b)

    def _pack(self, msg: str, values: dict[str, float]) -> tuple[int, bytes]:
        clamped = {}
        for name, v in values.items():
            lo, hi = self._limits(msg, name)
            clamped[name] = lo if v < lo else (hi if v > hi else v)
        addr, data, _ = self.packer.make_can_msg(msg, 0, clamped)
        self.frames_packed += 1
        return addr, data

    def wheel_values(self, omegas) -> dict[str, float]:
        msg, sigs, unit = self.car.wheels
        k = 1.0 if unit == "rad/s" else self.radius * KMH_PER_MPS
        return {s: w * k for s, w in zip(sigs, omegas)}

    def sensor_frames(self, plant) -> list[tuple[int, bytes]]:
        out = []
        v, t = plant.veh, plant.t
        if plant.k % 10 == 0:
            per_msg: dict[str, dict[str, float]] = {}
            if self.car.ax:
                m, s, k = self.car.ax
                per_msg.setdefault(m, {})[s] = v.ax * k
            mc = plant.driver.master_cylinder(t)
            if self.car.driver:
                m, s = self.car.driver
                per_msg.setdefault(m, {})[s] = mc
            for m, vals in per_msg.items():
                out.append(self._pack(m, vals))
            if not self.car.driver:
                out.append((cc.ID_DRIVER_BRAKE, self.driver_brake(mc, plant.driver.pedal(t))))
        om = v.omega
        if plant.scn.noise_radps > 0.0:
            om = [w + plant.rng.gauss(0.0, plant.scn.noise_radps) for w in om]
        if any(not math.isfinite(w) for w in om):
            raise ValueError(f"non-finite wheel speed {om}")
        out.append(self._pack(self.car.wheels[0], self.wheel_values(om)))
        return out
