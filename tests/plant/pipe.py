"""The plant against the real absd over a pipe instead of a CAN bus (`absd lockstep`).

Why: the hosts we develop and run CI on have no SocketCAN, and a QEMU guest makes every lockstep
run 10-20x slower. `absd lockstep --config FILE` runs the daemon's own receive checks and control
step (runtime::offline::FrameStepper, exactly what `trigger = "frame"` runs) on candump -L lines
from its stdin and answers each WHEEL_SPEEDS frame with its command (and, every status interval,
the ABS_STATUS pages) on its stdout. In lockstep the result depends only on the frames, so a run
over this pipe gives the same frames as the same run over vcan0 (tests/e2e cross-checks it).

``AbsdPipe`` has the frame-I/O interface of tests/plant/bus.py (``send(id, data)``,
``recv(timeout) -> (id, data, t) | None``) so ``runner.run_lockstep`` takes it in place of a bus.
Sent lines are buffered and written in one go when the plant starts waiting (``recv``), which is
when absd needs them; absd's stderr (fault transitions, the end-of-run summary) goes to a log file.
"""

from __future__ import annotations

import os
import select
import subprocess
import tempfile
import time
from pathlib import Path

from .absd import DEFAULT_CONFIG, absd_bin


class AbsdPipe:
    """One `absd lockstep` process and the frame I/O to it."""

    def __init__(self, config: Path | str = DEFAULT_CONFIG, binary: Path | None = None,
                 iface: str = "vcan0", extra_env: dict | None = None):
        self.binary = Path(binary or absd_bin())
        self.config = Path(config)
        self.iface = iface
        self.log = tempfile.NamedTemporaryFile(prefix="absd-lockstep-", suffix=".log", delete=False)
        env = dict(os.environ, **(extra_env or {}))
        self.proc = subprocess.Popen(
            [str(self.binary), "lockstep", "--config", str(self.config), "--iface", iface],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.log, bufsize=0, env=env)
        self._in = self.proc.stdin.fileno()
        self._out = self.proc.stdout.fileno()
        self._pending: list[bytes] = []
        self._buf = b""
        self._t = 0.0
        self.returncode: int | None = None

    def frame_io(self):
        """tests/plant/bus.frame_io hook: this object is its own frame I/O."""
        return self

    def send(self, fid: int, data: bytes) -> None:
        width = 8 if fid > 0x7FF else 3
        self._pending.append(b"(%.6f) %s %0*X#%s\n" % (self._t, self.iface.encode(), width, fid,
                                                      bytes(data).hex().upper().encode()))

    def _flush(self) -> None:
        if self._pending:
            os.write(self._in, b"".join(self._pending))
            self._pending.clear()

    def recv(self, timeout: float):
        """The next frame absd wrote, or None after timeout seconds (or when absd has exited)."""
        self._flush()
        end = time.monotonic() + max(timeout, 0.0)
        while b"\n" not in self._buf:
            rem = end - time.monotonic()
            r, _, _ = select.select([self._out], [], [], rem if rem > 0 else 0.0)
            if not r:
                return None
            chunk = os.read(self._out, 65536)
            if not chunk:
                return None  # absd exited
            self._buf += chunk
        line, self._buf = self._buf.split(b"\n", 1)
        return parse_log_line(line)

    def advance_time(self, t: float) -> None:
        """Timestamp for the lines sent from now on (plant time, seconds)."""
        self._t = t

    def log_text(self) -> str:
        self.log.flush()
        return Path(self.log.name).read_text(errors="replace")

    def shutdown(self, timeout: float = 10.0) -> int:
        """Close absd's input (end of run) and wait for it to exit; returns its exit status."""
        if self.proc.poll() is None:
            try:
                self._flush()
                self.proc.stdin.close()
            except OSError:
                pass
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc.stdout.close()
        self.returncode = self.proc.returncode
        return self.returncode

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.shutdown()


def parse_log_line(line: bytes):
    """`(t) iface ID#HEX` -> (id, data, t); None for anything else (absd writes only these)."""
    try:
        ts, _iface, frame = line.decode().split()
        fid, data = frame.split("#", 1)
        return int(fid, 16), bytes.fromhex(data), float(ts.strip("()"))
    except ValueError:
        return None
