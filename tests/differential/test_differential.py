"""Differential test: absd decode vs cantools on random payloads.

The corpus (corpus.py) is dbc/abs.dbc (cantools strict mode), every DBC of the opendbc package,
every DBC opendbc generates, and cantools' own test DBCs (strict mode first, strict=False as
fallback; the mode is reported). For every message random payloads (fixed seed) are generated,
written as one candump -L log per DBC, decoded by `absd decode --format json` and by cantools
(decode_choices=False, scaling=True), and compared (see compare.py). What is covered:

* long names: cantools reports SystemMessageLongSymbol / SystemSignalLongSymbol names, absd
  must report the same;
* multiplexing, plain and extended (SG_MUL_VAL_ ranges, nested switches, several independent
  switches): every payload walks cantools' decoding tree, setting each switch to one of the
  values that selects signals (all of them in turn, up to 16 per switch, random beyond);
* lengths: messages whose DBC length is not a CAN FD length travel padded to the next one
  (10 bytes in 12), classic messages shorter than 8 bytes once more padded to 8 (cantools
  decodes both); one frame per message is shorter than the DBC length, which cantools refuses
  and absd must refuse too.

Messages with overlapping signals (cantools' whole-message unpacking refuses them) are compared
against cantools decoding one signal at a time. Excluded, and counted, are only messages the
comparison cannot express: standard ids over 0x7FF (no candump spelling; absd flags them),
lengths over 64 bytes, identifiers defined twice in one file, multiplexors with a scale or offset
(cantools selects by the scaled value, the DBC format and absd by the raw one), messages whose
signals cantools leaves out of its own decoding tree, and frames cantools itself fails to decode.

Run: .venv/bin/python -m pytest tests/differential -s
"""

from __future__ import annotations

import random
import sys
import time
from collections import Counter
from pathlib import Path

import cantools

sys.path.insert(0, str(Path(__file__).resolve().parent))
from compare import compare_log, find_absd  # noqa: E402
from corpus import corpus  # noqa: E402

SEED = 20261215
FRAMES_PER_MESSAGE = 10  # plain messages: 9 random payloads + all ones
FRAMES_PER_MUX_VALUE = 3
MAX_VALUES_IN_TURN = 16
FD_LENGTHS = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64]


def fd_padded(n: int) -> int:
    return next(x for x in FD_LENGTHS if x >= n)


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


def switches(tree) -> list[tuple[str, int]]:
    """(switch name, number of values that select something) for every switch in the tree."""
    out = []
    for node in tree:
        if isinstance(node, dict):
            for name, groups in node.items():
                out.append((name, len(groups)))
                for g in groups.values():
                    out += switches(g)
    return out


def walk(msg, tree, data: bytearray, i: int, rng: random.Random) -> None:
    """Sets every switch met on the way down to a value that selects something."""
    for node in tree:
        if isinstance(node, dict):
            for name, groups in node.items():
                keys = sorted(groups)
                key = keys[i % len(keys)] if len(keys) <= MAX_VALUES_IN_TURN else rng.choice(keys)
                set_raw(data, msg.get_signal_by_name(name), key)
                walk(msg, groups[key], data, i, rng)


def frame_text(i: int, msg, data: bytes) -> str:
    ident = f"{msg.frame_id:08X}" if msg.is_extended_frame else f"{msg.frame_id:03X}"
    sep = "##0" if len(data) > 8 else "#"
    return f"({i:010d}.000000) vcan0 {ident}{sep}{data.hex().upper()}"


