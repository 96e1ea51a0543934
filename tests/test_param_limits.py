"""Every numeric parameter's unit and physical range (controller.params.limits), applied by one
checker on every entry: parameter files, presets, the CLI, the API, study specs."""

import json
import subprocess
import sys
from fnmatch import fnmatchcase
from pathlib import Path

import pytest

from controller.params import Params, ParamsError, load_params, with_overrides
from controller.params.limits import LIMITS, limit_of, markdown, numeric_fields, out_of_range, table
from controller.run_inputs import SAFETY_RANGES, check_run_params
from controller.study.points import expand
from controller.study.spec import StudyError, load_spec, parse_spec

ROOT = Path(__file__).resolve().parents[1]
PRESETS = sorted((ROOT / "controller" / "params" / "presets").glob("*.toml"))

# The values issue 20 found accepted, each of which broke a run or the server.
HOSTILE = [
    ({"plant": {"dt": 10}}, "plant.dt (10.0) must be between 0.0001 and 0.02 s"),
    ({"plant": {"noise_std": 1e308}}, "plant.noise_std (1e+308) must be between 0 and 1"),
    ({"raceline": {"ds": 1e-9}}, "raceline.ds (1e-09) must be between 0.01 and 2 m"),
    ({"mpc": {"n": 100000}}, "mpc.n (100000) must be between 2 and 100 steps"),
    ({"mujoco": {"timestep_s": 1e-9}}, "mujoco.timestep_s (1e-09) must be between 0.0001 and 0.005 s"),
    ({"mpc": {"scheme": {"name": "rk4", "substeps": 10**6}}}, "mpc.scheme.substeps (1000000) must be between 1 and 16"),
    ({"plant": {"latency_s": 1e9}}, "plant.latency_s (1000000000.0) must be between 0 and 1 s"),
]


def test_every_numeric_parameter_has_one_range():
    names = [name for name, _ in numeric_fields(Params())]
    assert len(names) > 150  # the walk reaches the nested tables
    missing = [n for n in names if limit_of(n) is None]
    assert missing == []
    patterns = [k for k in LIMITS if "*" in k]
    for name in names:
        if name not in LIMITS:
            hits = [k for k in patterns if fnmatchcase(name, k)]
            assert len(hits) == 1, (name, hits)
    unused = [k for k in LIMITS if not any(fnmatchcase(n, k) for n in names)]
    assert unused == []  # no entry for a field that is gone
    for key, lim in LIMITS.items():
        assert lim.lo <= lim.hi and lim.unit is not None and lim.source.startswith("["), key
        if lim.run:  # a run range narrows the physical one
            assert lim.lo <= lim.run[0] <= lim.run[1] <= lim.hi, key


def test_the_defaults_and_every_shipped_preset_are_inside():
    assert out_of_range(Params()) == []
    assert len(PRESETS) >= 4
    for preset in PRESETS:
        assert out_of_range(check_run_params(load_params(preset))) == [], preset.name


def test_every_shipped_study_is_inside():
    specs = sorted((ROOT / "studies").glob("*.toml"))
    assert specs
    for path in specs:
        spec = load_spec(path)
        assert expand(spec), path.name  # every point checked (range axes: their draws)
        for axis in spec.axes:
            if axis.is_range:  # the whole range, not only the draws
                for v in (axis.low, axis.high):
                    check_run_params(with_overrides(Params(), _nested(axis.path, v)))


def _nested(path, value):
    out = value
    for part in reversed(path.split(".")):
        out = {part: out}
    return out


@pytest.mark.parametrize("overrides, message", HOSTILE)
def test_a_value_outside_its_range_is_refused_naming_it(overrides, message):
    with pytest.raises(ParamsError) as exc:
        with_overrides(Params(), overrides)
    assert str(exc.value).startswith(message) and "[" in str(exc.value)  # the source is cited


def test_the_range_edges_are_accepted_and_every_bad_value_is_named():
    p = with_overrides(Params(), {"plant": {"dt": 0.02, "latency_s": 0.0}, "mpc": {"n": 100},
                                  "mujoco": {"timestep_s": 0.005}, "rates": {"mocap_hz": 50}})
    assert (p.plant.dt, p.mpc.n) == (0.02, 100)
    with pytest.raises(ParamsError) as exc:
        with_overrides(Params(), {"plant": {"dt": 1.0, "noise_std": 2.0, "latency_s": 5.0, "rollover_s": 99.0},
                                  "mpc": {"n": 1000}})
    text = str(exc.value)
    assert text.startswith("mpc.n (1000)") and "plant.dt (1.0)" in text and text.endswith("(and 5 more)")
    # a tuple's range holds for each of its values
    with pytest.raises(ParamsError, match=r"go2w.stance \(\(0.0, 0.67, -9.0\)\) must be between"):
        with_overrides(Params(), {"go2w": {"stance": [0.0, 0.67, -9.0]}})


