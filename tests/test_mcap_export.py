"""MCAP for Foxglove (issue 23), read back with the `mcap` package: a real 1-lap bicycle run on the
L-track (lockstep, its MPC plans kept as the live stream sends them), the file's channels, schemas,
message counts and time range against the run; the messages decoded against the samples; the
shipped layout; the report route, the CLI, the .rrd's blueprint; and the live Foxglove WebSocket
server of `rollrace serve --foxglove`, spoken to by a real WebSocket client."""

from __future__ import annotations

import io
import json
import math
import socket
import struct
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

from controller.model import ltr_hw
from controller.params import Params
from server.reports import MCAP_MAGIC, REPORT_FORMATS, build_run_report, run_recording_mcap
from server.reports.foxglove_layout import LAYOUT_FILE, PLOTS, layout_text
from server.reports.mcap import start_ns

L_TRACK = str(Path(__file__).resolve().parents[1] / "tracks" / "l_track.json")

PER_SAMPLE = ("/tf", "/vehicle", "/ltr", "/command", "/mpc")
SCHEMAS = {"/tf": "foxglove.FrameTransforms", "/scene/track": "foxglove.SceneUpdate",
           "/scene/robot": "foxglove.SceneUpdate", "/mpc/horizon": "foxglove.SceneUpdate",
           "/vehicle": "rollrace.Vehicle", "/ltr": "rollrace.LTR", "/command": "rollrace.Command",
           "/mpc": "rollrace.MPC", "/laps": "rollrace.Lap"}


