"""absd's configuration for a cell, generated from the car's data sheet and a base config.

Why generated: the issue's targets must hold with absd configured from the data sheet (mass,
radii, inertias, brake gains, actuator figures), never tuned per cell. So the base config
(default tests/e2e/absd-test.toml) supplies everything else, the `[controller]` table included,
and this module only writes what a data sheet says:

- `[wheels.fl|fr|rl|rr]`: radius_m, inertia_kgm2, normal_load_n (static, from the geometry),
  torque_per_bar (the axle's brake gain);
- `[vehicle]`: mass_kg, cg_height_m, wheelbase_m (absd refers its mu estimate to the dynamic load);
- the actuator figures of the hydraulics, in one of two forms (``actuator_keys``):
  ``"per-wheel"``: a table `[wheels.<w>.actuator]` with lag_s, dead_time_s,
  build_rate_bar_per_s, dump_rate_bar_per_s (issue 8's per-wheel model in bar/s; the key names
  the control work implements), and the old single-model keys removed from `[controller]`;
  ``"legacy"``: the one actuator model absd has today, `[controller]` actuator_lag_s,
  actuator_dead_time_s and rise/fall rates in N m/s, converted from bar/s with the *front* brake
  gain (one model cannot fit both axles: that is the issue's point). Either form is written only
  when the base config's controller is actuator-aware; otherwise nothing about the actuator.
  ``"auto"`` (the commands' default) picks per-wheel when this absd binary accepts it
  (`absd check-config` on a probe config) and legacy otherwise; the tables name the form used.
"""

from __future__ import annotations

import copy
import math
import re
import tomllib
from pathlib import Path

from tests.plant.brakes import BrakeParams
from tests.plant.vehicles import DataSheet

REPO = Path(__file__).resolve().parents[2]
DEFAULT_BASE = REPO / "tests" / "e2e" / "absd-test.toml"
WHEEL_KEYS = ("fl", "fr", "rl", "rr")
LEGACY_ACTUATOR = ("actuator_lag_s", "actuator_dead_time_s", "actuator_rise_rate_nm_per_s",
                   "actuator_fall_rate_nm_per_s")
ACTUATOR_FORMS = ("legacy", "per-wheel")
ACTUATOR_CHOICES = ("auto",) + ACTUATOR_FORMS


def load_base(path: Path | str = DEFAULT_BASE) -> dict:
    p = Path(path)
    d = tomllib.loads(p.read_text())
    dbc = d.get("dbc", {}).get("path")
    if dbc and not Path(dbc).is_absolute():  # relative to the base file, then the repository
        for cand in (p.parent / dbc, REPO / dbc):
            if cand.exists():
                d["dbc"]["path"] = str(cand.resolve())
                break
    return d


def cell_config(base: dict, sheet: DataSheet, hyd: BrakeParams, actuator_keys: str = "legacy",
                iface: str | None = None) -> dict:
    """The base config with the data sheet's wheel, vehicle and actuator figures written in."""
    if actuator_keys not in ACTUATOR_FORMS:
        raise ValueError(f"actuator_keys must be one of {ACTUATOR_FORMS}, not {actuator_keys!r}")
    d = copy.deepcopy(base)
    v = sheet.vehicle
    loads = v.static_loads()
    gains = v.brake_gains()
    wheels = d.setdefault("wheels", {})
    lag, dead = hyd.wheel("lag_s"), hyd.wheel("dead_time_s")
    up, down = hyd.wheel("build_rate_bar_s"), hyd.wheel("dump_rate_bar_s")
    ctl = d.setdefault("controller", {})
    aware = bool(ctl.get("actuator_aware", False))
    for i, w in enumerate(WHEEL_KEYS):
        t = wheels.setdefault(w, {})
        t.update(radius_m=v.wheel_radius_m, inertia_kgm2=v.wheel_inertia_kgm2,
                 normal_load_n=round(loads[i], 1), torque_per_bar=gains[i])
        t.pop("actuator", None)
        if aware and actuator_keys == "per-wheel":
            t["actuator"] = {"lag_s": lag[i], "dead_time_s": dead[i], "build_rate_bar_per_s": up[i],
                             "dump_rate_bar_per_s": down[i]}
    if aware:
        for k in LEGACY_ACTUATOR:
            ctl.pop(k, None)
        if actuator_keys == "legacy":
            ctl["actuator_lag_s"] = lag[0]
            ctl["actuator_dead_time_s"] = dead[0]
            ctl["actuator_rise_rate_nm_per_s"] = up[0] * gains[0]
            ctl["actuator_fall_rate_nm_per_s"] = down[0] * gains[0]
    d.setdefault("vehicle", {}).update(mass_kg=v.mass_kg, cg_height_m=v.cg_height_m, wheelbase_m=v.wheelbase_m)
    if iface is not None:
        d.setdefault("can", {})["iface"] = iface
    return d


def resolve_actuator_keys(form: str, base: dict, binary: Path | None = None) -> str:
    """The actuator form to write: form itself, or for "auto" per-wheel if absd accepts it."""
    if form != "auto":
        if form not in ACTUATOR_FORMS:
            raise ValueError(f"actuator keys must be one of {ACTUATOR_CHOICES}, not {form!r}")
        return form
    import subprocess
    import tempfile

    from tests.plant.absd import absd_bin
    from tests.plant.brakes import HYDRAULICS
    from tests.plant.vehicles import DATA_SHEETS

    probe = copy.deepcopy(base)
    probe["controller"] = {"kind": "two-time-scale", "actuator_aware": True}
    d = cell_config(probe, DATA_SHEETS["hatchback"], HYDRAULICS["15+3ms"], "per-wheel")
    with tempfile.TemporaryDirectory(prefix="absd-probe-") as tmp:
        p = write(d, Path(tmp) / "probe.toml")
        r = subprocess.run([str(binary or absd_bin()), "check-config", "--config", str(p)],
                           capture_output=True, text=True)
    return "per-wheel" if r.returncode == 0 else "legacy"


_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if _BARE.match(k) else '"' + k.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cannot write {v} to TOML")
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }"
    raise ValueError(f"cannot write {type(v).__name__} to TOML")


def dumps(d: dict, prefix: str = "") -> str:
    """TOML text of nested dicts of scalars and lists (tables as [dotted.headers])."""
    out = []
    scal = {k: v for k, v in d.items() if not isinstance(v, dict)}
    tabs = {k: v for k, v in d.items() if isinstance(v, dict)}
    if prefix and (scal or not tabs):
        out.append(f"[{prefix}]")
    for k, v in scal.items():
        out.append(f"{_key(k)} = {_value(v)}")
    if out:
        out.append("")
    for k, v in tabs.items():
        out.append(dumps(v, f"{prefix}.{_key(k)}" if prefix else _key(k)))
    return "\n".join(out)


def write(d: dict, path: Path | str) -> Path:
    p = Path(path)
    text = dumps(d)
    if tomllib.loads(text) != d:  # the emitter is small; never hand absd a config that differs
        raise AssertionError(f"TOML round trip changed the config written to {p}")
    p.write_text("# generated by tests/matrix/config.py from a base config and a data sheet\n" + text)
    return p
