"""tests/matrix/summary.py: parsing a sweep's table, and docs/results.md's sweep summary being what
the committed docs/results/matrix-*.md give (a table edited by hand, or a sweep re-run without
rewriting the summary, fails here)."""

from pathlib import Path

from tests.matrix import summary

ROOT = Path(__file__).resolve().parents[2]
TABLES = [ROOT / "docs" / "results" / f"matrix-{s}.md" for s in ("base", "rate", "sensor", "gain", "checkerboard")]

CHECKER = """<!-- tests/matrix/run --transport pipe --sweep checkerboard --subset all --config x.toml; 2 cells, 3 s; absd a -->
| vehicle | tyres | hydraulics | road | v0 km/h | oracle m | absd / oracle | targets |
|---|---|---|---|---|---|---|---|
| hatchback | burckhardt | 10ms | checker dry/snow 5m | 80 | 38.24 | 1.210 | distance MISS (1.210) |
| van | mf | 25+5ms | mf checker dry/snow 5m | 80 | 40.01 | 1.440 | distance MISS (1.440) |

config A: 0/2 targets PASS (distance 0/2)
"""


def test_variant_tags():
    v = summary._variant("timer-100Hz+tone_ring+gain0.75")
    assert (v.trigger, v.rate_hz, v.sensor, v.gain) == ("timer", 100, "tone_ring", 0.75)
    v = summary._variant("tone_ring+held_on_repeat")
    assert (v.sensor, v.held_on_repeat, v.tag) == ("tone_ring", True, "tone_ring+held_on_repeat")
    assert summary._variant("base") == summary.cells_mod.BASE
    assert summary._variant("frame-50Hz").tag == "frame-50Hz"
    v = summary._variant("noise0.05")
    assert (v.sensor, v.noise_radps, v.tag) == ("ideal", 0.05, "noise0.05")


def test_parse_and_checkerboard_row(tmp_path):
    p = tmp_path / "matrix-checkerboard.md"
    p.write_text(CHECKER)
    t = summary.parse(p)
    assert (t["sweep"], t["cells"], t["seconds"], len(t["rows"])) == ("checkerboard", 2, 3, 2)
    r = t["rows"][1]
    assert (r["kind"], r["variant"], r["ratio"], r["targets"], r["not_run"]) == (
        "checkerboard", "base", 1.44, {"distance": False}, None)
    row = summary.checkerboard_rows(t)[0]
    assert row[0] == "checkerboard (2; 3 s)"
    assert row[2] == "1.320 × the oracle (geometric mean; 1.210-1.440), target 1.05 missed on all 2"


def test_limits_per_hydraulics():
    rs = [{"variant": "tone_ring", "hydraulics": h, "kind": "uniform"} for h in ("10ms", "25+5ms")]
    assert summary._limit(rs) == "≤ 1.03 × (10ms) / 1.05 × (25+5ms)"
    assert summary._limit([dict(r, variant="timer-50Hz") for r in rs]) == "≤ 1.08 ×"


def test_docs_summary_is_the_committed_tables():
    doc = (ROOT / "docs" / "results.md").read_text()
    expect = summary.doc_table.replace(doc, summary.NAME, summary.CMD,
                                       summary.table({t["sweep"]: t for t in map(summary.parse, TABLES)}))
    assert doc == expect, f"docs/results.md's sweep summary is stale: run {summary.CMD}"
