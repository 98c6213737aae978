""".ci/run requires a browser: without a reachable Chromium it stops with one line, before lint and tests.

The script runs for real (bash), with a PATH whose ``apt-get``, ``sudo`` and
``make`` are stand-ins written here: the apt-get fails the way Debian's does
without the package (or installs a stand-in Chromium), and ``make`` leaves a
mark, so the tests see that nothing ran past the browser check. No browser is
started.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / ".ci" / "run"


def _tool(folder: Path, name: str, body: str) -> None:
    path = folder / name
    path.write_text("#!/bin/sh\n" + body + "\n")
    path.chmod(0o755)


def _run(tmp_path: Path, apt_get: str | None, chromium: Path, *args: str,
         make: str | None = None) -> subprocess.CompletedProcess[str]:
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir(exist_ok=True)
    _tool(bin_dir, "sudo", 'exec "$@"')
    _tool(bin_dir, "make", make or f'echo "make $*" >> {tmp_path / "make-ran"}')
    if apt_get is not None:
        _tool(bin_dir, "apt-get", apt_get)
    elif not (bin_dir / "dirname").exists():
        # no apt-get: a PATH with only the stand-ins and dirname (the script's first command)
        (bin_dir / "dirname").symlink_to(shutil.which("dirname") or "/usr/bin/dirname")
    path = f"{bin_dir}:/usr/bin:/bin" if apt_get is not None else str(bin_dir)
    env = {"PATH": path, "HOME": str(tmp_path), "FIELDKIT_CHROMIUM": str(chromium), "LC_ALL": "C"}
    bash = "/bin/bash" if os.path.exists("/bin/bash") else "/usr/bin/bash"
    return subprocess.run([bash, str(SCRIPT), *args], env=env, capture_output=True, text=True, timeout=300)


FAILING_APT = 'echo "E: Unable to locate package chromium" >&2; exit 100'


@pytest.mark.parametrize("args", [("--browser-only",), ()], ids=["browser-only", "full"])
def test_without_chromium_and_a_failing_install_ci_fails_with_one_line(tmp_path, args):
    res = _run(tmp_path, FAILING_APT, tmp_path / "nowhere" / "chromium", *args)
    assert res.returncode != 0
    assert res.stderr.splitlines() == [
        ".ci/run: the browser tests need Chromium and it could not be installed "
        "(apt-get install chromium failed: E: Unable to locate package chromium)"]
    assert not (tmp_path / "make-ran").exists()  # stopped before lint and the tests


def test_without_chromium_and_without_apt_get_ci_fails(tmp_path):
    res = _run(tmp_path, None, tmp_path / "nowhere" / "chromium")
    assert res.returncode != 0
    assert res.stderr.splitlines() == [".ci/run: the browser tests need Chromium and it could not be installed "
                                       "(apt-get is not available)"]
    assert not (tmp_path / "make-ran").exists()


def test_an_install_that_leaves_no_executable_is_a_failure(tmp_path):
    res = _run(tmp_path, "exit 0", tmp_path / "nowhere" / "chromium", "--browser-only")
    assert res.returncode != 0 and "succeeded but left no Chromium executable" in res.stderr


def test_an_installed_chromium_is_required_from_then_on(tmp_path):
    """apt-get puts Chromium in place: the run goes on, with the browser tests made mandatory for make."""
    chromium = tmp_path / "opt" / "chromium"
    install = f'[ "$1" = install ] || exit 0; mkdir -p {chromium.parent}; printf "#!/bin/sh\\n" > {chromium}; ' \
              f"chmod +x {chromium}"
    res = _run(tmp_path, install, chromium)
    assert res.returncode == 0, res.stderr
    assert f".ci/run: browser tests required, with {chromium}" in res.stdout
    assert (tmp_path / "make-ran").read_text().splitlines() == ["make lint", "make test"]
    # the mark the browser tests read: a child of the script sees both variables
    make = f'echo "$FIELDKIT_REQUIRE_BROWSER $FIELDKIT_CHROMIUM" > {tmp_path / "env"}'
    assert _run(tmp_path, install, chromium, make=make).returncode == 0
    assert (tmp_path / "env").read_text().split() == ["1", str(chromium)]
