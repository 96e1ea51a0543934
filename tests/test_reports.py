"""Report builders on real 1-lap runs of the bicycle plant on the L-track (roll ON and OFF)."""

from __future__ import annotations

import csv
import io
import json
import re
import shutil
import subprocess
from html.parser import HTMLParser

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pypdf
import pytest

from browser import HAVE_CHROMIUM, NO_CHROMIUM, chromium
from controller.laps import METRIC_KEYS, compare
from controller.loop import run_laps
from controller.params import Params
from controller.plants.bicycle import BicyclePlant
from controller.runfile import run_document
from server.reports.tables import csv_header
from server.reports import (
    COMPARE_FORMATS,
    REPORT_FORMATS,
    RRD_MAGIC,
    build_compare_report,
    build_run_report,
    compare_report_html,
    laps_csv,
    run_recording_rrd,
    run_report_html,
    run_report_pdf,
    samples_csv,
    samples_parquet,
)


@pytest.fixture(scope="module")
def docs(l_track, l_raceline):
    P = Params()
    out = {}
    for roll in (True, False):
        res = run_laps(l_track, l_raceline, BicyclePlant(P), P, roll=roll, laps=1)
        assert res.status == "completed"
        out[roll] = run_document(res, track=l_track, raceline=l_raceline, plant="bicycle", roll=roll, seed=0,
                                 params=P, clock="lockstep")
    return out


@pytest.fixture(scope="module")
def doc_on(docs):
    return docs[True]


@pytest.fixture(scope="module")
def cmp(docs):
    return compare(docs[True], docs[False])


@pytest.fixture(scope="module")
def compare_html(docs, cmp, l_track):
    return compare_report_html(docs[True], docs[False], cmp, track=l_track)


@pytest.fixture(scope="module")
def run_html(doc_on, l_track):
    return run_report_html(doc_on, track=l_track)


class Tables(HTMLParser):
    """Every <table id=...>: header cells and rows of (text, attrs) cells."""

    def __init__(self, text: str) -> None:
        super().__init__()
        self.tables: dict[str, dict] = {}
        self._t = self._row = self._cell = None
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "table":
            self._t = self.tables.setdefault(a.get("id", f"t{len(self.tables)}"), {"head": [], "rows": []})
        elif tag == "tr" and self._t is not None:
            self._row = {"attrs": a, "cells": []}
        elif tag in ("td", "th") and self._row is not None:
            self._cell = [tag, a, ""]

    def handle_data(self, data):
        if self._cell is not None:
            self._cell[2] += data

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row["cells"].append(tuple(self._cell))
            self._cell = None
        elif tag == "tr" and self._row is not None:
            cells = self._row["cells"]
            if all(c[0] == "th" for c in cells):
                self._t["head"] = [c[2] for c in cells]
            else:
                self._t["rows"].append(self._row)
            self._row = None
        elif tag == "table":
            self._t = None


def _csv_rows(data: bytes) -> list[list[str]]:
    return list(csv.reader(io.StringIO(data.decode("utf-8"))))


# ----------------------------------------------------------------------------- tables


def test_samples_csv_one_row_per_sample_with_exact_values_and_laps(doc_on):
    rows = _csv_rows(samples_csv(doc_on))
    columns = list(doc_on["samples"])
    assert rows[0] == csv_header(columns + ["lap"])
    body = rows[1:]
    n = len(doc_on["samples"]["t"])
    assert len(body) == n and n > 300
    for j, c in enumerate(columns):
        assert [float(r[j]) for r in body] == doc_on["samples"][c], c  # repr round-trips exactly
    lap = np.array([int(r[-1]) for r in body])
    t = np.array(doc_on["samples"]["t"])
    (lp,) = doc_on["laps"]
    inside = (t >= lp["t_start"]) & (t < lp["t_end"])
    assert np.array_equal(lap == 1, inside) and set(lap[~inside]) <= {0}
    assert inside.sum() > 0.9 * n


