"""Scenario specs: TOML files describing a robot, its constraints and (later) the task.

The format (README "Scenario spec"): a ``[robot]`` table (``example`` or ``urdf``,
``locked_joints``, ``gravity``, ``package_dirs``, ``limits``), one ``[[constraint]]`` table per
constraint (``frame``, ``surface``, ``bilateral`` and that surface's keys), an optional
``[partition]`` with ``force_coordinates`` and an optional ``[initial]`` configuration. The file
is parsed with :mod:`tomllib` and validated with pydantic: unknown keys, wrong types, wrong
vector lengths and non-finite numbers are errors that name the file, the table and the key. Spec
text is data only; nothing in it is evaluated.

Specs are untrusted input, so their size is bounded too: a file of at most
:data:`MAX_SPEC_BYTES`, tables and arrays nested at most :data:`MAX_SPEC_NESTING` deep, names
(frames, joints, links, example robots) of at most :data:`MAX_NAME` characters, the spec's
``name`` one line of at most :data:`MAX_NAME` characters and its ``description`` at most
:data:`MAX_DESCRIPTION`; an error message echoes at most ~200 characters of any value.
"""

from __future__ import annotations

import math
import tomllib
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    StringConstraints,
    ValidationError,
    field_validator,
    model_validator,
)

from . import _validate
from .errors import echo, suggest
from .robot import MAX_NAME
from .simulation.outcome import DEFAULT_FORCE_TOLERANCE, DEFAULT_POSITION_TOLERANCE

_CONFIG = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True, frozen=True)

#: Largest spec file [bytes] (the shipped ones have 1–4 kB).
MAX_SPEC_BYTES = 1_000_000
#: Deepest nesting of tables and arrays (the shipped specs need 4: controller, Q, a row).
MAX_SPEC_NESTING = 16
#: Most characters of the spec's ``description``.
MAX_DESCRIPTION = 4000
#: Most characters of a path (PATH_MAX on Linux).
MAX_PATH = 4096
#: Most names in a list (joints, package folders, plant links): the most links a URDF has.
MAX_NAMES = 1000

Name = Annotated[str, StringConstraints(min_length=1, max_length=MAX_NAME)]
PathText = Annotated[str, StringConstraints(min_length=1, max_length=MAX_PATH)]
Names = Annotated[list[Name], Field(max_length=MAX_NAMES)]

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
PositiveFloat = Annotated[float, Field(gt=0.0)]


def _ordered(v: list[float]) -> list[float]:
    if v[0] > v[1]:
        raise ValueError("a range [low, high] needs low <= high")
    return v


#: A range [low, high] (low <= high) a sweep draws uniformly from (``constrained-control
#: sweep``; one draw per run, seeded). A single run draws once, from its seed.
Range = Annotated[list[float], Field(min_length=2, max_length=2), AfterValidator(_ordered)]
PositiveRange = Annotated[
    list[PositiveFloat], Field(min_length=2, max_length=2), AfterValidator(_ordered)
]
NonNegativeRange = Annotated[
    list[Annotated[float, Field(ge=0.0)]],
    Field(min_length=2, max_length=2),
    AfterValidator(_ordered),
]


#: Largest gravity component [m/s²] a spec may give (100 g).
MAX_GRAVITY = 1e3
#: Largest disturbance torque [N m] a spec may give (a value or an amplitude, per joint).
MAX_DISTURBANCE = 1e6
#: Largest Baumgarte drift gain [rad/s] (its square must stay a finite stiffness).
MAX_BAUMGARTE = 1e6
#: The controller's scale α of T11 = αI lies in [1/MAX_ALPHA, MAX_ALPHA] (Γ/α and α² R⁻¹
#: must stay finite and nonzero).
MAX_ALPHA = 1e6
#: Lowest control rate [Hz] (the control period 1/rate must be a finite number of seconds).
MIN_RATE = 1e-3
#: Largest mass [kg] of a plant link or payload (heavier: M(q) is unresolvable).
MAX_MASS = 1e6


def _square_matrix(v: list[list[float]]) -> list[list[float]]:
    lengths = [len(row) for row in v]
    if not v or any(n != len(v) for n in lengths):
        raise ValueError(
            f"a matrix needs p rows of p numbers each (got rows of lengths {lengths[:8]}); "
            "give a square matrix, a list (its diagonal) or a number"
        )
    return v


#: A square matrix, given as its rows.
Matrix = Annotated[list[list[float]], AfterValidator(_square_matrix)]


def _bounded(limit: float, what: str) -> Any:
    def check(v: Any) -> Any:
        values = v if isinstance(v, list) else [v]
        if any(abs(x) > limit for x in values):
            raise ValueError(f"{what} must be at most {limit:g} in magnitude")
        return v

    return AfterValidator(check)


def _nonzero(v: list[float], what: str) -> list[float]:
    if math.sqrt(sum(x * x for x in v)) < 1e-12:
        raise ValueError(f"the {what} is the zero vector; give a nonzero direction")
    return v


class RobotSpec(BaseModel):
    """``[robot]``: where the model comes from.

    ``locked_joints``: a list of joint names (locked at zero) or a table name → value [rad or
    m] (locked at that value). ``limits``: whether the URDF's joint limits count (position and
    velocity limits checked along the reference before the run and reported after it; effort
    limits saturating the truth plant's drives); true by default.
    """

    model_config = _CONFIG
    example: Name | None = None
    urdf: PathText | None = None
    locked_joints: Names | Annotated[dict[Name, float], Field(max_length=MAX_NAMES)] = []
    gravity: Annotated[Vec3, _bounded(MAX_GRAVITY, "each gravity component [m/s^2]")] | None = None
    package_dirs: Annotated[list[PathText], Field(max_length=MAX_NAMES)] = []
    limits: bool = True

    @model_validator(mode="after")
    def _one_source(self) -> RobotSpec:
        if (self.example is None) == (self.urdf is None):
            raise ValueError("give exactly one of 'example' and 'urdf'")
        return self


