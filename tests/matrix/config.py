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
  (`absd check-config` on a probe config) and legacy otherwise; the tables name the form used;
- issue 17's slower cars (``input_rate``): how absd steps on wheel speeds that come at rate_hz
  (what a real car's bus says, not a tuning): the "timer" variant runs absd's 1 kHz timer loop
  on held inputs (`[loop] trigger = "timer"`, `period_ms = 1`), the "frame" variant steps on
  each wheel-speed frame at the car's rate (`trigger = "frame"`, `period_ms = 1000 / rate`, and
  the status interval raised to one step where the base's is shorter). Both write the
  wheel-speed message's cycle, `cycle_ms = 1000 / rate` on each `[inputs.wheel_speed.<w>]`:
  without it absd takes abs.dbc's GenMsgCycleTime of 1 ms, and in the frame variant every
  wheel speed times out one 10 ms step after its frame (measured: all four wheels DEGRADED for
  the whole stop, braking as without ABS). absd checks its law
  against the period (k1 x period < 2, period / epsilon < 2): a base controller tuned for 1 ms
  may be refused at 10 ms, and ``check`` reports that instead of running the cell.

What a cell's variant does *not* change: the brake gains written are always the data sheet's
(`torque_per_bar`), also when the plant's brakes are off by a factor (a gain-sweep cell: absd is
then misconfigured, which is the point), and no `[controller]` key is ever set per cell.
"""

from __future__ import annotations

import copy
import math
import re
import tomllib
from pathlib import Path

from tests.plant.brakes import BrakeParams
from tests.plant.car_catalogue import DataSheet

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
                iface: str | None = None, loop: tuple[str, float] | None = None,
                held_on_repeat: bool = False) -> dict:
    """The base config with the data sheet's wheel, vehicle and actuator figures written in;
    loop = (trigger, rate_hz) for a car whose wheel speeds come slower (input_rate);
    held_on_repeat for a sender that repeats a value between tone-ring edges."""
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
    if loop is not None:
        input_rate(d, *loop)
    if held_on_repeat:
        ws = d.setdefault("inputs", {}).setdefault("wheel_speed", {})
        for w in WHEEL_KEYS:
            ws.setdefault(w, {})["held_on_repeat"] = True
    return d


LOOP_TRIGGERS = ("frame", "timer")


def input_rate(d: dict, trigger: str, rate_hz: float) -> dict:
    """Set (in place) how absd steps on wheel speeds at rate_hz (module doc, issue 17)."""
    if trigger not in LOOP_TRIGGERS:
        raise ValueError(f"trigger must be one of {LOOP_TRIGGERS}, not {trigger!r}")
    cycle = 1000.0 / rate_hz
    lp = d.setdefault("loop", {})
    lp["trigger"] = trigger
    lp["period_ms"] = 1.0 if trigger == "timer" else cycle
    st = d.get("outputs", {}).get("status")
    if st is not None and st.get("interval_ms", cycle) < lp["period_ms"]:
        st["interval_ms"] = lp["period_ms"]  # status at most once per step
    ws = d.setdefault("inputs", {}).setdefault("wheel_speed", {})
    for w in WHEEL_KEYS:
        ws.setdefault(w, {})["cycle_ms"] = cycle
    return d


def resolve_actuator_keys(form: str, base: dict, binary: Path | None = None) -> str:
    """The actuator form to write: form itself, or for "auto" per-wheel if absd accepts it."""
    if form != "auto":
        if form not in ACTUATOR_FORMS:
            raise ValueError(f"actuator keys must be one of {ACTUATOR_CHOICES}, not {form!r}")
        return form
    import tempfile

    from tests.plant.brakes import HYDRAULICS
    from tests.plant.car_catalogue import DATA_SHEETS

    probe = copy.deepcopy(base)
    probe["controller"] = {"kind": "two-time-scale", "actuator_aware": True}
    d = cell_config(probe, DATA_SHEETS["hatchback"], HYDRAULICS["15+3ms"], "per-wheel")
    with tempfile.TemporaryDirectory(prefix="absd-probe-") as tmp:
        refused = check(write(d, Path(tmp) / "probe.toml"), binary)
    return "per-wheel" if refused is None else "legacy"


def check(path: Path, binary: Path | None = None) -> str | None:
    """None if absd accepts the config file (`absd check-config`), else its error."""
    import subprocess

    from tests.plant.absd import absd_bin

    r = subprocess.run([str(binary or absd_bin()), "check-config", "--config", str(path)],
                       capture_output=True, text=True)
    return None if r.returncode == 0 else (r.stdout + r.stderr).strip()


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