def build_log(db, rng: random.Random, skipped: Counter, kinds: Counter) -> tuple[str, int]:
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
        if msg.length > 64:
            skipped["length over 64 bytes"] += 1
            continue
        if tree_names(msg.signal_tree) != {sig.name for sig in msg.signals}:
            # cantools bug: a switch written as a lone `m` (vw_pq.dbc Motor_2) is not taken as
            # a multiplexor, and the signals it selects are dropped from the decoding tree, so
            # cantools never decodes them; absd takes the switch from SG_MUL_VAL_ and does.
            skipped["cantools drops signals from its decoding tree"] += 1
            continue
        sw = switches(msg.signal_tree)
        if any(msg.get_signal_by_name(n).scale != 1 or msg.get_signal_by_name(n).offset != 0 for n, _ in sw):
            skipped["scaled multiplexor"] += 1
            continue
        if not sw:
            count = FRAMES_PER_MESSAGE
        else:
            count = FRAMES_PER_MUX_VALUE * min(max(k for _, k in sw), MAX_VALUES_IN_TURN)
            kinds["multiplexed messages"] += 1
            if len(sw) > 1:
                kinds["extended multiplexing (several switches)"] += 1
        payloads = []
        for i in range(count):
            last = i == count - 1
            data = bytearray(b"\xff" * msg.length) if last else bytearray(rng.getrandbits(8) for _ in range(msg.length))
            walk(msg, msg.signal_tree, data, i, rng)
            payloads.append(bytes(data))
        if msg.length > 8 and fd_padded(msg.length) != msg.length:
            # Only the padded length exists on the bus.
            pad = fd_padded(msg.length) - msg.length
            payloads = [p + bytes(rng.getrandbits(8) for _ in range(pad)) for p in payloads]
            kinds["frames padded to a CAN FD length"] += len(payloads)
        elif msg.length < 8:
            payloads.append(payloads[0] + bytes(rng.getrandbits(8) for _ in range(8 - msg.length)))
            kinds["classic frames padded to 8 bytes"] += 1
        if msg.length > 0:
            short = msg.length - 1 if msg.length <= 8 else max(x for x in FD_LENGTHS if x < msg.length)
            payloads.append(payloads[0][:short])
            kinds["frames shorter than the DBC length"] += 1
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


def long_names(db) -> int:
    """Messages, signals and nodes whose long name differs from the short one."""
    n = 0
    for m in db.messages:
        attrs = m.dbc.attributes if m.dbc else {}
        n += "SystemMessageLongSymbol" in attrs
        for s in m.signals:
            n += bool(s.dbc and "SystemSignalLongSymbol" in s.dbc.attributes)
    return n


def test_differential():
    started = time.monotonic()
    absd = find_absd()
    rng = random.Random(SEED)
    files = corpus()
    origins = Counter(o for _, o in files)
    assert origins["opendbc"] > 40, "opendbc DBC files not found"
    assert origins["cantools-tests"] > 40, "cantools test DBCs not found"
    modes = Counter()
    skipped = Counter()
    kinds = Counter()
    totals = Counter()
    disagreements = []
    cantools_errors = Counter()
    not_loaded = []
    for path, origin in files:
        db, mode = load(path, origin != "abs")
        modes[mode] += 1
        if db is None:
            not_loaded.append(f"{origin}/{path.name}")
            continue
        kinds["long names (messages + signals)"] += long_names(db)
        log, covered = build_log(db, rng, skipped, kinds)
        rep = compare_log(db, path, log, absd)
        totals["messages"] += covered
        totals["frames"] += rep.compared
        totals["short refused"] += rep.short_refused
        totals["cantools decode failures"] += rep.cantools_failed
        totals["per signal"] += rep.per_signal
        cantools_errors.update(rep.cantools_errors)
        disagreements += [f"{origin}/{path.name}: {d}" for d in rep.disagreements]
    elapsed = time.monotonic() - started
    loaded = modes["strict"] + modes["strict=False"]
    print(
        f"\ndifferential: {len(files)} DBCs ({dict(origins)}), {loaded} loaded by cantools ({modes['strict']} strict, "
        f"{modes['strict=False']} strict=False, {modes['cantools cannot load']} not loadable), "
        f"{totals['messages']} messages covered, {totals['frames']} frames compared ({totals['per signal']} of them, "
        f"with overlapping signals, against cantools decoding signal by signal), {totals['short refused']} short "
        f"frames refused by both, {len(disagreements)} disagreements, {totals['cantools decode failures']} frames "
        f"cantools could not decode (skipped), {elapsed:.1f} s"
    )
    print(f"covered: {dict(kinds)}")
    print(f"messages excluded: {dict(skipped)}")
    print(f"cantools decode errors (frames skipped): {dict(cantools_errors.most_common(8))}")
    print(f"not loadable by cantools: {not_loaded}")
    for d in disagreements[:30]:
        print("  " + d)
    assert not disagreements
    assert totals["frames"] >= 30_000
    assert kinds["extended multiplexing (several switches)"] > 0
    assert kinds["frames padded to a CAN FD length"] > 0
    assert kinds["long names (messages + signals)"] > 0
