"""``constrained-control inspect``: what a scenario's model looks like at its start state."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from .scenario import Scenario
from .verify import compare_with_kkt, skew_residual, tangent_velocity


@dataclass(frozen=True)
class Inspection:
    """The inspection of a scenario at its start configuration q0.

    Attributes:
        robot: Robot name.
        nv: Number of joints.
        joints: Joint names in Pinocchio order.
        locked_joints: Locked joint names.
        m: Constraint rows.
        constraints: ``"frame: kind"`` of each constraint (with its tool ``offset`` [m] and
            ``axis`` when given).
        row_labels: One label per row (``"tool0: plane axis[0]"`` for a tool axis's rows).
        row_units: The unit of each row's λ: ``"N"`` (a surface row), ``"N m"`` (a tool
            axis's or an orientation's row).
        force_coordinates: Joint names of q1.
        position_coordinates: Joint names of q2.
        partition_fixed: Whether the user fixed the partition.
        cond_J1: Exact 2-norm condition number of J1.
        partition_condition: ‖J‖_F ‖J1⁻¹‖_F (what re-partitioning watches).
        q0: Start configuration (nv,) [rad or m].
        phi_max: max |Φ(q0)| [m; dimensionless on rows of the rotation].
        M2_eigenvalues: Eigenvalues of M2*(q0) (n − m,) [kg m²].
        skew_residual: Relative residual of Ṁ2* − 2C2* skew-symmetry at a seeded tangent velocity.
        holding_force: λ (m,) [N, or N m on rows of the rotation] at rest with τ = 0 (a limp
            robot released on the surface).
        kkt_qdd_error: Relative difference of q̈ from ``forward`` and a full-space KKT solve.
        kkt_lambda_error: The same for λ.
    """

    robot: str
    nv: int
    joints: list[str]
    locked_joints: list[str]
    m: int
    constraints: list[str]
    row_labels: list[str]
    row_units: list[str]
    force_coordinates: list[str]
    position_coordinates: list[str]
    partition_fixed: bool
    cond_J1: float
    partition_condition: float
    q0: list[float]
    phi_max: float
    M2_eigenvalues: list[float]
    skew_residual: float
    holding_force: list[float]
    kkt_qdd_error: float
    kkt_lambda_error: float

    def to_dict(self) -> dict[str, Any]:
        """A JSON-friendly dict."""
        return asdict(self)

    def format(self) -> str:
        """Human-readable multi-line report."""
        f = np.format_float_scientific
        mixed = any(u != "N" for u in self.row_units)
        phi_unit = "(m; dimensionless rotation rows)" if mixed else "m"
        lines = [
            f"robot        {self.robot}: nv = {self.nv}, joints {', '.join(self.joints)}",
            f"locked       {', '.join(self.locked_joints) or '(none)'}",
            f"constraints  m = {self.m}: {'; '.join(self.constraints)}",
            "rows         "
            + "; ".join(f"{r} [{u}]" for r, u in zip(self.row_labels, self.row_units, strict=True)),
            f"partition    force q1 = {self.force_coordinates}, position q2 = "
            f"{self.position_coordinates} ({'fixed' if self.partition_fixed else 'automatic'})",
            f"             cond(J1) = {self.cond_J1:.4g}, ||J||_F ||J1^-1||_F = "
            f"{self.partition_condition:.4g}",
            "at q0        " + np.array2string(np.array(self.q0), precision=4),
            f"  |Phi|      {f(self.phi_max, precision=2)} {phi_unit}",
            "  eig(M2*)   " + np.array2string(np.array(self.M2_eigenvalues), precision=4),
            f"  skew       |N + N^T| / scale = {f(self.skew_residual, precision=2)}"
            "  (N = dM2*/dt - 2 C2*, Property 3)",
            "  lambda     "
            + np.array2string(np.array(self.holding_force), precision=4)
            + f" {_units(self.row_units)} at rest with tau = 0",
            f"  vs KKT     qdd rel. err {f(self.kkt_qdd_error, precision=2)}, "
            f"lambda rel. err {f(self.kkt_lambda_error, precision=2)}",
        ]
        return "\n".join(lines)


def inspect_scenario(scenario: Scenario, seed: int = 0) -> Inspection:
    """Inspect a scenario at its start configuration (see :class:`Inspection`)."""
    dyn = scenario.dynamics
    q0 = scenario.q0
    rest = dyn.compute(q0)
    part = rest.partition
    rng = np.random.default_rng(seed)
    xdot2 = rng.normal(size=dyn.n - dyn.m)
    v = tangent_velocity(dyn, q0, xdot2)
    moving = dyn.compute(q0, v)
    tau = rng.normal(size=dyn.n) + rest.G
    e_qdd, e_lam = compare_with_kkt(dyn, moving, tau)
    hold = dyn.forward_from_terms(rest, np.zeros(dyn.n)).lam
    return Inspection(
        robot=scenario.robot.name,
        nv=scenario.robot.nv,
        joints=scenario.robot.joint_names,
        locked_joints=list(scenario.robot.locked_joints),
        m=dyn.m,
        constraints=scenario.constraint.labels,
        row_labels=scenario.constraint.row_labels,
        row_units=scenario.constraint.row_units,
        force_coordinates=part.force_names,
        position_coordinates=part.position_names,
        partition_fixed=part.fixed,
        cond_J1=float(np.linalg.cond(rest.J1)),
        partition_condition=rest.cond_J1,
        q0=[float(x) for x in q0],
        phi_max=float(np.max(np.abs(rest.constraint.phi))),
        M2_eigenvalues=[float(x) for x in np.linalg.eigvalsh(rest.M2)],
        skew_residual=skew_residual(dyn, q0, xdot2),
        holding_force=[float(x) for x in hold],
        kkt_qdd_error=e_qdd,
        kkt_lambda_error=e_lam,
    )


def _units(units: list[str]) -> str:
    """``"N"`` when every row is a force, else the units row by row (``"[N, N m, N m]"``)."""
    if all(u == "N" for u in units):
        return "N"
    return "[" + ", ".join(units) + "]"


__all__ = [
    "Inspection",
    "inspect_scenario",
]
