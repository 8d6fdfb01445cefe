"""absd's config of a cell: the data sheet's figures, the base's [controller], valid TOML."""

import subprocess
import tomllib

import pytest

from tests.matrix import cells, config
from tests.plant.absd import absd_bin
from tests.plant.brakes import HYDRAULICS
from tests.plant.car_catalogue import DATA_SHEETS


def test_wheels_vehicle_and_actuator_come_from_the_data_sheet():
    base = config.load_base()
    sheet, hyd = DATA_SHEETS["suv"], HYDRAULICS["15+3ms"]
    d = config.cell_config(base, sheet, hyd, "per-wheel")
    loads = sheet.static_loads()
    for i, w in enumerate(config.WHEEL_KEYS):
        t = d["wheels"][w]
        assert (t["radius_m"], t["inertia_kgm2"]) == (0.35, 1.0)
        assert t["normal_load_n"] == pytest.approx(loads[i], abs=0.05)
        assert t["torque_per_bar"] == (28.0 if i < 2 else 12.0)
        assert t["actuator"] == {"lag_s": 0.015, "dead_time_s": 0.003, "build_rate_bar_per_s": 1500.0,
                                 "dump_rate_bar_per_s": 2500.0}
    assert d["vehicle"] == {"mass_kg": 1850.0, "cg_height_m": 0.65, "wheelbase_m": 2.85}
    assert not any(k.startswith("actuator_") and k != "actuator_aware" for k in d["controller"])
    legacy = config.cell_config(base, sheet, hyd, "legacy")
    c = legacy["controller"]
    assert (c["actuator_lag_s"], c["actuator_dead_time_s"]) == (0.015, 0.003)
    assert c["actuator_rise_rate_nm_per_s"] == 1500.0 * 28.0  # bar/s x the front gain
    assert c["actuator_fall_rate_nm_per_s"] == 2500.0 * 28.0
    # everything else of [controller] is the base's, unchanged: no per-cell tuning
    strip = lambda t: {k: v for k, v in t.items() if k not in config.LEGACY_ACTUATOR}  # noqa: E731
    assert strip(c) == strip(base["controller"])
    assert "actuator" not in legacy["wheels"]["fl"]


def test_not_aware_means_no_actuator_keys_at_all():
    base = config.load_base()
    base["controller"] = {"kind": "two-time-scale", "slip_ref": 0.15}
    for form in config.ACTUATOR_FORMS:
        d = config.cell_config(base, DATA_SHEETS["van"], HYDRAULICS["25+5ms"], form)
        assert d["controller"] == base["controller"]
        assert all("actuator" not in d["wheels"][w] for w in config.WHEEL_KEYS)


def test_toml_writer_round_trips(tmp_path):
    d = {"a": 1, "b": 2.5, "c": "x\"y", "d": True, "e": [1.0, 2.0], "t": {"u": {"v": 1}, "w": "z"},
         "odd key": {"x": 0}}
    p = config.write(d, tmp_path / "x.toml")
    assert tomllib.loads(p.read_text()) == d
    with pytest.raises(ValueError, match="cannot write"):
        config.dumps({"n": float("nan")})


@pytest.mark.parametrize("rate", [1000, 100, 50])
def test_input_rate_variants_write_the_loop_and_the_wheel_speed_cycle(rate):
    base = config.load_base()
    sheet, hyd = DATA_SHEETS["hatchback"], HYDRAULICS["10ms"]
    timer = config.cell_config(base, sheet, hyd, "per-wheel", loop=("timer", rate))
    assert (timer["loop"]["trigger"], timer["loop"]["period_ms"]) == ("timer", 1.0)
    assert timer["outputs"]["status"] == base["outputs"]["status"]
    frame = config.cell_config(base, sheet, hyd, "per-wheel", loop=("frame", rate))
    assert (frame["loop"]["trigger"], frame["loop"]["period_ms"]) == ("frame", 1000.0 / rate)
    for d in (timer, frame):  # the car's wheel-speed cycle, not abs.dbc's 1 ms
        assert [d["inputs"]["wheel_speed"][w]["cycle_ms"] for w in config.WHEEL_KEYS] == [1000.0 / rate] * 4
        assert d["inputs"]["wheel_speed"]["fl"]["signal"] == base["inputs"]["wheel_speed"]["fl"]["signal"]
    # status pages at most once per step: the base's 10 ms interval, or the period if longer
    assert frame["outputs"]["status"]["interval_ms"] == max(base["outputs"]["status"]["interval_ms"], 1000.0 / rate)
    for d in (timer, frame):  # a variant is how absd steps, never a tuning or the true gain
        assert d["controller"] == config.cell_config(base, sheet, hyd, "per-wheel")["controller"]
        assert [d["wheels"][w]["torque_per_bar"] for w in config.WHEEL_KEYS] == sheet.vehicle.brake_gains()


def test_a_gain_cell_gets_the_data_sheet_config():
    from tests.matrix import run

    c = cells.Cell("suv", "mf", "15+3ms", "mf_wet")
    assert run._config_key(c.with_variant(cells.Variant(gain=0.75))) == run._config_key(c)


def test_held_on_repeat_writes_its_key_and_nothing_else():
    from tests.matrix import run

    c = cells.Cell("suv", "mf", "15+3ms", "mf_wet")
    ring = cells.Variant(sensor="tone_ring", held_on_repeat=True)
    assert ring.tag == "tone_ring+held_on_repeat"
    assert run._config_key(c.with_variant(ring)) != run._config_key(c.with_variant(cells.Variant(sensor="tone_ring")))
    base = config.load_base()
    sheet, hyd = DATA_SHEETS["suv"], HYDRAULICS["15+3ms"]
    d = config.cell_config(base, sheet, hyd, "per-wheel", held_on_repeat=True)
    assert [d["inputs"]["wheel_speed"][w]["held_on_repeat"] for w in config.WHEEL_KEYS] == [True] * 4
    plain = config.cell_config(base, sheet, hyd, "per-wheel")
    assert not any("held_on_repeat" in plain["inputs"]["wheel_speed"][w] for w in config.WHEEL_KEYS)
    d["inputs"]["wheel_speed"] = plain["inputs"]["wheel_speed"]
    assert d == plain  # the key and nothing else


@pytest.mark.skipif(not absd_bin().exists(), reason=f"no absd binary at {absd_bin()}")
def test_absd_accepts_every_generated_config(tmp_path):
    """Base cells and the timer variants; the frame variants at a 10 or 20 ms period are absd's
    to accept or refuse (its discrete-law checks against the period: the matrix reports it)."""
    base = config.load_base()
    form = config.resolve_actuator_keys("auto", base)
    loops = [(None, False), (None, True)] + [(("timer", r), False) for r in (1000, 100, 50)]
    for v, h in sorted({(c.vehicle, c.hydraulics) for c in cells.all_cells()}):
        for loop, rep in loops:
            d = config.cell_config(base, DATA_SHEETS[v], HYDRAULICS[h], form, loop=loop, held_on_repeat=rep)
            p = config.write(d, tmp_path / f"{v}-{h}-{loop}-{rep}.toml")
            r = subprocess.run([str(absd_bin()), "check-config", "--config", str(p)], capture_output=True, text=True)
            assert r.returncode == 0, f"{v} {h} {loop} ({form}): {r.stdout}{r.stderr}"
            assert config.check(p) is None
