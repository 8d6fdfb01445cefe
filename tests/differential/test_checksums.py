"""Differential test of the vehicle checksum and counter families against opendbc.

For every DBC that opendbc's CANParser gives a checksum family (`get_checksum_state` in
opendbc/can/dbc.py: Honda/Acura, Toyota/Lexus, VW MQB/MQB Evo/MEB, VW MLB, VW PQ, Hyundai CAN FD,
Subaru global, Chrysler, FCA Giorgio, Tesla Model 3 party, PSA, comma body), on-disk and
generated, and for every message of it with a checksum or counter signal:

* frames are packed by opendbc's own `CANPacker` (random values for every other signal; the
  packer fills in the counter, incrementing per frame, and the checksum), written as a candump
  log and checked by `absd decode --integrity`, which must accept every one of them;
* every single-bit corruption of one frame (and 16 random ones of each further frame) is sent
  right after the frame before it; the reference verdict is the family's `calc_checksum`
  (opendbc's own) over the corrupted payload against the checksum field, and absd's counter rule
  written out here (`AbsdCounterRule`: the daemon's, which `absd decode --integrity` applies).
  absd must reject exactly the frames the reference rejects. Flips the family's algorithm cannot
  see (bits no checksum covers, in messages with a counter only) are accepted by both and
  counted.

The counter rule is absd's, not opendbc CANParser's (previous frame + 1, whatever that frame's
checksum said): a frame that fails its checksum never moves absd's counter and is taken to have
used the next value. The two differ only on a frame right after a checksum failure (a packed
frame opendbc itself rejects, then a frame that repeats the last counter absd took).

absd infers the family from the DBC's file name, as opendbc does; the generated DBCs are written
under their opendbc names (corpus.py). Excluded, and counted: standard identifiers over 0x7FF
(no such frame exists; absd refuses the message) and CAN FD lengths FD cannot carry.

Run: .venv/bin/python -m pytest tests/differential/test_checksums.py -s
"""

from __future__ import annotations

import json
import random
import subprocess
import sys
import time
from collections import Counter, defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from compare import find_absd  # noqa: E402
from corpus import opendbc_files, opendbc_generated  # noqa: E402

from opendbc.can.dbc import DBC, SignalType, get_checksum_state  # noqa: E402
from opendbc.can.packer import CANPacker  # noqa: E402
from opendbc.can.parser import get_raw_value  # noqa: E402

SEED = 20261216
FRAMES = 5
RANDOM_FLIPS = 16
FD_LENGTHS = {0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64}
FAMILY = {
    SignalType.HONDA_CHECKSUM: "honda",
    SignalType.TOYOTA_CHECKSUM: "toyota",
    SignalType.BODY_CHECKSUM: "comma-body",
    SignalType.VOLKSWAGEN_MQB_MEB_CHECKSUM: "vw-mqb-meb",
    SignalType.XOR_CHECKSUM: "vw-pq",
    SignalType.SUBARU_CHECKSUM: "subaru",
    SignalType.CHRYSLER_CHECKSUM: "chrysler",
    SignalType.HKG_CAN_FD_CHECKSUM: "hyundai-canfd",
    SignalType.FCA_GIORGIO_CHECKSUM: "fca-giorgio",
    SignalType.TESLA_CHECKSUM: "tesla",
    SignalType.PSA_CHECKSUM: "psa",
    SignalType.VOLKSWAGEN_MLB_CHECKSUM: "vw-mlb",
}


def family_dbcs() -> list[tuple[str, Path]]:
    """(opendbc name, file) of every DBC with a checksum family."""
    out = [(p.stem, p) for p in opendbc_files()] + [(p.stem, p) for p in opendbc_generated()]
    return sorted((n, p) for n, p in out if get_checksum_state(n) is not None)


def line(i: int, address: int, data: bytes) -> str:
    sep = "##0" if len(data) > 8 else "#"
    return f"({i:010d}.000000) vcan0 {address:03X}{sep}{data.hex().upper()}"


def random_values(msg, rng: random.Random) -> dict[str, float]:
    vals = {}
    for s in msg.sigs.values():
        if s.type != SignalType.DEFAULT:
            continue
        raw = rng.getrandbits(s.size)
        if s.is_signed and raw >> (s.size - 1):
            raw -= 1 << s.size
        vals[s.name] = raw * s.factor + s.offset
    return vals