@pytest.fixture(scope="module")
def doc(l_track, l_raceline, tmp_path_factory):
    """`rollrace run --laps 1 -o run.json --plans`: the run file with its MPC plans, as the live
    stream sends them ({"t", "x", "y"})."""
    from controller.raceline.files import save_raceline_json
    from rollrace.cli import app

    d = tmp_path_factory.mktemp("run")
    save_raceline_json(l_raceline, d / "raceline.json")
    res = CliRunner().invoke(app, ["run", "--laps", "1", "--track", L_TRACK, "--raceline", str(d / "raceline.json"), "-o",
                                   str(d / "run.json"), "--plans", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads((d / "run.json").read_text())
    assert out["meta"]["status"] == "completed" and out["meta"]["plant"] == "bicycle"
    return out


@pytest.fixture(scope="module")
def data(doc, l_track, l_raceline):
    return run_recording_mcap(doc, track=l_track, raceline=l_raceline)


def _summary(data: bytes):
    return make_reader(io.BytesIO(data)).get_summary()


def _protobuf(schema):
    """The message class of a protobuf schema record (its FileDescriptorSet), to decode messages."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    for fd in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def _messages(data: bytes, topic: str):
    out = []
    for schema, channel, message in make_reader(io.BytesIO(data)).iter_messages(topics=[topic]):
        if channel.message_encoding == "json":
            out.append((message.log_time, json.loads(message.data)))
        else:
            out.append((message.log_time, _protobuf(schema).FromString(message.data)))
    return out


def test_the_mcap_has_the_runs_channels_schemas_counts_and_time_range(doc, data):
    assert data[:8] == MCAP_MAGIC and "mcap" in REPORT_FORMATS
    s = _summary(data)
    channels = {c.topic: c for c in s.channels.values()}
    assert {t: s.schemas[c.schema_id].name for t, c in channels.items()} == SCHEMAS  # no wheel loads: a bicycle
    for topic, c in channels.items():
        foxglove = SCHEMAS[topic].startswith("foxglove.")
        assert (c.message_encoding, s.schemas[c.schema_id].encoding) == \
            (("protobuf", "protobuf") if foxglove else ("json", "jsonschema")), topic
    n = len(doc["samples"]["t"])
    counts = {c.topic: s.statistics.channel_message_counts[cid] for cid, c in s.channels.items()}
    assert n > 300 and all(counts[t] == n for t in PER_SAMPLE), counts
    assert counts["/scene/track"] == counts["/scene/robot"] == 1
    assert counts["/mpc/horizon"] == len(doc["plans"]) > 10 and counts["/laps"] == len(doc["laps"]) == 1
    t = doc["samples"]["t"]
    base = start_ns(doc)
    assert base > 1.7e18  # the run's created_at, not the epoch
    assert s.statistics.message_start_time == base + round(t[0] * 1e9)
    assert s.statistics.message_end_time == base + round(t[-1] * 1e9)
    meta = {m.name: m.metadata for m in make_reader(io.BytesIO(data)).iter_metadata()}
    assert meta["rollrace.run"]["plant"] == "bicycle" and meta["rollrace.run"]["label"] == doc["meta"]["label"]


def test_the_messages_are_the_samples(doc, data):
    smp, base = doc["samples"], start_ns(doc)
    vehicle, ltr, tf = _messages(data, "/vehicle"), _messages(data, "/ltr"), _messages(data, "/tf")
    p = Params().vehicle
    for i in (0, 17, len(smp["t"]) // 2, len(smp["t"]) - 1):
        ns = base + round(smp["t"][i] * 1e9)
        assert vehicle[i][0] == ltr[i][0] == tf[i][0] == ns
        v = vehicle[i][1]
        assert v["v"] == smp["v"][i] and v["a_y"] == smp["a_y"][i]
        assert v["roll_deg"] == pytest.approx(math.degrees(smp["theta"][i]), abs=1e-12)
        lt = ltr[i][1]
        assert lt["telemetry"] == smp["ltr"][i] and "contact" not in lt  # a bicycle measures no wheel loads
        assert lt["formula"] == pytest.approx(ltr_hw(smp["a_y"][i], smp["theta"][i], p.h, p.w, p.g), abs=1e-12)
        heading, body = tf[i][1].transforms
        assert (heading.parent_frame_id, heading.child_frame_id, body.child_frame_id) == ("world", "heading", "base_link")
        assert (heading.translation.x, heading.translation.y) == (smp["x"][i], smp["y"][i])
        yaw = 2 * math.atan2(heading.rotation.z, heading.rotation.w)
        assert math.remainder(yaw - smp["psi"][i], 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
        assert 2 * math.atan2(body.rotation.x, body.rotation.w) == pytest.approx(smp["theta"][i], abs=1e-9)
    cmd = _messages(data, "/command")[5][1]
    assert cmd == {"a_x": smp["a_x_cmd"][5], "m_psi": smp["m_psi_cmd"][5], "m_theta": smp["m_theta_cmd"][5],
                   "lean_target_deg": pytest.approx(math.degrees(smp["lean_target"][5]))}


def test_the_scene_has_the_track_raceline_robot_and_horizon(doc, data, l_track, l_raceline):
    (_, track), = _messages(data, "/scene/track")
    ents = {e.id: e for e in track.entities}
    assert set(ents) == {"track", "raceline", "driven path"}
    assert [len(ln.points) for ln in ents["track"].lines][2] == len(l_track.x)  # edges, edges, centre line
    assert len(ents["raceline"].lines[0].points) == len(l_raceline.x) == len(ents["raceline"].lines[0].colors)
    (_, robot), = _messages(data, "/scene/robot")
    assert robot.entities[0].frame_id == "base_link" and robot.entities[0].frame_locked
    horizon = _messages(data, "/mpc/horizon")
    first = doc["plans"][0]
    line = horizon[0][1].entities[0].lines[0]
    assert [(q.x, q.y) for q in line.points] == list(zip(first["x"], first["y"]))


def test_the_shipped_layout_is_the_generated_one_and_plots_the_files_topics(data):
    text = LAYOUT_FILE.read_text()
    assert text == layout_text()  # after changing the layout: python -m server.reports.foxglove_layout
    layout = json.loads(text)
    assert layout["content"]["type"] == "split"
    topics = {c.topic for c in _summary(data).channels.values()}
    paths = [path for _, series in PLOTS for path, _ in series]
    assert all(p.split(".")[0] in topics | {"/wheel_loads"} for p in paths) and all(p in text for p in paths)
    assert '"ThreeDee"' in text and '"followTf": "heading"' in text


def test_the_cli_writes_the_mcap_and_its_layout_beside_it(doc, tmp_path):
    from rollrace.cli import app

    run = tmp_path / "run.json"
    run.write_text(json.dumps(doc))
    out = tmp_path / "out" / "run.mcap"
    res = CliRunner().invoke(app, ["report", str(run), "-o", str(out), "--track", L_TRACK])
    assert res.exit_code == 0, res.output
    s = _summary(out.read_bytes())
    assert {c.topic for c in s.channels.values()} >= set(PER_SAMPLE) | {"/scene/track"}
    assert (tmp_path / "out" / "run.foxglove-layout.json").read_text() == LAYOUT_FILE.read_text()
    res = CliRunner().invoke(app, ["report", str(run), "-o", str(tmp_path / "x.html"), "--raceline", str(run)])
    assert res.exit_code == 2 and "--raceline is drawn in .mcap recordings only" in res.output


def test_the_rrd_opens_laid_out(doc, tmp_path):
    """The .rrd carries its default blueprint (a blueprint store for the recording's application):
    the 3D track, the run's notes and the plots of rrd.PLOTS, each over series the recording has."""
    from rerun.chunk import RrdReader

    from server.reports.rrd import PLOTS as RRD_PLOTS

    data, _, _ = build_run_report(doc, "rrd")
    path = tmp_path / "run.rrd"
    path.write_bytes(data)
    reader = RrdReader(path)
    (blueprint,), (recording,) = reader.blueprints(), reader.recordings()
    assert blueprint.application_id == recording.application_id == "rollrace"
    views = set()
    for chunk in reader.stream(store=blueprint).to_chunks():
        batch = chunk.to_record_batch()
        if "ViewBlueprint:class_identifier" in batch.schema.names:
            views.add((batch.column("ViewBlueprint:class_identifier").to_pylist()[0][0],
                       batch.column("ViewBlueprint:space_origin").to_pylist()[0][0]))
    assert views == {("3D", "world"), ("TextDocument", "meta")} | {("TimeSeries", o) for o, _ in RRD_PLOTS}
    entities = {chunk.entity_path for chunk in reader.stream(store=recording).to_chunks()}
    assert all(any(e.startswith(f"/{o}/") for e in entities) for o, _ in RRD_PLOTS), entities
    assert {"/series/ltr/formula", "/series/ltr/telemetry", "/world/horizon", "/world/robot"} <= entities


# --------------------------------------------------------------------------- the live server


def _free_port_held():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    return s


def test_a_taken_port_is_a_clear_error(tmp_path):
    from rollrace.cli import app
    from server.services.foxglove_live import FoxgloveLive, FoxglovePortError
    from server.services.live import LiveHub

    held = _free_port_held()
    port = held.getsockname()[1]
    try:
        with pytest.raises(FoxglovePortError, match=f"127.0.0.1:{port}.*--foxglove-port"):
            FoxgloveLive(LiveHub().subscribe, None, port=port).start()
        res = CliRunner().invoke(app, ["serve", "--foxglove", "--foxglove-port", str(port)],
                                 env={"DATABASE_URL": f"sqlite:///{tmp_path / 'x.db'}"})
        assert res.exit_code == 2, res.output
        assert res.output.strip() == f"error: cannot serve Foxglove on 127.0.0.1:{port}: it is taken " \
                                     f"(pick another with --foxglove-port)"
    finally:
        held.close()


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    from fastapi.testclient import TestClient

    from rollrace.app import create_app
    from server.settings import Settings

    db = tmp_path_factory.mktemp("db") / "fox.db"
    settings = Settings(database_url=f"sqlite:///{db}", operator_token="t", data_dir=str(db.parent),
                        study_executor="off")
    with TestClient(create_app(settings, live_view=False, foxglove_port=0)) as c:
        yield c


def _recv_json(ws, op: str):
    while True:
        msg = ws.recv(timeout=10)
        if isinstance(msg, str) and json.loads(msg).get("op") == op:
            return json.loads(msg)


def _advertised(ws, topics) -> dict:
    """topic -> channel of the server's advertise messages, until every one of `topics` is there."""
    out: dict = {}
    while not set(topics) <= set(out):
        out |= {c["topic"]: c for c in _recv_json(ws, "advertise")["channels"]}
    return out


@pytest.mark.slow  # a run through the run process, its raceline computed first (about 15 s)
def test_the_live_run_on_foxglove_websocket_and_its_report(client):
    """serverInfo, the advertised channels with their schemas, then a run's messages as it drives;
    then the same run's report.mcap from the API, and the layout route."""
    from websockets.sync.client import connect

    port = client.app.state.foxglove.port
    with connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], open_timeout=10) as ws:
        info = _recv_json(ws, "serverInfo")
        assert info["name"] == "rollrace"
        adv = _advertised(ws, [*SCHEMAS, "/run"])
        assert {t: adv[t]["schemaName"] for t in SCHEMAS} == SCHEMAS and adv["/run"]["schemaName"] == "rollrace.Run"
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": 1, "channelId": adv["/vehicle"]["id"]}, {"id": 2, "channelId": adv["/tf"]["id"]},
            {"id": 3, "channelId": adv["/run"]["id"]}]}))
        tid = next(t["id"] for t in client.get("/api/tracks").json() if t["name"] == "L-track")
        r = client.post("/api/runs", json={"track_id": tid, "plant": "bicycle", "roll": True, "laps": 1},
                        headers={"Authorization": "Bearer t"})
        assert r.status_code == 202, r.text
        run_id = r.json()["id"]
        got: dict[int, list] = {1: [], 2: [], 3: []}
        while not (len(got[1]) >= 20 and got[2] and any(m["status"] != "running" for m in got[3])):
            msg = ws.recv(timeout=60)
            if isinstance(msg, bytes) and msg[0] == 0x01:  # message data: subscription id, log time, payload
                sub, _ = struct.unpack_from("<IQ", msg, 1)
                got[sub].append(json.loads(msg[13:]) if sub != 2 else msg[13:])
    assert got[3][0] == {"run_id": run_id, "label": f"run {run_id}: roll ON (bicycle)", "status": "running"}
    assert got[3][-1]["status"] == "completed"
    assert all(0.0 <= m["v"] < 10 for m in got[1]) and all("roll_deg" in m for m in got[1])

    r = client.get(f"/api/runs/{run_id}/report.mcap")
    assert r.status_code == 200 and r.headers["content-type"] == "application/octet-stream"
    assert r.headers["content-disposition"].endswith('.mcap"')
    s = _summary(r.content)
    n = len(client.get(f"/api/runs/{run_id}/samples").json()["t"])
    counts = {c.topic: s.statistics.channel_message_counts[cid] for cid, c in s.channels.items()}
    assert all(counts[t] == n for t in PER_SAMPLE) and "/mpc/horizon" not in counts  # the store keeps no plans
    (_, track), = _messages(r.content, "/scene/track")
    assert {e.id for e in track.entities} == {"track", "raceline", "driven path"}  # the track's stored raceline
    layout = client.get("/api/foxglove/layout.json")
    assert layout.status_code == 200 and layout.content == LAYOUT_FILE.read_bytes()
    assert np.isfinite([m["v"] for m in got[1]]).all()
