"""The sweep summary of docs/results.md ("What a real car sends"), from the sweeps' own tables.

    .venv/bin/python -m tests.matrix.summary docs/results/matrix-{base,rate,sensor,gain,checkerboard}.md \\
        --write docs/results.md

Reads the Markdown tables ``tests/matrix/run --sweep NAME --md FILE`` wrote (docs/results/matrix-*.md:
their first line names the sweep, the cell count and the run time; a row per cell with its
variant, absd / oracle and the targets it met) and prints one summary row per sweep, or with
``--write`` replaces the block between ``<!-- table:sweeps ...-->`` and ``<!-- /table:sweeps -->``
in that file (tests/doc_table.py). The base table, when given, is what "1 kHz: as the base" is
checked against. Counts "within the limit" are the cells whose distance target passed
(tests/matrix/judge.py: that includes "the stop ended"); geometric means and worst figures are over
the cells' absd / oracle. What a table does not hold (whether a missed stop ended, per-wheel
calibration times) the row says it does not have.
"""

from __future__ import annotations

import argparse
import math
import re
import statistics
import sys
from pathlib import Path
from types import SimpleNamespace

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests import doc_table  # noqa: E402
from tests.matrix import cells as cells_mod, judge  # noqa: E402

NAME = "sweeps"
CMD = ("`.venv/bin/python -m tests.matrix.summary docs/results/matrix-{base,rate,sensor,gain,checkerboard}.md "
       "--write docs/results.md`")
KIND = {(f, r.name): r.kind for f in cells_mod.FAMILIES for r in cells_mod.ROADS[f] + cells_mod.SWEEP_ROADS[f]}
SENDS = {
    "rate": "wheel speeds at 1000 / 100 / 50 Hz, absd's 1 kHz timer loop on held samples",
    "frame": "absd stepping on each frame at 10 / 20 ms",
    "sensor": (f"a 48-tooth tone ring, 0.3 % pitch error, 60 ms dropout; the ideal sensor with "
               f"{cells_mod.NOISE_RADPS:g} rad/s gaussian noise"),
    "gain": "the brakes 0.75 / 0.8 / 1.25 × the data sheet",
    "checkerboard": "5 m × 1.5 m patches of dry asphalt and snow",
}


def _variant(tag: str) -> cells_mod.Variant:
    """The Variant of a table's variant column ("base", "timer-100Hz+tone_ring", "gain0.75")."""
    kw = {}
    for part in ("" if tag == "base" else tag).split("+"):
        if m := re.fullmatch(r"(frame|timer)-(\d+)Hz", part):
            kw.update(trigger=m[1], rate_hz=int(m[2]))
        elif m := re.fullmatch(r"gain([\d.]+)", part):
            kw["gain"] = float(m[1])
        elif part == "held_on_repeat":
            kw["held_on_repeat"] = True
        elif m := re.fullmatch(r"noise([\d.]+)", part):
            kw["noise_radps"] = float(m[1])
        elif part:
            kw["sensor"] = part
    return cells_mod.Variant(**kw)


def parse(path: Path) -> dict:
    """{sweep, cells, seconds, rows}: a row per cell, its columns by header name plus kind,
    ratio (absd / oracle or None), targets {name: passed} and not_run (the reason or None)."""
    lines = Path(path).read_text().splitlines()
    head = re.search(r"--sweep (\S+) .*; (\d+) cells, (\d+) s;", lines[0])
    if not head:
        raise ValueError(f"{path}: the first line is not tests/matrix/run's header")
    hdr, rows = None, []
    for line in lines[1:]:
        if line.startswith("| vehicle |"):
            hdr = [c.strip() for c in line.strip("|").split("|")]
        elif line.startswith("| ") and hdr:
            r = dict(zip(hdr, (c.strip() for c in line[2:-2].split(" | "))))
            r["kind"] = KIND[(r["tyres"], r["road"])]
            r["variant"] = r.get("variant", "base")
            r["ratio"] = float(r["absd / oracle"]) if r["absd / oracle"] not in ("–", "") else None
            r["not_run"] = r["targets"][len("not run: "):] if r["targets"].startswith("not run: ") else None
            r["targets"] = {} if r["not_run"] else {
                t.split(" ")[0]: t.split(" ")[1] == "PASS" for t in r["targets"].split("; ") if t}
            rows.append(r)
    return {"sweep": head[1], "cells": int(head[2]), "seconds": int(head[3]), "rows": rows}


