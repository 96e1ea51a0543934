"""Tracks: geometry from segments and points, projection, files, validity, CLI."""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from controller.track.geometry import (
    TrackError,
    load_track,
    load_track_csv,
    save_track_csv,
    track_from_dict,
    track_from_points,
    track_from_segments,
)
from controller.track.check import validate_track

L_TRACK = Path(__file__).resolve().parents[1] / "tracks" / "l_track.json"


@pytest.fixture(scope="module")
def l_track():
    return load_track(L_TRACK)


def circle_points(r: float, n: int) -> list[list[float]]:
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([r * np.cos(th), r * np.sin(th)]).tolist()


def stadium(radius: float, straight: float = 2.0) -> list[list[float]]:
    return [[straight, 0], [math.pi * radius, radius]] * 2


def offset(track, s, e):
    x, y, psi, _ = track.interp(s)
    return x - e * np.sin(psi), y + e * np.cos(psi)


# --- geometry ------------------------------------------------------------------------------


def test_l_track_length_closed_and_valid(l_track):
    assert abs(l_track.length_m - 17.461) < 1e-3
    assert l_track.name == "L-track" and l_track.width_m == pytest.approx(1.1)
    x, y, psi, _ = l_track.interp(l_track.length_m)
    assert math.hypot(x - l_track.x[0], y - l_track.y[0]) < 1e-9
    assert psi == pytest.approx(l_track.psi[0] + 2 * math.pi)
    assert np.max(np.abs(l_track.kappa)) == pytest.approx(1 / 1.02017)
    validate_track(l_track)


def test_l_track_file_matches_reference_numbers():
    data = json.loads(L_TRACK.read_text())
    assert set(data) == {"name", "description", "width_m", "segments"}
    assert len(data["segments"]) == 9 and data["width_m"] == 1.1
    assert sum(l for l, _ in data["segments"]) == pytest.approx(17.46142)


def test_small_closure_gap_spread_along_s():
    # 5 mm short of closing is accepted, and the samples still wrap without a step
    t = track_from_segments([[2.005, 0.0], [math.pi, 1.0], [2.0, 0.0], [math.pi, 1.0]], 1.0)
    wrap = math.hypot(t.x[0] - t.x[-1], t.y[0] - t.y[-1])
    assert wrap == pytest.approx(t.ds, abs=1e-5)
    raises("not closed", track_from_segments, [[2.02, 0.0], [math.pi, 1.0], [2.0, 0.0], [math.pi, 1.0]], 1.0)


def test_circle_curvature_and_length():
    r = 2.5
    t = track_from_segments([[2 * math.pi * r, r]], 1.0)
    assert t.length_m == pytest.approx(2 * math.pi * r)
    assert np.allclose(t.kappa, 1 / r)
    assert np.allclose(np.hypot(t.x, t.y - r), r, atol=1e-9)
    right = track_from_segments([[2 * math.pi * r, -r]], 1.0)
    assert np.allclose(right.kappa, -1 / r) and right.turns == -1


def test_uniform_s_and_psi_continuous(l_track):
    assert l_track.s[0] == 0.0 and l_track.s[-1] < l_track.length_m
    assert np.allclose(np.diff(l_track.s), l_track.ds)
    # heading steps are ds * kappa, never a 2 pi jump
    assert np.max(np.abs(np.diff(l_track.psi))) < 2 * l_track.ds
    assert l_track.psi[-1] == pytest.approx(l_track.psi[0] + 2 * math.pi, abs=0.05)
    s = np.linspace(-l_track.length_m, 3 * l_track.length_m, 20001)
    _, _, psi, _ = l_track.interp(s)
    assert np.max(np.abs(np.diff(psi))) < 0.02


