"""The matrix command: every cell with absd, without ABS and with the oracle; a markdown table.

    tests/matrix/run [--transport pipe|vcan|none] [--sweep base,rate,sensor,gain,checkerboard|all]
                     [--subset all|ci] [--jobs N] [--runs-dir DIR]
                     [--config BASE.toml] [--set KEY=VALUE ...] [--compare OTHER.toml]
                     [--compare-set KEY=VALUE ...] [--actuator-keys auto|legacy|per-wheel]
                     [--vehicle V] [--family F] [--hydraulics H] [--road R] [--json FILE] [--md FILE]

absd's config of each cell is generated from the base config and the car's data sheet
(tests/matrix/config.py); the `[controller]` table is the base's, unchanged. With --compare
(another base file) or --compare-set (the same base with some keys changed) the same cells also
run with a second config (B), side by side. --set / --compare-set take dotted keys and TOML
values, e.g. `--set controller.slip_ref='"adaptive"'` (a bare word is taken as a string). The oracle does not depend
on the hydraulics (it bypasses them) and runs once per vehicle, tyre family and road. The table
gives per cell: the oracle's distance, absd's ratio to it (the headline), to v0^2/(2 g mu_peak)
(uniform roads) and the no-ABS ratio to the oracle, the longest wheel lock above 15 km/h, max
yaw, lateral offset and steering-wheel angle in the first 2 s, absd's mu estimate error per wheel
against the road's peak mu and the controlled wheels' mean slip against the peak slip (uniform
roads), and each target of tests/matrix/judge.py with PASS / MISS. Exit status 0 when it ran
(whatever the targets say), 69 when the transport is unavailable, 64 on a usage error.

--sweep picks issue 17's sweeps (tests/matrix/cells.py; default ``base``, the matrix above):
``rate`` (wheel speeds at 1000 / 100 / 50 Hz, absd's timer loop over the pipe's ticks, or
stepping on each frame at the car's rate), ``sensor`` (the tone ring), ``gain`` (brakes off by a
factor, absd configured with the data sheet; each judged against its gain-1.0 cell, added
automatically), ``checkerboard``; ``--subset ci`` takes each sweep's CI cells. The oracle and
the no-ABS run use the cell's true brake gain. Sweep rows add the variant, the steps with a
false wheel-sensor fault, the settled mu error and the GAIN_EST values (status page 3) with the
time they calibrated. An absd run that cannot run here is listed as not run with the reason
(absd refuses the generated config, e.g. its law at a 10 ms period; or the binary does not
answer timer-mode ticks yet). --runs-dir writes each run's metrics as one JSON file.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests.matrix import cells as cells_mod  # noqa: E402
from tests.matrix import config as cfg  # noqa: E402
from tests.matrix import judge, transport  # noqa: E402
from tests.plant import metrics, pipe, runner  # noqa: E402
from tests.plant.brakes import HYDRAULICS  # noqa: E402
from tests.plant.car_catalogue import DATA_SHEETS  # noqa: E402


def _slim(m: dict) -> dict:
    return {k: v for k, v in m.items() if k not in ("last_commands",)}


def _task(job: tuple) -> tuple:
    """One run in a worker process: ("oracle" | "noabs" | "absd", cell, config, transport)."""
    kind, cell, config, tr = job
    t0 = time.monotonic()
    scn = cell.scenario()
    if kind == "oracle":
        res = runner.run_oracle(scn)
    elif kind == "noabs":
        res = runner.run_lockstep(scn, None, daemon=False)
    else:
        res = transport.run_absd(scn, Path(config), tr)
    m = _slim(res.metrics)
    m["wall_s"] = time.monotonic() - t0
    m["plant_steps"] = len(res.rows)
    return job, m


def parse_sets(items) -> dict:
    """["a.b=VALUE", ...] -> {"a.b": value}; VALUE is TOML (a bare word: a string)."""
    import tomllib

    out = {}
    for it in items or ():
        if "=" not in it:
            raise ValueError(f"--set {it!r}: expected KEY=VALUE")
        k, v = it.split("=", 1)
        try:
            out[k.strip()] = tomllib.loads(f"v = {v}")["v"]
        except tomllib.TOMLDecodeError:
            out[k.strip()] = v
    return out


def load_base(base_path: Path, sets: dict | None = None) -> dict:
    base = cfg.load_base(base_path)
    for k, v in (sets or {}).items():
        t = base
        *path, last = k.split(".")
        for p in path:
            t = t.setdefault(p, {})
        t[last] = v
    return base


def configs_for(base_path: Path, label: str, selected, out_dir: Path, actuator_keys: str, iface: str,
                sets: dict | None = None) -> dict:
    """{(vehicle, hydraulics, loop, held_on_repeat): path} of the generated configs of one base
    (loop: the cell variant's (trigger, rate_hz), None for the base's; held_on_repeat: the
    variant's wheel-speed sender repeats a value between tone-ring edges)."""
    base = load_base(base_path, sets)
    out = {}
    for v, h, loop, rep in sorted({_config_key(c) for c in selected}, key=str):
        d = cfg.cell_config(base, DATA_SHEETS[v], HYDRAULICS[h], actuator_keys, iface, loop, rep)
        tag = (f"-{loop[0]}{loop[1]}" if loop else "") + ("-edges" if rep else "")
        out[(v, h, loop, rep)] = cfg.write(d, out_dir / f"absd-{label}-{v}-{h}{tag}.toml")
    return out


def _config_key(c) -> tuple:
    return c.vehicle, c.hydraulics, c.variant.loop, c.variant.held_on_repeat


def is_adaptive(base_path: Path, sets: dict | None = None) -> bool:
    return load_base(base_path, sets).get("controller", {}).get("slip_ref") == "adaptive"


def _oracle_key(c) -> tuple:
    """The oracle bypasses the hydraulics and absd: car, tyres, road and the true brake gain."""
    return c.vehicle, c.family, c.road, c.variant.gain


def _noabs_key(c) -> tuple:
    """Without ABS the sensors do not matter: the oracle's key and the hydraulics."""
    return _oracle_key(c) + (c.hydraulics,)


def not_runnable(cells_, confs: dict, transport_name: str) -> dict:
    """{(label, cell): why} for the absd runs that cannot run here: a config absd refuses
    (absd check-config), or a timer-mode cell where the transport cannot carry ticks."""
    if transport_name == "none":
        return {}
    refused = {(lab, k): cfg.check(p) for lab in confs for k, p in confs[lab].items()}
    ticks = None
    if any(c.variant.trigger == "timer" for c in cells_):
        ticks = pipe.speaks_ticks() if transport_name == "pipe" else "timer mode needs the pipe's ticks"
    out = {}
    for lab in confs:
        for c in cells_:
            why = refused[(lab, _config_key(c))] or (ticks if c.variant.trigger == "timer" else None)
            if why:
                out[(lab, c)] = why
    return out


def _reference_runs_cell(c):
    """The cell the oracle and no-ABS runs of c are run as: its variant's gain only."""
    return c.with_variant(cells_mod.Variant(gain=c.variant.gain))


def _jobs(selected, transport_name: str, confs: dict, skip: dict) -> list[tuple]:
    jobs_list, seen = [], set()
    for c in selected:
        for kind, key in (("oracle", _oracle_key(c)), ("noabs", _noabs_key(c))):
            if (kind, key) not in seen:
                seen.add((kind, key))
                jobs_list.append((kind, _reference_runs_cell(c), None, None))
        if transport_name != "none":
            for lab in confs:
                if (lab, c) not in skip:
                    jobs_list.append((f"absd{lab}", c, str(confs[lab][_config_key(c)]), transport_name))
    # longest first, so that the pool does not end on one long stop
    jobs_list.sort(key=lambda j: -j[1].scenario().t_max_s)
    return jobs_list


def _execute(jobs_list: list, jobs: int, progress, runs_dir: Path | None) -> dict:
    """{(kind, key): metrics}: key is the oracle / no-ABS key, or the cell for absd runs."""
    if jobs > 1:
        with ProcessPoolExecutor(max_workers=jobs) as ex:
            return _collect(jobs_list, ex.map(_task, jobs_list), progress, runs_dir)
    return _collect(jobs_list, map(_task, jobs_list), progress, runs_dir)


def _collect(jobs_list: list, done, progress, runs_dir: Path | None) -> dict:
    results: dict = {}
    t0 = time.monotonic()
    for n, (job, m) in enumerate(done, 1):
        kind, c = job[0], job[1]
        key = {"oracle": _oracle_key, "noabs": _noabs_key}.get(kind, lambda x: x)(c)
        results[(kind, key)] = m
        if runs_dir is not None:
            (runs_dir / f"{c.safe_name}-{kind}.json").write_text(json.dumps(m, indent=1, default=float) + "\n")
        if progress:
            progress(f"[{n}/{len(jobs_list)} {time.monotonic() - t0:.0f} s] {kind} {c.id}")
    return results


def run_matrix(selected, transport_name: str = "pipe", jobs: int = 1, base: Path = cfg.DEFAULT_BASE,
               compare: Path | None = None, actuator_keys: str = "auto", work_dir: Path | None = None,
               progress=None, sets: dict | None = None, compare_sets: dict | None = None,
               runs_dir: Path | None = None) -> list[dict]:
    """Run the cells; one dict per cell with the figures of every run and the targets.
    B runs when compare (a base file) or compare_sets (overrides of the B base, which is
    `compare` or else the A base file) is given. runs_dir: one JSON file of metrics per run.
    absd runs that cannot run here (``not_runnable``) are left out, the row says why."""
    work = Path(work_dir or tempfile.mkdtemp(prefix="absd-matrix-"))
    work.mkdir(parents=True, exist_ok=True)
    if runs_dir is not None:
        runs_dir.mkdir(parents=True, exist_ok=True)
    iface = "vcan0"
    actuator_keys = cfg.resolve_actuator_keys(actuator_keys, cfg.load_base(base))
    bases = {"A": (base, sets)}
    if compare is not None or compare_sets:
        bases["B"] = (compare or base, compare_sets)
    confs = {lab: configs_for(p, lab, selected, work, actuator_keys, iface, st) for lab, (p, st) in bases.items()}
    skip = not_runnable(selected, confs, transport_name)
    results = _execute(_jobs(selected, transport_name, confs, skip), jobs, progress, runs_dir)
    adaptive = {lab: is_adaptive(p, st) for lab, (p, st) in bases.items()}
    rows = {c: _row(c, results, bases, skip) for c in selected}
    for c, row in rows.items():
        ref = rows.get(c.with_variant(c.variant.reference), {}).get("A") if c.variant.gain != 1.0 else None
        if "A" in row:
            row["targets"] = judge.targets(c, row["A"], adaptive["A"], row.get("B"), ref)
        if "B" in row:
            row["targets_B"] = judge.targets(c, row["B"], adaptive["B"])
        row["actuator_keys"] = actuator_keys
    return list(rows.values())


def _row(c, results: dict, bases: dict, skip: dict) -> dict:
    """One cell's row: the oracle's figures, the no-ABS run's, each config's absd run's."""
    oracle = results[("oracle", _oracle_key(c))]
    row = {"cell": c.id, "vehicle": c.vehicle, "family": c.family, "hydraulics": c.hydraulics,
           "road": c.road, "kind": c.kind, "v0_kmh": c.spec.v0_kmh, "variant": c.variant.tag,
           "oracle_distance_m": oracle["stop_distance_m"], "oracle_ratio_to_ideal": oracle.get("ratio_to_ideal"),
           "ideal_distance_m": oracle.get("ideal_distance_m"), "oracle_stopped": oracle.get("stopped")}
    n = metrics.with_oracle(dict(results[("noabs", _noabs_key(c))]), oracle)
    row["noabs"] = judge.figures(n)
    for lab in bases:
        if (lab, c) in skip:
            row[f"{lab}_not_run"] = skip[(lab, c)]
            continue
        m = results.get((f"absd{lab}", c))
        if m is None:
            continue
        metrics.with_oracle(m, oracle)
        row[lab] = judge.figures(m)
        row[f"{lab}_exit_status"] = m.get("absd_exit_status")
        row[f"{lab}_wall_s"] = m.get("wall_s")
        if m.get("absd_log_tail"):
            row[f"{lab}_log_tail"] = m["absd_log_tail"]
    return row


def _f(x, fmt, dash="–"):
    return fmt % x if isinstance(x, (int, float)) and not isinstance(x, bool) else dash


def _wheels(d: dict, fmt: str, k: float = 1.0) -> str:
    return " ".join(_f(k * d[w], fmt) if d.get(w) is not None else "–" for w in judge.WHEELS)


def _variant_cells(r: dict, a: dict) -> list[str]:
    """The issue-17 columns: variant, false sensor faults, settled mu error, GAIN_EST."""
    cal = a.get("gain_calibrated_at_s", {})
    late = [v for v in cal.values() if v is not None]
    gain = (_wheels(a.get("gain_est", {}), "%.3f") + (f" ({max(late):.2f} s)" if len(late) == 4 else "")
            if a.get("gain_est") else "–")
    return [r.get("variant") or "base", _f(a.get("false_wss_total"), "%d"),
            _wheels(a.get("mu_settled_err", {}), "%+.1f", 100.0), gain]


def table(rows: list[dict], compare: bool = False) -> str:
    variants = any(r.get("variant") for r in rows)
    hdr = ["vehicle", "tyres", "hydraulics", "road", "v0 km/h", "oracle m", "absd / oracle"]
    if compare:
        hdr.append("B / oracle")
    hdr += ["absd / ideal", "no ABS / oracle", "lock s", "yaw °", "lateral m", "steering ° (2 s)",
            "μ̂ err % FL FR RL RR", "slip − peak F / R (peak)"]
    if variants:
        hdr += ["variant", "false WSS steps", "μ̂ settled err % FL FR RL RR", "GAIN_EST FL FR RL RR (calibrated)"]
    hdr += ["targets"]
    out = ["| " + " | ".join(hdr) + " |", "|" + "---|" * len(hdr)]
    for r in rows:
        a = r.get("A", {})
        cells = [r["vehicle"], r["family"], r["hydraulics"], r["road"], f"{r['v0_kmh']:.0f}",
                 _f(r["oracle_distance_m"], "%.2f"), _f(a.get("ratio_to_oracle"), "%.3f")]
        if compare:
            cells.append(_f(r.get("B", {}).get("ratio_to_oracle"), "%.3f"))
        mu = a.get("mu_peak_err", {})
        se = a.get("slip_err", {})
        mu_s = " ".join(_f(100 * mu[w], "%+.1f") if w in mu else "–" for w in judge.WHEELS) if r["kind"] == "uniform" else ""
        if r["kind"] == "uniform" and se:
            fr = [se[w] for w in ("FL", "FR") if w in se]
            rr = [se[w] for w in ("RL", "RR") if w in se]
            sl = (f"{_f(sum(fr) / len(fr) if fr else None, '%+.3f')} / {_f(sum(rr) / len(rr) if rr else None, '%+.3f')}"
                  f" ({_f(a.get('slip_peak'), '%.3f')})")
        else:
            sl = ""
        tg = "; ".join(t["text"] for t in r.get("targets", []))
        if r.get("A_not_run"):
            tg = "not run: " + r["A_not_run"].replace("\n", " ").replace("|", "/")[:160]
        cells += [_f(a.get("ratio_to_ideal"), "%.3f"), _f(r["noabs"].get("ratio_to_oracle"), "%.3f"),
                  _f(a.get("longest_lock_s"), "%.3f"), _f(a.get("max_yaw_deg"), "%.1f"),
                  _f(a.get("max_lateral_m"), "%.2f"), _f(a.get("steering_2s_deg"), "%.0f"), mu_s, sl]
        cells += (_variant_cells(r, a) if variants else []) + [tg]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def summary(rows: list[dict]) -> str:
    lines = []
    for key, lab in (("targets", "A"), ("targets_B", "B")):
        c = judge.counts(rows, key)
        if not c:
            continue
        tot_p = sum(p for p, _ in c.values())
        tot = sum(n for _, n in c.values())
        parts = ", ".join(f"{k} {p}/{n}" for k, (p, n) in c.items())
        lines.append(f"config {lab}: {tot_p}/{tot} targets PASS ({parts})")
    for lab in ("A", "B"):
        why = {}
        for r in rows:
            if r.get(f"{lab}_not_run"):
                first = re.sub(r"\S+\.toml: ", "", r[f"{lab}_not_run"].splitlines()[0])  # one line per reason
                why.setdefault(first[:200], []).append(r["cell"])
        for w, cs in why.items():
            lines.append(f"config {lab}: {len(cs)} cell(s) not run: {w}")
    return "\n".join(lines)


def _binary_stamp() -> str:
    """Which absd ran: path, size and modification time (the binary changes under the matrix)."""
    from tests.plant.absd import absd_bin

    b = absd_bin()
    if not b.exists():
        return f"{b} (missing)"
    st = b.stat()
    return f"{b} {st.st_size} bytes, modified {time.strftime('%Y-%m-%d %H:%M:%S', time.localtime(st.st_mtime))}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="tests/matrix/run", description=__doc__.split("\n")[0])
    ap.add_argument("--transport", choices=transport.TRANSPORTS, default="pipe")
    ap.add_argument("--subset", choices=sorted(cells_mod.SUBSETS), default="all",
                    help="every cell of each sweep, or its CI cells")
    ap.add_argument("--sweep", default="base",
                    help=f"comma-separated sweeps ({', '.join(cells_mod.SWEEP_NAMES)}; all: every one; "
                         "tests/matrix/cells.py)")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (pipe/none; vcan runs one at a time)")
    ap.add_argument("--config", type=Path, default=cfg.DEFAULT_BASE, help="base absd config (A)")
    ap.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a key of base A")
    ap.add_argument("--compare", type=Path, help="second base config (B), run side by side")
    ap.add_argument("--compare-set", action="append", metavar="KEY=VALUE",
                    help="override a key of base B (B = --compare or the A base file)")
    ap.add_argument("--actuator-keys", choices=cfg.ACTUATOR_CHOICES, default="auto",
                    help="how the hydraulics reach absd's config (see tests/matrix/config.py)")
    for name in ("vehicle", "family", "hydraulics", "road"):
        ap.add_argument(f"--{name}", action="append", help=f"only this {name} (repeatable)")
    ap.add_argument("--json", type=Path, help="write every figure of every cell here")
    ap.add_argument("--md", type=Path, help="write the markdown table here")
    ap.add_argument("--work-dir", type=Path, help="where the generated configs go (default: a temp dir)")
    ap.add_argument("--runs-dir", type=Path, help="write each run's metrics here, one JSON file per run")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    try:
        sweeps = cells_mod.SWEEP_NAMES if a.sweep == "all" else tuple(x.strip() for x in a.sweep.split(","))
        selected = cells_mod.select(a.subset, a.vehicle, a.family, a.hydraulics, a.road, sweeps)
        sets, csets = parse_sets(a.set), parse_sets(a.compare_set)
    except ValueError as e:
        print(f"matrix: {e}", file=sys.stderr)
        return 64
    if not selected:
        print("matrix: no cell selected", file=sys.stderr)
        return 64
    for p in (a.config, a.compare):
        if p is not None and not p.exists():
            print(f"matrix: {p}: no such file", file=sys.stderr)
            return 64
    why = transport.available(a.transport)
    if why:
        print(f"matrix: transport {a.transport}: {why}", file=sys.stderr)
        return 69
    jobs = 1 if a.transport == "vcan" else max(1, a.jobs)
    t0 = time.monotonic()
    prog = None if a.quiet else (lambda s: print(s, file=sys.stderr, flush=True))
    rows = run_matrix(selected, a.transport, jobs, a.config, a.compare, a.actuator_keys, a.work_dir, prog,
                      sets, csets, a.runs_dir)
    md = table(rows, compare=a.compare is not None or bool(csets))
    rel = lambda p: str(p.resolve().relative_to(ROOT)) if p.resolve().is_relative_to(ROOT) else str(p)  # noqa: E731
    head = (f"<!-- tests/matrix/run --transport {a.transport} --sweep {','.join(sweeps)} --subset {a.subset}"
            f" --config {rel(a.config)}"
            + "".join(f" --set {x}" for x in a.set or ())
            + (f" --compare {rel(a.compare)}" if a.compare else "")
            + "".join(f" --compare-set {x}" for x in a.compare_set or ())
            + f" --actuator-keys {a.actuator_keys} (written: {rows[0]['actuator_keys']}); "
            f"{len(selected)} cells, {time.monotonic() - t0:.0f} s; absd {_binary_stamp()} -->")
    text = head + "\n" + md + "\n\n" + summary(rows) + "\n"
    print(text)
    if a.md:
        a.md.write_text(text)
    if a.json:
        a.json.write_text(json.dumps({"transport": a.transport, "sweeps": sweeps, "absd": _binary_stamp(),
                                      "config": str(a.config), "set": sets,
                                      "compare": str(a.compare) if a.compare else None, "compare_set": csets,
                                      "actuator_keys": rows[0]["actuator_keys"], "cells": rows},
                                     indent=1, default=float) + "\n")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONHASHSEED", "0")
    sys.exit(main())
