"""The plant's SecOC profile (tests/plant/secoc.py) and its use by the codec on dbc/abs-secoc.dbc."""

from __future__ import annotations

import pytest

from tests.plant import codec as cc
from tests.plant import secoc as sec

SECOC_DBC = cc.REPO / "dbc" / "abs-secoc.dbc"
KEY = bytes.fromhex("8f1c2a4b6d0e3f5a7c9b1d2e4f6a8c0b")


def test_cmac_is_rfc_4493():
    # RFC 4493 example 2 through the profile's primitive: a 16-byte "payload" with no fields to
    # zero is not expressible as a frame, so check the primitive directly.
    from cryptography.hazmat.primitives.ciphers import algorithms
    from cryptography.hazmat.primitives.cmac import CMAC
    c = CMAC(algorithms.AES128(bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")))
    c.update(bytes.fromhex("6bc1bee22e409f96e93d7e117393172a"))
    assert c.finalize().hex() == "070a16b46b4d4144f79bdd9dd04a287c"


def test_codec_signs_and_verifies_every_message():
    tx = cc.Codec(SECOC_DBC, secoc_key=KEY)
    rx = cc.Codec(SECOC_DBC, secoc_key=KEY)
    assert set(tx.secoc) == {cc.ID_WHEEL_SPEEDS, cc.ID_VEHICLE_MOTION, cc.ID_DRIVER_BRAKE,
                             cc.ID_BRAKE_CMD, cc.ID_ABS_STATUS}
    frames = []
    for k in range(300):
        frames.append((cc.ID_WHEEL_SPEEDS, tx.wheel_speeds([30.0, 31.0, 32.0, 33.0])))
        frames.append((cc.ID_DRIVER_BRAKE, tx.driver_brake(80.0, True)))
        frames.append((cc.ID_VEHICLE_MOTION, tx.vehicle_motion(10.0, -5.0, 0.0, 0.0)))
    for fid, d in frames:
        assert len(d) == 16
        assert rx.crc_ok(fid, d) and rx.authentic(fid, d)
    # replays: every recorded frame again, all stale
    assert not any(rx.authentic(fid, d) for fid, d in frames)
    # a changed payload or a wrong key
    fid, d = cc.ID_WHEEL_SPEEDS, bytearray(tx.wheel_speeds([1.0] * 4))
    d[0] ^= 1
    assert not rx.authentic(fid, bytes(d))
    other = cc.Codec(SECOC_DBC, secoc_key=bytes(16))
    assert not rx.authentic(cc.ID_WHEEL_SPEEDS, other.wheel_speeds([1.0] * 4))


def test_secoc_dbc_without_key_is_refused():
    with pytest.raises(ValueError, match="needs the key"):
        cc.Codec(SECOC_DBC, secoc_key=None)


def test_freshness_window_and_truncation():
    spec = sec.SecOcSpec(0x0A0, sec.Field(64, 8), sec.Field(96, 32), None)
    p = sec.Profile(KEY)
    rx = sec.Freshness(window=16)
    for fv in range(1, 700):  # the 8-bit field wraps twice
        d = bytearray(16)
        p.protect(spec, d, fv)
        assert rx.verify(p, spec, bytes(d)), fv
    d = bytearray(16)
    p.protect(spec, d, 720)  # 21 ahead: beyond the window
    assert not rx.verify(p, spec, bytes(d))
