"""UN R13-H Annex 6 figures for every vehicle: adhesion utilisation, mu jumps and split mu.

Method (Annex 6, Appendix 2), as the plant runs it:
- k per axle, ABS off: only that axle braked (the other axle's brake gain is zero), a constant
  line pressure from 50 km/h (the driver's pedal rate up to it), z = 0.566 / t with t the time
  from 40 to 20 km/h; a run in which a wheel of the braked axle locks (slip > 0.95) above
  20 km/h does not count. The pressure increments: the lowest pressure that locks is found by
  bisection to 0.25 %, then runs at 1 % and 2 % below it; starting from t_min, the mean t_m of
  three values within [t_min, 1.05 t_min] (t_min alone if there are fewer), z_m = 0.566 / t_m.
  Braking force F_b = z_m P g (the plant has no rolling resistance, so the regulation's
  0.010 / 0.015 of the unbraked axle's static load is zero), dynamic load of the braked axle
  F_dyn = F_static +- (h / E) z_m P g, k = F_b / F_dyn.
- z_AL, ABS on (absd, all wheels braked, the data sheet's driver at full pressure): from 55 km/h,
  z_AL = 0.849 / t with t the time from 45 to 15 km/h.
- k_M = (k_f F_fdyn + k_r F_rdyn) / (P g) with the axle loads at z_AL, and epsilon = z_AL / k_M,
  which the regulation requires to be >= 0.75.
- Surfaces: "about 0.8" and "<= 0.3" (para 5.2.2), per tyre family: the dry curve scaled to a
  0.8 peak, and the low curve (Burckhardt: wet cobblestone scaled to 0.3; magic formula: snow,
  0.30).
- mu jumps (para 5.3.2, 5.3.3): full pedal, the passage between the two surfaces (k_H >= 0.5,
  k_H / k_L >= 2, checked on the measured k) at about 50 km/h; directly controlled wheels shall
  not lock: judged as no lock episode longer than 0.1 s above 15 km/h (as in the matrix).
- split mu (para 5.3.4, 5.3.5): high mu on the left, low on the right, full pedal at 50 km/h, the
  plant's lane-keeping driver: no lock (as above), steering-wheel angle <= 120 deg within the
  first 2 s, and the braking rate z_MALS (0.849 / t from 45 to 15 km/h, here from 50 km/h)
  >= 0.75 (4 k_L + k_H) / 5 and >= k_L.
Simplifications: one run per measurement (the plant is deterministic, so three runs give three
identical values), no rolling resistance, hydraulics 15 + 3 ms for every vehicle.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests.plant import runner  # noqa: E402
from tests.plant.brakes import HYDRAULICS  # noqa: E402
from tests.plant.driver import DriverParams  # noqa: E402
from tests.plant.road import Road  # noqa: E402
from tests.plant.scenario import Scenario  # noqa: E402
from tests.plant.tyre import surface  # noqa: E402
from tests.plant.car_dynamics import G  # noqa: E402
from tests.plant.car_catalogue import DATA_SHEETS  # noqa: E402

HYD = "15+3ms"
SURFACES = {  # family -> {"high": (name, peak), "low": (name, peak)}
    "burckhardt": {"high": ("dry_asphalt", 0.8), "low": ("cobblestone_wet", 0.3)},
    "mf": {"high": ("mf_dry", 0.8), "low": ("mf_snow", None)},
}
KMH = 1 / 3.6
EPS_MIN = 0.75
LOCK_S = 0.1
STEER_DEG = 120.0


def _curve(spec):
    return surface(spec[0], spec[1])


def _scn(sheet_name: str, road: Road, v0_kmh: float, name: str, steering: str = "straight") -> Scenario:
    d = DATA_SHEETS[sheet_name]
    return Scenario(name=name, road=road, v0_mps=v0_kmh * KMH, t_max_s=60.0,
                    vehicle=dataclasses.replace(d.vehicle), brakes=dataclasses.replace(HYDRAULICS[HYD]),
                    driver=DriverParams(mc_max_bar=d.mc_max_bar, ramp_s=d.ramp_s, steering=steering))


def time_between(rows, cols, v_hi: float, v_lo: float) -> float | None:
    """Time (s) for the ground speed to fall from v_hi to v_lo (linear interpolation)."""
    iu, iv, it = cols.index("u"), cols.index("v"), cols.index("t")
    t_hi = t_lo = None
    prev = None
    for r in rows:
        sp = (r[iu] ** 2 + r[iv] ** 2) ** 0.5
        if prev is not None:
            ps, pt = prev
            for target, which in ((v_hi, "hi"), (v_lo, "lo")):
                if ps > target >= sp:
                    f = (ps - target) / (ps - sp) if ps != sp else 0.0
                    tt = pt + f * (r[it] - pt)
                    if which == "hi" and t_hi is None:
                        t_hi = tt
                    elif which == "lo" and t_lo is None:
                        t_lo = tt
        prev = (sp, r[it])
    return t_lo - t_hi if t_hi is not None and t_lo is not None else None


def axle_run(sheet_name: str, curve, axle: str, p_bar: float) -> tuple[float | None, bool]:
    """(t from 40 to 20 km/h, locked above 20 km/h) with only `axle` braked at p_bar, ABS off."""
    s = _scn(sheet_name, Road("uniform", curve), 50.0, f"k-{axle}")
    d = DATA_SHEETS[sheet_name]
    s.driver.mc_max_bar = p_bar
    s.driver.ramp_s = d.ramp_s * p_bar / d.mc_max_bar  # the pedal at its usual rate
    if axle == "front":
        s.vehicle.brake_gain_rear_nm_per_bar = 0.0
        wheels = (0, 1)
    else:
        s.vehicle.brake_gain_front_nm_per_bar = 0.0
        wheels = (2, 3)
    p = runner.Plant(s)
    while not p.done() and p.veh.speed() > 20.0 * KMH - 0.5:
        p.advance()
        if p.veh.speed() >= 20.0 * KMH and any(p.veh.slip[i] > 0.95 for i in wheels):
            return None, True  # this run does not count; no need to finish it
    return time_between(p.rows, list(runner.COLUMNS), 40.0 * KMH, 20.0 * KMH), False


@dataclass
class AxleK:
    axle: str
    k: float
    z_m: float
    t_m: float
    p_lock_bar: float | None
    runs: list  # (p, t, locked)


def measure_k(sheet_name: str, curve, axle: str) -> AxleK:
    """k of one axle by the Appendix 2 method (see the module doc)."""
    d = DATA_SHEETS[sheet_name]
    v = d.vehicle
    runs = []
    lo, hi = 1.0, d.mc_max_bar
    t, lk = axle_run(sheet_name, curve, axle, hi)
    runs.append((hi, t, lk))
    if lk:
        while hi - lo > 0.0025 * hi:
            mid = 0.5 * (lo + hi)
            t, lk = axle_run(sheet_name, curve, axle, mid)
            runs.append((mid, t, lk))
            if lk:
                hi = mid
            else:
                lo = mid
        p_lock = hi
        for i in (1, 2):
            pp = p_lock * (1.0 - 0.01 * i)
            runs.append((pp, *axle_run(sheet_name, curve, axle, pp)))
    else:
        p_lock = None  # the driver cannot lock this axle: its maximum is the full pressure
    ok = sorted(t for _, t, lk in runs if not lk and t is not None)
    t_min = ok[0]
    sel = [t for t in ok if t <= 1.05 * t_min][:3]
    t_m = sum(sel) / len(sel) if len(sel) == 3 else t_min
    z_m = 0.566 / t_m
    P = v.mass_kg
    dl = v.cg_height_m / v.wheelbase_m * z_m * P * G
    f, _, r, _ = v.static_loads()
    fdyn = 2 * f + dl if axle == "front" else 2 * r - dl
    return AxleK(axle, z_m * P * G / fdyn, z_m, t_m, p_lock, runs)


def z_al(sheet_name: str, curve, config: Path, transport: str) -> tuple[float | None, dict]:
    """z_AL = 0.849 / t (45 -> 15 km/h) with absd, all wheels braked, from 55 km/h."""
    from tests.matrix import transport as tr

    s = _scn(sheet_name, Road("uniform", curve), 55.0, "z_AL")
    res = tr.run_absd(s, config, transport)
    t = time_between(res.rows, list(res.columns), 45.0 * KMH, 15.0 * KMH)
    return (0.849 / t if t else None), res.metrics


def k_m(sheet_name: str, kf: float, kr: float, z: float) -> float:
    v = DATA_SHEETS[sheet_name].vehicle
    P = v.mass_kg
    dl = v.cg_height_m / v.wheelbase_m * z * P * G
    f, _, r, _ = v.static_loads()
    return (kf * (2 * f + dl) + kr * (2 * r - dl)) / (P * G)


def jump_distance(v0_kmh: float, v_pass_kmh: float, z: float, ramp_s: float) -> float:
    """Where to put the surface change so that the car passes it at about v_pass_kmh when
    decelerating at z g after the pedal ramp (half the ramp at no deceleration)."""
    v0, vp = v0_kmh * KMH, v_pass_kmh * KMH
    return v0 * ramp_s / 2 + (v0 * v0 - vp * vp) / (2 * z * G)


def _cell(job):
    """One vehicle x family: every R13-H figure (runs in a worker process)."""
    sheet_name, family, config, transport = job
    hi, lo = _curve(SURFACES[family]["high"]), _curve(SURFACES[family]["low"])
    out = {"vehicle": sheet_name, "family": family, "surfaces": {}}
    t0 = time.monotonic()
    ks = {}
    for lab, c in (("high", hi), ("low", lo)):
        kf = measure_k(sheet_name, c, "front")
        kr = measure_k(sheet_name, c, "rear")
        z, m = z_al(sheet_name, c, Path(config), transport)
        km = k_m(sheet_name, kf.k, kr.k, z) if z else None
        eps = z / km if z and km else None
        ks[lab] = max(kf.k, kr.k)
        out["surfaces"][lab] = {"surface": c.name, "mu_peak": c.peak()[1], "k_f": kf.k, "k_r": kr.k,
                                "p_lock_f": kf.p_lock_bar, "p_lock_r": kr.p_lock_bar, "z_AL": z,
                                "k_M": km, "epsilon": eps, "epsilon_ok": eps is not None and eps >= EPS_MIN,
                                "absd_silent": m.get("daemon_silent")}
    # k_H, k_L: the surface's k as the axle values weighted like k_M at z = k (the car's k)
    kh = out["surfaces"]["high"]["k_M"] or ks["high"]
    kl = out["surfaces"]["low"]["k_M"] or ks["low"]
    out["k_H"], out["k_L"] = kh, kl
    out["jump_conditions_ok"] = kh >= 0.5 and kh / kl >= 2.0
    from tests.matrix import transport as tr

    d = DATA_SHEETS[sheet_name]
    zh = out["surfaces"]["high"]["z_AL"] or 0.7
    zl = out["surfaces"]["low"]["z_AL"] or 0.2
    checks = {}
    # high -> low: passage at about 50 km/h
    at = jump_distance(60.0, 50.0, zh, d.ramp_s)
    s = _scn(sheet_name, Road("position_jumps", hi, jumps=[(at, lo)]), 60.0, "hi-lo")
    m = tr.run_absd(s, Path(config), transport).metrics
    checks["high_to_low"] = {"at_m": at, "longest_lock_s": m["longest_lock_max_s"],
                             "pass": m["longest_lock_max_s"] <= LOCK_S and not m["daemon_silent"]}
    at = jump_distance(60.0, 50.0, zl, d.ramp_s)
    s = _scn(sheet_name, Road("position_jumps", lo, jumps=[(at, hi)]), 60.0, "lo-hi")
    m = tr.run_absd(s, Path(config), transport).metrics
    checks["low_to_high"] = {"at_m": at, "longest_lock_s": m["longest_lock_max_s"],
                             "pass": m["longest_lock_max_s"] <= LOCK_S and not m["daemon_silent"]}
    s = _scn(sheet_name, Road("split", hi, lo), 50.0, "split", steering="lane_keeping")
    res = tr.run_absd(s, Path(config), transport)
    m = res.metrics
    t = time_between(res.rows, list(res.columns), 45.0 * KMH, 15.0 * KMH)
    z = 0.849 / t if t else None
    z_req = max(0.75 * (4 * kl + kh) / 5, kl)
    checks["split"] = {"longest_lock_s": m["longest_lock_max_s"], "steering_2s_deg": m["steering_correction_deg"],
                       "max_yaw_deg": m["max_yaw_deg"], "z_MALS": z, "z_MALS_required": z_req,
                       "pass": (m["longest_lock_max_s"] <= LOCK_S and m["steering_correction_deg"] <= STEER_DEG
                                and z is not None and z >= z_req and not m["daemon_silent"])}
    out["checks"] = checks
    out["wall_s"] = time.monotonic() - t0
    return out


def run(vehicles=None, families=None, config: Path | None = None, transport: str = "pipe", jobs: int = 1,
        actuator_keys: str = "auto", work_dir: Path | None = None) -> list[dict]:
    import tempfile
    from concurrent.futures import ProcessPoolExecutor

    from tests.matrix import config as cfg

    base = cfg.load_base(config or cfg.DEFAULT_BASE)
    actuator_keys = cfg.resolve_actuator_keys(actuator_keys, base)
    work = Path(work_dir or tempfile.mkdtemp(prefix="absd-r13h-"))
    work.mkdir(parents=True, exist_ok=True)
    job_list = []
    for v in vehicles or DATA_SHEETS:
        p = cfg.write(cfg.cell_config(base, DATA_SHEETS[v], HYDRAULICS[HYD], actuator_keys), work / f"absd-r13h-{v}.toml")
        for f in families or SURFACES:
            job_list.append((v, f, str(p), transport))
    if jobs > 1 and transport != "vcan":
        with ProcessPoolExecutor(max_workers=jobs) as ex:
            return list(ex.map(_cell, job_list))
    return [_cell(j) for j in job_list]


def _f(x, fmt):
    return fmt % x if isinstance(x, (int, float)) and not isinstance(x, bool) else "–"


def table(rows: list[dict]) -> str:
    out = ["| vehicle | tyres | surface (peak μ) | k front | k rear | z_AL | k_M | ε = z_AL / k_M | ε ≥ 0.75 |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        for lab in ("high", "low"):
            s = r["surfaces"][lab]
            out.append(f"| {r['vehicle']} | {r['family']} | {s['surface']} ({s['mu_peak']:.2f}) | {_f(s['k_f'], '%.3f')} | "
                       f"{_f(s['k_r'], '%.3f')} | {_f(s['z_AL'], '%.3f')} | {_f(s['k_M'], '%.3f')} | "
                       f"{_f(s['epsilon'], '%.2f')} | {'PASS' if s['epsilon_ok'] else 'MISS'} |")
    out += ["", "| vehicle | tyres | k_H / k_L (conditions) | high → low at ~50 km/h: longest lock s | "
            "low → high: longest lock s | split μ from 50 km/h: lock s, steering ° (2 s), z_MALS (required) | verdict |",
            "|---|---|---|---|---|---|---|"]
    for r in rows:
        c = r["checks"]
        sp = c["split"]
        ok = all(x["pass"] for x in c.values())
        out.append(f"| {r['vehicle']} | {r['family']} | {r['k_H']:.2f} / {r['k_L']:.2f} "
                   f"({'met' if r['jump_conditions_ok'] else 'NOT met'}) | "
                   f"{c['high_to_low']['longest_lock_s']:.3f} {'PASS' if c['high_to_low']['pass'] else 'MISS'} | "
                   f"{c['low_to_high']['longest_lock_s']:.3f} {'PASS' if c['low_to_high']['pass'] else 'MISS'} | "
                   f"{sp['longest_lock_s']:.3f}, {sp['steering_2s_deg']:.0f}°, {_f(sp['z_MALS'], '%.3f')} "
                   f"({sp['z_MALS_required']:.3f}) {'PASS' if sp['pass'] else 'MISS'} | {'PASS' if ok else 'MISS'} |")
    return "\n".join(out)


def main(argv=None) -> int:
    import argparse
    import json

    from tests.matrix import config as cfg
    from tests.matrix import transport as tr

    ap = argparse.ArgumentParser(prog="python -m tests.matrix.r13h", description=__doc__.split("\n")[0])
    ap.add_argument("--transport", choices=("pipe", "vcan"), default="pipe")
    ap.add_argument("--config", type=Path, default=cfg.DEFAULT_BASE)
    ap.add_argument("--actuator-keys", choices=cfg.ACTUATOR_CHOICES, default="auto")
    ap.add_argument("--vehicle", action="append")
    ap.add_argument("--family", action="append")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--json", type=Path)
    a = ap.parse_args(argv)
    why = tr.available(a.transport)
    if why:
        print(f"r13h: transport {a.transport}: {why}", file=sys.stderr)
        return 69
    t0 = time.monotonic()
    rows = run(a.vehicle, a.family, a.config, a.transport, a.jobs, a.actuator_keys)
    print(f"<!-- python -m tests.matrix.r13h --transport {a.transport} --config {a.config}; "
          f"{time.monotonic() - t0:.0f} s -->")
    print(table(rows))
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1, default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
