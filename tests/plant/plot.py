"""PNG figures of a run in the layout of the paper's plots (matplotlib, Agg backend).

One figure per scenario: stopping distance, wheel and vehicle speed, slip, mu estimate against
the surface's friction at the actual slip, wheel pressures, and yaw/lateral offset. When the
run without ABS is given too, its distance and speed are drawn dashed for comparison.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .car_dynamics import WHEELS  # noqa: E402

COLORS = dict(zip(WHEELS, ("tab:blue", "tab:orange", "tab:green", "tab:red")))


def _from_onset(res) -> list[float]:
    """Distance travelled since brake onset (negative during the preroll)."""
    t, d = res.column("t"), res.column("distance")
    d0 = max((x for tt, x in zip(t, d) if tt <= 0.0), default=0.0)
    return [x - d0 for x in d]


def _speed(res) -> list[float]:
    return [math.hypot(u, v) for u, v in zip(res.column("u"), res.column("v"))]


def figure(res, path: Path | str, baseline=None) -> Path:
    """Write the figure of res (with absd) and optionally baseline (without) to path."""
    col = res.column
    t = col("t")
    R = res.scenario.vehicle.wheel_radius_m
    fig, ax = plt.subplots(3, 2, figsize=(12, 10.5), sharex=True)
    m = res.metrics
    title = f"{res.scenario.name}: {res.scenario.description}"
    if m.get("stop_distance_m") is not None:
        title += f"\n{'with absd' if res.daemon else 'without ABS'}: {m['stop_distance_m']:.2f} m"
        if m.get("ratio_to_ideal"):
            title += f" ({m['ratio_to_ideal']:.3f} x ideal {m['ideal_distance_m']:.2f} m)"
    if baseline is not None and baseline.metrics.get("stop_distance_m") is not None:
        title += f"; without ABS: {baseline.metrics['stop_distance_m']:.2f} m"
    fig.suptitle(title, fontsize=11)

    a = ax[0][0]
    a.plot(t, _from_onset(res), label="with absd" if res.daemon else "without ABS", color="k")
    if baseline is not None:
        a.plot(baseline.column("t"), _from_onset(baseline), "--", color="grey", label="without ABS")
    if m.get("ideal_distance_m"):
        a.axhline(m["ideal_distance_m"], color="tab:purple", lw=0.8, ls=":", label="ideal v0²/(2 g μpeak)")
    a.set_ylabel("distance (m)")
    a.legend(fontsize=8)

    a = ax[0][1]
    for w in WHEELS:
        a.plot(t, [x * R for x in col(f"omega_{w}")], color=COLORS[w], lw=0.8, label=f"ω·r {w}")
    a.plot(t, _speed(res), color="k", lw=1.5, label="vehicle")
    if baseline is not None:
        a.plot(baseline.column("t"), _speed(baseline), "--", color="grey", label="vehicle, no ABS")
    a.set_ylabel("speed (m/s)")
    a.legend(fontsize=7, ncol=2)

    a = ax[1][0]
    for w in WHEELS:
        a.plot(t, col(f"slip_{w}"), color=COLORS[w], lw=0.8, label=w)
    a.axhline(res.scenario.slip_ref, color="k", lw=0.8, ls=":", label="slip ref")
    a.set_ylim(-0.05, 1.05)
    a.set_ylabel("slip λ")
    a.legend(fontsize=7, ncol=3)

    a = ax[1][1]
    for w in WHEELS:
        a.plot(t, col(f"mu_est_{w}"), color=COLORS[w], lw=1.0, label=f"μ̂ {w}")
        a.plot(t, col(f"mu_true_{w}"), color=COLORS[w], lw=0.6, ls="--")
    a.set_ylabel("μ estimate (solid), μ(λ) of the road (dashed)")
    a.set_ylim(0, 1.4)
    a.legend(fontsize=7, ncol=2)

    a = ax[2][0]
    for w in WHEELS:
        a.plot(t, col(f"p_{w}"), color=COLORS[w], lw=0.8, label=f"p {w}")
    a.plot(t, col("mc_bar"), color="k", lw=1.0, label="master cylinder")
    a.set_ylabel("pressure (bar)")
    a.set_xlabel("time since brake onset (s)")
    a.legend(fontsize=7, ncol=3)

    a = ax[2][1]
    a.plot(t, col("psi_deg"), color="k", label="yaw (deg)")
    a.plot(t, col("sw_deg"), color="tab:blue", lw=0.8, label="steering wheel (deg)")
    if baseline is not None:
        a.plot(baseline.column("t"), baseline.column("psi_deg"), "--", color="grey", label="yaw, no ABS")
    a2 = a.twinx()
    a2.plot(t, col("Y"), color="tab:green", lw=0.8, label="lateral offset (m)")
    a2.set_ylabel("lateral offset (m)", color="tab:green")
    a.set_ylabel("angle (deg)")
    a.set_xlabel("time since brake onset (s)")
    a.legend(fontsize=7, loc="upper left")
    for row in ax:
        for a in row:
            a.grid(alpha=0.3)
    fig.tight_layout()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=90)
    plt.close(fig)
    return p
