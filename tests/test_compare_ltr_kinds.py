"""GET /api/compare and the comparison reports with both LTRs, named (controller.ltr_kinds):
`formula` on every plant, `contact` where the plant measures wheel loads (fourwheel here), and
which of the two the headline |LTR| numbers are. Real 1-lap runs on the L-track, over HTTP."""

from __future__ import annotations

import io
import re

import pytest
from support import api_client, finished_runs

from controller.jsonsafe import clean
from controller.ltr_kinds import two_ltrs
from server.services.documents import run_document

# Each module fixture drives fourwheel and bicycle pairs through a server (10-20 s): the full suite, not the inner loop.
pytestmark = pytest.mark.slow

TOKEN = "ltr-kinds-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    yield from api_client(tmp_path_factory, TOKEN, max_concurrent_runs=2)


@pytest.fixture(scope="module")
def runs(client):
    """{(plant, roll): run id} of completed 1-lap runs: fourwheel and bicycle, roll ON and OFF."""
    return finished_runs(client, headers=AUTH)


def _compare(client, runs, a, b) -> dict:
    r = client.get(f"/api/compare?a={runs[a]}&b={runs[b]}")
    assert r.status_code == 200, r.text
    return r.json()


def _docs(client, runs, a, b):
    st = client.app.state.rollrace
    return [run_document(client.app.state.store, client.app.state.store.get_run(runs[k])) for k in (a, b)]


def test_a_fourwheel_pair_has_both_kinds_and_the_headline_is_the_contact_ltr(client, runs):
    on, off = ("fourwheel", True), ("fourwheel", False)
    cmp = _compare(client, runs, on, off)
    kinds = cmp["ltr_kinds"]
    assert set(kinds) == {"formula", "contact", "formula_geometry"} and all(kinds[k] is not None for k in kinds)
    assert kinds == clean(two_ltrs(*_docs(client, runs, on, off)))  # the controller's numbers, as they are
    for k in ("formula", "contact"):
        for stat in ("mean_abs_ltr", "peak_abs_ltr"):
            s = kinds[k][stat]
            assert 0 < s["a"] < 1 and 0 < s["b"] < 1
            assert s["delta_pct"] == pytest.approx(100 * (s["a"] - s["b"]) / s["b"])
        assert kinds[k]["ltr_bins"] and kinds[k]["ltr_reduction_max_pct"] is not None
    assert cmp["ltr_kind"] == cmp["a"]["ltr_kind"] == cmp["b"]["ltr_kind"] == "contact"
    # The headline rows are the contact kind's numbers (the telemetry's ltr is from the wheel loads).
    for stat in ("mean_abs_ltr", "peak_abs_ltr"):
        for s in ("a", "b"):
            assert cmp["metrics"][stat][s] == pytest.approx(kinds["contact"][stat][s], rel=1e-9)
    assert cmp["ltr_reduction_max_pct"] == pytest.approx(kinds["contact"]["ltr_reduction_max_pct"], rel=1e-9)


def test_a_bicycle_pair_has_the_formula_and_no_contact(client, runs):
    cmp = _compare(client, runs, ("bicycle", True), ("bicycle", False))
    assert cmp["ltr_kinds"]["contact"] is None
    formula = cmp["ltr_kinds"]["formula"]
    assert formula is not None and formula["ltr_bins"]
    assert cmp["ltr_kind"] == cmp["a"]["ltr_kind"] == cmp["b"]["ltr_kind"] == "formula"
    assert cmp["metrics"]["mean_abs_ltr"]["a"] == pytest.approx(formula["mean_abs_ltr"]["a"], rel=1e-9)


def test_a_fourwheel_run_against_a_bicycle_run_says_the_headline_is_mixed(client, runs):
    cmp = _compare(client, runs, ("fourwheel", True), ("bicycle", False))
    assert cmp["ltr_kinds"]["contact"] is None and cmp["ltr_kinds"]["formula"] is not None
    assert (cmp["ltr_kind"], cmp["a"]["ltr_kind"], cmp["b"]["ltr_kind"]) == ("mixed", "contact", "formula")


def _kind_rows(html: str) -> dict[str, str]:
    table = re.search(r'<table[^>]*\bid="ltr-kinds"[^>]*>(.*?)</table>', html, re.S)
    assert table, "no 'LTR by kind' table"
    return dict(re.findall(r'<tr[^>]*data-kind="(\w+)"[^>]*>(.*?)</tr>', table.group(1), re.S))


def test_the_comparison_reports_show_ltr_by_kind(client, runs):
    fw = f"a={runs[('fourwheel', True)]}&b={runs[('fourwheel', False)]}"
    cmp = client.get(f"/api/compare?{fw}").json()
    rows = _kind_rows(client.get(f"/api/compare/report.html?{fw}").text)
    assert list(rows) == ["formula", "contact"]
    for kind, row in rows.items():
        values = [float(v) for v in re.findall(r'data-value="([^"]+)"', row)]
        r = cmp["ltr_kinds"][kind]
        assert values == [r["mean_abs_ltr"]["b"], r["mean_abs_ltr"]["a"], r["mean_abs_ltr"]["delta_pct"],
                          r["peak_abs_ltr"]["b"], r["peak_abs_ltr"]["a"], r["peak_abs_ltr"]["delta_pct"],
                          r["ltr_reduction_max_pct"]]
    assert "contact (headline)" in rows["contact"] and "headline" not in rows["formula"]

    bi = f"a={runs[('bicycle', True)]}&b={runs[('bicycle', False)]}"
    rows = _kind_rows(client.get(f"/api/compare/report.html?{bi}").text)
    assert "formula (headline)" in rows["formula"] and "not measured by this plant" in rows["contact"]
    mixed = f"a={runs[('fourwheel', True)]}&b={runs[('bicycle', False)]}"
    html = client.get(f"/api/compare/report.html?{mixed}").text
    assert "not measured by B&#x27;s plant (bicycle)" in _kind_rows(html)["contact"]
    assert "mixed LTR kinds" in html

    from pypdf import PdfReader

    pdf = client.get(f"/api/compare/report.pdf?{fw}")
    text = "".join(p.extract_text() for p in PdfReader(io.BytesIO(pdf.content)).pages)
    assert "LTR by kind" in text and "contact (headline)" in text
    best = cmp["ltr_kinds"]["formula"]["ltr_reduction_max_pct"]
    line = next(ln for ln in text.splitlines() if ln.startswith("formula"))
    assert f"{cmp['ltr_kinds']['formula']['mean_abs_ltr']['b']:.3f}" in line and f"{best:.1f}%" in line