def test_interp_periodic(l_track):
    s = np.array([0.0, 1.234, 8.8, 17.0])
    L = l_track.length_m
    a, b, c = l_track.interp(s), l_track.interp(s + L), l_track.interp(s - 2 * L)
    for i in (0, 1, 3):
        assert np.allclose(a[i], b[i]) and np.allclose(a[i], c[i])
    assert np.allclose(b[2], a[2] + 2 * math.pi) and np.allclose(c[2], a[2] - 4 * math.pi)
    x, y, psi, kappa = l_track.interp(1.234)
    assert isinstance(x, float) and isinstance(kappa, float)
    # between samples the Hermite curve stays on the arc (radius 1.1525 around its center)
    xs, ys, _, _ = l_track.interp(np.linspace(2.3, 5.8, 777))
    assert np.allclose(np.hypot(xs - 2.251, ys - 1.1525), 1.1525, atol=1e-6)


@pytest.mark.parametrize("e", [0.2, -0.2])
def test_project_offset_point(l_track, e):
    s = np.array([0.3, 3.0, 6.37, 9.05, 12.5, 16.9])
    qx, qy = offset(l_track, s, e)
    s_p, e_p = l_track.project(qx, qy)
    assert np.allclose(s_p, s, atol=1e-5) and np.allclose(e_p, e, atol=1e-6)
    s_h, e_h = l_track.project(qx, qy, s_hint=s + 0.4)
    assert np.allclose(s_h, s, atol=1e-5) and np.allclose(e_h, e, atol=1e-6)
    s1, e1 = l_track.project(float(qx[2]), float(qy[2]), s_hint=6.0)
    assert isinstance(s1, float) and s1 == pytest.approx(6.37, abs=1e-5) and e1 == pytest.approx(e)


def test_project_across_start_finish(l_track):
    L = l_track.length_m
    for s_true in (L - 0.004, 0.003, 0.0):
        qx, qy = offset(l_track, s_true, 0.2)
        for hint in (None, L - 0.3, 0.4, 0.4 - L):
            s_p, e_p = l_track.project(qx, qy, s_hint=hint)
            assert 0.0 <= s_p < L
            d = (s_p - s_true + L / 2) % L - L / 2
            assert abs(d) < 1e-5 and e_p == pytest.approx(0.2, abs=1e-6)


def test_project_window_limits_search(l_track):
    # a point at s = 10 searched near s = 3 must not jump to s = 10
    qx, qy = offset(l_track, 10.0, 0.0)
    s_far, _ = l_track.project(qx, qy, s_hint=3.0, window_m=0.5)
    assert abs(s_far - 3.0) <= 0.5 + 3 * l_track.ds
    s_wide, _ = l_track.project(qx, qy, s_hint=3.0, window_m=8.0)
    assert s_wide == pytest.approx(10.0, abs=1e-5)


def test_boundaries_at_width(l_track):
    left, right = l_track.boundaries()
    c = np.column_stack([l_track.x, l_track.y])
    assert left.shape == right.shape == (len(l_track.s), 2)
    assert np.allclose(np.linalg.norm(left - c, axis=1), l_track.w_left)
    assert np.allclose(np.linalg.norm(right - c, axis=1), l_track.w_right)
    _, e_left = l_track.project(left[::50, 0], left[::50, 1])
    _, e_right = l_track.project(right[::50, 0], right[::50, 1])
    assert np.allclose(e_left, 0.55, atol=1e-5) and np.allclose(e_right, -0.55, atol=1e-5)


def test_points_spline_circle():
    r = 2.0
    t = track_from_points(circle_points(r, 12), 1.0, name="c")
    assert t.length_m == pytest.approx(2 * math.pi * r, rel=1e-3)
    assert np.allclose(np.hypot(t.x, t.y), r, atol=1e-3)
    assert np.allclose(t.kappa, 1 / r, rtol=0.03)
    assert np.allclose(np.diff(t.s), t.ds) and t.turns == 1
    validate_track(t)
    # a repeated closing point is the same closed polygon
    pts = circle_points(r, 12)
    again = track_from_points(pts + [pts[0]], 1.0)
    assert again.length_m == pytest.approx(t.length_m)


