"""CRC-8 SAE J1850, alive counters and DBC quantisation of the plant's codec."""

import cantools
import pytest

from tests.plant import codec as cc


def crc_bitwise(data: bytes) -> int:
    """Independent bit-by-bit CRC-8 (poly 0x1D, init 0xFF, xorout 0xFF, MSB first)."""
    c = 0xFF
    for b in data:
        for i in range(7, -1, -1):
            bit = (b >> i) & 1
            top = (c >> 7) & 1
            c = (c << 1) & 0xFF
            if top ^ bit:
                c ^= 0x1D
    return c ^ 0xFF


def test_check_value():
    assert cc.crc8_sae_j1850(b"123456789") == 0x4B
    assert crc_bitwise(b"123456789") == 0x4B


@pytest.mark.parametrize("data", [b"", b"\x00", b"\xff" * 8, bytes(range(8)), b"\xb0\x12\x34\x56"])
def test_table_matches_bitwise(data):
    assert cc.crc8_sae_j1850(data) == crc_bitwise(data)


def test_vehicle_motion_crc_and_counter():
    c = cc.Codec()
    frames = [c.vehicle_motion(12.3, -4.5, 0.2, 0.01) for _ in range(18)]
    db = cantools.database.load_file(str(cc.DBC_PATH))
    for i, f in enumerate(frames):
        assert f[7] == crc_bitwise(bytes([0xB0]) + f[:7])
        d = db.decode_message(0x0B0, f)
        assert d["VEH_MOTION_ALIVE"] == i % 16
        assert d["VEH_SPD_REF"] == pytest.approx(12.3, abs=0.001)
        assert d["VEH_ACC_LONG"] == pytest.approx(-4.5, abs=0.005)


def test_driver_brake_crc_over_three_bytes():
    c = cc.Codec()
    f = c.driver_brake(75.04, True)
    assert len(f) == 4
    assert f[3] == crc_bitwise(bytes([0xC0]) + f[:3])
    d = cantools.database.load_file(str(cc.DBC_PATH)).decode_message(0x0C0, f, decode_choices=False)
    assert d["DRV_MC_PRESSURE"] == pytest.approx(75.0)
    assert d["DRV_BRAKE_PEDAL"] == 1
    bad = c.driver_brake(75.0, True, corrupt_crc=True)
    assert not c.crc_ok(0x0C0, bad)


def test_wheel_speeds_quantised_and_sna():
    c = cc.Codec()
    f = c.wheel_speeds([32.254, 0.004, 400.0, -3.0], (False, False, False, True))
    d = cantools.database.load_file(str(cc.DBC_PATH)).decode_message(0x0A0, f, decode_choices=False)
    assert d["WHL_SPD_FL"] == pytest.approx(32.25)  # round(3225.4) * 0.01
    assert d["WHL_SPD_FR"] == pytest.approx(0.0)
    assert d["WHL_SPD_RL"] == pytest.approx(327.66)  # clamped to the DBC range
    raw = int.from_bytes(f, "little")
    assert (raw >> 45) & 0x7FFF == 0x7FFF  # SNA


def _cmd(c, p, alive=None, corrupt=False):
    vals = {f"CMD_P_{w}": p for w in ("FL", "FR", "RL", "RR")}
    vals.update({f"CMD_ABS_{w}": 0 for w in ("FL", "FR", "RL", "RR")})
    if alive is not None:
        c.tx_counter[0x100] = alive
    return c.encode(0x100, vals, corrupt)


def test_command_verification():
    tx, rx = cc.Codec(), cc.Codec()
    ok = rx.decode_command(_cmd(tx, 42.0))
    assert ok is not None and ok[0] == [42.0] * 4 and ok[2] == 0
    assert rx.decode_command(_cmd(tx, 42.0, corrupt=True)) is None  # bad CRC (counter 1 used)
    assert rx.decode_command(_cmd(tx, 42.0, alive=0)) is None  # counter 0 again: repeated
    assert rx.decode_command(_cmd(tx, 42.0, alive=5)) is not None  # jump: accepted, counted
    assert rx.cmd_alive.skips == 1
    assert rx.decode_command(b"\x00" * 7) is None  # wrong length


def test_fast_wheel_packer_matches_cantools():
    import random

    rng = random.Random(7)
    fast = cc.Codec()
    db = cantools.database.load_file(str(cc.DBC_PATH))
    m = db.get_message_by_name("WHEEL_SPEEDS")
    for i in range(500):
        w = [rng.choice([rng.uniform(0, 327.66), rng.uniform(-5, 400), 0.005, 327.665, 12.345])
             for _ in range(4)]
        sna = tuple(rng.random() < 0.1 for _ in range(4))
        vals = {n: (327.67 if bad else min(max(x, 0.0), 327.66))
                for n, x, bad in zip(("WHL_SPD_FL", "WHL_SPD_FR", "WHL_SPD_RL", "WHL_SPD_RR"), w, sna)}
        vals["WHL_SPD_ALIVE"] = i % 16
        assert fast.wheel_speeds(w, sna) == m.encode(vals, strict=False), (w, sna)


GAIN_LAYOUT = {"GAIN_EST_FL": 4, "GAIN_EST_FR": 16, "GAIN_EST_RL": 28, "GAIN_EST_RR": 40}


def dbc_with_page3(tmp_path, present: bool):
    """abs.dbc with ABS_STATUS page 3 (GAIN_EST_*, tests/BUS-CONTRACT.md) present or absent,
    whichever the repository's copy has now."""
    lines = [ln for ln in cc.DBC_PATH.read_text().splitlines() if " GAIN_EST_" not in ln]
    if present:
        at = next(i for i, ln in enumerate(lines) if ln.startswith(" SG_ MU_EST_RR")) + 1
        lines[at:at] = [f' SG_ {n} m3 : {b}|12@1+ (0.001,0) [0|4.095] "" BRAKE,VDC' for n, b in GAIN_LAYOUT.items()]
    p = tmp_path / ("page3.dbc" if present else "no-page3.dbc")
    p.write_text("\n".join(lines) + "\n")
    return p


def test_status_page3_decodes_gain_estimates_and_an_older_dbc_ignores_it(tmp_path):
    new = cc.Codec(dbc_with_page3(tmp_path, True))
    sent = {"GAIN_EST_FL": 0.75, "GAIN_EST_FR": 1.0, "GAIN_EST_RL": 1.25, "GAIN_EST_RR": 4.095}
    frame = new.encode(cc.ID_ABS_STATUS, {"STATUS_PAGE": 3, **sent})
    word = int.from_bytes(frame, "little")
    for name, bit in GAIN_LAYOUT.items():  # the layout, independently of cantools
        assert ((word >> bit) & 0xFFF) == round(sent[name] / 0.001)
    got = cc.Codec(dbc_with_page3(tmp_path, True)).decode_status(frame)
    assert got["STATUS_PAGE"] == 3 and {k: got[k] for k in sent} == pytest.approx(sent, abs=1e-9)
    old = cc.Codec(dbc_with_page3(tmp_path, False)).decode_status(frame)
    assert old is not None and old["STATUS_PAGE"] == 3 and not any(k.startswith("GAIN_EST") for k in old)
