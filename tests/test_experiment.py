"""Experiments end to end on the bicycle plant (short runs): files written, numbers consistent."""

import json

import pytest

from controller.experiment import PlantSpec, format_sweep, paper_table, speed_sweep
from controller.params import Params


def test_paper_table_writes_runs_table_and_figures(tmp_path, l_track):
    res = paper_table(l_track, PlantSpec("bicycle"), Params(), laps=1, out_dir=tmp_path)
    for name in ("run_roll_on.json", "run_roll_off.json", "table.txt", "compare.json", "ltr_vs_ay.png", "ltr_vs_ay.svg"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert (tmp_path / "ltr_vs_ay.png").read_bytes()[:4] == b"\x89PNG"
    assert "<svg" in (tmp_path / "ltr_vs_ay.svg").read_text()[:500]
    cmp = json.loads((tmp_path / "compare.json").read_text())
    on = json.loads((tmp_path / "run_roll_on.json").read_text())
    off = json.loads((tmp_path / "run_roll_off.json").read_text())
    assert on["meta"]["roll"] is True and off["meta"]["roll"] is False
    # the table's columns are the runs' own summaries: B = roll OFF, A = roll ON
    m = cmp["metrics"]["mean_lap_time_s"]
    assert m["a"] == pytest.approx(on["summary"]["mean_lap_time_s"])
    assert m["b"] == pytest.approx(off["summary"]["mean_lap_time_s"])
    assert "Mean lap time" in res["table"] and "roll OFF" in res["table"]


def test_speed_sweep_reports_the_highest_clean_vmax(tmp_path, l_track):
    res = speed_sweep(l_track, PlantSpec("bicycle"), Params(), [1.0, 2.0], laps=1, out_dir=tmp_path)
    assert len(res["rows"]) == 4
    clean = {(r["v_max"], r["roll"]) for r in res["rows"] if r["clean"]}
    for key in ("on", "off"):
        expect = max((v for v, k in clean if k == key), default=None)
        assert res["highest_clean_v_max"][key] == expect
    # a higher speed limit gives a faster raceline
    lap = {r["v_max"]: r["raceline_lap_time_s"] for r in res["rows"]}
    assert lap[2.0] < lap[1.0]
    assert json.loads((tmp_path / "sweep.json").read_text())["rows"] == res["rows"]
    assert "Highest clean v_max" in format_sweep(res)
