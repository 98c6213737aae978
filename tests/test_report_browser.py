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
    assert "Closure error 0.0123 m" in page.values["text"]


def test_hostile_recording_in_chromium(chromium, tmp_path):
    files = render_report(reportkit.hostile_import(tmp_path), tmp_path / "rep")
    page = _check(chromium, files, tmp_path, "hostile.png")
    assert "<script>alert(1)</script>" in page.values["text"]        # shown as text ...
    assert "<img src=x onerror=alert(2)>" in page.values["text"]     # ... never run


FIRST_SCREEN = (1400, 900)


def _first_screen_probe(keys: list[str], words: list[str]) -> str:
    """JavaScript: the bottom edge [px] of each number (by key) and of the first occurrence of each word."""
    return f"""(() => {{
      const out = {{keys: {{}}, words: {{}}, vh: window.innerHeight, vw: window.innerWidth,
                   scrollW: document.documentElement.scrollWidth}};
      for (const k of {json.dumps(keys)}) {{
        const e = document.querySelector(`[data-key="${{k}}"]`);
        out.keys[k] = e ? e.getBoundingClientRect().bottom : null;
      }}
      for (const word of {json.dumps(words)}) {{
        const w = document.createTreeWalker(document.body, NodeFilter.SHOW_TEXT);
        let n; out.words[word] = null;
        while ((n = w.nextNode())) {{
          const i = n.textContent.indexOf(word);
          if (i >= 0) {{ const r = document.createRange(); r.setStart(n, i); r.setEnd(n, i + word.length);
                        out.words[word] = r.getBoundingClientRect().bottom; break; }}
        }}
      }}
      return out; }})()"""


def _assert_first_screen(chromium, html, keys, words, shot):
    page = load_page(chromium, html.resolve().as_uri(), {"pos": _first_screen_probe(keys, words)},
                     viewport=FIRST_SCREEN)
    save(shot, page.screenshot)
    pos = page.values["pos"]
    assert (pos["vw"], pos["vh"]) == FIRST_SCREEN and pos["scrollW"] <= FIRST_SCREEN[0]  # no sideways scroll
    for what, bottom in [*pos["keys"].items(), *pos["words"].items()]:
        assert bottom is not None, f"{what} is not on the page"
        assert 0 < bottom <= FIRST_SCREEN[1], f"{what} is below the first screen (at {bottom:.0f} px)"
    return page


def test_demo_first_screen_holds_answer_band_verdict_and_closure_error(chromium, tmp_path):
    folder, result = reportkit.demo_folder(tmp_path)
    files = render_report(folder, tmp_path / "rep")
    keys = ["replay.differences.mpc-cbf.mae_pct", "replay.differences.mpc-cbf.band95.mae_pct.lo",
            "replay.differences.mpc-cbf.band95.mae_pct.hi", "replay.closure_error_m"]
    page = _assert_first_screen(chromium, files.html, keys, ["Question:", "Answer: mpc-cbf vs closure replay", "resolved",
                                                   "What limits trust:", "MAE vs log [%]"],
                                tmp_path / "first_screen.png")
    text = page.values.get("pos")
    assert text is not None
    html = files.html.read_text()
    assert html.index("Answer") < html.index("Trajectories") < html.index("Data audit") < html.index("Provenance")
    assert "closure error 1.2 cm is within the 5 cm limit" in html            # the trust block's reason


def test_answer_without_verdicts_still_first_and_flags_a_difference_below_the_closure_error(chromium, tmp_path):
    folder, result = reportkit.demo_folder(tmp_path, verdicts=False)
    files = render_report(folder, tmp_path / "rep")
    _assert_first_screen(chromium, files.html, ["replay.differences.mpc-cbf.mae_pct", "replay.closure_error_m",
                                      "replay.differences.mpc-cbf.band95.mae_pct.lo"],
                         ["Answer: mpc-cbf vs closure replay", "smaller than the closure error"],
                         tmp_path / "first_screen.png")
