"""The screen-space overlay of the toolkit's meshcat pages: a legend and a playback bar.

meshcat draws only the 3-D scene, so a legend drawn into it scales with the scene (tiny over a
2 m arm, huge over a 0.3 m wrist). The overlay is HTML/CSS over the canvas instead, the same
size at any scene scale:

- the **legend** (``#cc-legend``, top left): the scene sends it as data — one meshcat
  ``set_property`` command on :data:`LEGEND_PATH` whose value is the JSON of
  :func:`legend_json` — and the overlay renders it with ``textContent`` (names from a spec are
  never parsed as HTML). The command travels like any other, so it reaches ``replay.html``
  (recorded by :class:`~constrained_control.viz.static.StaticWindow`) and the live viewer
  (stored by the meshcat server and re-sent to every new browser tab);
- the **playback bar** (``#cc-controls``, bottom): play/pause, a time slider (scrubbing), the
  speed and a time readout ``t = 1.23 s / 4.00 s`` — the animation's clock, which is simulated
  time (frames are taken at simulated instants). It drives meshcat's own animator
  (``viewer.animator``: ``play``, ``pause``, ``seek``, ``display_progress``, ``mixer.timeScale``,
  ``time``, ``duration``, ``playing``); meshcat's dat.GUI "Animations" folder drives the same
  object. It shows once an animation is loaded; space toggles play/pause.

:data:`OVERLAY_CSS` and :data:`OVERLAY_JS` are inlined in the pages the toolkit writes or
serves: ``replay.html`` and notebook frames (:mod:`~constrained_control.viz.static`) and the
live viewer's page (:mod:`~constrained_control.viz.server`). A meshcat viewer of another origin
(meshcat's own server page) ignores the legend command: it only adds an empty scene node.
``window.cc_overlay.state()`` reports ``{time, duration, playing, speed}`` (for tests).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

#: The meshcat path whose ``legend`` property carries the legend (JSON, see legend_json).
LEGEND_PATH = "/cc_overlay/legend"

#: Playback speeds offered [simulated s per wall s].
SPEEDS = (0.25, 0.5, 1.0, 2.0, 4.0)


def legend_json(title: str, items: Sequence[dict[str, Any]]) -> str:
    """The legend's JSON: ``{"title": ..., "items": [{"color", "kind", "text"}, ...]}``.

    Args:
        title: The legend's first line.
        items: One dict per entry: ``color`` (CSS colour ``"#rrggbb"``), ``kind`` (``"line"``,
            ``"dashed"``, ``"arrow"`` or ``"surface"``: the swatch drawn) and ``text``.

    Returns:
        The JSON text (what the overlay parses).
    """
    return json.dumps({"title": title, "items": [dict(item) for item in items]})


OVERLAY_CSS = """
#cc-legend {
  position: absolute; top: 8px; left: 8px; z-index: 10;
  max-width: min(420px, calc(100vw - 290px)); min-width: 160px;
  box-sizing: border-box; padding: 6px 9px;
  background: rgba(255, 255, 255, 0.88); color: #1a1a1a;
  border-radius: 5px; box-shadow: 0 1px 4px rgba(0, 0, 0, 0.25);
  font: 12px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif;
  pointer-events: none;
}
#cc-legend .cc-title { font-weight: 600; margin-bottom: 2px; }
#cc-legend .cc-item { display: flex; align-items: center; gap: 7px; }
#cc-legend .cc-swatch { flex: none; width: 22px; height: 0; }
#cc-legend .cc-line { border-top: 3px solid; }
#cc-legend .cc-dashed { border-top: 3px dashed; }
#cc-legend .cc-arrow { border-top: 3px solid; position: relative; }
#cc-legend .cc-arrow::after {
  content: ""; position: absolute; right: -2px; top: -7px;
  border: 5.5px solid transparent; border-left: 8px solid; border-left-color: inherit;
}
#cc-legend .cc-surface { height: 10px; border: 1px solid; opacity: 0.6; }
#cc-controls {
  position: absolute; left: 0; right: 0; bottom: 0; z-index: 10;
  display: flex; align-items: center; gap: 10px; padding: 6px 12px;
  background: rgba(20, 20, 20, 0.78); color: #f2f2f2;
  font: 13px/1.2 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif;
}
#cc-controls[hidden], #cc-legend[hidden] { display: none; }
#cc-controls button, #cc-controls select {
  font: inherit; color: #111; background: #f2f2f2; border: 0; border-radius: 4px;
  padding: 3px 10px; cursor: pointer;
}
#cc-controls button { min-width: 72px; }
#cc-time { flex: 1; min-width: 60px; accent-color: #d62728; }
#cc-readout { font-variant-numeric: tabular-nums; white-space: nowrap; }
"""

OVERLAY_JS = """
function cc_overlay_install(viewer) {
  var SPEEDS = __CC_SPEEDS__;
  var LEGEND_PATH = "__CC_LEGEND_PATH__";
  function el(tag, attrs, parent) {
    var e = document.createElement(tag);
    for (var k in attrs) e.setAttribute(k, attrs[k]);
    if (parent) parent.appendChild(e);
    return e;
  }
  var legend = el("div", {id: "cc-legend", hidden: ""}, document.body);
  function showLegend(text) {
    var data;
    try { data = JSON.parse(text); } catch (err) { return; }
    legend.textContent = "";
    if (data.title) el("div", {"class": "cc-title"}, legend).textContent = data.title;
    (data.items || []).forEach(function (item) {
      var row = el("div", {"class": "cc-item"}, legend);
      var kinds = ["line", "dashed", "arrow", "surface"];
      var kind = kinds.indexOf(item.kind) >= 0 ? item.kind : "line";
      var sw = el("span", {"class": "cc-swatch cc-" + kind}, row);
      sw.style.borderColor = String(item.color || "#888");
      if (kind === "surface") sw.style.background = String(item.color || "#888");
      el("span", {}, row).textContent = String(item.text || "");
    });
    legend.hidden = false;
  }
  var handle = viewer.handle_command.bind(viewer);
  viewer.handle_command = function (cmd) {
    if (cmd && cmd.type === "set_property" && cmd.path === LEGEND_PATH) {
      showLegend(cmd.value);
      return;
    }
    return handle(cmd);
  };

  var bar = el("div", {id: "cc-controls", hidden: ""}, document.body);
  var play = el("button", {id: "cc-play", type: "button", title: "play / pause (space)"}, bar);
  var slider = el("input", {id: "cc-time", type: "range", min: "0", max: "1", step: "0.001",
                            value: "0", "aria-label": "time"}, bar);
  var readout = el("span", {id: "cc-readout"}, bar);
  var speed = el("select", {id: "cc-speed", title: "playback speed", "aria-label": "speed"}, bar);
  SPEEDS.forEach(function (s) {
    var o = el("option", {value: String(s)}, speed);
    o.textContent = s + "\\u00d7";
    if (s === 1) o.selected = true;
  });
  var animator = function () { return viewer.animator; };
  var dragging = false;
  var mixer = null;
  function seek(t) {
    var a = animator();
    a.seek(t);
    a.display_progress(t);
  }
  function toggle() {
    var a = animator();
    if (a.playing) { a.pause(); return; }
    if (a.time >= a.duration - 1e-6) seek(0);
    a.play();
  }
  play.addEventListener("click", toggle);
  slider.addEventListener("input", function () {
    dragging = true;
    seek(parseFloat(slider.value));
  });
  slider.addEventListener("change", function () { dragging = false; });
  speed.addEventListener("change", function () {
    animator().mixer.timeScale = parseFloat(speed.value);
  });
  document.addEventListener("keydown", function (ev) {
    var tag = ev.target && ev.target.tagName;
    if (ev.code === "Space" && !bar.hidden && ["INPUT", "BUTTON", "SELECT"].indexOf(tag) < 0) {
      ev.preventDefault();
      toggle();
    }
  });
  function state() {
    var a = animator();
    return {time: a.time, duration: a.duration, playing: a.playing,
            speed: a.mixer.timeScale};
  }
  function refresh() {
    var a = animator();
    if (a && a.duration > 0) {
      bar.hidden = false;
      var d = a.duration;
      if (slider.max !== String(d)) slider.max = String(d);
      var t = Math.max(0, Math.min(d, a.time));
      if (!dragging) slider.value = String(t);
      readout.textContent = "t = " + t.toFixed(2) + " s / " + d.toFixed(2) + " s";
      play.textContent = a.playing ? "\\u275a\\u275a Pause" : "\\u25b6 Play";
      if (a.mixer !== mixer) {  // a new animation: apply the chosen speed
        mixer = a.mixer;
        mixer.timeScale = parseFloat(speed.value);
      }
    } else {
      bar.hidden = true;
    }
    requestAnimationFrame(refresh);
  }
  requestAnimationFrame(refresh);
  window.cc_overlay = {state: state, seek: seek, toggle: toggle};
}
""".replace("__CC_SPEEDS__", json.dumps(list(SPEEDS))).replace("__CC_LEGEND_PATH__", LEGEND_PATH)


_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{title}</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
{overlay_css}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
{viewer_script}
<script>
{overlay_js}
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
cc_overlay_install(viewer);
{body_script}
</script>
</body>
</html>
"""


def viewer_page(title: str, viewer_script: str, body_script: str) -> str:
    """A full-window meshcat page carrying the overlay (the live page and the replays).

    Args:
        title: The page title (HTML-escaped here).
        viewer_script: The ``<script>`` element that defines ``MeshCat`` (a ``src`` on the
            live server, meshcat's whole ``main.min.js`` inline in a replay).
        body_script: JavaScript run once the viewer and the overlay are installed.
    """
    import html

    return _PAGE.format(
        title=html.escape(title),
        overlay_css=OVERLAY_CSS,
        viewer_script=viewer_script,
        overlay_js=OVERLAY_JS,
        body_script=body_script,
    )
