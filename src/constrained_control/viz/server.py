"""A meshcat server that listens on 127.0.0.1 only, and never outlives its parent.

meshcat 0.3.2's server binds its web server to every interface (``app.listen(port)`` with no
address). :func:`main` runs the same server with the HTTP listener bound to loopback (ZeroMQ is
already bound to 127.0.0.1) and a watchdog that exits when the parent process is gone.
:class:`LoopbackServer` starts it as a child process and stops it on ``close()``, on SIGTERM
or SIGINT of the parent (the handlers are installed by :func:`handle_termination`), and at exit.

The viewer page (``/static/`` and ``/static/index.html``) is :func:`live_page`: meshcat's own
page plus the toolkit's screen-space overlay (legend, playback bar;
:mod:`~constrained_control.viz.overlay`); every other file is meshcat's, as served by meshcat.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import re
import signal
import subprocess
import sys
import time
from types import FrameType
from typing import Any

from ..errors import (
    ViewerError,
)

LOOPBACK = "127.0.0.1"

_LIVE_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>constrained-control (live)</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
{overlay_css}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<script src="main.min.js"></script>
<script>
{overlay_js}
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
cc_overlay_install(viewer);
try {{
  viewer.connect();
}} catch (e) {{
  console.info("Not connected to MeshCat websocket server: ", e);
}}
</script>
</body>
</html>
"""


def live_page() -> str:
    """The live viewer's HTML: meshcat's viewer (``main.min.js`` from the same server) and the
    overlay, installed before the websocket connects so that no command is missed."""
    from .overlay import OVERLAY_CSS, OVERLAY_JS

    return _LIVE_PAGE.format(overlay_css=OVERLAY_CSS, overlay_js=OVERLAY_JS)


class LoopbackServer:
    """A meshcat server child process bound to 127.0.0.1.

    Attributes:
        zmq_url: Where ``meshcat.Visualizer(zmq_url=...)`` connects.
        web_url: The page to open in a browser.
        process: The child process.
    """

    def __init__(self, timeout: float = 20.0) -> None:
        args = [sys.executable, "-u", "-m", "constrained_control.viz.server", str(os.getpid())]
        self.process = subprocess.Popen(
            args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        self.zmq_url = ""
        self.web_url = ""
        deadline = time.monotonic() + timeout
        assert self.process.stdout is not None
        while not (self.zmq_url and self.web_url):
            if self.process.poll() is not None or time.monotonic() > deadline:
                err = self.process.stderr.read() if self.process.stderr else ""
                self.close()
                raise ViewerError(
                    f"the meshcat server did not start ({err.strip()[-200:] or 'timeout'}); "
                    "check that meshcat and pyzmq are installed"
                )
            line = self.process.stdout.readline().strip()
            if line.startswith("zmq_url="):
                self.zmq_url = line.split("=", 1)[1]
            elif line.startswith("web_url="):
                self.web_url = line.split("=", 1)[1]
        atexit.register(self.close)

    @property
    def port(self) -> int:
        """The HTTP port."""
        m = re.search(r":(\d+)/", self.web_url)
        return int(m.group(1)) if m else 0

    def visualizer(self) -> Any:
        """A ``meshcat.Visualizer`` connected to this server."""
        import meshcat

        return meshcat.Visualizer(zmq_url=self.zmq_url)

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
        for stream in (proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()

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


def main(argv: list[str] | None = None) -> None:
    """Run meshcat's server bound to 127.0.0.1; exit when the parent PID is gone."""
    import tornado.ioloop
    import tornado.web
    from meshcat.servers import zmqserver

    args = sys.argv[1:] if argv is None else argv
    parent = int(args[0]) if args else os.getppid()
    page = live_page().encode("utf-8")

    class LivePage(tornado.web.RequestHandler):
        def get(self) -> None:
            self.set_header("Content-Type", "text/html; charset=utf-8")
            self.set_header("Cache-Control", "no-store, no-cache, must-revalidate, max-age=0")
            self.write(page)

    class LoopbackBridge(zmqserver.ZMQWebSocketBridge):
        def make_app(self) -> Any:
            app: Any = tornado.web.Application(
                [
                    (r"/static/(?:index\.html)?", LivePage),
                    (
                        r"/static/(.*)",
                        zmqserver.StaticFileHandlerNoCache,
                        {"path": zmqserver.VIEWER_ROOT, "default_filename": zmqserver.VIEWER_HTML},
                    ),
                    (r"/", zmqserver.WebSocketHandler, {"bridge": self}),
                ]
            )
            listen = app.listen

            def listen_loopback(port: int, **kwargs: Any) -> Any:
                kwargs["address"] = LOOPBACK
                return listen(port, **kwargs)

            app.listen = listen_loopback
            return app

    bridge = LoopbackBridge(host=LOOPBACK)
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)

    def watchdog() -> None:
        try:
            os.kill(parent, 0)
        except OSError:
            tornado.ioloop.IOLoop.current().stop()

    tornado.ioloop.PeriodicCallback(watchdog, 500).start()
    signal.signal(signal.SIGTERM, lambda *a: tornado.ioloop.IOLoop.current().stop())
    with contextlib.suppress(KeyboardInterrupt):
        bridge.run()


if __name__ == "__main__":
    main()
