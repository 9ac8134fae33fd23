"""The HTML report in a real browser: it loads, logs no error, and every picture decodes."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from conftest import synthetic_desks
from test_evaluation import write_bundle
from typer.testing import CliRunner

from pqsr.cli import app

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def need_browser():
    """Skip the calling test, before any work, without Playwright or Debian's Chromium."""
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
    if CHROMIUM is None:
        pytest.skip("Debian's chromium is not installed (CI installs it)")
    return sync_api


def open_in_chromium(page_path: Path, screenshot: Path | None = None) -> dict:
    """Load a page headless; return its console errors, images and section ids."""
    sync_api = need_browser()
    with sync_api.sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=CHROMIUM,
            args=[
                "--no-sandbox",
                "--disable-gpu",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--no-first-run",
            ],
        )
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        problems: list[str] = []
        page.on("console", lambda m: problems.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: problems.append(str(e)))
        page.goto(page_path.resolve().as_uri())
        page.wait_for_load_state("load")
        images = page.eval_on_selector_all(
            "img", "els => els.map(e => [e.alt, e.complete, e.naturalWidth, e.naturalHeight])"
        )
        sections = page.eval_on_selector_all("section", "els => els.map(e => e.id)")
        views = [_view_answers(page, name) for name in page.eval_on_selector_all(
            "canvas", "els => els.map(e => e.id)")]  # fmt: skip
        if screenshot is not None:
            page.screenshot(path=str(screenshot), full_page=True)
        browser.close()
    return {"problems": problems, "images": images, "sections": sections, "views": views}


NON_WHITE = """id => { const c = document.getElementById(id);
  const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data; let n = 0;
  for (let i = 0; i < d.length; i += 4) if (d[i] < 250 || d[i + 1] < 250 || d[i + 2] < 250) n++;
  return n; }"""


def _view_answers(page, name: str) -> tuple[str, int, str | None]:
    """A 3-D view's drawn pixels (not white) and the first tooltip the pointer raises when it
    sweeps the canvas after a drag has turned it."""
    canvas = page.locator(f"#{name}")
    canvas.scroll_into_view_if_needed()
    box = canvas.bounding_box()
    page.mouse.move(box["x"] + 300, box["y"] + 240)
    page.mouse.down()
    page.mouse.move(box["x"] + 360, box["y"] + 220)
    page.mouse.up()
    tip = page.locator(f"#{name}-tip")
    for x in range(20, int(box["width"]), 30):
        for y in range(20, int(box["height"]), 30):
            page.mouse.move(box["x"] + x, box["y"] + y)
            if tip.is_visible():
                return name, page.evaluate(NON_WHITE, name), tip.text_content()
    return name, page.evaluate(NON_WHITE, name), None


def test_evaluation_report_opens_in_a_browser(tmp_path):
    need_browser()
    bundle = write_bundle(tmp_path / "b.json", synthetic_desks(4, 1))
    report = tmp_path / "report"
    result = CliRunner().invoke(
        app, ["evaluate", str(bundle), "--model", "learned,paper", "--report", str(report)]
    )
    assert result.exit_code == 0, result.output
    seen = open_in_chromium(report / "report.html", tmp_path / "page.png")
    assert seen["problems"] == []
    sections = {"summary", "tables-learned", "tables-paper", "fields-paper", "scene", "changes"}
    assert sections <= set(seen["sections"])
    assert len(seen["images"]) >= 5
    for alt, complete, width, height in seen["images"]:
        assert complete and width > 100 and height > 100, alt  # every picture decoded
    assert seen["views"], "no scene in 3-D"
    for name, drawn, tooltip in seen["views"]:
        assert drawn > 1000, name  # the canvas is drawn, not blank
        assert tooltip and "perception" in tooltip and "with context" in tooltip, name


def test_detect_html_shows_the_cloud_in_3d(tmp_path):
    """``detect --html``: the cloud's segments in 3-D, drawn and answering the pointer."""
    need_browser()
    from cloudgen import desk_cloud

    from pqsr.io.clouds import write_pcd
    from pqsr.models.registry import make_model, save_model
    from pqsr.perception.front_ends import BoxObserver

    model = make_model("paper").fit([BoxObserver()(s) for s in synthetic_desks(3, 1)])
    save_model(model, tmp_path / "m.json")
    write_pcd(tmp_path / "c.pcd", desk_cloud(0)[0])
    page = tmp_path / "c.html"
    done = CliRunner().invoke(
        app,
        ["detect", str(tmp_path / "c.pcd"), "--model", str(tmp_path / "m.json"), "--json",
         str(tmp_path / "c.json"), "--html", str(page)],
    )  # fmt: skip
    assert done.exit_code == 0, done.output
    assert f"and {page}" in done.output
    seen = open_in_chromium(page)
    assert seen["problems"] == []
    [(_, drawn, tooltip)] = seen["views"]
    assert drawn > 1000 and tooltip and "(perception " in tooltip