class AbsdCounterRule:
    """The reference verdict on one message's frames, in order: opendbc's checksums, then absd's
    alive-counter rule (src/protection/frame_check.rs). A frame that fails its checksum is
    rejected and leaves the counter taken as it was, one more failure in the gap; a counter
    exactly one on from the last one taken is accepted, as is a skip of as many values as
    failures since plus up to MAX_LOST frames lost on the way (3, or a quarter of a narrow
    counter's range less one); a repeat or any other skip is rejected and its counter taken."""

    def __init__(self, msg):
        self.msg = msg
        self.counter = next((s for s in msg.sigs.values() if s.type == SignalType.COUNTER), None)
        self.last: int | None = None
        self.gap = 0

    def accepts(self, data: bytes) -> bool:
        msg = self.msg
        for s in msg.sigs.values():
            if s.calc_checksum is not None and get_raw_value(data, s) != s.calc_checksum(msg.address, s, bytearray(data)):
                self.gap += 1
                return False
        if self.counter is None:
            return True
        c = get_raw_value(data, self.counter)
        last, gap = self.last, self.gap
        self.last, self.gap = c, 0
        if last is None:
            return True
        size = 1 << self.counter.size
        step = (c - last) % size
        max_lost = min(3, size // 4 - 1) if size >= 4 else 0
        return step == 1 or (step >= 2 and gap <= step - 1 <= gap + max_lost)


def absd_verdicts(absd: Path, dbc: Path, lines: list[str]) -> list[str]:
    p = subprocess.run(
        [str(absd), "decode", "--dbc", str(dbc), "--format", "json", "--integrity"],
        input="\n".join(lines).encode() + b"\n",
        capture_output=True,
        check=True,
    )
    out = [json.loads(x) for x in p.stdout.decode().splitlines() if x.strip()]
    assert len(out) == len(lines), p.stderr.decode()[:2000]
    return [o["integrity"] for o in out]


def test_vehicle_checksums_against_opendbc():
    started = time.monotonic()
    absd = find_absd()
    rng = random.Random(SEED)
    dbcs = family_dbcs()
    per_family = defaultdict(Counter)
    skipped = Counter()
    disagreements = []
    for name, path in dbcs:
        dbc = DBC(name)
        packer = CANPacker(name)
        valid_lines, valid_expect, flip_lines, flip_expect, flip_where = [], [], [], [], []
        for address, msg in sorted(dbc.msgs.items()):
            sigs = list(msg.sigs.values())
            chk = [s for s in sigs if s.calc_checksum is not None]
            cnt = [s for s in sigs if s.type == SignalType.COUNTER]
            if not chk and not cnt:
                continue
            if address > 0x7FF:
                skipped["standard id over 0x7FF"] += 1
                continue
            if msg.size > 8 and msg.size not in FD_LENGTHS:
                skipped["length not a CAN FD length"] += 1
                continue
            fam = FAMILY[chk[0].type] if chk else "counter only (" + FAMILY[get_checksum_state(name).checksum_type] + ")"
            stats = per_family[fam]
            stats["messages"] += 1
            frames = [bytes(packer.pack(address, random_values(msg, rng))) for _ in range(FRAMES)]
            packed_ref, flip_ref = AbsdCounterRule(msg), AbsdCounterRule(msg)
            for f in frames:
                ok = packed_ref.accepts(f)
                if not ok:
                    # The checksum field is not where the family's algorithm expects it
                    # (the packed checksum covers itself): opendbc rejects its own frame.
                    stats["packed frames opendbc itself rejects"] += 1
                valid_lines.append(line(len(valid_lines), address, f))
                valid_expect.append((ok, msg.name))
            stats["frames packed by CANPacker"] += len(frames)
            for j in range(1, FRAMES):
                nbits = 8 * len(frames[j])
                bits = range(nbits) if j == 1 else rng.sample(range(nbits), min(RANDOM_FLIPS, nbits))
                for b in bits:
                    bad = bytearray(frames[j])
                    bad[b // 8] ^= 1 << (b % 8)
                    flip_lines.append(line(2 * len(flip_expect), address, frames[j - 1]))
                    flip_lines.append(line(2 * len(flip_expect) + 1, address, bytes(bad)))
                    flip_ref.accepts(frames[j - 1])
                    flip_expect.append(flip_ref.accepts(bytes(bad)))
                    flip_where.append((fam, msg.name, j, b))
        if not valid_lines:
            continue
        # Valid frames, in the order packed (counters consecutive per message).
        for ln, (exp, mname), v in zip(valid_lines, valid_expect, absd_verdicts(absd, path, valid_lines)):
            if exp != (v == "ok"):
                disagreements.append(f"{name} {mname}: packed frame {ln}: reference {'accepts' if exp else 'rejects'}, absd: {v}")
        # Corruptions: every second verdict is the corrupted frame's.
        verdicts = absd_verdicts(absd, path, flip_lines)[1::2]
        for exp, got, (fam, mname, j, b) in zip(flip_expect, verdicts, flip_where):
            stats = per_family[fam]
            stats["single-bit corruptions"] += 1
            if exp:
                stats["undetectable by the algorithm (both accept)"] += 1
            if exp != (got == "ok"):
                disagreements.append(f"{name} {mname} frame {j} bit {b}: reference {'accepts' if exp else 'rejects'}, absd: {got}")
    elapsed = time.monotonic() - started
    total = Counter()
    for st in per_family.values():
        total.update(st)
    print(f"\nchecksum families vs opendbc: {len(dbcs)} DBCs, {total['messages']} messages, "
          f"{total['frames packed by CANPacker']} frames packed, {total['single-bit corruptions']} single-bit "
          f"corruptions, {len(disagreements)} disagreements, {elapsed:.1f} s")
    for fam, st in sorted(per_family.items()):
        print(f"  {fam}: {dict(st)}")
    print(f"  messages excluded: {dict(skipped)}")
    for d in disagreements[:30]:
        print("  " + d)
    assert not disagreements
    wanted = {"toyota", "honda", "vw-mqb-meb", "vw-mlb", "hyundai-canfd", "subaru", "chrysler", "tesla", "psa"}
    assert wanted <= set(per_family), f"families not exercised: {wanted - set(per_family)}"
    for fam in wanted:
        st = per_family[fam]
        accepted = st["frames packed by CANPacker"] - st["packed frames opendbc itself rejects"]
        assert accepted > 0.9 * st["frames packed by CANPacker"], (fam, dict(st))
        # Checksums cover (nearly) the whole frame: nearly every flip is caught.
        assert st["undetectable by the algorithm (both accept)"] < 0.01 * st["single-bit corruptions"], (fam, dict(st))
