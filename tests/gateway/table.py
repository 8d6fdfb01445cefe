"""docs/service.md's table of the systemd-booted guest's figures, written from a gateway run.

    .venv/bin/python -m tests.gateway.table --figures out/gateway/figures --write docs/service.md

tests/gateway/run leaves its figures in out/gateway/figures, one per line: a key, then the
figure (a value and, in parentheses, what it measured). This prints the table, or with
``--write`` replaces the block between ``<!-- table:gateway ...-->`` and ``<!-- /table:gateway -->``
(tests/doc_table.py). A key missing from the file (a check that did not get that far) is an
error, and the file is then left as it was. tests/run-all calls this after a gateway run in which
every check passed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests import doc_table  # noqa: E402

NAME = "gateway"
CMD = ("`.venv/bin/python -m tests.gateway.table --figures out/gateway/figures --write docs/service.md` "
       "from the gateway run")

#: (row label, the keys whose figures it shows, joined by " / ").
ROWS = (
    ("boot (kernel start) to absd READY=1 on vcan0, after the reboot", ("boot_to_ready_s",)),
    ("ExecMainStart to READY=1 at boot / at the package's start", ("exec_to_ready_boot_s", "exec_to_ready_s")),
    ("`dpkg -i` (README block) to the loop running on vcan0", ("install_to_running_s",)),
    ("vcan0 appearing (networkd restart) to the loop running, absd waiting meanwhile",
     ("interface_appears_to_running_s",)),
    ("the process", ("sandbox",)),
    ("commands while a feeder sends 3 s of inputs (1 kHz)", ("commands_in_3s",)),
    ("`journalctl -u absd ABSD_FAULT=timeout` after the feeder stops", ("journal_timeout_entries",)),
    ("`systemctl reload` to \"last reload applied\" in STATUS=", ("reload_applied_s",)),
    ("`systemctl reload` during an ABS stop to the first command controlling a slipping wheel",
     ("ctl_reload_s",)),
    ("`systemctl stop` during an ABS stop (feeder: 100 bar, wheels at 50 % slip)", ("stop_s", "handback")),
    ("SIGSTOP to the new process / to its READY=1 (WatchdogSec=1s)", ("watchdog_restart_s", "watchdog_ready_s")),
    ("SIGSTOP, watchdog kill and restart on a live bus, to a command controlling a slipping wheel",
     ("ctl_watchdog_s",)),
    ("SIGKILL / SIGABRT / SIGSEGV to the new process running (observed, polling every 0.1 s)",
     ("sigkill_restart_s", "sigabrt_restart_s", "sigsegv_restart_s")),
    ("SIGKILL / SIGABRT / SIGSEGV and restart on a live bus, to a command controlling a slipping wheel",
     ("ctl_sigkill_s", "ctl_sigabrt_s", "ctl_sigsegv_s")),
    ("SIGKILLs until the start limit fails the unit", ("start_limit_kills",)),
    ("SCHED_FIFO and mlockall with the drop-in and `require_realtime`", ("realtime",)),
    ("`systemd-analyze security absd.service` (online, in the guest)", ("security_online",)),
    ("wet_cobblestone in lockstep against the systemd-managed absd", ("plant_wet_cobblestone", "plant_wall_s")),
)


def parse(text: str) -> dict[str, str]:
    """{key: figure} from a figures file (the first word of a line is its key)."""
    out = {}
    for line in text.splitlines():
        key, _, rest = line.strip().partition(" ")
        if key:
            out[key] = rest.strip()
    return out


#: Keys whose description (the parenthesised tail of the figure) only repeats the row's label.
BARE = {"boot_to_ready_s", "exec_to_ready_boot_s", "exec_to_ready_s", "install_to_running_s",
        "interface_appears_to_running_s", "journal_timeout_entries", "reload_applied_s", "ctl_reload_s",
        "stop_s", "watchdog_ready_s", "ctl_watchdog_s", "ctl_sigkill_s", "ctl_sigabrt_s", "ctl_sigsegv_s",
        "security_online", "plant_wall_s"}


def cell(key: str, figure: str) -> str:
    """One key's figure as the table shows it: bare where the label says what it is; the stop
    distance to the millimetre."""
    if key in BARE and figure.endswith(")") and " (" in figure:
        figure = figure[:figure.index(" (")]
    if key == "plant_wet_cobblestone":
        words = [f"{float(w):.3f}" if w.replace(".", "", 1).isdigit() else w for w in figure.split(" ")]
        figure = " ".join(words)
    return figure.replace("|", "\\|")


def render(fig: dict[str, str]) -> str:
    """The table (KeyError names the keys the figures lack)."""
    missing = [k for _, keys in ROWS for k in keys if k not in fig]
    if missing:
        raise KeyError(f"not in the figures: {', '.join(missing)}")
    lines = ["| what | figure |", "|---|---|"]
    for label, keys in ROWS:
        lines.append(f"| {label} | {' / '.join(cell(k, fig[k]) for k in keys)} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--figures", type=Path, required=True, help="out/gateway/figures of a gateway run")
    ap.add_argument("--write", type=Path, help="the Markdown file whose table:gateway block to rewrite")
    a = ap.parse_args(argv)
    return doc_table.run("tests.gateway.table", a.write, NAME, CMD,
                         lambda: render(parse(a.figures.read_text())))


if __name__ == "__main__":
    sys.exit(main())
