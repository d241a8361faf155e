"""The reports' Markdown as HTML (mtjsim.engine.report.markdown_to_html, markdown-it-py): header cells,
lists, emphasis, code, figures with captions inlined as data URIs, and the table rows md_row writes."""

from __future__ import annotations

import base64
import re
from html.parser import HTMLParser

from mtjsim.engine.report import fmt_value, markdown_to_html, md_row

PNG = base64.b64decode("iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAYAAAAfFcSJAAAADUlEQVR42mNk+M9QDwADhgGAWjR9aw"
                       "AAAABJRU5ErkJggg==")  # 1×1 pixel


class Tree(HTMLParser):
    """The elements of a page in order (tag, attributes) and the text of each tag kind."""

    def __init__(self, page: str):
        super().__init__()
        self.tags: list[tuple[str, dict]] = []
        self.stack: list[str] = []
        self.text: dict[str, list[str]] = {}
        self.feed(page)

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))
        self.stack.append(tag)

    def handle_endtag(self, tag):
        while self.stack and self.stack.pop() != tag:
            pass

    def handle_data(self, data):
        for tag in set(self.stack):
            self.text.setdefault(tag, []).append(data)

    def count(self, tag: str) -> int:
        return sum(t == tag for t, _ in self.tags)

    def joined(self, tag: str) -> str:
        return "".join(self.text.get(tag, []))


REPORT = """# Sweep s

Some **bold** words and `code`; point 0:

    mtjsim run example1 --set 'controller.kp=[1, 2]'

| key | value |
|---|---|
{rows}

Why:

- first reason
- second, with **emphasis**

![Fig. 2 errors](fig.png)
Fig. 2: the task-space error of each law.

![plain.png](plain.png)
![gone.png](gone.png)
"""


def page(tmp_path, rows: list[list]) -> str:
    (tmp_path / "fig.png").write_bytes(PNG)
    (tmp_path / "plain.png").write_bytes(PNG)
    md = REPORT.format(rows="\n".join(md_row(r) for r in rows))
    return markdown_to_html(md, tmp_path, "mtjsim sweep s")


def test_tables_have_header_cells_and_escaped_pipes_stay_in_their_cell(tmp_path):
    html = page(tmp_path, [["error", "a | b\nsecond line"], ["rho", fmt_value(1.0025031)], ["<td>", "x"]])
    tree = Tree(html)
    assert tree.count("th") == 2 and tree.count("td") == 6  # 3 rows of 2: the | did not split a cell
    assert tree.joined("th") == "keyvalue"
    assert "a | b second line" in tree.joined("td") and "1.003" in tree.joined("td")
    assert "&lt;td&gt;" in html  # raw HTML in the Markdown is text, never markup


def test_lists_bold_and_code_are_markup_not_markers(tmp_path):
    tree = Tree(page(tmp_path, [["a", "b"]]))
    assert tree.count("li") == 2 and tree.count("ul") == 1
    assert tree.joined("strong") == "boldemphasis"
    assert "code" in tree.joined("code") and "mtjsim run example1" in tree.joined("pre")
    visible = tree.joined("body")
    assert "**" not in visible and not re.search(r"^\s*- ", visible, re.M)


def test_figures_are_inlined_with_their_captions_and_a_missing_one_is_said(tmp_path):
    html = page(tmp_path, [["a", "b"]])
    tree = Tree(html)
    images = [a for t, a in tree.tags if t == "img"]
    assert tree.count("figure") == 3 and len(images) == 3
    assert images[0]["src"] == "data:image/png;base64," + base64.b64encode(PNG).decode()
    assert images[0]["alt"] == "Fig. 2 errors" and images[1]["src"].startswith("data:image/png;base64,")
    captions = tree.text["figcaption"]
    assert "Fig. 2: the task-space error of each law." in "".join(captions)
    assert "plain.png" not in "".join(captions)  # an alt text that only repeats the file name is no caption
    assert "figure file missing: gone.png" in "".join(captions) and images[2]["src"] == "gone.png"
    assert "src=\"http" not in html and "<link" not in html and "<script" not in html  # self-contained


def test_a_figure_outside_the_report_folder_is_not_read(tmp_path):
    (tmp_path / "secret.png").write_bytes(PNG)
    out = tmp_path / "report"
    out.mkdir()
    html = markdown_to_html("![x](../secret.png)\n", out, "t")
    assert "base64" not in html and "figure file missing" in html


def test_the_page_has_a_title_and_a_stylesheet(tmp_path):
    html = page(tmp_path, [["a", "b"]])
    assert "<title>mtjsim sweep s</title>" in html and "<style>" in html and "th {" in html
    assert html.startswith("<!doctype html>")
