"""The plant against the real absd over a pipe instead of a CAN bus (`absd lockstep`).

Why: the hosts we develop and run CI on have no SocketCAN, and a QEMU guest makes every lockstep
run 10-20x slower. `absd lockstep --config FILE` runs the daemon's own receive checks and control
step (runtime::offline::FrameStepper) on candump -L lines from its stdin and writes what each
step sends on its stdout. In lockstep the result depends only on the lines, so a run over this
pipe gives the same frames as the same run over vcan0 (tests/e2e cross-checks it).

When absd steps is its config's `[loop] trigger` (tests/BUS-CONTRACT.md "Lockstep"), and
``AbsdPipe.trigger`` reads it from the config so that ``runner.run_lockstep`` waits the right way:

- ``"frame"``: one control step per accepted WHEEL_SPEEDS frame, answered by its command (and,
  every status interval, the ABS_STATUS pages). The plant waits for the command.
- ``"timer"``: the plant is absd's clock. After a step's sensor frames the plant writes
  ``tick <t>`` (plant seconds, "%.6f"); absd runs one step at t on what it has received and
  answers with that step's frames (command if it has one, then status pages if due), stamped
  t, then ``tock <t>``. The plant waits for the tock (``tick``), not for a command: absd may
  withhold one. This is how a car whose wheel speeds come at 100 Hz meets absd's 1 kHz loop.

``AbsdPipe`` has the frame-I/O interface of tests/plant/bus.py (``send(id, data)``,
``recv(timeout) -> (id, data, t) | None``) so ``runner.run_lockstep`` takes it in place of a bus.
Lines are stamped with the plant time the runner sets (``advance_time``); sent lines are
buffered and written in one go when the plant starts waiting (``recv`` / ``tick``), which is
when absd needs them; absd's stderr (fault transitions, the end-of-run summary) goes to a log file.
``command`` replaces the absd binary (tests use a Python stub speaking the same lines).
"""

from __future__ import annotations

import os
import select
import subprocess
import tempfile
import time
import tomllib
from pathlib import Path

from .absd import DEFAULT_CONFIG, REPO, absd_bin

TRIGGERS = ("frame", "timer")


def config_trigger(config: Path | str) -> str:
    """The `[loop] trigger` of an absd config file (absd's default: "timer")."""
    d = tomllib.loads(Path(config).read_text())
    return d.get("loop", {}).get("trigger", "timer")


class AbsdPipe:
    """One `absd lockstep` process and the frame I/O to it."""

    def __init__(self, config: Path | str = DEFAULT_CONFIG, binary: Path | None = None,
                 iface: str = "vcan0", extra_env: dict | None = None, trigger: str | None = None,
                 command: list[str] | None = None):
        self.binary = Path(binary or absd_bin())
        self.config = Path(config)
        self.iface = iface
        self.trigger = trigger or config_trigger(self.config)
        if self.trigger not in TRIGGERS:
            raise ValueError(f"trigger must be one of {TRIGGERS}, not {self.trigger!r}")
        self.log = tempfile.NamedTemporaryFile(prefix="absd-lockstep-", suffix=".log", delete=False)
        env = dict(os.environ, **(extra_env or {}))
        if trigger is not None:  # the config's [loop] trigger, overridden the documented way
            env["ABSD__LOOP__TRIGGER"] = trigger
        argv = list(command or [str(self.binary)])
        self.proc = subprocess.Popen(
            argv + ["lockstep", "--config", str(self.config), "--iface", iface],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.log, bufsize=0, env=env)
        self._in = self.proc.stdin.fileno()
        self._out = self.proc.stdout.fileno()
        self._pending: list[bytes] = []
        self._buf = b""
        self._t = 0.0
        self.stale_frames = 0  # timer mode: frames of a tick already given up on
        self.returncode: int | None = None

    def frame_io(self):
        """tests/plant/bus.frame_io hook: this object is its own frame I/O."""
        return self

    def send(self, fid: int, data: bytes) -> None:
        self._pending.append(format_log_line(self._t, self.iface, fid, data))

    def _flush(self) -> None:
        if self._pending:
            os.write(self._in, b"".join(self._pending))
            self._pending.clear()

    def _line(self, end: float) -> bytes | None:
        """The next line absd wrote, or None at the monotonic deadline end (or when absd exited)."""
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
        return line

    def recv(self, timeout: float):
        """The next frame absd wrote, or None after timeout seconds (or when absd has exited)."""
        self._flush()
        line = self._line(time.monotonic() + max(timeout, 0.0))
        return None if line is None else parse_log_line(line)

    def tick(self, t: float, timeout: float) -> list[tuple[int, bytes, float]] | None:
        """Timer mode: write the pending frames and `tick t`, read up to `tock t`.

        Returns the frames absd sent for this step, or None if no tock came within timeout
        seconds. Frames and tocks of earlier ticks (a late answer) are dropped
        (``stale_frames`` counts the frames)."""
        self._pending.append(b"tick %.6f\n" % t)
        self._flush()
        end = time.monotonic() + max(timeout, 0.0)
        frames = []
        while (line := self._line(end)) is not None:
            tock = parse_tock(line)
            if tock is not None:
                if _same_time(tock, t):
                    return frames
                continue  # the tock of a tick given up on
            msg = parse_log_line(line)
            if msg is None:
                continue
            if _same_time(msg[2], t):
                frames.append(msg)
            else:
                self.stale_frames += 1
        return None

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


def _same_time(a: float, b: float) -> bool:
    return abs(a - b) < 5e-7  # both printed with "%.6f"


def format_log_line(t: float, iface: str, fid: int, data: bytes) -> bytes:
    """One candump -L line, `(t) iface ID#HEX` (29-bit identifiers with 8 hex digits)."""
    width = 8 if fid > 0x7FF else 3
    return b"(%.6f) %s %0*X#%s\n" % (t, iface.encode(), width, fid, bytes(data).hex().upper().encode())


def parse_log_line(line: bytes):
    """`(t) iface ID#HEX` -> (id, data, t); None for anything else (absd writes only these)."""
    try:
        ts, _iface, frame = line.decode().split()
        fid, data = frame.split("#", 1)
        return int(fid, 16), bytes.fromhex(data), float(ts.strip("()"))
    except ValueError:
        return None


def parse_tock(line: bytes) -> float | None:
    """`tock <t>` -> t; None for any other line."""
    parts = line.split()
    if len(parts) != 2 or parts[0] != b"tock":
        return None
    try:
        return float(parts[1])
    except ValueError:
        return None


def speaks_ticks(binary: Path | None = None, config: Path | str = DEFAULT_CONFIG) -> str | None:
    """None if this absd answers `tick` lines in timer mode (`absd lockstep`), else why not."""
    b = Path(binary or absd_bin())
    if not b.exists():
        return f"absd binary {b} not found"
    env = dict(os.environ, ABSD__LOOP__TRIGGER="timer")
    r = subprocess.run([str(b), "lockstep", "--config", str(config)], input=b"tick 0.001000\n",
                       capture_output=True, env=env, cwd=REPO, timeout=30)
    if b"tock 0.001000" in r.stdout.split(b"\n"):
        return None
    return (f"{b} lockstep does not answer tick lines yet (timer mode over the pipe): "
            f"{r.stderr.decode(errors='replace').strip()[:200]}")
