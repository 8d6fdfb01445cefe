"""Per-cell figures and the issue's targets (issue 8, "Control that generalises").

Targets, each judged per cell and printed PASS / MISS with its figure:
- ``distance``: uniform roads, absd's stopping distance <= 1.03 x the oracle's with the 10 ms
  and 15 + 3 ms hydraulics, <= 1.05 x with 25 + 5 ms;
- ``mu_hat``: uniform roads, every wheel's mean friction estimate (ABS_STATUS page 2, over the
  steps absd reports it CONTROLLING above 15 km/h after the pedal ramp) within 5 % of the road's
  peak mu; a wheel absd never controlled counts as a miss (no estimate to judge);
- ``yaw`` / ``lateral`` / ``steering``: split mu with the lane-keeping driver: max |heading
  change| <= 10 deg, max |lateral offset| <= 1 m, max |steering-wheel angle| in the first 2 s
  <= 120 deg (UN R13-H Annex 6);
- ``lock``: mu jumps, no wheel locked (slip > 0.95) for more than 0.1 s above 15 km/h;
- ``slip``: uniform roads, when the config's reference slip is adaptive: every controlled
  wheel's mean slip within +-0.05 of the curve's peak slip (not judged where the curve has no
  peak inside (0, 1): Burckhardt ice rises monotonically to a flat plateau, so every slip above
  0.02 gives 99.8 % of its "peak" at slip 1);
- ``vs_B``: with a second config B, uniform roads: A's distance <= 1.005 x B's (the issue's
  "adaptive never more than 0.5 % worse than fixed 0.15" when A is adaptive and B fixed).

Issue 17 (the plant sends what a real car sends; tests/matrix/cells.py sweeps):
- ``distance`` on the other roads too: mu jumps <= 1.04 x the oracle, split mu and the
  checkerboard <= 1.05 x (split keeps its yaw / lateral / steering targets); and on every road a
  variant relaxes the limit, never tightens it (the larger applies): wheel speeds held at 100 Hz
  <= 1.05 x, at 50 Hz <= 1.08 x (timer and frame variants alike), the tone-ring sensor at 1 kHz
  <= 1.03 x (``distance_limit``);
- ``false_wss``: every cell that departs from the base: no step with a wheel-sensor fault
  reported (FLT_WSS or WHL_STATE DEGRADED) on a healthy sensor (metrics.false_wss);
- gain cells (brakes off by a factor, absd configured with the data sheet): ``gain_distance``,
  absd's distance within 1 % of the same cell with the true gain (the reference row);
  ``gain_mu``, every wheel's mu estimate after its brake-gain estimate (ABS_STATUS page 3)
  has calibrated within 5 % of the road's peak mu, the time to calibrate in the text (a
  wheel that never calibrates, or no page 3 at all, is a miss).
"""

from __future__ import annotations

from tests.plant.tyre import S_MAX

WHEELS = ("FL", "FR", "RL", "RR")
DIST_LIMIT = {"10ms": 1.03, "15+3ms": 1.03, "25+5ms": 1.05}
MU_TOL = 0.05
SLIP_TOL = 0.05
YAW_DEG, LATERAL_M, STEER_DEG = 10.0, 1.0, 120.0
JUMP_LOCK_S = 0.1
VS_B = 1.005
ROAD_DIST_LIMIT = {"jump": 1.04, "split": 1.05, "checkerboard": 1.05}
RATE_DIST_LIMIT = {100: 1.05, 50: 1.08}
TONE_RING_DIST_LIMIT = 1.03
GAIN_DIST_TOL = 0.01
BASE_TARGETS = {"uniform": ("distance", "mu_hat"), "split": ("yaw", "lateral", "steering"), "jump": ("lock",),
                "checkerboard": ()}


def distance_limit(cell) -> float:
    """The stopping-distance limit over the oracle for this cell (module doc)."""
    v = cell.variant
    lim = DIST_LIMIT[cell.hydraulics] if cell.kind == "uniform" else ROAD_DIST_LIMIT[cell.kind]
    if v.rate_hz in RATE_DIST_LIMIT:
        lim = max(lim, RATE_DIST_LIMIT[v.rate_hz])
    elif v.sensor == "tone_ring":
        lim = max(lim, TONE_RING_DIST_LIMIT)
    return lim


def applicable(cell, adaptive: bool = False) -> tuple[str, ...]:
    """The targets judged on this cell (besides slip and vs_B, which depend on the configs)."""
    out = BASE_TARGETS[cell.kind] + (("distance",) if cell.kind != "uniform" else ())
    if cell.variant.tag:
        out += ("false_wss",)
    if cell.variant.gain != 1.0:
        out += ("gain_distance", "gain_mu")
    return out


