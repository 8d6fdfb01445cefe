"""Reads `absd decode --format json` lines (a candump -L capture of vcan0) from stdin and
prints figures about the BRAKE_PRESSURE_CMD and ABS_STATUS frames as `name value` lines:
commands, commands with an ABS flag, the last N commands' pressures and flags, status frames
with FLT_SHUTDOWN set. Standard library only (the systemd guest runs it with Debian's python3)."""

import json
import sys


def main() -> None:
    last_n = int(sys.argv[1]) if len(sys.argv) > 1 else 10
    cmds, shutdown_status = [], 0
    for line in sys.stdin:
        o = json.loads(line)
        sig = o.get("signals") or {}
        if o.get("name") == "BRAKE_PRESSURE_CMD":
            cmds.append(([sig[f"CMD_P_{w}"] for w in ("FL", "FR", "RL", "RR")],
                         [sig[f"CMD_ABS_{w}"] for w in ("FL", "FR", "RL", "RR")]))
        elif o.get("name") == "ABS_STATUS" and sig.get("FLT_SHUTDOWN") == 1:
            shutdown_status += 1
    tail = cmds[-last_n:]
    before = cmds[:-last_n]
    print("commands", len(cmds))
    print("commands_with_abs_before_last", sum(1 for _, f in before if any(f)))
    print("last_pressures", ",".join(sorted({f"{p:.1f}" for c, _ in tail for p in c})))
    print("last_flags", sum(sum(f) for _, f in tail))
    print("status_shutdown", shutdown_status)


if __name__ == "__main__":
    main()