#: Keys of a ``[[constraint]]`` table that are not its surface kind's (and ``axis``, the tool
#: axis, unless the kind has a key of that name: the cylinder's axis, the orientation's).
CONSTRAINT_KEYS = ("frame", "surface", "bilateral", "offset", "tool_axis")


def _kind_has_axis(surface: str) -> bool:
    """Whether the kind ``surface`` has its own key ``axis`` (False for an unknown kind)."""
    from .errors import InvalidConstraint
    from .surfaces import surface_kind

    try:
        return "axis" in surface_kind(surface).keys.model_fields
    except InvalidConstraint:
        return False


class ConstraintSpec(BaseModel):
    """``[[constraint]]``: ``frame``, ``surface`` (a registered kind) and that kind's keys,
    ``bilateral`` (README "Contact that only pushes"), ``offset`` (the tool point in the
    frame's axes [m]) and the tool axis (``axis``, or
    ``tool_axis`` on a kind that has its own ``axis`` key such as the cylinder).

    The kind's keys are validated by the kind's own model (:mod:`constrained_control.surfaces`)
    in :func:`validate_spec`; they are kept in :attr:`surface_keys`. ``bilateral``: whether the
    surface holds the tool on both sides (a slot, a rail) or only pushes (unilateral contact,
    README "Contact that only pushes"). Absent: one-row surfaces (plane, sphere, cylinder, a
    registered one-row kind) are unilateral, surfaces of two or three rows (circle, line,
    point) bilateral; ``bilateral = false`` is refused for those.
    """

    model_config = ConfigDict(extra="allow", allow_inf_nan=False, strict=True, frozen=True)
    frame: Name
    surface: Name
    bilateral: bool | None = None
    offset: Vec3 | None = None
    tool_axis: Vec3 | None = None

    @property
    def surface_keys(self) -> dict[str, Any]:
        """The surface kind's keys as written."""
        keys = dict(self.model_extra or {})
        if "axis" in keys and not _kind_has_axis(self.surface):
            del keys["axis"]
        return keys

    @property
    def tool_point(self) -> tuple[float, float, float]:
        """``offset`` [m] in the frame's axes ((0, 0, 0): the frame's origin)."""
        x = self.offset or [0.0, 0.0, 0.0]
        return (float(x[0]), float(x[1]), float(x[2]))

    @property
    def held_axis(self) -> tuple[float, float, float] | None:
        """The tool axis in the frame's axes (``tool_axis``, or ``axis`` when the kind has no
        key of that name), None when none is given."""
        extra = self.model_extra or {}
        x = self.tool_axis
        if x is None and "axis" in extra and not _kind_has_axis(self.surface):
            x = extra["axis"]
        return None if x is None else (float(x[0]), float(x[1]), float(x[2]))


class PartitionSpec(BaseModel):
    """``[partition]``: the force coordinates q1, by joint name."""

    model_config = _CONFIG
    force_coordinates: Names | None = None


class InitialSpec(BaseModel):
    """``[initial]``: the start configuration (projected onto the manifold).

    Either ``q`` (all nq values in Pinocchio order) or ``joints`` (a table of joint name →
    value; the others at zero).
    """

    model_config = _CONFIG
    q: list[float] | None = None
    joints: Annotated[dict[Name, float], Field(max_length=MAX_NAMES)] | None = None

    @model_validator(mode="after")
    def _one(self) -> InitialSpec:
        if self.q is not None and self.joints is not None:
            raise ValueError("give 'q' or 'joints', not both")
        return self


Number = float
NumberOrList = float | list[float]
MatrixLike = float | list[float] | Matrix
NonNegative = Annotated[float, Field(ge=0.0)]


#: ``[trajectory]`` keys of each space's kinds (``force`` and ``force_ramp`` go with all).
TRAJECTORY_KEYS: dict[tuple[str, str], tuple[str, ...]] = {
    ("joint", "cosine"): ("start", "amplitude", "omega"),
    ("joint", "sine"): ("start", "amplitude", "omega", "phase"),
    ("joint", "waypoints"): ("times", "points", "relative"),
    ("task", "circle"): ("center", "radius", "period", "laps", "spin"),
    ("task", "waypoints"): ("times", "points", "spin"),
    ("task", "raster"): ("corner", "edges", "spacing", "speed", "spin"),
}
#: Keys every task-space kind needs.
_TASK_NEEDS: dict[str, tuple[str, ...]] = {
    "circle": ("center", "radius", "period"),
    "waypoints": ("times", "points"),
    "raster": ("corner", "edges", "spacing", "speed"),
}
#: Keys only task space uses.
_TASK_ONLY = {"center", "radius", "period", "laps", "corner", "edges", "spacing", "speed", "spin"}
SpinPair = Annotated[list[float], Field(min_length=2, max_length=2)]


