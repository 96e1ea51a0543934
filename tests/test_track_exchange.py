"""Track files as text for the track designer (controller.track.exchange) and the routes that
expose them with the live check: TUMFTM CSV in as a control-point track (width: the mean of both
sides), our JSON in and out, CSV out of either kind; POST /api/tracks/check, /import, /export."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from support import api_client

from controller.track.exchange import export_csv, export_json, import_csv, import_json
from controller.track.files import TrackError, parse_track_csv
from controller.track.geometry import track_from_dict

TOKEN = "exchange-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
L_TRACK = json.loads((Path(__file__).resolve().parents[1] / "tracks" / "l_track.json").read_text())
L_DATA = {k: v for k, v in L_TRACK.items() if k != "name"}


def circle(n=12, r=3.0):
    return [[round(r * math.cos(2 * math.pi * k / n), 6), round(r * math.sin(2 * math.pi * k / n), 6)] for k in range(n)]


def tumftm(rows, header="# x_m,y_m,w_tr_right_m,w_tr_left_m"):
    return header + "\n" + "\n".join(",".join(f"{v:.4f}" for v in row) for row in rows) + "\n"


def test_a_tumftm_csv_becomes_a_control_point_track_of_the_mean_width():
    pts = circle()
    rows = [[x, y, 0.4 + 0.1 * (i % 2), 0.7] for i, (x, y) in enumerate(pts)]  # right 0.4/0.5, left 0.7
    data, note = import_csv(tumftm(rows + [rows[0]]))  # the first row repeated to close the line
    assert len(data["points"]) == 12 and np.allclose(data["points"], pts, rtol=0, atol=1e-4)
    assert data["width_m"] == pytest.approx(1.15)  # mean of 1.1 and 1.2
    assert set(data) == {"points", "width_m"}
    assert "mean of w_tr_right_m + w_tr_left_m" in note and "1.100 to 1.200" in note and "centred" in note
    assert track_from_dict(data).width_m == pytest.approx(1.15)


def test_a_bad_csv_names_the_line_and_the_file():
    with pytest.raises(TrackError, match=r"up\.csv line 3: expected 4 comma-separated numbers, got 3"):
        import_csv("# x_m,y_m,w_tr_right_m,w_tr_left_m\n0,0,1,1\n1,2,3\n", "up.csv")
    with pytest.raises(TrackError, match="header must name the columns"):
        import_csv("x,y,a,b\n0,0,1,1\n")
    with pytest.raises(TrackError, match="widths .* must be positive"):
        import_csv(tumftm([[x, y, 0.0, 0.0] for x, y in circle()]))


def test_a_segments_track_exports_its_centre_line_sampled():
    text = export_csv(L_DATA)
    assert text.startswith("# x_m,y_m,w_tr_right_m,w_tr_left_m\n")
    back = parse_track_csv(text)
    xy = np.asarray(back["points"])
    assert len(xy) == math.ceil(17.46142 / 0.25)
    assert back["w_left_m"] == pytest.approx([0.55] * len(xy)) and back["w_right_m"] == pytest.approx([0.55] * len(xy))
    track = track_from_dict(L_DATA)
    _, e = track.project(xy[:, 0], xy[:, 1])
    assert np.max(np.abs(e)) < 1e-4  # every row on the exact centre line
    assert np.hypot(*np.diff(xy, axis=0).T) == pytest.approx(track.length_m / len(xy), rel=5e-3)
    # And it imports as a spline whose length is the segments' within a millimetre per metre.
    data, _ = import_csv(text)
    assert track_from_dict(data).length_m == pytest.approx(track.length_m, rel=1e-3)


def test_a_control_point_track_round_trips_through_csv_and_json():
    pts = circle(10, 2.5)
    data, _ = import_csv(export_csv({"points": pts, "width_m": 1.3}))
    assert set(data) == {"points", "width_m"} and data["width_m"] == 1.3
    assert np.allclose(data["points"], pts, rtol=0, atol=1e-6)
    per_point = {"points": pts, "w_left_m": [0.6] * 10, "w_right_m": [0.5 + 0.01 * i for i in range(10)]}
    back = parse_track_csv(export_csv(per_point))
    assert back["w_right_m"] == pytest.approx(per_point["w_right_m"]) and back["w_left_m"] == pytest.approx([0.6] * 10)
    for data in (L_DATA, per_point, {"points": pts, "width_m": 1.3, "description": "a ring"}):
        text = export_json("ring", data)
        name, again = import_json(text)
        assert name == "ring" and again == data  # exact: the segments stay the segments
    assert export_json("L-track", L_DATA).splitlines()[5] == "    [2.251, 0.0],"  # a pair to a line
    with pytest.raises(TrackError, match="not valid JSON"):
        import_json("{nope")
    with pytest.raises(TrackError, match="unknown key 'colour'"):
        import_json(json.dumps({**L_TRACK, "colour": "red"}))


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    yield from api_client(tmp_path_factory, TOKEN, max_concurrent_runs=1)


def test_check_answers_the_validators_verdict_without_storing(client):
    before = client.get("/api/tracks").json()
    ok = client.post("/api/tracks/check", json={"name": "L copy", **L_DATA})  # no token: it writes nothing
    assert ok.status_code == 200, ok.text
    body = ok.json()
    assert body["ok"] and body["problem"] is None and body["length_m"] == pytest.approx(17.4614, abs=1e-3)
    assert len(body["outline"]["center"]) <= 1500 and len(body["outline"]["left"]) == len(body["outline"]["center"])
    open_ = client.post("/api/tracks/check", json={"name": "L", **L_DATA, "segments": L_DATA["segments"][:-1]}).json()
    assert not open_["ok"] and "not closed" in open_["problem"] and open_["outline"] is None
    eight = [[2 * math.sin(t), 2 * math.sin(t) * math.cos(t)] for t in np.linspace(0, 2 * math.pi, 16, endpoint=False)]
    crossed = client.post("/api/tracks/check", json={"name": "eight", "points": eight, "width_m": 0.6}).json()
    assert not crossed["ok"] and "crosses itself" in crossed["problem"] and crossed["outline"]
    assert crossed["spots"] and any(math.hypot(*p) < 0.3 for p in crossed["spots"])  # the crossing at the origin
    nameless = client.post("/api/tracks/check", json={"name": " ", **L_DATA}).json()
    assert nameless["problem"] == "track: 'name' must be a non-empty string"
    assert client.get("/api/tracks").json() == before


def test_import_and_export_routes(client):
    rows = [[x, y, 0.5, 0.6] for x, y in circle()]
    r = client.post("/api/tracks/import?format=csv&name=ring", content=tumftm(rows), headers={"Content-Type": "text/csv"})
    assert r.status_code == 200, r.text
    got = r.json()
    assert got["name"] == "ring" and got["data"]["width_m"] == pytest.approx(1.1) and len(got["data"]["points"]) == 12
    assert "mean" in got["note"]
    r = client.post("/api/tracks/import?format=json&name=file", content=json.dumps(L_TRACK))
    assert r.json() == {"name": "L-track", "data": L_DATA, "note": "9 segments"}
    bad = client.post("/api/tracks/import?format=csv&name=bad", content="# x_m,y_m,w_tr_right_m,w_tr_left_m\n1,2\n")
    assert bad.status_code == 422 and bad.json()["detail"].startswith("bad (CSV) line 2: expected 4")
    assert client.post("/api/tracks/import?format=xml", content="<t/>").status_code == 422

    r = client.post("/api/tracks/export.csv", json={"name": "L track!", **L_DATA})
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    assert r.headers["content-disposition"] == 'attachment; filename="L_track.csv"'
    assert len(parse_track_csv(r.text)["points"]) == 70
    r = client.post("/api/tracks/export.json", json={"name": "L-track", **L_DATA})
    assert r.headers["content-type"].startswith("application/json") and import_json(r.text) == ("L-track", L_DATA)
    wrong = client.post("/api/tracks/export.xml", json={"name": "L-track", **L_DATA})
    assert wrong.status_code == 422 and "csv, json" in wrong.json()["detail"]
    assert client.post("/api/tracks/export.csv", json={"name": "x", "width_m": 1}).status_code == 422
