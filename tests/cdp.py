"""Drive headless Chromium over the DevTools protocol on a pipe (``--remote-debugging-pipe``), stdlib only.

Chromium reads NUL-terminated JSON commands on fd 3 and writes responses and
events on fd 4. :func:`load_page` opens a file URL, waits for the load event
and returns what a test needs: console messages, uncaught exceptions,
dialogs, values of JavaScript expressions and a PNG screenshot.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

CHROMIUM_CANDIDATES = ("/usr/bin/chromium", "/usr/bin/chromium-browser", "chromium", "chromium-browser",
                       "google-chrome")
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-extensions",
         "--remote-debugging-pipe")


#: Set to 1 (``.ci/run`` does) to make a missing Chromium fail the browser tests instead of skipping them.
REQUIRE_ENV = "FIELDKIT_REQUIRE_BROWSER"
#: How long one DevTools call or event may take [s]: a hang guard, never a speed limit (a 2-core CI machine
#: under other load answered a Runtime.evaluate of the Rerun web viewer after more than 120 s).
HANG_S = 600.0
NO_CHROMIUM = "no Chromium here (Debian: apt-get install chromium; .ci/run installs it)"


#: A Chromium to use instead of the candidates (set but empty, or not executable: none at all).
CHROMIUM_ENV = "FIELDKIT_CHROMIUM"


def find_chromium() -> str | None:
    chosen = os.environ.get(CHROMIUM_ENV)
    for c in CHROMIUM_CANDIDATES if chosen is None else (chosen,) if chosen else ():
        path = c if os.path.isabs(c) else shutil.which(c)
        if path and os.path.isfile(path) and os.access(path, os.X_OK):
            return path
    return None


def chromium_or_skip() -> str:
    """The Chromium executable; without one the calling test skips, saying why, or fails under ``REQUIRE_ENV=1``."""
    import pytest

    path = find_chromium()
    if path is not None:
        return path
    if os.environ.get(REQUIRE_ENV, "") not in ("", "0"):
        pytest.fail(f"{NO_CHROMIUM}, and {REQUIRE_ENV}={os.environ[REQUIRE_ENV]} requires the browser tests",
                    pytrace=False)
    pytest.skip(f"{NO_CHROMIUM}; set {REQUIRE_ENV}=1 to make this a failure")


@dataclass
class PageResult:
    console: list[dict[str, Any]] = field(default_factory=list)
    exceptions: list[dict[str, Any]] = field(default_factory=list)
    dialogs: list[dict[str, Any]] = field(default_factory=list)
    requests: list[str] = field(default_factory=list)
    values: dict[str, Any] = field(default_factory=dict)
    screenshot: bytes = b""


class _Pipe:
    def __init__(self, exe: str, profile: str) -> None:
        to_r, to_w = os.pipe()      # we write commands -> chromium's fd 3
        from_r, from_w = os.pipe()  # chromium writes on fd 4 -> we read
        def setup() -> None:  # in the child: the pipe ends on fds 3 and 4, whatever numbers they had
            import fcntl

            a, b = fcntl.fcntl(to_r, fcntl.F_DUPFD, 10), fcntl.fcntl(from_w, fcntl.F_DUPFD, 10)
            os.dup2(a, 3)
            os.dup2(b, 4)

        self.proc = subprocess.Popen([exe, *FLAGS, f"--user-data-dir={profile}", "--window-size=1200,1600",
                                      "about:blank"], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL, preexec_fn=setup, pass_fds=(3, 4, to_r, from_w))
        os.close(to_r)
        os.close(from_w)
        self.w, self.r = to_w, from_r
        self.buf = b""
        self.next_id = 0
        self.events: list[dict[str, Any]] = []

    def send(self, method: str, params: dict[str, Any] | None = None, session: str | None = None,
             timeout: float = HANG_S) -> dict[str, Any]:
        self.next_id += 1
        msg: dict[str, Any] = {"id": self.next_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self.w, json.dumps(msg).encode() + b"\0")
        want = self.next_id
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self._read(deadline)
            if m.get("id") == want:
                if "error" in m:
                    raise RuntimeError(f"{method}: {m['error']}")
                return m.get("result", {})
            self.events.append(m)
        raise TimeoutError(method)

    def wait_event(self, method: str, timeout: float = HANG_S) -> dict[str, Any]:
        for e in self.events:
            if e.get("method") == method:
                return e
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self._read(deadline)
            self.events.append(m)
            if m.get("method") == method:
                return m
        raise TimeoutError(method)

    def _read(self, deadline: float) -> dict[str, Any]:
        import select

        while b"\0" not in self.buf:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self.r], [], [], left)[0]:
                raise TimeoutError("no answer from chromium")
            chunk = os.read(self.r, 1 << 20)
            if not chunk:
                raise RuntimeError("chromium closed the DevTools pipe")
            self.buf += chunk
        line, self.buf = self.buf.split(b"\0", 1)
        return json.loads(line)

    def close(self) -> None:
        try:
            self.send("Browser.close", timeout=5.0)
        except (RuntimeError, TimeoutError, OSError):
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        for fd in (self.w, self.r):
            try:
                os.close(fd)
            except OSError:
                pass


def load_page(exe: str, url: str, expressions: dict[str, str], settle_s: float = 0.5,
              viewport: tuple[int, int] | None = None) -> PageResult:
    """Open ``url`` in a fresh headless Chromium profile; evaluate ``expressions`` after the load event.

    With ``viewport`` (width, height in CSS px) the page is laid out in a window of that size and the
    screenshot is that first screen only; otherwise it is the whole page.
    """
    profile = tempfile.mkdtemp(prefix="fieldkit-chromium-")
    pipe = _Pipe(exe, profile)
    out = PageResult()
    try:
        target = pipe.send("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = pipe.send("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        for domain in ("Page", "Runtime", "Log", "Network"):
            pipe.send(f"{domain}.enable", session=session)
        if viewport is not None:
            pipe.send("Emulation.setDeviceMetricsOverride", {"width": viewport[0], "height": viewport[1],
                                                             "deviceScaleFactor": 1, "mobile": False},
                      session=session)
        pipe.send("Page.navigate", {"url": url}, session=session)
        pipe.wait_event("Page.loadEventFired")
        time.sleep(settle_s)
        for name, expr in expressions.items():
            r = pipe.send("Runtime.evaluate", {"expression": expr, "returnByValue": True}, session=session)
            out.values[name] = r.get("result", {}).get("value")
        shot = pipe.send("Page.captureScreenshot", {"format": "png", "captureBeyondViewport": viewport is None},
                         session=session)
        out.screenshot = base64.b64decode(shot["data"])
        for e in pipe.events:
            m, p = e.get("method"), e.get("params", {})
            if m == "Runtime.consoleAPICalled":
                out.console.append({"type": p.get("type"), "args": [a.get("value") for a in p.get("args", [])]})
            elif m == "Log.entryAdded":
                entry = p.get("entry", {})
                out.console.append({"type": entry.get("level"), "args": [entry.get("text")], "url": entry.get("url")})
            elif m == "Runtime.exceptionThrown":
                out.exceptions.append(p.get("exceptionDetails", {}))
            elif m == "Page.javascriptDialogOpening":
                out.dialogs.append(p)
            elif m == "Network.requestWillBeSent":
                out.requests.append(p.get("request", {}).get("url", ""))
    finally:
        pipe.close()
        shutil.rmtree(profile, ignore_errors=True)
    return out


def save(path: Path, data: bytes) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return path
