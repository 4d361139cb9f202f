"""Scenario specs: TOML files describing a robot, its constraints and (later) the task.

The format (README "Scenario spec"): a ``[robot]`` table (``example`` or ``urdf``,
``locked_joints``, ``gravity``, ``package_dirs``), one ``[[constraint]]`` table per constraint
(``frame``, ``surface`` and that surface's keys), an optional ``[partition]`` with
``force_coordinates`` and an optional ``[initial]`` configuration. The file is parsed with
:mod:`tomllib` and validated with pydantic: unknown keys, wrong types, wrong vector lengths
and non-finite numbers are errors that name the file, the table and the key. Spec text is
data only; nothing in it is evaluated.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

_CONFIG = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True, frozen=True)

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
PositiveFloat = Annotated[float, Field(gt=0.0)]


def _nonzero(v: list[float], what: str) -> list[float]:
    if math.sqrt(sum(x * x for x in v)) < 1e-12:
        raise ValueError(f"the {what} is the zero vector; give a nonzero direction")
    return v


class RobotSpec(BaseModel):
    """``[robot]``: where the model comes from."""

    model_config = _CONFIG
    example: str | None = None
    urdf: str | None = None
    locked_joints: list[str] = []
    gravity: Vec3 | None = None
    package_dirs: list[str] = []

    @model_validator(mode="after")
    def _one_source(self) -> RobotSpec:
        if (self.example is None) == (self.urdf is None):
            raise ValueError("give exactly one of 'example' and 'urdf'")
        return self


class _ConstraintBase(BaseModel):
    model_config = _CONFIG
    frame: str


class PlaneSpec(_ConstraintBase):
    """``surface = "plane"``: ``point``, ``normal``."""

    surface: Literal["plane"]
    point: Vec3
    normal: Vec3

    @field_validator("normal")
    @classmethod
    def _n(cls, v: list[float]) -> list[float]:
        return _nonzero(v, "normal")


class SphereSpec(_ConstraintBase):
    """``surface = "sphere"``: ``center``, ``radius``."""

    surface: Literal["sphere"]
    center: Vec3
    radius: PositiveFloat


class CylinderSpec(_ConstraintBase):
    """``surface = "cylinder"``: ``center``, ``axis``, ``radius``."""

    surface: Literal["cylinder"]
    center: Vec3
    axis: Vec3
    radius: PositiveFloat

    @field_validator("axis")
    @classmethod
    def _a(cls, v: list[float]) -> list[float]:
        return _nonzero(v, "axis")


class CircleSpec(_ConstraintBase):
    """``surface = "circle"``: ``center``, ``normal``, ``radius``."""

    surface: Literal["circle"]
    center: Vec3
    normal: Vec3
    radius: PositiveFloat

    @field_validator("normal")
    @classmethod
    def _n(cls, v: list[float]) -> list[float]:
        return _nonzero(v, "normal")


class LineSpec(_ConstraintBase):
    """``surface = "line"``: ``point``, ``direction``."""

    surface: Literal["line"]
    point: Vec3
    direction: Vec3

    @field_validator("direction")
    @classmethod
    def _d(cls, v: list[float]) -> list[float]:
        return _nonzero(v, "direction")


class PointSpec(_ConstraintBase):
    """``surface = "point"``: ``point``."""

    surface: Literal["point"]
    point: Vec3


ConstraintSpec = Annotated[
    PlaneSpec | SphereSpec | CylinderSpec | CircleSpec | LineSpec | PointSpec,
    Field(discriminator="surface"),
]


class PartitionSpec(BaseModel):
    """``[partition]``: the force coordinates q1, by joint name."""

    model_config = _CONFIG
    force_coordinates: list[str] | None = None


class InitialSpec(BaseModel):
    """``[initial]``: the start configuration (projected onto the manifold).

    Either ``q`` (all nq values in Pinocchio order) or ``joints`` (a table of joint name →
    value; the others at zero).
    """

    model_config = _CONFIG
    q: list[float] | None = None
    joints: dict[str, float] | None = None

    @model_validator(mode="after")
    def _one(self) -> InitialSpec:
        if self.q is not None and self.joints is not None:
            raise ValueError("give 'q' or 'joints', not both")
        return self


class ScenarioSpec(BaseModel):
    """The whole validated spec."""

    model_config = _CONFIG
    name: str | None = None
    description: str | None = None
    robot: RobotSpec
    constraint: list[ConstraintSpec] = Field(min_length=1)
    partition: PartitionSpec = PartitionSpec()
    initial: InitialSpec = InitialSpec()


_TABLE_STYLE = {"constraint": "[[constraint]]"}


def _format_location(loc: tuple[Any, ...], data: Mapping[str, Any]) -> tuple[str, str]:
    """Turn a pydantic error location into ('[[constraint]] #2', "key 'radius'")."""
    parts = list(loc)
    if not parts:
        return "", ""
    head = str(parts.pop(0))
    table = _TABLE_STYLE.get(head, f"[{head}]")
    if head == "constraint" and parts and isinstance(parts[0], int):
        idx = parts.pop(0)
        table = f"[[constraint]] #{idx + 1}"
        surface = None
        items = data.get("constraint")
        if isinstance(items, list) and idx < len(items) and isinstance(items[idx], dict):
            surface = items[idx].get("surface")
        if parts and parts[0] == surface:
            parts.pop(0)
    if not parts:
        if head not in _TABLE_STYLE and head not in ScenarioSpec.model_fields:
            return "", f"unknown table [{head}]"
        return table, ""
    key = ".".join(str(p) for p in parts)
    return table, f"key {key!r}"


def _suggest(name: str, valid: list[str]) -> str:
    close = difflib.get_close_matches(name, valid, n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _describe_error(err: Mapping[str, Any], data: Mapping[str, Any]) -> tuple[str, str]:
    loc = tuple(err.get("loc", ()))
    table, key = _format_location(loc, data)
    kind = err.get("type", "")
    if kind == "extra_forbidden":
        name = str(loc[-1])
        valid: list[str] = []
        if len(loc) == 1:
            valid = list(ScenarioSpec.model_fields)
            return (
                "",
                f"unknown table or key {name!r}{_suggest(name, valid)}; valid: {', '.join(valid)}",
            )
        problem = f"unknown key {name!r}"
        model = _model_at(loc[:-1], data)
        if model is not None:
            valid = [k for k in model.model_fields]
            problem += f"{_suggest(name, valid)}; valid keys: {', '.join(valid)}"
        return table, problem
    if kind == "missing":
        return table, f"missing {key}"
    if kind == "union_tag_invalid":
        ctx = err.get("ctx", {})
        return table, (
            f"unknown surface {ctx.get('tag')!r}; valid surfaces: {ctx.get('expected_tags', '')}"
        )
    if kind == "union_tag_not_found":
        return table, "missing key 'surface' (plane, sphere, cylinder, circle, line or point)"
    msg = str(err.get("msg", "invalid"))
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    got = err.get("input")
    shown = "" if isinstance(got, dict) else f" (got {got!r})"
    where = f"{key}: " if key else ""
    return table, f"{where}{msg}{shown}"


def _model_at(loc: tuple[Any, ...], data: Mapping[str, Any]) -> type[BaseModel] | None:
    if not loc:
        return ScenarioSpec
    head = loc[0]
    if head == "constraint" and len(loc) >= 2 and isinstance(loc[1], int):
        items = data.get("constraint", [])
        surface = items[loc[1]].get("surface") if loc[1] < len(items) else None
        by_tag: dict[str, type[BaseModel]] = {
            "plane": PlaneSpec,
            "sphere": SphereSpec,
            "cylinder": CylinderSpec,
            "circle": CircleSpec,
            "line": LineSpec,
            "point": PointSpec,
        }
        return by_tag.get(str(surface))
    field = ScenarioSpec.model_fields.get(str(head))
    ann = field.annotation if field else None
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    return None


def validate_spec(data: Mapping[str, Any], path: str = "<dict>") -> ScenarioSpec:
    """Validate a parsed spec mapping.

    Raises:
        SpecError: Naming ``path``, the table and the key of the first problem.
    """
    from .errors import SpecError

    try:
        return ScenarioSpec.model_validate(dict(data))
    except ValidationError as exc:
        # an unknown key explains a "missing" one (a typo): report it first
        errs = sorted(exc.errors(), key=lambda e: e["type"] != "extra_forbidden")
        table, problem = _describe_error(errs[0], data)
        more = f" (+{len(errs) - 1} more problems)" if len(errs) > 1 else ""
        raise SpecError(path, table, problem + more) from exc


def read_spec(path: str | Path) -> tuple[ScenarioSpec, Path]:
    """Read and validate a spec file; return it and the folder it lives in.

    Raises:
        SpecError: Missing file, malformed TOML or invalid content.
    """
    from .errors import SpecError

    p = Path(path)
    if not p.is_file():
        raise SpecError(str(p), "", "file not found; give the path of a scenario .toml")
    try:
        raw = p.read_bytes()
        data = tomllib.loads(raw.decode("utf-8"))
    except OSError as exc:
        raise SpecError(str(p), "", f"cannot read it ({exc})") from exc
    except UnicodeDecodeError as exc:
        raise SpecError(str(p), "", f"not UTF-8 text ({exc})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(str(p), "", f"malformed TOML: {exc}") from exc
    return validate_spec(data, str(p)), p.resolve().parent