class TrajectorySpec(BaseModel):
    """``[trajectory]``: x2d(t) of the position coordinates and λd(t).

    ``space = "joint"`` (the default) gives x2d(t) directly: ``kind = "cosine"``: start +
    amplitude (1 − cos(omega t)) (the paper's form); ``"sine"``: start + amplitude
    sin(omega t + phase); ``"waypoints"``: ``times`` [s] and ``points`` (one list of p values
    per time), a C² spline at rest at both ends, whose first point must be x2 at the start
    configuration (within :data:`~constrained_control.trajectory.WAYPOINT_START_TOLERANCE`);
    with ``relative = true`` the points are offsets from it (the first one then 0).
    ``start`` defaults to x2 at the initial configuration.

    ``space = "task"`` gives a path of the tool point on its surface, in world terms
    (:mod:`constrained_control.task`): ``kind = "circle"``: ``center`` [m], ``radius`` [m],
    ``period`` [s per lap], ``laps`` (1); ``"waypoints"``: ``times`` [s] and ``points`` (3 world
    values [m] each); ``"raster"``: a boustrophedon over the rectangle ``corner`` [m] +
    ``edges`` (two vectors [m]), passes along the first edge at most ``spacing`` [m] apart, at
    peak ``speed`` [m/s]. ``spin``: the rotation about the normal from the start orientation
    [rad]: a number, a list of ``[time, angle]`` pairs ([s], [rad]; a C² spline), or
    ``"free"``; held at 0 when absent.

    ``force``: λd [N] (scalar or one per row), reached after a smooth ``force_ramp`` [s]
    (0: from the start).
    """

    model_config = _CONFIG
    space: Literal["joint", "task"] = "joint"
    kind: Literal["cosine", "sine", "waypoints", "circle", "raster"] = "cosine"
    start: list[float] | None = None
    amplitude: NumberOrList = 0.0
    omega: float = 1.0
    phase: NumberOrList = 0.0
    times: list[float] | None = None
    points: list[list[float]] | None = None
    center: Vec3 | None = None
    radius: PositiveFloat | None = None
    period: PositiveFloat | None = None
    laps: PositiveFloat = 1.0
    corner: Vec3 | None = None
    edges: Annotated[list[Vec3], Field(min_length=2, max_length=2)] | None = None
    spacing: float | None = None
    speed: PositiveFloat | None = None
    spin: float | Literal["free"] | Annotated[list[SpinPair], Field(min_length=1)] | None = None
    relative: bool = False
    force: NumberOrList = 0.0
    force_ramp: NonNegative = 0.0

    @field_validator("spacing")
    @classmethod
    def _spacing(cls, v: float | None) -> float | None:
        if v is not None and not v > 0.0:
            raise ValueError(
                "the raster's spacing must be > 0 m (the largest distance between passes), "
                "e.g. 0.02"
            )
        return v

    @field_validator("points")
    @classmethod
    def _points(cls, v: list[list[float]] | None) -> list[list[float]] | None:
        if v is not None:
            lengths = [len(p) for p in v]
            if not v or min(lengths) == 0 or len(set(lengths)) > 1:
                raise ValueError(
                    "waypoints are points of one size, at least one value each (got "
                    f"points of sizes {lengths[:8]}); give one value per position coordinate "
                    "(3 world values [m] in task space) for every time"
                )
        return v

    @model_validator(mode="after")
    def _kind_keys(self) -> TrajectorySpec:
        kinds = [k for s, k in TRAJECTORY_KEYS if s == self.space]
        if (self.space, self.kind) not in TRAJECTORY_KEYS:
            raise ValueError(
                f"space = {self.space!r} takes kind = {' | '.join(repr(k) for k in kinds)}, "
                f"not {self.kind!r}"
            )
        own = TRAJECTORY_KEYS[(self.space, self.kind)]
        common = {"space", "kind", "force", "force_ramp"}
        # joint space keeps its old leniency (cosine/sine/waypoints keys mix); task keys do not
        other = _TASK_ONLY | {"relative"} if self.space == "joint" else set(type(self).model_fields)
        for key in sorted((self.model_fields_set & other) - common - set(own)):
            raise ValueError(
                f"key {key!r} is not used by space = {self.space!r}, kind = {self.kind!r} "
                f"(its keys: {', '.join(own)}, force, force_ramp)"
            )
        if self.space == "joint" and self.kind == "waypoints" and self.start is not None:
            raise ValueError(
                "waypoints start at x2(0), the position coordinates of the start configuration: "
                "drop 'start' (move the start with [initial]; relative = true gives the points "
                "as offsets from x2(0))"
            )
        if self.space == "task":
            missing = [k for k in _TASK_NEEDS[self.kind] if getattr(self, k) is None]
            if missing:
                raise ValueError(
                    f"kind = {self.kind!r} in task space needs {', '.join(_TASK_NEEDS[self.kind])}"
                    f"; missing {', '.join(missing)}"
                )
            if self.kind == "waypoints" and any(len(p) != 3 for p in self.points or []):
                raise ValueError("task-space waypoints are world points of 3 values [m] each")
        return self


