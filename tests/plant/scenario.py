"""Scenario files (tests/scenarios/*.toml): strict loading with errors that name file and key.

Why strict: a typo in a scenario (``surfce = "snow"``) would otherwise silently run the default
surface and produce a plausible but wrong result; every table rejects unknown keys.
Times in a scenario (jumps, faults) are seconds since brake onset; the plant rolls for
``preroll_s`` before that so absd sees a steady car first.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from .brakes import BrakeParams
from .driver import DriverParams
from .road import Road
from .sensors import SensorParams
from .tyre import Curve, surface
from .car_dynamics import WHEELS, VehicleParams

SCENARIO_DIR = Path(__file__).resolve().parents[1] / "scenarios"


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message names the file and the key."""


@dataclass
class Faults:
    wheel_sna: int | None = None  # wheel index whose speed becomes SNA
    wheel_sna_after_s: float = 0.0
    sensors_stop_after_s: float | None = None  # all sensor frames stop
    crc_corrupt_after_s: float | None = None
    crc_corrupt_count: int = 0
    crc_corrupt_message: str = "VEHICLE_MOTION"  # or DRIVER_BRAKE
    loss: float = 0.0  # each input frame lost with this probability (a busy gateway), own seed
    stall_after_s: float | None = None  # every input frame held back for stall_ms from then...
    stall_ms: float = 0.0  # ...and sent at once when it ends (a stalled gateway's queue)


@dataclass
class Scenario:
    name: str
    road: Road
    v0_mps: float
    description: str = ""
    paper: bool = False
    t_max_s: float = 30.0
    preroll_s: float = 0.1
    slip_ref: float = 0.15
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    brakes: BrakeParams = field(default_factory=BrakeParams)
    driver: DriverParams = field(default_factory=DriverParams)
    noise_radps: float = 0.0  # the ideal sensor's gaussian noise (sensors.py)
    seed: int = 1
    sensor: SensorParams = field(default_factory=SensorParams)  # model and rate (sensors.py)
    faults: Faults = field(default_factory=Faults)
    source: str = ""


def _check_keys(d: dict, allowed: set[str], where: str) -> None:
    for k in d:
        if k not in allowed:
            raise ScenarioError(f"{where}: unknown key {k!r} (allowed: {', '.join(sorted(allowed))})")


def _num(d: dict, key: str, where: str, default=None, lo=None, hi=None) -> float:
    if key not in d:
        if default is None:
            raise ScenarioError(f"{where}: missing key {key!r}")
        return default
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ScenarioError(f"{where}.{key}: expected a number, got {v!r}")
    v = float(v)
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise ScenarioError(f"{where}.{key}: {v} outside [{lo}, {hi}]")
    return v


def _curve(d, where: str) -> Curve:
    if not isinstance(d, dict):
        raise ScenarioError(f"{where}: expected a table {{ surface = ..., peak = ... }}")
    _check_keys(d, {"surface", "peak", "after_s", "at_m"}, where)
    if "surface" not in d:
        raise ScenarioError(f"{where}: missing key 'surface'")
    peak = _num(d, "peak", where, lo=0.01, hi=2.0) if "peak" in d else None
    try:
        return surface(str(d["surface"]), peak)
    except ValueError as e:
        raise ScenarioError(f"{where}.surface: {e}") from None


