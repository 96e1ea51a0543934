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

from controller.laps import METRIC_KEYS, compare
from controller.loop import run_laps
from controller.params import Params
from controller.plants.bicycle import BicyclePlant
from controller.runfile import run_document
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
    assert rows[0] == columns + ["lap"]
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


def test_samples_parquet_round_trips_the_csv_columns(doc_on):
    table = pq.read_table(io.BytesIO(samples_parquet(doc_on)))
    header = _csv_rows(samples_csv(doc_on))[0]
    assert table.column_names == header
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
    assert rows[0][:4] == ["lap", "time_s", "t_start", "t_end"]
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
    assert REPORT_FORMATS == {"csv", "parquet", "html", "pdf", "rrd"} and COMPARE_FORMATS == {"html", "pdf"}
    data, media, name = build_run_report(doc_on, "csv")
    assert data == samples_csv(doc_on) and media.startswith("text/csv") and name == "roll-on-bicycle.csv"
    data, media, name = build_run_report(doc_on, "parquet")
    assert data[:4] == b"PAR1" and name.endswith(".parquet")
    for bad in ("xlsx", "", None, "csv;", "laps"):
        with pytest.raises(ValueError):
            build_run_report(doc_on, bad)
    with pytest.raises(ValueError):
        build_compare_report(docs[True], docs[False], None, "csv")