def test_the_csv_header_names_each_columns_unit_and_angles_are_radians(doc_on):
    """Issue 23: the CSV's header had no units, and its angles (radians) passed for the pages' degrees."""
    header = _csv_rows(samples_csv(doc_on))[0]
    for name in ("t_s", "x_m", "y_m", "psi_rad", "psi_dot_radps", "theta_rad", "theta_star_rad", "lean_target_rad",
                 "v_mps", "a_y_mps2", "cte_m", "a_x_cmd_mps2", "m_theta_cmd_Nm", "solve_ms", "progress_m", "ltr",
                 "lap"):
        assert name in header, (name, header)
    assert not {"t", "psi", "theta", "v", "a_y"} & set(header)  # no column without its unit
    body = _csv_rows(samples_csv(doc_on))[1:]
    theta = np.array([float(r[header.index("theta_rad")]) for r in body])
    # radians as stored: the roll of a lap is a few degrees, well under 1 rad (in degrees it would exceed 1)
    assert theta.tolist() == doc_on["samples"]["theta"] and 0.02 < np.abs(theta).max() < 0.5
    laps_head = _csv_rows(laps_csv(doc_on))[0]
    assert laps_head[:4] == ["lap", "time_s", "t_start_s", "t_end_s"] and "mean_speed_mps" in laps_head


def test_the_run_report_says_which_delivery_gains_the_run_cannot_identify(run_html):
    """Issue 23: the suspension-roll bicycle applies no M_theta, so its fitted M_theta gain is no
    finding: the report's delivery table says so, and why; a_x and M_psi are identified."""
    sec = re.search(r'<section id="delivery">(.*?)</section>', run_html, re.S).group(1)
    rows = dict(re.findall(r'<tr data-key="(\w+)" data-identifiable="(\w+)">', sec))
    assert rows == {"a_x": "true", "m_psi": "true", "m_theta": "false"}
    assert "M_theta (not identifiable)" in sec and re.search(r'<li data-key="m_theta">M_theta: the bicycle plant has '
                                                             r'no roll joint', sec)
    gain = float(re.search(r'<tr data-key="a_x"[^>]*><td class="k">a_x</td><td data-value="([^"]+)"', sec).group(1))
    assert gain == pytest.approx(0.95, rel=0.05)  # the bicycle's a_x delivery, recovered


def test_samples_parquet_round_trips_the_csv_columns(doc_on):
    table = pq.read_table(io.BytesIO(samples_parquet(doc_on)))
    header = _csv_rows(samples_csv(doc_on))[0]
    assert csv_header(table.column_names) == header  # the plain names; their units in the fields' metadata
    assert table.schema.field("theta").metadata == {b"unit": b"rad"}
    assert table.schema.field("v").metadata == {b"unit": b"m/s"}
    assert table.num_rows == len(doc_on["samples"]["t"])
    for c, values in doc_on["samples"].items():
        assert table.schema.field(c).type == pa.float64()
        assert table.column(c).to_pylist() == values, c
    csv_lap = [int(r[-1]) for r in _csv_rows(samples_csv(doc_on))[1:]]
    assert table.column("lap").to_pylist() == csv_lap
    meta = table.schema.metadata
    assert meta[b"rollrace.label"].decode() == doc_on["meta"]["label"]
    assert json.loads(meta[b"rollrace.meta"])["plant"] == "bicycle"
    assert b"rollrace.run_id" in meta


def test_laps_csv_rows_are_the_document_laps(doc_on):
    rows = _csv_rows(laps_csv(doc_on))
    assert rows[0][:4] == ["lap", "time_s", "t_start_s", "t_end_s"]
    assert [(int(r[0]), float(r[1])) for r in rows[1:]] == [(lp["lap"], lp["time_s"]) for lp in doc_on["laps"]]
    head = rows[0]
    # per-lap mean speed over the lap's samples, computed here independently
    t, v = np.array(doc_on["samples"]["t"]), np.array(doc_on["samples"]["v"])
    lp = doc_on["laps"][0]
    expect = v[(t >= lp["t_start"]) & (t < lp["t_end"])].mean()
    assert float(rows[1][head.index("mean_speed_mps")]) == pytest.approx(expect, rel=1e-12)


# ----------------------------------------------------------------------------- HTML


def _self_contained(text: str) -> None:
    assert "http://" not in text and "https://" not in text
    assert not re.search(r"<script[^>]*\bsrc\s*=", text, re.I)
    assert not re.search(r"<link[^>]*\bhref\s*=", text, re.I)
    assert "@import" not in text


