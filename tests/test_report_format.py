"""What a reader of a report sees, over the app's HTTP API: download names, PDF pages (size, page
numbers, timestamps), the run colours, roll in degrees, B before A in every table, the |LTR|
headline without unstable bins, one table style. Two real 1-lap bicycle runs (roll ON, OFF)."""

from __future__ import annotations

import html as html_mod
import io
import json
import math
import re

import pypdf
import pytest

from browser import HAVE_CHROMIUM, NO_CHROMIUM, SHOTS, Console, chromium
from server.reports import COMPARE_FORMATS, REPORT_FORMATS, compare_report_html
from server.reports.ltr_bins import MIN_BASELINE_LTR, ltr_headline
from support import finished_runs
from test_reports import Tables

# The module fixture drives runs and downloads every report format (about 25 s): the full suite, not the inner loop.
pytestmark = pytest.mark.slow

ISO = re.compile(r"\d{4}-\d{2}-\d{2}T\d{2}:\d{2}")  # a raw ISO timestamp, as the database keeps it
HUMAN = re.compile(r"\d{4}-\d{2}-\d{2} \d{2}:\d{2} UTC")
A4_PORTRAIT = (595.0, 842.0)  # points
BLUE, ORANGE = "#1f6fb4", "#e8780c"


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    from fastapi.testclient import TestClient

    from rollrace.app import create_app
    from server.settings import Settings

    db = tmp_path_factory.mktemp("db") / "fmt.db"
    settings = Settings(database_url=f"sqlite:///{db}", operator_token="t", data_dir=str(db.parent),
                        study_executor="off")
    with TestClient(create_app(settings, live_view=False)) as c:
        yield c


@pytest.fixture(scope="module")
def runs(client):
    r = finished_runs(client, plants=("bicycle",), laps=1, headers={"Authorization": "Bearer t"})
    return r[("bicycle", True)], r[("bicycle", False)]


@pytest.fixture(scope="module")
def downloads(client, runs):
    """{path: response} of every report of run A and of the A vs B comparison."""
    a, b = runs
    out = {f"run.{f}": client.get(f"/api/runs/{a}/report.{f}") for f in sorted(REPORT_FORMATS)}
    out |= {f"compare.{f}": client.get(f"/api/compare/report.{f}?a={a}&b={b}") for f in sorted(COMPARE_FORMATS)}
    for name, r in out.items():
        assert r.status_code == 200, (name, r.text[:200])
    return out


def _visible_html(text: str) -> str:
    """The report less its 3D player (a whole page in the iframe's srcdoc) and script blocks."""
    text = re.sub(r'srcdoc="[^"]*"', 'srcdoc=""', text)
    return re.sub(r"<script[^>]*>.*?</script>", "", text, flags=re.S)


# ----------------------------------------------------------------------------- file names


def test_download_names_say_the_run_once_for_every_format(downloads, runs):
    a, b = runs
    for fmt in REPORT_FORMATS:
        cd = downloads[f"run.{fmt}"].headers["content-disposition"]
        assert cd == f'attachment; filename="run-{a}-roll-on-bicycle.{fmt}"', cd
    for fmt in COMPARE_FORMATS:
        cd = downloads[f"compare.{fmt}"].headers["content-disposition"]
        assert cd == f'attachment; filename="compare-{a}-vs-{b}-roll-on-vs-roll-off-bicycle.{fmt}"', cd
        assert f"run-{a}" not in cd and "run-run" not in cd


# ----------------------------------------------------------------------------- PDF


def _pages(r) -> list:
    return pypdf.PdfReader(io.BytesIO(r.content)).pages


def test_pdf_pages_are_all_a4_portrait_numbered_with_human_timestamps(downloads, client, runs):
    created = client.get(f"/api/runs/{runs[0]}").json()["created_at"]
    assert ISO.match(created)  # the API keeps ISO; the PDF must not show it
    for name in ("run.pdf", "compare.pdf"):
        pages = _pages(downloads[name])
        assert len(pages) >= 4
        boxes = {tuple(round(float(v)) for v in p.mediabox) for p in pages}
        assert boxes == {(0, 0, *A4_PORTRAIT)}, (name, boxes)  # figures too, run and compare alike
        texts = [p.extract_text() for p in pages]
        for i, t in enumerate(texts, 1):
            assert f"page {i} of {len(pages)}" in t, (name, i)
        full = "\n".join(texts)
        assert not ISO.search(full), (name, ISO.search(full).group(0))
        assert HUMAN.search(full) and created[:10] in full


