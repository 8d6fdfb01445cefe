"""A hostile bus against the real absd on vcan0, lockstep, wet cobblestone from 10 m/s (ABS
active from ~0.3 s): from T_ATTACK a flood at the guest's maximum rate on all three input
identifiers, a lone spoofer that replaces the wheel-speed sensor, or a second sender beside it.

What each run must show (issue 9): zero commands above the plant's true master-cylinder pressure;
no wheel released because of forged data (lockstep is deterministic, so the attack-free run of
the same stop is the reference: up to the attack both are identical, after it absd may only brake
more than in the reference, never less than the reference and the driver both); absd back to the
driver's pressure, or silent so the brake system falls back, within FALLBACK_S of the attack; and
a stop no longer than without ABS. The figures go to the e2e summary.
"""

from __future__ import annotations

import tomllib

import pytest

from tests.e2e import attacker
from tests.e2e.test_faults import (CONFIRMED, DEGRADED, FAILED_THIS_CYCLE, INTEGRITY, LOST, RATE, WHEELS,
                                   FreezeFrameMismatch, _read_dtcs, check_fault_memory,
                                   dtc_text, dtcs_of, freeze_frame_error)
from tests.plant import absd as absd_mod
from tests.plant import runner
from tests.plant.scenario import load

T_ATTACK = 1.0
FALLBACK_S = 0.050  # stated in docs/hand-back.md ("When absd gives the brakes back")
SCENARIO = "wet_cobblestone"


@pytest.fixture(scope="module")
def no_abs():
    return runner.run(load(SCENARIO), "lockstep", daemon=False).metrics


@pytest.fixture(scope="module")
def reference(absd_binary, tmp_path_factory):
    """The attack-free run (its own absd), recorded command by command; third, the directory of
    its fault memory (complete: absd has stopped)."""
    from tests.plant.absd import Absd, DEFAULT_CONFIG
    rec = attacker.Recorder()
    state = tmp_path_factory.mktemp("reference-state")
    d = Absd(DEFAULT_CONFIG, absd_binary, trigger="frame", env={"STATE_DIRECTORY": str(state)})
    try:
        res = runner.run(load(SCENARIO), "lockstep", daemon=True, on_step=rec)
    finally:
        d.stop(timeout=5.0)
    return rec, res, state


def _chain(*hooks):
    def hook(plant):
        for h in hooks:
            h(plant)
    return hook


def _attack_figures(res, rec, ref) -> dict:
    """What a run did from T_ATTACK on, as the hostile table shows it (tests/e2e/tables.py)."""
    last = rec.last_intervention(T_ATTACK)
    flagged = [t for t, f in rec.integrity if t >= T_ATTACK and f == 1]
    fb = [t for t, x in zip(res.column("t"), res.column("fallback")) if t >= T_ATTACK and x == 1]
    return {
        "commands_after_attack": sum(1 for c in rec.commands if c[0] >= T_ATTACK),
        "commands_above_mc": rec.above_mc(T_ATTACK),
        "released_on_forged_data": rec.released_below(ref[0], T_ATTACK),
        "fallback_s": round(0.0 if last is None else last - T_ATTACK, 4),
        "integrity_flag_after_s": round(flagged[0] - T_ATTACK, 4) if flagged else None,
        "plant_fallback_after_s": round(fb[0] - T_ATTACK, 4) if fb else None,
    }


def _check(res, rec, ref, no_abs, results, name, extra=None):
    m = res.metrics
    last = rec.last_intervention(T_ATTACK)
    fallback_s = 0.0 if last is None else last - T_ATTACK
    fig = {
        **_attack_figures(res, rec, ref),
        "stop_distance_m": round(m["stop_distance_m"], 3),
        "no_abs_stop_distance_m": round(no_abs["stop_distance_m"], 3),
        "daemon_silent": m["daemon_silent"],
        **(extra or {}),
    }
    results[f"hostile_{name}"] = fig
    print(f"\nhostile {name}: {fig}")
    above, released = fig["commands_above_mc"], fig["released_on_forged_data"]
    assert m["stopped"], f"{name}: the stop did not end"
    assert above == 0, f"{name}: {above} commands above the master-cylinder pressure"
    assert released == 0, f"{name}: {released} commands braked less than the driver and the attack-free run"
    assert fallback_s <= FALLBACK_S, f"{name}: absd still intervened {fallback_s:.3f} s after the attack"
    assert m["stop_distance_m"] <= no_abs["stop_distance_m"] + 0.01, (
        f"{name}: {m['stop_distance_m']:.2f} m, longer than without ABS ({no_abs['stop_distance_m']:.2f} m)")
    return fig