def test_per_point_widths_and_to_dict():
    pts = circle_points(3.0, 8)
    t = track_from_dict({"name": "w", "points": pts, "w_left_m": [0.4] * 8, "w_right_m": [0.7] * 8})
    assert np.allclose(t.w_left, 0.4) and np.allclose(t.w_right, 0.7) and t.width_m == pytest.approx(1.1)
    d = t.to_dict()
    assert d["name"] == "w" and d["w_right_m"] == [0.7] * 8
    json.dumps(d)
    assert track_from_dict(d).length_m == pytest.approx(t.length_m)


def test_csv_round_trip(tmp_path, l_track):
    path = tmp_path / "l.csv"
    save_track_csv(l_track, path)
    assert path.read_text().splitlines()[0] == "# x_m,y_m,w_tr_right_m,w_tr_left_m"
    back = load_track(path)
    assert back.name == "l"
    assert back.length_m == pytest.approx(l_track.length_m, abs=1e-3)
    s, e = l_track.project(back.x, back.y)
    assert np.max(np.abs(e)) < 1e-4
    assert np.allclose(back.w_left, 0.55) and np.allclose(back.w_right, 0.55)


def test_csv_tumftm_without_hash_and_column_order(tmp_path):
    pts = np.array(circle_points(5.0, 40))
    lines = ["x_m, y_m, w_tr_right_m, w_tr_left_m"] + [f"{x},{y},0.9,0.6" for x, y in pts]
    path = tmp_path / "t.csv"
    path.write_text("\n".join(lines) + "\n")
    t = load_track_csv(path)
    assert np.allclose(t.w_right, 0.9) and np.allclose(t.w_left, 0.6)
    assert t.length_m == pytest.approx(2 * math.pi * 5, rel=1e-4)


# --- validity ------------------------------------------------------------------------------


def raises(match: str, fn, *args, **kw) -> str:
    with pytest.raises(TrackError, match=match) as exc:
        fn(*args, **kw)
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def test_open_segments_rejected():
    raises("not closed", track_from_segments, [[2.0, 0.0], [math.pi, 1.0], [2.0, 0.0]], 1.0)
    # 1 degree short of a full circle: position closes nearly, heading does not
    raises("not closed", track_from_segments, [[2 * math.pi * 0.1 * (359 / 360), 0.1]], 0.1)


def test_figure_eight_self_intersection():
    th = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    t = track_from_points(np.column_stack([4 * np.cos(th), 4 * np.sin(th) * np.cos(th)]), 0.5)
    assert t.turns == 0
    raises(r"centerline crosses itself at s = \d", validate_track, t)


def test_boundaries_crossing_at_narrow_waist():
    # Two parts of the track 0.6 m apart, 1.0 m wide: the inner boundaries overlap there,
    # although the centerline is simple and no boundary folds.
    th = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    pts = np.column_stack([4 * np.cos(th), np.sin(th) * (0.3 + 2 * np.cos(th) ** 2)])
    t = track_from_points(pts, 1.0)
    raises("boundar.* cross", validate_track, t)
    validate_track(track_from_points(pts, 0.5))


def test_too_narrow_for_robot():
    t = track_from_segments(stadium(2.0), 0.4)
    raises(r"too narrow: 0\.400 m .* robot is 0\.450 m", validate_track, t)
    validate_track(t, robot_width_m=0.3)


def test_negative_or_zero_width():
    raises("'width_m' must be a positive number", track_from_segments, stadium(2.0), -1.0)
    raises("'width_m' must be a positive number", track_from_dict, {"segments": stadium(2.0), "width_m": 0})
    raises("w_left_m", track_from_dict, {"points": circle_points(3, 4), "w_left_m": [0.5, 0.5, -0.1, 0.5],
                                        "w_right_m": [0.5] * 4})


def test_nan_rejected():
    raises("not finite", track_from_dict, {"segments": [[float("nan"), 1.0]], "width_m": 1.0})
    pts = circle_points(3, 8)
    pts[3][1] = float("inf")
    raises("NaN or infinite", track_from_points, pts, 1.0)
    t = track_from_segments(stadium(2.0), 1.0)
    kappa = t.kappa.copy()
    kappa[5] = np.nan
    raises("kappa contains NaN", validate_track, dataclasses.replace(t, kappa=kappa))


