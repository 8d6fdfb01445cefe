"""Measures docs/results.md's speed and memory table and writes it (issue 21: a figure cannot
drift from its run).

    .venv/bin/python benches/scripts/speed_table.py [--write docs/results.md] [--no-vm]

Runs, in one go (about 10 minutes on a 2-core development machine, most of it building the
benches and the criterion runs):
1. `cargo bench --bench codec`: absd's decode and encode side by side with cantools (its own
   lines, same run);
2. `cargo bench --bench control`: criterion's estimate for one four-wheel control step per
   controller kind;
3. `cargo bench --bench step`: the whole daemon step (median CPU time), the same work in Python,
   the idle timer-mode loop's CPU share;
4. instruction counts under `valgrind --tool=callgrind` (deterministic, unlike the times on
   these shared hosts): the codec bench with `ABSD_CODEC_COUNT=decode:N` minus `decode:0` (and
   encode), over N; `examples/control_step KIND N` collecting `*step_all*`, over N; the step
   bench with `ABSD_STEP_COUNT=N` collecting `*counted_step*`, over N;
5. unless --no-vm: `tests/with-vcan benches/scripts/daemon_vm.sh`, `absd run` on vcan0 (in the
   QEMU guest where the kernel has no vcan): peak RSS and CPU share.
Without --write the table is printed. valgrind is installed from Debian when missing.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from tests import doc_table  # noqa: E402

CMD = "`.venv/bin/python benches/scripts/speed_table.py --write docs/results.md`"
KINDS = ("two-time-scale", "adaptive", "aware-20ms+2ms", "pid", "rule-based")
N_COUNT = 100_000


def sh(argv: list[str], env: dict | None = None) -> str:
    """Runs argv in the repository; its stdout (its stderr goes through). Fails loudly."""
    r = subprocess.run(argv, cwd=REPO, env=dict(os.environ, **(env or {})), stdout=subprocess.PIPE,
                       text=True)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)}: exit status {r.returncode}")
    return r.stdout


def executable(cargo_args: list[str], target: str) -> str:
    """The executable cargo builds for target (from --message-format=json)."""
    out = sh(["cargo", *cargo_args, "--message-format=json"])
    for line in out.splitlines():
        try:
            msg = json.loads(line)
        except ValueError:
            continue
        if msg.get("reason") == "compiler-artifact" and msg.get("executable") \
                and msg["target"]["name"] == target:
            return msg["executable"]
    raise RuntimeError(f"cargo {' '.join(cargo_args)} named no executable for {target}")


def callgrind_total(text: str) -> int:
    """The collected Ir of a callgrind output file (its `totals:` or `summary:` line)."""
    for key in ("totals:", "summary:"):
        for line in text.splitlines():
            if line.startswith(key):
                return int(line.split()[1])
    raise ValueError("no totals/summary line in the callgrind output")


def instructions(argv: list[str], env: dict | None = None, toggle: str | None = None) -> int:
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "cg.out"
        vg = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}"]
        if toggle:
            vg.append(f"--toggle-collect={toggle}")
        subprocess.run(vg + argv, cwd=REPO, env=dict(os.environ, **(env or {})), check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return callgrind_total(out.read_text())


def _num(pattern: str, text: str, what: str) -> float:
    m = re.search(pattern, text)
    if not m:
        raise ValueError(f"{what}: no line matching {pattern!r}")
    return float(m.group(1))


def parse_codec(text: str) -> dict:
    """benches/codec.rs's side-by-side lines."""
    out = {"decode_ns": _num(r"absd\s+decode WHEEL_SPEEDS:\s+([\d.]+) ns/frame", text, "codec"),
           "encode_ns": _num(r"absd\s+encode BRAKE_PRESSURE_CMD:\s+([\d.]+) ns/frame", text, "codec")}
    m = re.search(r"cantools (\S+) decode:\s+([\d.]+) ns/frame", text)
    if m:
        out["cantools"] = m.group(1)
        out["cantools_decode_ns"] = float(m.group(2))
        out["cantools_encode_ns"] = _num(r"cantools \S+ encode \(no CRC\):\s+([\d.]+) ns/frame", text,
                                         "codec")
    return out