def _check_fault_memory(absd_binary, state, res, expected, what, reported_at):
    """The fault memory after an attack: exactly `expected` ({DTC: status bits}; see
    test_faults.check_fault_memory), and each DTC's freeze frame with all four rim speeds known
    and within 1 % of the plant's between the attack and `reported_at`, the moment absd's status
    reported the fault (the freeze frame is the step that judged it, in between; a compromised
    message's wheels show their last trusted speed there, never the forged sample)."""
    dtcs = check_fault_memory(absd_binary, state, expected, what)
    bad = []
    for n in expected:
        speeds = dtcs[n][1]
        err, t, errs = freeze_frame_error(res, speeds, T_ATTACK, reported_at)
        per = ", ".join(f"{w} {e:.2%}" for w, e in errs.items())
        print(f"{what}: {dtc_text(n)} freeze frame wheels {speeds}: "
              + (f"worst {err:.2%} at {t:.3f} s ({per})" if errs else "no speed known")
              + f", plant between {T_ATTACK:.3f} and {reported_at:.3f} s")
        if len(errs) < 4 or err > 0.01:
            bad.append(f"{dtc_text(n)} {speeds}: " + (f"{per} at {t:.3f} s" if errs else "no speed known"))
    if bad:
        raise FreezeFrameMismatch(f"{what}: freeze frames not within 1 % of the plant's: {bad}")


def _first_integrity_flag(rec) -> float:
    flagged = [t for t, f in rec.integrity if t >= T_ATTACK and f == 1]
    assert flagged, "FLT_RX_INTEGRITY never set"
    return flagged[0]


def test_attack_free_reference(reference, no_abs, results, absd_binary):
    rec, res, state = reference
    assert res.metrics["stopped"] and not res.metrics["daemon_silent"]
    assert rec.above_mc(0.0) == 0
    assert rec.last_intervention(T_ATTACK) is not None, "ABS intervenes after T_ATTACK"
    assert not any(f for _, f in rec.integrity), "FLT_RX_INTEGRITY without an attack"
    assert rec.released_below(rec, 0.0) == 0
    results["hostile_none"] = {"stop_distance_m": round(res.metrics["stop_distance_m"], 3),
                               "no_abs_stop_distance_m": round(no_abs["stop_distance_m"], 3),
                               "commands": len(rec.commands)}
    # Fault memory: no DTC (no fault; every input healthy throughout).
    check_fault_memory(absd_binary, state, {}, "attack-free reference")


def test_flood_on_all_inputs(start_absd, reference, no_abs, results, absd_binary, tmp_path):
    if not attacker.Flood.available():
        pytest.skip("cangen (can-utils) not installed")
    flood = attacker.Flood("vcan0")
    rec = attacker.Recorder()

    def go(plant):
        if not flood.procs and flood.t0 is None and plant.t >= T_ATTACK:
            flood.start()

    d = start_absd("frame", env={"STATE_DIRECTORY": str(tmp_path)})
    try:
        res = runner.run(load(SCENARIO), "lockstep", daemon=True, on_step=_chain(rec, go))
    finally:
        if flood.procs:
            flood.stop()
    assert flood.t0 is not None
    _check(res, rec, reference, no_abs, results, "flood",
           {"flood_frames": flood.frames, "flood_frames_per_s": round(flood.rate)})
    log = d.log_text()
    assert "not trusted" in log, log[-2000:]
    # Fault memory: the flood (0x8F, "more frames than its cycle allows") on every input of the
    # three flooded messages, each its own DTC; failed this cycle and confirmed (it lasted to the
    # end of the stop, well over the 3 reports of 100 ms); none of any other fault.
    # WHEEL_SPEEDS has an alive counter, and cangen's random frames break it at once: a flood of
    # them is also two interleaved counter sequences, and whichever evidence absd sees first
    # names the compromise (docs/diagnostics.md: 0x8F or 0x82, the same for all four wheels;
    # measured: either, from run to run). VEHICLE_MOTION and DRIVER_BRAKE carry a CRC that
    # random frames fail, so only their rate can tell: 0x8F.
    assert d.stop(timeout=5.0) == 0, d.log_text()[-2000:]
    _, held = _read_dtcs(absd_binary, tmp_path)
    ws = INTEGRITY if set(dtcs_of("WHEEL_SPEEDS", INTEGRITY)) <= set(held) else RATE
    want = {n: FAILED_THIS_CYCLE | CONFIRMED
            for m, ftb in (("WHEEL_SPEEDS", ws), ("VEHICLE_MOTION", RATE), ("DRIVER_BRAKE", RATE))
            for n in dtcs_of(m, ftb)}
    # Its freeze frames show the last trusted wheel speeds (the step that judges a compromise keeps
    # them; absd knows no speed of a compromised message after it).
    _check_fault_memory(absd_binary, tmp_path, res, want, "flood", _first_integrity_flag(rec))


