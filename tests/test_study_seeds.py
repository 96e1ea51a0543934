"""Seeds that mean something (issue 23, item 9): a study whose seeds would drive identical runs
is refused with one line, by the spec's expansion (controller.study.seeds), the API (422) and the
CLI (exit 2); and what SEEDED_PARAMS says a seed draws is what the plants and the loop draw."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from controller.model import V
from controller.params import Params, with_overrides
from controller.registry import SEEDED_PARAMS, make_plant
from controller.study import StudyError, expand, parse_spec

ROOT = Path(__file__).resolve().parents[1]
TRACK = str(ROOT / "tracks" / "l_track.json")
BASE = {"name": "seeds", "track": TRACK, "plants": ["bicycle"], "roll": ["on", "off"], "laps": 1,
        "seeds": {"count": 8}, "axes": {"mpc.bounds.v_max": [2.5, 3.0]}}


def expanded(**changes):
    return expand(parse_spec({**BASE, **changes}))


def test_eight_seeds_without_noise_are_refused_naming_what_would_make_them_matter():
    with pytest.raises(StudyError) as err:
        expanded()
    text = str(err.value)
    assert "\n" not in text and text.startswith("8 seeds would drive 8 identical runs per point")
    assert "plant.noise_std (bicycle)" in text and "plant.mocap_noise_std (bicycle)" in text
    # on the four-wheel plant a seed draws the motion capture's noise only
    with pytest.raises(StudyError, match=r"plant.mocap_noise_std \(fourwheel\)\)") as err:
        expanded(plants=["fourwheel"])
    assert "plant.noise_std" not in str(err.value)


def test_seeds_pass_with_noise_in_params_or_at_some_point_of_an_axis():
    assert len(expanded(params={"plant": {"mocap_noise_std": 0.001}})) == 32
    assert len(expanded(params={"plant": {"noise_std": 0.02}})) == 32
    # noise at one value of an axis is enough: the seeds vary those points
    assert len(expanded(axes={"plant.mocap_noise_std": [0.0, 0.001]})) == 32
    assert len(expanded(axes={"plant.noise_std": {"low": 0.0, "high": 0.05}}, samples=2)) == 32
    assert len(expanded(seeds=[3])) == 4  # one seed: nothing to vary


def test_command_noise_on_a_plant_that_ignores_it_is_still_refused():
    with pytest.raises(StudyError, match="identical runs"):
        expanded(plants=["fourwheel"], params={"plant": {"noise_std": 0.05}})


def _drive(plant_name: str, params: Params, seed: int, steps: int = 200) -> np.ndarray:
    plant = make_plant(plant_name, params, seed=seed)
    z0 = np.zeros(8)
    z0[V] = 1.0  # rolling at 1 m/s
    plant.reset(z0)
    target = plant.make_lowlevel(params).update(_command(), plant)
    for _ in range(steps):
        plant.step(target, params.plant.dt)
    return np.asarray(plant.state, dtype=float)


def _command():
    from controller.lowlevel.command import body_command

    z = np.zeros(8)
    z[V] = 1.0
    return body_command(np.array([0.5, 0.3, 0.0]), z, True, "theta_star", 9.81)


@pytest.mark.parametrize("plant", ["bicycle", "fourwheel"])
def test_the_plants_draw_what_seeded_params_says(plant):
    """plant.noise_std: the bicycle's seeds give different motion, the four-wheel plant's none."""
    noisy = with_overrides(Params(), {"plant": {"noise_std": 0.2}})
    a, b = _drive(plant, noisy, 0), _drive(plant, noisy, 1)
    assert ("plant.noise_std" in SEEDED_PARAMS[plant]) == (not np.array_equal(a, b))
    quiet = Params()
    assert np.array_equal(_drive(plant, quiet, 0), _drive(plant, quiet, 1))


def test_the_loop_draws_the_motion_capture_noise_from_the_seed(l_track, l_raceline):
    from controller.loop import RunLoop
    from controller.mpc.solver import MPC

    mpc = MPC(Params(), roll=True)  # one for the four loops: sensing never solves

    def sensed(seed: int, std: float) -> np.ndarray:
        p = with_overrides(Params(), {"plant": {"mocap_noise_std": std}})
        loop = RunLoop(l_track, l_raceline, make_plant("fourwheel", p, seed=seed), p, laps=1, seed=seed, mpc=mpc)
        loop.sense()
        return np.asarray(loop.mocap, dtype=float)

    assert not np.array_equal(sensed(0, 0.001), sensed(1, 0.001))
    assert np.array_equal(sensed(0, 0.0), sensed(1, 0.0))


def test_the_api_refuses_such_a_study_with_a_422_and_one_line(tmp_path):
    from rollrace.study_launcher import StudyLauncher
    from server.app import create_api
    from server.settings import Settings

    s = Settings(database_url=f"sqlite:///{tmp_path / 'api.db'}", operator_token="seed-token",
                 data_dir=str(tmp_path / "data"))
    spec = {**BASE, "track": "L-track"}
    with TestClient(create_api(s, study_launcher=StudyLauncher(s.database_url, s.data_dir, "sequential",
                                                               in_process=True))) as c:
        r = c.post("/api/studies", json=spec, headers={"Authorization": "Bearer seed-token"})
        assert r.status_code == 422, r.text
        detail = r.json()["detail"]
        assert "8 identical runs" in detail and "plant.mocap_noise_std" in detail and "\n" not in detail
        assert c.get("/api/studies").json()["total"] == 0  # nothing was opened


def test_the_cli_refuses_it_with_one_error_line_before_any_database(tmp_path):
    from typer.testing import CliRunner

    from rollrace.cli import app

    spec = tmp_path / "s.toml"
    spec.write_text(f'name = "x"\ntrack = "{TRACK}"\nseeds = {{count = 4}}\n')
    db = tmp_path / "db.sqlite"
    res = CliRunner().invoke(app, ["study", str(spec), "--database-url", f"sqlite:///{db}", "--executor", "sequential"])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: 4 seeds would drive 4 identical runs"), res.output
    assert not db.exists()
    dry = CliRunner().invoke(app, ["study", str(spec), "--dry-run"])
    assert dry.exit_code == 2 and "identical runs" in dry.output
