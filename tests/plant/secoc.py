"""The plant's side of absd's SecOC profile (src/protection/secoc.rs, tests/BUS-CONTRACT.md).

An independent implementation: AES-128-CMAC from the ``cryptography`` package (OpenSSL), the
fields found through the DBC's AbsE2eRole "SecOcFreshness" / "SecOcMac" and AbsSecOcDataId
attributes, bits packed by hand (Intel order, as abs-secoc.dbc declares them).

    MAC = CMAC-AES-128(key, data_id (2 bytes big-endian)
                            ++ payload with the MAC and CRC fields zeroed
                            ++ freshness value (8 bytes big-endian))

truncated to the MAC field's length (most significant bits first); the freshness field carries the
value's low bits. The receiver reconstructs the full value from its last accepted one, accepts only
newer values at most ``window`` ahead, and never goes back.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from cryptography.hazmat.primitives.ciphers import algorithms
from cryptography.hazmat.primitives.cmac import CMAC


def load_key(path: Path | str) -> bytes:
    """32 hex digits (a trailing newline allowed) or 16 raw bytes, as absd reads it."""
    b = Path(path).read_bytes()
    try:
        t = b.decode().rstrip()
        if len(t) == 32:
            return bytes.fromhex(t)
    except (UnicodeDecodeError, ValueError):
        pass
    if len(b) == 16:
        return b
    raise ValueError(f"{path}: not a SecOC key")


def _get(data: bytes | bytearray, start: int, length: int) -> int:
    """An Intel (little-endian) unsigned field."""
    word = int.from_bytes(bytes(data), "little")
    return (word >> start) & ((1 << length) - 1)


def _set(data: bytearray, start: int, length: int, value: int) -> None:
    word = int.from_bytes(bytes(data), "little")
    mask = ((1 << length) - 1) << start
    word = (word & ~mask) | ((value << start) & mask)
    data[:] = word.to_bytes(len(data), "little")


@dataclass
class Field:
    start: int
    length: int


@dataclass
class SecOcSpec:
    data_id: int
    freshness: Field
    mac: Field
    crc: Field | None  # zeroed in the authenticated data (computed after the MAC)


class Profile:
    """One key; MACs for any message spec."""

    def __init__(self, key: bytes):
        if len(key) != 16:
            raise ValueError("AES-128 needs a 16-byte key")
        self._alg = algorithms.AES128(key)

    def mac(self, spec: SecOcSpec, data: bytes | bytearray, fv: int) -> int:
        buf = bytearray(data)
        _set(buf, spec.mac.start, spec.mac.length, 0)
        if spec.crc is not None:
            _set(buf, spec.crc.start, spec.crc.length, 0)
        c = CMAC(self._alg)
        c.update(spec.data_id.to_bytes(2, "big") + bytes(buf) + fv.to_bytes(8, "big"))
        tag = c.finalize()
        return int.from_bytes(tag[:8], "big") >> (64 - spec.mac.length)

    def protect(self, spec: SecOcSpec, data: bytearray, fv: int) -> None:
        """Writes freshness (low bits) and MAC into data; the CRC is computed afterwards."""
        _set(data, spec.freshness.start, spec.freshness.length, fv & ((1 << spec.freshness.length) - 1))
        _set(data, spec.mac.start, spec.mac.length, self.mac(spec, data, fv))


class Freshness:
    """Receiver state of one message."""

    def __init__(self, window: int = 64):
        self.last: int | None = None
        self.window = window
        self.rejected = 0

    def verify(self, profile: Profile, spec: SecOcSpec, data: bytes) -> bool:
        trunc = _get(data, spec.freshness.start, spec.freshness.length)
        got = _get(data, spec.mac.start, spec.mac.length)
        bits = spec.freshness.length
        if self.last is None:
            fv = trunc
        else:
            m = 1 << bits
            fv = (self.last & ~(m - 1)) | trunc
            if fv <= self.last:
                fv += m
            if fv - self.last > self.window:
                self.rejected += 1
                return False
        if profile.mac(spec, data, fv) != got:
            self.rejected += 1
            return False
        self.last = fv
        return True
