"""Shared helpers of the browser tests (Playwright driving Debian's Chromium).

Used by test_pages.py, test_scene.py and test_e2e.py: the Chromium launch, a live uvicorn
server in a thread, console-error collection, pixel checks of 2D canvases and of the 3D
(WebGL) canvas in a screenshot, the API-equals-page check of `data-key`/`data-value` cells,
report downloads, and the projection of a ground point into a Viser client's camera.
"""

from __future__ import annotations

import base64
import io
import math
import os
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from rollrace.bench.process import free_port, serve_in_thread  # noqa: F401 - free_port is used by the tests
from support import wait_until  # noqa: F401 - the browser tests poll with it too

CHROMIUM = "/usr/bin/chromium"
HAVE_CHROMIUM = os.path.exists(CHROMIUM)
NO_CHROMIUM = f"no Chromium at {CHROMIUM} (apt-get install chromium)"
# Software WebGL (SwiftShader) for Viser's 3D canvas; the rest keeps Chromium quiet and offline.
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
        "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update",
        "--disable-sync"]
# Test runs write their screenshots under data/ (git-ignored) so `make test` leaves the tree
# clean; ROLLRACE_SCREENSHOTS=docs/screenshots refreshes the README's copies.
SHOTS = Path(os.environ.get("ROLLRACE_SCREENSHOTS") or Path(__file__).resolve().parents[1] / "data" / "screenshots")
# Magic bytes of each report format (CSV: its header line, the first column with its unit).
MAGIC = {"csv": b"t_s,", "parquet": b"PAR1", "html": b"<!DOCTYPE html", "pdf": b"%PDF", "rrd": b"RRF2",
         "mcap": b"\x89MCAP0\r\n"}
# Chromium's intervention notice for the Viser client's own pointer handling during a drag
# (a passive wheel/touch listener calling preventDefault); nothing of ours.
PASSIVE_LISTENER = "preventDefault inside passive event listener"


@contextmanager
def chromium(extra_args=()):
    """Debian's Chromium, headless, with software WebGL, driven by Playwright; closed on exit."""
    from playwright import sync_api

    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=[*ARGS, *extra_args])
        try:
            yield browser
        finally:
            browser.close()



def serve(app, name: str = "test-server"):
    """Run an ASGI app on uvicorn in a thread (context manager); yields host:port."""
    return serve_in_thread(app, name, timeout_s=30.0)


@contextmanager
def app_server(tmp: Path, token: str):
    """The whole app (`rollrace.app.create_app`: API, pages, Viser relay) on a temporary SQLite
    database with an operator token; yields (base URL, app)."""
    from rollrace.app import create_app
    from server.settings import Settings

    settings = Settings(database_url=f"sqlite:///{tmp / 'ui.db'}", operator_token=token, data_dir=str(tmp / "data"))
    app = create_app(settings)
    with serve(app) as hostport:
        yield f"http://{hostport}", app


class Console:
    """Console errors and uncaught page errors of a page; `check` fails on any.

    ignore: fragments of messages that are not ours (e.g. PASSIVE_LISTENER during Viser drags)."""

    def __init__(self, page, ignore: tuple[str, ...] = ()):
        self.page = page
        self.ignore = tuple(ignore)
        self.errors: list[str] = []
        page.on("console", lambda m: self._add(f"console {m.type}: {m.text}") if m.type == "error" else None)
        page.on("pageerror", lambda e: self._add(f"page error: {e}"))

    def _add(self, text: str) -> None:
        if not any(fragment in text for fragment in self.ignore):
            self.errors.append(text)

    def take_expected(self, fragment: str, count: int) -> None:
        """Remove the `count` errors the test provoked on purpose (e.g. a 401 resource load)."""
        hits = [e for e in self.errors if fragment in e]
        assert len(hits) == count, f"expected {count} console error(s) with {fragment!r}, got {self.errors}"
        self.errors = [e for e in self.errors if fragment not in e]

    def check(self, where: str, page_messages: bool = True) -> None:
        assert not self.errors, f"{where}: {self.errors}"
        if page_messages:  # nor an error message of a dashboard page itself (a failed fetch, a script that threw)
            shown = self.page.eval_on_selector_all(".msg.error", "els => els.map(e => e.textContent)")
            assert not shown, f"{where}: the page shows {shown}"


def _resolve(data, key: str):
    for part in key.split("."):
        data = data[int(part)] if isinstance(data, list) else data[part]
    return data


def assert_cells_equal(page, selector: str, api_json) -> int:
    """Every [data-key] under selector carries exactly the API's number; returns how many."""
    cells = page.eval_on_selector_all(f"{selector} [data-key]", "els => els.map(e => [e.dataset.key, e.dataset.value])")
    for key, value in cells:
        expected = _resolve(api_json, key)
        if expected is None:
            assert value == "null", f"{key}: page {value!r}, API null"
        else:
            assert float(value) == expected, f"{key}: page {value!r}, API {expected!r}"
    return len(cells)