class RobustSpec(BaseModel):
    """``[controller.robust]``: the robust term (62).

    ``epsilon = "auto"`` (the default) sets the boundary layer's floor from the robot: the
    largest sampled-stability limit ρ²Δt/(λmin(M2*)(2 − Δt λmax(M2*⁻¹R⁻¹))) met along the
    reference, times ``epsilon_margin`` (:mod:`constrained_control.control.sampling`). It
    takes ``layer = "constant"`` (its default) or ``"exponential_floor"`` (the layer then
    starts at width/floor and shrinks to the width); a number gives ε directly, with the
    paper's ``layer = "exponential"`` as the default.

    ``rho = "bounds"`` (the default) bounds ‖w‖ online from the joint-torque regressor over
    the ``[plant]`` box and the ``[disturbance]`` bound (0 when the plant is the model); a
    number fixes ρ [N m].

    ``metric`` is the norm the layer is drawn in: ``"euclidean"`` is the paper's (62),
    ``"inertia"`` weights it by M2* so that a light coordinate does not force a thick layer
    on the heavy ones (conventions §4). The default is ``"inertia"`` with ``epsilon =
    "auto"`` and the paper's ``"euclidean"`` with a number.
    """

    model_config = _CONFIG
    rho: PositiveFloat | Literal["bounds"] = "bounds"
    epsilon: PositiveFloat | Literal["auto"] = "auto"
    layer: Literal["exponential", "constant", "exponential_floor"] | None = None
    rate: PositiveFloat = 1.0
    floor: NonNegative = 0.0
    margin: Annotated[float, Field(ge=1.0)] = 1.2
    epsilon_margin: Annotated[float, Field(gt=1.0, le=1e6)] = 2.0
    metric: Literal["euclidean", "inertia"] | None = None

    @property
    def metric_kind(self) -> Literal["euclidean", "inertia"]:
        """The layer's metric: as given, else ``"inertia"`` with ``epsilon = "auto"`` and the
        paper's ``"euclidean"`` with a number."""
        if self.metric is not None:
            return self.metric
        return "inertia" if self.epsilon == "auto" else "euclidean"

    @property
    def layer_kind(self) -> Literal["exponential", "constant", "exponential_floor"]:
        """The layer: as given, else ``"constant"`` with ``epsilon = "auto"`` and the paper's
        ``"exponential"`` with a number."""
        if self.layer is not None:
            return self.layer
        return "constant" if self.epsilon == "auto" else "exponential"

    @model_validator(mode="after")
    def _auto_needs_a_floor(self) -> RobustSpec:
        if self.epsilon == "auto" and self.layer == "exponential":
            raise ValueError(
                'epsilon = "auto" keeps the layer at or above the sampled-stability floor, '
                'which layer = "exponential" (phi = exp(-rate t) -> 0) cannot: use layer = '
                '"exponential_floor" with a floor in (0, 1] (the layer then shrinks from '
                'width/floor to the width) or layer = "constant", or give epsilon as a number '
                "(the paper: 0.1)"
            )
        if "epsilon_margin" in self.model_fields_set and self.epsilon != "auto":
            raise ValueError(
                f"epsilon_margin scales the automatic layer, but epsilon = {self.epsilon:g} "
                'is given: drop epsilon_margin or set epsilon = "auto"'
            )
        return self


class ComputedTorqueSpec(BaseModel):
    """``[controller.computed_torque]``: the baseline's PD gains."""

    model_config = _CONFIG
    kp: PositiveFloat = 100.0
    kd: PositiveFloat = 20.0


class ControllerSpec(BaseModel):
    """``[controller]``: kind, rate and gains.

    Gains either in the paper's form (``alpha``, ``Gamma``, ``Rinv``, optional ``K``; scalars,
    diagonals or matrices) or as weights (``Q`` (2p × 2p), ``R``) solved by the Riccati
    equation (46). ``Rinv = "inertia"`` (the default) sets R⁻¹ = ``bandwidth`` × M2*(q0)
    [1/s], the same closed-loop bandwidth M2*⁻¹R⁻¹ on every coordinate (what a robot with light
    wrists needs: a sampled loop is stable only while Δt λmax(M2*⁻¹R⁻¹) < 2); the other
    defaults are the paper's α = 1 and Γ = 5.

    ``force_feedforward`` is the force loop's feed-forward: ``"desired"`` is the paper's (20),
    the force equation (9) at the desired motion; ``"commanded"`` evaluates it at the measured
    state and the acceleration the motion law commands, so that a motion error does not move
    λ (in the nominal model λ = λd + Kλ ∫λ̃ then holds at every state). The default is
    ``"commanded"`` with ``epsilon = "auto"`` and ``"desired"`` with a number.
    """

    model_config = _CONFIG
    kind: Literal["mnif", "optimal", "computed_torque"] = "mnif"
    rate: Annotated[float, Field(ge=MIN_RATE)] = 1000.0
    alpha: Annotated[float, Field(ge=1.0 / MAX_ALPHA, le=MAX_ALPHA)] | None = None
    Gamma: MatrixLike | None = None
    Rinv: MatrixLike | Literal["inertia"] | None = None
    bandwidth: PositiveFloat = 20.0
    K: MatrixLike | None = None
    Q: Matrix | None = None
    R: MatrixLike | None = None
    force_gain: PositiveFloat = 20.0
    force_feedforward: Literal["desired", "commanded"] | None = None
    robust: RobustSpec = RobustSpec()
    computed_torque: ComputedTorqueSpec = ComputedTorqueSpec()

    @property
    def feedforward_kind(self) -> Literal["desired", "commanded"]:
        """The force feed-forward: as given, else ``"commanded"`` with ``epsilon = "auto"`` (the
        defaults read from the robot) and the paper's ``"desired"`` (20) with a number."""
        if self.force_feedforward is not None:
            return self.force_feedforward
        return "commanded" if self.robust.epsilon == "auto" else "desired"

    @model_validator(mode="after")
    def _one_gain_form(self) -> ControllerSpec:
        paper = self.alpha is not None or self.Gamma is not None or self.Rinv is not None
        weights = self.Q is not None or self.R is not None
        if paper and weights:
            raise ValueError("give the gains as (alpha, Gamma, Rinv) or as (Q, R), not both")
        if weights and (self.Q is None or self.R is None):
            raise ValueError("weights need both 'Q' and 'R'")
        return self


