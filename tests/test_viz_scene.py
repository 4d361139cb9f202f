"""The meshcat scene as data: constraint drawings lie on Φ = 0, force arrows are Jᵀλ."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from constrained_control import ConstraintSet, FrameConstraint, ReducedDynamics, load_robot
from constrained_control.viz.scene import TaskScene, arrow_transforms
from constrained_control.viz.static import static_visualizer

from conftest import ARMS, ROBOTS, SURFACE_KINDS, frame_position, make_surface


def _scene(kind: str) -> tuple[TaskScene, FrameConstraint]:
    example, locked, frame, qa = ARMS["ur5"]
    robot = load_robot(example=example, locked_joints=locked)
    rng = np.random.default_rng(5)
    c = FrameConstraint(frame, make_surface(kind, frame_position(robot, frame, qa), rng))
    cs = ConstraintSet(robot, [c])
    dyn = ReducedDynamics(robot, cs)
    return TaskScene(robot, dyn, [c], dyn.project(qa)), c


def _local(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    Ti = np.linalg.inv(T)
    return pts @ Ti[:3, :3].T + Ti[:3, 3]


@pytest.mark.parametrize("kind", SURFACE_KINDS)
def test_constraint_drawing_lies_on_the_manifold(kind):
    scene, c = _scene(kind)
    (drawn,) = scene.constraint_drawings()
    # the sample points of the drawn shape satisfy the constraint ...
    for p in drawn.samples:
        h = c.surface.evaluate(p, np.zeros(3)).h
        assert np.max(np.abs(h)) <= 1e-9, (kind, h)
    # ... and they are points of the geometry actually sent to meshcat
    geom = drawn.geometry
    local = _local(drawn.transform, drawn.samples)
    if kind == "plane":
        w, d, _ = geom.lengths
        assert np.max(np.abs(local[:, 2])) <= 1e-12
        assert np.all(np.abs(local[:, 0]) <= w / 2) and np.all(np.abs(local[:, 1]) <= d / 2)
    elif kind in ("sphere", "point"):
        np.testing.assert_allclose(
            np.linalg.norm(local, axis=1), geom.radius if kind == "sphere" else 0.0, atol=1e-12
        )
    elif kind == "ellipsoid":  # meshcat's unit sphere stretched by its radii
        np.testing.assert_allclose(np.linalg.norm(local / geom.radii, axis=1), 1.0, atol=1e-12)
    elif kind == "cylinder":
        np.testing.assert_allclose(np.hypot(local[:, 0], local[:, 2]), geom.radiusTop, atol=1e-12)
        assert np.all(np.abs(local[:, 1]) <= geom.height / 2)
    else:  # circle, line: polylines whose vertices are the samples
        vertices = np.asarray(geom.geometry.position, dtype=float).T
        np.testing.assert_allclose(vertices, drawn.samples, atol=1e-6)
    # the frame's start position is on (or next to) the drawing: it is centred on the task
    start = scene.frame_positions(scene.q0)[0]
    assert np.min(np.linalg.norm(drawn.samples - start, axis=1)) < 0.35


def test_force_arrow_is_the_contact_force_at_the_frame():
    scene, c = _scene("sphere")
    q = scene.q0
    lam = np.array([7.5])
    ((origin, f),) = scene.forces(q, lam)
    model = scene.model
    data = model.createData()
    pin.computeJointJacobians(model, data, q)
    fid = model.getFrameId(c.frame)
    pin.updateFramePlacements(model, data)
    Jp = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
    _, J, _ = scene.dynamics.constraint.evaluate(q)
    np.testing.assert_allclose(Jp.T @ f, J.T @ lam, atol=1e-10)  # the arrow is Jᵀλ at the frame
    np.testing.assert_allclose(origin, data.oMf[fid].translation, atol=1e-12)
    assert np.linalg.norm(f) == pytest.approx(7.5)
    shaft, head = arrow_transforms(origin, f, 0.02)
    axis = shaft[:3, 1]  # the shaft is a y-cylinder of height 1, scaled along y
    assert np.linalg.norm(axis) == pytest.approx(0.02 * 7.5)
    np.testing.assert_allclose(axis / np.linalg.norm(axis), f / 7.5, atol=1e-12)
    np.testing.assert_allclose(shaft[:3, 3], origin + 0.5 * 0.15 * f / 7.5, atol=1e-12)
    assert (head[:3, 3] - origin) @ f > 0  # the head is at the tip, pointing along f
    # zero force: a vanishing arrow
    shaft0, _ = arrow_transforms(origin, np.zeros(3), 0.02)
    assert np.max(np.abs(shaft0[:3, :3])) < 1e-5


def test_scene_draws_into_a_static_page():
    from constrained_control.scenario import load_scenario

    s = load_scenario(ROBOTS / "two_link" / "paper.toml")
    scene = TaskScene(s.robot, s.dynamics, s.constraint.constraints, s.q0)
    vis = static_visualizer()
    scene.draw(vis)
    html = vis.static_html()
    assert "MeshCat.Viewer" in html and "cc_cmd(" in html
    assert "fetch(" not in html.split("</script>", 1)[1]  # commands decoded inline, in order
    assert (
        "http://" not in html.split("<script>", 2)[2]
        and "https://" not in html.split("<script>", 2)[2]
    )


def _recorded(vis, path: str) -> list[dict]:
    """The meshcat commands recorded at ``path`` (object, properties) as decoded dicts."""
    import umsgpack
    from meshcat.servers.tree import find_node

    node = find_node(vis.window.tree, [p for p in path.split("/") if p])
    blobs = [node.object, *node.properties]
    return [umsgpack.unpackb(b) for b in blobs if b is not None]


def test_desired_path_is_dashed_and_drawn_on_top():
    from constrained_control.experiment import load_experiment

    scene = load_experiment(ROBOTS / "two_link" / "paper_constant_layer.toml", duration=4.0).scene()
    vis = static_visualizer()
    scene.draw(vis)
    (cmd,) = _recorded(vis, "meshcat/task/desired_path/0")
    obj = cmd["object"]
    (mat,) = obj["materials"]
    assert mat["type"] == "LineDashedMaterial"
    assert mat["depthTest"] is False and mat["dashSize"] > 0 and mat["gapSize"] > 0
    assert obj["object"]["renderOrder"] > 0  # after the (default 0) robot and actual path
    (geom,) = obj["geometries"]
    attrs = geom["data"]["attributes"]
    pts = np.frombuffer(attrs["position"]["array"].data, dtype=np.float32).reshape(-1, 3)
    dist = np.frombuffer(attrs["lineDistance"]["array"].data, dtype=np.float32)
    # three.js dashes by arc length: the cumulative length of the polyline [m]
    expected = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    np.testing.assert_allclose(dist, expected, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(pts, scene.desired_path()[:, 0], atol=1e-6)


def test_legend_is_sent_to_the_overlay_not_drawn_in_3d():
    import json

    from constrained_control.viz.overlay import LEGEND_PATH

    s = load_scenario_two_link()
    scene = TaskScene(s.robot, s.dynamics, s.constraint.constraints, s.q0, force_scale=0.01)
    vis = static_visualizer()
    scene.draw(vis)
    (cmd,) = _recorded(vis, LEGEND_PATH)
    assert cmd["type"] == "set_property" and cmd["path"] == LEGEND_PATH
    legend = json.loads(cmd["value"])
    texts = [item["text"] for item in legend["items"]]
    assert any("100 N per m" in t for t in texts), texts  # 1 / force_scale
    assert "constraint tip: cylinder (where Φ = 0)" in texts
    assert {item["kind"] for item in legend["items"]} == {"dashed", "line", "arrow", "surface"}
    # no 3-D text label any more, and the page carries the overlay that renders the legend
    assert "label" not in vis.window.tree["meshcat"]["task"]
    html = vis.static_html()
    assert "function cc_overlay_install(viewer)" in html
    assert html.index("cc_overlay_install(viewer);") < html.index("cc_cmd(")


def load_scenario_two_link():
    from constrained_control.scenario import load_scenario

    return load_scenario(ROBOTS / "two_link" / "paper.toml")


def test_tool_point_and_axis_are_drawn_where_they_are():
    """The tool point is a ball at the constrained point, a rod joins it to the frame origin
    (offset), and a short rod leaves it along the world tool axis R a; all move with q."""
    from constrained_control.viz.scene import TOOL_AXIS_LENGTH

    from conftest import make_tool_surface, tool_frame

    example, locked, frame, qa = ARMS["ur5"]
    robot = load_robot(example=example, locked_joints=locked)
    offset, axis = (0.02, -0.01, 0.1), (0.0, 0.0, 1.0)
    p0, R0 = tool_frame(robot, frame, qa, offset)
    surface = make_tool_surface("plane", p0, R0[:, 2], np.random.default_rng(3))
    c = FrameConstraint(frame, surface, offset, axis)
    cs = ConstraintSet(robot, [c])
    dyn = ReducedDynamics(robot, cs)
    scene = TaskScene(robot, dyn, [c], dyn.project(qa))
    vis = static_visualizer()
    scene.draw(vis)
    for part in ("point", "shank", "axis"):
        assert _recorded(vis, f"meshcat/task/tool/0/{part}"), part
    rng = np.random.default_rng(4)
    for q in (scene.q0, pin.integrate(robot.model, qa, 0.2 * rng.normal(size=6))):
        T = scene.tool_transforms(q)
        assert set(T) == {"task/tool/0/point", "task/tool/0/shank", "task/tool/0/axis"}
        p, R = tool_frame(robot, frame, q, offset)
        origin = frame_position(robot, frame, q)
        np.testing.assert_allclose(T["task/tool/0/point"][:3, 3], p, atol=1e-12)
        shank = T["task/tool/0/shank"]  # a unit y-cylinder: its y column spans the rod
        np.testing.assert_allclose(shank[:3, 1], p - origin, atol=1e-12)
        np.testing.assert_allclose(shank[:3, 3], 0.5 * (p + origin), atol=1e-12)
        rod = T["task/tool/0/axis"]
        np.testing.assert_allclose(rod[:3, 1], TOOL_AXIS_LENGTH * R[:, 2], atol=1e-12)
        np.testing.assert_allclose(rod[:3, 3], p + 0.5 * TOOL_AXIS_LENGTH * R[:, 2], atol=1e-12)
        assert set(T) <= set(scene.state_transforms(q, None, None))
    texts = [item["text"] for item in scene.legend()]
    assert f"tool point and axis of {c.label}" in texts
    # without an offset or an axis: only the ball, at the frame's origin
    bare = FrameConstraint(frame, make_surface("plane", frame_position(robot, frame, qa), rng))
    cs2 = ConstraintSet(robot, [bare])
    scene2 = TaskScene(robot, ReducedDynamics(robot, cs2), [bare], qa)
    T2 = scene2.tool_transforms(qa)
    assert set(T2) == {"task/tool/0/point"}
    np.testing.assert_allclose(T2["task/tool/0/point"][:3, 3], frame_position(robot, frame, qa))
