"""The HTML reports in a real browser (Debian's chromium, driven by Playwright): the images load, the
tables have consistent columns, and nothing is fetched from the network."""

from __future__ import annotations

import os
import shutil

import pytest
from inproc_helpers import mtjsim

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def browser():
    if CHROMIUM is None:
        if os.environ.get("MTJSIM_REQUIRE_BROWSER"):
            pytest.fail("chromium is not installed (ci/install-system.sh installs it)")
        pytest.skip("chromium is not installed (apt-get install chromium)")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True,
                              args=["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                                    "--disable-component-update", "--disable-sync", "--no-first-run"])
        yield b
        b.close()


def _check_page(browser, path):
    page = browser.new_page()
    fetched = []

    def route(r):
        url = r.request.url
        if url.startswith(("file://", "data:")):
            r.continue_()
        else:
            fetched.append(url)
            r.abort()

    page.route("**/*", route)
    page.goto(path.as_uri())
    page.wait_for_load_state("load")
    images = page.eval_on_selector_all("img", "els => els.map(e => [e.complete, e.naturalWidth, e.alt])")
    tables = page.eval_on_selector_all(
        "table", "ts => ts.map(t => Array.from(t.rows).map(r => r.cells.length))")
    page.close()
    assert images and all(done and width > 0 for done, width, _ in images), images
    assert tables and all(len(set(rows)) == 1 for rows in tables), tables
    assert fetched == []
    return len(images), len(tables)


def test_example1_html_in_a_browser(browser, tmp_path):
    proc = mtjsim("paper", "example1", "--quick", "--duration", "1", "--interface", "virtual",
                  "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    n_img, n_tab = _check_page(browser, tmp_path / "example1.html")
    assert n_img >= 5 and n_tab >= 2


def test_analysis_html_in_a_browser(browser, tmp_path):
    proc = mtjsim("analyze", "example1", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    n_img, n_tab = _check_page(browser, tmp_path / "analysis.html")
    assert n_img >= 4 and n_tab >= 2
