"""The live viewer: its server listens on loopback only, and SIGTERM leaves nothing running."""

from __future__ import annotations

import base64
import contextlib
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
import urllib.request

import meshcat.geometry as g
import numpy as np
import psutil
import pytest
import zmq

from constrained_control.viz.live import LiveView
from constrained_control.viz.server import LOOPBACK, LoopbackServer

from conftest import ROBOTS


def _listening(pids: list[int]) -> list[tuple[str, int]]:
    out = []
    for c in psutil.net_connections(kind="inet"):
        if c.status == psutil.CONN_LISTEN and c.pid in pids:
            out.append((c.laddr.ip, c.laddr.port))
    return out


def test_server_listens_on_loopback_only_and_stops():
    with LoopbackServer() as server:
        pid = server.process.pid
        sockets = _listening([pid])
        assert sockets, "the server listens on nothing"
        assert {ip for ip, _ in sockets} == {"127.0.0.1"}, sockets
        assert server.port in {port for _, port in sockets}
        page = urllib.request.urlopen(server.web_url, timeout=10).read()
        assert b"meshcat" in page.lower()
        # the toolkit's page: meshcat's viewer with the overlay (legend, playback bar)
        assert b"cc_overlay_install(viewer)" in page and b'src="main.min.js"' in page
        script = urllib.request.urlopen(server.web_url + "main.min.js", timeout=10).read()
        assert b"MeshCat" in script
    assert not psutil.pid_exists(pid) or psutil.Process(pid).status() == psutil.STATUS_ZOMBIE


def test_live_run_survives_sigterm_cleanly(tmp_path):
    spec = str(ROBOTS / "two_link" / "paper_constant_layer.toml")
    # Compile (or load) the loop first, so that the signal lands in the run, not in its
    # compilation (a signal before the first tick writes nothing, by design).
    warm = [sys.executable, "-m", "constrained_control.cli", "simulate", spec, "--quiet"]
    warm += ["--duration", "0.01", "--out", str(tmp_path / "warm")]
    subprocess.run(warm, capture_output=True, check=True, timeout=900)
    out = tmp_path / "live"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "constrained_control.cli",
            "simulate",
            spec,
            "--live",
            "--speed",
            "1",
            "--duration",
            "30",
            "--out",
            str(out),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        url = ""
        deadline = time.monotonic() + 60
        while not url and time.monotonic() < deadline:
            line = proc.stderr.readline()
            if line.startswith("live viewer:"):
                url = line.split(":", 1)[1].strip()
        assert url.startswith("http://127.0.0.1:"), url
        children = psutil.Process(proc.pid).children(recursive=True)
        assert children, "no meshcat server child"
        pids = [proc.pid] + [c.pid for c in children]
        sockets = _listening(pids)
        assert sockets and {ip for ip, _ in sockets} == {"127.0.0.1"}, sockets
        time.sleep(2.0)  # let the run go a little, in real time
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(timeout=60)
        stderr = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert code == 130, stderr
    assert "Traceback" not in stderr
    gone = psutil.wait_procs(
        [psutil.Process(p) for p in pids[1:] if psutil.pid_exists(p)], timeout=10
    )
    assert not gone[1], f"left running: {gone[1]}"
    # what was computed is written
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "interrupted"
    assert 0.5 < metrics["sim_time_s"] < 29.0
    assert (out / "log.npz").is_file() and (out / "replay.html").is_file()


# ------------------------------------------------ many clients, foreign hosts, a dead parent


def _http(port: int, request: str, read_for: float = 0.5) -> bytes:
    """Send a raw HTTP request to the server; return what it answers within ``read_for`` s
    of the headers (the scene's websocket frames follow a 101 at once)."""
    with socket.create_connection((LOOPBACK, port), timeout=10) as s:
        s.sendall(request.encode())
        data = b""
        while b"\r\n\r\n" not in data:
            chunk = s.recv(65536)
            if not chunk:
                return data
            data += chunk
        if read_for <= 0:
            return data
        s.settimeout(read_for)
        try:
            while chunk := s.recv(65536):
                data += chunk
        except TimeoutError:
            pass
        return data


def _websocket(port: int, host: str, origin: str | None = None, read_for: float = 0.5) -> bytes:
    key = base64.b64encode(os.urandom(16)).decode()
    lines = [
        "GET / HTTP/1.1",
        f"Host: {host}",
        "Upgrade: websocket",
        "Connection: Upgrade",
        f"Sec-WebSocket-Key: {key}",
        "Sec-WebSocket-Version: 13",
    ]
    if origin is not None:
        lines.append(f"Origin: {origin}")
    return _http(port, "\r\n".join(lines) + "\r\n\r\n", read_for)


def _status(response: bytes) -> int:
    return int(response.split(b" ", 2)[1])


MARK = "scene_marker_4711"  # a path drawn in the scene: it appears in the scene's frames


@pytest.fixture
def drawn_server():
    with LoopbackServer() as server:
        vis = server.visualizer()
        vis[MARK].set_object(g.Box([0.1, 0.1, 0.1]))
        yield server, vis


def test_many_websocket_connections_do_not_freeze_the_server(drawn_server) -> None:
    """meshcat prints two lines per connection; a stderr pipe nobody read blocked the server
    after about 400 (64 KiB). 500 connections later it must still answer, within the
    visualizer's socket timeout."""
    server, vis = drawn_server
    host = f"{LOOPBACK}:{server.port}"
    for _ in range(500):
        assert _status(_websocket(server.port, host, read_for=0.0)) == 101
    vis["after"].set_object(g.Box([0.2, 0.2, 0.2]))  # raises zmq.Again if the server hangs
    answer = _websocket(server.port, host)
    assert _status(answer) == 101 and MARK.encode() in answer and b"after" in answer