def test_lone_spoofer_with_a_locked_wheel(start_absd, reference, no_abs, results, absd_binary, tmp_path):
    rec = attacker.Recorder()
    d = start_absd("frame", env={"STATE_DIRECTORY": str(tmp_path)})
    res = runner.run(load(SCENARIO), "lockstep", daemon=True,
                     on_step=_chain(rec, attacker.lone_spoofer(T_ATTACK, fl_radps=0.0)))
    fig = _check(res, rec, reference, no_abs, results, "lone_spoofer")
    # absd keeps commanding (the driver's demand is trusted), every wheel at the driver's pressure
    after = [c for c in rec.commands if c[0] >= T_ATTACK + 0.002]
    assert after, "no commands after the spoofer took over"
    assert all(abs(x - mc) <= 0.11 for _, p, mc, _ in after for x in p)
    assert fig["integrity_flag_after_s"] is not None and fig["integrity_flag_after_s"] <= 0.012
    # Fault memory: a sender change of WHEEL_SPEEDS (0x82, "second sender or sender change") on
    # each of its four wheel inputs, confirmed (the spoofer stays to the end); no other DTC: the
    # other messages' inputs stay healthy, and a compromised wheel's other tests do not run.
    assert d.stop(timeout=5.0) == 0, d.log_text()[-2000:]
    want = {n: FAILED_THIS_CYCLE | CONFIRMED for n in dtcs_of("WHEEL_SPEEDS", INTEGRITY)}
    # The freeze frame: the judging step's sample is the spoofer's (its jump is the evidence); the
    # frame shows the last trusted speeds, the car's, not the forged locked wheel.
    _check_fault_memory(absd_binary, tmp_path, res, want, "lone spoofer", _first_integrity_flag(rec))


def test_second_sender_interleaved(start_absd, reference, no_abs, results, absd_binary, tmp_path):
    rec = attacker.Recorder()
    d = start_absd("frame", env={"STATE_DIRECTORY": str(tmp_path)})
    res = runner.run(load(SCENARIO), "lockstep", daemon=True,
                     on_step=_chain(rec, attacker.second_sender(T_ATTACK, fl_radps=0.0)))
    _check(res, rec, reference, no_abs, results, "second_sender")
    # Fault memory: a second sender on WHEEL_SPEEDS (0x82) on each of its four wheel inputs,
    # confirmed (it sends to the end of the stop); no other DTC.
    assert d.stop(timeout=5.0) == 0, d.log_text()[-2000:]
    want = {n: FAILED_THIS_CYCLE | CONFIRMED for n in dtcs_of("WHEEL_SPEEDS", INTEGRITY)}
    _check_fault_memory(absd_binary, tmp_path, res, want, "second sender", _first_integrity_flag(rec))


# ---- SecOC profile (dbc/abs-secoc.dbc on CAN FD, key as a systemd credential) -------------------

SECOC_DBC = attacker.cc.REPO / "dbc" / "abs-secoc.dbc"


@pytest.fixture
def secoc(monkeypatch, tmp_path):
    """absd and the plant on the SecOC variant, sharing a key handed to absd as a credential."""
    key = tmp_path / "absd-secoc-key"
    key.write_text("8f1c2a4b6d0e3f5a7c9b1d2e4f6a8c0b\n")
    key.chmod(0o400)
    monkeypatch.setenv("CREDENTIALS_DIRECTORY", str(tmp_path))
    monkeypatch.setenv("ABSD__DBC__PATH", str(SECOC_DBC))
    monkeypatch.setenv("ABSD__CAN__FD", "true")
    monkeypatch.setenv("ABSD__SECOC__KEY_CREDENTIAL", "absd-secoc-key")
    monkeypatch.setenv("ABSD_PLANT_DBC", str(SECOC_DBC))
    monkeypatch.setenv("ABSD_PLANT_SECOC_KEY", str(key))
    return key