def figures(m: dict | None) -> dict:
    """The figures of one absd (or no-ABS) run that go into the table."""
    if not m:
        return {}
    mu = {w: v.get("peak_rel_err") for w, v in m.get("mu_check", {}).items() if v.get("peak_rel_err") is not None}
    slip = {w: v["slip_err"] for w, v in m.get("slip_check", {}).items()}
    return {
        "distance_m": m.get("stop_distance_m"),
        "ratio_to_oracle": m.get("ratio_to_oracle"),
        "ratio_to_ideal": m.get("ratio_to_ideal"),
        "stopped": m.get("stopped"),
        "longest_lock_s": m.get("longest_lock_max_s"),
        "max_yaw_deg": m.get("max_yaw_deg"),
        "max_lateral_m": m.get("max_lateral_m"),
        "steering_2s_deg": m.get("steering_correction_deg"),
        "mu_peak_err": mu,
        "slip_mean": {w: v["slip_mean"] for w, v in m.get("slip_check", {}).items()},
        "slip_err": slip,
        "slip_peak": next((v["slip_peak"] for v in m.get("slip_check", {}).values()), None),
        "daemon_silent": m.get("daemon_silent"),
        "false_wss_total": m.get("false_wss_total"),
        "false_wss": m.get("false_wss_faults"),
        "first_false_wss_t_s": m.get("first_false_wss_t_s"),
        "mu_settled_err": {w: v["rel_err"] for w, v in m.get("mu_settled", {}).items()},
        "gain_est": {w: v["final"] for w, v in m.get("gain_check", {}).items()},
        "gain_calibrated_at_s": {w: v["calibrated_at_s"] for w, v in m.get("gain_check", {}).items()},
        "mu_calibrated_err": {w: v["mu_calibrated"]["rel_err"] for w, v in m.get("gain_check", {}).items()
                              if v.get("mu_calibrated")},
        "ticks_without_command": m.get("ticks_without_command"),
    }


def _t(name, value, limit, ok, fmt):
    return {"target": name, "value": value, "limit": limit, "pass": bool(ok),
            "text": f"{name} {'PASS' if ok else 'MISS'} ({fmt % value if value is not None else 'no data'})"}


def _distance(cell, a: dict) -> dict:
    lim = distance_limit(cell)
    r = a.get("ratio_to_oracle")
    return _t("distance", r, lim, r is not None and a.get("stopped") and r <= lim, "%.3f")


def _gain_targets(a: dict, ref: dict | None) -> list[dict]:
    """gain_distance against the true-gain reference row's figures, gain_mu once calibrated."""
    d, d0 = a.get("distance_m"), (ref or {}).get("distance_m")
    q = d / d0 if d and d0 else None
    out = [_t("gain_distance", q, 1.0 + GAIN_DIST_TOL, q is not None and abs(q - 1.0) <= GAIN_DIST_TOL, "%.4f")]
    errs, cal = a.get("mu_calibrated_err", {}), a.get("gain_calibrated_at_s", {})
    worst = max((abs(e) for e in errs.values() if e is not None), default=None)
    ok = len(errs) == 4 and worst is not None and worst <= MU_TOL
    t = _t("gain_mu", None if worst is None else 100 * worst, 100 * MU_TOL, ok, "%.1f %%")
    if not cal:
        t["text"] = "gain_mu MISS (no GAIN_EST: absd sends no status page 3)"
    else:
        late = [v for v in cal.values() if v is not None]
        when = (f"calibrated by {max(late):.2f} s" if len(late) == 4 else
                f"{4 - len(late)} wheel(s) never within 5 % of the true gain")
        t["text"] = t["text"][:-1] + f", {when})"
    return out + [t]


def targets(cell, a: dict, adaptive: bool = False, b: dict | None = None, ref: dict | None = None) -> list[dict]:
    """The targets that apply to this cell, judged on absd's figures a (and config B's b; a gain
    cell's reference figures ref: the same cell with the true gain)."""
    out = []
    kind = cell.kind
    if not a:
        return out
    if a.get("daemon_silent"):
        out.append(_t("silent", 1, 0, False, "%d"))
    out.append(_distance(cell, a))
    if cell.variant.tag:
        n = a.get("false_wss_total")
        out.append(_t("false_wss", n, 0, n == 0, "%d steps"))
    if cell.variant.gain != 1.0:
        out += _gain_targets(a, ref)
    if kind == "uniform":
        errs = a.get("mu_peak_err", {})
        worst = max((abs(e) for e in errs.values()), default=None)
        full = len(errs) == 4
        out.append(_t("mu_hat", None if worst is None else 100 * worst, 100 * MU_TOL,
                      full and worst is not None and worst <= MU_TOL, "%.1f %%"))
        if adaptive and (a.get("slip_peak") or 0.0) < S_MAX - 1e-9:
            se = a.get("slip_err", {})
            w = max((abs(e) for e in se.values()), default=None)
            out.append(_t("slip", w, SLIP_TOL, len(se) == 4 and w is not None and w <= SLIP_TOL, "%.3f"))
        if b:
            ra, rb = a.get("distance_m"), b.get("distance_m")
            q = ra / rb if ra and rb else None
            out.append(_t("vs_B", q, VS_B, q is not None and q <= VS_B, "%.4f"))
    elif kind == "split":
        out.append(_t("yaw", a.get("max_yaw_deg"), YAW_DEG, a.get("max_yaw_deg", 1e9) <= YAW_DEG, "%.1f deg"))
        out.append(_t("lateral", a.get("max_lateral_m"), LATERAL_M, a.get("max_lateral_m", 1e9) <= LATERAL_M, "%.2f m"))
        out.append(_t("steering", a.get("steering_2s_deg"), STEER_DEG, a.get("steering_2s_deg", 1e9) <= STEER_DEG,
                      "%.0f deg"))
    elif kind == "jump":
        v = a.get("longest_lock_s")
        out.append(_t("lock", v, JUMP_LOCK_S, v is not None and v <= JUMP_LOCK_S, "%.3f s"))
    return out


def counts(rows: list[dict], key: str = "targets") -> dict:
    """{target: [passed, total]} over rows."""
    c: dict = {}
    for r in rows:
        for t in r.get(key, []):
            p = c.setdefault(t["target"], [0, 0])
            p[0] += t["pass"]
            p[1] += 1
    return c