def test_too_few_and_too_many_points():
    raises("at least 4", track_from_points, circle_points(3, 3), 1.0)
    raises("at least 4", track_from_points, circle_points(3, 3) + [circle_points(3, 3)[0]], 1.0)
    raises("one line", track_from_points, [[0, 0], [1, 0], [2, 0], [3, 0]], 1.0)
    raises("coincide", track_from_points, [[0, 0], [1, 0], [1, 0], [1, 1], [0, 1]], 1.0)
    raises("more than the 100000", track_from_dict, {"points": [[0, 0]] * 100_001, "width_m": 1.0})


def test_folded_boundary_on_tight_hairpin():
    t = track_from_segments(stadium(0.3), 1.1)
    msg = raises(r"left boundary folds at s = 2\.00 m", validate_track, t)
    assert "0.300 m" in msg
    right = track_from_segments([[2.0, 0.0], [math.pi * 0.3, -0.3]] * 2, 1.1)
    raises("right boundary folds", validate_track, right)


def test_dict_types_and_unknown_keys():
    raises("unknown key 'colour'", track_from_dict, {"segments": stadium(2), "width_m": 1, "colour": "red"})
    raises("'width_m' must be a positive number", track_from_dict, {"segments": stadium(2), "width_m": "1"})
    raises("'width_m' must be a positive number", track_from_dict, {"segments": stadium(2), "width_m": True})
    raises("exactly one of", track_from_dict, {"width_m": 1.0})
    raises("entry 1 must be a pair", track_from_dict, {"segments": [[1, 0], [1, "x"]], "width_m": 1.0})
    raises("'name' must be a string", track_from_dict, {"name": 3, "segments": stadium(2), "width_m": 1})
    raises("JSON object", track_from_dict, [1, 2])


