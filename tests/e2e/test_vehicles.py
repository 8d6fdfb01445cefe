"""Real cars end to end on vcan0: absd configured with a vehicle example (systemd/examples),
the plant sending that car's frames as its DBC packs them (tests/plant/opendbc_codec.py:
opendbc's CANPacker, checksums and counters included), one stop each, against the same stop
with abs.dbc.

The test config is tests/e2e/absd-test.toml (the plant's wheels, the controller, lockstep) with
the example's [can], [dbc] and [inputs] tables: the DBC paths point at the opendbc package (a
generated DBC is written under its opendbc name, so absd infers its checksum family), and the
wheel-speed cycle is 1 ms because the plant sends the car's wheel-speed message every step to
drive lockstep (the examples give the cars' real cycles). What the car lacks (ground speed on
all three, master-cylinder pressure on two) is what its example config says; the abs.dbc run
has a ground-speed signal, so the comparison includes the reference-speed estimator.

Asserted per car: absd answered every step, rejected none of the car's frames (its status
counter CNT_RX_REJECTED: checksums, counters, lengths, ranges), the stop ended, no wheel locked
above 15 km/h, every status frame decoded, and the stopping distance is within 2 % of the
abs.dbc run's.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

from tests.plant import absd as absd_mod
from tests.plant import runner
from tests.plant.scenario import load
from tests.plant.opendbc_codec import CARS, VehicleCodec

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = "wet_cobblestone"
TOLERANCE = 0.02
_REF: dict[str, float] = {}


def opendbc_dbc(name: str, out_dir: Path) -> Path:
    import importlib.resources

    from opendbc import get_generated_dbcs

    p = Path(str(importlib.resources.files("opendbc") / "dbc" / f"{name}.dbc"))
    if p.exists():
        return p
    gen = out_dir / f"{name}.dbc"
    gen.write_text(get_generated_dbcs()[name])
    return gen


def sections(text: str) -> list[tuple[str, str]]:
    """(header, body) of every table of a TOML text (the text before the first header: '')."""
    out, head, body = [], "", []
    for line in text.splitlines(keepends=True):
        if line.startswith("["):
            out.append((head, "".join(body)))
            head, body = line.strip(), []
        else:
            body.append(line)
    out.append((head, "".join(body)))
    return out


def vehicle_config(car, out_dir: Path) -> Path:
    example = (ROOT / "systemd" / "examples" / f"{car.config}.toml").read_text()
    base = (ROOT / "tests" / "e2e" / "absd-test.toml").read_text()
    taken = ("[can]", "[dbc]", "[inputs")
    parts = [(h, b) for h, b in sections(base) if not h.startswith(taken)]
    for h, b in sections(example):
        if h == "[can]":
            b = re.sub(r'iface = ".*"', 'iface = "vcan0"', b)
        elif h == "[dbc]":
            b = (f'path = "{opendbc_dbc(car.dbc, out_dir)}"\n'
                 f'extra = ["{ROOT / "dbc" / "abs.dbc"}"]\n')
        elif h.startswith("[inputs.wheel_speed."):
            b = re.sub(r"cycle_ms = .*", "cycle_ms = 1.0", b)
        elif not h.startswith(taken):
            continue
        parts.append((h, b))
    cfg = out_dir / f"absd-{car.config}.toml"
    cfg.write_text("".join(f"{h}\n{b}" if h else b for h, b in parts))
    return cfg


def set_mtu(channel: str, mtu: int) -> None:
    """CAN FD frames need an MTU of 72 on vcan (the interface must be down to change it)."""
    cur = int(Path(f"/sys/class/net/{channel}/mtu").read_text())
    if cur != mtu:
        for cmd in (["down"], ["mtu", str(mtu)], ["up"]):
            subprocess.run(["ip", "link", "set", channel, *cmd], check=True)


def stop(binary: Path, config: Path, codec) -> dict:
    """One lockstep stop against a fresh absd with this config (stopped afterwards, so that
    never two absd answer on the bus)."""
    d = absd_mod.Absd(config, binary, trigger="frame")
    try:
        res = runner.run(load(SCENARIO), "lockstep", channel="vcan0", daemon=True, codec=codec)
    finally:
        d.stop(timeout=2.0)
    m = dict(res.metrics)
    m["log"] = d.log_text()[-3000:]
    # absd's own count of input frames it rejected (status page 0), at the end of the stop.
    rej = [x for x in res.column("cnt_rx_rejected") if x == x]
    m["rx_rejected"] = rej[-1] if rej else None
    return m


def check(m: dict, what: str) -> list[str]:
    bad = []
    if m["daemon_silent"]:
        bad.append(f"{what}: absd missed {m['missed_steps']} steps, first at t={m['first_miss_t_s']} s\n{m['log']}")
    if not m["stopped"]:
        bad.append(f"{what}: the stop did not end")
    if m["lock_time_max_s"] > 0.0:
        bad.append(f"{what}: wheel lock above 15 km/h: {m['lock_time_s']} s")
    if m["status_rejected"]:
        bad.append(f"{what}: {m['status_rejected']} status frames rejected")
    if m["rx_rejected"] != 0:
        bad.append(f"{what}: absd rejected {m['rx_rejected']} of the plant's frames (status CNT_RX_REJECTED)")
    return bad


def reference(binary: Path) -> float:
    if "d" not in _REF:
        m = stop(binary, absd_mod.DEFAULT_CONFIG, None)
        assert not check(m, "abs.dbc"), check(m, "abs.dbc")
        _REF["d"] = m["stop_distance_m"]
    return _REF["d"]


@pytest.mark.parametrize("name", sorted(CARS))
def test_vehicle_stop(name, vcan, absd_binary, out_dir, results):
    car = CARS[name]
    d_ref = reference(absd_binary)
    cfg = vehicle_config(car, out_dir)
    if car.fd:
        set_mtu(vcan, 72)
    codec = VehicleCodec(car, load(SCENARIO).vehicle.wheel_radius_m)
    m = stop(absd_binary, cfg, codec)
    ratio = m["stop_distance_m"] / d_ref
    results[f"vehicle {name}"] = {"stop_distance_m": m["stop_distance_m"], "abs_dbc_m": d_ref,
                                  "ratio": round(ratio, 4), "frames_packed": codec.frames_packed}
    print(f"\n{name} ({car.dbc}): {m['stop_distance_m']:.3f} m, abs.dbc {d_ref:.3f} m, ratio {ratio:.4f}, "
          f"{codec.frames_packed} frames packed by opendbc's CANPacker")
    bad = check(m, name)
    if abs(ratio - 1.0) > TOLERANCE:
        bad.append(f"{name}: {m['stop_distance_m']:.3f} m vs {d_ref:.3f} m with abs.dbc (ratio {ratio:.4f}, limit "
                   f"+-{TOLERANCE:.0%})")
    assert not bad, "\n".join(bad)
