"""The generated tables' writers without a bus: tests/doc_table.py (the markers) and the hostile
table of docs/results.md (tests/e2e/tables.py) from a hand-written summary.json
(data/hostile-summary.json: a CI run's figures)."""

import json
from pathlib import Path

import pytest

from tests import doc_table
from tests.e2e import tables

DATA = Path(__file__).parent / "data"
ROOT = Path(__file__).resolve().parents[3]


def _doc(body: str = "old\n") -> str:
    return ("# Doc\n\nbefore\n\n<!-- table:t written by old-cmd; do not edit by hand -->\n\n" + body
            + "\n<!-- /table:t -->\n\nafter\n")


def test_replace_keeps_everything_outside_the_block():
    new = doc_table.replace(_doc(), "t", "new-cmd", "| a |\n|---|\n| 1 |")
    assert new == _doc("| a |\n|---|\n| 1 |\n").replace("old-cmd", "new-cmd")
    assert doc_table.replace(new, "t", "new-cmd", "| a |\n|---|\n| 1 |") == new  # idempotent


@pytest.mark.parametrize("text", [
    "no markers\n",
    _doc() + _doc(),  # doubled
    "<!-- /table:t -->\n<!-- table:t written by x; do not edit by hand -->\n",  # out of order
    "<!-- table:t written by x; do not edit by hand -->\n",  # never closed
])
def test_replace_refuses_without_exactly_one_block(text):
    with pytest.raises(ValueError):
        doc_table.replace(text, "t", "cmd", "body")


def test_hostile_table_from_a_summary():
    s = json.loads((DATA / "hostile-summary.json").read_text())
    rows = tables.rows(s)
    assert [r[0].split(":")[0] for r in rows] == [
        "none (reference)", "flood", "lone spoofer", "second sender interleaved with the real WHEEL_SPEEDS one",
        "SecOC on", "SecOC on"]
    assert all(len(r) == 8 for r in rows)
    none, flood, lone, second, secoc, replay = rows
    assert none[6:] == ["13.79 m", "18.30 m"]
    assert "96158 frames/s (1,270,348 frames)" in flood[0]
    assert flood[1:] == ["0", "0", "0.002 s", "0.042 s", "21", "15.65 m", "18.30 m"]
    assert lone[4] == "– (absd keeps commanding the driver's pressure)" and lone[5] == "2288"
    assert second[5] == "25"
    assert secoc[3] == "– (authentication failures only)" and secoc[5].startswith("24, all idle steps")
    assert "1778 replayed authentic frames (of 872 recorded)" in replay[0]
    assert replay[1:] == ["0", "0", "–", "–", "2878 in the whole stop (reference 2878)",
                          "13.792 m (reference 13.792 m)", "–"]


def test_hostile_table_refuses_a_partial_summary(tmp_path):
    s = json.loads((DATA / "hostile-summary.json").read_text())
    del s["hostile_flood"]
    (tmp_path / "summary.json").write_text(json.dumps(s))
    doc = tmp_path / "doc.md"
    doc.write_text(_doc().replace("table:t", "table:hostile"))
    before = doc.read_text()
    assert tables.main(["--summary", str(tmp_path / "summary.json"), "--write", str(doc)]) == 1
    assert doc.read_text() == before


def test_hostile_table_writes_its_block(tmp_path):
    doc = tmp_path / "results.md"
    doc.write_text((ROOT / "docs" / "results.md").read_text())
    assert tables.main(["--summary", str(DATA / "hostile-summary.json"), "--write", str(doc)]) == 0
    text = doc.read_text()
    assert "| SecOC on: 1778 replayed authentic frames (of 872 recorded)" in text
    assert text.count("<!-- table:hostile written by ") == 1 and text.count("<!-- /table:hostile -->") == 1
