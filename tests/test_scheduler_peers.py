"""``--scheduler`` at things that are not a Dask scheduler, and Ctrl-C with local workers (issue 16, classes 4, 6, 7).

Fake peers on 127.0.0.1, each a thread of this test: a listener that accepts
and says nothing, one that announces a 2 GB first frame, an HTTP server, one
that sends junk. Each must give one ``ExecutorError`` line, bounded by the
connect timeout (no hang, no memory for the announced frame, no Dask
traceback). A real scheduler (LocalCluster) still connects. Ctrl-C sent to
the process group of ``sweep --workers 2``, as a terminal does, ends the
sweep with exit 130 and one line: no KeyboardInterrupt traceback per worker.
"""

from __future__ import annotations

import os
import signal
import socket
import struct
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from fieldkit.study.executor import DaskExecutor, ExecutorError

ROOT = Path(__file__).resolve().parents[1]


@contextmanager
def _serve(behave: Callable[[socket.socket], None]) -> Iterator[str]:
    server = socket.create_server(("127.0.0.1", 0))
    server.settimeout(30)
    stop = threading.Event()
    held: list[socket.socket] = []

    def loop() -> None:
        while not stop.is_set():
            try:
                conn, _ = server.accept()
            except OSError:
                return
            held.append(conn)
            try:
                behave(conn)
            except OSError:
                pass

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{server.getsockname()[1]}"
    finally:
        stop.set()
        try:
            server.shutdown(socket.SHUT_RDWR)  # wakes the accept() of the thread at once (Linux)
        except OSError:
            pass
        server.close()
        for conn in held:
            conn.close()
        thread.join(timeout=10)


def _silent(conn: socket.socket) -> None:
    pass  # accepts, holds the connection open, never writes


def _huge_frame(conn: socket.socket) -> None:
    conn.sendall(struct.pack("<Q", 2 * 1024**3))


def _http(conn: socket.socket) -> None:
    conn.settimeout(10)
    try:
        if conn.recv(1024):  # an HTTP server answers only a request; anything it cannot parse gets a 400
            conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")
    except OSError:
        pass


def _junk(conn: socket.socket) -> None:
    payload = b"\x93" + b"not a dask handshake" * 2  # a frame of the announced size that is not msgpack frames
    conn.sendall(struct.pack("<Q", len(payload)) + payload)


def _closes(conn: socket.socket) -> None:
    conn.close()


@pytest.mark.parametrize("behave, message", [
    (_silent, "accepted the connection but sent no Dask greeting within 1 s"),
    (_http, "accepted the connection but sent no Dask greeting within 1 s"),
    (_huge_frame, "its first message announces 2147483648 bytes"),
    (_junk, "its greeting is not Dask's handshake"),
    (_closes, "closed the connection before greeting like a Dask scheduler"),
], ids=["silent", "http", "2GB-frame", "junk", "closes"])
def test_a_peer_that_is_not_a_scheduler_is_one_error(behave: Callable[[socket.socket], None], message: str,
                                                     caplog: pytest.LogCaptureFixture) -> None:
    with _serve(behave) as address:
        with pytest.raises(ExecutorError, match=message):
            DaskExecutor(address, connect_timeout_s=1.0)
    assert "Traceback" not in caplog.text


def test_cli_scheduler_at_a_silent_listener_is_exit_2_with_one_line(tmp_path: Path) -> None:
    with _serve(_silent) as address:
        res = subprocess.run([sys.executable, "-m", "fieldkit", "sweep", "--scheduler", address, "--scales", "1",
                              "--controllers", "mpc", "--duration", "1", "--out", str(tmp_path / "sw")],
                             capture_output=True, text=True, cwd=ROOT, timeout=600)
        lines = res.stderr.strip().splitlines()
        assert res.returncode == 2 and len(lines) == 1, res.stderr
        assert "sent no Dask greeting within 5 s" in lines[0] and "Traceback" not in res.stderr


def test_cli_scheduler_at_an_http_port_is_exit_2(tmp_path: Path) -> None:
    with _serve(_junk) as address:
        res = subprocess.run([sys.executable, "-m", "fieldkit", "sweep", "--scheduler", address, "--scales", "1",
                              "--controllers", "mpc", "--duration", "1", "--out", str(tmp_path / "sw")],
                             capture_output=True, text=True, cwd=ROOT, timeout=600)
        assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
        assert "is not a Dask scheduler" in res.stderr and "Traceback" not in res.stderr


def test_a_real_scheduler_still_connects() -> None:
    with DaskExecutor("local", workers=1) as cluster:
        with DaskExecutor(cluster._cluster.scheduler_address, connect_timeout_s=10.0) as ex:
            assert ex.workers == 1
            assert dict(ex.map_unordered(abs, [-1, -2])) == {0: 1, 1: 2}


def test_ctrl_c_during_a_pool_sweep_prints_no_worker_traceback(tmp_path: Path) -> None:
    """SIGINT to the whole process group, as a terminal's Ctrl-C, while one worker is idle.

    Three tasks on two workers: once two task files are stored, the third runs on
    one worker and the other waits in the pool's queue, where an unprotected
    worker prints ``KeyboardInterrupt`` with its traceback. The stored files are
    the handshake (no sleep decides anything).
    """
    out = tmp_path / "sw"
    proc = subprocess.Popen([sys.executable, "-m", "fieldkit", "sweep", "--scales", "1,1.5,2", "--controllers",
                             "mpc", "--duration", "10", "--workers", "2", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            start_new_session=True)

    def stored() -> int:
        tasks = out / "tasks"
        return len([p for p in tasks.iterdir() if p.suffix == ".parquet" and not p.name.startswith(".")]) \
            if tasks.is_dir() else 0

    try:
        while proc.poll() is None and stored() < 2:
            threading.Event().wait(0.01)
        assert proc.poll() is None, "the sweep finished before the interrupt"
        os.killpg(proc.pid, signal.SIGINT)  # the parent and both workers, as a terminal does
        _, err = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert err.strip().splitlines() == ["fieldkit: interrupted by SIGINT; finished results are kept, unfinished "
                                        "ones were removed"], err