_UNIT_NS = {"ps": 1e-3, "ns": 1.0, "µs": 1e3, "us": 1e3, "ms": 1e6}


def parse_criterion(text: str, group: str) -> dict:
    """{bench: ns} from criterion's report lines `GROUP/NAME ... time: [lo UNIT mid UNIT hi UNIT]`
    (the middle value: criterion's point estimate)."""
    out = {}
    pat = re.compile(re.escape(group) + r"/(\S+)\s+time:\s+\[\S+ \S+ ([\d.]+) (\S+) ")
    for m in pat.finditer(text):
        out[m.group(1)] = float(m.group(2)) * _UNIT_NS[m.group(3)]
    if not out:
        raise ValueError(f"no criterion result of group {group}")
    return out


def _fields(text: str, what: str, required: dict[str, str], optional: dict[str, str]) -> dict:
    """{key: number} of each pattern's first group; a required one missing is a ValueError."""
    out = {k: _num(p, text, what) for k, p in required.items()}
    for k, p in optional.items():
        m = re.search(p, text)
        if m:
            out[k] = float(m.group(1))
    return out


def parse_step(text: str) -> dict:
    """benches/step.rs's lines."""
    return _fields(text, "step",
                   {"median_ns": r"rust step .*?: median ([\d.]+) ns",
                    "idle_cpu_pct": r"idle timer mode .*?: CPU ([\d.]+) %"},
                   {"python_us": r"python step median_us ([\d.]+)"})


def parse_vm(text: str) -> dict:
    """benches/scripts/daemon_vm.sh's lines."""
    return _fields(text, "daemon_vm",
                   {"cpu_pct": r"idle: CPU ([\d.]+) %", "hwm_kb": r"idle: VmHWM: (\d+) kB"},
                   {"lck_kb": r"idle: VmLck: (\d+) kB"})


def render(f: dict) -> str:
    """The table from the figures (see measure for the keys)."""
    c, ir, k, s = f["codec"], f["instructions"], f["control_ns"], f["step"]
    rows = [
        ("decode WHEEL_SPEEDS (4 speeds + alive)",
         f"{c['decode_ns']:.1f} ns, {ir['decode']:.0f} instructions", "≤ 100 ns",
         "`cargo bench --bench codec` (its `absd decode` line); instructions: callgrind, "
         f"`ABSD_CODEC_COUNT=decode:{N_COUNT}` minus `decode:0`, over {N_COUNT}"),
        ("encode BRAKE_PRESSURE_CMD (4 pressures, flags, counter, CRC)",
         f"{c['encode_ns']:.1f} ns, {ir['encode']:.0f} instructions", "≤ 100 ns",
         "as above, `encode`"),
    ]
    if "cantools" in c:
        rows.append((f"cantools {c['cantools']} on the same frames, same run",
                     f"decode {c['cantools_decode_ns']:.0f} ns, encode {c['cantools_encode_ns']:.0f} ns "
                     f"(without CRC): absd {c['cantools_decode_ns'] / c['decode_ns']:.0f}× / "
                     f"{c['cantools_encode_ns'] / c['encode_ns']:.0f}× faster", "≥ 100×",
                     "`cargo bench --bench codec`"))
    else:
        rows.append(("cantools on the same frames", "not measured (no python with cantools)", "≥ 100×",
                     "`cargo bench --bench codec`"))
    rows.append(("one control step, four wheels, paper's law",
                 f"{k['two-time-scale']:.0f} ns, {ir['two-time-scale']:.0f} instructions", "≤ 200 ns",
                 "`cargo bench --bench control` (criterion's estimate); instructions: callgrind, "
                 f"`examples/control_step two-time-scale {N_COUNT}` collecting `*step_all*`, over {N_COUNT}"))
    rest = KINDS[1:]
    rows.append(("same, adaptive / actuator-aware 20+2 ms / PID / rule-based",
                 " / ".join(f"{k[x]:.0f}" for x in rest) + " ns; "
                 + " / ".join(f"{ir[x]:.0f}" for x in rest) + " instructions", "≤ 200 ns",
                 "as above, KIND " + " / ".join(f"`{x}`" for x in rest)))
    rows.append(("whole daemon step (decode, supervisor, reference speed, 4 controllers, encode + CRC; "
                 "status every 10th)",
                 f"{s['median_ns']:.0f} ns median CPU time, {ir['step']:.0f} instructions", "≤ 2 µs",
                 "`cargo bench --bench step`; instructions: callgrind, "
                 f"`ABSD_STEP_COUNT={N_COUNT}` collecting `*counted_step*`, over {N_COUNT}"))
    if "python_us" in s:
        rows.append(("the same work in Python (cantools + python-can message objects), same run",
                     f"{s['python_us']:.1f} µs: absd {s['python_us'] * 1000 / s['median_ns']:.0f}× faster",
                     "–", "`cargo bench --bench step`"))
    rows.append(("`absd run`, timer mode at 1 kHz, no traffic",
                 f"{s['idle_cpu_pct']:.2f} % of one core (in-memory bus, host)", "≤ 3 %",
                 "`cargo bench --bench step` (its `idle timer mode` line)"))
    vm = f.get("vm")
    rows.append(("`absd run` on vcan0, timer mode, no traffic",
                 f"peak RSS {vm['hwm_kb'] / 1024:.1f} MiB (VmHWM; "
                 + (f"mlockall as the test config sets it, {vm['lck_kb'] / 1024:.1f} MiB locked"
                    if vm.get("lck_kb") else "nothing locked") + f"); {vm['cpu_pct']:.1f} % CPU"
                 + (" in the QEMU guest (TCG, virtual time)" if f.get("vm_in_guest") else "") if vm else
                 "not measured in this run (--no-vm)", "≤ 16 MiB",
                 "`tests/with-vcan benches/scripts/daemon_vm.sh`"))
    lines = ["| what | figure | target | command |", "|---|---|---|---|"]
    lines += [f"| {a} | {b} | {t} | {cmd} |" for a, b, t, cmd in rows]
    return "\n".join(lines)


