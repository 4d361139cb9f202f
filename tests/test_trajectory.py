"""Joint-space waypoints start where the run starts (trajectory.make_motion): a first waypoint
away from x2(0) is refused in one line naming the coordinate, its value and x2(0); with
``relative = true`` the points are offsets from x2(0)."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from constrained_control.errors import InvalidTrajectory, SpecError
from constrained_control.experiment import build_reference
from constrained_control.scenario import Scenario
from constrained_control.spec import validate_spec
from constrained_control.trajectory import WAYPOINT_START_TOLERANCE, make_motion

ROBOTS = Path(__file__).resolve().parents[1] / "robots"
UR5 = ROBOTS / "ur5_sphere.toml"


def test_first_waypoint_must_be_x2_at_the_start() -> None:
    x20 = np.array([0.0, 1.2])
    pts = [[0.0, 0.0], [0.3, 1.0]]
    with pytest.raises(InvalidTrajectory) as exc:
        make_motion("waypoints", 2, x20, times=[0.0, 2.0], points=pts, names=["j1", "j2"])
    text = str(exc.value)
    assert "j2 at 0" in text and "x2(0) = 1.2" in text and "relative = true" in text
    assert "\n" not in text
    # within the tolerance: accepted, and the spline starts at the given point
    ok = [[0.0, 1.2 + 0.9 * WAYPOINT_START_TOLERANCE], [0.3, 1.0]]
    m = make_motion("waypoints", 2, x20, times=[0.0, 2.0], points=ok)
    np.testing.assert_allclose(m.sample(0.0).x, ok[0], atol=1e-15)
    bad = [[0.0, 1.2 + 1.1 * WAYPOINT_START_TOLERANCE], [0.3, 1.0]]
    with pytest.raises(InvalidTrajectory, match=r"x2\[1\]"):
        make_motion("waypoints", 2, x20, times=[0.0, 2.0], points=bad)


def test_relative_waypoints_are_offsets_from_x2_at_the_start() -> None:
    x20 = np.array([0.0, 1.2])
    m = make_motion(
        "waypoints", 2, x20, times=[0.0, 1.0, 2.0], points=[[0, 0], [0.1, -0.2], [0, 0.3]],
        relative=True,
    )  # fmt: skip
    np.testing.assert_allclose(m.sample(0.0).x, x20, atol=1e-15)
    np.testing.assert_allclose(m.sample(1.0).x, [0.1, 1.0], atol=1e-12)
    np.testing.assert_allclose(m.sample(5.0).x, [0.0, 1.5], atol=1e-12)  # held, at rest
    assert np.all(m.sample(5.0).xd == 0.0)
    with pytest.raises(InvalidTrajectory, match=r"by 0.5 from x2\(0\) = 1.2"):
        make_motion(
            "waypoints", 2, x20, times=[0.0, 1.0], points=[[0, 0.5], [0, 0]], relative=True,
            names=["a", "b"],
        )  # fmt: skip


def ur5_with(trajectory: dict[str, Any]) -> dict[str, Any]:
    d = tomllib.loads(UR5.read_text(encoding="utf-8"))
    d["trajectory"] = trajectory
    return d


def test_spec_waypoints_away_from_the_start_are_refused() -> None:
    """The issue's case, on the UR5: points = [[0, ...], ...] while x2(0) is [0, 1.5, −1.9,
    −1.57, 0] (elbow_joint = 1.5): refused before the run, naming elbow_joint and 1.5."""
    d = ur5_with({"kind": "waypoints", "times": [0.0, 2.0], "points": [[0.0] * 5, [0.1] * 5]})
    s = Scenario.from_spec(validate_spec(d), UR5.parent, UR5)
    with pytest.raises(SpecError) as exc:
        build_reference(s)
    text = str(exc.value)
    assert "[trajectory]" in text and "wrist_1_joint at 0" in text and "x2(0) = -1.9" in text


def test_spec_relative_waypoints_start_at_x2() -> None:
    d = ur5_with(
        {"kind": "waypoints", "times": [0.0, 2.0], "points": [[0.0] * 5, [0.1] * 5],
         "relative": True}
    )  # fmt: skip
    s = Scenario.from_spec(validate_spec(d), UR5.parent, UR5)
    ref = build_reference(s)
    part = s.dynamics.partition
    assert part is not None
    x20 = s.q0.take(part.p_idx)
    np.testing.assert_allclose(ref.motion.sample(0.0).x, x20, atol=1e-15)
    np.testing.assert_allclose(ref.motion.sample(2.0).x, x20 + 0.1, atol=1e-12)


@pytest.mark.parametrize(
    ("trajectory", "match"),
    [
        ({"kind": "cosine", "relative": True}, "'relative' is not used"),
        ({"kind": "waypoints", "times": [0, 1], "points": [[0], [1]], "start": [0.0]},
         "drop 'start'"),
        ({"space": "task", "kind": "circle", "center": [0, 0, 0], "radius": 0.1, "period": 1.0,
          "relative": True}, "'relative' is not used"),
    ],
)  # fmt: skip
def test_relative_and_start_only_where_they_mean_something(
    trajectory: dict[str, Any], match: str
) -> None:
    with pytest.raises(SpecError, match=match):
        validate_spec(ur5_with(trajectory))


def test_tolerance_passes_what_inspect_prints() -> None:
    """inspect prints q0 to 4 decimals: −1.5708 for −π/2 is 3.7e-6 off, within 1e-3."""
    assert abs(-1.5708 + math.pi / 2) < WAYPOINT_START_TOLERANCE
