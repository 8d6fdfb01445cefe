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
_FD_FMT = struct.Struct("=IBBBB64s")  # struct canfd_frame: id, len, flags, res0, res1, data
_SOL_CAN_RAW, _CAN_RAW_FD_FRAMES = 101, 5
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
        self.bus.send(self._msg(arbitration_id=fid, data=data, is_extended_id=False, is_fd=len(data) > 8))

    def recv(self, timeout: float):
        end = time.monotonic() + timeout
        while True:
            m = self.bus.recv(max(0.0, end - time.monotonic()))
            if m is None:
                return None
            if m.is_error_frame or m.is_remote_frame:
                continue  # a controller's error frame (its class bits may read as one of our ids)
            return m.arbitration_id, bytes(m.data), m.timestamp


class RawSocketcanIO:
    """The socket of a python-can SocketcanBus used directly (11-bit ids; classic frames, and CAN FD
    frames for payloads over 8 bytes, e.g. dbc/abs-secoc.dbc)."""

    def __init__(self, bus):
        self.bus = bus
        self.sock = bus.socket
        try:
            self.sock.setsockopt(_SOL_CAN_RAW, _CAN_RAW_FD_FRAMES, 1)
        except OSError:
            pass  # no FD on this interface: classic frames work as before

    def send(self, fid: int, data: bytes) -> None:
        if len(data) > 8:
            self.sock.send(_FD_FMT.pack(fid, len(data), 0, 0, 0, bytes(data).ljust(64, b"\x00")))
            return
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
            if len(raw) == _FD_FMT.size:
                cid, dlc, _, _, _, data = _FD_FMT.unpack_from(raw)
            else:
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
