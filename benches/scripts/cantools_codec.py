"""cantools timing for benches/codec.rs: the same work absd's benchmark does.

Usage: cantools_codec.py DBC FRAMES_FILE
FRAMES_FILE holds one WHEEL_SPEEDS payload per line (hex) and, after a line
`encode`, one line per command frame: "p_fl p_fr p_rl p_rr flags counter".
Prints JSON: ns per frame for decoding WHEEL_SPEEDS (all signals,
decode_choices=False, scaling=True) and for encoding BRAKE_PRESSURE_CMD
(four pressures, four flags, counter; the CRC field is passed as a
precomputed constant, so cantools is not charged for a Python CRC: the
ratio is a lower bound). Best of 30 passes (the minimum filters out preemption
on a shared machine, as the Rust side does).
"""

import json
import sys
import time

import cantools


def best_ns_per_item(fn, items, reps=30):
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter_ns()
        for it in items:
            fn(it)
        best = min(best, (time.perf_counter_ns() - t0) / len(items))
    return best


def main():
    dbc, frames_file = sys.argv[1], sys.argv[2]
    db = cantools.database.load_file(dbc)
    ws = db.get_message_by_name("WHEEL_SPEEDS")
    cmd = db.get_message_by_name("BRAKE_PRESSURE_CMD")
    decode_frames, encode_args = [], []
    target = decode_frames
    with open(frames_file) as f:
        for line in f:
            line = line.strip()
            if line == "encode":
                target = encode_args
            elif line:
                target.append(line)
    decode_frames = [bytes.fromhex(x) for x in decode_frames]
    commands = []
    for line in encode_args:
        p = line.split()
        fl, fr, rl, rr = (float(x) for x in p[:4])
        flags, counter = int(p[4]), int(p[5])
        commands.append({
            "CMD_P_FL": fl, "CMD_P_FR": fr, "CMD_P_RL": rl, "CMD_P_RR": rr,
            "CMD_ABS_FL": flags & 1, "CMD_ABS_FR": flags >> 1 & 1,
            "CMD_ABS_RL": flags >> 2 & 1, "CMD_ABS_RR": flags >> 3 & 1,
            "CMD_ALIVE": counter, "CMD_CRC": 0,
        })
    sink = []
    dec = best_ns_per_item(lambda d: sink.append(ws.decode(d, decode_choices=False, scaling=True)), decode_frames)
    sink.clear()
    enc = best_ns_per_item(lambda c: sink.append(cmd.encode(c, scaling=True)), commands)
    print(json.dumps({
        "cantools": cantools.__version__,
        "decode_ns_per_frame": dec,
        "encode_ns_per_frame": enc,
        "frames": len(decode_frames),
    }))


if __name__ == "__main__":
    main()
