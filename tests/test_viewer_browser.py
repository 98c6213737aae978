"""The .rrd seen, not assumed: the demo's recording served by ``rerun --serve-web`` and drawn by the Rerun web
viewer in headless Chromium (software GL), waited on over the DevTools protocol (the app's "Wasm loaded"
message, the canvas at full size, two equal screenshots in a row), then checked for the blueprint's views: the
map on the left and the time series on the right each draw the runs in their palette colours.

It runs wherever Chromium is installed (30-70 s: software GL on two cores, 67 s at load 7) and, like the
page tests, fails instead of skipping when ``.ci/run`` sets ``FIELDKIT_REQUIRE_BROWSER=1``;
``FIELDKIT_BROWSER_VIEWER=0`` leaves it out of a local run. It was opt-in while the viewer opened on its
automatic grid in 3 of 7 tries; since the blueprint is sent active it passed 14 of 14 (2026-12-20/21).
``scripts/readme_assets.py`` takes the same screenshot for the README."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import reportkit
from cdp import chromium_or_skip

from fieldkit.viz import write_rrd
from fieldkit.viz.palette import run_style

pytestmark = pytest.mark.skipif(os.environ.get("FIELDKIT_BROWSER_VIEWER") == "0",
                                reason="left out on request (FIELDKIT_BROWSER_VIEWER=0)")


def _pixels(img: np.ndarray, run: str, x0: int, x1: int) -> int:
    mask = np.all(np.abs(img - np.array(run_style(run).rgb)) < 30, axis=2)
    return int(mask[60:660, x0:x1].sum())


def test_rrd_in_the_rerun_web_viewer(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "scripts"))
    from PIL import Image
    from readme_assets import viewer_screenshot

    runs = {"logged": reportkit.sim(1, duration=30.0), "mpc-cbf": reportkit.sim(2, duration=30.0)}
    rrd = write_rrd(tmp_path / "runs.rrd", runs, command="pytest")
    chromium = chromium_or_skip()  # a skip saying why, or a failure under .ci/run
    shot = viewer_screenshot(rrd, tmp_path / "viewer.png", chromium, timeout_s=900.0)  # a hang guard only
    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    assert img.shape[:2] == (900, 1400)
    for run in runs:
        assert _pixels(img, run, 200, 740) > 10, f"{run} not on the map view"
        assert _pixels(img, run, 740, 1100) > 50, f"{run} not in the time-series views"
