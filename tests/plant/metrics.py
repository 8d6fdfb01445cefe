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
  longer than the 20 ms fallback window; timer-mode lockstep: a tick got no tock).
- false_wss_faults (issue 17): per wheel, the steps from brake onset on where absd's status
  (the latest decoded) reports FLT_WSS_<w> = 1 or WHL_STATE_<w> = 2 (DEGRADED) while the plant
  has no fault injected on that wheel's sensor (trace column wss_fault_<w>; a tone ring reading
  0.0 below its minimum edge rate is a healthy sensor); false_wss_total, first_false_wss_t_s.
  The preroll is absd's start-up, not judged: a status page sent before absd has accepted a
  first wheel-speed sample may report every wheel faulted.
- mu_settled[wheel]: absd's mu estimate against the peak mu of the surface under the wheel
  (trace mu_peak_<w>, so it applies to every road) over the last MU_SETTLED_FRACTION (50 %) of
  the steps that mu_check uses (CONTROLLING above 15 km/h after the ramp): the estimate after
  it settled; rel_err = (mean estimate - mean peak) / mean peak, from_t_s the first such step.
- gain_check[wheel] (ABS_STATUS page 3, GAIN_EST_<w>: absd's estimate of the actual brake gain
  over the configured one): the true factor (the scenario's brake_gain_factor), the final
  estimate, calibrated_at_s = the first time from which every later estimate stays within
  GAIN_TOL (5 %) of the true factor (None: never, or no page 3), and mu_calibrated: the
  mu_check estimate over the steps after that time against the peak mu (rel_err).
- realtime only: cmd_mean_period_ms, cmd_max_gap_ms from the command frames' receive timestamps.
- timer-mode lockstep only: ticks, ticks_without_command (absd withheld the command).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from .car_dynamics import G, WHEELS

LOCK_SLIP = 0.95
LOCK_MIN_SPEED = 15.0 / 3.6
DT = 0.001
MU_SETTLED_FRACTION = 0.5
GAIN_TOL = 0.05
DEGRADED = 2  # WHL_STATE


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
    # A car at standstill from the start (the UDS actuator test) has no ideal distance.
    m["ratio_to_ideal"] = m["stop_distance_m"] / m["ideal_distance_m"] if peak and v0 > 0 else None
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
    m.update(false_wss(res.columns, after))
    m["mu_settled"] = mu_settled(res.columns, ctl)
    m["gain_check"] = gain_check(res.columns, after, ctl, scn.vehicle.gain_factors())
    m["oracle_distance_m"] = None
    m["ratio_to_oracle"] = None
    st = res.stats
    for k in ("commands", "commands_rejected", "status_frames", "status_rejected", "missed_steps",
              "sensor_frames_sent", "crc_corrupted_sent"):
        m[k] = st.get(k, 0)
    for k in ("ticks", "ticks_without_command"):  # timer-mode lockstep only
        if k in st:
            m[k] = st[k]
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


def _controlled(cols: dict, ctl: list, w: str) -> list:
    """The rows of ctl where absd reports wheel w CONTROLLING with a mu estimate."""
    st, mu = cols[f"state_{w}"], cols[f"mu_est_{w}"]
    return [r for r in ctl if r[st] == 1 and not math.isnan(r[mu])]


def _mu_vs_peak(cols: dict, sel: list, w: str) -> dict | None:
    """Mean mu estimate over the rows sel against the mean peak mu under the wheel."""
    if len(sel) < 20:
        return None
    est = sum(r[cols[f"mu_est_{w}"]] for r in sel) / len(sel)
    peak = sum(r[cols[f"mu_peak_{w}"]] for r in sel) / len(sel)
    return {"samples": len(sel), "from_t_s": sel[0][cols["t"]], "mu_est": est, "mu_peak": peak,
            "rel_err": (est - peak) / peak if peak > 0 else None}


def mu_settled(columns, ctl: list) -> dict:
    """mu_settled (module doc): the last MU_SETTLED_FRACTION of each wheel's controlled steps."""
    cols = {c: i for i, c in enumerate(columns)}
    out = {}
    for w in WHEELS:
        sel = _controlled(cols, ctl, w)
        r = _mu_vs_peak(cols, sel[int(len(sel) * (1.0 - MU_SETTLED_FRACTION)):], w)
        if r is not None:
            out[w] = r
    return out


def false_wss(columns, rows: list) -> dict:
    """false_wss_faults, false_wss_total, first_false_wss_t_s (module doc)."""
    cols = {c: i for i, c in enumerate(columns)}
    counts, first = {}, None
    for w in WHEELS:
        flt, st, inj = cols[f"flt_wss_{w}"], cols[f"state_{w}"], cols[f"wss_fault_{w}"]
        bad = [r[cols["t"]] for r in rows if not r[inj] and (r[flt] == 1 or r[st] == DEGRADED)]
        counts[w] = len(bad)
        if bad and (first is None or bad[0] < first):
            first = bad[0]
    return {"false_wss_faults": counts, "false_wss_total": sum(counts.values()), "first_false_wss_t_s": first}


def calibrated_at(times: list[float], values: list[float], true: float, tol: float = GAIN_TOL) -> float | None:
    """The first time from which every later value is within tol (relative) of true."""
    at = None
    for t, v in zip(times, values):
        if abs(v - true) <= tol * true:
            at = t if at is None else at
        else:
            at = None
    return at


def gain_check(columns, rows: list, ctl: list, factors: list[float]) -> dict:
    """gain_check (module doc); empty while absd sends no GAIN_EST (page 3)."""
    cols = {c: i for i, c in enumerate(columns)}
    out = {}
    for i, w in enumerate(WHEELS):
        g = cols[f"gain_est_{w}"]
        seen = [(r[cols["t"]], r[g]) for r in rows if not math.isnan(r[g])]
        if not seen:
            continue
        at = calibrated_at([t for t, _ in seen], [v for _, v in seen], factors[i])
        after = [r for r in _controlled(cols, ctl, w) if at is not None and r[cols["t"]] >= at]
        out[w] = {"true": factors[i], "final": seen[-1][1], "calibrated_at_s": at,
                  "mu_calibrated": _mu_vs_peak(cols, after, w)}
    return out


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