def measure(vm: bool) -> dict:
    if shutil.which("valgrind") is None:
        subprocess.run(["apt-get", "update", "-q"], check=True)
        subprocess.run(["apt-get", "install", "-y", "-q", "valgrind"], check=True,
                       env=dict(os.environ, DEBIAN_FRONTEND="noninteractive"))
    f = {"codec": parse_codec(sh(["cargo", "bench", "--bench", "codec"])),
         "control_ns": parse_criterion(sh(["cargo", "bench", "--bench", "control"]), "four_wheel_step"),
         "step": parse_step(sh(["cargo", "bench", "--bench", "step"]))}
    missing = [x for x in KINDS if x not in f["control_ns"]]
    if missing:
        raise ValueError(f"control bench: no figure for {missing}")
    codec = executable(["bench", "--bench", "codec", "--no-run"], "codec")
    step = executable(["bench", "--bench", "step", "--no-run"], "step")
    example = executable(["build", "--release", "--example", "control_step"], "control_step")
    ir = {}
    for what in ("decode", "encode"):
        n = instructions([codec], {"ABSD_CODEC_COUNT": f"{what}:{N_COUNT}"})
        z = instructions([codec], {"ABSD_CODEC_COUNT": f"{what}:0"})
        ir[what] = (n - z) / N_COUNT
    for kind in KINDS:
        ir[kind] = instructions([example, kind, str(N_COUNT)], toggle="*step_all*") / N_COUNT
    ir["step"] = instructions([step], {"ABSD_STEP_COUNT": str(N_COUNT)}, toggle="*counted_step*") / N_COUNT
    f["instructions"] = ir
    if vm:
        f["vm_in_guest"] = subprocess.run(["tests/with-vcan", "--probe"], cwd=REPO).returncode != 0
        f["vm"] = parse_vm(sh(["tests/with-vcan", "benches/scripts/daemon_vm.sh"]))
    return f


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", type=Path, help="the Markdown file whose table:speed block to rewrite")
    ap.add_argument("--no-vm", action="store_true", help="skip absd run on vcan0 (its row says so)")
    a = ap.parse_args(argv)
    figures = measure(not a.no_vm)
    print(json.dumps(figures, indent=1), file=sys.stderr)
    return doc_table.run("speed_table", a.write, "speed", CMD, lambda: render(figures))


if __name__ == "__main__":
    sys.exit(main())
