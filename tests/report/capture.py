"""A candump -L capture of one absd run, turned into `absd report`'s HTML page afterwards.

Used by tests/run_scenarios.py (the main job) to write <scenario>-report.html next to the
matplotlib plots. Without can-utils (no candump) it does nothing and says so once.
"""

from __future__ import annotations

import contextlib
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path


@contextlib.contextmanager
def reported(channel: str, capture: Path, html: Path, absd_bin: Path, config: Path):
    """Captures `channel` while the block runs, then writes the report of that capture."""
    if shutil.which("candump") is None:
        print("report: candump (can-utils) not installed: no report", file=sys.stderr)
        yield
        return
    with open(capture, "w") as f:
        dump = subprocess.Popen(["candump", "-L", channel], stdout=f, stderr=subprocess.DEVNULL)
        time.sleep(0.3)  # candump's socket is bound before absd's first frame
        try:
            yield
        finally:
            time.sleep(0.2)
            dump.send_signal(signal.SIGINT)
            dump.wait(10)
    r = subprocess.run([str(absd_bin), "report", str(capture), "--config", str(config), "-o", str(html)],
                       capture_output=True, text=True)
    print(r.stderr.strip(), file=sys.stderr, flush=True)
