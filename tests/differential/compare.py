"""Comparison helpers: absd decode vs cantools on the same candump -L log.

Importable by other test suites (the e2e suite checks its captures with
`compare_log`). cantools decodes with decode_choices=False, scaling=True, so
both sides give numbers. Rules:

* both must decode the same frames to the same message with the same set of
  signal names;
* integers (Python int on both sides) must be equal exactly;
* everything else is compared as floats to 1e-9 relative, 1e-12 absolute
  near zero;
* absd writes a non-finite float signal as JSON null; cantools gives nan/inf:
  null matches any non-finite value;
* a message absd cannot decode (a signal over 64 bits, ...) comes back as an
  object with `data` and `not_decoded` instead of `signals`: a disagreement,
  unless the caller names it in `not_decoded`, and then every one of its
  frames must come back so, with its raw data.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

REL_TOL = 1e-9
ABS_TOL = 1e-12

REPO = Path(__file__).resolve().parents[2]


def find_absd() -> Path:
    """The absd binary: $ABSD_BIN, else target/release/absd, else target/debug/absd."""
    env = os.environ.get("ABSD_BIN")
    if env:
        return Path(env)
    for p in (REPO / "target/release/absd", REPO / "target/debug/absd"):
        if p.exists():
            return p
    raise FileNotFoundError("absd binary not found: build it or set ABSD_BIN")


def values_equal(expected, got) -> bool:
    """cantools value vs absd JSON value under the rules in the module doc."""
    if got is None:
        return isinstance(expected, float) and not math.isfinite(expected)
    if isinstance(expected, bool) or isinstance(got, bool):
        return False
    if isinstance(expected, int) and isinstance(got, int):
        return expected == got
    e, g = float(expected), float(got)
    if not math.isfinite(e) or not math.isfinite(g):
        return False
    return math.isclose(e, g, rel_tol=REL_TOL, abs_tol=ABS_TOL)


def compare_signals(expected: dict, got: dict) -> list[str]:
    """Differences between a cantools signal dict and an absd one."""
    out = []
    if set(expected) != set(got):
        missing = sorted(set(expected) - set(got))
        extra = sorted(set(got) - set(expected))
        out.append(f"signal sets differ: absd lacks {missing}, has extra {extra}")
    for name in sorted(set(expected) & set(got)):
        if not values_equal(expected[name], got[name]):
            out.append(f"{name}: cantools {expected[name]!r}, absd {got[name]!r}")
    return out


def run_absd_decode(dbc: Path | str, log_text: str, absd: Path | None = None) -> tuple[list[dict], str]:
    """Runs `absd decode --format json`; returns (objects, stderr)."""
    absd = absd or find_absd()
    p = subprocess.run(
        [str(absd), "decode", "--dbc", str(dbc), "--format", "json"],
        input=log_text.encode(),
        capture_output=True,
        check=False,
    )
    if p.returncode != 0:
        raise RuntimeError(f"absd decode failed ({p.returncode}): {p.stderr.decode(errors='replace')}")
    objs = [json.loads(line) for line in p.stdout.decode().splitlines() if line.strip()]
    return objs, p.stderr.decode(errors="replace")


def parse_log_line(line: str):
    """`(t) iface ID#DATA` / `ID##FDATA` -> (t, iface, frame_id, extended, data) or None."""
    parts = line.split()
    if len(parts) != 3 or not parts[0].startswith("("):
        return None
    t = float(parts[0].strip("()"))
    ident, _, rest = parts[2].partition("#")
    if rest.startswith("#"):
        rest = rest[2:]
    if rest.startswith("R"):
        return None
    return t, parts[1], int(ident, 16), len(ident) == 8, bytes.fromhex(rest)


def cantools_decode_per_signal(msg, data: bytes) -> dict:
    """cantools decoding one signal at a time, for messages whose signals
    overlap: cantools' whole-message unpacking (bitstruct) refuses overlapping
    fields ("unpacking failed"), but each signal alone goes through the same
    cantools bit extraction and scaling. Follows the message's signal tree
    (plain multiplexing selects by the switch's decoded value, as cantools does)."""
    from cantools.database.utils import create_encode_decode_formats, decode_data

    def one(sig):
        fmt = create_encode_decode_formats([sig], msg.length)
        return decode_data(data, msg.length, [sig], fmt, False, True, False, True)[sig.name]

    out = {}

    def walk(nodes):
        for node in nodes:
            if isinstance(node, dict):
                for switch, groups in node.items():
                    value = one(msg.get_signal_by_name(switch))
                    out[switch] = value
                    group = groups.get(int(value))
                    if group is None:
                        raise ValueError(f"multiplexer {switch}={value} selects nothing")
                    walk(group)
            else:
                out[node] = one(msg.get_signal_by_name(node))

    walk(msg.signal_tree)
    return out


@dataclass
class Report:
    """Outcome of comparing one log."""

    compared: int = 0
    short_refused: int = 0
    cantools_failed: int = 0
    per_signal: int = 0
    cantools_errors: Counter = field(default_factory=Counter)
    unknown: int = 0
    not_decoded: int = 0
    disagreements: list[str] = field(default_factory=list)


def compare_log(db, dbc_path: Path | str, log_text: str, absd: Path | None = None,
                not_decoded: frozenset = frozenset()) -> Report:
    """Decodes a `candump -L` log with cantools (`db`, loaded from `dbc_path`)
    and with absd, and compares frame by frame (absd's `t` must be unique per
    line: it is used to pair the outputs). `not_decoded`: (frame id, extended)
    of the messages absd is expected to report raw, not decoded."""
    rep = Report()
    objs, _stderr = run_absd_decode(dbc_path, log_text, absd)
    by_t = {}
    for o in objs:
        by_t.setdefault(o["t"], []).append(o)
    for line in log_text.splitlines():
        parsed = parse_log_line(line)
        if parsed is None:
            continue
        t, iface, frame_id, extended, data = parsed
        try:
            msg = db.get_message_by_frame_id(frame_id, force_extended_id=extended)
        except KeyError:
            rep.unknown += 1
            if by_t.get(t):
                rep.disagreements.append(f"t={t}: cantools knows no {frame_id:#x}, absd decoded it")
            continue
        if (frame_id, extended) in not_decoded:
            got = by_t.get(t, [])
            if (len(got) == 1 and got[0].get("not_decoded") and "signals" not in got[0]
                    and got[0]["data"] == data.hex().upper()
                    and (got[0]["id"], got[0]["extended"], got[0]["name"]) == (frame_id, extended, msg.name)):
                rep.not_decoded += 1
            else:
                rep.disagreements.append(f"t={t} {msg.name}: expected a raw frame with a reason, absd gave {got}")
            continue
        if len(data) < msg.length:
            # cantools refuses frames shorter than the DBC length (allow_truncated=False);
            # absd must refuse them too (and count them).
            if by_t.get(t):
                rep.disagreements.append(f"t={t} {msg.name}: absd decoded a {len(data)}-byte frame, the DBC says {msg.length}")
            else:
                rep.short_refused += 1
            continue
        try:
            expected = msg.decode(data, decode_choices=False, scaling=True)
        except Exception as e:  # noqa: BLE001 - any cantools failure means: not comparable
            try:
                expected = cantools_decode_per_signal(msg, data)
                rep.per_signal += 1
            except Exception:  # noqa: BLE001
                rep.cantools_failed += 1
                rep.cantools_errors[f"{type(e).__name__}: {str(e)[:60]}"] += 1
                continue
        got = by_t.get(t, [])
        if len(got) != 1:
            rep.disagreements.append(f"t={t} {msg.name}: absd gave {len(got)} decodes")
            continue
        o = got[0]
        rep.compared += 1
        if o["name"] != msg.name or o["id"] != frame_id or o["extended"] != extended:
            rep.disagreements.append(f"t={t}: cantools {msg.name}, absd {o['name']} id {o['id']}")
            continue
        if "signals" not in o:
            rep.disagreements.append(f"t={t} {msg.name}: absd did not decode it: {o.get('not_decoded')}")
            continue
        for d in compare_signals(expected, o["signals"]):
            rep.disagreements.append(f"t={t} {msg.name}: {d}")
    return rep