def test_pdf_tables_share_one_font_size(downloads):
    """Cells of the results, laps, bins and run tables: one size (they were 9, 8 and 7.5 pt)."""
    for name, cells in (("run.pdf", ("Mean lap time [s]", "Time [s]", "|a_y| bin [m/s²]", "Plant")),
                        ("compare.pdf", ("Mean lap time [s]", "In headline", "formula (headline)", "Plant"))):
        sizes: dict[str, set] = {}

        def visit(text, cm, tm, font, size):
            if text.strip() in cells:
                sizes.setdefault(text.strip(), set()).add(round(size * tm[0] * cm[0], 2))

        for p in _pages(downloads[name]):
            p.extract_text(visitor_text=visit)
        assert set(sizes) == set(cells), (name, sizes)
        assert len(set().union(*sizes.values())) == 1, (name, sizes)


def test_pdf_compare_puts_b_before_a_and_roll_in_degrees(downloads):
    text = "\n".join(p.extract_text() for p in _pages(downloads["compare.pdf"]))
    lines = text.splitlines()
    head = next(ln for ln in lines if ln.startswith("Metric"))
    assert head.index("Roll OFF (B)") < head.index("Roll ON (A)") < head.index("Delta %")
    bins = next(ln for ln in lines if ln.startswith("|a_y| bin"))
    assert bins.index("(B)") < bins.index("(A)") < bins.index("Reduction")
    assert text.index("Laps B:") < text.index("Laps A:")
    assert "roll theta [deg]" in text and "theta max [deg]" in text and "[rad]" not in text


# ----------------------------------------------------------------------------- HTML


def test_html_reports_show_human_timestamps(downloads, client, runs):
    created = client.get(f"/api/runs/{runs[0]}").json()["created_at"]
    for name in ("run.html", "compare.html"):
        text = _visible_html(downloads[name].text)
        assert not ISO.search(text), (name, ISO.search(text).group(0))
        meta = Tables(downloads[name].text).tables["meta-table"]
        row = next(r for r in meta["rows"] if r["cells"][0][2] == "Created")
        assert HUMAN.fullmatch(row["cells"][-1][2]) and row["cells"][-1][2].startswith(created[:10])


def _side(h: str) -> str | None:
    return "B" if h == "B" or h.endswith("(B)") else "A" if h == "A" or h.endswith("(A)") else None


def test_every_compare_table_puts_b_first_then_a_then_the_delta(downloads):
    """Each group of columns that ends at a delta (Delta %, Reduction) holds B's columns, then
    A's; a table without a delta has B's, then A's."""
    text = downloads["compare.html"].text
    checked = 0
    for tid, t in Tables(text).tables.items():
        head = t["head"]
        if not any(_side(h) for h in head):
            continue
        checked += 1
        group: list[str] = []
        for i, h in enumerate(head + ["end"]):
            if h in ("Delta %", "Reduction", "end"):
                sides = [x for x in group if x]
                assert sides == sorted(sides, reverse=True), (tid, head)  # B..., then A...
                if h != "end":
                    assert set(sides) == {"A", "B"}, (tid, head)  # a delta follows both runs' columns
                group = []
            else:
                group.append(_side(h))
    assert checked >= 5  # results, bins, kinds, runs, parameters
    # per-run sections too: B's laps and events before A's
    assert text.index('id="laps-b"') < text.index('id="laps-a"')
    for sec in ("events", "meta"):
        part = re.search(rf'<section id="{sec}">(.*?)</section>', text, re.S).group(1)
        assert part.index("<h3>B") < part.index("<h3>A"), sec


