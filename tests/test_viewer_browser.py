"""The .rrd seen, not assumed: the demo's recording served by ``rerun --serve-web`` and drawn by the Rerun web
viewer in headless Chromium (software GL), waited on over the DevTools protocol (the app's "Wasm loaded"
message, the canvas at full size, two equal screenshots in a row), then checked for the blueprint's views: the
map on the left and the time series on the right each draw the runs in their palette colours.

Software GL draws the viewer in about two minutes on two busy cores, so the test runs only on request
(``FIELDKIT_BROWSER_VIEWER=1``) and where Chromium is installed; ``scripts/readme_assets.py`` takes the
same screenshot for the README."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import reportkit
from cdp import find_chromium

from fieldkit.viz import write_rrd
from fieldkit.viz.palette import run_style

CHROMIUM = find_chromium()
pytestmark = [
    pytest.mark.skipif(CHROMIUM is None, reason="no Chromium here (Debian: apt-get install chromium)"),
    pytest.mark.skipif(os.environ.get("FIELDKIT_BROWSER_VIEWER") != "1",
                       reason="the software-GL Rerun web viewer takes minutes: set FIELDKIT_BROWSER_VIEWER=1"),
]


def _pixels(img: np.ndarray, run: str, x0: int, x1: int) -> int:
    mask = np.all(np.abs(img - np.array(run_style(run).rgb)) < 30, axis=2)
    return int(mask[60:660, x0:x1].sum())


def test_rrd_in_the_rerun_web_viewer(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "scripts"))
    from PIL import Image
    from readme_assets import viewer_screenshot

    runs = {"logged": reportkit.sim(1, duration=30.0), "mpc-cbf": reportkit.sim(2, duration=30.0)}
    rrd = write_rrd(tmp_path / "runs.rrd", runs, command="pytest")
    assert CHROMIUM is not None
    shot = viewer_screenshot(rrd, tmp_path / "viewer.png", CHROMIUM)
    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    assert img.shape[:2] == (900, 1400)
    for run in runs:
        assert _pixels(img, run, 200, 740) > 10, f"{run} not on the map view"
        assert _pixels(img, run, 740, 1100) > 50, f"{run} not in the time-series views"
