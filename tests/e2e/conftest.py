"""Fixtures of the vcan0 end-to-end suite: vcan0, the real absd binary, result collection.

Run it where vcan0 can exist: ``tests/with-vcan .venv/bin/python -m pytest -q -s tests/e2e``
(directly on a kernel with vcan, else inside the QEMU guest). ``-m "not slow"`` leaves out the
long stops (ice, snow: ~17 s and ~8 s of plant time, minutes in a TCG guest); ``-k split_mu``
etc. selects scenarios by name. Environment: ABSD_BIN (default target/release/absd),
ABSD_E2E_OUT (metrics, traces and summary; default out/e2e), ABSD_E2E_SUMMARY (the summary's file
name there; default summary.json; tests/e2e/run gives each of its two sessions its own),
ABSD_E2E_PLOTS=1 to write PNGs; ABSD_E2E_IFACE / ABSD_E2E_PLANT_IFACE put absd and the plant on
other interfaces (tests/e2e/ifaces.py; default both vcan0; only test_braking.py follows them).

Quality assertions use lockstep mode (absd ``trigger = "frame"``, deterministic); realtime mode
(``trigger = "timer"``) gets liveness checks only.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests.e2e import ifaces  # noqa: E402
from tests.plant import absd as absd_mod  # noqa: E402

CHANNEL = ifaces.ABSD
_RESULTS: dict[str, dict] = {}


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: long stops (minutes inside a TCG guest)")


def pytest_collection_modifyitems(config, items):
    if ifaces.DEFAULT:
        return
    skip = pytest.mark.skip(reason=f"absd on {ifaces.ABSD}, plant on {ifaces.PLANT}: only "
                                   f"{', '.join(ifaces.FOLLOWERS)} runs off the default vcan0 rig")
    for item in items:
        if item.path.name not in ifaces.FOLLOWERS:
            item.add_marker(skip)


@pytest.fixture(scope="session")
def vcan():
    for name in dict.fromkeys((ifaces.ABSD, ifaces.PLANT)):
        why = absd_mod.ensure_vcan(name) if name.startswith("vcan") else absd_mod.ensure_up(name)
        if why:
            pytest.skip(f"no {name}: {why}")
    return CHANNEL


@pytest.fixture(scope="session")
def absd_binary(vcan):
    b = absd_mod.absd_bin()
    why = absd_mod.run_is_implemented(b)
    if why:
        pytest.skip(why)
    if not absd_mod.DEFAULT_CONFIG.exists():
        pytest.skip(f"{absd_mod.DEFAULT_CONFIG} missing")
    return b


@pytest.fixture
def start_absd(absd_binary):
    """Factory: start_absd(trigger="frame", env=None) -> a running Absd (env: added to its
    environment); stopped (SIGTERM) at teardown."""
    procs = []

    def start(trigger: str = "frame", env: dict[str, str] | None = None):
        p = absd_mod.Absd(absd_mod.DEFAULT_CONFIG, absd_binary, trigger=trigger,
                          env={**ifaces.absd_env(), **(env or {})} or None)
        procs.append(p)
        return p

    yield start
    for p in procs:
        p.stop(timeout=2.0)


@pytest.fixture(scope="session")
def out_dir() -> Path:
    p = Path(os.environ.get("ABSD_E2E_OUT", ROOT / "out" / "e2e"))
    p.mkdir(parents=True, exist_ok=True)
    return p


@pytest.fixture(scope="session")
def results():
    """name -> figures; printed as a table at the end and written to summary.json."""
    return _RESULTS


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if not _RESULTS:
        return
    tr = terminalreporter
    rig = "vcan0" if ifaces.DEFAULT else f"absd on {ifaces.ABSD}, plant on {ifaces.PLANT}"
    tr.write_sep("=", f"absd end-to-end figures (lockstep, {rig})")
    hdr = (f"{'scenario':16s} {'absd m':>8s} {'/oracle':>7s} {'/ideal':>6s} {'no-ABS m':>9s} {'/oracle':>7s} "
           f"{'lock s':>7s} {'yaw':>6s} {'lat m':>6s} {'mu err':>7s}")
    tr.write_line(hdr)
    for name, r in sorted(_RESULTS.items()):
        if "absd" not in r:
            tr.write_line(f"{name:16s} {json.dumps(r)[:100]}")
            continue
        a, n = r["absd"], r.get("noabs", {})
        f = lambda x, fmt: (fmt % x) if isinstance(x, (int, float)) else "-"  # noqa: E731
        tr.write_line(
            f"{name:16s} {f(a.get('stop_distance_m'), '%8.2f')} {f(a.get('ratio_to_oracle'), '%7.3f')} "
            f"{f(a.get('ratio_to_ideal'), '%6.3f')} "
            f"{f(n.get('stop_distance_m'), '%9.2f')} {f(n.get('ratio_to_oracle'), '%7.3f')} "
            f"{f(a.get('lock_time_max_s'), '%7.3f')} {f(a.get('max_yaw_deg'), '%6.1f')} "
            f"{f(a.get('max_lateral_m'), '%6.2f')} {f(r.get('mu_max_rel_err'), '%7.3f')}")
    out = Path(os.environ.get("ABSD_E2E_OUT", ROOT / "out" / "e2e"))
    out.mkdir(parents=True, exist_ok=True)
    name = os.environ.get("ABSD_E2E_SUMMARY", "summary.json")
    (out / name).write_text(json.dumps(_RESULTS, indent=2, default=float) + "\n")
    tr.write_line(f"written: {out / name}")
