"""From a scenario spec to a closed-loop run: reference, controller, truth plant, settings.

:func:`build_experiment` composes the stages (each usable alone) from the spec's
``[trajectory]``, ``[controller]``, ``[plant]``, ``[disturbance]``, ``[noise]`` and
``[simulation]`` tables; :func:`run_experiment` runs it and writes every output.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .control.bounds import RegressorBound
from .control.controller import ComputedTorqueController, MnifController
from .control.gains import RiccatiGains, gains_from_paper, solve_riccati
from .control.robust import BoundaryLayer, RobustTerm
from .errors import ConstrainedControlError, SpecError
from .outputs.budget import check_run_budget
from .robot import robot_from_urdf_text
from .scenario import Scenario, load_scenario
from .simulation.perturb import (
    LinkOverride,
    Payload,
    Uncertainty,
    parameter_bounds,
    perturb_urdf,
    two_link_parameters,
)
from .simulation.plant import Disturbance, MeasurementNoise, TruthPlant
from .simulation.simulate import SimulationResult, SimulationSettings, simulate
from .spec import ControllerSpec, ScenarioSpec
from .trajectory import ForceProfile, MotionReference, TaskReference, make_motion

if TYPE_CHECKING:
    from .task import TaskPlan

CONTROLLER_KINDS = ("mnif", "optimal", "computed_torque")


@dataclass(eq=False)
class Experiment:
    """Everything a closed-loop run needs.

    Attributes:
        scenario: The nominal scenario (the controller's model).
        reference: x2d(t), λd(t).
        controller: The controller (nominal model only).
        plant: The truth plant.
        plant_urdf: The truth plant's URDF text (written as ``plant.urdf``).
        settings: Simulation settings.
        noise: Measurement noise (None when off).
        description: A JSON-friendly summary of the choices made.
        task: The task-space path plan (``[trajectory] space = "task"``), or None.
    """

    scenario: Scenario
    reference: TaskReference
    controller: MnifController | ComputedTorqueController
    plant: TruthPlant
    plant_urdf: str
    settings: SimulationSettings
    noise: MeasurementNoise | None
    description: dict[str, Any]
    task: TaskPlan | None = None

    def run(self, progress: Any = None, on_tick: Any = None) -> SimulationResult:
        """Simulate from the scenario's start configuration, at rest.

        A task-space run's log gets the desired and actual tool points (``p_d``, ``p_tool``)
        and, with a tool axis, ``axis_error`` (:meth:`~constrained_control.task.TaskPlan.annotate`).
        """
        result = simulate(
            self.plant,
            self.controller,
            self.scenario.q0,
            None,
            self.settings,
            self.noise,
            progress=progress,
            on_tick=on_tick,
        )
        if self.task is not None:
            self.task.annotate(result.log)
        return result

    def scene(self) -> Any:
        """The meshcat :class:`~constrained_control.viz.scene.TaskScene` of this task."""
        from .viz.scene import TaskScene

        return TaskScene(
            self.scenario.robot,
            self.scenario.dynamics,
            self.scenario.constraint.constraints,
            self.scenario.q0,
            self.reference,
            self.settings.duration,
        )


def _spec_of(scenario: Scenario) -> ScenarioSpec:
    if scenario.spec is None:
        raise SpecError("<python>", "", "the scenario has no spec; build the stages directly")
    return scenario.spec


def is_task_space(scenario: Scenario) -> bool:
    """Whether the scenario's ``[trajectory]`` is a path in world terms (``space = "task"``)."""
    tr = scenario.spec.trajectory if scenario.spec is not None else None
    return tr is not None and tr.space == "task"


def plan_task_path(scenario: Scenario) -> TaskPlan | None:
    """The hook of task-space paths: plan ``[trajectory] space = "task"`` (None otherwise).

    Sets ``scenario.q0`` to the path's start configuration and the partition to the one used
    for x2d(t) (:func:`constrained_control.task.plan_task`); call it before the partition is
    frozen.
    """
    if not is_task_space(scenario):
        return None
    from .task import plan_from_spec

    return plan_from_spec(scenario)


def build_reference(scenario: Scenario, task: TaskPlan | None = None) -> TaskReference:
    """The task reference from ``[trajectory]`` (at rest at x2(q0) with λd = 0 when absent).

    For ``space = "task"`` the motion is the plan's x2d(t) (planned here when ``task`` is None).
    """
    if task is None and is_task_space(scenario):
        task = plan_task_path(scenario)
    spec = _spec_of(scenario)
    dyn = scenario.dynamics
    part = dyn.ensure_partition(scenario.q0)
    p, m = dyn.n - dyn.m, dyn.m
    x20 = scenario.q0.take(part.p_idx)
    tr = spec.trajectory
    where = str(scenario.path or "<dict>")
    motion: MotionReference
    try:
        if tr is None:
            motion = make_motion("cosine", p, x20)
            force = ForceProfile(np.zeros(m))
        else:
            if task is not None:
                motion = task.motion
            else:
                start = np.asarray(tr.start, dtype=float) if tr.start is not None else x20
                motion = make_motion(
                    tr.kind,
                    p,
                    start,
                    amplitude=tr.amplitude,
                    omega=tr.omega,
                    phase=tr.phase,
                    times=tr.times,
                    points=tr.points,
                )
            value = np.asarray(tr.force, dtype=float)
            if value.ndim == 0:  # on the surface rows; 0 N m on a tool axis's, an orientation's
                value = scenario.constraint.broadcast_force(float(value))
            value = value.reshape(-1)
            if value.shape != (m,):
                raise SpecError(
                    where, "[trajectory]", f"key 'force' needs {m} values (one per row)"
                )
            force = ForceProfile(value, tr.force_ramp)
    except SpecError:
        raise
    except ConstrainedControlError as exc:
        raise SpecError(where, "[trajectory]", str(exc)) from exc
    return TaskReference(motion, force)


def build_gains(
    spec: ControllerSpec, p: int, where: str = "<dict>", M2: np.ndarray | None = None
) -> RiccatiGains:
    """Riccati gains from ``[controller]`` (paper form or weights); the paper's by default.

    ``M2`` is M2*(q0), needed for ``Rinv = "inertia"``.
    """
    try:
        if spec.Q is not None and spec.R is not None:
            R = np.asarray(spec.R, dtype=float)
            R = np.eye(p) * float(R) if R.ndim == 0 else (np.diag(R) if R.ndim == 1 else R)
            return solve_riccati(np.asarray(spec.Q, dtype=float), R)
        alpha = spec.alpha if spec.alpha is not None else 1.0
        Gamma = spec.Gamma if spec.Gamma is not None else 5.0
        Rinv: Any = spec.Rinv if spec.Rinv is not None else 20.0
        if isinstance(Rinv, str):
            if M2 is None:
                raise SpecError(where, "[controller]", "Rinv = 'inertia' needs M2*(q0)")
            Rinv = spec.bandwidth * 0.5 * (M2 + M2.T)
        return gains_from_paper(alpha, Gamma, Rinv, spec.K, p=p)
    except ConstrainedControlError as exc:
        _add_context(exc, where, "[controller]")
        raise


def check_reference(
    scenario: Scenario, reference: TaskReference, duration: float, samples: int = 200
) -> float:
    """Walk Ω(x2d(t)) over the run and return the worst partition conditioning met.

    The controller's partition is fixed for the run (x2 must keep its meaning), so a desired
    motion that leaves the reachable manifold, or drives J1 singular, is refused before the
    run rather than found as a divergence.

    Raises:
        InfeasibleConstraint: x2d(t) has no Ω(x2d(t)) at some t (says when).
        SingularPartition: cond(J1) along x2d(t) exceeds 100 (says when and how much).
    """
    from .errors import InfeasibleConstraint, SingularPartition
    from .reduced import partition_condition

    dyn = scenario.dynamics
    part = dyn.ensure_partition(scenario.q0)
    q = scenario.q0.copy()
    worst = 0.0
    for t in np.linspace(0.0, duration, samples):
        q[part.p_idx] = reference.motion.sample(float(t)).x
        rep = dyn.solve_omega(q)
        if not rep.converged:
            raise InfeasibleConstraint(
                rep.residual,
                rep.iterations,
                f"the desired trajectory leaves the reachable manifold at t = {t:.2f} s "
                f"(|Phi| = {rep.residual:.3g} m for x2d(t)); reduce its amplitude or move "
                "the surface",
            )
        q = rep.q
        _, J = dyn.constraint.compute_jacobian(q)
        J1 = J.take(part.f_idx, axis=1)
        try:
            cond = partition_condition(J, np.linalg.inv(J1))
        except np.linalg.LinAlgError:
            cond = float("inf")
        worst = max(worst, cond)
        if not cond <= 100.0:
            raise SingularPartition(
                cond,
                part.force_names,
                f"along the desired trajectory the force coordinates {part.force_names} become "
                f"singular at t = {t:.2f} s (cond(J1) = {cond:.3g}); change the trajectory or "
                "[partition] force_coordinates",
            )
    return worst


def _plant_pieces(
    spec: ScenarioSpec,
) -> tuple[list[LinkOverride], Uncertainty | None, Payload | None]:
    ps = spec.plant
    overrides: list[LinkOverride] = []
    if ps.two_link is not None:
        tl = ps.two_link  # numbers: build_experiment drew any ranges (resolve_ranges)
        overrides.append(two_link_parameters(tl.a, tl.b, tl.c))  # type: ignore[arg-type]
    for link in ps.link:
        overrides.append(
            LinkOverride(
                link.name,
                mass=link.mass,  # type: ignore[arg-type]
                com=tuple(link.com) if link.com is not None else None,  # type: ignore[arg-type]
                inertia=tuple(link.inertia) if link.inertia is not None else None,  # type: ignore[arg-type]
            )
        )
    box = (tuple(ps.mass_scale), tuple(ps.inertia_scale), ps.com_offset)
    uncertainty = None
    if box != ((1.0, 1.0), (1.0, 1.0), 0.0):
        uncertainty = Uncertainty(
            mass_scale=tuple(ps.mass_scale),  # type: ignore[arg-type]
            inertia_scale=tuple(ps.inertia_scale),  # type: ignore[arg-type]
            com_offset=ps.com_offset,
        )
    payload = None
    if ps.payload is not None:
        pl = ps.payload
        payload = Payload(pl.link, pl.mass, tuple(pl.com), tuple(pl.inertia))  # type: ignore[arg-type]
    return overrides, uncertainty, payload


def build_experiment(
    scenario: Scenario,
    *,
    controller: str | None = None,
    duration: float | None = None,
    seed: int | None = None,
    reference_condition: float | None = None,
) -> Experiment:
    """Compose reference, controller, truth plant and settings from the scenario's spec.

    Args:
        scenario: A scenario loaded from a spec.
        controller: Override ``[controller] kind`` ("mnif", "optimal", "computed_torque").
        duration: Override ``[simulation] duration`` [s].
        seed: Override ``[simulation] seed`` (noise) and ``[plant] seed`` (random draws).
        reference_condition: What :func:`check_reference` returned for this scenario and
            duration, when it is known already (it depends on neither the seed nor the
            controller: a sweep checks the reference once, not once per run); None checks it.

    Raises:
        ConstrainedControlError: Bad gains, inconsistent plant parameters, bad settings.
    """
    spec = _spec_of(scenario)
    where = str(scenario.path or "<dict>")
    robot = scenario.robot
    dyn = scenario.dynamics
    task = plan_task_path(scenario)  # task space: sets q0 and the partition first
    if task is not None:  # the path's start, like [initial]'s: no tool axis along +∇h
        try:
            scenario.constraint.check_start(scenario.q0)
        except ConstrainedControlError as exc:
            _add_context(exc, where, "[trajectory]")
            raise
    dyn.freeze_partition(scenario.q0)
    p = dyn.n - dyn.m
    reference = build_reference(scenario, task)
    sim = spec.simulation
    run_duration = duration if duration is not None else sim.duration
    try:  # bounded work and memory, before anything is sampled or allocated
        check_run_budget(
            run_duration,
            spec.controller.rate,
            substeps=sim.substeps,
            integrator=sim.integrator,
            nv=robot.nv,
            p=p,
            m=dyn.m,
        )
    except ConstrainedControlError as exc:
        _add_context(exc, where, "[simulation]")
        raise
    try:
        worst_cond = (
            check_reference(scenario, reference, run_duration)
            if reference_condition is None
            else reference_condition
        )
    except ConstrainedControlError as exc:
        _add_context(exc, where, "[trajectory]")
        raise
    sim_seed = sim.seed if seed is None else seed
    plant_seed = (
        (spec.plant.seed if spec.plant.seed is not None else sim.seed) if seed is None else seed
    )
    # ranges (two_link, link and payload masses, disturbance phase and scale, noise): one draw
    # from the plant seed, as run `seed` of a sweep draws them (sweep/draws.py)
    from .sweep.draws import resolve_ranges

    drawn = resolve_ranges(spec, plant_seed, where)
    spec = drawn.spec

    # truth plant
    overrides, uncertainty, payload = _plant_pieces(spec)
    if robot.urdf_path is None:
        raise SpecError(where, "[robot]", "the nominal robot has no URDF file to perturb")
    try:
        plant_text = perturb_urdf(
            robot.urdf_path,
            overrides=overrides,
            uncertainty=uncertainty,
            payload=payload,
            seed=plant_seed,
        )
        plant_robot = robot_from_urdf_text(
            plant_text,
            path=None,
            name=f"{robot.name} (truth plant)",
            locked_joints=robot.locked_joints,
            gravity=list(robot.model.gravity.linear),
            package_dirs=robot.package_dirs,
        )
        ds = spec.disturbance
        disturbance = Disturbance.build(
            ds.kind,
            robot.nv,
            ds.value,
            ds.amplitude,
            ds.frequency,
            ds.phase,  # type: ignore[arg-type]
            ds.time,
        )
        baumgarte = sim.baumgarte if sim.drift in ("baumgarte", "both") else 0.0
        plant = TruthPlant(plant_robot, scenario.constraint.constraints, disturbance, baumgarte)
    except ConstrainedControlError as exc:
        _add_context(exc, where, "[plant]")
        raise

    # controller
    cs = spec.controller
    kind = controller or cs.kind
    if kind not in CONTROLLER_KINDS:
        raise SpecError(
            where, "[controller]", f"unknown controller {kind!r}; use {', '.join(CONTROLLER_KINDS)}"
        )
    description: dict[str, Any] = {
        "controller": kind,
        "plant_seed": plant_seed,
        "reference_max_cond_J1": worst_cond,
    }
    if task is not None:
        description["task_path"] = task.describe()
    if drawn.params:
        description["draws"] = drawn.params
    ctrl: MnifController | ComputedTorqueController
    try:
        if kind == "computed_torque":
            ct = cs.computed_torque
            ctrl = ComputedTorqueController(dyn, reference, ct.kp, ct.kd, cs.rate)
            description.update(kp=ct.kp, kd=ct.kd)
        else:
            gains = build_gains(cs, p, where, dyn.compute(scenario.q0).M2)
            robust = None
            bound = None
            if kind == "mnif":
                rs = cs.robust
                layer = BoundaryLayer(rs.layer, rs.rate, rs.floor)
                rho0 = 0.0 if rs.rho == "bounds" else float(rs.rho)
                robust = RobustTerm(rho0, rs.epsilon, layer)
                if rs.rho == "bounds":
                    theta = parameter_bounds(
                        robot.urdf_path,
                        uncertainty,
                        payload,
                        overrides,
                        seed=plant_seed + 1,
                        locked_joints=robot.locked_joints,
                    )
                    bound = RegressorBound(theta, disturbance.bound(), gains.alpha, rs.margin)
                description.update(
                    rho=rs.rho, epsilon=rs.epsilon, layer=rs.layer, layer_rate=rs.rate
                )
            ctrl = MnifController(
                dyn, reference, gains, cs.force_gain, robust, cs.rate, bound, name=kind
            )
            description.update(
                alpha=gains.alpha,
                Gamma=gains.T12.tolist(),
                Rinv=gains.Rinv.tolist(),
                K=gains.K.tolist(),
                riccati_residual=gains.residual(),
                force_gain=cs.force_gain,
            )
        settings = SimulationSettings(
            duration=duration if duration is not None else sim.duration,
            rate=cs.rate,
            substeps=sim.substeps,
            integrator=sim.integrator,
            drift=sim.drift,
            max_position_error=sim.max_position_error,
            max_torque=sim.max_torque,
        )
    except SpecError:
        raise
    except ConstrainedControlError as exc:
        _add_context(exc, where, "[controller]")
        raise
    ns = spec.noise
    noise = (
        MeasurementNoise(ns.q, ns.v, ns.lam, seed=sim_seed)  # type: ignore[arg-type]
        if (ns.q or ns.v or ns.lam)
        else None
    )
    description.update(
        spec=str(Path(scenario.path).resolve()) if scenario.path else None,
        duration=settings.duration,
        rate=settings.rate,
        integrator=settings.integrator,
        substeps=settings.substeps,
        drift=settings.drift,
        baumgarte=baumgarte,
        seed=sim_seed,
        disturbance=ds.kind,
        force_coordinates=dyn.partition.force_names if dyn.partition else [],
        position_coordinates=dyn.partition.position_names if dyn.partition else [],
    )
    return Experiment(
        scenario, reference, ctrl, plant, plant_text, settings, noise, description, task
    )


def _add_context(exc: Exception, where: str, table: str) -> None:
    """Prefix an error's one-line message with the spec file and table it comes from."""
    msg = str(exc)
    if not msg.startswith(where):
        exc.args = (f"{where}: {table}: {msg}",)


def load_experiment(path: str | Path, **overrides: Any) -> Experiment:
    """:func:`load_scenario` then :func:`build_experiment`."""
    return build_experiment(load_scenario(path), **overrides)


def default_out_dir(spec_path: str | Path) -> Path:
    """``runs/<spec stem>`` under the current folder."""
    return Path("runs") / Path(spec_path).stem


__all__ = [
    "CONTROLLER_KINDS",
    "Experiment",
    "build_experiment",
    "build_gains",
    "build_reference",
    "default_out_dir",
    "is_task_space",
    "load_experiment",
    "plan_task_path",
]