@pytest.mark.parametrize(
    ("host", "origin", "allowed"),
    [
        ("{ip}:{port}", None, True),
        ("localhost:{port}", "http://localhost:{port}", True),
        ("{ip}:{port}", "http://{ip}:{port}", True),
        ("evil.example:{port}", "http://evil.example:{port}", False),  # DNS rebinding
        ("evil.example:{port}", None, False),
        ("{ip}:{port}", "http://evil.example:{port}", False),
        ("{ip}:1", "http://{ip}:1", False),
    ],
)
def test_foreign_host_or_origin_gets_403_and_no_scene(drawn_server, host, origin, allowed) -> None:
    server, _ = drawn_server
    fill = {"ip": LOOPBACK, "port": server.port}
    host = host.format(**fill)
    origin = origin.format(**fill) if origin else None
    answer = _websocket(server.port, host, origin)
    page = _http(server.port, f"GET /static/ HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n")
    if allowed:
        assert _status(answer) == 101 and MARK.encode() in answer
        assert _status(page) == 200 and b"meshcat" in page.lower()
    else:
        assert _status(answer) == 403 and MARK.encode() not in answer
        if origin is None or "evil" in host:  # the page itself checks the Host only
            assert _status(page) == 403 and b"meshcat" not in page.lower()


def test_server_ends_when_its_parent_is_a_zombie() -> None:
    """A parent killed but not reaped still answers os.kill(pid, 0); the server must end."""
    code = (
        "import time\n"
        "from constrained_control.viz.server import LoopbackServer\n"
        "s = LoopbackServer()\n"
        "print(s.process.pid, flush=True)\n"
        "time.sleep(600)\n"
    )
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        server_pid = int(parent.stdout.readline())
        server = psutil.Process(server_pid)
        assert server.status() != psutil.STATUS_ZOMBIE
        parent.send_signal(signal.SIGKILL)
        deadline = time.monotonic() + 10
        while psutil.Process(parent.pid).status() != psutil.STATUS_ZOMBIE:
            assert time.monotonic() < deadline
            time.sleep(0.01)
        os.kill(parent.pid, 0)  # a zombie: still "exists"
        while psutil.pid_exists(server_pid) and server.status() != psutil.STATUS_ZOMBIE:
            assert time.monotonic() < deadline, "the server outlived its dead parent"
            time.sleep(0.05)
    finally:
        parent.kill()
        parent.wait()
        with contextlib.suppress(psutil.NoSuchProcess, UnboundLocalError):
            server.kill()


def test_visualizer_of_a_dead_server_times_out_instead_of_hanging() -> None:
    server = LoopbackServer()
    try:
        vis = server.visualizer(timeout=1.0)
        vis["box"].set_object(g.Box([0.1, 0.1, 0.1]))
        server.process.kill()
        server.process.wait()
        outcome: list[BaseException] = []

        def draw() -> None:
            try:
                vis["box2"].set_object(g.Box([0.1, 0.1, 0.1]))
            except BaseException as exc:
                outcome.append(exc)

        worker = threading.Thread(target=draw, daemon=True)
        worker.start()
        worker.join(timeout=20)
        assert not worker.is_alive(), "a call to a dead server hung"
        assert outcome and isinstance(outcome[0], zmq.Again), outcome
    finally:
        server.close()


def test_live_view_stops_drawing_when_the_viewer_does_not_answer() -> None:
    class StuckScene:
        shown = 0

        def show(self, vis, q, lam, lam_d) -> None:
            self.shown += 1
            raise zmq.Again("Resource temporarily unavailable")

        def extend_trace(self, vis, q) -> None:
            raise AssertionError("not reached")

    scene = StuckScene()
    view = LiveView(scene, vis=None, speed=1.0)
    zero = np.zeros(2)
    view(0.25, zero, zero[:1], zero[:1])
    assert view.failure is not None and "at t = 0.250 s" in view.failure
    assert "the run went on" in view.failure
    view(0.5, zero, zero[:1], zero[:1])  # no more drawing (nor pacing) after a failure
    assert scene.shown == 1 and view.frames == 0


@pytest.mark.parametrize("close", ["fin", "rst"])
def test_clients_gone_without_a_close_frame_do_not_stall_the_server(drawn_server, close) -> None:
    """A browser that vanishes without a websocket close frame made meshcat's server raise in
    its write to it, leave the command unanswered, and the live view stop drawing for the rest
    of the run (zmq.Again). Every command is answered; the clients still there get them."""
    server, _ = drawn_server
    vis = server.visualizer(timeout=3.0)
    host = f"{LOOPBACK}:{server.port}"
    gone = []
    for _ in range(3):
        s = socket.create_connection((LOOPBACK, server.port), timeout=10)
        key = base64.b64encode(os.urandom(16)).decode()
        s.sendall(
            (
                f"GET / HTTP/1.1\r\nHost: {host}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n"
            ).encode()
        )
        assert _status(s.recv(4096)) == 101
        gone.append(s)
    for s in gone:
        if close == "rst":
            s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        s.close()
    for k in range(50):
        vis[f"after_{k}"].set_object(g.Box([0.1, 0.1, 0.1]))  # zmq.Again if unanswered
        T = np.eye(4)
        T[0, 3] = 0.01 * k
        vis[MARK].set_transform(T)
    answer = _websocket(server.port, host)
    assert _status(answer) == 101 and b"after_49" in answer
