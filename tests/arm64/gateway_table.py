"""docs/arm64-gateway.md's tables of the arm64 systemd guest, written from a tests/arm64/gateway run.

    .venv/bin/python -m tests.arm64.gateway_table --out out/gateway-arm64 [--subset] --write docs/arm64-gateway.md

tests/arm64/gateway leaves the guest's figures in OUT/figures (one per line: a key, then the
figure, as tests/gateway/table.py reads them) and the distance comparison in OUT/compare
(``NAME AMD64 ARM64`` per scenario, then ``total_s SECONDS`` and ``image cached|built``). This prints the table, or with
``--write`` replaces the block ``arm64-gateway`` (the whole suite) or, with ``--subset``,
``arm64-gateway-subset`` (tests/run-all's step) between its markers (tests/doc_table.py). A key
missing from the figures is an error, and the file is then left as it was.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests import doc_table  # noqa: E402
from tests.gateway import table as gw  # noqa: E402

#: the amd64 table's rows but its one plant row (the scenarios have rows of their own here)
FULL_ROWS = tuple(r for r in gw.ROWS if "plant_wet_cobblestone" not in r[1])
SUBSET_KEYS = ("install_to_running_s", "exec_to_ready_s", "boot_to_ready_s", "exec_to_ready_boot_s")
SUBSET_ROWS = tuple(r for r in gw.ROWS if set(r[1]) & set(SUBSET_KEYS))


def compare(text: str) -> tuple[list[tuple[str, str, str]], str]:
    """([(scenario, amd64, arm64)], the run's total) from OUT/compare."""
    rows, total, image = [], "?", "?"
    for line in text.splitlines():
        w = line.split()
        if len(w) == 2 and w[0] == "total_s":
            total = w[1]
        elif len(w) == 2 and w[0] == "image":
            image = w[1]
        elif len(w) == 3:
            rows.append((w[0], w[1], w[2]))
    return rows, f"{total} s on the host (the image {image})"


_CHECK = re.compile(r"^\[\s*[0-9.]+\] (ok|FAIL) ([^:\s]+):", re.M)


def checks(log: str) -> tuple[list[str], list[str]]:
    """(passed, failed) check names from the guest's OUT/log, in their order."""
    passed, failed = [], []
    for verdict, name in _CHECK.findall(log):
        (passed if verdict == "ok" else failed).append(name)
    return passed, failed


def render(out: Path, subset: bool) -> str:
    fig = gw.parse((out / "figures").read_text())
    passed, failed = checks((out / "log").read_text())
    if not passed:
        raise KeyError(f"no check in {out / 'log'}")
    dists, total = compare((out / "compare").read_text())
    if not dists:
        raise KeyError(f"no scenario in {out / 'compare'}")
    rows = SUBSET_ROWS if subset else FULL_ROWS
    missing = [k for _, keys in rows for k in keys if k not in fig]
    if missing:
        raise KeyError(f"not in the figures: {', '.join(missing)}")
    what = ("`tests/arm64/gateway --subset` (tests/run-all's step: install, READY, one scenario, reboot)"
            if subset else "`tests/arm64/gateway` (the whole arm64 suite)")
    verdict = (f"{len(passed)} checks passed, {len(failed)} failed"
               + (f" (**{', '.join(failed)}**)" if failed else "") + ": " + ", ".join(f"`{c}`" for c in passed))
    lines = [f"{what}: {total}; guest figures on the guest's virtual clock.", "", verdict, "",
             "| what (arm64 guest, qemu-system-aarch64 -M virt -cpu cortex-a53) | figure |", "|---|---|"]
    for label, keys in rows:
        lines.append(f"| {label} | {' / '.join(gw.cell(k, fig[k]) for k in keys)} |")
    lines += ["", "| scenario, lockstep, `tests/e2e/absd-test.toml` | amd64 build, pipe (m) "
              "| arm64 package, guest on vcan0 (m) | equal |", "|---|---|---|---|"]
    for name, a, b in dists:
        wall = fig.get(f"plant_wall_{name}_s", fig.get("plant_wall_s", "?"))
        wall = wall.split(" (")[0]
        lines.append(f"| {name} (guest: {wall}) | {a} | {b} | {'yes' if a == b else '**no**'} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, required=True, help="out/gateway-arm64 of a tests/arm64/gateway run")
    ap.add_argument("--subset", action="store_true", help="the run was --subset: its own block")
    ap.add_argument("--write", type=Path, help="the Markdown file whose block to rewrite")
    a = ap.parse_args(argv)
    name = "arm64-gateway-subset" if a.subset else "arm64-gateway"
    cmd = (f"`.venv/bin/python -m tests.arm64.gateway_table --out out/gateway-arm64"
           f"{' --subset' if a.subset else ''} --write docs/arm64-gateway.md` from the tests/arm64/gateway run")
    return doc_table.run("tests.arm64.gateway_table", a.write, name, cmd, lambda: render(a.out, a.subset))


if __name__ == "__main__":
    sys.exit(main())
