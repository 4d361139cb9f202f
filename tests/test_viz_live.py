"""The live viewer: its server listens on loopback only, and SIGTERM leaves nothing running."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
import urllib.request

import psutil

from constrained_control.viz.server import LoopbackServer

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
    out = tmp_path / "live"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "constrained_control.cli",
            "simulate",
            str(ROBOTS / "two_link" / "paper_constant_layer.toml"),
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
