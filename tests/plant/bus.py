"""Frame I/O on top of python-can, with a raw-socket fast path for SocketCAN.

Why a fast path: inside the QEMU TCG guest a python-can ``send`` (select + logging + Message
object) costs about as much as a whole plant step, and the lockstep suite is bounded by Python
speed there. For the socketcan interface the plant therefore opens the bus with python-can (so
interface selection, kernel filters and error handling stay python-can's) and then moves frames
through that bus's own socket with one ``struct.pack`` + ``send`` and ``select`` + ``recv``.
Every other interface (``virtual`` in the unit tests) goes through python-can's API unchanged.
"""

from __future__ import annotations

import select
import struct
import time

_FMT = struct.Struct("=IB3x8s")
_EFF = 0x80000000
_RTR = 0x40000000
_ERR = 0x20000000


class PyCanIO:
    """Any python-can bus: send(id, data), recv(timeout) -> (id, data, timestamp) or None."""

    def __init__(self, bus):
        import can

        self.bus = bus
        self._msg = can.Message

    def send(self, fid: int, data: bytes) -> None:
        self.bus.send(self._msg(arbitration_id=fid, data=data, is_extended_id=False))

    def recv(self, timeout: float):
        m = self.bus.recv(timeout)
        if m is None:
            return None
        return m.arbitration_id, bytes(m.data), m.timestamp


class RawSocketcanIO:
    """The socket of a python-can SocketcanBus used directly (classic frames, 11-bit ids)."""

    def __init__(self, bus):
        self.bus = bus
        self.sock = bus.socket

    def send(self, fid: int, data: bytes) -> None:
        self.sock.send(_FMT.pack(fid, len(data), bytes(data).ljust(8, b"\x00")))

    def recv(self, timeout: float):
        while True:
            if timeout > 0:
                r, _, _ = select.select([self.sock], [], [], timeout)
                if not r:
                    return None
            else:
                r, _, _ = select.select([self.sock], [], [], 0)
                if not r:
                    return None
            raw = self.sock.recv(72)
            cid, dlc, data = _FMT.unpack_from(raw.ljust(16, b"\x00"))
            if cid & (_EFF | _RTR | _ERR):
                continue  # not one of ours (our filters are on 11-bit ids)
            return cid, data[:dlc], time.time()


def frame_io(bus, fast: bool = True):
    """The fastest frame I/O for this python-can bus (or the bus's own, e.g. pipe.AbsdPipe)."""
    if hasattr(bus, "frame_io"):
        return bus.frame_io()
    if fast and type(bus).__name__ == "SocketcanBus" and hasattr(bus, "socket"):
        return RawSocketcanIO(bus)
    return PyCanIO(bus)
