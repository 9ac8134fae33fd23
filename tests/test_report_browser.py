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
        if screenshot is not None:
            page.screenshot(path=str(screenshot), full_page=True)
        browser.close()
    return {"problems": problems, "images": images, "sections": sections}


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