def test_html_reports_use_the_run_colours(downloads):
    for name, want in (("run.html", {BLUE}), ("compare.html", {BLUE, ORANGE})):
        text = downloads[name].text
        figs = re.findall(r"<svg class=\"fig\".*?</svg>", text, re.S)
        assert len(figs) == 3
        strokes = set(re.findall(r"#[0-9a-f]{6}", "".join(figs)))
        assert want <= strokes, (name, want - strokes)
        assert not {"#d62728", "#1f77b4"} & strokes  # matplotlib's tab:red / tab:blue, the old colours
        data = json.loads(re.search(r'class="replay-data">(.*?)</script>', text, re.S).group(1).replace("<\\/", "</"))
        assert {r["color"] for r in data["runs"]} == want
    # A is blue and B orange in the compare report's 2D replay
    data = json.loads(re.search(r'class="replay-data">(.*?)</script>', downloads["compare.html"].text, re.S)
                      .group(1).replace("<\\/", "</"))
    assert {r["tag"]: r["color"] for r in data["runs"]} == {"A": BLUE, "B": ORANGE}


def test_pages_config_carries_the_same_colours(client):
    page = client.get("/").text
    config = json.loads(html_mod.unescape(re.search(r'id="rollrace-config"[^>]*>(.*?)</script>', page, re.S).group(1)))
    assert config["colors"] == {"a": BLUE, "b": ORANGE, "roll_on": BLUE, "roll_off": ORANGE}


def test_roll_shows_in_degrees_in_the_html_views(downloads, client, runs):
    text = downloads["run.html"].text
    params = {r["cells"][0][2]: r["cells"][1][2] for r in Tables(text).tables["params-table"]["rows"]}
    recorded = client.get(f"/api/runs/{runs[0]}").json()["params"]["mpc"]["soft"]["theta_max"]
    assert float(params["theta max [deg]"]) == pytest.approx(math.degrees(recorded), abs=1e-3)
    assert not any("[rad]" in k for k in params)
    assert "roll theta [deg]" in text  # the lap traces' axis
    script = re.search(r"<script>(.*?)</script>", text, re.S).group(1)
    assert '"  roll [deg] "' in script and "180 / Math.PI" in script  # the 2D replay's readout


def test_every_html_table_has_the_one_table_class(downloads):
    for name in ("run.html", "compare.html"):
        text = _visible_html(downloads[name].text)
        tags = re.findall(r"<table\b[^>]*>", text)
        assert len(tags) >= 5
        assert all('class="report-table"' in t for t in tags), (name, [t for t in tags if "report-table" not in t])
        assert not re.search(r"<(?:table|td|th|tr)\b[^>]*\bstyle=", text)


# ----------------------------------------------------------------------------- the |LTR| headline


def _bin(lo, n_a, n_b, ltr_a, ltr_b):
    return {"ay_lo": lo, "ay_hi": lo + 0.2, "n_a": n_a, "n_b": n_b, "ltr_a": ltr_a, "ltr_b": ltr_b,
            "reduction_pct": 100.0 * (ltr_b - ltr_a) / ltr_b}


UNSTABLE_BINS = [
    _bin(0.0, 300, 300, 0.0170, 0.0020),  # B near zero: -750 %
    _bin(0.2, 300, 300, 0.0005, 0.0200),  # B near zero the other way: +97.5 %, would be the headline
    _bin(1.0, 200, 220, 0.0900, 0.2000),  # 55 %
    _bin(1.2, 25, 19, 0.0200, 0.2100),    # too few of B's samples: 90.5 %
    _bin(1.4, 180, 160, 0.1100, 0.2400),  # 54.2 %
]


def test_ltr_headline_leaves_out_low_baseline_and_thin_bins():
    h = ltr_headline(UNSTABLE_BINS)
    assert [b["stable"] for b in h["bins"]] == [False, False, True, False, True]
    assert h["best_pct"] == pytest.approx(55.0) and h["best_bin"]["ay_lo"] == 1.0 and h["n_stable"] == 2
    assert "under 0.05" in h["bins"][0]["excluded"] and "samples" in h["bins"][3]["excluded"]
    assert max(b["reduction_pct"] for b in UNSTABLE_BINS) > 90  # what the old headline would have said
    assert ltr_headline(UNSTABLE_BINS[:2])["best_pct"] is None  # nothing stable: no headline
    assert MIN_BASELINE_LTR == 0.05


