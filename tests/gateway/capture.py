"""Reads `absd decode --format json` lines (a candump -L capture of vcan0) from stdin and
prints figures about the BRAKE_PRESSURE_CMD and ABS_STATUS frames as `name value` lines:
commands, commands with an ABS flag, the last N commands' pressures and flags, status frames
with FLT_SHUTDOWN set; with ``--since EPOCH --driver BAR`` also whether absd *controls* after
EPOCH (a UNIX time, the clock of candump -L): the first command that flags a wheel and brakes it
below the driver's BAR, seconds after EPOCH (`first_controlling_s`, -1 if none), the share of the
commands after it that control, and status pages reporting an input message compromised
(FLT_RX_INTEGRITY). Standard library only (the systemd guest runs it with Debian's python3).

    capture.py [LAST_N] [--since EPOCH --driver BAR] < decoded.jsonl"""

import argparse
import json
import sys

WHEELS = ("FL", "FR", "RL", "RR")


def controlling(p, f, driver):
    return any(fl == 1 and pi < driver - 0.5 for pi, fl in zip(p, f))


def main() -> None:
    a = argparse.ArgumentParser()
    a.add_argument("last_n", nargs="?", type=int, default=10)
    a.add_argument("--since", type=float)
    a.add_argument("--driver", type=float, default=100.0)
    args = a.parse_args()
    cmds, shutdown_status, flagged = [], 0, 0
    for line in sys.stdin:
        o = json.loads(line)
        sig = o.get("signals") or {}
        t = o.get("t") or o.get("time") or o.get("timestamp")
        if o.get("name") == "BRAKE_PRESSURE_CMD":
            cmds.append((t, [sig[f"CMD_P_{w}"] for w in WHEELS], [sig[f"CMD_ABS_{w}"] for w in WHEELS]))
        elif o.get("name") == "ABS_STATUS":
            shutdown_status += sig.get("FLT_SHUTDOWN") == 1
            if args.since is None or (t is not None and t >= args.since):
                flagged += sig.get("FLT_RX_INTEGRITY") == 1
    tail = cmds[-args.last_n:]
    before = cmds[:-args.last_n]
    print("commands", len(cmds))
    print("commands_with_abs_before_last", sum(1 for _, _, f in before if any(f)))
    print("last_pressures", ",".join(sorted({f"{p:.1f}" for _, c, _ in tail for p in c})))
    print("last_flags", sum(sum(f) for _, _, f in tail))
    print("status_shutdown", shutdown_status)
    if args.since is not None:
        after = [c for c in cmds if c[0] is not None and c[0] >= args.since]
        first = next((i for i, (_, p, f) in enumerate(after) if controlling(p, f, args.driver)), None)
        print("commands_since", len(after))
        print("first_controlling_s", -1 if first is None else round(after[first][0] - args.since, 4))
        rest = after[first:] if first is not None else []
        share = sum(1 for _, p, f in rest if controlling(p, f, args.driver)) / max(len(rest), 1)
        print("controlling_share", round(share, 4))
        print("integrity_flagged", flagged)


if __name__ == "__main__":
    main()
