"""The cells of the matrix: vehicle x tyre family x hydraulics x road (x variant, issue 17).

Why these roads: per family, its uniform surfaces (the issue's targets are judged there), a jump
from high to low friction and one from low to high (position jumps, so the front axle crosses
before the rear), and a split-mu road with the lane-keeping driver (yaw and steering targets).
Initial speeds follow the issue's runs (dry 90-100 km/h, wet 70-80, gravel 60, snow 50, ice 30);
split mu 0.9 / 0.3 from 70 km/h as in the issue. The Burckhardt split pairs the dry-asphalt curve
scaled to 0.9 with the wet-cobblestone curve scaled to 0.3 (two curve shapes, as on a real road).

Issue 17 (the plant sends what a real car sends) adds *sweeps* on top of that base rather than
multiplying every axis with every other: each sweep takes the base cars, tyres and hydraulics
over the roads it is about and applies its ``Variant``s (a cell's departure from the base):

- ``rate``: uniform roads and jumps, wheel speeds at 1000 / 100 / 50 Hz with absd's 1 kHz timer
  loop on the held samples (the pipe's ticks), and at 100 / 50 Hz with absd stepping on each
  frame at the car's rate (frame variant);
- ``sensor``: uniform roads, jumps and split mu with the tone-ring sensor, at 1 kHz (frame mode)
  and at 100 Hz (timer mode: what a car's brake ECU sends);
- ``gain``: uniform roads with the plant's brakes 0.75 / 0.8 / 1.25 x the data sheet (absd is
  configured with the sheet), and 1.0, the reference each is judged against;
- ``checkerboard``: per family, 5 m x 1.5 m patches of dry asphalt and snow alternating along
  and across the lane (tests/plant/road.py), from 80 km/h with the lane-keeping driver.
``base`` is the matrix as it was. Each sweep has a CI subset of a few cells (``SWEEP_CI``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from tests.plant.brakes import HYDRAULICS
from tests.plant.driver import DriverParams
from tests.plant.road import Road
from tests.plant.scenario import Scenario
from tests.plant.sensors import SensorParams
from tests.plant.tyre import surface
from tests.plant.car_dynamics import G
from tests.plant.car_catalogue import DATA_SHEETS

FAMILIES = ("burckhardt", "mf")


@dataclass(frozen=True)
class RoadSpec:
    name: str  # unique within its family
    kind: str  # "uniform" | "jump" | "split" | "checkerboard"
    v0_kmh: float
    # uniform: (s,); jump: (from, to, at_m); split: ((left, peak), (right, peak));
    # checkerboard: (a, b, patch length m, patch width m)
    surfaces: tuple

    def build(self) -> Road:
        if self.kind == "uniform":
            return Road("uniform", surface(self.surfaces[0]))
        if self.kind == "jump":
            a, b, at = self.surfaces
            return Road("position_jumps", surface(a), jumps=[(at, surface(b))])
        if self.kind == "checkerboard":
            a, b, length, width = self.surfaces
            return Road("checkerboard", surface(a), surface(b), cell_length_m=length, cell_width_m=width)
        (ls, lp), (rs, rp) = self.surfaces
        return Road("split", surface(ls, lp), surface(rs, rp))

    @property
    def lane_keeping(self) -> bool:
        """Roads that pull the car sideways get the lane-keeping driver (yaw, steering)."""
        return self.kind in ("split", "checkerboard")

    def mu_min(self) -> float:
        return min(self.build().peaks())


ROADS: dict[str, list[RoadSpec]] = {
    "burckhardt": [
        RoadSpec("dry_asphalt", "uniform", 100.0, ("dry_asphalt",)),
        RoadSpec("wet_asphalt", "uniform", 80.0, ("wet_asphalt",)),
        RoadSpec("cobblestone_dry", "uniform", 60.0, ("cobblestone_dry",)),
        RoadSpec("cobblestone_wet", "uniform", 60.0, ("cobblestone_wet",)),
        RoadSpec("snow", "uniform", 50.0, ("snow",)),
        RoadSpec("ice", "uniform", 30.0, ("ice",)),
        RoadSpec("dry>cobble_wet", "jump", 80.0, ("dry_asphalt", "cobblestone_wet", 20.0)),
        RoadSpec("snow>dry", "jump", 50.0, ("snow", "dry_asphalt", 15.0)),
        RoadSpec("split 0.9/0.3", "split", 70.0, (("dry_asphalt", 0.9), ("cobblestone_wet", 0.3))),
    ],
    "mf": [
        RoadSpec("mf_dry", "uniform", 90.0, ("mf_dry",)),
        RoadSpec("mf_wet", "uniform", 70.0, ("mf_wet",)),
        RoadSpec("mf_gravel", "uniform", 60.0, ("mf_gravel",)),
        RoadSpec("mf_snow", "uniform", 50.0, ("mf_snow",)),
        RoadSpec("mf_ice", "uniform", 30.0, ("mf_ice",)),
        RoadSpec("mf_dry>snow", "jump", 80.0, ("mf_dry", "mf_snow", 20.0)),
        RoadSpec("mf_snow>dry", "jump", 50.0, ("mf_snow", "mf_dry", 15.0)),
        RoadSpec("mf split 0.9/0.3", "split", 70.0, (("mf_dry", 0.9), ("mf_snow", None))),
    ],
}


#: Sweep-only roads: the checkerboard of each family (5 m patches, lanes 1.5 m wide, so the left
#: and right wheels are on different patches and each axle changes surface every 5 m).
SWEEP_ROADS: dict[str, list[RoadSpec]] = {
    "burckhardt": [RoadSpec("checker dry/snow 5m", "checkerboard", 80.0, ("dry_asphalt", "snow", 5.0, 1.5))],
    "mf": [RoadSpec("mf checker dry/snow 5m", "checkerboard", 80.0, ("mf_dry", "mf_snow", 5.0, 1.5))],
}


@dataclass(frozen=True)
class Variant:
    """How a cell departs from the base matrix (issue 17). rate_hz: WHEEL_SPEEDS per second;
    trigger: how absd steps on them ("frame": one step per frame, period 1000 / rate_hz ms;
    "timer": its 1 kHz loop on held samples, over the pipe's ticks); sensor: "ideal" or
    "tone_ring" (tests/plant/sensors.py); gain: the plant's brake gain over the data sheet's;
    held_on_repeat: absd's config says that the sender repeats a value between tone-ring edges
    (`inputs.wheel_speed.<w>.held_on_repeat`, a fact about the car's bus like `cycle_ms`; the
    sensor sweep runs the tone ring at 1 kHz both without and with it); noise_radps: gaussian
    noise on the ideal sensor's every reading (rad/s; the plant's ``noise_radps``), the simplest
    departure from a perfect sensor: it breaks the left/right symmetry that a uniform road with
    an exact sensor gives the two wheels of an axle, which no real car has."""

    rate_hz: int = 1000
    trigger: str = "frame"
    sensor: str = "ideal"
    gain: float = 1.0
    held_on_repeat: bool = False
    noise_radps: float = 0.0

    @property
    def loop(self) -> tuple[str, int] | None:
        """(trigger, rate_hz) for absd's config, None for the base's (frame mode at 1 kHz)."""
        return None if (self.trigger, self.rate_hz) == ("frame", 1000) else (self.trigger, self.rate_hz)

    @property
    def tag(self) -> str:
        """"" for the base; else e.g. "timer-100Hz+tone_ring+gain0.75"."""
        parts = [f"{self.trigger}-{self.rate_hz}Hz"] if self.loop else []
        parts += [self.sensor] if self.sensor != "ideal" else []
        parts += [f"gain{self.gain:g}"] if self.gain != 1.0 else []
        parts += ["held_on_repeat"] if self.held_on_repeat else []
        parts += [f"noise{self.noise_radps:g}"] if self.noise_radps else []
        return "+".join(parts)

    @property
    def reference(self) -> "Variant":
        """The same variant with the true brake gain (what a gain cell is judged against)."""
        return dataclasses.replace(self, gain=1.0)


BASE = Variant()


@dataclass(frozen=True)
class Cell:
    vehicle: str
    family: str
    hydraulics: str
    road: str
    variant: Variant = BASE

    @property
    def id(self) -> str:
        base = f"{self.vehicle}/{self.family}/{self.hydraulics}/{self.road}"
        return base + (f"@{self.variant.tag}" if self.variant.tag else "")

    @property
    def spec(self) -> RoadSpec:
        return next(r for r in ROADS[self.family] + SWEEP_ROADS[self.family] if r.name == self.road)

    def with_variant(self, variant: Variant) -> "Cell":
        return dataclasses.replace(self, variant=variant)

    @property
    def kind(self) -> str:
        return self.spec.kind

    def scenario(self) -> Scenario:
        """The plant's scenario of this cell: the data sheet's car and driver, the hydraulics."""
        sheet = DATA_SHEETS[self.vehicle]
        spec = self.spec
        road = spec.build()
        v0 = spec.v0_kmh / 3.6
        # time limit: 2.5 x the stop at the lowest friction on the road, plus the ramp
        t_max = 2.5 * v0 / (G * spec.mu_min()) + 2.0
        driver = DriverParams(mc_max_bar=sheet.mc_max_bar, ramp_s=sheet.ramp_s,
                              steering="lane_keeping" if spec.lane_keeping else "straight")
        var = self.variant
        return Scenario(name=self.safe_name, road=road, v0_mps=v0, description=self.id, t_max_s=math.ceil(t_max),
                        vehicle=dataclasses.replace(sheet.vehicle, brake_gain_factor=var.gain),
                        brakes=dataclasses.replace(HYDRAULICS[self.hydraulics]), driver=driver,
                        sensor=SensorParams(model=var.sensor, rate_hz=var.rate_hz),
                        noise_radps=var.noise_radps)

    @property
    def safe_name(self) -> str:
        """The id as a file name."""
        return self.id.replace("/", "-").replace(" ", "_").replace(">", "_to_").replace("@", "--")


def all_cells() -> list[Cell]:
    return [Cell(v, f, h, r.name) for v in DATA_SHEETS for f in FAMILIES for h in HYDRAULICS for r in ROADS[f]]


#: The CI subset (tests/matrix/test_ci.py): one cell per vehicle and hydraulics at least, both
#: families, the issue's hard surfaces (wet peaking at 0.09, gravel at 0.40), a jump each way
#: and split mu, chosen to be short stops (no ice, no snow from 50 km/h).
CI = [
    Cell("suv", "mf", "15+3ms", "mf_wet"),
    Cell("suv", "mf", "15+3ms", "mf_gravel"),
    Cell("suv", "mf", "15+3ms", "mf split 0.9/0.3"),
    Cell("hatchback", "burckhardt", "10ms", "dry_asphalt"),
    Cell("hatchback", "burckhardt", "10ms", "dry>cobble_wet"),
    Cell("van", "burckhardt", "25+5ms", "cobblestone_wet"),
    Cell("van", "mf", "10ms", "mf_snow>dry"),
]

SUBSETS = {"all": all_cells, "ci": lambda: list(CI)}


@dataclass(frozen=True)
class Sweep:
    """A sweep: the base cells of some road kinds (or the sweep roads), times variants."""

    kinds: tuple[str, ...]
    variants: tuple[Variant, ...]
    sweep_roads: bool = False  # the roads of SWEEP_ROADS instead of the base roads

    def cells(self) -> list[Cell]:
        roads = SWEEP_ROADS if self.sweep_roads else ROADS
        return [Cell(v, f, h, r.name, var) for v in DATA_SHEETS for f in FAMILIES for h in HYDRAULICS
                for r in roads[f] if r.kind in self.kinds for var in self.variants]


GAINS = (0.75, 0.8, 1.0, 1.25)
#: The sensor sweep's noise on the ideal sensor (rad/s): 5 steps of the signal's 0.01 rad/s, 0.1 %
#: of a wheel at 50 rad/s (a tone ring's 0.3 % pitch error is 3 times that).
NOISE_RADPS = 0.05
SWEEPS: dict[str, Sweep] = {
    "rate": Sweep(("uniform", "jump"), (Variant(1000, "timer"), Variant(100, "timer"), Variant(50, "timer"),
                                        Variant(100, "frame"), Variant(50, "frame"))),
    "sensor": Sweep(("uniform", "jump", "split"), (Variant(sensor="tone_ring"),
                                                   Variant(sensor="tone_ring", held_on_repeat=True),
                                                   Variant(100, "timer", "tone_ring"),
                                                   Variant(noise_radps=NOISE_RADPS))),
    "gain": Sweep(("uniform",), tuple(Variant(gain=g) for g in GAINS)),
    "checkerboard": Sweep(("checkerboard",), (BASE,), sweep_roads=True),
}
SWEEP_NAMES = ("base",) + tuple(SWEEPS)

_H, _S = ("hatchback", "burckhardt", "10ms"), ("suv", "mf", "15+3ms")
#: The CI subset of each sweep (tests/matrix/test_ci.py; short stops, a handful per sweep). A gain
#: cell is judged against its gain-1.0 reference, which select() adds where it is missing.
SWEEP_CI: dict[str, list[Cell]] = {
    "rate": [Cell(*_H, "dry_asphalt", Variant(100, "timer")), Cell(*_S, "mf_wet", Variant(50, "timer")),
             Cell(*_H, "dry_asphalt", Variant(100, "frame"))],
    "sensor": [Cell(*_H, "dry_asphalt", Variant(sensor="tone_ring")),
               Cell(*_S, "mf_wet", Variant(sensor="tone_ring")),
               Cell(*_H, "dry>cobble_wet", Variant(sensor="tone_ring")),
               Cell(*_S, "mf_wet", Variant(sensor="tone_ring", held_on_repeat=True)),
               Cell(*_H, "cobblestone_dry", Variant(noise_radps=NOISE_RADPS))],
    "gain": [Cell(*_S, "mf_wet", Variant(gain=0.75)), Cell(*_H, "dry_asphalt", Variant(gain=1.25))],
    "checkerboard": [Cell(*_H, "checker dry/snow 5m")],
}


def _known(attr: str) -> set:
    return {getattr(c, attr) for c in all_cells()} | (
        {r.name for f in FAMILIES for r in SWEEP_ROADS[f]} if attr == "road" else set())


def select(subset: str = "all", vehicles=None, families=None, hydraulics=None, roads=None,
           sweeps=("base",)) -> list[Cell]:
    """Cells of the sweeps (``base``: the matrix as it was), each as its full set or its CI
    subset, optionally filtered (each filter: a collection of names, or None). A gain cell's
    reference (gain 1.0) is added when the selection lacks it."""
    if subset not in SUBSETS:
        raise ValueError(f"unknown subset {subset!r} (known: {', '.join(SUBSETS)})")
    unknown = set(sweeps) - set(SWEEP_NAMES)
    if unknown:
        raise ValueError(f"unknown sweep {', '.join(sorted(unknown))} (known: {', '.join(SWEEP_NAMES)})")
    out: list[Cell] = []
    for name in sweeps:
        if name == "base":
            out += SUBSETS[subset]()
        else:
            out += SWEEP_CI[name] if subset == "ci" else SWEEPS[name].cells()
    for attr, want in (("vehicle", vehicles), ("family", families), ("hydraulics", hydraulics), ("road", roads)):
        if want:
            unknown = set(want) - _known(attr)
            if unknown:
                raise ValueError(f"unknown {attr} {', '.join(sorted(unknown))}")
            out = [c for c in out if getattr(c, attr) in want]
    out += [c.with_variant(c.variant.reference) for c in out if c.variant.gain != 1.0]
    return list(dict.fromkeys(out))  # in order, each cell once