def test_run_params_apply_the_ranges_to_params_built_by_hand():
    from dataclasses import replace

    p = Params()
    bad = replace(p, plant=replace(p.plant, dt=10.0))  # around with_overrides
    with pytest.raises(ParamsError, match=r"plant.dt \(10.0\) must be between"):
        check_run_params(bad)


def test_the_safety_ranges_are_the_tables_run_ranges():
    assert SAFETY_RANGES["dds.state_timeout_s"][:3] == (0.05, 1.0, "s")
    for name, (lo, hi, unit, why) in SAFETY_RANGES.items():
        lim = LIMITS[name]
        assert (lo, hi) == lim.run and unit == lim.unit and why == lim.run_why
    # outside the run range but inside the physical one: a test may build it, a run may not
    p = with_overrides(Params(), {"dds": {"state_timeout_s": 2.0}})
    with pytest.raises(ParamsError, match="for a run"):
        check_run_params(p)


def test_a_study_point_outside_a_range_is_refused(tmp_path):
    track = ROOT / "tracks" / "l_track.json"
    data = {"name": "bad", "track": str(track), "plants": ["bicycle"], "roll": ["on"], "laps": 1,
            "axes": {"plant.dt": [0.002, 10.0]}}
    with pytest.raises(StudyError, match=r"axis 'plant.dt': plant.dt \(10.0\) must be between"):
        expand(parse_spec(data, tmp_path))
    data["axes"] = {"plant.latency_s": {"low": 0.0, "high": 5.0}}  # a range: its ends are checked
    with pytest.raises(StudyError, match=r"plant.latency_s \(5.0\) must be between 0 and 1 s"):
        expand(parse_spec(dict(data, samples=2), tmp_path))


def _rollrace(*args):
    exe = Path(sys.executable).with_name("rollrace")
    return subprocess.run([str(exe), *args], capture_output=True, text=True, cwd=ROOT, timeout=300)


def test_the_cli_refuses_a_parameter_file_outside_a_range(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("[raceline]\nds = 1e-9\n")
    for args in (["run", "--plant", "bicycle", "--laps", "1", "--params", str(f)], ["params", "check", str(f)]):
        res = _rollrace(*args)
        assert res.returncode == 2, res.stderr
        assert "error: raceline.ds (1e-09) must be between 0.01 and 2 m" in res.stderr and "Traceback" not in res.stderr
    ok = tmp_path / "ok.toml"
    ok.write_text("[raceline]\nds = 0.2\n")
    res = _rollrace("params", "check", str(ok))
    assert res.returncode == 0 and "inside its range" in res.stdout, res.stderr


def test_the_docs_page_is_the_table():
    assert (ROOT / "docs" / "parameters.md").read_text() == markdown()
    rows = json.loads(_rollrace("params", "limits", "--json").stdout)
    assert rows == json.loads(json.dumps(table())) and len(rows) == len(LIMITS)


def test_the_api_refuses_and_lists_the_ranges(tmp_path_factory):
    from support import api_client

    token = "limits-token"
    gen = api_client(tmp_path_factory, token, max_concurrent_runs=1)
    client = next(gen)
    try:
        params = {r["name"]: r for r in client.get("/api/limits").json()["params"]}
        assert params["plant.dt"]["min"] == 1e-4 and params["plant.dt"]["unit"] == "s"
        assert params["dds.state_timeout_s"]["run_max"] == 1.0
        tid = next(t["id"] for t in client.get("/api/tracks").json() if t["name"] == "L-track")
        r = client.post("/api/runs", json={"track_id": tid, "laps": 1, "params": {"plant": {"dt": 10}}},
                        headers={"Authorization": f"Bearer {token}"})
        assert r.status_code == 422, r.text
        assert r.json()["detail"].startswith("plant.dt (10.0) must be between 0.0001 and 0.02 s")
    finally:
        gen.close()


@pytest.mark.parametrize("overrides, message", [
    # a 5 ms physics step under the 2 ms plant step ran the robot's time 2.5x the loop's: a rollover
    ({"mujoco": {"timestep_s": 0.005}}, "mujoco.timestep_s (0.005) must divide plant.dt (0.002) a whole number"),
    ({"mujoco": {"timestep_s": 0.0015}}, "mujoco.timestep_s (0.0015) must divide plant.dt (0.002)"),
    ({"rates": {"mocap_hz": 1000}}, "rates.mocap_hz (1000.0) must be at most 1 / plant.dt (500 Hz)"),
])
def test_the_ranges_between_parameters(overrides, message):
    with pytest.raises(ParamsError) as exc:
        with_overrides(Params(), overrides)
    assert str(exc.value).startswith(message)
    ok = with_overrides(Params(), {"plant": {"dt": 0.004}, "mujoco": {"timestep_s": 0.001}, "rates": {"mocap_hz": 250}})
    assert ok.mujoco.timestep_s == 0.001
