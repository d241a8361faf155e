"""The HTML reports in a real browser (Debian's chromium, driven by Playwright): the images load, the
tables have consistent columns and header cells, the Markdown's lists are lists, no Markdown marker is
left in the visible text, the stylesheet applies, and nothing is fetched from the network.

Every study that writes HTML is here: Example 1 and 2, the analysis, a sweep and the fault matrix.
MTJSIM_REQUIRE_BROWSER=1 turns a missing chromium or Playwright into a failure instead of a skip."""

from __future__ import annotations

import os
import re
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
    try:
        from playwright import sync_api
    except ImportError:
        if os.environ.get("MTJSIM_REQUIRE_BROWSER"):
            pytest.fail("playwright is not installed (pip install -e .[test])")
        pytest.skip("playwright is not installed")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True,
                              args=["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                                    "--disable-component-update", "--disable-sync", "--no-first-run"])
        yield b
        b.close()


def _list_items(md: str) -> int:
    """The Markdown's list items (``- `` or ``1. `` at the start of a line, outside indented code)."""
    return sum(bool(re.match(r"(- |\d+\. )", line)) for line in md.splitlines())


def _check_page(browser, path, md_path=None, figures: bool = True):
    """Opens a report's page; checks its images, tables, lists and text; returns (images, tables)."""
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
    in_figures = page.eval_on_selector_all("figure > img", "els => els.length")
    tables = page.eval_on_selector_all(
        "table", "ts => ts.map(t => Array.from(t.rows).map(r => r.cells.length))")
    headers = page.eval_on_selector_all(  # per table: its first row's cells are all th, and how many th
        "table", "ts => ts.map(t => [t.rows[0] ? Array.from(t.rows[0].cells).every(c => c.tagName === 'TH') : false,"
                 " t.querySelectorAll('th').length])")
    items = page.eval_on_selector_all("li", "els => els.length")
    styled = page.eval_on_selector_all(
        "table", "ts => ts.map(t => getComputedStyle(t).borderCollapse)")
    text = page.inner_text("body")
    page.close()
    assert bool(images) == figures and all(done and width > 0 for done, width, _ in images), images
    assert in_figures == len(images)  # every figure as a figure (with its caption when it has one)
    assert tables and all(len(set(rows)) == 1 for rows in tables), tables
    assert all(first_row and n > 0 for first_row, n in headers), headers
    assert set(styled) == {"collapse"}, styled  # the page's stylesheet applies
    md = (md_path or path.with_suffix(".md")).read_text()
    assert items >= _list_items(md), (items, _list_items(md))
    assert "**" not in text, [line for line in text.splitlines() if "**" in line][:3]
    raw = [line for line in text.splitlines() if re.match(r"\s*(- |\|---|!\[)", line)]
    assert raw == [], raw[:3]
    assert fetched == []
    return len(images), len(tables), items


def test_example1_html_in_a_browser(browser, tmp_path):
    proc = mtjsim("paper", "example1", "--quick", "--duration", "1", "--interface", "virtual",
                  "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    n_img, n_tab, n_li = _check_page(browser, tmp_path / "example1.html")
    assert n_img >= 5 and n_tab >= 2 and n_li >= 1  # the claims' "why" lines are a list


def test_analysis_html_in_a_browser(browser, tmp_path):
    proc = mtjsim("analyze", "example1", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    n_img, n_tab, n_li = _check_page(browser, tmp_path / "analysis.html")
    assert n_img >= 4 and n_tab >= 2 and n_li == 2  # the two checks against the co-simulation


def test_example2_html_in_a_browser(browser, tmp_path):
    proc = mtjsim("paper", "example2", "--duration", "3", "--quick", "--interface", "inproc", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    n_img, n_tab, _ = _check_page(browser, tmp_path / "example2.html")
    assert n_img >= 3 and n_tab >= 1


def test_sweep_html_in_a_browser(browser, tmp_path):
    f = tmp_path / "s.toml"
    f.write_text("""
scenario = "example1"
set = ["engine=inproc", "timing.duration=3", "controller.law=mtj", "controller.k_mode=const"]
[[block]]
name = "k"
compare_analysis = true
heatmap = { x = "dt_kp_kd", y = "set.controller.k_const", values = ["growth_rate_per_s"], overlay = "k_ratio" }
[block.grid]
"controller.k_const" = [0.5, 0.9, 1.02]
"controller.kp" = [30, 300]
[[block]]
name = "plain"
[block.grid]
"controller.kd" = [60, 120]
""")
    out = tmp_path / "sweep"
    proc = mtjsim("sweep", str(f), "--out", str(out), "--serial")
    assert proc.returncode == 0, proc.stderr
    n_img, n_tab, _ = _check_page(browser, out / "report.html")
    assert n_img >= 1 and n_tab >= 1


def test_demo_html_in_a_browser(browser, tmp_path):
    proc = mtjsim("demo", "--duration", "1", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    _, n_tab, _ = _check_page(browser, tmp_path / "demo.html", figures=False)
    assert n_tab >= 1


def test_faults_html_in_a_browser(browser, tmp_path):
    proc = mtjsim("faults", "example1", "--quick", "--set", "timing.duration=4", "--out", str(tmp_path), timeout=1200)
    assert proc.returncode == 0, proc.stderr
    n_img, n_tab, _ = _check_page(browser, tmp_path / "faults.html")
    assert n_img >= 1 and n_tab >= 1