class LinkSpec(BaseModel):
    """``[[plant.link]]``: the true inertial parameters of one link (only those given).

    ``mass`` [kg] may be a range [low, high] (drawn per run).
    """

    model_config = _CONFIG
    name: Name
    mass: Annotated[PositiveFloat | PositiveRange, _bounded(MAX_MASS, "a mass [kg]")] | None = None
    com: Vec3 | None = None
    inertia: Annotated[list[float], Field(min_length=6, max_length=6)] | None = None


class PayloadSpec(BaseModel):
    """``[plant.payload]``: an unknown payload rigidly attached to a link.

    ``mass`` [kg] may be a range [low, high] (drawn per run).
    """

    model_config = _CONFIG
    link: Name
    mass: Annotated[PositiveFloat | PositiveRange, _bounded(MAX_MASS, "a mass [kg]")]
    com: Vec3 = [0.0, 0.0, 0.0]
    inertia: Annotated[list[float], Field(min_length=6, max_length=6)] = [0.0] * 6


class TwoLinkSpec(BaseModel):
    """``[plant.two_link]``: the paper's (a, b, c) for the two-link arm (conventions §5).

    Each is a number or a range [low, high] [kg m²]. With ranges, a run draws (a, b, c)
    uniformly over the physical part of the box (a b >= c², so that I2 = b − c²/a >= 0) by
    rejection (:mod:`constrained_control.sweep.draws`); a box without a physical point is
    refused here.
    """

    model_config = _CONFIG
    a: PositiveFloat | PositiveRange
    b: PositiveFloat | PositiveRange
    c: PositiveFloat | PositiveRange

    @model_validator(mode="after")
    def _physical_point(self) -> TwoLinkSpec:
        lo = [x if isinstance(x, float | int) else x[0] for x in (self.a, self.b, self.c)]
        hi = [x if isinstance(x, float | int) else x[1] for x in (self.a, self.b, self.c)]
        ranged = any(isinstance(x, list) for x in (self.a, self.b, self.c))
        if ranged and hi[0] * hi[1] < lo[2] ** 2:
            raise ValueError(
                f"no (a, b, c) in this box is physical: the largest a b = {hi[0] * hi[1]:g} < "
                f"the smallest c^2 = {lo[2] ** 2:g}; widen a or b, or lower c"
            )
        return self


class PlantSpec(BaseModel):
    """``[plant]``: how the truth plant differs from the nominal model.

    Seeded random draws within ``mass_scale``, ``inertia_scale`` and ``com_offset`` [m] for
    every link with mass, then explicit ``[[plant.link]]`` or ``[plant.two_link]`` values,
    then a ``[plant.payload]``. The *box* of a sweep is every random part: a non-trivial
    ``mass_scale``/``inertia_scale``/``com_offset``, or a range in ``two_link``, a link's
    ``mass`` or the payload's ``mass`` (:func:`constrained_control.sweep.draws.plant_box`).
    """

    model_config = _CONFIG
    seed: Annotated[int, Field(ge=0)] | None = None
    mass_scale: PositiveRange = [1.0, 1.0]
    inertia_scale: NonNegativeRange = [1.0, 1.0]
    com_offset: NonNegative = 0.0
    link: Annotated[list[LinkSpec], Field(max_length=MAX_NAMES)] = []
    payload: PayloadSpec | None = None
    two_link: TwoLinkSpec | None = None

    @model_validator(mode="after")
    def _one_way_to_set_links(self) -> PlantSpec:
        if self.two_link is not None and self.link:
            names = ", ".join(repr(link.name) for link in self.link[:4])
            raise ValueError(
                "two_link sets link2 from the paper's (a, b, c) (link1 massless), and "
                f"[[plant.link]] sets {names} too: the plant would be neither; give the arm's "
                "parameters one way, two_link or [[plant.link]] tables"
            )
        return self


class DisturbanceSpec(BaseModel):
    """``[disturbance]``: joint torques p(t) [N m] added to the plant's input.

    Drawn per run: ``phase`` [rad] may be a range [low, high]; ``scale = [low, high]``
    multiplies ``value`` and ``amplitude`` by one factor U(low, high) (the disturbance's
    amplitude; [-1, 1] also flips its sign).
    """

    model_config = _CONFIG
    kind: Literal["none", "constant", "sine", "step"] = "none"
    value: Annotated[NumberOrList, _bounded(MAX_DISTURBANCE, "a disturbance torque [N m]")] = 0.0
    amplitude: Annotated[
        NumberOrList, _bounded(MAX_DISTURBANCE, "a disturbance amplitude [N m]")
    ] = 0.0
    frequency: NonNegative = 0.0
    phase: float | Range = 0.0
    time: NonNegative = 0.0
    scale: Range | None = None

    @model_validator(mode="after")
    def _scale_needs_kind(self) -> DisturbanceSpec:
        if self.scale is not None and self.kind == "none":
            raise ValueError("'scale' scales a disturbance: give a kind other than 'none'")
        return self


class NoiseSpec(BaseModel):
    """``[noise]``: standard deviations of the measurement noise on q, v and λ.

    Each may be a range [low, high] (drawn per run).
    """

    model_config = _CONFIG
    q: NonNegative | NonNegativeRange = 0.0
    v: NonNegative | NonNegativeRange = 0.0
    lam: NonNegative | NonNegativeRange = 0.0