def test_compare_html_marks_unstable_bins_and_says_what_the_headline_is(client, runs):
    from server.services.documents import run_document
    from server.reports.ltr_kinds import with_ltr_kinds

    a, b = runs
    cmp = client.get(f"/api/compare?a={a}&b={b}").json()
    fake = dict(cmp, ltr_bins=UNSTABLE_BINS, ltr_reduction_max_pct=97.5)
    store = client.app.state.store
    da, db = (run_document(store, store.get_run(i)) for i in (a, b))
    text = compare_report_html(da, db, with_ltr_kinds(da, db, fake), replay3d=False)
    rows = Tables(text).tables["ltr-bins"]["rows"]
    assert [r["attrs"]["data-stable"] for r in rows] == ["false", "false", "true", "false", "true"]
    assert rows[0]["attrs"].get("class") == "aux" and rows[0]["cells"][-1][2].startswith("no: ")
    assert rows[2]["cells"][-1][2] == "yes"
    head = re.sub(r"<[^>]+>", "", re.search(r'<p id="ltr-headline">(.*?)</p>', text, re.S).group(1))
    assert "55.0%" in head and "1.00 - 1.20" in head and "97.5" not in head
    assert "left out (3 of 5 here" in html_mod.unescape(text) and "largest reduction of a single |a_y| bin" in text


# ----------------------------------------------------------------------------- in the browser


def _near(img, rgb: str, tol: int = 40) -> int:
    import numpy as np

    want = np.array([int(rgb[i:i + 2], 16) for i in (1, 3, 5)])
    return int((np.abs(img[..., :3].astype(int) - want).max(axis=2) < tol).sum())


@pytest.mark.skipif(not HAVE_CHROMIUM, reason=NO_CHROMIUM)
@pytest.mark.browser
def test_saved_compare_report_reads_b_then_a_in_the_run_colours(downloads, tmp_path):
    """The compare report opened from disk in Chromium: the results and bins tables' columns lie
    B, A, delta from left to right, the headline line is shown, and the lap traces are drawn in
    blue (A) and orange (B). Screenshot: report_compare.png."""
    pytest.importorskip("playwright.sync_api")
    import numpy as np
    from PIL import Image

    path = tmp_path / "compare.html"
    path.write_bytes(downloads["compare.html"].content)
    SHOTS.mkdir(parents=True, exist_ok=True)
    with chromium(["--allow-file-access-from-files"]) as browser:
        page = browser.new_page(viewport={"width": 1200, "height": 1400})
        console = Console(page)
        page.goto(path.as_uri(), wait_until="load", timeout=30_000)
        for tid, b_head, a_head, d_head in (("results", "Roll OFF (B)", "Roll ON (A)", "Delta %"),
                                            ("ltr-bins", "Mean |LTR| (B)", "Mean |LTR| (A)", "Reduction")):
            xs = [page.locator(f"#{tid} th", has_text=h).first.bounding_box()["x"] for h in (b_head, a_head, d_head)]
            assert xs[0] < xs[1] < xs[2], (tid, xs)
        headline = page.locator("#ltr-headline").inner_text()
        assert headline.startswith("Max mean |LTR| reduction at matched |a_y|") and "%" in headline
        assert page.locator("#results").evaluate("t => getComputedStyle(t).borderCollapse") == "collapse"
        page.screenshot(path=str(SHOTS / "report_compare.png"))
        fig = page.locator('svg[aria-label="lap-traces"]')
        fig.scroll_into_view_if_needed()
        shot = tmp_path / "traces.png"
        page.screenshot(path=str(shot), clip=fig.bounding_box())
        console.check("compare report", page_messages=False)
    img = np.asarray(Image.open(shot).convert("RGB"))
    assert _near(img, BLUE) > 300 and _near(img, ORANGE) > 300, (_near(img, BLUE), _near(img, ORANGE))
    assert _near(img, "#d62728") < 30  # no tab:red left
