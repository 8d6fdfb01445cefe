"""Compare two matrix runs cell by cell (e.g. the pipe path against vcan0).

    .venv/bin/python -m tests.matrix.diff PIPE.json VCAN.json [--tol 0.005]

Prints, for every cell in both files, absd's stopping distance in each and the relative
difference, and exits 1 if any differs by more than --tol (the issue asks for 0.5 %).
"""

from __future__ import annotations

import argparse
import json
import sys


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.matrix.diff", description=__doc__.split("\n")[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--tol", type=float, default=0.005)
    a = ap.parse_args(argv)
    ja, jb = (json.load(open(p)) for p in (a.a, a.b))
    cb = {c["cell"]: c for c in jb["cells"]}
    worst = 0.0
    print(f"| cell | {ja['transport']} m | {jb['transport']} m | difference |")
    print("|---|---|---|---|")
    n = 0
    for c in ja["cells"]:
        o = cb.get(c["cell"])
        if o is None or "A" not in c or "A" not in o:
            continue
        da, db = c["A"]["distance_m"], o["A"]["distance_m"]
        rel = db / da - 1.0
        worst = max(worst, abs(rel))
        n += 1
        print(f"| {c['cell']} | {da:.3f} | {db:.3f} | {100 * rel:+.3f} % |")
    print(f"\n{n} cells, largest difference {100 * worst:.3f} % (tolerance {100 * a.tol:.1f} %)")
    return 0 if n and worst <= a.tol else 1


if __name__ == "__main__":
    sys.exit(main())
