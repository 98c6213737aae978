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
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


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
    if path.suffix != ".rrd":
        raise ConfigError(f"{path} is not a Rerun recording (.rrd)")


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
        return ViewResult(False, f"no display for the Rerun viewer here; {how}")
    proc = subprocess.Popen([exe, str(path)], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    return ViewResult(True, f"opened {path} in the Rerun viewer (pid {proc.pid})", proc.pid)
