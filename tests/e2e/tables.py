"""The hostile-bus table of docs/results.md, written from an end-to-end run's figures.

    .venv/bin/python -m tests.e2e.tables --summary out/e2e/summary.json --write docs/results.md

Reads the summary.json the e2e suite writes at its end (tests/e2e/conftest.py; the hostile_*
entries come from tests/e2e/test_hostile.py) and prints the table, or with ``--write`` replaces
the block between ``<!-- table:hostile ...-->`` and ``<!-- /table:hostile -->`` in that file
(tests/doc_table.py). Regenerate it from a run in which test_hostile.py passed: a test stores its
figures before it asserts, so a failed run's summary has figures too. An entry missing from the
summary (e.g. the flood skipped without cangen) is an error; the file is then left as it was.
tests/run-all calls this after the end-to-end suite.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests import doc_table  # noqa: E402

NAME = "hostile"
CMD = "`.venv/bin/python -m tests.e2e.tables --summary out/e2e/summary.json --write docs/results.md` from the e2e run"
HEADER = ("| attack (from 1.0 s) | commands above the true master-cylinder pressure | wheels released on forged "
          "data | integrity fault in ABS_STATUS after | brake system in conventional braking after (plant: "
          "20 ms without commands) | commands after the attack began | stop | no ABS |")
ENTRIES = ("hostile_none", "hostile_flood", "hostile_lone_spoofer", "hostile_second_sender",
           "hostile_secoc_lone_spoofer", "hostile_secoc_spoof_replay")


def _s(x, none: str = "–") -> str:
    """A time in seconds, or the dash (with its reason) where the run never got there."""
    return none if x is None else f"{x:.3f} s"


def _m(x, fmt: str = "%.2f") -> str:
    return "–" if x is None else (fmt % x) + " m"


def _attack(label: str, f: dict, integrity_none: str = "–", fallback_none: str = "–",
            commands: str | None = None) -> list[str]:
    return [label, str(f["commands_above_mc"]), str(f["released_on_forged_data"]),
            _s(f["integrity_flag_after_s"], integrity_none), _s(f["plant_fallback_after_s"], fallback_none),
            commands if commands is not None else str(f["commands_after_attack"]),
            _m(f["stop_distance_m"]), _m(f["no_abs_stop_distance_m"])]


def rows(s: dict) -> list[list[str]]:
    """The table's rows from the summary's hostile_* entries (KeyError names a missing one)."""
    missing = [e for e in ENTRIES if e not in s]
    if missing:
        raise KeyError(f"not in the summary: {', '.join(missing)}")
    ref, fl, rp = s["hostile_none"], s["hostile_flood"], s["hostile_secoc_spoof_replay"]
    sl = s["hostile_secoc_lone_spoofer"]
    return [
        ["none (reference)", "–", "–", "–", "–", "–", _m(ref["stop_distance_m"]), _m(ref["no_abs_stop_distance_m"])],
        _attack(f"flood: random payloads on 0x0A0, 0x0B0, 0x0C0 at {fl['flood_frames_per_s']:.0f} frames/s "
                f"({fl['flood_frames']:,} frames), beside the real sender", fl),
        _attack("lone spoofer: the real WHEEL_SPEEDS sender silenced, a forged locked FL", s["hostile_lone_spoofer"],
                fallback_none="– (absd keeps commanding the driver's pressure)"),
        _attack("second sender interleaved with the real WHEEL_SPEEDS one", s["hostile_second_sender"]),
        _attack("SecOC on: keyless lone spoofer", sl, integrity_none="– (authentication failures only)",
                commands=f"{sl['commands_after_attack']}, all idle steps at the driver's pressure "
                         "(one per second of wall time)"),
        [f"SecOC on: {rp['replayed']} replayed authentic frames (of {rp['recorded']} recorded) and a spoofer "
         "interleaved", str(rp["commands_above_mc"]), str(rp["released_on_forged_data"]),
         _s(rp["integrity_flag_after_s"]), _s(rp["plant_fallback_after_s"]),
         f"{rp['commands']} in the whole stop (reference {rp['reference_commands']})",
         f"{_m(rp['stop_distance_m'], '%.3f')} (reference {_m(rp['reference_stop_distance_m'], '%.3f')})", "–"],
    ]


def table(s: dict, source: str) -> str:
    out = [HEADER, "|" + "---|" * 8] + ["| " + " | ".join(r) + " |" for r in rows(s)]
    return "\n".join(out) + f"\n\nEvery row is from one end-to-end run: {source}."


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.e2e.tables", description=__doc__.split("\n")[0])
    ap.add_argument("--summary", type=Path, default=ROOT / "out" / "e2e" / "summary.json")
    ap.add_argument("--write", type=Path, help="replace the hostile table's block in this Markdown file")
    a = ap.parse_args(argv)

    def render() -> str:
        when = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime(a.summary.stat().st_mtime))
        return table(json.loads(a.summary.read_text()), f"`{a.summary.name}` of {when}")

    return doc_table.run(f"tests.e2e.tables: {a.summary}", a.write, NAME, CMD, render)

if __name__ == "__main__":
    sys.exit(main())
