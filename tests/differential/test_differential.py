"""Differential test: absd decode vs cantools on random payloads.

For dbc/abs.dbc (cantools strict mode) and every DBC of the opendbc package
that cantools loads (strict mode first, strict=False as fallback; the mode is
reported), random payloads (fixed seed) are generated for every
non-multiplexed and plainly multiplexed message, written as one candump -L
log per DBC, decoded by `absd decode --format json` and by cantools
(decode_choices=False, scaling=True), and compared (see compare.py).

Messages with overlapping signals (cantools' whole-message unpacking
refuses them) are compared against cantools decoding one signal at a time.
Excluded, and counted, are only messages the comparison cannot express:
extended multiplexing (cantools nested/multiple multiplexors), standard ids
over 0x7FF (no candump spelling; absd flags them), CAN FD lengths that FD
cannot carry, identifiers defined twice in one file, and frames cantools
itself fails to decode.

Run: .venv/bin/python -m pytest tests/differential -s
"""

from __future__ import annotations

import importlib.resources
import random
import sys
import time
from collections import Counter
from pathlib import Path

import cantools
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from compare import REPO, compare_log, find_absd  # noqa: E402

SEED = 20261215
FRAMES_PER_MESSAGE = 4  # plain messages: 3 random payloads + all ones
FRAMES_PER_MUX_VALUE = 2
FD_LENGTHS = {0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64}


def opendbc_files() -> list[Path]:
    root = importlib.resources.files("opendbc") / "dbc"
    return sorted(Path(str(p)) for p in root.iterdir() if str(p).endswith(".dbc"))


