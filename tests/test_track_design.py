"""The track editor's geometry (webui.track_design): click rays, validity with problem spots, conversion."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from webui.track_design import analyze, ground_point, points_from_track_data

ROBOT_W = 0.5


def circle(n=12, r=3.0):
    return [[r * math.cos(2 * math.pi * k / n), r * math.sin(2 * math.pi * k / n)] for k in range(n)]


def test_ground_point_is_where_the_ray_meets_the_floor():
    assert ground_point((1.0, 2.0, 3.0), (0.0, 1.0, -1.0)) == pytest.approx((1.0, 5.0))
    assert ground_point((0.0, 0.0, 1.0), (1.0, 0.0, 0.0)) is None  # parallel to the floor
    assert ground_point((0.0, 0.0, 1.0), (0.0, 0.0, 1.0)) is None  # looking up


def test_a_round_track_is_valid_and_has_no_problem_spots():
    a = analyze(circle(), 1.1, ROBOT_W)
    assert a.ok and a.message.startswith("valid:")
    assert a.track.length_m == pytest.approx(2 * math.pi * 3.0, rel=0.02)
    assert not a.bad_left.any() and not a.bad_right.any() and a.crossings == []


def test_a_figure_eight_is_refused_with_the_crossing_marked():
    pts = [[2 * math.sin(t), math.sin(t) * math.cos(t) * 2] for t in np.linspace(0, 2 * math.pi, 16, endpoint=False)]
    a = analyze(pts, 0.6, ROBOT_W)
    assert not a.ok
    assert a.crossings and np.allclose(a.crossings[0], (0.0, 0.0), atol=0.2)


def test_too_tight_a_bend_marks_the_folding_boundary():
    a = analyze(circle(12, 0.6), 1.4, ROBOT_W)  # half-width 0.7 > radius 0.6: the inner edge folds
    assert not a.ok
    assert a.bad_left.any() and not a.bad_right.any()  # counter-clockwise: the left edge is inside


def test_two_points_are_not_a_track():
    a = analyze([[0, 0], [1, 0]], 1.0, ROBOT_W)
    assert not a.ok and a.track is None


def test_a_segments_track_converts_to_control_points_along_its_centerline():
    data = json.loads((Path(__file__).resolve().parents[1] / "tracks" / "l_track.json").read_text())
    pts, width, note = points_from_track_data(data, "L")
    assert "converted from" in note and len(pts) >= 8
    assert width == pytest.approx(1.1, abs=0.05)
    again = analyze(pts, width, ROBOT_W)
    assert again.ok, again.message
    same, w, none = points_from_track_data({"name": "c", "points": circle(), "width_m": 1.0})
    assert same == circle() and w == 1.0 and none is None