class ToleranceSpec(BaseModel):
    """``[simulation] tolerance``: what an ``ok`` run must reach over its last 20 %.

    ``position``: the largest ‖x2 − x2d‖ [rad or m] (``position_error_final``; default
    0.05); ``force``: the largest ‖λ − λd‖ [N] (``force_error_final``; default 2 N). Beyond
    either, a run that reached its duration is ``poor_tracking``.
    """

    model_config = _CONFIG
    position: PositiveFloat = DEFAULT_POSITION_TOLERANCE
    force: PositiveFloat = DEFAULT_FORCE_TOLERANCE


class SimulationSpec(BaseModel):
    """``[simulation]``: duration, integration, drift handling, divergence limits, seed, and
    the tracking tolerance of an ``ok`` status."""

    model_config = _CONFIG
    duration: PositiveFloat | None = None  # [s]; None: see experiment.resolve_duration
    substeps: Annotated[int, Field(ge=1)] = 1
    integrator: Literal["rk4", "scipy"] = "rk4"
    drift: Literal["projection", "baumgarte", "both", "none"] = "both"
    baumgarte: Annotated[float, Field(ge=0.0, le=MAX_BAUMGARTE)] = 20.0
    seed: Annotated[int, Field(ge=0)] = 0
    max_position_error: PositiveFloat = 3.0
    max_torque: PositiveFloat = 1e4
    tolerance: ToleranceSpec = ToleranceSpec()


class ScenarioSpec(BaseModel):
    """The whole validated spec.

    ``name`` (a title for figures and reports) is one line of at most :data:`MAX_NAME`
    characters; ``description`` at most :data:`MAX_DESCRIPTION`.
    """

    model_config = _CONFIG
    name: Name | None = None
    description: Annotated[str, StringConstraints(max_length=MAX_DESCRIPTION)] | None = None

    @field_validator("name")
    @classmethod
    def _one_line(cls, v: str | None) -> str | None:
        if v is not None and not v.isprintable():
            raise ValueError("the name must be one line of printable characters")
        return v

    robot: RobotSpec
    constraint: list[ConstraintSpec] = Field(min_length=1)
    partition: PartitionSpec = PartitionSpec()
    initial: InitialSpec = InitialSpec()
    trajectory: TrajectorySpec | None = None
    controller: ControllerSpec = ControllerSpec()
    plant: PlantSpec = PlantSpec()
    disturbance: DisturbanceSpec = DisturbanceSpec()
    noise: NoiseSpec = NoiseSpec()
    simulation: SimulationSpec = SimulationSpec()


_TYPE_TAGS = {"float", "int", "str", "bool", "list", "dict"}


