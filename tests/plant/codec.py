"""The plant's side of dbc/abs.dbc: cantools encode/decode plus CRC-8 and alive counters.

Why cantools and not hand-packed bytes: the plant is the independent implementation that absd's
own DBC codec is tested against, so every frame it sends is quantised and packed by cantools
from the DBC file, and every frame it receives is unpacked the same way. The end-to-end
protection (data ID, which signal is the counter, which the CRC) is also read from the DBC's
AbsE2eDataId / AbsE2eRole attributes rather than hard-coded.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import cantools

REPO = Path(__file__).resolve().parents[2]
DBC_PATH = REPO / "dbc" / "abs.dbc"

ID_WHEEL_SPEEDS = 0x0A0
ID_VEHICLE_MOTION = 0x0B0
ID_DRIVER_BRAKE = 0x0C0
ID_BRAKE_CMD = 0x100
ID_ABS_STATUS = 0x110
WHEEL_SNA_RADPS = 327.67  # raw 0x7FFF


def _crc_table() -> list[int]:
    table = []
    for byte in range(256):
        c = byte
        for _ in range(8):
            c = ((c << 1) ^ 0x1D) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table.append(c)
    return table


_TABLE = _crc_table()


def crc8_sae_j1850(data: bytes | bytearray) -> int:
    """CRC-8 SAE J1850: poly 0x1D, init 0xFF, xorout 0xFF, not reflected."""
    c = 0xFF
    for b in data:
        c = _TABLE[c ^ b]
    return c ^ 0xFF


@dataclass
class E2e:
    data_id: int | None
    counter: str | None  # signal name
    crc: str | None
    crc_byte: int | None  # byte index of the CRC (8-bit, byte aligned in abs.dbc)

    def compute(self, data: bytes | bytearray) -> int:
        assert self.data_id is not None and self.crc_byte is not None
        payload = bytes([self.data_id]) + bytes(data[: self.crc_byte]) + bytes(data[self.crc_byte + 1 :])
        return crc8_sae_j1850(payload)


def _role(sig) -> str | None:
    attrs = sig.dbc.attributes if sig.dbc else {}
    a = attrs.get("AbsE2eRole")
    if a is None:
        return None
    v = a.value
    if isinstance(v, int):
        return {1: "AliveCounter", 2: "Crc8SaeJ1850", 3: "SecOcFreshness", 4: "SecOcMac"}.get(v)
    return str(v)


class AliveCheck:
    """Receiver side of an alive counter: a repeated value is stale, a jump means losses."""

    def __init__(self):
        self.last: int | None = None
        self.skips = 0

    def check(self, counter: int) -> bool:
        if self.last is None:
            self.last = counter
            return True
        delta = (counter - self.last) % 16
        if delta == 0:
            return False
        if delta != 1:
            self.skips += 1
        self.last = counter
        return True


class Codec:
    """Encoders for the plant's frames and decoders for absd's, all driven by the DBC."""

    # The frame that triggers absd's step in lockstep (a vehicle codec has its own).
    ID_WHEEL_SPEEDS = ID_WHEEL_SPEEDS

    def __init__(self, dbc_path: Path | str | None = None, secoc_key: bytes | None = None):
        # The SecOC variant (dbc/abs-secoc.dbc) is chosen the way absd is: by the DBC, with the key
        # from a file; ABSD_PLANT_DBC / ABSD_PLANT_SECOC_KEY let a test switch the default plant.
        dbc_path = dbc_path or os.environ.get("ABSD_PLANT_DBC") or DBC_PATH
        if secoc_key is None and os.environ.get("ABSD_PLANT_SECOC_KEY"):
            from . import secoc as _sec
            secoc_key = _sec.load_key(os.environ["ABSD_PLANT_SECOC_KEY"])
        self.db = cantools.database.load_file(str(dbc_path))
        self.msgs = {m.frame_id: m for m in self.db.messages}
        self.e2e: dict[int, E2e] = {}
        for m in self.db.messages:
            a = m.dbc.attributes.get("AbsE2eDataId") if m.dbc else None
            counter = crc = None
            crc_byte = None
            for s in m.signals:
                role = _role(s)
                if role == "AliveCounter":
                    counter = s.name
                elif role == "Crc8SaeJ1850":
                    crc = s.name
                    if s.start % 8 or s.length != 8:
                        raise ValueError(f"{dbc_path}: CRC signal {s.name} is not one aligned byte")
                    crc_byte = s.start // 8
            self.e2e[m.frame_id] = E2e(a.value if a else None, counter, crc, crc_byte)
        self._init_secoc(dbc_path, secoc_key)
        self._ws = self._packer(ID_WHEEL_SPEEDS, ("WHL_SPD_FL", "WHL_SPD_FR", "WHL_SPD_RL", "WHL_SPD_RR"))
        self.tx_counter = {ID_WHEEL_SPEEDS: 0, ID_VEHICLE_MOTION: 0, ID_DRIVER_BRAKE: 0}
        self.cmd_alive = AliveCheck()
        self.status_alive = AliveCheck()

    def _init_secoc(self, dbc_path, key: bytes | None) -> None:
        """SecOC fields per message (AbsE2eRole SecOcFreshness / SecOcMac, AbsSecOcDataId)."""
        from . import secoc as sec

        self.secoc: dict[int, "sec.SecOcSpec"] = {}
        self.secoc_signals: dict[int, tuple[str, ...]] = {}
        for m in self.db.messages:
            fresh = mac = None
            for s in m.signals:
                role = _role(s)
                if role == "SecOcFreshness":
                    fresh = sec.Field(s.start, s.length)
                elif role == "SecOcMac":
                    mac = sec.Field(s.start, s.length)
                if role in ("SecOcFreshness", "SecOcMac"):
                    self.secoc_signals.setdefault(m.frame_id, ())
                    self.secoc_signals[m.frame_id] += (s.name,)
            if fresh and mac:
                did = m.dbc.attributes.get("AbsSecOcDataId") if m.dbc else None
                e = self.e2e[m.frame_id]
                crc = sec.Field(e.crc_byte * 8, 8) if e.crc else None
                self.secoc[m.frame_id] = sec.SecOcSpec(did.value, fresh, mac, crc)
        if self.secoc and key is None:
            raise ValueError(f"{dbc_path} declares SecOC fields: the plant needs the key")
        self.secoc_profile = sec.Profile(key) if self.secoc else None
        self.tx_fv = {fid: 1 for fid in self.secoc}
        self.rx_fresh = {fid: sec.Freshness() for fid in self.secoc}

    def _authenticate(self, frame_id: int, data: bytearray) -> None:
        spec = self.secoc.get(frame_id)
        if spec is not None:
            fv = self.tx_fv[frame_id]
            self.tx_fv[frame_id] = fv + 1
            self.secoc_profile.protect(spec, data, fv)

    def authentic(self, frame_id: int, data: bytes) -> bool:
        """SecOC check of a received frame (True for messages without SecOC)."""
        spec = self.secoc.get(frame_id)
        return spec is None or self.rx_fresh[frame_id].verify(self.secoc_profile, spec, data)

    # ---- transmit -------------------------------------------------------------------------
    def _next_counter(self, frame_id: int) -> int:
        c = self.tx_counter.get(frame_id, 0)
        self.tx_counter[frame_id] = (c + 1) % 16
        return c

    def encode(self, frame_id: int, values: dict, corrupt_crc: bool = False) -> bytes:
        """Encode any message of the DBC with its alive counter and CRC filled in."""
        return self._protect(frame_id, dict(values), corrupt_crc)

    def _protect(self, frame_id: int, values: dict, corrupt_crc: bool = False) -> bytes:
        m = self.msgs[frame_id]
        e = self.e2e[frame_id]
        if e.counter:
            values[e.counter] = self._next_counter(frame_id)
        if e.crc:
            values[e.crc] = 0
        for name in self.secoc_signals.get(frame_id, ()):
            values[name] = 0  # written by _authenticate
        data = bytearray(m.encode(values, strict=False))
        self._authenticate(frame_id, data)  # freshness + MAC after the counter, before the CRC
        if e.crc:
            data[e.crc_byte] = e.compute(data) ^ (0x5A if corrupt_crc else 0)
        return bytes(data)

    def _packer(self, frame_id: int, names: tuple[str, ...]):
        """(start, length, scale, offset) of plain little-endian unsigned signals, from cantools.

        The 1 kHz WHEEL_SPEEDS frame is packed with these (one int per frame) instead of
        cantools' generic encoder, which costs as much as a plant step in the TCG guest; the
        unit tests check the two agree bit for bit.
        """
        m = self.msgs[frame_id]
        out = []
        for n in names + ((self.e2e[frame_id].counter,) if self.e2e[frame_id].counter else ()):
            sg = m.get_signal_by_name(n)
            if sg.byte_order != "little_endian" or sg.is_signed or sg.is_float:
                raise ValueError(f"{DBC_PATH}: {n} is not a little-endian unsigned integer signal")
            out.append((sg.start, sg.length, float(sg.scale), float(sg.offset),
                        sg.minimum if sg.minimum is not None else -1e300,
                        sg.maximum if sg.maximum is not None else 1e300))
        return m.length, out

    def wheel_speeds(self, omegas: list[float], sna: tuple[bool, bool, bool, bool] = (False,) * 4) -> bytes:
        """WHEEL_SPEEDS with each speed clamped to the DBC range and rounded to the nearest raw."""
        length, sigs = self._ws
        word = 0
        for (start, n, scale, off, lo, hi), w, bad in zip(sigs, omegas, sna):
            if bad:
                raw = (1 << n) - 1
            else:
                w = lo if w < lo else (hi if w > hi else w)
                raw = round((w - off) / scale)
            word |= raw << start
        start, n = sigs[4][0], sigs[4][1]
        word |= self._next_counter(ID_WHEEL_SPEEDS) << start
        if ID_WHEEL_SPEEDS in self.secoc:
            data = bytearray(word.to_bytes(length, "little"))
            self._authenticate(ID_WHEEL_SPEEDS, data)
            return bytes(data)
        return word.to_bytes(length, "little")

    def vehicle_motion(self, v: float, ax: float, ay: float, yaw: float, corrupt_crc: bool = False) -> bytes:
        vals = {
            "VEH_SPD_REF": min(max(v, 0.0), 131.07),
            "VEH_ACC_LONG": min(max(ax, -20.48), 20.47),
            "VEH_ACC_LAT": min(max(ay, -20.48), 20.47),
            "VEH_YAW_RATE": min(max(yaw, -4.096), 4.094),
        }
        return self._protect(ID_VEHICLE_MOTION, vals, corrupt_crc)

    def driver_brake(self, mc_bar: float, pedal: bool, corrupt_crc: bool = False) -> bytes:
        vals = {"DRV_MC_PRESSURE": min(max(mc_bar, 0.0), 409.5), "DRV_BRAKE_PEDAL": int(pedal)}
        return self._protect(ID_DRIVER_BRAKE, vals, corrupt_crc)

    # ---- receive --------------------------------------------------------------------------
    def crc_ok(self, frame_id: int, data: bytes) -> bool:
        e = self.e2e.get(frame_id)
        if e is None or e.crc is None:
            return True
        return len(data) > e.crc_byte and data[e.crc_byte] == e.compute(data)

    def decode_command(self, data: bytes) -> tuple[list[float], list[int], int] | None:
        """(pressures bar, ABS flags, alive) of a valid BRAKE_PRESSURE_CMD, None if rejected."""
        m = self.msgs[ID_BRAKE_CMD]
        if len(data) != m.length or not self.crc_ok(ID_BRAKE_CMD, data):
            return None
        if not self.authentic(ID_BRAKE_CMD, data):
            return None
        d = m.decode(data, decode_choices=False)
        if not self.cmd_alive.check(d["CMD_ALIVE"]):
            return None
        p = [float(d["CMD_P_FL"]), float(d["CMD_P_FR"]), float(d["CMD_P_RL"]), float(d["CMD_P_RR"])]
        f = [d["CMD_ABS_FL"], d["CMD_ABS_FR"], d["CMD_ABS_RL"], d["CMD_ABS_RR"]]
        return p, f, d["CMD_ALIVE"]

    def decode_status(self, data: bytes) -> dict | None:
        """Signals of one ABS_STATUS page (numeric, choices not decoded), None if rejected.

        Pages come from the DBC's multiplexer (page 3: GAIN_EST_*, tests/BUS-CONTRACT.md); a
        page the DBC does not define decodes to STATUS_PAGE and the counter only, so a plant
        and an absd of different DBC versions still agree (test_crc_codec.py)."""
        m = self.msgs[ID_ABS_STATUS]
        if len(data) != m.length or not self.crc_ok(ID_ABS_STATUS, data):
            return None
        if not self.authentic(ID_ABS_STATUS, data):
            return None
        d = m.decode(data, decode_choices=False)
        self.status_alive.check(d["STATUS_ALIVE"])
        return d
