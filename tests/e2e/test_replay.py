"""absd replay on captures of real runs on vcan0 (issue 12).

1. Lockstep: a candump -L capture of a whole wet-cobblestone stop against the live absd
   (trigger = "frame"); `absd replay --compare` on it must reproduce every command and status
   frame the daemon sent, bit for bit.
2. Timer mode: the input frames of that capture played back with canplayer to an absd with
   trigger = "timer", at the sensors' nominal pace (the lockstep run's clock, the guest's
   virtual one, ran faster than 1 kHz, and a timer-mode absd takes inputs arriving at 1.9x their
   cycle for a flood: supervisor::integrity), captured again; the replay of that capture (recorded
   timestamps as the clock) is compared and its closeness reported, not required to be exact.
3. The capture also feeds `absd report` and `absd monitor --capture` (one frame as text), the
   figures of docs/viewing.md.

The captures are kept in $ABSD_E2E_OUT (default out/e2e) as replay-lockstep.log and
replay-timer.log.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import time

import pytest

from tests.plant import absd as absd_mod
from tests.plant import runner
from tests.plant.scenario import load

INPUT_IDS = ("0A0#", "0B0#", "0C0#")
# Plant time of the captured stop: the ABS working on all four wheels (it engages at ~0.15 s);
# a whole stop (2.8 s) would double the guest time for nothing the replay does not already show.
T_MAX_S = 1.2


def _absd(*args, timeout=300, env=None):
    return subprocess.run([str(absd_mod.absd_bin()), *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=None if env is None else {**os.environ, **env})


def _summary(stderr: str) -> dict:
    """The `replay: compared ...` line as figures."""
    m = re.search(r"replay: compared (\d+) frames \((\d+) commands, (\d+) status\)[^:]*: (\d+) differ", stderr)
    assert m, f"no comparison summary in:\n{stderr[-3000:]}"
    return {"compared": int(m[1]), "commands": int(m[2]), "status": int(m[3]), "differ": int(m[4])}


class Candump:
    def __init__(self, path):
        self.f = open(path, "w")
        self.p = subprocess.Popen(["candump", "-L", "vcan0"], stdout=self.f, stderr=subprocess.PIPE)
        time.sleep(0.5)

    def stop(self):
        time.sleep(0.3)
        self.p.send_signal(signal.SIGINT)
        self.p.wait(10)
        self.f.close()


@pytest.fixture(scope="module")
def lockstep_capture(absd_binary, out_dir):
    if shutil.which("candump") is None:
        pytest.skip("candump (can-utils) not installed")
    log = out_dir / "replay-lockstep.log"
    dump = Candump(log)
    # absd monitor watches the same run, read only, printing its view every 0.2 s
    mon = subprocess.Popen([str(absd_binary), "monitor", "--config", str(absd_mod.DEFAULT_CONFIG), "--iface",
                            "vcan0", "--text", "--interval", "0.2", "--duration", "60"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=absd_mod.REPO)
    try:
        d = absd_mod.Absd(absd_mod.DEFAULT_CONFIG, absd_binary, trigger="frame")
        try:
            scn = load("wet_cobblestone")
            scn.t_max_s = T_MAX_S
            res = runner.run(scn, "lockstep", channel="vcan0", daemon=True)
        finally:
            d.stop(timeout=2.0)
    finally:
        dump.stop()
        mon.send_signal(signal.SIGTERM)
        try:
            mon_out, mon_err = mon.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            mon.kill()
            mon_out, mon_err = mon.communicate()
    assert not res.metrics["daemon_silent"]
    (out_dir / "monitor-live.txt").write_text(mon_out)
    return log, res, mon_out, mon_err


def test_lockstep_replay_is_bit_identical(lockstep_capture, results):
    log, res, _, _ = lockstep_capture
    r = _absd("replay", "--config", absd_mod.DEFAULT_CONFIG, "--compare", log)
    print(f"\n{r.stderr.strip()}")
    s = _summary(r.stderr)
    steps = len(res.rows)
    results["replay_lockstep"] = {**s, "plant_steps": steps}
    assert r.returncode == 0, r.stderr[-3000:]
    assert s["differ"] == 0
    # every step the plant ran got its command, and every 10th step three status pages
    assert s["commands"] >= steps - 1, f"{s['commands']} commands compared for {steps} plant steps"
    assert s["status"] >= 3 * (steps // 10) - 3
    # the output is candump -L that absd decode reads: one line per compared frame
    out = [ln for ln in r.stdout.splitlines() if ln and not ln.startswith("#")]
    assert len(out) >= s["compared"]
    dec = subprocess.run([str(absd_mod.absd_bin()), "decode", "--dbc", "dbc/abs.dbc", "--format", "json"],
                         input=r.stdout, capture_output=True, text=True, cwd=absd_mod.REPO)
    assert dec.returncode == 0 and not dec.stderr, dec.stderr[:2000]
    assert len(dec.stdout.splitlines()) == len(out)


def test_replay_detects_a_changed_command(lockstep_capture, tmp_path):
    """--compare is not vacuous: one recorded command with a flipped pressure bit is found."""
    log = lockstep_capture[0]
    lines = log.read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.split()[2].startswith("100#") and i > len(lines) // 2)
    t, iface, fr = lines[k].split()
    data = bytearray.fromhex(fr.split("#")[1])
    data[0] ^= 0x01
    lines[k] = f"{t} {iface} 100#{data.hex().upper()}"
    bad = tmp_path / "tampered.log"
    bad.write_text("\n".join(lines) + "\n")
    r = _absd("replay", "--config", absd_mod.DEFAULT_CONFIG, "--compare", bad)
    assert r.returncode == 1, r.stderr[-2000:]
    assert _summary(r.stderr)["differ"] == 1
    assert f"line {k + 1}" in r.stderr, r.stderr[-2000:]


def test_what_if_is_open_loop(lockstep_capture):
    log = lockstep_capture[0]
    r = _absd("replay", "--config", absd_mod.DEFAULT_CONFIG, "--set", "controller.slip_ref=0.25", "--compare", log)
    assert "OPEN LOOP" in r.stderr and r.stdout.startswith("# open loop"), r.stderr[-2000:]
    assert _summary(r.stderr)["differ"] > 0
    assert r.returncode == 1


def test_timer_mode_replay_closeness(lockstep_capture, start_absd, out_dir, results, tmp_path):
    if shutil.which("canplayer") is None:
        pytest.skip("canplayer (can-utils) not installed")
    log = lockstep_capture[0]
    inputs = tmp_path / "inputs.log"
    # the plant's sensor frames only, their timeline stretched so that WHEEL_SPEEDS (1 ms cycle)
    # arrive 1 ms apart on average: the pace of a real-time plant
    lines = [ln for ln in log.read_text().splitlines()
             if len(ln.split()) == 3 and ln.split()[2].startswith(INPUT_IDS)]
    t = [float(ln.split()[0][1:-1]) for ln in lines]
    n_ws = sum(ln.split()[2].startswith("0A0#") for ln in lines)
    stretch = max(1.0, (n_ws - 1) * 1e-3 / (t[-1] - t[0]))
    inputs.write_text("".join(f"({t[0] + (ti - t[0]) * stretch:.6f}) {ln.split(None, 1)[1]}\n"
                              for ti, ln in zip(t, lines)))
    tlog = out_dir / "replay-timer.log"
    dump = Candump(tlog)
    try:
        d = start_absd("timer")
        subprocess.run(["canplayer", "-I", str(inputs)], check=True, timeout=120)
        d.stop(timeout=5.0)
    finally:
        dump.stop()
    # the daemon ran with ABSD__LOOP__TRIGGER=timer: the replay reads the same environment
    r = _absd("replay", "--config", absd_mod.DEFAULT_CONFIG, "--compare", tlog,
              env={"ABSD__LOOP__TRIGGER": "timer"})
    print(f"\ninputs played back with their timeline stretched x{stretch:.3f}\n{r.stderr.strip()}")
    s = _summary(r.stderr)
    m = re.search(r"largest pressure difference ([0-9.]+) bar", r.stderr)
    results["replay_timer"] = {**s, "max_dp_bar": float(m[1]) if m else None}
    assert s["commands"] > 100, "too few commands in the timer-mode capture"
    assert r.returncode in (0, 1), r.stderr[-2000:]


def test_live_monitor_read_only(lockstep_capture):
    """absd monitor on vcan0 showed the stop under control, and nothing but the plant's and
    absd's frames crossed the bus (the monitor sends nothing)."""
    log, _, out, err = lockstep_capture
    assert "absd monitor: vcan0" in out, err[-2000:]
    views = out.split("\n\n")
    controlling = [v for v in views if v.count("CONTROLLING") == 4 and "mode ACTIVE" in v]
    assert controlling, f"no view with all four wheels CONTROLLING:\n{out[-3000:]}"
    ids = {ln.split()[2].split("#")[0] for ln in log.read_text().splitlines() if ln.strip()}
    assert ids == {"0A0", "0B0", "0C0", "100", "110"}, ids