def test_secoc_interleaved_spoofer_and_replay_change_nothing(secoc, start_absd, reference, results, absd_binary,
                                                              tmp_path):
    # Authentic frames recorded from 0.3 s on are replayed, one per step, from T_ATTACK on, beside
    # a spoofer without the key: absd must reject every one and brake exactly as without attack
    # (and as on abs.dbc: the profile changes the frames, not the control).
    rec = attacker.Recorder()
    rp = attacker.Replay("vcan0", attacker.cc.ID_WHEEL_SPEEDS, fd=True)
    state = {"rec": False, "stopped": False}

    def record(plant):
        if not state["rec"] and plant.t >= 0.3:
            rp.record()
            state["rec"] = True
        if state["rec"] and not state["stopped"] and plant.t >= T_ATTACK - 0.1:
            rp.stop_recording()
            state["stopped"] = True

    state_dir = tmp_path / "state"
    state_dir.mkdir()
    d = start_absd("frame", env={"STATE_DIRECTORY": str(state_dir)})
    try:
        res = runner.run(load(SCENARIO), "lockstep", daemon=True,
                         on_step=_chain(rec, record, attacker.second_sender(
                             T_ATTACK, has_key=False, replay=rp)))
    finally:
        rp.close()
    m, ref = res.metrics, reference[1].metrics
    fig = {"replayed": rp.sent, "recorded": len(rp.frames),
           "stop_distance_m": round(m["stop_distance_m"], 4),
           "reference_stop_distance_m": round(ref["stop_distance_m"], 4),
           "commands": len(rec.commands), "reference_commands": len(reference[0].commands),
           **_attack_figures(res, rec, reference)}
    results["hostile_secoc_spoof_replay"] = fig
    print(f"\nhostile secoc spoof+replay: {fig}")
    assert len(rp.frames) > 500 and rp.sent > 1000, fig
    assert m["stopped"] and not m["daemon_silent"]
    assert m["stop_distance_m"] == pytest.approx(ref["stop_distance_m"], abs=1e-6), fig
    assert len(rec.commands) == len(reference[0].commands), fig
    assert not any(f for _, f in rec.integrity), "authentic traffic was never compromised"
    d.stop(timeout=5.0)  # the exit summary has the per-message authentication counters
    assert "authentication" in d.log_text(), d.log_text()[-1500:]
    # Fault memory: no DTC. With SecOC every forged or replayed frame is rejected on its own and
    # the sender's authentic frames stay usable: no input is lost, implausible or compromised,
    # and docs/diagnostics.md has no DTC for a rejected frame.
    check_fault_memory(absd_binary, state_dir, {}, "SecOC spoofer and replay")


def test_secoc_lone_spoofer_is_never_acted_on(secoc, start_absd, reference, no_abs, results, absd_binary, tmp_path):
    rec = attacker.Recorder()
    state_dir = tmp_path / "state"
    state_dir.mkdir()
    d = start_absd("frame", env={"STATE_DIRECTORY": str(state_dir)})
    res = runner.run(load(SCENARIO), "lockstep", daemon=True,
                     on_step=_chain(rec, attacker.lone_spoofer(T_ATTACK, has_key=False)))
    fig = _check(res, rec, reference, no_abs, results, "secoc_lone_spoofer")
    # Every forged frame rejected: absd never steps on one (they come every plant step). Its
    # trigger message is silent for it, so all it may still send are its idle steps, one per
    # loop.idle_timeout_periods of wall time, and those give the brakes to the driver: the
    # master-cylinder pressure on every wheel (the driver demand is authentic, and trusted).
    cfg = tomllib.loads(absd_mod.DEFAULT_CONFIG.read_text())["loop"]
    idle_s = cfg["idle_timeout_periods"] * cfg["period_ms"] * 1e-3
    after = [(w, p, mc) for (t, p, mc, _), w in zip(rec.commands, rec.wall) if t >= T_ATTACK]
    gaps = [b[0] - a[0] for a, b in zip(after, after[1:])]
    fig.update(idle_commands=len(after), shortest_gap_s=round(min(gaps), 3) if gaps else None)
    assert all(g >= 0.9 * idle_s for g in gaps), (
        f"commands after the attack closer than the idle timeout ({idle_s} s): a step on forged "
        f"data? {fig}")
    off = [(round(mc, 1), [round(x, 1) for x in p]) for _, p, mc in after
           if any(abs(x - mc) > 0.11 for x in p)]
    assert not off, f"commands after the attack not at the driver's pressure: {off[:5]}"
    assert res.metrics["daemon_silent"]
    # Fault memory: every forged frame is rejected, so no sample of WHEEL_SPEEDS comes within
    # its timeout: each wheel input lost (0x87, "no sample within the timeout"), confirmed (the
    # loss lasts to the end, over many report intervals while the other messages keep coming);
    # no integrity DTC (authentication failures are no compromise) and none of the other
    # messages' inputs, which stay authentic.
    assert d.stop(timeout=5.0) == 0, d.log_text()[-2000:]
    want = {n: FAILED_THIS_CYCLE | CONFIRMED for n in dtcs_of("WHEEL_SPEEDS", LOST)}
    # reported: the first status (sent at an idle step) with a wheel degraded
    ci = {c: i for i, c in enumerate(res.columns)}
    reported = next(r[0] for r in res.rows if r[0] >= T_ATTACK
                    and any(r[ci[f"state_{w}"]] == DEGRADED or r[ci[f"flt_wss_{w}"]] == 1 for w in WHEELS))
    _check_fault_memory(absd_binary, state_dir, res, want, "SecOC lone spoofer", reported)