def set_raw(data: bytearray, sig, raw: int) -> None:
    """Writes raw bits of a cantools signal, bit by bit in DBC numbering
    (independent of absd's window arithmetic)."""
    if sig.byte_order == "little_endian":
        for k in range(sig.length):
            pos = sig.start + k
            bit = (raw >> k) & 1
            data[pos // 8] = (data[pos // 8] & ~(1 << (pos % 8))) | (bit << (pos % 8))
    else:
        pos = sig.start  # MSB, then towards bit 0, then bit 7 of the next byte
        for k in range(sig.length):
            bit = (raw >> (sig.length - 1 - k)) & 1
            data[pos // 8] = (data[pos // 8] & ~(1 << (pos % 8))) | (bit << (pos % 8))
            pos = pos + 15 if pos % 8 == 0 else pos - 1


def plain_mux(msg):
    """(multiplexer signal, {value: [names]}) for plain multiplexing, None for
    non-multiplexed messages, 'extended' for anything else."""
    muxes = [n for n in msg.signal_tree if isinstance(n, dict)]
    if not muxes:
        return None
    if len(muxes) > 1 or len(muxes[0]) != 1:
        return "extended"
    (name, groups), = muxes[0].items()
    if any(isinstance(x, dict) for g in groups.values() for x in g):
        return "extended"
    return msg.get_signal_by_name(name), groups


def tree_names(tree) -> set[str]:
    """All signal names in a cantools signal tree."""
    out = set()
    for node in tree:
        if isinstance(node, dict):
            for name, groups in node.items():
                out.add(name)
                for g in groups.values():
                    out |= tree_names(g)
        else:
            out.add(node)
    return out


def frame_text(i: int, msg, data: bytes) -> str:
    ident = f"{msg.frame_id:08X}" if msg.is_extended_frame else f"{msg.frame_id:03X}"
    sep = "##0" if len(data) > 8 else "#"
    return f"({i:010d}.000000) vcan0 {ident}{sep}{data.hex().upper()}"


def build_log(db, rng: random.Random, skipped: Counter) -> tuple[str, int]:
    ids = Counter((m.frame_id, m.is_extended_frame) for m in db.messages)
    lines = []
    covered = 0
    for msg in db.messages:
        if ids[(msg.frame_id, msg.is_extended_frame)] > 1:
            skipped["id defined twice"] += 1
            continue
        if not msg.is_extended_frame and msg.frame_id > 0x7FF:
            skipped["standard id over 0x7FF"] += 1
            continue
        if msg.length > 8 and msg.length not in FD_LENGTHS:
            skipped["length not a CAN FD length"] += 1
            continue
        if tree_names(msg.signal_tree) != {sig.name for sig in msg.signals}:
            # cantools bug: a switch written as a lone `m` (vw_pq.dbc Motor_2)
            # is not taken as a multiplexor, and the mN signals are dropped
            # from the decoding tree, so cantools never decodes them; absd
            # takes the switch from SG_MUL_VAL_ and does.
            skipped["cantools drops signals from its decoding tree"] += 1
            continue
        mux = plain_mux(msg)
        if mux == "extended":
            skipped["extended multiplexing"] += 1
            continue
        payloads = []
        if mux is None:
            payloads = [bytes(rng.getrandbits(8) for _ in range(msg.length)) for _ in range(FRAMES_PER_MESSAGE - 1)]
            payloads.append(b"\xff" * msg.length)
        else:
            sig, groups = mux
            for value in sorted(groups):
                # cantools selects by the scaled value, absd by the raw value
                # (DBC semantics); they agree when the switch is unscaled,
                # which holds for every switch in these files (checked below).
                assert sig.scale == 1 and sig.offset == 0, f"{msg.name}.{sig.name} is scaled"
                for k in range(FRAMES_PER_MUX_VALUE):
                    data = bytearray(rng.getrandbits(8) for _ in range(msg.length)) if k else bytearray(b"\xff" * msg.length)
                    set_raw(data, sig, value)
                    payloads.append(bytes(data))
        covered += 1
        for p in payloads:
            lines.append(frame_text(len(lines), msg, p))
    return "\n".join(lines) + "\n", covered


def load(path: Path, allow_lenient: bool):
    try:
        return cantools.database.load_file(str(path), strict=True), "strict"
    except Exception:
        if not allow_lenient:
            raise
    try:
        return cantools.database.load_file(str(path), strict=False), "strict=False"
    except Exception:
        return None, "cantools cannot load"


def test_differential():
    started = time.monotonic()
    absd = find_absd()
    rng = random.Random(SEED)
    files = [(REPO / "dbc/abs.dbc", False)] + [(p, True) for p in opendbc_files()]
    assert len(files) > 40, "opendbc DBC files not found"
    modes = Counter()
    skipped = Counter()
    totals = Counter()
    disagreements = []
    cantools_errors = Counter()
    for path, lenient in files:
        db, mode = load(path, lenient)
        modes[mode] += 1
        if db is None:
            print(f"  not loaded by cantools: {path.name}")
            continue
        log, covered = build_log(db, rng, skipped)
        rep = compare_log(db, path, log, absd)
        totals["messages"] += covered
        totals["frames"] += rep.compared
        totals["cantools decode failures"] += rep.cantools_failed
        totals["per signal"] += rep.per_signal
        cantools_errors.update(rep.cantools_errors)
        disagreements += [f"{path.name}: {d}" for d in rep.disagreements]
    elapsed = time.monotonic() - started
    loaded = modes["strict"] + modes["strict=False"]
    print(
        f"\ndifferential: {loaded} DBCs loaded ({modes['strict']} strict, {modes['strict=False']} strict=False, "
        f"{modes['cantools cannot load']} not loadable by cantools), {totals['messages']} messages covered, "
        f"{totals['frames']} frames compared ({totals['per signal']} of them, with overlapping signals, "
        f"against cantools decoding signal by signal), {len(disagreements)} disagreements, "
        f"{totals['cantools decode failures']} frames cantools could not decode (skipped), {elapsed:.1f} s"
    )
    print(f"messages excluded: {dict(skipped)}")
    print(f"cantools decode errors (frames skipped): {dict(cantools_errors.most_common(8))}")
    for d in disagreements[:30]:
        print("  " + d)
    assert not disagreements
    assert totals["frames"] >= 10_000
