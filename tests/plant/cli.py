"""Command line of the plant: ``python -m tests.plant {run,list,bench}`` from the repo root."""

from __future__ import annotations

import argparse
import json
import sys
import time

from . import metrics, runner, scenario


def _run(a) -> int:
    try:
        scn = scenario.load(a.scenario)
    except scenario.ScenarioError as e:
        print(f"plant: error: {e}", file=sys.stderr)
        return 65
    bus = None
    if a.oracle or a.hold_slip is not None:
        if a.hold_slip is not None and not (0.0 < a.hold_slip <= 1.0):
            print(f"plant: error: --hold-slip {a.hold_slip}: a slip in (0, 1]", file=sys.stderr)
            return 64
        res = runner.run_oracle(scn, a.hold_slip)
        return _report(a, scn, res, a.tag or ("oracle" if a.oracle else f"slip{a.hold_slip:g}"))
    if not (a.no_daemon and a.no_bus):
        try:
            bus = runner.open_bus(a.interface, a.channel)
        except Exception as e:  # python-can raises OSError / CanError variants
            print(f"plant: error: cannot open {a.interface} {a.channel}: {e}", file=sys.stderr)
            return 69
    try:
        if a.mode == "lockstep":
            codec = None
            if a.vehicle:  # a real car's frames (opendbc_codec.py; absd with its example config)
                from . import opendbc_codec as vc

                codec = vc.VehicleCodec(vc.CARS[a.vehicle], scn.vehicle.wheel_radius_m)
            res = runner.run_lockstep(scn, bus, daemon=not a.no_daemon, codec=codec)
        else:
            res = runner.run_realtime(scn, bus, daemon=not a.no_daemon)
    finally:
        if bus is not None:
            bus.shutdown()
    return _report(a, scn, res, a.tag or ("noabs" if a.no_daemon else "absd"))


def _report(a, scn, res, tag: str) -> int:
    if a.out:
        jp, cp = metrics.write(res, a.out, tag)
        print(f"wrote {jp} and {cp}", file=sys.stderr)
        if a.plot:
            from . import plot

            print(f"wrote {plot.figure(res, f'{a.out}/{scn.name}-{tag}.png')}", file=sys.stderr)
    m = dict(res.metrics)
    m.pop("last_commands", None)
    print(json.dumps(m, indent=2, default=float))
    return 0


def _bench(a) -> int:
    """Per-step cost of the plant alone (no bus), for every scenario, best of n repeats."""
    from .runner import Plant

    print(f"{'scenario':16s} {'steps':>6s} {'physics us/step':>16s} {'with frames us/step':>20s}")
    for scn in scenario.all_scenarios():
        best_phys = best_full = float("inf")
        for _ in range(a.repeat):
            p = Plant(scn)
            t0 = time.perf_counter()
            n = 0
            while not p.done() and n < a.steps:
                p.advance()
                n += 1
            best_phys = min(best_phys, (time.perf_counter() - t0) / n)
            p = Plant(scn)
            t0 = time.perf_counter()
            n = 0
            while not p.done() and n < a.steps:
                p.sensor_frames()
                p.advance()
                n += 1
            best_full = min(best_full, (time.perf_counter() - t0) / n)
        print(f"{scn.name:16s} {n:6d} {best_phys * 1e6:16.1f} {best_full * 1e6:20.1f}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.plant", description=__doc__)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run one scenario against absd (or without it)")
    r.add_argument("scenario", help="scenario file, or a name from tests/scenarios/")
    r.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    r.add_argument("--interface", default="socketcan", help="python-can interface (socketcan, virtual)")
    r.add_argument("--channel", default="vcan0")
    r.add_argument("--no-daemon", action="store_true", help="do not wait for absd: conventional braking")
    r.add_argument("--no-bus", action="store_true", help="with --no-daemon: send no frames at all")
    r.add_argument("--oracle", action="store_true",
                   help="the oracle: every wheel at its surface's peak slip, actuator bypassed (no bus)")
    r.add_argument("--hold-slip", type=float, help="like --oracle, every wheel at this slip (no bus)")
    r.add_argument("--out", help="directory for <name>-<tag>.json/.csv (and .png with --plot)")
    r.add_argument("--tag", help="file-name tag (default absd / noabs)")
    r.add_argument("--plot", action="store_true")
    r.add_argument("--vehicle", choices=("ford_fusion_2018", "hyundai_kia_generic", "hyundai_canfd"),
                   help="lockstep: send this car's frames (systemd/examples/<name>.toml) instead of abs.dbc's")
    sub.add_parser("list", help="list the scenarios")
    sd = sub.add_parser("standin", help="the Python pass-through stand-in for absd (a test double)")
    sd.add_argument("--interface", default="socketcan")
    sd.add_argument("--channel", default="vcan0")
    sd.add_argument("--mode", choices=("pass", "slip"), default="pass")
    b = sub.add_parser("bench", help="per-step cost of the plant without a bus")
    b.add_argument("--steps", type=int, default=3000)
    b.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    if a.cmd == "run":
        return _run(a)
    if a.cmd == "standin":
        import can

        from .standin import StandIn

        bus = can.Bus(interface=a.interface, channel=a.channel, receive_own_messages=False)
        st = StandIn(bus, mode=a.mode)
        st.start()
        try:
            while st.is_alive():
                st.join(1.0)
        except KeyboardInterrupt:
            pass
        finally:
            st.stop()
            bus.shutdown()
        return 0
    if a.cmd == "list":
        for s in scenario.all_scenarios():
            print(f"{s.name:16s} {'paper' if s.paper else '     '} {s.description}")
        return 0
    return _bench(a)