def _gm(xs: list[float]) -> float:
    return math.exp(sum(math.log(x) for x in xs) / len(xs))


def _limit(rs: list[dict]) -> str:
    """The distance limit of these cells (judge.distance_limit), per hydraulics where it differs."""
    by: dict[float, list[str]] = {}
    for r in rs:
        c = SimpleNamespace(variant=_variant(r["variant"]), hydraulics=r["hydraulics"], kind=r["kind"])
        hyd = by.setdefault(judge.distance_limit(c), [])
        hyd += [r["hydraulics"]] if r["hydraulics"] not in hyd else []
    if len(by) == 1:
        return f"≤ {next(iter(by)):g} ×"
    return "≤ " + " / ".join(f"{lim:g} × ({', '.join(h)})" for lim, h in sorted(by.items()))


def _dist(rs: list[dict], what: str, worst: bool = True) -> str:
    """'84/99 uniform cells ≤ 1.05 × (geometric mean 1.034, worst 1.389)'."""
    xs = [r["ratio"] for r in rs if r["ratio"] is not None]
    ok = sum(r["targets"].get("distance", False) for r in rs)
    fig = f"geometric mean {_gm(xs):.3f}" + (f", worst {max(xs):.3f}" if worst else "")
    return f"{ok}/{len(rs)} {what} {_limit(rs)} ({fig})"


def _split(rs: list[dict]) -> str:
    yaw = sum(r["targets"].get("yaw", False) for r in rs)
    return f"split {_gm([r['ratio'] for r in rs]):.3f} × (geometric mean; yaw ≤ 10° on {yaw}/{len(rs)})"


def _false_wss(rs: list[dict]) -> str:
    bad = [r for r in rs if not r["not_run"] and r.get("false WSS steps", "0") not in ("0", "–")]
    return "no false sensor fault in any cell" if not bad else f"false sensor faults in {len(bad)} cells"


def _of(rs: list[dict], variant: str, kind: str) -> list[dict]:
    return [r for r in rs if r["variant"] == variant and r["kind"] == kind and not r["not_run"]]


def _key(r: dict) -> tuple:
    return r["vehicle"], r["tyres"], r["hydraulics"], r["road"]


def rate_rows(t: dict, base: dict | None) -> list[list[str]]:
    rs = t["rows"]
    one = _of(rs, "timer-1000Hz", "uniform") + _of(rs, "timer-1000Hz", "jump")
    if base:
        ref = {_key(r): r["ratio"] for r in base["rows"] if r["variant"] == "base"}
        same = sum(ref.get(_key(r)) == r["ratio"] for r in one)
        as_base = ("as the base (every absd / oracle the same to three decimals)" if same == len(one)
                   else f"the base's absd / oracle in {same} of {len(one)} cells")
    else:
        as_base = "not compared with the base (no base table given)"
    res = (f"1 kHz: {as_base}; {_dist(_of(rs, 'timer-1000Hz', 'uniform'), 'uniform cells')}. "
           f"100 Hz: {_dist(_of(rs, 'timer-100Hz', 'uniform'), 'uniform cells')}, "
           f"50 Hz: {_dist(_of(rs, 'timer-50Hz', 'uniform'), 'uniform cells')}. "
           f"{_false_wss(rs).capitalize()}. Uncapped k1: not in this table (see below).")
    frame = [r for r in rs if r["variant"].startswith("frame-")]
    why = {}
    for r in frame:
        m = re.search(r"k1\*period_s = ([\d.]+)", r["not_run"] or "")
        if m:
            why.setdefault(_variant(r["variant"]).rate_hz, float(m[1]))
    ran = [r for r in frame if not r["not_run"]]
    periods = ", ".join(f"{v:g} at {1000 // hz} ms" for hz, v in sorted(why.items(), reverse=True))
    k1 = {round(v * hz) for hz, v in why.items()}
    fres = (f"not run: absd refuses the recommended law (k1 {', '.join(map(str, sorted(k1)))}) at the "
            f"car's period (k1·T = {periods}; must be < 2); use timer mode (below)" if not ran
            else f"{len(ran)} of {len(frame)} cells ran: see the table")
    return [[f"rate ({t['cells']}; {t['seconds']} s)", SENDS["rate"], res],
            [f"rate, frame variant ({len(frame)})", SENDS["frame"], fres]]


