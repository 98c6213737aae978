"""Open a ``.rrd`` in the Rerun viewer when this machine can show one; otherwise say how to open it."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from fieldkit.errors import ConfigError

__all__ = ["ViewResult", "open_viewer", "rerun_executable", "web_command", "web_url", "serve_web",
           "WEB_PORT", "GRPC_PORT"]

#: Default ports of ``rerun --serve-web``: the web viewer over HTTP, the recording over gRPC.
WEB_PORT = 9090
GRPC_PORT = 9876


@dataclass(frozen=True)
class ViewResult:
    """Whether a viewer was started, and the line to tell the user."""

    spawned: bool
    message: str
    pid: int | None = None


def rerun_executable() -> str | None:
    """The ``rerun`` command installed with rerun-sdk (beside this Python first, then on PATH)."""
    beside = Path(sys.executable).with_name("rerun")
    if beside.is_file() and os.access(beside, os.X_OK):
        return str(beside)
    return shutil.which("rerun")


def _has_display() -> bool:
    """Whether a display server answers here: the X11 or Wayland socket the environment names accepts a connection.

    ``DISPLAY`` alone proves nothing (a stale ``:99`` from a closed session, an
    ssh session without forwarding): the viewer would start, fail, and the
    user would be told it opened.
    """
    if sys.platform in ("darwin", "win32"):
        return True
    return _wayland_answers(os.environ.get("WAYLAND_DISPLAY")) or _x11_answers(os.environ.get("DISPLAY"))


def _connects(family: int, address: str | tuple[str, int]) -> bool:
    import socket

    try:
        with socket.socket(family, socket.SOCK_STREAM) as sock:
            sock.settimeout(2.0)
            sock.connect(address)
        return True
    except (OSError, ValueError):
        return False


def _wayland_answers(name: str | None) -> bool:
    import socket

    if not name:
        return False
    path = Path(name) if name.startswith("/") else Path(os.environ.get("XDG_RUNTIME_DIR") or "/nonexistent") / name
    return _connects(socket.AF_UNIX, str(path))


def _x11_answers(display: str | None) -> bool:
    """``[host]:N[.S]``: the local socket ``/tmp/.X11-unix/XN`` (or its abstract twin), or TCP port 6000 + N."""
    import re
    import socket

    match = re.fullmatch(r"(?:unix)?(?P<host>[^:/]*)(?:/unix)?:(?P<n>\d+)(?:\.\d+)?", display or "")
    if not match:
        return False
    host, n = match["host"], int(match["n"])
    if host in ("", "unix", "localhost") and (_connects(socket.AF_UNIX, f"/tmp/.X11-unix/X{n}")
                                               or _connects(socket.AF_UNIX, f"\0/tmp/.X11-unix/X{n}")):
        return True
    return bool(host) and n < 64000 and _connects(socket.AF_INET, (host, 6000 + n))


def web_command(path: str | Path, web_port: int = WEB_PORT, grpc_port: int = GRPC_PORT,
                exe: str = "rerun") -> list[str]:
    """The command that serves ``path`` to a browser: ``rerun --serve-web`` (works without a display)."""
    return [exe, "--serve-web", "--web-viewer-port", str(web_port), "--port", str(grpc_port), str(path)]


def web_url(web_port: int = WEB_PORT, grpc_port: int = GRPC_PORT, host: str = "localhost") -> str:
    """The page to open once :func:`web_command` runs: the web viewer, pointed at the recording's gRPC proxy."""
    from urllib.parse import quote

    return f"http://{host}:{web_port}/?url=" + quote(f"rerun+http://{host}:{grpc_port}/proxy", safe="")


def _check_rrd(path: Path) -> None:
    if not path.is_file():
        raise ConfigError(f"{path} does not exist (fieldkit report and fieldkit demo write .rrd recordings)")
    from fieldkit.viz.rrdfile import looks_like_rrd

    if path.suffix != ".rrd" or not looks_like_rrd(path):
        raise ConfigError(f"{path} is not a Rerun recording (a .rrd file starts with the bytes RRF2; "
                          "fieldkit report --rrd and fieldkit demo write them)")


def serve_web(path: str | Path, web_port: int = WEB_PORT, grpc_port: int = GRPC_PORT,
              announce: Callable[[str], None] | None = None) -> int:
    """Serve ``path`` in the Rerun web viewer until interrupted (Ctrl-C); returns rerun's exit code.

    ``announce`` gets the line to show (the URL to open) before the server starts.

    Raises:
        ConfigError: ``path`` is not an existing ``.rrd`` file, or the viewer is not installed.
    """
    path = Path(path)
    _check_rrd(path)
    exe = rerun_executable()
    if exe is None:
        raise ConfigError("the Rerun viewer is not installed here (pip install rerun-sdk)")
    if announce is not None:
        announce(f"serving {path} in the Rerun web viewer: open {web_url(web_port, grpc_port)} "
                 "(Ctrl-C stops it)")
    return subprocess.run(web_command(path, web_port, grpc_port, exe), stdin=subprocess.DEVNULL,
                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL).returncode


def open_viewer(path: str | Path, spawn: bool = True) -> ViewResult:
    """Start ``rerun PATH`` detached when a display and the viewer exist, else explain how to open the file.

    Raises:
        ConfigError: ``path`` is not an existing ``.rrd`` file.
    """
    path = Path(path)
    _check_rrd(path)
    exe = rerun_executable()
    web = " ".join(web_command(path))
    how = (f"open it with `rerun {path}` on a machine with a display, or in the web viewer: `fieldkit view --web "
           f"{path}` (runs `{web}`, then open {web_url()}), or drag it into https://rerun.io/viewer (version 0.41)")
    if not spawn:
        return ViewResult(False, f"{path}: {how}")
    if exe is None:
        return ViewResult(False, f"the Rerun viewer is not installed here (pip install rerun-sdk); {how}")
    if not _has_display():
        return ViewResult(False, f"no display server answers here (DISPLAY / WAYLAND_DISPLAY), so no viewer was "
                                 f"started; {how}")
    proc = subprocess.Popen([exe, str(path)], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    return ViewResult(True, f"opened {path} in the Rerun viewer (pid {proc.pid})", proc.pid)