def _road(d: dict, where: str) -> Road:
    kind = d.get("kind", "uniform")
    if kind == "uniform":
        _check_keys(d, {"kind", "surface", "peak"}, where)
        return Road("uniform", _curve({k: d[k] for k in d if k != "kind"}, where))
    if kind == "split":
        _check_keys(d, {"kind", "left", "right"}, where)
        for side in ("left", "right"):
            if side not in d:
                raise ScenarioError(f"{where}: split road needs '{side}'")
        return Road("split", _curve(d["left"], f"{where}.left"), _curve(d["right"], f"{where}.right"))
    if kind in ("time_jumps", "position_jumps"):
        _check_keys(d, {"kind", "surface", "peak", "jumps"}, where)
        base = _curve({k: d[k] for k in ("surface", "peak") if k in d}, where)
        key = "after_s" if kind == "time_jumps" else "at_m"
        jumps = []
        raw = d.get("jumps")
        if not isinstance(raw, list) or not raw:
            raise ScenarioError(f"{where}.jumps: a {kind} road needs [[road.jumps]] entries")
        for i, j in enumerate(raw):
            w = f"{where}.jumps[{i}]"
            if not isinstance(j, dict) or key not in j:
                raise ScenarioError(f"{w}: needs {key!r}")
            other = "at_m" if key == "after_s" else "after_s"
            if other in j:
                raise ScenarioError(f"{w}: {other!r} does not apply to a {kind} road")
            jumps.append((_num(j, key, w, lo=0.0), _curve(j, w)))
        jumps.sort(key=lambda x: x[0])
        return Road(kind, base, jumps=jumps)
    if kind == "checkerboard":
        _check_keys(d, {"kind", "a", "b", "cell_length_m", "cell_width_m"}, where)
        for c in ("a", "b"):
            if c not in d:
                raise ScenarioError(f"{where}: checkerboard needs '{c}'")
        return Road(
            "checkerboard",
            _curve(d["a"], f"{where}.a"),
            _curve(d["b"], f"{where}.b"),
            cell_length_m=_num(d, "cell_length_m", where, 10.0, 0.5, 1000.0),
            cell_width_m=_num(d, "cell_width_m", where, 1.5, 0.1, 100.0),
        )
    raise ScenarioError(
        f"{where}.kind: unknown road kind {kind!r} (uniform, split, time_jumps, position_jumps, checkerboard)"
    )


def _faults(d: dict, where: str) -> Faults:
    _check_keys(d, {"wheel_sna", "sensors_stop", "crc_corrupt", "loss", "stall"}, where)
    f = Faults()
    if "wheel_sna" in d:
        w = d["wheel_sna"]
        _check_keys(w, {"wheel", "after_s"}, f"{where}.wheel_sna")
        if w.get("wheel") not in WHEELS:
            raise ScenarioError(f"{where}.wheel_sna.wheel: one of {', '.join(WHEELS)}")
        f.wheel_sna = WHEELS.index(w["wheel"])
        f.wheel_sna_after_s = _num(w, "after_s", f"{where}.wheel_sna", lo=0.0)
    if "sensors_stop" in d:
        w = d["sensors_stop"]
        _check_keys(w, {"after_s"}, f"{where}.sensors_stop")
        f.sensors_stop_after_s = _num(w, "after_s", f"{where}.sensors_stop", lo=0.0)
    if "crc_corrupt" in d:
        w = d["crc_corrupt"]
        _check_keys(w, {"after_s", "count", "message"}, f"{where}.crc_corrupt")
        f.crc_corrupt_after_s = _num(w, "after_s", f"{where}.crc_corrupt", lo=0.0)
        f.crc_corrupt_count = int(_num(w, "count", f"{where}.crc_corrupt", lo=1, hi=1000))
        f.crc_corrupt_message = w.get("message", "VEHICLE_MOTION")
        if f.crc_corrupt_message not in ("VEHICLE_MOTION", "DRIVER_BRAKE"):
            raise ScenarioError(f"{where}.crc_corrupt.message: VEHICLE_MOTION or DRIVER_BRAKE")
    if "loss" in d:
        f.loss = _num(d, "loss", where, lo=0.0, hi=1.0)
    if "stall" in d:
        w = d["stall"]
        _check_keys(w, {"after_s", "ms"}, f"{where}.stall")
        f.stall_after_s = _num(w, "after_s", f"{where}.stall", lo=0.0)
        f.stall_ms = _num(w, "ms", f"{where}.stall", lo=1.0, hi=10_000.0)
    return f