def sensor_rows(t: dict) -> list[list[str]]:
    rs = t["rows"]
    parts = []
    for lab, v in (("at 1 kHz", "tone_ring"), ("at 1 kHz with held_on_repeat", "tone_ring+held_on_repeat"),
                   ("at 100 Hz", "timer-100Hz+tone_ring"),
                   (f"ideal sensor + {cells_mod.NOISE_RADPS:g} rad/s noise",
                    cells_mod.Variant(noise_radps=cells_mod.NOISE_RADPS).tag)):
        parts.append(f"{lab}: {_dist(_of(rs, v, 'uniform'), 'uniform cells')}, "
                     f"{_dist(_of(rs, v, 'jump'), 'jumps', worst=False)}, {_split(_of(rs, v, 'split'))}")
    res = "; ".join(parts) + f". {_false_wss(rs).capitalize()}; whether every stop ended is not in this table."
    return [[f"sensor ({t['cells']}; {t['seconds']} s)", SENDS["sensor"], res]]


def gain_rows(t: dict) -> list[list[str]]:
    rs = [r for r in t["rows"] if r["variant"] != "base"]
    vs = sorted({r["variant"] for r in rs}, key=lambda v: _variant(v).gain)
    n = {v: len(_of(rs, v, "uniform")) for v in vs}
    count = lambda tg: " / ".join(str(sum(r["targets"].get(tg, False) for r in _of(rs, v, "uniform")))  # noqa: E731
                                  for v in vs)
    cal = [float(m[1]) for r in rs
           if (m := re.search(r"\(([\d.]+) s\)$", r.get("GAIN_EST FL FR RL RR (calibrated)", "")))]
    of = f"of {n[vs[0]]}" if len(set(n.values())) == 1 else "of " + " / ".join(map(str, n.values()))
    res = (f"distance within 1 % of the true-gain stop: {count('gain_distance')} {of}; MU_EST within 5 % of "
           f"the peak after calibration: {count('gain_mu')} {of}; GAIN_EST calibrated (within 5 %) after a "
           f"median {statistics.median(cal):.2f} s (each cell's last wheel; all four calibrated in {len(cal)} "
           f"of {len(rs)} cells; per-wheel times are not in this table)")
    return [[f"gain ({t['cells']}; {t['seconds']} s)", SENDS["gain"], res]]


def checkerboard_rows(t: dict) -> list[list[str]]:
    rs = _of(t["rows"], "base", "checkerboard")
    xs = [r["ratio"] for r in rs]
    ok = sum(r["targets"].get("distance", False) for r in rs)
    met = f"target {_limit(rs)[2:-2]} missed on all {len(rs)}" if not ok else f"target met on {ok}/{len(rs)}"
    res = f"{_gm(xs):.3f} × the oracle (geometric mean; {min(xs):.3f}-{max(xs):.3f}), {met}"
    return [[f"checkerboard ({t['cells']}; {t['seconds']} s)", SENDS["checkerboard"], res]]


def table(tables: dict) -> str:
    out = ["| sweep (cells) | what the plant sends | result (target) |", "|---|---|---|"]
    rows = []
    for name in ("rate", "sensor", "gain", "checkerboard"):
        if name not in tables:
            raise ValueError(f"no table of the {name} sweep given")
        t = tables[name]
        rows += rate_rows(t, tables.get("base")) if name == "rate" else globals()[f"{name}_rows"](t)
    return "\n".join(out + ["| " + " | ".join(r) + " |" for r in rows])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.matrix.summary", description=__doc__.split("\n")[0])
    ap.add_argument("tables", nargs="+", type=Path, help="docs/results/matrix-*.md (tests/matrix/run --md)")
    ap.add_argument("--write", type=Path, help="replace the sweep summary's block in this Markdown file")
    a = ap.parse_args(argv)
    return doc_table.run("tests.matrix.summary", a.write, NAME, CMD,
                         lambda: table({t["sweep"]: t for t in map(parse, a.tables)}))

if __name__ == "__main__":
    sys.exit(main())
