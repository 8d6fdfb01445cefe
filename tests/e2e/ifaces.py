"""Which CAN interfaces the end-to-end braking tests use: absd's and the plant's.

Default both vcan0. ``ABSD_E2E_IFACE`` is absd's interface (passed to absd as
``ABSD__CAN__IFACE``, the documented override of ``[can] iface``; candump captures record it),
``ABSD_E2E_PLANT_IFACE`` the plant's (default: absd's). Two different ones must be two nodes of
one bus, e.g. can0 and can1 on the emulated Kvaser cards of ``tests/vm/run-in-vm --can kvaser``
(tests/can_port/run). Only test_braking.py follows them; while they differ from vcan0 the other
files of the suite are skipped (tests/e2e/conftest.py), since their attackers, feeds and configs
are on vcan0.
"""

from __future__ import annotations

import os

ABSD = os.environ.get("ABSD_E2E_IFACE") or "vcan0"
PLANT = os.environ.get("ABSD_E2E_PLANT_IFACE") or ABSD
#: True on the default rig (absd and the plant both on vcan0).
DEFAULT = ABSD == PLANT == "vcan0"
#: Files that follow ABSD and PLANT; the rest of tests/e2e needs the default rig.
FOLLOWERS = ("test_braking.py",)


def absd_env() -> dict[str, str]:
    """The environment that puts absd on ABSD (nothing on the default rig: the test config's
    ``iface = "vcan0"`` stands)."""
    return {} if ABSD == "vcan0" else {"ABSD__CAN__IFACE": ABSD}