# Pixel census of a 2D canvas: saturated pixels (series, colored paths; grid and text are gray),
# blue-ish (series A) and orange-ish (series B) ones, and a hash of the whole image.
PIXELS_JS = """(sel) => {
  const c = document.querySelector(sel);
  if (!c || !c.width || !c.height) return null;
  const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
  let colored = 0, blue = 0, orange = 0, hash = 0;
  for (let i = 0; i < d.length; i += 4) {
    const [r, g, b, a] = [d[i], d[i + 1], d[i + 2], d[i + 3]];
    hash = (hash * 31 + r * 7 + g * 3 + b + a) | 0;
    if (a < 40) continue;
    if (Math.max(r, g, b) - Math.min(r, g, b) > 40) colored++;
    if (b > r + 60) blue++;
    if (r > b + 100) orange++;
  }
  return {colored, blue, orange, hash, w: c.width, h: c.height};
}"""


def sideways_overflow_px(page, timeout_ms: int = 15_000) -> float:
    """How far the page scrolls sideways, once it has had `timeout_ms` to fit: a page lays out
    again after a resize (the plots re-size on its event), on a busy machine only later."""
    try:
        page.wait_for_function("document.documentElement.scrollWidth <= document.documentElement.clientWidth",
                               timeout=timeout_ms)
    except Exception:  # noqa: BLE001 - the caller asserts, with by how much it does not fit
        pass
    return page.evaluate("document.documentElement.scrollWidth - document.documentElement.clientWidth")


def pixels(page, selector: str) -> dict:
    px = page.evaluate(PIXELS_JS, selector)
    assert px is not None, f"no canvas {selector}"
    return px


def download(page, selector: str, fmt: str) -> int:
    """Click a download link; the file must be non-empty, of format `fmt`; its size."""
    with page.expect_download(timeout=30_000) as info:
        page.click(selector)
    dl = info.value
    assert dl.failure() is None, f"{selector}: download failed: {dl.failure()}"
    data = Path(dl.path()).read_bytes()
    assert len(data) > 0, f"{selector}: empty download"
    assert data.startswith(MAGIC[fmt]), f"{selector}: {dl.suggested_filename} is not {fmt}: {data[:16]!r}"
    assert dl.suggested_filename.endswith(f".{fmt}"), dl.suggested_filename
    return len(data)


# --- the 3D canvas ------------------------------------------------------------------------------


def screenshot(page, path: Path | None = None) -> bytes:
    """PNG of the viewport straight from Chromium (CDP Page.captureScreenshot), WebGL included.

    While Viser streams a run, Playwright's page.screenshot took 3-8 s per capture here (2 cores,
    software WebGL, two live pages); this took about 1 s."""
    cdp = page.context.new_cdp_session(page)
    try:
        png = base64.b64decode(cdp.send("Page.captureScreenshot", {"format": "png", "optimizeForSpeed": True})["data"])
    finally:
        cdp.detach()
    if path is not None:
        Path(path).write_bytes(png)
    return png


def canvas_image(page, path: Path | None = None, selector: str = "canvas", box: dict | None = None) -> np.ndarray:
    """RGB pixels of the (first) canvas as the page shows it (a screenshot of its box, which
    also captures WebGL content); saved to `path` as the whole page when given. `box`: the
    canvas's bounding box if known (asking a page busy with a live scene takes a while)."""
    from PIL import Image

    box = box or page.locator(selector).first.bounding_box()
    assert box is not None and box["width"] > 300 and box["height"] > 300, f"no visible canvas: {box}"
    img = np.asarray(Image.open(io.BytesIO(screenshot(page, path))).convert("RGB"))
    x0, y0 = int(box["x"]), int(box["y"])
    return img[y0:y0 + int(box["height"]), x0:x0 + int(box["width"])]


def assert_not_blank(canvas: np.ndarray, where: str = "the canvas") -> int:
    """A drawn scene has many distinct colors; a blank (or failed WebGL) canvas has a few."""
    sample = canvas[::7, ::7].reshape(-1, 3)
    distinct = len({tuple(int(v) // 8 for v in px) for px in sample})
    assert distinct > 40, f"{where} looks blank ({distinct} distinct colors)"
    assert float(sample.std()) > 5.0, f"{where} looks blank (std {float(sample.std()):.1f})"
    return distinct


def changed_fraction(a: np.ndarray, b: np.ndarray, threshold: int = 24) -> float:
    """Fraction of pixels whose color changed by more than `threshold` (sum over RGB)."""
    assert a.shape == b.shape, (a.shape, b.shape)
    diff = np.abs(a.astype(np.int16) - b.astype(np.int16)).sum(axis=-1)
    return float((diff > threshold).mean())


def project(camera, p):
    """Pixel (u, v) of world point p in a Viser client's camera (OpenCV convention, vertical fov)."""
    import viser.transforms as tf

    R = tf.SO3(np.asarray(camera.wxyz)).as_matrix()
    x, y, z = R.T @ (np.asarray(p, float) - np.asarray(camera.position))
    f = 0.5 * camera.image_height / math.tan(0.5 * camera.fov)
    return 0.5 * camera.image_width + f * x / z, 0.5 * camera.image_height + f * y / z


def camera_ready(client) -> bool:
    """Whether a Viser client has reported its camera (image size) yet."""
    try:
        return client.camera.image_height > 0
    except AssertionError:
        return False
