"""How a cell's absd run reaches absd: the lockstep pipe, vcan0, or not at all.

Why several: the full matrix over vcan0 in the QEMU guest takes about an hour, while
``absd lockstep`` (the daemon's own step, `runtime::Core`, over candump lines on a pipe;
tests/plant/pipe.py) gives the same frames on the host in a fraction of that. Both run the same
binary and the same generated config; `--transport vcan` exists to cross-check them. A cell
whose config says `trigger = "timer"` (issue 17's rate sweep) runs only over the pipe, where the
plant is absd's clock (ticks); over vcan0 timer mode is wall-clock realtime, no lockstep.
"""

from __future__ import annotations

from pathlib import Path

from tests.plant import runner
from tests.plant.scenario import Scenario

TRANSPORTS = ("pipe", "vcan", "none")


def available(transport: str) -> str | None:
    """None if the transport can be used here, else why not."""
    from tests.plant import absd as absd_mod

    if transport == "none":
        return None
    b = absd_mod.absd_bin()
    if not b.exists():
        return f"absd binary {b} not found (cargo build --release, or set ABSD_BIN)"
    if transport == "vcan":
        return absd_mod.ensure_vcan("vcan0") or absd_mod.run_is_implemented(b)
    try:
        from tests.plant import pipe  # noqa: F401
    except ImportError:
        return "tests/plant/pipe.py is missing (absd lockstep not merged yet)"
    import subprocess

    r = subprocess.run([str(b), "lockstep", "--help"], capture_output=True, text=True)
    if r.returncode != 0:
        return f"{b} has no lockstep subcommand: {(r.stdout + r.stderr).strip()[:200]}"
    return None


def run_absd(scn: Scenario, config: Path, transport: str) -> runner.RunResult:
    """One lockstep run of the scenario against absd with this config."""
    if transport == "pipe":
        from tests.plant.pipe import AbsdPipe

        p = AbsdPipe(config)  # its [loop] trigger says frame or timer (ticks)
        try:
            res = runner.run_lockstep(scn, p, daemon=True)
        finally:
            rc = p.shutdown(timeout=10.0)
        res.metrics["absd_exit_status"] = rc
        res.metrics["stale_frames"] = p.stale_frames
        if res.metrics.get("daemon_silent"):
            res.metrics["absd_log_tail"] = p.log_text()[-1500:]
        return res
    if transport == "vcan":
        from tests.plant import absd as absd_mod

        with absd_mod.Absd(config) as d:
            res = runner.run(scn, "lockstep", channel="vcan0", daemon=True)
            rc = d.stop(timeout=2.0)  # frame mode with no frames: handback would wait ~10 s
            if res.metrics.get("daemon_silent"):
                res.metrics["absd_log_tail"] = d.log_text()[-1500:]
        res.metrics["absd_exit_status"] = rc
        return res
    raise ValueError(f"transport {transport!r} does not run absd")