def test_compare_html_results_table_equals_compare(compare_html, cmp):
    _self_contained(compare_html)
    assert compare_html.count("<svg") >= 4  # three figures and the replay
    tables = Tables(compare_html).tables
    res = tables["results"]
    assert res["head"] == ["Metric", "Roll OFF (B)", "Roll ON (A)", "Delta %"]
    rows = {r["attrs"]["data-key"]: r["cells"] for r in res["rows"]}
    assert [k for k in rows if k != "completed_laps"] == list(cmp["metrics"]) == list(METRIC_KEYS)
    for key, m in cmp["metrics"].items():
        _, b_cell, a_cell, d_cell = rows[key]
        for cell, x in ((b_cell, m["b"]), (a_cell, m["a"])):
            assert cell[2] == f"{x:.3f}", key
            assert float(cell[1]["data-value"]) == x, key  # the exact number is carried too
        assert d_cell[2] == f"{m['delta_pct']:+.1f}%"
        assert float(d_cell[1]["data-value"]) == m["delta_pct"]
    assert rows["completed_laps"][1][2] == "1" and rows["completed_laps"][2][2] == "1"
    # roll ON drives the lap faster than roll OFF on this plant: the table says so
    assert cmp["metrics"]["mean_lap_time_s"]["delta_pct"] < 0
    bins = tables["ltr-bins"]["rows"]
    assert len(bins) == len(cmp["ltr_bins"]) > 0
    assert [float(r["cells"][4][1]["data-value"]) for r in bins] == [b["ltr_a"] for b in cmp["ltr_bins"]]
    assert len(tables["laps-a"]["rows"]) == len(tables["laps-b"]["rows"]) == 1


def test_compare_html_prints_the_given_comparison_not_its_own(docs, cmp):
    """The table shows the cmp it is given (the server's), so a doctored one must show through."""
    fake = json.loads(json.dumps(cmp))
    fake["metrics"]["mean_lap_time_s"] = {"a": 1.23456, "b": 9.87654, "delta_pct": -87.5}
    html = compare_report_html(docs[True], docs[False], fake)
    row = next(r for r in Tables(html).tables["results"]["rows"] if r["attrs"]["data-key"] == "mean_lap_time_s")
    assert [c[2] for c in row["cells"]] == ["Mean lap time [s]", "9.877", "1.235", "-87.5%"]


def test_compare_html_has_ltr_by_kind_from_the_run_files(compare_html, docs):
    """A comparison given without kinds (controller.laps.compare, as `rollrace report` passes):
    the report names both LTRs itself; the bicycle has the formula only."""
    from controller.ltr_kinds import two_ltrs

    kinds = two_ltrs(docs[True], docs[False])
    table = Tables(compare_html).tables["ltr-kinds"]
    assert table["head"][:4] == ["LTR", "Mean |LTR| (B)", "Mean |LTR| (A)", "Delta %"]
    rows = {r["attrs"]["data-kind"]: r["cells"] for r in table["rows"]}
    assert list(rows) == ["formula", "contact"]
    f = kinds["formula"]
    assert rows["formula"][0][2] == "formula (headline)"
    assert [float(c[1]["data-value"]) for c in rows["formula"][1:]] == [
        f["mean_abs_ltr"]["b"], f["mean_abs_ltr"]["a"], f["mean_abs_ltr"]["delta_pct"],
        f["peak_abs_ltr"]["b"], f["peak_abs_ltr"]["a"], f["peak_abs_ltr"]["delta_pct"], f["ltr_reduction_max_pct"]]
    assert kinds["contact"] is None and [c[2] for c in rows["contact"]] == ["contact", "not measured by this plant"]
    assert "Max mean |LTR| reduction at matched |a_y| (formula LTR)" in compare_html


def test_run_html_has_results_laps_metadata_and_a_working_replay(run_html, doc_on):
    _self_contained(run_html)
    tables = Tables(run_html).tables
    rows = {r["attrs"]["data-key"]: r["cells"] for r in tables["results"]["rows"]}
    for key in METRIC_KEYS:
        assert float(rows[key][1][1]["data-value"]) == pytest.approx(doc_on["summary"][key], rel=1e-9)
    assert len(tables["laps-table"]["rows"]) == 1
    meta = {r["cells"][0][2]: r["cells"][1][2] for r in tables["meta-table"]["rows"]}
    assert meta["Plant"] == "bicycle" and meta["Roll control"] == "ON" and meta["Seed"] == "0"
    assert meta["Code version"] == doc_on["meta"]["code_version"]
    params = {r["cells"][0][2]: r["cells"][1][2] for r in tables["params-table"]["rows"]}
    assert params["v_max [m/s]"] == "3"
    data = json.loads(re.search(r'class="replay-data">(.*?)</script>', run_html, re.S).group(1).replace("<\\/", "</"))
    (run,) = data["runs"]
    t = np.array(doc_on["samples"]["t"])
    lp = doc_on["laps"][0]
    assert len(run["x"]) == int(((t >= lp["t_start"]) & (t < lp["t_end"])).sum())


