"""Differential test of two DBCs from the wild (tests/data, issue 22), absd decode against cantools.

* canopen_duplicate_names.dbc: canmatrix's CANopen export gives `Receive_PDO_Mapping_Parameter_1` to
  0x301 and to 0x181. cantools decodes each frame by its identifier, and so must absd (which once
  looked the identifier up by name and refused every 0x301 frame);
* j1939_long_signal.dbc, reduced from canmatrix's j1939.dbc: DISP1's `Text_Display_Character` is
  `24|1600@1+`, a transport-protocol message. cantools loads the file with strict=False (strict mode
  refuses the signal, which does not fit DISP1's 8 bytes) and cannot decode DISP1 ("unpacking
  failed"); absd loads the file, reports each DISP1 frame raw with the reason, and must decode every
  other message as cantools does.

Frames as in test_differential.py (random payloads with a fixed seed, all ones, classic frames padded
to 8 bytes, one frame shorter than the DBC length per message).

Run: .venv/bin/python -m pytest -q -s tests/differential/test_wild_dbcs.py
"""

from __future__ import annotations

import random
import sys
from collections import Counter
from pathlib import Path

import cantools
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from compare import REPO, compare_log, find_absd, parse_log_line, run_absd_decode  # noqa: E402
from test_differential import build_log  # noqa: E402

DATA = REPO / "tests" / "data"
SEED = 22


def frames(db) -> tuple[str, int]:
    skipped, kinds = Counter(), Counter()
    log, covered = build_log(db, random.Random(SEED), skipped, kinds)
    assert not skipped, skipped
    return log, covered


def test_one_name_at_two_identifiers_decodes_as_cantools():
    path = DATA / "canopen_duplicate_names.dbc"
    db = cantools.database.load_file(str(path), strict=True)
    name = "Receive_PDO_Mapping_Parameter_1"
    assert sorted(m.frame_id for m in db.messages if m.name == name) == [0x181, 0x301]
    log, covered = frames(db)
    rep = compare_log(db, path, log, find_absd())
    print(f"\n{path.name}: {covered} messages, {rep.compared} frames compared, {rep.short_refused} short "
          f"frames refused by both, {len(rep.disagreements)} disagreements")
    for d in rep.disagreements[:20]:
        print("  " + d)
    assert not rep.disagreements
    assert covered == 3 and rep.compared == 31 and rep.short_refused == 3
    assert rep.cantools_failed == 0 and rep.per_signal == 0
    objs, stderr = run_absd_decode(path, log)
    assert Counter(o["id"] for o in objs if o["name"] == name) == {0x301: 10, 0x181: 10}
    assert "exceeds 11 bits" not in stderr
    assert f"{path}:16: 2 messages are named {name}: 0x301 (line 11), 0x181 (line 16)" in stderr


def test_a_signal_over_64_bits_sets_one_message_aside():
    path = DATA / "j1939_long_signal.dbc"
    with pytest.raises(Exception, match="does not fit"):
        cantools.database.load_file(str(path), strict=True)
    db = cantools.database.load_file(str(path), strict=False)
    disp1 = db.get_message_by_name("DISP1")
    log, covered = frames(db)
    # cantools cannot decode DISP1's frames either.
    for line in log.splitlines():
        t, _, frame_id, _, data = parse_log_line(line)
        if frame_id == disp1.frame_id and len(data) >= disp1.length:
            with pytest.raises(Exception):
                disp1.decode(data, decode_choices=False, scaling=True)
    rep = compare_log(db, path, log, find_absd(), not_decoded=frozenset({(disp1.frame_id, True)}))
    print(f"\n{path.name}: {covered} messages, {rep.compared} frames compared, {rep.not_decoded} DISP1 "
          f"frames reported raw, {rep.short_refused} short frames refused by both, "
          f"{len(rep.disagreements)} disagreements")
    for d in rep.disagreements[:20]:
        print("  " + d)
    assert not rep.disagreements
    # 5 messages of 8 bytes: 10 frames each and one short; DISP1's 11 come back raw.
    assert covered == 5 and rep.compared == 40 and rep.short_refused == 4 and rep.not_decoded == 11
    assert rep.cantools_failed == 0
    _, stderr = run_absd_decode(path, log)
    assert (f"{path}:30: message DISP1 (0x00A80000): signal Text_Display_Character: signal length 1600 "
            "is not in 1..=64") in stderr
