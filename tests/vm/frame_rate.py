"""Frame rate of one CAN identifier in a `candump -L` capture: frames per second per whole
second of the capture, mean period, gaps. Used by tests/vm/timer-check to verify that `absd run`
in timer mode sends one BRAKE_PRESSURE_CMD per period (inside the VM, where the period is the
only figure that matters: absolute jitter there says nothing about real hardware).

usage: python frame_rate.py CAPTURE [ID_HEX] [--period-ms P] [--max-gap-ms G]
Exit status 1 when the capture does not average one frame per period (within 5 %) or a gap
exceeds G ms (default 50, the issue's liveness bound); 0 otherwise.
"""

import argparse
import re
import statistics
import sys

LINE = re.compile(r"^\((\d+\.\d+)\)\s+(\S+)\s+([0-9A-Fa-f]+)#")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("capture")
    ap.add_argument("id", nargs="?", default="100")
    ap.add_argument("--period-ms", type=float, default=1.0)
    ap.add_argument("--max-gap-ms", type=float, default=50.0)
    a = ap.parse_args()
    want = int(a.id, 16)
    ts = []
    with open(a.capture) as f:
        for line in f:
            m = LINE.match(line)
            if m and int(m.group(3), 16) == want:
                ts.append(float(m.group(1)))
    if len(ts) < 2:
        print(f"frame_rate: {len(ts)} frames with id 0x{want:X} in {a.capture}: no rate")
        return 1
    span = ts[-1] - ts[0]
    gaps = [b - a_ for a_, b in zip(ts, ts[1:])]
    per_second = {}
    for t in ts:
        per_second[int(t - ts[0])] = per_second.get(int(t - ts[0]), 0) + 1
    whole = [per_second.get(s, 0) for s in range(int(span))]  # drop the partial last second
    expected = 1000.0 / a.period_ms
    rate = (len(ts) - 1) / span
    print(f"frame_rate: id 0x{want:X}: {len(ts)} frames over {span:.3f} s = {rate:.1f} frames/s "
          f"(one per {a.period_ms:g} ms period = {expected:.0f}/s)")
    if whole:
        print(f"frame_rate: frames in each whole second: {whole}")
    print(f"frame_rate: period mean {statistics.fmean(gaps) * 1e3:.3f} ms, median "
          f"{statistics.median(gaps) * 1e3:.3f} ms, max gap {max(gaps) * 1e3:.1f} ms, gaps over "
          f"{2 * a.period_ms:g} ms: {sum(g > 2 * a.period_ms / 1e3 for g in gaps)}")
    ok = abs(rate - expected) <= 0.05 * expected and max(gaps) * 1e3 <= a.max_gap_ms
    print(f"frame_rate: {'PASS' if ok else 'FAIL'} (rate within 5 % of {expected:.0f}/s, "
          f"no gap over {a.max_gap_ms:g} ms)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
