"""Starting and stopping the real absd binary for the e2e suite and tests/run_scenarios.py.

Why sd-notify: absd is a Type=notify service, so "ready" is the READY=1 datagram it sends to
$NOTIFY_SOCKET once its sockets are bound; waiting for that instead of sleeping makes the
first lockstep step independent of how slow the (TCG) machine is. If no READY=1 arrives in
time but the process is alive, the run goes ahead (the plant's 0.5 s first wait still covers it).
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
DEFAULT_CONFIG = REPO / "tests" / "e2e" / "absd-test.toml"


def absd_bin() -> Path:
    """$ABSD_BIN, default target/release/absd (relative to the repository)."""
    return Path(os.environ.get("ABSD_BIN", REPO / "target" / "release" / "absd"))


def ensure_vcan(channel: str = "vcan0") -> str | None:
    """Bring the vcan interface up if possible; None when it is up, else the reason why not."""
    if not Path(f"/sys/class/net/{channel}").exists():
        if shutil.which("ip") is None:
            return f"{channel} does not exist and there is no 'ip' command to create it"
        r = subprocess.run(["ip", "link", "add", "dev", channel, "type", "vcan"], capture_output=True, text=True)
        if r.returncode != 0:
            return (f"{channel} does not exist and 'ip link add dev {channel} type vcan' failed: "
                    f"{r.stderr.strip()} (this kernel has no SocketCAN? run through tests/with-vcan)")
    r = subprocess.run(["ip", "link", "set", "up", channel], capture_output=True, text=True)
    state = Path(f"/sys/class/net/{channel}/operstate").read_text().strip()
    if r.returncode != 0 and state == "down":
        return f"{channel} is down and 'ip link set up {channel}' failed: {r.stderr.strip()}"
    return None


def ensure_up(channel: str) -> str | None:
    """A CAN interface that is not ours to create (a real controller, e.g. can0): None when it
    exists and is up, else the reason why not (its bit rate is set by whoever brought it up)."""
    p = Path(f"/sys/class/net/{channel}")
    if not p.exists():
        return f"{channel} does not exist (the Kvaser guest has can0/can1: tests/vm/run-in-vm --can kvaser)"
    if (p / "operstate").read_text().strip() == "down":
        return f"{channel} is down (ip link set {channel} type can bitrate 500000 restart-ms 100; ip link set up {channel})"
    return None


def run_is_implemented(binary: Path) -> str | None:
    """None if `absd run` exists in this binary, else the reason it cannot be used."""
    if not binary.exists():
        return f"absd binary {binary} not found (cargo build --release, or set ABSD_BIN)"
    r = subprocess.run([str(binary), "run", "--help"], capture_output=True, text=True)
    if r.returncode != 0 or "config" not in r.stdout:
        return f"{binary} run --help does not offer --config: {(r.stdout + r.stderr).strip()[:200]}"
    return None


class Absd:
    """One absd process: `absd run --config CONFIG`, its log in a temporary file."""

    def __init__(self, config: Path = DEFAULT_CONFIG, binary: Path | None = None,
                 ready_timeout_s: float = 60.0, extra_args: tuple[str, ...] = (),
                 trigger: str | None = None, env: dict[str, str] | None = None):
        self.binary = binary or absd_bin()
        self.config = config
        self.log = tempfile.NamedTemporaryFile(prefix="absd-", suffix=".log", delete=False)
        # /dev/shm: in the QEMU guest /tmp is the host's over 9p, where AF_UNIX bind fails
        shm = "/dev/shm" if os.access("/dev/shm", os.W_OK) else None
        tmp = tempfile.mkdtemp(prefix="absd-notify-", dir=shm)
        self.notify_path = os.path.join(tmp, "notify")
        self.notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.notify.bind(self.notify_path)
        env = dict(os.environ, NOTIFY_SOCKET=self.notify_path, **(env or {}))
        if trigger is not None:  # the config's [loop] trigger, overridden the documented way
            env["ABSD__LOOP__TRIGGER"] = trigger
        self.proc = subprocess.Popen([str(self.binary), "run", "--config", str(config), *extra_args],
                                     stdout=self.log, stderr=subprocess.STDOUT, env=env)
        self.ready = self._wait_ready(ready_timeout_s)
        self.returncode: int | None = None

    def _wait_ready(self, timeout: float) -> bool:
        end = time.monotonic() + timeout
        self.notify.settimeout(0.2)
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                raise RuntimeError(f"absd exited with {self.proc.returncode} at start:\n{self.log_text()}")
            try:
                msg = self.notify.recv(4096).decode(errors="replace")
            except socket.timeout:
                continue
            if "READY=1" in msg.split("\n"):
                return True
        return False

    def log_text(self) -> str:
        self.log.flush()
        return Path(self.log.name).read_text(errors="replace")

    def signal(self, sig: int) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)

    def wait(self, timeout: float = 10.0) -> int | None:
        try:
            self.returncode = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return None
        return self.returncode

    def stop(self, timeout: float = 10.0) -> int:
        """SIGTERM, then SIGKILL after timeout; returns the exit status."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            if self.wait(timeout) is None:
                self.proc.kill()
                self.proc.wait()
        self.returncode = self.proc.returncode
        self.notify.close()
        try:
            os.unlink(self.notify_path)
            os.rmdir(os.path.dirname(self.notify_path))
        except OSError:
            pass
        return self.returncode

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
