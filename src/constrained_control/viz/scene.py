r"""The meshcat scene of a constrained task: robot, constraint geometry, paths, force arrows.

Everything drawn is computed here as plain data first (:class:`Drawn`: a meshcat geometry,
a material, a 4×4 transform and sample points of the drawn shape in world coordinates), so
the geometry can be checked without a browser: the sample points of each constraint's
drawing satisfy Φ = 0, and the force arrow is the contact force

.. math:: f = \sum_i \lambda_i\, n_i = N^\top \lambda,\qquad J^\top\lambda = J_p^\top f,

with n_i the unit normal of row i at the frame (a row of :math:`N = \nabla h^\top`), i.e. the
force Jᵀλ seen at the frame (for the rows of a tool axis, n_i is ∂Φ_i/∂p: the force part of
their reaction). The tool point of each constraint is drawn as a small ball, joined to its
frame's origin by a rod when it has an ``offset``, with its tool ``axis`` as a short rod
(:meth:`TaskScene.tool_transforms`). Paths live under ``/task``, the robot under ``/robot``;
the legend is not drawn in 3-D but sent to the page's screen-space overlay
(:mod:`~constrained_control.viz.overlay`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import meshcat.geometry as g
import meshcat.transformations as tf
import numpy as np
import pinocchio as pin

from ..constraint import FrameConstraint
from ..reduced import ReducedDynamics
from ..robot import Robot
from ..surfaces import SURFACE_COLOR, polyline
from ..surfaces import homogeneous as _homogeneous
from ..surfaces import rotation_y_to as _rotation_y_to
from ..trajectory import TaskReference

DESIRED_COLOR = 0x2CA02C
ACTUAL_COLOR = 0xD62728
FORCE_COLOR = 0xFF7F0E
TOOL_COLOR = 0x9467BD
#: Radius of the tool-point ball and length of the drawn tool axis [m].
TOOL_POINT_RADIUS = 0.008
TOOL_AXIS_LENGTH = 0.06


@dataclass
class Drawn:
    """One drawn object.

    Attributes:
        path: meshcat path (under ``/task``).
        geometry: A meshcat geometry or object (``g.Line`` ...).
        material: Its material (None for objects that carry one).
        transform: 4×4 placement in world.
        samples: Points of the drawn shape in world coordinates (k, 3) [m].
    """

    path: str
    geometry: Any
    material: Any
    transform: np.ndarray
    samples: np.ndarray


def _css(color: int) -> str:
    """``0xRRGGBB`` as CSS ``"#rrggbb"``."""
    return f"#{color:06x}"


def _line(points: np.ndarray, color: int, width: float = 3.0, loop: bool = False) -> Any:
    return polyline(points, color, width, loop)


class _DashedGeometry(g.PointsGeometry):
    """A polyline's vertices with three.js's ``lineDistance`` attribute (arc length [m]), which
    ``LineDashedMaterial`` needs (meshcat's loader does not compute it)."""

    def lower(self, object_data: Any) -> dict[str, Any]:
        data: dict[str, Any] = super().lower(object_data)
        pts = np.asarray(self.position, dtype=np.float64).T
        steps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        arc = np.concatenate([[0.0], np.cumsum(steps)]).astype(np.float32)
        data["data"]["attributes"]["lineDistance"] = g.pack_numpy_array(arc)
        return data


class _LineDashedMaterial(g.GenericMaterial):
    _type = "LineDashedMaterial"


class _OnTopLine(g.Line):
    """A line drawn after everything else (three.js ``renderOrder``)."""

    def lower(self) -> dict[str, Any]:
        data: dict[str, Any] = super().lower()
        data["object"]["renderOrder"] = 10
        return data


def _desired_line(points: np.ndarray, color: int, dash: float) -> Any:
    """The desired path: dashed (``dash`` [m] on, 0.7 ``dash`` off) and drawn on top of
    everything (no depth test, last render order), so that the actual path, drawn solid
    underneath, shows in its gaps where the two coincide."""
    geom = _DashedGeometry(np.asarray(points, dtype=np.float32).T)
    mat = _LineDashedMaterial(
        color=color,
        linewidth=3.0,
        transparent=True,
        dashSize=dash,
        gapSize=0.7 * dash,
        depthTest=False,
        depthWrite=False,
    )
    return _OnTopLine(geom, mat)


def draw_constraint(
    index: int, c: FrameConstraint, anchor: np.ndarray, extent: float = 0.6
) -> list[Drawn]:
    """Geometry for one constraint — its surface kind's registered drawing — placed where
    Φ = 0, near the constrained point's start ``anchor``.

    Args:
        index: Constraint number (for the path).
        c: The constraint.
        anchor: The constrained point at the start configuration (3,) [m] (centres patches).
        extent: Size of unbounded shapes (plane patch side, line and cylinder length) [m].
    """
    pieces = c.surface.draw(anchor, extent)
    base = f"task/constraints/{index}_{c.surface.kind}"
    return [
        Drawn(
            base if len(pieces) == 1 else f"{base}/{j}",
            d.geometry,
            d.material,
            d.transform,
            np.asarray(d.samples, dtype=float),
        )
        for j, d in enumerate(pieces)
    ]


def contact_force(normals: np.ndarray, lam: np.ndarray, rows: slice) -> np.ndarray:
    """The world force on the robot at a frame, Σ λi ni over that frame's rows (3,) [N]."""
    return normals[rows].T @ lam[rows]


def arrow_transforms(
    origin: np.ndarray, force: np.ndarray, scale: float
) -> tuple[np.ndarray, np.ndarray]:
    """Transforms of an arrow's unit shaft (a y-cylinder of height 1) and head for ``force``.

    The shaft is scaled along its axis to ``scale·|f|`` metres; a zero force gives a
    vanishing arrow.
    """
    length = scale * float(np.linalg.norm(force))
    if length < 1e-9:
        S = np.diag([1e-6, 1e-6, 1e-6, 1.0])
        T = _homogeneous(np.eye(3), origin) @ S
        return T, T
    d = force / np.linalg.norm(force)
    R = _rotation_y_to(d)
    shaft = _homogeneous(R, origin + 0.5 * length * d) @ np.diag([1.0, length, 1.0, 1.0])
    head = _homogeneous(R, origin + (length + 0.025) * d)
    return shaft, head


@dataclass(eq=False)
class TaskScene:
    """Draws a task and updates it to a state.

    Args:
        robot: The robot drawn (the nominal one; its visual geometry).
        dynamics: Its reduced model (for the desired path Ω(x2d(t))).
        constraints: The constraints drawn.
        q0: Start configuration (anchors the drawings and the camera).
        reference: The task reference (desired path and force), or None.
        duration: Length of the desired path [s].
        force_scale: Arrow length per newton [m/N].
    """

    robot: Robot
    dynamics: ReducedDynamics
    constraints: Sequence[FrameConstraint]
    q0: np.ndarray
    reference: TaskReference | None = None
    duration: float = 10.0
    force_scale: float = 0.02
    trace: list[np.ndarray] = field(default_factory=list, init=False)

    def __post_init__(self) -> None:
        self.model = self.robot.model
        self.data = self.model.createData()
        self.frame_ids = [self.model.getFrameId(c.frame) for c in self.constraints]
        self.rows: list[slice] = []
        row = 0
        for c in self.constraints:
            self.rows.append(slice(row, row + c.rows))
            row += c.rows
        self._pin_viz: Any = None

    # ------------------------------------------------------------------ geometry
    def frame_positions(self, q: np.ndarray) -> np.ndarray:
        """The constrained points at q (k, 3) [m] (frame origins, or tool points)."""
        return self.dynamics.constraint.compute_points(q)

    def constraint_drawings(self) -> list[Drawn]:
        """The constraint geometry (see :func:`draw_constraint`)."""
        anchors = self.frame_positions(self.q0)
        out: list[Drawn] = []
        for i, c in enumerate(self.constraints):
            out.extend(draw_constraint(i, c, anchors[i]))
        return out

    def desired_path(self, samples: int = 200) -> np.ndarray:
        """The constrained frames' path along Ω(x2d(t)) (samples, k, 3) [m]."""
        if self.reference is None:
            return self.frame_positions(self.q0)[None]
        dyn = self.dynamics
        part = dyn.ensure_partition(self.q0)
        q = self.q0.copy()
        pts = []
        for t in np.linspace(0.0, self.duration, samples):
            q[part.p_idx] = self.reference.motion.sample(float(t)).x
            q = dyn.solve_omega(q).q
            pts.append(self.frame_positions(q))
        return np.array(pts)

    def forces(self, q: np.ndarray, lam: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """(origin, force) per constrained frame for multipliers λ (m,) at q."""
        terms = self.dynamics.constraint.compute_all(q)
        return [
            (terms.positions[k], contact_force(terms.normals, lam, self.rows[k]))
            for k in range(len(self.constraints))
        ]

    def tool_transforms(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Transforms of each constraint's tool drawing at q: ``task/tool/<k>/point`` (a ball
        at the constrained point), ``.../shank`` (a unit y-cylinder stretched from the frame's
        origin to the point; only with an offset) and ``.../axis`` (from the point along the
        world tool axis R a, :data:`TOOL_AXIS_LENGTH` long; only with an axis)."""
        points = self.frame_positions(q)
        pin.framesForwardKinematics(self.model, self.data, q)
        out = {}
        for k, (c, fid) in enumerate(zip(self.constraints, self.frame_ids, strict=True)):
            M = self.data.oMf[fid]
            out[f"task/tool/{k}/point"] = _homogeneous(np.eye(3), points[k])
            if any(c.offset):
                out[f"task/tool/{k}/shank"] = arrow_transforms(
                    M.translation, points[k] - M.translation, 1.0
                )[0]
            if c.axis is not None:
                a = M.rotation @ np.asarray(c.axis)
                out[f"task/tool/{k}/axis"] = arrow_transforms(points[k], a, TOOL_AXIS_LENGTH)[0]
        return out

    def camera(self) -> tuple[np.ndarray, np.ndarray]:
        """(target, camera position) framing the task [m]."""
        pts = np.vstack([self.frame_positions(self.q0), self.robot_points()])
        target = pts.mean(axis=0)
        radius = max(float(np.max(np.linalg.norm(pts - target, axis=1))), 0.3)
        eye = target + radius * np.array([0.9, -2.6, 0.9])
        return target, eye

    def robot_points(self) -> np.ndarray:
        """Joint origins at q0 (for framing)."""
        pin.forwardKinematics(self.model, self.data, self.q0)
        return np.array([M.translation for M in self.data.oMi])

    # ------------------------------------------------------------------ drawing
    def draw(self, vis: Any) -> None:
        """Draw everything static (robot at q0, constraints, desired path, arrows, camera)."""
        from pinocchio.visualize import MeshcatVisualizer

        viz = MeshcatVisualizer(self.model, self.robot.collision_model, self.robot.visual_model)
        viz.initViewer(viewer=vis, loadModel=False)
        viz.loadViewerModel(rootNodeName="robot")
        viz.displayCollisions(False)
        self._pin_viz = viz
        for d in self.constraint_drawings():
            if d.material is None:
                vis[d.path].set_object(d.geometry)
            else:
                vis[d.path].set_object(d.geometry, d.material)
            vis[d.path].set_transform(d.transform)
        path = self.desired_path()
        dash = 0.015 * self._scene_radius()
        for k in range(path.shape[1]):
            vis[f"task/desired_path/{k}"].set_object(_desired_line(path[:, k], DESIRED_COLOR, dash))
        shaft = g.Cylinder(1.0, 0.01)
        head = g.Cylinder(0.05, radiusTop=0.0, radiusBottom=0.025)
        for k in range(len(self.constraints)):
            for name, opacity in (("force", 1.0), ("force_desired", 0.35)):
                mat = g.MeshPhongMaterial(color=FORCE_COLOR, opacity=opacity, transparent=True)
                vis[f"task/{name}/{k}/shaft"].set_object(shaft, mat)
                vis[f"task/{name}/{k}/head"].set_object(head, mat)
        tool = g.MeshPhongMaterial(color=TOOL_COLOR)
        for part in self.tool_transforms(self.q0):
            if part.endswith("/point"):
                vis[part].set_object(g.Sphere(TOOL_POINT_RADIUS), tool)
            else:
                vis[part].set_object(g.Cylinder(1.0, 0.003), tool)
        self._draw_label(vis)
        target, eye = self.camera()
        set_camera(vis, target, eye)
        self.show(vis, self.q0, None, None)

    def legend(self) -> list[dict[str, Any]]:
        """The legend's entries (see :func:`~constrained_control.viz.overlay.legend_json`)."""
        frames = ", ".join(dict.fromkeys(c.frame for c in self.constraints))
        items: list[dict[str, Any]] = [
            {"kind": "dashed", "color": _css(DESIRED_COLOR), "text": f"desired path of {frames}"},
            {"kind": "line", "color": _css(ACTUAL_COLOR), "text": "actual path"},
            {
                "kind": "arrow",
                "color": _css(FORCE_COLOR),
                "text": f"contact force Jᵀλ, {1 / self.force_scale:.3g} N per m of arrow "
                "(faint: desired λd)",
            },
        ]
        for c in self.constraints:
            text = f"constraint {c.frame}: {c.surface.kind} (where Φ = 0)"
            items.append({"kind": "surface", "color": _css(SURFACE_COLOR), "text": text})
        for c in self.constraints:
            if any(c.offset) or c.axis is not None:
                what = "tool point" + (" and axis" if c.axis is not None else "")
                text = f"{what} of {c.label}"
                items.append({"kind": "line", "color": _css(TOOL_COLOR), "text": text})
        return items

    def _draw_label(self, vis: Any) -> None:
        """Send the legend to the page's screen-space overlay (:mod:`.overlay`): one
        ``set_property`` command, so it reaches replay.html and the live viewer alike."""
        from .overlay import LEGEND_PATH, legend_json

        vis[LEGEND_PATH].set_property("legend", legend_json("constrained-control", self.legend()))

    def _scene_radius(self) -> float:
        """Radius of the framed task [m] (see :meth:`camera`)."""
        target, eye = self.camera()
        return float(np.linalg.norm(eye - target)) / float(np.linalg.norm([0.9, -2.6, 0.9]))

    def robot_transforms(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """meshcat path → 4×4 transform of every visual of the robot at q."""
        from pinocchio.visualize.meshcat_visualizer import applyScalingOnHomegeneousTransform

        viz = self._pin_viz
        if viz is None:
            raise RuntimeError("draw() the scene first")
        pin.forwardKinematics(self.model, viz.data, q)
        pin.updateGeometryPlacements(self.model, viz.data, viz.visual_model, viz.visual_data)
        out = {}
        for obj in viz.visual_model.geometryObjects:
            name = viz.getViewerNodeName(obj, pin.GeometryType.VISUAL)
            M = viz.visual_data.oMg[viz.visual_model.getGeometryId(obj.name)]
            out[name] = applyScalingOnHomegeneousTransform(M.homogeneous, obj.meshScale)
        return out

    def state_transforms(
        self, q: np.ndarray, lam: np.ndarray | None, lam_d: np.ndarray | None
    ) -> dict[str, np.ndarray]:
        """Every moving object's transform at a state (robot visuals, force arrows)."""
        out = self.robot_transforms(q)
        out.update(self.tool_transforms(q))
        for name, value in (("force", lam), ("force_desired", lam_d)):
            if value is None:
                value = np.zeros(sum(c.rows for c in self.constraints))
            for k, (origin, f) in enumerate(self.forces(q, np.asarray(value, dtype=float))):
                shaft, head = arrow_transforms(origin, f, self.force_scale)
                out[f"task/{name}/{k}/shaft"] = shaft
                out[f"task/{name}/{k}/head"] = head
        return out

    def show(
        self, vis: Any, q: np.ndarray, lam: np.ndarray | None, lam_d: np.ndarray | None
    ) -> None:
        """Move the robot and the arrows to a state."""
        for path, T in self.state_transforms(q, lam, lam_d).items():
            vis[path].set_transform(T)

    def extend_trace(self, vis: Any, q: np.ndarray) -> None:
        """Append the frames' current origins to the actual trace and redraw it."""
        self.trace.append(self.frame_positions(q))
        if len(self.trace) >= 2:
            pts = np.array(self.trace)
            for k in range(pts.shape[1]):
                vis[f"task/actual_path/{k}"].set_object(_line(pts[:, k], ACTUAL_COLOR, 3.0))


def set_camera(vis: Any, target: np.ndarray, eye: np.ndarray) -> None:
    """Point meshcat's default camera from ``eye`` at ``target`` (world, z up).

    (Pinocchio's camera helpers call ``set_cam_pos``, which meshcat 0.3.2 lacks.) meshcat's
    camera node is y-up inside ``/Cameras/default/rotated``; its ``position`` is relative to
    the ``/Cameras/default`` origin, which we put at the target.
    """
    vis["/Cameras/default"].set_transform(tf.translation_matrix(target))
    rel = eye - target
    vis["/Cameras/default/rotated/<object>"].set_property(
        "position", [float(rel[0]), float(rel[2]), float(-rel[1])]
    )


__all__ = [
    "ACTUAL_COLOR",
    "DESIRED_COLOR",
    "FORCE_COLOR",
    "SURFACE_COLOR",
    "Drawn",
    "TaskScene",
    "arrow_transforms",
    "contact_force",
    "draw_constraint",
    "set_camera",
]