def test_file_errors(tmp_path):
    raises("not found", load_track, tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text('{"segments": [[1, 0],, "width_m": 1}')
    raises(r"not valid JSON: .*line 1", load_track, bad)
    arr = tmp_path / "arr.json"
    arr.write_text("[1, 2]")
    raises("JSON object", load_track, arr)
    csv = tmp_path / "bad.csv"
    csv.write_text("x_m,y_m,w_tr_right_m,w_tr_left_m\n1,2,3\n")
    raises("line 2", load_track, csv)
    raises("not found", load_track, tmp_path / "missing.csv")


def test_self_intersection_check_is_fast():
    t = track_from_segments(stadium(2.0, 4.0), 1.0, ds=0.01)
    assert len(t.s) > 2000
    t0 = time.perf_counter()
    validate_track(t)
    assert time.perf_counter() - t0 < 30.0  # bounds a hang; the speed is `rollrace bench micro`


# --- CLI -----------------------------------------------------------------------------------


def run_cli(*args):
    from rollrace.cli import app

    return CliRunner().invoke(app, ["track", *args])


def test_cli_validate_and_show_ok():
    res = run_cli("validate", str(L_TRACK))
    assert res.exit_code == 0 and res.stdout.startswith("OK L-track: length 17.461 m")
    assert "min radius 1.020 m" in res.stdout
    res = run_cli("show", str(L_TRACK), "--json")
    info = json.loads(res.stdout)
    assert res.exit_code == 0 and info["n_segments"] == 9 and info["width_m"] == pytest.approx(1.1)
    assert info["kappa_min"] == pytest.approx(-1 / 1.02017)
    res = run_cli("validate", str(L_TRACK), "--json")
    assert json.loads(res.stdout)["ok"] is True


@pytest.mark.parametrize("content, expect", [
    (None, "not found"),
    ("{oops", "not valid JSON"),
    (json.dumps({"segments": [[3.0, 0.0], [2.0, 1.0]], "width_m": 1.0}), "not closed"),
    (json.dumps({"segments": stadium(0.3), "width_m": 1.1}), "folds"),
])
def test_cli_errors_one_line_exit_2(tmp_path, content, expect):
    path = tmp_path / "t.json"
    if content is not None:
        path.write_text(content)
    res = run_cli("validate", str(path))
    assert res.exit_code == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and expect in lines[0]
    assert "Traceback" not in res.output


def test_one_point_paths_of_interp_and_project_match_the_vectorized_ones(l_track):
    """interp/project of a single point run in plain floats (the loop's 50 Hz progress)."""
    rng = np.random.default_rng(3)
    s = rng.uniform(-5.0, 3 * l_track.length_m, 300)
    many = np.array(l_track.interp(s)).T
    one = np.array([l_track.interp(float(v)) for v in s])
    assert np.allclose(many, one, rtol=0, atol=1e-12)
    qx, qy = many[:, 0] + rng.normal(0, 0.2, 300), many[:, 1] + rng.normal(0, 0.2, 300)
    s_many, e_many = l_track.project(qx, qy)
    for k in range(0, 300, 7):
        s1, e1 = l_track.project(float(qx[k]), float(qy[k]))
        assert isinstance(s1, float) and isinstance(e1, float)
        assert s1 == pytest.approx(s_many[k], abs=1e-12) and e1 == pytest.approx(e_many[k], abs=1e-12)


# --- one gate: every entry builds and checks a track with raceable_track ---------------------

def test_raceable_track_is_the_one_gate(tmp_path):
    from controller.track.check import load_raceable_track, raceable_track
    from server.errors import InvalidInput
    from server.services.racelines import checked_track

    square = {"width_m": 1.2, "segments": [[2.0, 0.0], [math.pi / 2 * 1.5, 1.5]] * 4}
    assert raceable_track(square, name="sq").name == "sq"
    assert load_raceable_track(L_TRACK).length_m > 0
    narrow = dict(square, width_m=0.3)  # narrower than the robot (0.45 m)
    with pytest.raises(TrackError, match="too narrow") as err:
        raceable_track(narrow, name="sq")
    with pytest.raises(InvalidInput) as api_err:  # what POST /api/tracks and the editor answer
        checked_track(narrow, "sq")
    assert str(api_err.value) == str(err.value) and api_err.value.status_code == 422
    raceable_track(narrow, name="sq", robot_width_m=0.2)  # a narrower robot fits
    f = tmp_path / "narrow.json"
    f.write_text(json.dumps(narrow))
    with pytest.raises(TrackError, match="too narrow"):
        load_raceable_track(f)


@pytest.mark.parametrize("data", [
    {"width_m": 1.0, "points": [[0, 0], [1e307, 0], [1e307, 1e307], [0, 1e307]]},
    {"width_m": 1.0, "points": [[0, 0], [2e6, 0], [2e6, 2e6], [0, 2e6]]},
    {"width_m": 1e307, "points": [[0, 0], [4, 0], [4, 3], [0, 3]]},
    {"points": [[0, 0], [4, 0], [4, 3], [0, 3]], "w_left_m": [1e307] * 4, "w_right_m": [0.5] * 4},
    {"width_m": 1.0, "segments": [[1e307, 0.0], [1.0, 1e307]]},
])
def test_lengths_near_the_float_limit_are_a_track_error_not_an_overflow(data):
    """Beyond MAX_ABS_M (1000 km) a length is a mistake; near 1e307 the spline overflowed (500)."""
    from controller.track.files import MAX_ABS_M, check_track_dict

    assert MAX_ABS_M == 1e6
    with pytest.raises(TrackError, match="out of range"):
        check_track_dict(data)
    with pytest.raises(TrackError, match="out of range"):
        track_from_dict(data)


def test_the_geometry_refuses_far_points_given_directly():
    with pytest.raises(TrackError, match="out of range"):
        track_from_points([[0, 0], [1e307, 0], [1e307, 1e307], [0, 1e307]], 1.0)
    with pytest.raises(TrackError, match="out of range"):
        track_from_segments([[1e307, 0.0], [1.0, 0.0]], 1.0)
    trk = track_from_points([[0, 0], [40, 0], [40, 30], [0, 30]], 1.0)  # an ordinary one is fine
    assert np.all(np.isfinite(trk.x)) and trk.length_m > 100
