"""`absd report` as a real browser draws it: Debian's Chromium, headless.

The report of the recorded e2e capture (tests/data/wet_cobblestone-lockstep.log) is opened in
Chromium; the test takes a screenshot and checks that the page is not blank, that every plot
colour is drawn (absd::report's palette: wheel speed, reference speed, slip, commanded and
driver pressure, mu, the intervention rows and the ACTIVE mode band of the timeline), and, from the DOM after layout, that the five SVG
figures are rendered with their size. Chromium is installed from Debian's packages when
missing (as root). The screenshot is kept in $ABSD_REPORT_OUT (default out/report).

Run: .venv/bin/python -m pytest -q tests/report
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CAPTURE = ROOT / "tests" / "data" / "wet_cobblestone-lockstep.log"
CONFIG = ROOT / "tests" / "e2e" / "absd-test.toml"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--hide-scrollbars"]
# absd::report::plot's colours (RGB) and how many pixels of each a correct page shows at least.
COLOURS = {
    "wheel speed": ((0x1F, 0x77, 0xB4), 2000),
    "reference speed": ((0x00, 0x00, 0x00), 2000),
    "slip": ((0xD6, 0x27, 0x28), 2000),
    "commanded pressure": ((0x2C, 0xA0, 0x2C), 2000),
    "driver pressure": ((0xFF, 0x7F, 0x0E), 500),
    "mu estimate": ((0x94, 0x67, 0xBD), 2000),
    "ABS intervention rows": ((0x17, 0xBE, 0xCF), 2000),
    "ACTIVE mode band": ((0x98, 0xDF, 0x8A), 2000),
}
SIZE = (1300, 2700)


def chromium() -> str:
    for name in ("chromium", "chromium-browser"):
        p = shutil.which(name)
        if p:
            return p
    if os.geteuid() != 0:
        pytest.fail("chromium is not installed and this is not root: apt-get install chromium")
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    subprocess.run(["apt-get", "update", "-q"], check=True, env=env, stdout=subprocess.DEVNULL)
    subprocess.run(["apt-get", "install", "-y", "-q", "--no-install-recommends", "chromium"], check=True, env=env,
                   stdout=subprocess.DEVNULL)
    p = shutil.which("chromium")
    assert p, "apt-get install chromium did not provide /usr/bin/chromium"
    return p


def browser(exe: str, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    with tempfile.TemporaryDirectory() as profile:
        return subprocess.run([exe, *FLAGS, f"--user-data-dir={profile}", *args],
                              capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    absd = Path(os.environ.get("ABSD_BIN", ROOT / "target" / "release" / "absd"))
    if not absd.exists():
        pytest.fail(f"{absd} not built (cargo build --release)")
    out = tmp_path_factory.mktemp("report") / "report.html"
    r = subprocess.run([str(absd), "report", str(CAPTURE), "--config", str(CONFIG), "-o", str(out)],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    return out


def test_screenshot_shows_every_curve(page):
    from PIL import Image

    exe = chromium()
    keep = Path(os.environ.get("ABSD_REPORT_OUT", ROOT / "out" / "report"))
    keep.mkdir(parents=True, exist_ok=True)
    png = keep / "report.png"
    r = browser(exe, f"--window-size={SIZE[0]},{SIZE[1]}", f"--screenshot={png}", page.as_uri())
    assert png.exists(), f"no screenshot: {r.stderr[-2000:]}"
    img = Image.open(png).convert("RGB")
    assert img.size == SIZE
    px = list(img.get_flattened_data() if hasattr(img, "get_flattened_data") else img.getdata())
    # not blank: most of the page is white, but far from all of it
    white = sum(1 for p in px if p == (255, 255, 255))
    assert 0.3 < white / len(px) < 0.97, f"{white / len(px):.3f} of the page is white"

    def near(p, c, tol=40):
        return abs(p[0] - c[0]) + abs(p[1] - c[1]) + abs(p[2] - c[2]) <= tol

    counts = {}
    for name, (c, least) in COLOURS.items():
        counts[name] = sum(1 for p in px if near(p, c))
    print("\nreport screenshot pixels per colour:", counts)
    missing = {n: counts[n] for n, (_, least) in COLOURS.items() if counts[n] < least}
    assert not missing, f"colours drawn too little: {missing}"
    # the four wheel figures sit side by side in pairs: slip red appears in both halves
    left = sum(1 for i, p in enumerate(px) if i % SIZE[0] < SIZE[0] // 2 and near(p, COLOURS["slip"][0]))
    assert 0.3 < left / counts["slip"] < 0.7, f"slip pixels left/right {left}/{counts['slip'] - left}"


def test_five_figures_are_laid_out(page, tmp_path):
    exe = chromium()
    probe = tmp_path / "probe.html"
    html = page.read_text()
    script = ("<script>document.title='svgs:'+[...document.querySelectorAll('svg')]"
              ".map(s=>{const r=s.getBoundingClientRect();return Math.round(r.width)+'x'+Math.round(r.height)})"
              ".join(',')</script>")
    probe.write_text(html.replace("</body>", script + "</body>"))
    r = browser(exe, f"--window-size={SIZE[0]},{SIZE[1]}", "--dump-dom", probe.as_uri())
    m = re.search(r"<title>svgs:([^<]*)</title>", r.stdout)
    assert m, f"no probe result in the DOM: {r.stdout[:500]} {r.stderr[-1000:]}"
    sizes = [tuple(int(x) for x in s.split("x")) for s in m[1].split(",") if s]
    print(f"\nrendered SVG sizes: {sizes}")
    assert len(sizes) == 5
    assert all(w >= 600 and h >= 200 for w, h in sizes), sizes