def _submodel(annotation: Any) -> tuple[type[BaseModel] | None, bool]:
    """The BaseModel inside an annotation (Optional[...], list[...]) and whether it is a list."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation, False
    origin = typing.get_origin(annotation)
    for arg in typing.get_args(annotation):
        model, is_list = _submodel(arg)
        if model is not None:
            return model, is_list or origin is list
    return None, False


def _walk(
    loc: tuple[Any, ...], data: Mapping[str, Any]
) -> tuple[str, list[str], type[BaseModel] | None]:
    """Follow an error location through the spec models.

    Returns the TOML table it falls in (``[controller.robust]``, ``[[constraint]] #2``), the
    remaining key path, and the model of that table (None when unknown).
    """
    model: type[BaseModel] | None = ScenarioSpec
    table: list[str] = []
    label = ""
    parts = list(loc)
    node: Any = data
    while parts and model is not None:
        name = str(parts[0])
        field = model.model_fields.get(name)
        if field is None:
            break
        sub, is_list = _submodel(field.annotation)
        if sub is None:
            break
        parts.pop(0)
        table.append(name)
        node = node.get(name) if isinstance(node, Mapping) else None
        if is_list:
            idx = parts.pop(0) if parts and isinstance(parts[0], int) else None
            label = f"[[{'.'.join(table)}]]" + (f" #{idx + 1}" if idx is not None else "")
            item = (
                node[idx]
                if isinstance(node, list) and idx is not None and idx < len(node)
                else None
            )
            node = item
            if name == "constraint":
                model = ConstraintSpec
                break
            model = sub
        else:
            label = f"[{'.'.join(table)}]"
            model = sub
    rest = [str(p) for p in parts]
    # drop pydantic's union-member tags (float, list[float], constrained-float ...)
    rest = [p for p in rest if (p.isidentifier() and p not in _TYPE_TAGS) or p.isdigit()]
    return label, rest, model


def _suggest_list(name: str, valid: list[str]) -> str:
    return f"{_suggest(name, valid)}; valid: {', '.join(valid)}"


def _suggest(name: str, valid: list[str]) -> str:
    close = suggest(name, valid, n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _describe_error(err: Mapping[str, Any], data: Mapping[str, Any]) -> tuple[str, str]:
    loc = tuple(err.get("loc", ()))
    kind = err.get("type", "")
    if kind == "extra_forbidden":
        table, rest, model = _walk(loc[:-1], data)
        name = str(loc[-1])
        if not table:
            valid = list(ScenarioSpec.model_fields)
            return "", f"unknown table or key {echo(name)}{_suggest_list(name, valid)}"
        problem = f"unknown key {echo(name)}"
        if model is not None and not rest:
            problem += _suggest_list(name, list(model.model_fields)).replace(
                "; valid:", "; valid keys:"
            )
        return table, problem
    table, rest, _ = _walk(loc, data)
    key = f"key {echo('.'.join(rest))}" if rest else ""
    if kind == "missing":
        return table, f"missing {key}" if key else "missing table"
    msg = str(err.get("msg", "invalid"))
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    got = err.get("input")
    shown = "" if isinstance(got, dict) else f" (got {echo(got)})"
    where = f"{key}: " if key else ""
    return table, f"{where}{msg}{shown}"


def _field_of(err: Mapping[str, Any]) -> tuple[Any, ...]:
    """An error's location up to the first union-member tag (the field that failed)."""
    out = []
    for part in err.get("loc", ()):
        if isinstance(part, str) and (not part.isidentifier() or part in _TYPE_TAGS):
            break
        out.append(part)
    return tuple(out)


def _error_rank(err: Mapping[str, Any]) -> int:
    """Which of pydantic's errors to report first.

    An unknown key explains a "missing" one (a typo): it comes first. A number-or-range key
    given a list fails as "not a number" too (the other member of the union): the range's own
    problem (low > high, a value out of bounds) comes before that. Likewise a key taking a list
    or a table (``locked_joints``) given a table: the table's problem (a NaN value) first.
    """
    if err.get("type") == "extra_forbidden":
        return 0
    kind = str(err.get("type", ""))
    if kind.endswith("_type") and isinstance(err.get("input"), list):
        return 2
    if kind == "list_type" and isinstance(err.get("input"), dict):
        return 2  # a table given where a list or a table fits: the table's own problem first
    return 1


def validate_spec(data: Mapping[str, Any], path: str = "<dict>") -> ScenarioSpec:
    """Validate a parsed spec mapping.

    Raises:
        SpecError: Naming ``path``, the table and the key of the first problem (also for
            tables and arrays nested deeper than :data:`MAX_SPEC_NESTING`).
        InvalidArgument: ``data`` is not a mapping or ``path`` not a str.
    """
    from .errors import InvalidArgument, SpecError

    if not isinstance(data, Mapping):
        raise InvalidArgument("data", "a mapping shaped like the TOML spec", data)
    _validate.string(path, "path")
    depth = _nesting(data)
    if depth > MAX_SPEC_NESTING:
        raise SpecError(
            path,
            "",
            f"tables and arrays are nested more than {MAX_SPEC_NESTING} deep; a spec needs 4",
        )
    _check_constraint_tables(data, path)
    try:
        return ScenarioSpec.model_validate(dict(data))
    except ValidationError as exc:
        errs = sorted(exc.errors(), key=_error_rank)
        table, problem = _describe_error(errs[0], data)
        places = {_field_of(e) for e in errs}  # the members of a union fail together: one
        more = f" (+{len(places) - 1} more problems)" if len(places) > 1 else ""
        raise SpecError(path, table, problem + more) from exc


def _check_constraint_tables(data: Mapping[str, Any], path: str) -> None:
    """Validate each ``[[constraint]]``'s surface keys with its kind's model (the registry's).

    Raises:
        SpecError: Naming the table (``[[constraint]] #i``) and the key.
    """
    from .errors import InvalidConstraint, SpecError
    from .surfaces import registered_kinds, surface_kind

    tables = data.get("constraint")
    if not isinstance(tables, list):
        return
    for i, item in enumerate(tables):
        where = f"[[constraint]] #{i + 1}"
        if not isinstance(item, Mapping):
            continue
        valid = ", ".join(k.name for k in registered_kinds())
        if "surface" not in item:
            raise SpecError(path, where, f"missing key 'surface' ({valid})")
        name = item["surface"]
        if not isinstance(name, str):
            raise SpecError(path, where, f"key 'surface' must be a string ({valid})")
        try:
            kind = surface_kind(name)
        except InvalidConstraint as exc:
            raise SpecError(path, where, str(exc)) from exc
        if item.get("bilateral") is False and kind.rows > 1:
            raise SpecError(
                path,
                where,
                f"bilateral = false: a {echo(name)} surface has {kind.rows} rows (a ring, a rail "
                "or a point), which hold both ways; only one-row surfaces can be unilateral "
                "contacts: remove the key",
            )
        own_axis = "axis" in kind.keys.model_fields
        _check_tool_keys(item, kind, own_axis, path, where)
        keys = {
            k: v
            for k, v in item.items()
            if k not in CONSTRAINT_KEYS and not (k == "axis" and not own_axis)
        }
        try:
            kind.keys.model_validate(keys)
        except ValidationError as exc:
            errs = sorted(exc.errors(), key=lambda e: e["type"] != "extra_forbidden")
            err = errs[0]
            loc = [str(x) for x in err.get("loc", ()) if not isinstance(x, int)]
            key = loc[0] if loc else ""
            if err.get("type") == "extra_forbidden":
                fields = [
                    *CONSTRAINT_KEYS,
                    *([] if own_axis else ["axis"]),
                    *kind.keys.model_fields,
                ]
                problem = f"unknown key {echo(key)} for surface {echo(name)}" + _suggest_list(
                    key, fields
                ).replace("; valid:", "; valid keys:")
            elif err.get("type") == "missing":
                needs = ", ".join(kind.keys.model_fields)
                problem = f"missing key {echo(key)} (surface {echo(name)} needs {needs})"
            else:
                msg = str(err.get("msg", "invalid")).removeprefix("Value error, ")
                got = err.get("input")
                shown = "" if isinstance(got, dict) else f" (got {echo(got)})"
                problem = f"key {echo(key)}: {msg}{shown}" if key else f"{msg}"
            more = f" (+{len(errs) - 1} more problems)" if len(errs) > 1 else ""
            raise SpecError(path, where, problem + more) from exc


def _three_numbers(value: Any) -> bool:
    return (
        isinstance(value, list)
        and len(value) == 3
        and all(isinstance(x, int | float) and not isinstance(x, bool) for x in value)
        and all(math.isfinite(x) for x in value)
    )


def _check_tool_keys(
    item: Mapping[str, Any], kind: Any, own_axis: bool, path: str, where: str
) -> None:
    """Check a ``[[constraint]]``'s ``offset`` and tool axis (``axis`` or ``tool_axis``).

    Raises:
        SpecError: Not 3 finite numbers, a zero axis, the axis given twice, an axis on a
            kind with no single normal, or an offset on a kind of the frame's rotation (naming
            the table and the key).
    """
    from .errors import SpecError

    if "offset" in item and not _three_numbers(item["offset"]):
        raise SpecError(
            path,
            where,
            "key 'offset': the tool point needs 3 finite numbers [m] in the frame's axes, e.g. "
            f"[0.0, 0.0, 0.1] (got {echo(item['offset'])})",
        )
    if "offset" in item and kind.rotation and any(float(x) != 0.0 for x in item["offset"]):
        raise SpecError(
            path,
            where,
            f"key 'offset': {kind.name!r} holds the frame's rotation, which no tool point "
            "changes; drop the offset (or give it to the frame's surface constraint)",
        )
    names = ["tool_axis"] if own_axis else ["axis", "tool_axis"]
    given = [k for k in names if k in item]
    if not given:
        return
    if len(given) > 1:
        raise SpecError(
            path, where, "the tool axis is given twice ('axis' and 'tool_axis'): keep one"
        )
    key = given[0]
    value = item[key]
    if not _three_numbers(value):
        raise SpecError(
            path,
            where,
            f"key {key!r}: the tool axis needs 3 finite numbers, a direction in the frame's axes, "
            f"e.g. [0.0, 0.0, 1.0] (got {echo(value)})",
        )
    if math.sqrt(sum(float(x) ** 2 for x in value)) < 1e-12:
        raise SpecError(
            path,
            where,
            f"key {key!r}: the tool axis is the zero vector; give a direction in the frame's axes, "
            "e.g. [0.0, 0.0, 1.0]",
        )
    if kind.rotation or kind.rows != 1:
        what = (
            "holds the frame's rotation itself (its own axis and direction)"
            if kind.rotation
            else f"has {kind.rows} rows and no single normal"
        )
        raise SpecError(
            path,
            where,
            f"key {key!r}: a tool axis needs a surface with one normal (plane, sphere, cylinder "
            f"or a registered one-row kind); {kind.name!r} {what}",
        )


def _nesting(data: Any) -> int:
    """Depth of nested mappings and lists (iterative: a hostile depth cannot overflow)."""
    deepest = 0
    stack: list[tuple[Any, int]] = [(data, 0)]
    while stack:
        node, level = stack.pop()
        if isinstance(node, Mapping):
            children: Any = node.values()
        elif isinstance(node, list | tuple):
            children = node
        else:
            continue
        deepest = max(deepest, level + 1)
        if deepest > MAX_SPEC_NESTING:
            break
        stack.extend((child, level + 1) for child in children)
    return deepest


def read_spec(path: str | Path) -> tuple[ScenarioSpec, Path]:
    """Read and validate a spec file; return it and the folder it lives in.

    Raises:
        SpecError: Missing, unreadable or too large file (or a path too long for the
            operating system), malformed or too deeply nested TOML, or invalid content.
        InvalidArgument: ``path`` is not a str or os.PathLike.
    """
    from .errors import SpecError, os_problem

    p = _validate.path(path, "path")
    try:
        if not p.is_file():
            raise SpecError(str(p), "", "file not found; give the path of a scenario .toml")
        size = p.stat().st_size
        if size > MAX_SPEC_BYTES:
            raise SpecError(
                str(p), "", f"file is {size} bytes, more than the {MAX_SPEC_BYTES} a spec may have"
            )
        raw = p.read_bytes()
        data = tomllib.loads(raw.decode("utf-8"))
    except OSError as exc:
        raise SpecError(str(p), "", os_problem(exc, str(p))) from exc
    except UnicodeDecodeError as exc:
        raise SpecError(str(p), "", f"not UTF-8 text ({exc})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(str(p), "", f"malformed TOML: {exc}") from exc
    except RecursionError as exc:
        raise SpecError(
            str(p),
            "",
            f"tables or arrays are nested too deep to parse; a spec needs 4 levels "
            f"(at most {MAX_SPEC_NESTING})",
        ) from exc
    return validate_spec(data, str(p)), p.resolve().parent


__all__ = [
    "CONSTRAINT_KEYS",
    "MAX_ALPHA",
    "MAX_BAUMGARTE",
    "MAX_DESCRIPTION",
    "MAX_DISTURBANCE",
    "MAX_GRAVITY",
    "MAX_MASS",
    "MAX_NAMES",
    "MAX_PATH",
    "MAX_SPEC_BYTES",
    "MAX_SPEC_NESTING",
    "MIN_RATE",
    "TRAJECTORY_KEYS",
    "ComputedTorqueSpec",
    "ConstraintSpec",
    "ControllerSpec",
    "DisturbanceSpec",
    "InitialSpec",
    "LinkSpec",
    "NoiseSpec",
    "PartitionSpec",
    "PayloadSpec",
    "PlantSpec",
    "RobotSpec",
    "RobustSpec",
    "ScenarioSpec",
    "SimulationSpec",
    "TrajectorySpec",
    "TwoLinkSpec",
    "read_spec",
    "validate_spec",
]