def _sensor(d: dict, where: str) -> SensorParams:
    """The [sensors] table: noise_radps and seed (the Scenario's) plus sensors.SensorParams."""
    _check_keys(d, {"noise_radps", "seed"} | SensorParams.keys(), where)
    if d.get("model") == "tone_ring" and d.get("noise_radps", 0.0):
        raise ScenarioError(f"{where}.noise_radps: only the ideal sensor has gaussian noise "
                            "(a tone ring's error is its pitch pattern)")
    try:
        return SensorParams(**{k: v for k, v in d.items() if k in SensorParams.keys()})
    except (TypeError, ValueError) as e:
        raise ScenarioError(str(e).replace("[sensors]", where)) from None


def _params(cls, d, where):
    if not isinstance(d, dict):
        raise ScenarioError(f"{where}: expected a table")
    try:
        return cls.from_dict(d, where)
    except (TypeError, ValueError) as e:
        raise ScenarioError(str(e) if where in str(e) else f"{where}: {e}") from None


def parse(text: str, origin: str) -> Scenario:
    """Parse scenario TOML text; origin (file name) prefixes every error."""
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{origin}: {e}") from None
    top = {"name", "description", "paper", "v0_mps", "v0_kmh", "t_max_s", "preroll_s", "slip_ref",
           "road", "vehicle", "brakes", "driver", "sensors", "faults"}
    _check_keys(d, top, origin)
    if ("v0_mps" in d) == ("v0_kmh" in d):
        raise ScenarioError(f"{origin}: exactly one of 'v0_mps' or 'v0_kmh' is required")
    v0 = _num(d, "v0_mps", origin, lo=0.5, hi=100.0) if "v0_mps" in d else _num(d, "v0_kmh", origin, lo=2.0, hi=360.0) / 3.6
    if "road" not in d or not isinstance(d["road"], dict):
        raise ScenarioError(f"{origin}: missing table [road]")
    sensors = d.get("sensors", {})
    sensor = _sensor(sensors, f"{origin}: [sensors]")
    vehicle = _params(VehicleParams, d.get("vehicle", {}), f"{origin}: [vehicle]")
    s = Scenario(
        name=str(d.get("name", Path(origin).stem)),
        description=str(d.get("description", "")),
        paper=bool(d.get("paper", False)),
        v0_mps=v0,
        t_max_s=_num(d, "t_max_s", origin, 30.0, 0.1, 600.0),
        preroll_s=_num(d, "preroll_s", origin, 0.1, 0.0, 10.0),
        slip_ref=_num(d, "slip_ref", origin, 0.15, 0.0, 1.0),
        road=_road(d["road"], f"{origin}: [road]"),
        vehicle=vehicle,
        brakes=_params(BrakeParams, d.get("brakes", {}), f"{origin}: [brakes]"),
        driver=_params(DriverParams, d.get("driver", {}), f"{origin}: [driver]"),
        noise_radps=_num(sensors, "noise_radps", f"{origin}: [sensors]", 0.0, 0.0, 10.0),
        seed=int(_num(sensors, "seed", f"{origin}: [sensors]", 1.0)),
        sensor=sensor,
        faults=_faults(d.get("faults", {}), f"{origin}: [faults]"),
        source=origin,
    )
    return s


def load(path: Path | str) -> Scenario:
    """Load a scenario file, or a bare name from tests/scenarios/."""
    p = Path(path)
    if not p.exists() and not p.suffix:
        p = SCENARIO_DIR / f"{path}.toml"
    try:
        text = p.read_text()
    except OSError as e:
        raise ScenarioError(f"{p}: cannot read: {e.strerror}") from None
    return parse(text, str(p))


def all_scenarios(paper_only: bool = False) -> list[Scenario]:
    out = [load(p) for p in sorted(SCENARIO_DIR.glob("*.toml"))]
    return [s for s in out if s.paper] if paper_only else out
