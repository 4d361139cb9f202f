"""A meshcat server that listens on 127.0.0.1 only, and never outlives its parent.

meshcat 0.3.2's server binds its web server to every interface (``app.listen(port)`` with no
address) and answers any ``Host``. :func:`main` runs the same server (meshcat's own handlers,
subclassed) with the HTTP listener bound to loopback (ZeroMQ is already bound to 127.0.0.1),
403 for a ``Host`` or websocket ``Origin`` other than ``127.0.0.1:PORT`` or
``localhost:PORT`` (DNS rebinding), its output sent to /dev/null once it is up, and a watchdog
that exits when the parent process is gone (also when it is an unreaped zombie). A browser
that goes away without a websocket close frame (a killed tab, a dropped connection) is dropped
from the clients at the next command, and every command is answered: in meshcat's own server
the write to that client raised, the command got no answer, and the toolkit's socket timed out
(the live view stopped drawing for the rest of the run). Websockets are pinged every
:data:`PING_INTERVAL` s and closed when silent for :data:`PING_TIMEOUT` s.
meshcat's ZeroMQ port has no authentication: any local process can draw into the scene.
:class:`LoopbackServer` starts it as a child process and stops it on ``close()``, on SIGTERM
or SIGINT of the parent (the handlers are installed by :func:`handle_termination`), and at exit.

The viewer page (``/static/`` and ``/static/index.html``) is :func:`live_page`: meshcat's own
page plus the toolkit's screen-space overlay (legend, playback bar;
:mod:`~constrained_control.viz.overlay`); every other file is meshcat's, as served by meshcat.
"""

from __future__ import annotations

import atexit
import contextlib
import io
import os
import re
import select
import signal
import subprocess
import sys
import tempfile
import time
import urllib.parse
from types import FrameType
from typing import Any, NoReturn

from ..errors import (
    ViewerError,
)

LOOPBACK = "127.0.0.1"
#: Seconds between the server's websocket pings, and of silence before it closes one.
PING_INTERVAL = 10.0
PING_TIMEOUT = 30.0

_LIVE_SCRIPT = """try {
  viewer.connect();
} catch (e) {
  console.info("Not connected to MeshCat websocket server: ", e);
}"""


def live_page() -> str:
    """The live viewer's HTML: meshcat's viewer (``main.min.js`` from the same server) and the
    overlay, installed before the websocket connects so that no command is missed."""
    from .overlay import viewer_page

    viewer = '<script src="main.min.js"></script>'
    return viewer_page("constrained-control (live)", viewer, _LIVE_SCRIPT)


