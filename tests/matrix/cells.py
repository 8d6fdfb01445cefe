"""The cells of the matrix: vehicle x tyre family x hydraulics x road.

Why these roads: per family, its uniform surfaces (the issue's targets are judged there), a jump
from high to low friction and one from low to high (position jumps, so the front axle crosses
before the rear), and a split-mu road with the lane-keeping driver (yaw and steering targets).
Initial speeds follow the issue's runs (dry 90-100 km/h, wet 70-80, gravel 60, snow 50, ice 30);
split mu 0.9 / 0.3 from 70 km/h as in the issue. The Burckhardt split pairs the dry-asphalt curve
scaled to 0.9 with the wet-cobblestone curve scaled to 0.3 (two curve shapes, as on a real road).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from tests.plant.brakes import HYDRAULICS
from tests.plant.driver import DriverParams
from tests.plant.road import Road
from tests.plant.scenario import Scenario
from tests.plant.tyre import surface
from tests.plant.vehicle import G
from tests.plant.vehicles import DATA_SHEETS

FAMILIES = ("burckhardt", "mf")


@dataclass(frozen=True)
class RoadSpec:
    name: str  # unique within its family
    kind: str  # "uniform" | "jump" | "split"
    v0_kmh: float
    surfaces: tuple  # uniform: (s,); jump: (from, to, at_m); split: ((left, peak), (right, peak))

    def build(self) -> Road:
        if self.kind == "uniform":
            return Road("uniform", surface(self.surfaces[0]))
        if self.kind == "jump":
            a, b, at = self.surfaces
            return Road("position_jumps", surface(a), jumps=[(at, surface(b))])
        (ls, lp), (rs, rp) = self.surfaces
        return Road("split", surface(ls, lp), surface(rs, rp))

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


@dataclass(frozen=True)
class Cell:
    vehicle: str
    family: str
    hydraulics: str
    road: str

    @property
    def id(self) -> str:
        return f"{self.vehicle}/{self.family}/{self.hydraulics}/{self.road}"

    @property
    def spec(self) -> RoadSpec:
        return next(r for r in ROADS[self.family] if r.name == self.road)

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
                              steering="lane_keeping" if spec.kind == "split" else "straight")
        safe = self.id.replace("/", "-").replace(" ", "_").replace(">", "_to_")
        return Scenario(name=safe, road=road, v0_mps=v0, description=self.id, t_max_s=math.ceil(t_max),
                        vehicle=dataclasses.replace(sheet.vehicle),
                        brakes=dataclasses.replace(HYDRAULICS[self.hydraulics]), driver=driver)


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


def select(subset: str = "all", vehicles=None, families=None, hydraulics=None, roads=None) -> list[Cell]:
    """Cells of a subset, optionally filtered (each filter: a collection of names, or None)."""
    if subset not in SUBSETS:
        raise ValueError(f"unknown subset {subset!r} (known: {', '.join(SUBSETS)})")
    out = SUBSETS[subset]()
    for attr, want in (("vehicle", vehicles), ("family", families), ("hydraulics", hydraulics), ("road", roads)):
        if want:
            unknown = set(want) - {getattr(c, attr) for c in all_cells()}
            if unknown:
                raise ValueError(f"unknown {attr} {', '.join(sorted(unknown))}")
            out = [c for c in out if getattr(c, attr) in want]
    return out
