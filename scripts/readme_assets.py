"""Refresh what the README shows from a finished demo: its numbers, its map and two screenshots.

    python scripts/readme_assets.py [reports/demo]

Copies ``<demo>/report/report.json`` to ``reports/demo_report.json`` (the numbers the README quotes; the
test ``tests/test_readme_numbers.py`` fails when the README and that file disagree) and the demo's map to
``reports/figures/demo_trajectory.png``; with Chromium installed, screenshots the first screen of the demo
page (1400 x 900) and the demo's ``.rrd`` in the Rerun web viewer (``rerun --serve-web``, software GL)
into ``reports/screenshots/``. The viewer is waited on over the DevTools protocol — the app's own "Wasm
loaded" message, the canvas at full size, then screenshots until two in a row are the same — not by a
fixed sleep. Prints what it wrote.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import cdp  # noqa: E402  (the DevTools-pipe helper of the browser tests)

REPORTS = ROOT / "reports"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def first_screen(html: Path, out: Path, exe: str) -> Path:
    page = cdp.load_page(exe, html.resolve().as_uri(), {}, viewport=(1400, 900))
    return cdp.save(out, page.screenshot)


def viewer_screenshot(rrd: Path, out: Path, exe: str, timeout_s: float = 240.0) -> Path:
    """The ``.rrd`` served by ``rerun --serve-web`` and drawn by the web viewer in headless Chromium."""
    rerun = Path(sys.executable).with_name("rerun")
    web, grpc = _free_port(), _free_port()
    server = subprocess.Popen([str(rerun), "--serve-web", "--web-viewer-port", str(web), "--port", str(grpc),
                               str(rrd)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True, env={**os.environ, "CI": "1"})
    profile = tempfile.mkdtemp(prefix="fieldkit-viewer-")
    flags = tuple(f for f in cdp.FLAGS if f != "--disable-gpu") + (
        "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist")
    saved, cdp.FLAGS = cdp.FLAGS, flags
    pipe = None
    try:
        deadline = time.monotonic() + timeout_s

        def left() -> float:  # every wait below is bounded by the one deadline: a hang guard, not a speed limit
            return max(deadline - time.monotonic(), 1.0)

        while True:
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=2).read()
                break
            except OSError:
                if time.monotonic() > deadline or server.poll() is not None:
                    raise RuntimeError("rerun --serve-web did not come up") from None
                time.sleep(0.2)
        pipe = cdp._Pipe(exe, profile)
        target = pipe.send("Target.createTarget", {"url": "about:blank"}, timeout=left())["targetId"]
        session = pipe.send("Target.attachToTarget", {"targetId": target, "flatten": True},
                            timeout=left())["sessionId"]
        for domain in ("Page", "Runtime"):
            pipe.send(f"{domain}.enable", session=session, timeout=left())
        pipe.send("Emulation.setDeviceMetricsOverride", {"width": 1400, "height": 900, "deviceScaleFactor": 1,
                                                         "mobile": False}, session=session, timeout=left())
        url = (f"http://127.0.0.1:{web}/?url=" + urllib.request.quote(f"rerun+http://127.0.0.1:{grpc}/proxy",
                                                                      safe=""))
        pipe.send("Page.navigate", {"url": url}, session=session, timeout=left())
        pipe.wait_event("Page.loadEventFired", timeout=left())
        while not any(e.get("method") == "Runtime.consoleAPICalled" and "Wasm loaded" in json.dumps(e)
                      for e in pipe.events):
            pipe.send("Runtime.evaluate", {"expression": "1"}, session=session, timeout=left())  # drains events
            if time.monotonic() > deadline:
                raise RuntimeError("the web viewer never said it loaded")
        last = b""
        while True:
            size = pipe.send("Runtime.evaluate", {"expression": "(() => { const c = document.querySelector("
                                                                "'canvas'); return c ? c.width : 0; })()",
                                                  "returnByValue": True}, session=session, timeout=left())
            if size.get("result", {}).get("value") == 1400:
                shot = base64.b64decode(pipe.send("Page.captureScreenshot", {"format": "png"}, session=session,
                                                  timeout=left())["data"])
                if shot == last:
                    return cdp.save(out, shot)
                last = shot
            if time.monotonic() > deadline:
                if last:
                    return cdp.save(out, last)
                raise RuntimeError("the web viewer never drew its canvas")
    finally:
        cdp.FLAGS = saved
        if pipe is not None:
            pipe.close()
        shutil.rmtree(profile, ignore_errors=True)
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=20)


def main(argv: list[str]) -> int:
    demo = Path(argv[0]) if argv else REPORTS / "demo"
    report = demo / "report"
    if not (report / "report.json").is_file():
        print(f"no demo report in {report}: run `make demo` first", file=sys.stderr)
        return 2
    (REPORTS / "figures").mkdir(exist_ok=True)
    wrote = [shutil.copyfile(report / "report.json", REPORTS / "demo_report.json"),
             shutil.copyfile(report / "figures" / "replay_trajectory.png", REPORTS / "figures" / "demo_trajectory.png")]
    exe = cdp.find_chromium()
    if exe is None:
        print("no Chromium here: screenshots left as they were (Debian: apt-get install chromium)", file=sys.stderr)
    else:
        shots = REPORTS / "screenshots"
        wrote.append(first_screen(report / "report.html", shots / "demo_first_screen.png", exe))
        wrote.append(viewer_screenshot(demo / "demo.rrd", shots / "rerun_viewer.png", exe))
    for p in wrote:
        print(f"wrote {Path(p).relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
