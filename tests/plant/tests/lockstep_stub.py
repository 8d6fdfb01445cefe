"""A stand-in for `absd lockstep` that speaks its line protocol (tests/plant/pipe.py), so the
plant's side of the pipe, timer-mode ticks included, is tested without depending on absd.

    python lockstep_stub.py [--silent-after N] [--withhold-every N] [--late-at N] [--late-s S]
                            lockstep --config FILE --iface NAME

It answers with tests/plant/standin.py's pass-through step (a command at the driver's pressure,
the three status pages every 10th step), stamped as absd stamps them. The config's `[loop]
trigger` (or ABSD__LOOP__TRIGGER) chooses the mode, as in absd: "frame" answers every
WHEEL_SPEEDS frame, "timer" answers every `tick <t>` on the latest inputs and ends the answer
with `tock <t>` (a tick line in frame mode is reported and skipped). Knobs: --silent-after
(no answer at all, not even a tock, after N steps), --withhold-every (every Nth step without a
command, as absd withholds one), --late-at / --late-s (step N answered only after S seconds).
At the end it writes to stderr, as absd writes its summary: the number of ticks, and how many
received frames were not stamped with the time of the tick that followed them.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests.plant.pipe import config_trigger, format_log_line, parse_log_line  # noqa: E402
from tests.plant.standin import StandIn  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--silent-after", type=int)
    ap.add_argument("--withhold-every", type=int, default=0)
    ap.add_argument("--late-at", type=int)
    ap.add_argument("--late-s", type=float, default=0.2)
    ap.add_argument("cmd", choices=("lockstep",))
    ap.add_argument("--config", required=True)
    ap.add_argument("--iface", default="vcan0")
    a = ap.parse_args()
    timer = (os.environ.get("ABSD__LOOP__TRIGGER") or config_trigger(a.config)) == "timer"
    sd = StandIn(None, silent_after=a.silent_after)
    out, err = sys.stdout.buffer, sys.stderr
    ticks = unstamped = 0
    since_tick: list[float] = []  # stamps of the frames received since the last tick
    for n, line in enumerate(sys.stdin.buffer, 1):
        words = line.split()
        if words[:1] == [b"tick"]:
            if not timer:
                print(f"line {n}: a tick line, but the config's [loop] trigger is \"frame\"; skipped", file=err)
                continue
            t = float(words[1])
            ticks += 1
            unstamped += sum(abs(s - t) > 5e-7 for s in since_tick)
            since_tick.clear()
            _answer(sd, t, a, out, tock=True)
            continue
        msg = parse_log_line(line.strip())
        if msg is None:
            continue
        since_tick.append(msg[2])
        if sd.take(msg[0], msg[1]) and not timer:
            _answer(sd, msg[2], a, out, tock=False)
    print(f"lockstep stub: {ticks} ticks, {unstamped} frames not stamped with their tick's time", file=err)
    return 0


def _answer(sd: StandIn, t: float, a, out, tock: bool) -> None:
    frames = sd.answer()
    if a.silent_after is not None and sd.steps > a.silent_after:
        return  # silent: not even a tock
    if a.withhold_every and sd.steps % a.withhold_every == 0:
        frames = [f for f in frames if f[0] != 0x100]
    if sd.steps == a.late_at:
        time.sleep(a.late_s)
    text = b"".join(format_log_line(t, a.iface, fid, d) for fid, d in frames)
    out.write(text + (b"tock %.6f\n" % t if tock else b""))
    out.flush()


if __name__ == "__main__":
    sys.exit(main())
