"""Minimum-lap-time raceline: physics on circles, the L-track's bounds and periodicity, files, CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import controller.raceline.solve as raceline_mod
from controller.model import lateral_rates
from controller.params import Params, with_overrides
from controller.raceline.cache import cached_raceline
from controller.raceline.files import (
    load_raceline_json,
    raceline_from_dict,
    raceline_to_dict,
    save_raceline_csv,
    save_raceline_json,
)
from controller.raceline.solve import Raceline, RacelineError, optimize_raceline
from controller.track.geometry import load_track, track_from_segments

REPO = Path(__file__).resolve().parents[1]
L_TRACK = REPO / "tracks" / "l_track.json"
P = Params()
B, SOFT = P.mpc.bounds, P.mpc.soft
HALF_ROBOT = P.vehicle.robot_width_m / 2


def circle(radius: float, width: float):
    return track_from_segments([[2 * math.pi * radius, radius]], width, name=f"circle R={radius}")


@pytest.fixture(scope="module")
def l_track():
    return load_track(L_TRACK)  # shipped with the repository (tracks/)


@pytest.fixture(scope="module")
def l_line(l_track) -> Raceline:
    return optimize_raceline(l_track)


def _next(a, end=None):
    """a shifted by one point around the closed line (the last point's successor is the first)."""
    return np.append(a[1:], a[0] if end is None else end)


# --- physics on circles ----------------------------------------------------------------------


@pytest.mark.parametrize("radius, width", [(1.5, 1.2), (0.8, 1.0), (4.0, 1.0)])
def test_circle_speed_is_min_of_vmax_and_yaw_rate_limit(radius, width):
    """Steady cornering: psi_dot = v / R_path, so the best speed is min(v_max, psi_dot_max R_path)
    and one lap takes 2 pi R_path / v (= 2 pi / psi_dot_max while the yaw rate limits)."""
    rl = optimize_raceline(circle(radius, width))
    assert rl.status == "Solve_Succeeded"
    r_path = radius - rl.n  # the circle's center is on the left (n > 0 toward it)
    v_best = np.minimum(B.v_max, SOFT.psi_dot_max * r_path)
    np.testing.assert_allclose(rl.v, v_best, rtol=1e-4)
    assert rl.lap_time_s == pytest.approx(2 * math.pi * r_path.mean() / rl.v.mean(), rel=1e-4)
    assert rl.length_m == pytest.approx(2 * math.pi * r_path.mean(), rel=1e-4)
    if SOFT.psi_dot_max * (radius - width / 2 + HALF_ROBOT) < B.v_max:  # yaw rate limited
        assert rl.lap_time_s == pytest.approx(2 * math.pi / SOFT.psi_dot_max, rel=1e-4)
        np.testing.assert_allclose(rl.psi_dot, SOFT.psi_dot_max, rtol=1e-4)
    else:  # speed limited: the inside of the track is the shortest lap
        np.testing.assert_allclose(rl.n, width / 2 - HALF_ROBOT, atol=1e-4)
        assert rl.lap_time_s == pytest.approx(2 * math.pi * (radius - width / 2 + HALF_ROBOT) / B.v_max, rel=1e-4)


# --- the L-track -----------------------------------------------------------------------------


def test_l_track_solves_within_every_bound(l_line, l_track):
    rl, tol = l_line, 1e-6
    assert rl.status == "Solve_Succeeded" and rl.iterations > 0
    assert rl.track == l_track.name
    assert np.all(rl.v >= B.v_min - tol) and np.all(rl.v <= B.v_max + tol)
    assert np.all(rl.a_x >= B.a_x_min - tol) and np.all(rl.a_x <= B.a_x_max + tol)
    assert np.all(np.abs(rl.psi_dot) <= SOFT.psi_dot_max + tol)
    assert np.all(np.abs(rl.beta) <= SOFT.beta_max + tol)
    s_c = rl.extra["s_center"]
    w_left = np.interp(s_c, l_track.s, l_track.w_left)
    w_right = np.interp(s_c, l_track.s, l_track.w_right)
    assert np.all(rl.n <= w_left - HALF_ROBOT + tol) and np.all(rl.n >= -(w_right - HALF_ROBOT) - tol)
    # The position is the centerline point shifted by n along the normal: inside the track.
    s_p, e_lat = l_track.project(rl.x, rl.y)
    np.testing.assert_allclose(e_lat, rl.n, atol=2e-3)
    # A minimum-time line presses on its limits: full speed, full braking and throttle, full yaw rate.
    assert rl.v.max() == pytest.approx(B.v_max, abs=1e-3)
    assert rl.a_x.min() == pytest.approx(B.a_x_min, abs=1e-3) and rl.a_x.max() == pytest.approx(B.a_x_max, abs=1e-3)
    assert np.abs(rl.psi_dot).max() == pytest.approx(SOFT.psi_dot_max, abs=1e-3)
    assert np.abs(rl.n).max() == pytest.approx(0.55 - HALF_ROBOT, abs=1e-3)


def test_l_track_arrays_time_and_heading(l_line):
    rl = l_line
    m = len(rl.s)
    assert m == round(17.461 / P.raceline.ds)
    for name in Raceline.ARRAYS:
        assert getattr(rl, name).shape == (m,), name
        assert np.all(np.isfinite(getattr(rl, name))), name
    for name, a in rl.extra.items():
        assert np.shape(a) == (m,), name
    assert rl.s[0] == 0.0 and np.all(np.diff(rl.s) > 0) and rl.s[-1] < rl.length_m
    assert rl.t[0] == 0.0 and np.all(np.diff(rl.t) > 0) and rl.t[-1] < rl.lap_time_s
    assert 6.0 < rl.lap_time_s < 12.0  # >= 2 pi / psi_dot_max for one net turn; the centerline at 1.5 m/s takes 11.6 s
    ds = _next(rl.s, rl.length_m) - rl.s
    assert rl.lap_time_s == pytest.approx(np.sum(ds / rl.v), rel=5e-3)
    assert rl.lap_time_s == pytest.approx(np.sum(ds * 0.5 * (1 / rl.v + 1 / _next(rl.v))), rel=5e-3)
    # psi unwrapped: small steps, one full turn per lap (counter-clockwise track).
    assert np.abs(np.diff(rl.psi)).max() < 0.3
    assert rl.turn == pytest.approx(2 * math.pi)
    assert rl.psi[-1] - rl.psi[0] == pytest.approx(2 * math.pi, abs=0.3)
    # kappa is the path's own curvature: on the last arc at full speed, psi_dot_max / v_max.
    assert np.abs(rl.kappa).max() > 1 / 1.2 and np.median(np.abs(rl.kappa[-20:])) == pytest.approx(
        SOFT.psi_dot_max / B.v_max, rel=0.05)


def test_l_track_is_periodic(l_line):
    """The step from the last point back to the first is a step of the same dynamics."""
    rl = l_line
    dt = _next(rl.t, rl.lap_time_s) - rl.t
    ds = _next(rl.s, rl.length_m) - rl.s
    # v' = a_x holds exactly on every interval (a_x constant over it), the wrap-around included.
    np.testing.assert_allclose(_next(rl.v) - rl.v, rl.a_x * dt, atol=1e-6)
    # Positions: every chord, the closing one included, is as long as its arc-length step.
    chord = np.hypot(_next(rl.x) - rl.x, _next(rl.y) - rl.y)
    np.testing.assert_allclose(chord, ds, atol=5e-3)
    # The other states close too: the closing step is no larger than the largest interior step.
    for name, turn in (("psi", rl.turn), ("n", 0.0), ("beta", 0.0), ("psi_dot", 0.0)):
        a = getattr(rl, name)
        closing = abs(a[0] + turn - a[-1])
        assert closing <= np.abs(np.diff(a)).max() + 1e-9, name
    # The heading of each chord follows the path tangent psi + beta (trapezoid of the two ends).
    chi = rl.chi
    tangent = 0.5 * (chi + _next(chi, chi[0] + rl.turn))
    heading = np.arctan2(_next(rl.y) - rl.y, _next(rl.x) - rl.x)
    assert np.abs(np.angle(np.exp(1j * (heading - tangent)))).max() < 0.03
    # The stored beta, psi_dot, v give the stored path curvature (eq. beta).
    beta_dot, _ = lateral_rates(rl.beta, rl.psi_dot, rl.v, 0.0, P.vehicle)
    np.testing.assert_allclose(rl.kappa, (rl.psi_dot + beta_dot) / rl.v, rtol=1e-9)


def test_interp_is_periodic(l_line):
    rl = l_line
    k = 17
    at = rl.interp(rl.s[k])
    for name in Raceline.ARRAYS:
        assert float(at[name]) == pytest.approx(getattr(rl, name)[k], abs=1e-12), name
    s = np.linspace(0.0, rl.length_m, 50, endpoint=False)
    a, b = rl.interp(s), rl.interp(s + 2 * rl.length_m)
    np.testing.assert_allclose(b["psi"], a["psi"] + 2 * rl.turn, atol=1e-9)
    np.testing.assert_allclose(b["t"], a["t"] + 2 * rl.lap_time_s, atol=1e-9)
    for name in ("x", "y", "v", "kappa", "n", "beta", "psi_dot"):
        np.testing.assert_allclose(b[name], a[name], atol=1e-9)
    end = rl.interp(rl.length_m - 1e-9)
    assert float(end["psi"]) == pytest.approx(rl.psi[0] + rl.turn, abs=1e-6)
    assert float(end["t"]) == pytest.approx(rl.lap_time_s, abs=1e-6)


def test_naive_start_reaches_the_same_line(l_track, l_line):
    rl = optimize_raceline(l_track, initial_guess="naive")
    assert rl.lap_time_s == pytest.approx(l_line.lap_time_s, rel=1e-5)
    np.testing.assert_allclose(rl.n, l_line.n, atol=2e-3)


def test_solver_failure_raises_raceline_error():
    params = with_overrides(P, {"raceline": {"max_iter": 2}})
    with pytest.raises(RacelineError, match="IPOPT failed on track 'circle R=1.5'.*Maximum_Iterations_Exceeded"):
        optimize_raceline(circle(1.5, 1.2), params)


def test_track_narrower_than_the_robot_is_refused():
    with pytest.raises(RacelineError, match="narrower than the robot"):
        optimize_raceline(circle(1.5, 0.4))


# --- files -----------------------------------------------------------------------------------


def test_json_round_trip(tmp_path, l_line):
    path = tmp_path / "rl.json"
    save_raceline_json(l_line, path)
    data = json.loads(path.read_text())
    for key in ("s", "x", "y", "psi", "v", "kappa", "t", "length_m", "lap_time_s", "track", "params"):
        assert key in data, key
    back = load_raceline_json(path)
    for name in Raceline.ARRAYS:
        np.testing.assert_array_equal(getattr(back, name), getattr(l_line, name))
    assert set(back.extra) == set(l_line.extra)
    for key in ("length_m", "lap_time_s", "track", "params", "status", "iterations", "solve_time_s"):
        assert getattr(back, key) == getattr(l_line, key), key


def test_json_validation(tmp_path, l_line):
    good = raceline_to_dict(l_line)
    bad = dict(good)
    del bad["kappa"], bad["lap_time_s"]
    with pytest.raises(RacelineError, match="missing key.*'kappa', 'lap_time_s'"):
        raceline_from_dict(bad)
    bad = dict(good, v=good["v"][:-1])
    with pytest.raises(RacelineError, match="unequal lengths"):
        raceline_from_dict(bad)
    with pytest.raises(RacelineError, match="'t' must increase"):
        raceline_from_dict(dict(good, t=good["t"][::-1]))
    path = tmp_path / "broken.json"
    path.write_text("{not json")
    with pytest.raises(RacelineError, match="not valid JSON"):
        load_raceline_json(path)
    with pytest.raises(RacelineError, match="not found"):
        load_raceline_json(tmp_path / "missing.json")
    # Only the required keys: the rest is derived.
    minimal = {k: good[k] for k in ("s", "x", "y", "psi", "v", "kappa", "t", "length_m", "lap_time_s", "track", "params")}
    rl = raceline_from_dict(minimal)
    np.testing.assert_allclose(rl.psi_dot, l_line.v * l_line.kappa)
    assert np.all(rl.beta == 0) and np.all(np.isnan(rl.n))


def test_csv_export(tmp_path, l_line):
    path = tmp_path / "rl.csv"
    save_raceline_csv(l_line, path)
    lines = path.read_text().splitlines()
    header = [ln for ln in lines if ln.startswith("#")]
    assert header[-1] == "# s_m; x_m; y_m; psi_rad; kappa_radpm; vx_mps; ax_mps2"
    assert any("psi_tum = psi - pi/2" in ln for ln in header)
    assert any("counter-clockwise" in ln for ln in header)
    rows = np.loadtxt(path, delimiter=";", comments="#")
    assert rows.shape == (len(l_line.s), 7)
    expect = np.column_stack([l_line.s, l_line.x, l_line.y, l_line.psi + l_line.beta, l_line.kappa,
                              l_line.v, l_line.a_x])
    np.testing.assert_allclose(rows, expect, atol=1e-6)


def test_cache_solves_once(tmp_path, monkeypatch):
    calls = []
    real = raceline_mod.optimize_raceline

    def counting(track, params=P, progress=None, **kw):
        calls.append(track.name)
        return real(track, params, progress=progress, **kw)

    monkeypatch.setattr(raceline_mod, "optimize_raceline", counting)
    trk = circle(1.5, 1.2)
    first = cached_raceline(trk, P, cache_dir=tmp_path)
    second = cached_raceline(trk, P, cache_dir=tmp_path)
    assert calls == [trk.name]
    assert len(list(tmp_path.glob("*.json"))) == 1
    for name in Raceline.ARRAYS:
        np.testing.assert_array_equal(getattr(second, name), getattr(first, name))
    assert second.lap_time_s == first.lap_time_s and second.solve_time_s == first.solve_time_s
    # Other parameters or another track: another entry, solved again.
    cached_raceline(trk, with_overrides(P, {"mpc": {"bounds": {"v_max": 1.0}}}), cache_dir=tmp_path)
    cached_raceline(circle(1.6, 1.2), P, cache_dir=tmp_path)
    assert len(calls) == 3 and len(list(tmp_path.glob("*.json"))) == 3
    # A corrupt entry is recomputed, not an error.
    for f in tmp_path.glob("*.json"):
        f.write_text("{")
    cached_raceline(trk, P, cache_dir=tmp_path)
    assert len(calls) == 4


# --- CLI -------------------------------------------------------------------------------------


def run_cli(*args):
    from rollrace.cli import app

    return CliRunner().invoke(app, ["raceline", *args])


def test_cli_json_and_files(tmp_path, l_track):
    out, csv = tmp_path / "rl.json", tmp_path / "rl.csv"
    res = run_cli(str(L_TRACK), "-o", str(out), "--csv", str(csv), "--json")
    assert res.exit_code == 0, res.output
    info = json.loads(res.stdout)
    assert set(info) == {"lap_time_s", "solve_time_s", "status", "max_speed_mps", "n_points"}
    assert info["status"] == "Solve_Succeeded" and info["n_points"] == 175
    rl = load_raceline_json(out)
    assert info["lap_time_s"] == pytest.approx(rl.lap_time_s) and info["max_speed_mps"] == pytest.approx(rl.v.max())
    assert csv.read_text().count("\n") > 175


def test_cli_summary(tmp_path, l_track):
    res = run_cli(str(L_TRACK), "-o", str(tmp_path / "rl.json"))
    assert res.exit_code == 0, res.output
    assert "lap time" in res.stdout and "175 points" in res.stdout


@pytest.mark.parametrize("content, params, expect", [
    (None, None, "not found"),
    ("{oops", None, "not valid JSON"),
    (json.dumps({"segments": [[3.0, 0.0], [2.0, 1.0]], "width_m": 1.0}), None, "not closed"),
    (json.dumps({"segments": [[2 * math.pi, 1.0]], "width_m": 0.3}), None, "too narrow"),
    (json.dumps({"segments": [[2 * math.pi * 1.5, 1.5]], "width_m": 1.2}), '{"mpc": {"bounds": {"v_max": "fast"}}}',
     "must be a number"),
    (json.dumps({"segments": [[2 * math.pi * 1.5, 1.5]], "width_m": 1.2}), "{oops", "not valid"),
])
def test_cli_bad_input_exits_2(tmp_path, content, params, expect):
    track = tmp_path / "track.json"
    if content is not None:
        track.write_text(content)
    args = [str(track), "-o", str(tmp_path / "rl.json")]
    if params is not None:
        (tmp_path / "p.json").write_text(params)
        args += ["--params", str(tmp_path / "p.json")]
    res = run_cli(*args)
    assert res.exit_code == 2
    assert expect in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert res.stdout == ""


def test_cli_unwritable_output_exits_2(tmp_path, l_track):
    res = run_cli(str(L_TRACK), "-o", str(tmp_path / "no" / "such" / "rl.json"))
    assert res.exit_code == 2 and "no such directory" in res.stderr