@pytest.mark.skipif(shutil.which("node") is None, reason="node not installed")
def test_replay_script_runs_and_moves_the_robots(compare_html, tmp_path):
    """Run the inline replay script under node with a minimal DOM stand-in."""
    (tmp_path / "page.html").write_text(compare_html)
    (tmp_path / "harness.js").write_text(r"""
const html = require('fs').readFileSync(process.argv[2], 'utf8');
const data = html.match(/class="replay-data">([\s\S]*?)<\/script>/)[1];
const code = html.match(/<script>([\s\S]*?)<\/script>/)[1];
const n = (html.match(/class="robot"/g) || []).length;
function el() { return { attrs: {}, style: {}, value: '1', listeners: {}, setAttribute(k, v) { this.attrs[k] = v; },
  addEventListener(k, f) { this.listeners[k] = f; }, querySelector() { return this.r || (this.r = el()); } }; }
const robots = Array.from({length: n}, el), frames = [];
const nodes = {'.replay-data': {textContent: data}, '.play': el(), '.scrub': el(), '.rate': el(), '.readout': el()};
global.document = {getElementById: () => ({querySelector: s => nodes[s], querySelectorAll: () => robots})};
global.window = {requestAnimationFrame: f => frames.push(f)};
eval(code);
const seen = [];
for (let i = 0, ts = 0; i < 120; i++) { ts += 40; frames.shift()(ts); seen.push(robots.map(r => r.attrs.transform)); }
console.log(JSON.stringify({n, first: seen[1], last: seen[seen.length - 1], text: nodes['.readout'].textContent}));
""")
    out = subprocess.run(["node", str(tmp_path / "harness.js"), str(tmp_path / "page.html")], capture_output=True,
                         text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    assert res["n"] == 2
    assert all("NaN" not in s for s in res["first"] + res["last"])
    assert res["first"] != res["last"]  # the robots moved in 4.8 s of playback
    assert res["text"].startswith("A  t 4.") and "\nB  t 4." in res["text"]


def test_run_html_without_completed_laps_still_builds(doc_on):
    doc = json.loads(json.dumps(doc_on))
    doc["laps"] = []
    html = run_report_html(doc)
    _self_contained(html)
    assert "No completed lap" in html and "whole run" in html


# ----------------------------------------------------------------------------- 3D replay (viser)

CHROMIUM_EXTRA = ["--allow-file-access-from-files"]  # the report is opened from disk


def _replay3d_page(text: str) -> str:
    """The viser page embedded as the 3D replay iframe's srcdoc, unescaped."""
    import html as html_mod

    m = re.search(r'<iframe class="replay3d"[^>]*\bsrcdoc="([^"]*)"', text)
    assert m, "no 3D replay iframe"
    return html_mod.unescape(m.group(1))


def _recording(page: str) -> dict:
    """The viser recording inside the page: {durationSeconds, messages [(t, msg)], viserVersion, ...}."""
    import base64

    import msgspec
    import zstandard

    blob = base64.b64decode(re.search(r'window\.__VISER_EMBED_DATA__="([^"]*)"', page).group(1))
    size = int.from_bytes(blob[:8], "little")
    raw = zstandard.ZstdDecompressor().decompress(blob[8:], max_output_size=size)
    n = int.from_bytes(raw[:8], "little")
    return msgspec.msgpack.decode(raw[8:8 + n])


def _no_remote_loads(text: str) -> None:
    """No src= / href= / url() / @import pointing at http(s) or protocol-relative URLs."""
    assert not re.search(r"""\b(?:src|href)\s*=\s*["']?\s*(?:https?:)?//""", text, re.I)
    assert not re.search(r"""url\(\s*["']?\s*(?:https?:)?//""", text, re.I)
    assert not re.search(r"@import", text)


def test_frame_times_cap_and_rate():
    from server.reports.replay3d import MAX_FRAMES, frame_times

    t = frame_times([8.0], 20)
    assert len(t) == 161 and t[-1] == 8.0 and np.allclose(np.diff(t), 0.05)
    t = frame_times([7.99], 20)  # 20 fps, then the end of the lap
    assert len(t) == 161 and t[-1] == 7.99 and np.allclose(np.diff(t[:-1]), 0.05)
    t = frame_times([7.5, 60.0], 20)  # the longer lap sets the length; capped, so slower than 20 fps
    assert len(t) == MAX_FRAMES == 400 and t[-1] == 60.0
    assert len(frame_times([0.0], 20)) == 2


def test_run_html_embeds_a_self_contained_3d_replay(run_html, doc_on):
    import viser

    _self_contained(run_html)  # the escaped viser page included: no URL anywhere in the file
    _no_remote_loads(run_html)
    sec = re.search(r'<section id="replay3d-section">(.*?)</section>', run_html, re.S).group(1)
    assert "<h2>3D replay of the fastest lap</h2>" in sec
    assert 'id="replay-section"' in run_html  # the 2D replay stays
    page = _replay3d_page(run_html)
    assert page.lower().startswith("<!doctype html>") and page.rstrip().endswith("</html>")
    assert "<script data-p=" in page and "DecompressionStream" in page  # viser's client bundle, inline
    assert "window.__VISER_EMBED_DATA__=" in page
    assert "http://" not in page and "https://" not in page
    _no_remote_loads(page)
    assert not re.search(r"<script[^>]*\bsrc\s*=", page, re.I) and not re.search(r"<link[^>]*\bhref\s*=", page, re.I)
    assert 700_000 < len(page) < 1_200_000  # the ~820 kB client plus a ~60 kB recording
    rec = _recording(page)
    assert rec["viserVersion"] == viser.__version__
    types = [m["type"] for _, m in rec["messages"]]
    lap_s = doc_on["laps"][0]["time_s"]
    assert rec["durationSeconds"] == pytest.approx(lap_s + 1.0, abs=0.06)  # the lap, then a 1 s hold
    frames = sorted({t for t, _ in rec["messages"]})
    assert int(lap_s * 20) - 1 <= len(frames) <= 401
    assert np.median(np.diff(frames)) == pytest.approx(0.05, abs=1e-6)
    names = {m.get("name") for _, m in rec["messages"] if m["type"] == "LineSegmentsMessage"}
    assert {"/track/center", "/track/left", "/track/right", "/path/run"} <= names
    assert types.count("CylinderMessage") >= 12  # the robot's legs and tires, not only its trunk
    assert "SetCameraPositionMessage" in types and "GlbMessage" not in types
    # no environment map (issue 23: the client kept its canvas at 5 % opacity until viser's default
    # HDR map had loaded and been prefiltered, 8-15 s on software WebGL): lit by plain lights
    env = [m for _, m in rec["messages"] if m["type"] == "EnvironmentMapMessage"]
    assert env and all(m["hdri_data"] is None for m in env)
    assert "HemisphereLightMessage" in types
    # after frame 0 only poses change: nothing is re-created
    later = {m["type"] for t, m in rec["messages"] if t > 0}
    assert later <= {"SetPositionMessage", "SetOrientationMessage"}
    roots = [m for t, m in rec["messages"] if m["type"] == "SetPositionMessage" and m.get("name") == "/robot_run/base_link"]
    xy = np.array([m["position"][:2] for m in roots])
    assert len(xy) >= len(frames) - 1 and np.ptp(xy[:, 0]) > 1.0  # the robot drives around


def test_compare_html_races_both_robots_in_one_3d_scene(compare_html):
    _self_contained(compare_html)
    assert compare_html.count('<iframe class="replay3d"') == 1  # one client bundle, both runs
    rec = _recording(_replay3d_page(compare_html))
    names = {m.get("name") for _, m in rec["messages"]}
    assert {"/path/a", "/path/b", "/robot_a/base_link", "/robot_b/base_link"} <= names


def test_reports_keep_the_2d_replay_without_viser(doc_on, monkeypatch):
    import sys

    from server.reports.replay3d import fastest_lap_replay_html

    monkeypatch.setitem(sys.modules, "viser", None)  # import viser -> ImportError
    assert fastest_lap_replay_html(doc_on) is None
    html = run_report_html(doc_on)
    _self_contained(html)
    assert "viser is not installed" in html and 'class="replay-data"' in html and "<iframe" not in html
    assert "<iframe" not in run_report_html(doc_on, replay3d=False)


def _scene_part(png) -> np.ndarray:
    """The middle of a 3D replay screenshot: below viser's notifications, above its timeline."""
    from PIL import Image

    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    h = img.shape[0]
    return img[int(0.3 * h):int(0.88 * h)]


@pytest.mark.skipif(not HAVE_CHROMIUM, reason=NO_CHROMIUM)
@pytest.mark.browser
def test_saved_run_report_plays_the_3d_replay_from_disk(run_html, tmp_path):
    """Open the saved report from file:// in Chromium: the iframe's scene draws (track lines and
    robot, not a blank or still-fading canvas), moves, logs no errors, and nothing but the file
    itself is requested."""
    pytest.importorskip("playwright.sync_api")
    import time

    path = tmp_path / "report.html"
    path.write_text(run_html, encoding="utf-8")
    errors: list[str] = []
    requests: list[str] = []
    with chromium(CHROMIUM_EXTRA) as browser:
        page = browser.new_page(viewport={"width": 1200, "height": 900})
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda exc: errors.append(str(exc)))
        page.on("request", lambda r: requests.append(r.url))
        page.goto(path.as_uri(), wait_until="load", timeout=30_000)
        frame_el = page.locator("iframe.replay3d")
        frame_el.scroll_into_view_if_needed()
        page.frame_locator("iframe.replay3d").locator("canvas").first.wait_for(timeout=60_000)
        box = frame_el.bounding_box()  # clipped page shots: an element shot takes seconds here
        # viser fades the scene in; software WebGL on a busy machine can take several seconds
        shots, deadline = [], time.monotonic() + 90.0
        while True:
            shot = tmp_path / f"replay3d_{len(shots)}.png"
            page.screenshot(path=str(shot), clip=box)
            shots.append(shot)
            part = _scene_part(shot)
            if (part.max(axis=2) < 170).mean() > 0.001 or time.monotonic() > deadline:
                break
            page.wait_for_timeout(500)
        page.wait_for_timeout(1500)
        later = tmp_path / "replay3d_later.png"
        page.screenshot(path=str(later), clip=box)
    part = _scene_part(shots[-1])
    dark = float((part.max(axis=2) < 170).mean())  # track boundaries, start line, tires
    assert dark > 0.001, f"the 3D replay looks blank or faded ({dark:.4%} dark pixels)"
    distinct = len({tuple(v // 8 for v in px) for px in part[::5, ::5].reshape(-1, 3)})
    assert distinct > 40, f"the 3D replay looks blank ({distinct} distinct colors)"
    assert np.abs(part - _scene_part(later)).max() > 50, "the 3D replay did not move"
    assert not errors, f"console errors: {errors[:5]}"
    remote = [u for u in requests if not u.startswith(("file:", "data:", "blob:", "about:"))]
    assert not remote, f"network requests: {remote[:5]}"


# ----------------------------------------------------------------------------- PDF, RRD


def _pdf_text(data: bytes) -> str:
    reader = pypdf.PdfReader(io.BytesIO(data))
    assert len(reader.pages) >= 4
    return "\n".join(p.extract_text() for p in reader.pages)


def test_compare_pdf_has_the_results_table_text(docs, cmp):
    data, media, name = build_compare_report(docs[True], docs[False], cmp, "pdf")
    assert media == "application/pdf" and name.endswith(".pdf") and data[:5] == b"%PDF-"
    text = _pdf_text(data)
    assert "Mean lap time" in text and "Roll OFF (B)" in text and "Delta %" in text
    m = cmp["metrics"]["mean_lap_time_s"]
    line = next(ln for ln in text.splitlines() if ln.startswith("Mean lap time"))
    assert f"{m['b']:.3f}" in line and f"{m['a']:.3f}" in line and f"{m['delta_pct']:+.1f}%" in line


def test_run_pdf_has_the_results_table_text(doc_on):
    text = _pdf_text(run_report_pdf(doc_on))
    assert "Mean lap time" in text
    assert f"{doc_on['summary']['mean_lap_time_s']:.3f}" in text


def test_rrd_is_a_rerun_recording(doc_on, l_track):
    data = run_recording_rrd(doc_on, track=l_track)
    assert len(data) > 10_000 and data[:4] == RRD_MAGIC == b"RRF2"


# ----------------------------------------------------------------------------- dispatcher


def test_dispatcher_formats_and_rejections(doc_on, docs):
    assert REPORT_FORMATS == {"csv", "parquet", "html", "pdf", "rrd", "mcap"} and COMPARE_FORMATS == {"html", "pdf"}
    data, media, name = build_run_report(doc_on, "csv")
    assert data == samples_csv(doc_on) and media.startswith("text/csv") and name == "roll-on-bicycle.csv"
    data, media, name = build_run_report(doc_on, "parquet")
    assert data[:4] == b"PAR1" and name.endswith(".parquet")
    for bad in ("xlsx", "", None, "csv;", "laps"):
        with pytest.raises(ValueError):
            build_run_report(doc_on, bad)
    with pytest.raises(ValueError):
        build_compare_report(docs[True], docs[False], None, "csv")
