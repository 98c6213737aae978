"""The HTML report in a real browser (headless Chromium over the DevTools protocol): it loads from a file with
no console errors and no network, every figure is a decoded non-empty image, the numbers shown are the JSON's,
and a hostile recording runs no script. Screenshots are kept under the test's tmp dir."""

from __future__ import annotations

import json

import pytest
import reportkit
from cdp import chromium_or_skip, load_page, save

from fieldkit.report import render_report


@pytest.fixture(scope="module")
def chromium() -> str:
    """Chromium, or a skip saying why (a failure when FIELDKIT_REQUIRE_BROWSER=1, as .ci/run sets)."""
    return chromium_or_skip()


PROBES = {
    "images": "Array.from(document.images).map(i => [i.complete, i.naturalWidth, i.naturalHeight, i.dataset.figure])",
    "numbers": "Array.from(document.querySelectorAll('[data-key]')).map(e => [e.dataset.key, e.textContent])",
    "scripts": "document.scripts.length",
    "bad_images": "Array.from(document.images).filter(i => !i.src.startsWith('data:image/png')).length",
    "text": "document.body.innerText",
}


def _check(chromium, files, tmp_path, shot):
    page = load_page(chromium, files.html.resolve().as_uri(), PROBES)
    save(tmp_path / shot, page.screenshot)
    assert page.screenshot.startswith(b"\x89PNG")
    errors = [c for c in page.console if c.get("type") in ("error", "warning", "assert")]
    assert errors == [] and page.exceptions == [] and page.dialogs == []
    assert all(u.startswith(("file:", "data:")) for u in page.requests), page.requests
    images = page.values["images"]
    assert len(images) == len(files.figures) > 0
    assert all(done and w > 100 and h > 100 for done, w, h, _ in images)
    assert page.values["scripts"] == 0 and page.values["bad_images"] == 0
    numbers = json.loads(files.json.read_text())["numbers"]
    shown = page.values["numbers"]
    assert shown
    for key, text in shown:
        value = numbers[key]
        if value is None:
            assert text == "–"
        elif isinstance(value, bool):
            assert text == ("yes" if value else "no")
        else:
            digits = len(text.split(".")[1]) if "." in text else 0
            assert float(text) == pytest.approx(value, abs=0.51 * 10 ** -digits), key
    return page


def test_replay_report_in_chromium(chromium, tmp_path):
    folder, _ = reportkit.replay_folder(tmp_path)
    files = render_report(folder, tmp_path / "rep")
    page = _check(chromium, files, tmp_path, "replay.png")
    assert "closure error 0.0123 m" in page.values["text"]


def test_hostile_recording_in_chromium(chromium, tmp_path):
    files = render_report(reportkit.hostile_import(tmp_path), tmp_path / "rep")
    page = _check(chromium, files, tmp_path, "hostile.png")
    assert "<script>alert(1)</script>" in page.values["text"]        # shown as text ...
    assert "<img src=x onerror=alert(2)>" in page.values["text"]     # ... never run
