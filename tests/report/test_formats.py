"""absd replay on the capture formats python-can writes: the recorded e2e capture converted by
python-can's own tools to Vector ASC, and to BLF and back to ASC (absd reads no BLF itself: the
docs/viewing.md's route for BLF files). The replay of each must be the original's, frame for frame and
in its comparison with the recorded frames. (The committed capture predates the current
controller, so that comparison finds differences; that the replay of a fresh capture is
bit-identical to the live daemon is tests/e2e/test_replay.py's and tests/viewing/replay_cli.rs's.)
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CAPTURE = ROOT / "tests" / "data" / "wet_cobblestone-lockstep.log"
CONFIG = ROOT / "tests" / "e2e" / "absd-test.toml"


def absd(*args):
    exe = Path(os.environ.get("ABSD_BIN", ROOT / "target" / "release" / "absd"))
    if not exe.exists():
        pytest.fail(f"{exe} not built (cargo build --release)")
    return subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True, cwd=ROOT)


def convert(src: Path, dst: Path):
    r = subprocess.run([sys.executable, "-m", "can.logconvert", str(src), str(dst)], capture_output=True,
                       text=True)
    assert r.returncode == 0 and dst.exists(), r.stderr[-2000:]


def compared(stderr: str):
    m = re.search(r"replay: compared (\d+) frames \((\d+) commands, (\d+) status\)[^:]*: (\d+) differ", stderr)
    assert m, stderr[-2000:]
    return tuple(int(x) for x in m.groups())


@pytest.fixture(scope="module")
def reference():
    r = absd("replay", "--config", CONFIG, "--compare", CAPTURE)
    assert r.returncode in (0, 1), r.stderr
    return compared(r.stderr), [ln.split()[-1] for ln in r.stdout.splitlines()], r.returncode


@pytest.mark.parametrize("route", ["asc", "blf"])
def test_python_can_conversions_replay_bit_identical(route, reference, tmp_path):
    (ref_summary, ref_frames, ref_code) = reference
    asc = tmp_path / "capture.asc"
    if route == "asc":
        convert(CAPTURE, asc)
    else:
        blf = tmp_path / "capture.blf"
        convert(CAPTURE, blf)
        assert blf.read_bytes()[:4] == b"LOGG"
        convert(blf, asc)
    r = absd("replay", "--config", CONFIG, "--compare", asc)
    assert r.returncode == ref_code, r.stderr[-2000:]
    assert compared(r.stderr) == ref_summary
    assert ref_summary[1] > 2000
    assert [ln.split()[-1] for ln in r.stdout.splitlines()] == ref_frames


def test_blf_itself_is_refused_with_the_route(tmp_path):
    blf = tmp_path / "capture.blf"
    convert(CAPTURE, blf)
    r = absd("replay", "--config", CONFIG, blf)
    assert r.returncode == 65, r.stderr
    assert "line 1: a Vector BLF file" in r.stderr and "can.logconvert" in r.stderr, r.stderr


def test_cantools_reads_the_replay_and_stamps_are_the_trigger_frames():
    """The replayed frames are candump -L that cantools decodes, and the k-th command carries the
    timestamp of the k-th WHEEL_SPEEDS frame of the capture (the frame that triggered it)."""
    import cantools

    r = absd("replay", "--config", CONFIG, CAPTURE)
    assert r.returncode == 0, r.stderr
    db = cantools.database.load_file(str(ROOT / "dbc" / "abs.dbc"))
    lines = r.stdout.splitlines()
    stamps = []
    for ln in lines:
        t, iface, frame = ln.split()
        fid, data = frame.split("#")
        msg = db.decode_message(int(fid, 16), bytes.fromhex(data))
        assert msg, ln
        if fid == "100":
            assert set(msg) >= {"CMD_P_FL", "CMD_P_FR", "CMD_P_RL", "CMD_P_RR"}
            stamps.append(t)
    ws = [ln.split()[0] for ln in CAPTURE.read_text().splitlines() if ln.split()[2].startswith("0A0#")]
    assert len(stamps) == len(ws) > 2000
    assert stamps == ws
