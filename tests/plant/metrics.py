"""Metrics of one run, as a JSON-able dict, and the trace CSV.

Definitions (all times since brake onset, speeds are the car's ground speed):
- stop_distance_m / stop_time_s: path length and time from brake onset until ground speed
  < 0.05 m/s (``stopped`` is false if t_max_s came first).
- ideal_distance_m: v0^2 / (2 g mu_peak), only for uniform roads (the physical limit of this
  car, which has no drag); ratio_to_ideal = stop_distance_m / ideal_distance_m.
- lock_time_s[wheel]: time with longitudinal slip > 0.95 while the car is faster than 15 km/h
  (UN R13-H: no lock of a directly controlled wheel above 15 km/h); longest_lock_s[wheel]: the
  longest uninterrupted such episode.
- mfdd_mps2: mean fully developed deceleration (UN R13-H Annex 6 form): (vb^2 - ve^2) /
  (2 (se - sb)) between vb = 0.8 v0 and ve = 0.1 v0.
- max_yaw_deg, max_lateral_m: maximum |heading change| and |lateral offset from the lane centre|.
- steering_correction_deg: largest |steering-wheel angle| in the first 2 s.
- mean_slip_error: mean |slip - slip_ref| over the four wheels while faster than 15 km/h after
  the pedal ramp (how well the wheels sit at the reference slip; without ABS they are locked).
- mu_check[wheel]: mean absd mu estimate (status page 2) over the steps where absd reports
  the wheel CONTROLLING above 15 km/h after the ramp, against the mean surface friction at the
  wheel's actual slip over the same steps (mu_true), and that friction referred to the static
  load (mu_true * Fz / Fz_static), which is what eq. 20 of the paper measures with a nominal Fz.
  On uniform roads also against the road's peak mu (mu_peak, peak_rel_err: issue 8's "mu estimate
  within 5 % of the road's peak mu"), and the wheel's mean slip over the same steps against the
  curve's peak slip (slip_check[wheel]: slip_mean, slip_peak, slip_err = mean - peak).
- oracle_distance_m / ratio_to_oracle (set by with_oracle): the oracle's stopping distance on the
  same plant with the same driver ramp (every wheel held at its surface's peak slip, actuator
  bypassed; runner.run_oracle) and this run's distance over it: the headline figure.
- daemon_silent / first_miss_t_s: a step got no command (lockstep: within the wait; realtime:
  longer than the 20 ms fallback window).
- realtime only: cmd_mean_period_ms, cmd_max_gap_ms from the command frames' receive timestamps.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from .vehicle import G, WHEELS

LOCK_SLIP = 0.95
LOCK_MIN_SPEED = 15.0 / 3.6
DT = 0.001


def _interp_distance_at_speed(t_idx, speeds, dists, target):
    """Distance where speed first falls to target (linear interpolation)."""
    for j in range(1, len(speeds)):
        if speeds[j] <= target < speeds[j - 1] or speeds[j] <= target == speeds[j - 1]:
            a, b = speeds[j - 1], speeds[j]
            f = (a - target) / (a - b) if a != b else 0.0
            return dists[j - 1] + f * (dists[j] - dists[j - 1])
    return None


def compute(res) -> dict:
    scn = res.scenario
    cols = {c: i for i, c in enumerate(res.columns)}
    rows = res.rows
    ci = lambda name: cols[name]  # noqa: E731
    after = [r for r in rows if r[ci("t")] > 0.0]
    pre = [r for r in rows if r[ci("t")] <= 0.0]
    v0 = scn.v0_mps
    d_onset = pre[-1][ci("distance")] if pre else 0.0
    m: dict = {"scenario": scn.name, "mode": res.mode, "daemon": res.daemon, "v0_mps": v0,
               "v0_kmh": v0 * 3.6}
    if not after:
        m["stopped"] = False
        res.metrics = m
        return m
    last = after[-1]
    speed = [math.hypot(r[ci("u")], r[ci("v")]) for r in after]
    m["stopped"] = speed[-1] < 0.05
    m["stop_distance_m"] = last[ci("distance")] - d_onset
    m["stop_time_s"] = last[ci("t")]
    peak = scn.road.uniform_peak()
    m["mu_peak"] = peak
    m["ideal_distance_m"] = v0 * v0 / (2 * G * peak) if peak else None
    m["ratio_to_ideal"] = m["stop_distance_m"] / m["ideal_distance_m"] if peak else None
    lock, longest = {}, {}
    for w in WHEELS:
        s = ci(f"slip_{w}")
        total = run = best = 0
        for r, sp in zip(after, speed):
            if sp > LOCK_MIN_SPEED and r[s] > LOCK_SLIP:
                total += 1
                run += 1
                best = max(best, run)
            else:
                run = 0
        lock[w] = round(total * DT, 4)
        longest[w] = round(best * DT, 4)
    m["lock_time_s"] = lock
    m["lock_time_max_s"] = max(lock.values())
    m["longest_lock_s"] = longest
    m["longest_lock_max_s"] = max(longest.values())
    dists = [r[ci("distance")] - d_onset for r in after]
    sb = _interp_distance_at_speed(None, speed, dists, 0.8 * v0)
    se = _interp_distance_at_speed(None, speed, dists, 0.1 * v0)
    m["mfdd_mps2"] = ((0.8 * v0) ** 2 - (0.1 * v0) ** 2) / (2 * (se - sb)) if sb is not None and se is not None and se > sb else None
    m["max_yaw_deg"] = max(abs(r[ci("psi_deg")]) for r in after)
    m["final_yaw_deg"] = last[ci("psi_deg")]
    m["max_lateral_m"] = max(abs(r[ci("Y")]) for r in after)
    m["steering_correction_deg"] = max((abs(r[ci("sw_deg")]) for r in after if r[ci("t")] <= 2.0), default=0.0)
    ramp = scn.driver.ramp_s
    ctl = [r for r, sp in zip(after, speed) if sp > LOCK_MIN_SPEED and r[ci("t")] >= ramp]
    if ctl:
        err = [abs(r[ci(f"slip_{w}")] - scn.slip_ref) for r in ctl for w in WHEELS]
        m["mean_slip_error"] = sum(err) / len(err)
    else:
        m["mean_slip_error"] = None
    fz_static = scn.vehicle.static_loads()
    mu = {}
    slip_chk = {}
    pk_slip = scn.road.base.peak()[0] if peak else None
    for i, w in enumerate(WHEELS):
        sel = [r for r in ctl if r[ci(f"state_{w}")] == 1 and not math.isnan(r[ci(f"mu_est_{w}")])]
        if len(sel) < 20:
            continue
        est = sum(r[ci(f"mu_est_{w}")] for r in sel) / len(sel)
        true = sum(r[ci(f"mu_true_{w}")] for r in sel) / len(sel)
        stat = sum(r[ci(f"mu_true_{w}")] * r[ci(f"fz_{w}")] / fz_static[i] for r in sel) / len(sel)
        mu[w] = {"samples": len(sel), "mu_est": est, "mu_true": true, "mu_static_load": stat,
                 "rel_err": (est - true) / true if true else None}
        if peak:
            mu[w]["mu_peak"] = peak
            mu[w]["peak_rel_err"] = (est - peak) / peak
            sm = sum(r[ci(f"slip_{w}")] for r in sel) / len(sel)
            slip_chk[w] = {"samples": len(sel), "slip_mean": sm, "slip_peak": pk_slip, "slip_err": sm - pk_slip}
    m["mu_check"] = mu
    m["slip_check"] = slip_chk
    m["oracle_distance_m"] = None
    m["ratio_to_oracle"] = None
    st = res.stats
    for k in ("commands", "commands_rejected", "status_frames", "status_rejected", "missed_steps",
              "sensor_frames_sent", "crc_corrupted_sent"):
        m[k] = st.get(k, 0)
    m["daemon_silent"] = bool(res.daemon and st.get("missed_steps", 0) > 0)
    m["first_miss_t_s"] = st.get("first_miss_t")
    m["last_commands"] = st.get("last_commands", [])[-5:]
    times = st.get("cmd_times", [])
    if res.mode == "realtime" and len(times) > 1:
        gaps = [b - a for a, b in zip(times, times[1:])]
        m["cmd_mean_period_ms"] = 1000.0 * (times[-1] - times[0]) / (len(times) - 1)
        m["cmd_max_gap_ms"] = 1000.0 * max(gaps)
    if not math.isnan(last[ci("cnt_rx_rejected")]):
        m["status_cnt_rx_rejected"] = last[ci("cnt_rx_rejected")]
    res.metrics = m
    return m


def with_oracle(m: dict, oracle: dict) -> dict:
    """Set oracle_distance_m and ratio_to_oracle of the metrics m from the oracle run's metrics."""
    od = oracle.get("stop_distance_m")
    m["oracle_distance_m"] = od
    m["ratio_to_oracle"] = m["stop_distance_m"] / od if od and m.get("stop_distance_m") is not None else None
    return m


def write(res, out_dir: Path | str, tag: str | None = None) -> tuple[Path, Path]:
    """Write <name>[-tag].json (metrics) and <name>[-tag].csv (trace) into out_dir."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = res.scenario.name + (f"-{tag}" if tag else "")
    jp = out / f"{stem}.json"
    cp = out / f"{stem}.csv"
    jp.write_text(json.dumps(res.metrics, indent=2, default=float) + "\n")
    with cp.open("w", newline="") as f:
        wr = csv.writer(f)
        wr.writerow(res.columns)
        for r in res.rows:
            wr.writerow([f"{x:.6g}" if isinstance(x, float) else x for x in r])
    return jp, cp