class LoopbackServer:
    """A meshcat server child process bound to 127.0.0.1.

    The child's output is read only until it prints its URLs; then it sends its stdout and
    stderr to /dev/null itself (meshcat prints a line for every websocket opened and closed:
    a pipe nobody reads would fill and block the server).

    Attributes:
        zmq_url: Where ``meshcat.Visualizer(zmq_url=...)`` connects.
        web_url: The page to open in a browser.
        process: The child process.
    """

    def __init__(self, timeout: float = 20.0) -> None:
        args = [sys.executable, "-u", "-m", "constrained_control.viz.server", str(os.getpid())]
        # the child's stderr until it is up (closed by close())
        self._errors = tempfile.TemporaryFile()  # noqa: SIM115
        self.process = subprocess.Popen(
            args, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=self._errors
        )
        self.zmq_url = ""
        self.web_url = ""
        deadline = time.monotonic() + timeout
        assert self.process.stdout is not None
        fd = self.process.stdout.fileno()
        buffer = b""
        try:
            while not (self.zmq_url and self.web_url):
                left = deadline - time.monotonic()
                ready = select.select([fd], [], [], max(left, 0.0))[0] if left > 0 else []
                chunk = os.read(fd, 4096) if ready else b""
                if not chunk:
                    self._fail("timeout" if not ready else "it exited")
                buffer += chunk
                *lines, buffer = buffer.split(b"\n")
                for raw in lines:
                    line = raw.decode("utf-8", "replace").strip()
                    if line.startswith("zmq_url="):
                        self.zmq_url = line.split("=", 1)[1]
                    elif line.startswith("web_url="):
                        self.web_url = line.split("=", 1)[1]
        finally:
            self.process.stdout.close()  # nothing more is read from it: the child knows
        atexit.register(self.close)

    def _fail(self, why: str) -> NoReturn:
        self._errors.seek(0)
        err = self._errors.read()[-2000:].decode("utf-8", "replace").strip()
        self.close()
        raise ViewerError(
            f"the meshcat server did not start ({err[-200:] or why}); check that meshcat and "
            "pyzmq are installed"
        )

    @property
    def port(self) -> int:
        """The HTTP port."""
        m = re.search(r":(\d+)/", self.web_url)
        return int(m.group(1)) if m else 0

    def visualizer(self, timeout: float = 10.0) -> Any:
        """A ``meshcat.Visualizer`` connected to this server.

        Its socket gives up after ``timeout`` s without an answer (``zmq.Again``), so a dead
        or stuck server cannot freeze the caller.
        """
        import meshcat
        import zmq

        with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the URL on stdout
            vis = meshcat.Visualizer(zmq_url=self.zmq_url)
        socket = vis.window.zmq_socket
        socket.setsockopt(zmq.RCVTIMEO, int(timeout * 1000))
        socket.setsockopt(zmq.SNDTIMEO, int(timeout * 1000))
        socket.setsockopt(zmq.LINGER, 0)
        return vis

    def close(self) -> None:
        """Stop the server (SIGTERM, then SIGKILL after 3 s) and reap it."""
        proc = self.process
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=3)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=3)
        if proc.stdout is not None:
            proc.stdout.close()
        self._errors.close()

    def __enter__(self) -> LoopbackServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def handle_termination() -> None:
    """Turn SIGTERM into KeyboardInterrupt, so ``finally`` blocks stop the server and keep
    the results (Ctrl-C already raises KeyboardInterrupt)."""

    def raise_interrupt(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    signal.signal(signal.SIGTERM, raise_interrupt)


def parent_gone(parent: int) -> bool:
    """True when process ``parent`` has exited, even if nobody has reaped it yet.

    ``os.kill(pid, 0)`` succeeds on a zombie; but a process whose parent exits is
    re-parented at once, so ``os.getppid()`` changes. Both are checked, and the parent's
    state in ``/proc`` (``Z`` zombie, ``X`` dead).
    """
    if os.getppid() != parent:
        return True
    try:
        os.kill(parent, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        pass
    try:
        with open(f"/proc/{parent}/stat", "rb") as f:
            stat = f.read()
    except OSError:
        return False
    state = stat[stat.rfind(b")") + 2 : stat.rfind(b")") + 3]
    return state in (b"Z", b"X")


def allowed_hosts(port: int) -> set[str]:
    """The ``Host`` values the server answers: ``127.0.0.1:PORT`` and ``localhost:PORT``.

    Any other name (``evil.example:PORT`` resolved to 127.0.0.1 by DNS rebinding) gets 403.
    """
    return {f"{LOOPBACK}:{port}", f"localhost:{port}"}


def main(argv: list[str] | None = None) -> None:
    """Run meshcat's server bound to 127.0.0.1; exit when the parent process is gone.

    HTTP requests and websocket handshakes whose ``Host`` (and, for websockets, ``Origin``)
    is not in :func:`allowed_hosts` get 403 and nothing of the scene.
    """
    import tornado.ioloop
    import tornado.web
    import tornado.websocket
    import zmq
    from meshcat.servers import zmqserver

    args = sys.argv[1:] if argv is None else argv
    parent = int(args[0]) if args else os.getppid()
    hosts: set[str] = set()  # filled once the port is known, before anything is served

    def check_host(handler: tornado.web.RequestHandler) -> None:
        if handler.request.host.lower() not in hosts:
            raise tornado.web.HTTPError(403)

    class GuardedStatic(zmqserver.StaticFileHandlerNoCache):
        def prepare(self) -> None:
            check_host(self)

    class GuardedWebSocket(zmqserver.WebSocketHandler):
        def prepare(self) -> None:
            check_host(self)

        def check_origin(self, origin: str) -> bool:
            return urllib.parse.urlsplit(origin).netloc.lower() in hosts

        def on_close(self) -> None:
            self.bridge.websocket_pool.discard(self)  # may be gone already (a failed write)

    page = live_page().encode("utf-8")

    class LivePage(tornado.web.RequestHandler):
        def prepare(self) -> None:
            check_host(self)

        def get(self) -> None:
            self.set_header("Content-Type", "text/html; charset=utf-8")
            self.set_header("Cache-Control", "no-store, no-cache, must-revalidate, max-age=0")
            self.write(page)

    class LoopbackBridge(zmqserver.ZMQWebSocketBridge):
        def _send(self, websocket: Any, data: bytes) -> None:
            try:
                websocket.write_message(data, binary=True)
            except tornado.websocket.WebSocketClosedError:  # gone without a close frame
                self.websocket_pool.discard(websocket)

        def forward_to_websockets(self, frames: list[bytes]) -> None:
            _, _, data = frames
            for websocket in list(self.websocket_pool):
                self._send(websocket, data)

        def send_scene(self, websocket: Any) -> None:
            for node in zmqserver.walk(self.tree):
                for data in (node.object, *node.properties, node.transform, node.animation):
                    if data is not None:
                        self._send(websocket, data)

        def handle_zmq(self, frames: list[bytes]) -> None:
            try:
                super().handle_zmq(frames)
            except Exception as exc:  # answer anyway: an unanswered request stalls the client
                with contextlib.suppress(zmq.ZMQError):  # (already answered: the state says so)
                    self.zmq_socket.send(f"error: {type(exc).__name__}".encode())

        def make_app(self) -> Any:
            app: Any = tornado.web.Application(
                [
                    (r"/static/(?:index\.html)?", LivePage),
                    (
                        r"/static/(.*)",
                        GuardedStatic,
                        {"path": zmqserver.VIEWER_ROOT, "default_filename": zmqserver.VIEWER_HTML},
                    ),
                    (r"/", GuardedWebSocket, {"bridge": self}),
                ],
                websocket_ping_interval=PING_INTERVAL,
                websocket_ping_timeout=PING_TIMEOUT,
            )
            listen = app.listen

            def listen_loopback(port: int, **kwargs: Any) -> Any:
                kwargs["address"] = LOOPBACK
                return listen(port, **kwargs)

            app.listen = listen_loopback
            return app

    bridge = LoopbackBridge(host=LOOPBACK)
    hosts.update(allowed_hosts(bridge.fileserver_port))
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)  # the parent reads nothing more: meshcat's per-connection prints
    os.dup2(devnull, 2)  # go nowhere rather than into a pipe that fills up
    os.close(devnull)

    def watchdog() -> None:
        if parent_gone(parent):
            tornado.ioloop.IOLoop.current().stop()

    tornado.ioloop.PeriodicCallback(watchdog, 500).start()
    signal.signal(signal.SIGTERM, lambda *a: tornado.ioloop.IOLoop.current().stop())
    with contextlib.suppress(KeyboardInterrupt):
        bridge.run()


if __name__ == "__main__":
    main()

__all__ = [
    "LOOPBACK",
    "PING_INTERVAL",
    "PING_TIMEOUT",
    "LoopbackServer",
    "allowed_hosts",
    "handle_termination",
    "live_page",
    "main",
    "parent_gone",
]
