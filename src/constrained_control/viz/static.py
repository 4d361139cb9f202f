"""A meshcat "window" that records commands and writes one self-contained HTML file.

``meshcat.Visualizer(window=StaticWindow())`` accepts every command a live viewer does (so
Pinocchio's ``MeshcatVisualizer`` works unchanged) but needs no server, no socket and no
subprocess: the commands are kept in a scene tree exactly as meshcat's own server keeps them,
and :meth:`StaticWindow.get_scene` (what ``Visualizer.static_html()`` calls) writes the HTML
with meshcat's JavaScript inlined and the commands decoded synchronously, in order — nothing is
fetched from the network, so the file plays from ``file://``. The page carries the toolkit's
screen-space overlay (:mod:`~constrained_control.viz.overlay`): the legend and a playback bar
(play/pause, time slider, speed, time readout).
"""

from __future__ import annotations

import base64
import os
from typing import Any

import meshcat
import umsgpack
from meshcat.servers.tree import SceneTree, find_node, walk

from .overlay import viewer_page

_VIEWER_JS = os.path.join(os.path.dirname(meshcat.__file__), "viewer", "dist", "main.min.js")

_COMMANDS = """function cc_cmd(b64) {{
  var s = atob(b64); var a = new Uint8Array(s.length);
  for (var i = 0; i < s.length; i++) a[i] = s.charCodeAt(i);
  viewer.handle_command_bytearray(a);
}}
{commands}
window.constrained_control_ready = true;"""


class StaticWindow:
    """Records meshcat commands in a scene tree; renders them as a standalone HTML page."""

    def __init__(self, title: str = "constrained-control") -> None:
        self.tree = SceneTree()
        self.title = title

    def send(self, command: Any) -> None:
        """Apply one meshcat command (what ``ViewerWindow.send`` would send to a server)."""
        data = command.lower()
        cmd = data["type"]
        path = [p for p in data["path"].split("/") if p]
        blob = umsgpack.packb(data)
        if cmd == "set_object":
            node = find_node(self.tree, path)
            node.object = blob
            node.properties = []
        elif cmd == "set_transform":
            find_node(self.tree, path).transform = blob
        elif cmd == "set_property":
            find_node(self.tree, path).properties.append(blob)
        elif cmd == "set_animation":
            find_node(self.tree, path).animation = blob
        elif cmd == "delete":
            if path:
                parent = find_node(self.tree, path[:-1])
                if path[-1] in parent:
                    del parent[path[-1]]
            else:
                self.tree = SceneTree()

    def get_scene(self) -> str:
        """The whole scene as one self-contained HTML document."""
        lines = []
        for node in walk(self.tree):
            blobs = [node.object, *node.properties, node.transform, node.animation]
            for blob in blobs:
                if blob is not None:
                    lines.append(f'cc_cmd("{base64.b64encode(blob).decode("ascii")}");')
        with open(_VIEWER_JS, encoding="utf-8") as f:
            js = f.read()
        return viewer_page(
            self.title, f"<script>\n{js}\n</script>", _COMMANDS.format(commands="\n".join(lines))
        )

    # the rest of ViewerWindow's interface, for code that probes it
    def url(self) -> str:
        """There is no URL: this window only records."""
        return ""

    def close(self) -> None:
        """Nothing to close."""


def static_visualizer(title: str = "constrained-control") -> meshcat.Visualizer:
    """A ``meshcat.Visualizer`` that records into a :class:`StaticWindow`."""
    return meshcat.Visualizer(window=StaticWindow(title))
