"""The DBC corpus of the differential tests, from the cantools and opendbc ecosystems.

* dbc/abs.dbc (the project's matrix);
* every DBC file of the opendbc package in the venv (opendbc/dbc/*.dbc);
* every DBC opendbc generates at run time (Honda, Hyundai CAN FD, Subaru, Toyota TNGA, ...:
  ``opendbc.get_generated_dbcs()``), written to files under their opendbc names so that absd
  infers their checksum family from the file name as opendbc does;
* cantools' own test DBCs (tests/files/dbc of the pinned cantools sdist, fetched from PyPI with
  ``pip download`` and checked against its sha256): long names, extended multiplexing,
  CAN FD, J1939, odd corners of the grammar.

Everything lands in target/dbc-corpus (build output, not committed); the sdist is fetched once.
"""

from __future__ import annotations

import hashlib
import importlib.resources
import subprocess
import sys
import tarfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
CACHE = REPO / "target" / "dbc-corpus"
CANTOOLS_VERSION = "45.1.0"
CANTOOLS_SDIST_SHA256 = "ea1619f3d6108a1c3ecd0f81c952ff2dffd023b244704f6f7a17c4f4dca75f73"


def opendbc_files() -> list[Path]:
    root = importlib.resources.files("opendbc") / "dbc"
    return sorted(Path(str(p)) for p in root.iterdir() if str(p).endswith(".dbc"))


def opendbc_generated() -> list[Path]:
    """opendbc's generated DBCs as files named like opendbc names them (NAME.dbc)."""
    from opendbc import get_generated_dbcs

    out_dir = CACHE / "opendbc-generated"
    out_dir.mkdir(parents=True, exist_ok=True)
    out = []
    for name, content in sorted(get_generated_dbcs().items()):
        p = out_dir / f"{name}.dbc"
        if not p.exists() or p.read_text() != content:
            p.write_text(content)
        out.append(p)
    return out


def cantools_test_files() -> list[Path]:
    """tests/files/dbc/*.dbc of the cantools sdist (fetched once; fails loudly without PyPI)."""
    dest = CACHE / f"cantools-{CANTOOLS_VERSION}-tests"
    done = dest / ".complete"
    if not done.exists():
        dl = CACHE / "sdist"
        dl.mkdir(parents=True, exist_ok=True)
        sdist = dl / f"cantools-{CANTOOLS_VERSION}.tar.gz"
        if not sdist.exists():
            subprocess.run(
                [sys.executable, "-m", "pip", "download", f"cantools=={CANTOOLS_VERSION}", "--no-binary", ":all:",
                 "--no-deps", "--disable-pip-version-check", "-q", "-d", str(dl)],
                check=True,
            )
        digest = hashlib.sha256(sdist.read_bytes()).hexdigest()
        if digest != CANTOOLS_SDIST_SHA256:
            raise RuntimeError(f"{sdist}: sha256 {digest}, expected {CANTOOLS_SDIST_SHA256}")
        dest.mkdir(parents=True, exist_ok=True)
        prefix = f"cantools-{CANTOOLS_VERSION}/tests/files/dbc/"
        with tarfile.open(sdist) as t:
            for m in t.getmembers():
                if m.isfile() and m.name.startswith(prefix) and m.name.lower().endswith(".dbc") and "/" not in m.name[len(prefix):]:
                    (dest / Path(m.name).name).write_bytes(t.extractfile(m).read())
        done.write_text(CANTOOLS_VERSION)
    return sorted(p for p in dest.iterdir() if p.suffix.lower() == ".dbc")


def corpus() -> list[tuple[Path, str]]:
    """(path, origin) of every DBC: origin is abs, opendbc, opendbc-generated or cantools-tests."""
    return (
        [(REPO / "dbc" / "abs.dbc", "abs")]
        + [(p, "opendbc") for p in opendbc_files()]
        + [(p, "opendbc-generated") for p in opendbc_generated()]
        + [(p, "cantools-tests") for p in cantools_test_files()]
    )
