"""The plant's vehicle frames (tests/plant/opendbc_codec.py) as absd reads them, on the host.

The vehicle end-to-end stops (tests/e2e/test_vehicles.py) need vcan0 and a guest; this checks
the same mapping without a bus: for each car, a few plant steps with known wheel speeds,
acceleration and master-cylinder pressure are packed by the vehicle codec (opendbc's CANPacker),
decoded by `absd decode --integrity` with the car's DBC, and converted the way the car's example
config tells absd to: every value must come back within one raw step of the field, and every
frame with a checksum or counter must pass absd's check.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

sys.path.insert(0, str(Path(__file__).resolve().parent))
from compare import REPO, find_absd  # noqa: E402
from corpus import opendbc_files, opendbc_generated  # noqa: E402

sys.path.insert(0, str(REPO))
from tests.plant.opendbc_codec import CARS, G, KMH_PER_MPS, VehicleCodec  # noqa: E402

RADIUS = 0.31


def dbc_path(name: str) -> Path:
    for p in opendbc_files() + opendbc_generated():
        if p.stem == name:
            return p
    raise FileNotFoundError(name)


def plant_at(k: int) -> SimpleNamespace:
    w = 30.0 - 0.05 * k
    veh = SimpleNamespace(omega=[w, w + 0.3, w - 0.7, w + 1.1], ax=-3.0 - 0.1 * k)
    driver = SimpleNamespace(master_cylinder=lambda t: 40.0 + k, pedal=lambda t: True)
    return SimpleNamespace(k=k, t=k * 0.001, veh=veh, driver=driver,
                           scn=SimpleNamespace(noise_radps=0.0), rng=None)


def test_vehicle_frames_decode_as_the_plant_sent_them():
    absd = find_absd()
    checked = 0
    for name, car in sorted(CARS.items()):
        codec = VehicleCodec(car, RADIUS)
        lines, truth = [], []
        for k in range(0, 40, 5):
            p = plant_at(k)
            for fid, data in codec.sensor_frames(p):
                sep = "##0" if len(data) > 8 else "#"
                lines.append(f"({len(lines)}.0) vcan0 {fid:03X}{sep}{data.hex()}")
                truth.append(p)
        out = subprocess.run([str(absd), "decode", "--dbc", str(dbc_path(car.dbc)), "--format", "json", "--integrity"],
                             input="\n".join(lines).encode() + b"\n", capture_output=True, check=True)
        objs = {o["t"]: o for o in map(json.loads, out.stdout.decode().splitlines())}
        wmsg, wsigs, unit = car.wheels
        for i, p in enumerate(truth):
            o = objs.get(float(i))
            if o is None:
                continue  # abs.dbc's DRIVER_BRAKE: not in this car's DBC
            assert o["integrity"] in ("ok", "no check"), (name, lines[i], o["integrity"])
            s = o["signals"]
            if o["name"] == wmsg:
                k = 1.0 if unit == "rad/s" else RADIUS * KMH_PER_MPS
                for sig, w in zip(wsigs, p.veh.omega):
                    assert abs(s[sig] / k - w) <= 0.04 / k + 1e-9 if unit == "rad/s" else abs(s[sig] - w * k) <= 0.03125, \
                        (name, sig, s[sig], w)
                checked += 1
            if car.ax and o["name"] == car.ax[0]:
                got = s[car.ax[1]] / car.ax[2]
                assert abs(got - p.veh.ax) < 0.05 * (G if car.ax[2] != 1.0 else 1.0) + 0.01, (name, got, p.veh.ax)
                checked += 1
            if car.driver and o["name"] == car.driver[0]:
                assert abs(s[car.driver[1]] - p.driver.master_cylinder(0)) <= 0.1, (name, s)
                checked += 1
        if name == "hyundai_canfd":
            assert any(o["name"] == "WHEEL_SPEEDS" and o["integrity"] == "ok" for o in objs.values())
    print(f"\nvehicle frames: {checked} values checked for {len(CARS)} cars")
    assert checked >= 3 * 8
