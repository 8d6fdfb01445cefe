"""The generated tables' writers without a bus: tests/doc_table.py (the markers), the hostile
table of docs/results.md (tests/e2e/tables.py) from a hand-written summary.json
(data/hostile-summary.json: a CI run's figures), the speed table's parsing and rows
(benches/scripts/speed_table.py) on bench output written here, docs/service.md's gateway
table (tests/gateway/table.py) from data/gateway-figures (a fresh-clone run's figures),
docs/arm64-gateway.md's tables (tests/arm64/gateway_table.py) from data/arm64-gateway (the
figures, compare file and check lines of a whole tests/arm64/gateway run), and docs/can-port.md's
tables (tests/can_port/table.py) from data/can-port (a hand-written run.json and host.json of
tests/can_port/run: two scenarios on vcan0 and can0/can1, the driver's figures)."""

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


def _speed_table():
    import importlib.util
    spec = importlib.util.spec_from_file_location("speed_table", ROOT / "benches/scripts/speed_table.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


# What the benches print (their println! formats), with figures made up for the test.
CODEC_OUT = """\
absd   decode WHEEL_SPEEDS:           20.0 ns/frame (target <= 100)
absd   encode BRAKE_PRESSURE_CMD:     80.0 ns/frame (target <= 100)
cantools 45.1.0 decode:             2000.0 ns/frame
cantools 45.1.0 encode (no CRC):   24000.0 ns/frame
"""
CONTROL_OUT = "".join(
    f"four_wheel_step/{k}\n                        time:   [{lo} {u} {mid} {u} {hi} {u}]\n"
    for k, lo, mid, hi, u in [("two-time-scale", 69.0, 70.0, 71.0, "ns"), ("adaptive", 90, 93.4, 95, "ns"),
                              ("aware-20ms+2ms", 0.15, 0.153, 0.16, "µs"), ("pid", 78, 79, 80, "ns"),
                              ("rule-based", 79, 80, 81, "ns")])
STEP_OUT = """\
rust step (decode + supervise + ref speed + 4 controllers + encode): median 500 ns, min 450 ns CPU time per step (15 rounds of 200000; sink 3)
target <= 2000 ns: met
idle timer mode (in-memory bus, no traffic): CPU 2.50 % of one core over 5.0 s, 5000 steps (1000 per s), 0 overruns, 600 status frames
python step median_us 40.0 p10_us 39.0
"""
VM_OUT = """\
idle: CPU 16.50 % of one core over 10.0 s (utime+stime 165 ticks at 100 Hz)
idle: VmHWM: 6144 kB
idle: VmRSS: 6000 kB
idle: VmLck: 5120 kB
"""


def test_speed_table_reads_what_the_benches_print():
    st = _speed_table()
    c = st.parse_codec(CODEC_OUT)
    assert (c["decode_ns"], c["encode_ns"], c["cantools"]) == (20.0, 80.0, "45.1.0")
    assert (c["cantools_decode_ns"], c["cantools_encode_ns"]) == (2000.0, 24000.0)
    k = st.parse_criterion(CONTROL_OUT, "four_wheel_step")
    assert k["two-time-scale"] == 70.0 and k["aware-20ms+2ms"] == pytest.approx(153.0)
    assert set(k) == set(st.KINDS)
    s = st.parse_step(STEP_OUT)
    assert (s["median_ns"], s["idle_cpu_pct"], s["python_us"]) == (500.0, 2.5, 40.0)
    assert st.parse_vm(VM_OUT) == {"cpu_pct": 16.5, "hwm_kb": 6144.0, "lck_kb": 5120.0}
    assert "lck_kb" not in st.parse_vm(VM_OUT.replace("idle: VmLck: 5120 kB\n", ""))
    with pytest.raises(ValueError):
        st.parse_step("rust step: no median here\n")
    with pytest.raises(ValueError):
        st.parse_criterion("other_group/x\n time: [1 ns 2 ns 3 ns]\n", "four_wheel_step")
    assert st.callgrind_total("events: Ir\nsummary: 1234\ntotals: 1200\n") == 1200


def test_speed_table_rows_from_the_figures():
    st = _speed_table()
    f = {"codec": st.parse_codec(CODEC_OUT), "control_ns": st.parse_criterion(CONTROL_OUT, "four_wheel_step"),
         "step": st.parse_step(STEP_OUT), "vm": st.parse_vm(VM_OUT), "vm_in_guest": True,
         "instructions": {"decode": 204, "encode": 607, "two-time-scale": 811, "adaptive": 986,
                          "aware-20ms+2ms": 1287, "pid": 636, "rule-based": 531, "step": 8257}}
    md = st.render(f)
    rows = md.splitlines()
    assert rows[0] == "| what | figure | target | command |" and len(rows) == 2 + 9
    assert "| 20.0 ns, 204 instructions |" in md and "| 80.0 ns, 607 instructions |" in md
    assert "absd 100× / 300× faster" in md
    assert "| 70 ns, 811 instructions |" in md and "93 / 153 / 79 / 80 ns; 986 / 1287 / 636 / 531" in md
    assert "500 ns median CPU time, 8257 instructions" in md and "40.0 µs: absd 80× faster" in md
    assert "2.50 % of one core" in md and "peak RSS 6.0 MiB (VmHWM; mlockall as the test config sets it, 5.0 MiB locked)" in md
    assert "16.5 % CPU in the QEMU guest" in md
    f.pop("vm")
    assert "not measured in this run (--no-vm)" in st.render(f)


def test_gateway_table_from_a_runs_figures():
    from tests.gateway import table
    fig = table.parse((DATA / "gateway-figures").read_text())  # a fresh-clone run's figures
    assert fig["ctl_sigkill_s"].startswith("0.319 s (SIGKILL and restart")
    md = table.render(fig)
    rows = {r.split(" | ")[0].lstrip("| "): r.split(" | ")[1].rstrip(" |") for r in md.splitlines()[2:]}
    assert len(rows) == len(table.ROWS)
    assert rows["SIGKILL / SIGABRT / SIGSEGV and restart on a live bus, to a command controlling a slipping wheel"] \
        == "0.319 s / 0.315 s / 2.472 s"
    assert rows["wet_cobblestone in lockstep against the systemd-managed absd"] == "13.792 m (ideal 13.414 m) / 9.04 s"
    assert rows["the process"] == "CapEff=0000000000000000 NoNewPrivs=1 Seccomp=2 uid=63457"


def test_gateway_table_refuses_a_partial_run(tmp_path):
    from tests.gateway import table
    text = (DATA / "gateway-figures").read_text()
    partial = "\n".join(line for line in text.splitlines() if not line.startswith("ctl_sigsegv_s "))
    with pytest.raises(KeyError, match="ctl_sigsegv_s"):
        table.render(table.parse(partial))
    doc = tmp_path / "service.md"
    doc.write_text(_doc().replace("table:t", "table:gateway"))
    (tmp_path / "figures").write_text(partial)
    assert table.main(["--figures", str(tmp_path / "figures"), "--write", str(doc)]) == 1
    assert doc.read_text() == _doc().replace("table:t", "table:gateway")  # left as it was
    (tmp_path / "figures").write_text(text)
    assert table.main(["--figures", str(tmp_path / "figures"), "--write", str(doc)]) == 0
    assert "| 0.319 s / 0.315 s / 2.472 s |" in doc.read_text()


def _arm64_run(tmp_path, compare=None, figures=None):
    out = tmp_path / "out"
    out.mkdir(parents=True)
    for name in ("figures", "compare", "log"):
        (out / name).write_text((DATA / "arm64-gateway" / name).read_text())
    if compare is not None:
        (out / "compare").write_text(compare)
    if figures is not None:
        (out / "figures").write_text(figures)
    return out


def test_arm64_gateway_table_from_a_runs_files(tmp_path):
    from tests.arm64 import gateway_table as t
    md = t.render(_arm64_run(tmp_path), subset=False)
    assert md.startswith("`tests/arm64/gateway` (the whole arm64 suite): 634.1 s on the host (the image cached)")
    assert "41 checks passed, 0 failed: `install`, " in md
    for name, dist in (("high_mu", "47.83408647774921"), ("wet_cobblestone", "13.792125032013406")):
        assert any(r.startswith(f"| {name} (guest: ") and r.endswith(f"| {dist} | {dist} | yes |")
                   for r in md.splitlines()), name
    sub = t.render(_arm64_run(tmp_path / "s"), subset=True)
    assert sub.startswith("`tests/arm64/gateway --subset`") and len(t.SUBSET_ROWS) < len(t.FULL_ROWS)


def test_arm64_gateway_table_shows_a_difference_and_refuses_a_partial_run(tmp_path):
    from tests.arm64 import gateway_table as t
    compare = (DATA / "arm64-gateway" / "compare").read_text().replace(
        "split_mu 27.256177187479377 27.256177187479377", "split_mu 27.256177187479377 27.256177187479380")
    md = t.render(_arm64_run(tmp_path, compare=compare), subset=False)
    assert "| 27.256177187479377 | 27.256177187479380 | **no** |" in md
    text = (DATA / "arm64-gateway" / "figures").read_text()
    partial = "\n".join(line for line in text.splitlines() if not line.startswith("exec_to_ready_s "))
    out = _arm64_run(tmp_path / "p", figures=partial)
    doc = tmp_path / "arm64-gateway.md"
    doc.write_text(_doc().replace("table:t", "table:arm64-gateway"))
    assert t.main(["--out", str(out), "--write", str(doc)]) == 1
    assert doc.read_text() == _doc().replace("table:t", "table:arm64-gateway")  # left as it was
    assert t.main(["--out", str(_arm64_run(tmp_path / "f")), "--write", str(doc)]) == 0
    assert "| 13.792125032013406 | 13.792125032013406 | yes |" in doc.read_text()


def _can_port_run(tmp_path, edit=None, subset=False):
    """data/can-port (a hand-written whole run: two scenarios, the driver's figures) in a copy,
    edited by edit(run) when given."""
    out = tmp_path / "can-port"
    out.mkdir(parents=True)
    run = json.loads((DATA / "can-port" / "run.json").read_text())
    run["subset"] = subset
    if edit:
        edit(run)
    (out / "run.json").write_text(json.dumps(run))
    (out / "host.json").write_text((DATA / "can-port" / "host.json").read_text())
    return out


def test_can_port_table_from_a_runs_json(tmp_path):
    from tests.can_port import table as t
    out = _can_port_run(tmp_path)
    run = json.loads((out / "run.json").read_text())
    rows = t.compare(run)
    assert [r["scenario"] for r in rows] == ["high_mu", "wet_cobblestone"]
    assert all(r["equal"] and r["noabs_equal"] for r in rows)
    md = t.render(run, json.loads((out / "host.json").read_text()))
    lines = md.splitlines()
    assert ("| high_mu | 47.83408647774921 m | 47.83408647774921 m | yes | 57.0761528134921 m | 57.0761528134921 m "
            "| yes | 3151 / 3151 | 0 / – |") in lines
    # counters that rose over the can0 session, from 0: the rise; the state unchanged: as it is
    assert "| qdisc requeues / drops | 412 / 0 | 865 / 0 |" in lines
    assert "| can state | ERROR-ACTIVE | ERROR-ACTIVE |" in lines
    assert "| TX frames / errors / dropped | 8043 / 0 / 0 | 17236 / 0 / 0 |" in lines
    assert "500000 bit/s, restart-ms 100, txqueuelen 10, qdisc pfifo_fast" in md
    assert "`tests/can_port/run` at 59fb6d6 (2026-12-24 12:30 UTC)" in md
    assert "388 s on the host (guest on virtual time, -icount)" in md


def test_can_port_table_shows_a_difference_and_a_state_change(tmp_path):
    from tests.can_port import table as t

    def edit(run):
        run["sessions"]["can0"]["summary"]["wet_cobblestone"]["absd"]["stop_distance_m"] = 13.792125032013407
        run["ports"]["before"]["can0"]["requeues"] = 5
        run["ports"]["after"]["can0"]["state"] = "ERROR-PASSIVE"
    run = json.loads((_can_port_run(tmp_path, edit) / "run.json").read_text())
    rows = {r["scenario"]: r for r in t.compare(run)}
    assert not rows["wet_cobblestone"]["equal"] and rows["wet_cobblestone"]["noabs_equal"]
    assert rows["high_mu"]["equal"]
    md = t.render(run, {})
    assert "| wet_cobblestone | 13.792125032013406 m | 13.792125032013407 m | **no** |" in md
    assert "| can state | ERROR-ACTIVE → ERROR-PASSIVE | ERROR-ACTIVE |" in md
    assert "| qdisc requeues / drops | +407 (5 → 412) / 0 | 865 / 0 |" in md


def test_can_port_table_refuses_a_partial_run_and_writes_its_block(tmp_path):
    from tests.can_port import table as t
    doc = tmp_path / "can-port.md"
    text = _doc().replace("table:t", "table:can-port") + _doc().replace("table:t", "table:can-port-subset")
    doc.write_text(text)
    # the can0 session never left its figures: nothing to compare, the file left as it was
    partial = _can_port_run(tmp_path / "p", lambda run: run["sessions"]["can0"].update(summary={}))
    assert t.main(["--out", str(partial), "--write", str(doc)]) == 1
    no_ports = _can_port_run(tmp_path / "n", lambda run: run["ports"].pop("after"))
    assert t.main(["--out", str(no_ports), "--write", str(doc)]) == 1
    # a whole run's JSON is not the subset's block, nor the reverse
    assert t.main(["--out", str(_can_port_run(tmp_path / "w")), "--subset", "--write", str(doc)]) == 1
    assert doc.read_text() == text
    assert t.main(["--out", str(_can_port_run(tmp_path / "s", subset=True)), "--subset", "--write", str(doc)]) == 0
    new = doc.read_text()
    head, sub = new.split("<!-- table:can-port-subset ")
    assert "old" in head and "| high_mu | 47.83408647774921 m |" in sub
    assert "written by `tests/can_port/run --subset`" in sub


def test_frame_loss_table_from_a_runs_figures(tmp_path):
    """tests/matrix/frame_loss.py's table from a whole run's figures (data/frame-loss.json):
    ratios to the case without loss, the distrusted inputs grouped by why, and the block
    replaced in a document without touching the rest."""
    from tests.matrix import frame_loss as fl

    results = json.loads((DATA / "frame-loss.json").read_text())
    block = fl.table(results)
    rows = [r for r in block.splitlines() if r.startswith("| high_mu")]
    assert [r.split(" | ")[1] for r in rows] == ["none", "loss 1 %", "loss 5 %", "loss 20 %", "stall 100 ms"]
    hm = results["high_mu"]
    ratio = hm["stall 100 ms"]["distance_m"] / hm["none"]["distance_m"]
    assert rows[-1].endswith(f"| {ratio:.3f} |") and rows[0].endswith("| 1.000 |")
    assert "| wheel speed fl, fr, rl, rr: second sender |" in rows[3]
    assert "| no |" in rows[1]
    doc = tmp_path / "doc.md"
    doc.write_text("# Frame loss\n\nbefore\n\n<!-- table:frame-loss old -->\nold\n<!-- /table:frame-loss -->\nafter\n")
    doc_table.write(doc, fl.NAME, fl.COMMAND, block)
    text = doc.read_text()
    assert text.startswith("# Frame loss\n\nbefore\n\n") and text.endswith("<!-- /table:frame-loss -->\nafter\n")
    assert "old\n" not in text and text.count("| high_mu |") == 5
