"""From a scenario spec to a closed-loop run: reference, controller, truth plant, settings.

:func:`build_experiment` composes the stages (each usable alone) from the spec's
``[trajectory]``, ``[controller]``, ``[plant]``, ``[disturbance]``, ``[noise]`` and
``[simulation]`` tables; :func:`run_experiment` runs it and writes every output.
"""

from __future__ import annotations

import math
import threading
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .control.bounds import RegressorBound
from .control.controller import ComputedTorqueController, MnifController
from .control.gains import RiccatiGains, gains_from_paper, solve_riccati
from .control.robust import BoundaryLayer, RobustTerm
from .control.sampling import (
    LayerFloor,
    LightCoordinateWarning,
    SampledStabilityWarning,
    layer_floor,
    optimal_term_advice,
    walk_reference,
)
from .errors import (
    ConstrainedControlError,
    InvalidArgument,
    InvalidGains,
    NotPicklable,
    SpecError,
)
from .outputs.budget import check_run_budget
from .robot import robot_from_urdf_text
from .scenario import Scenario, load_scenario
from .simulation.outcome import contact_sides, unilateral_rows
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

    **Threads**: :meth:`run` holds the experiment's lock (and the simulation those of the plant
    and the controller), so runs from several threads are serialized and each gets the serial
    result; for parallel runs build one experiment per thread, or per process (a sweep).
    **Pickling** is refused (:class:`~constrained_control.errors.NotPicklable`): send the spec's
    path and the overrides, and call :func:`load_experiment` where the run happens.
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
    _lock: Any = field(default_factory=threading.RLock, init=False, repr=False, compare=False)

    def __reduce_ex__(self, protocol: Any) -> Any:
        spec = self.description.get("spec")
        where = f"the spec's path ({spec!r})" if spec else "the spec's path"
        raise NotPicklable(
            "Experiment",
            f"pickle {where} and the overrides (controller, duration, seed) and call "
            "load_experiment(path, **overrides) where it runs",
        )

    def __repr__(self) -> str:
        st = self.settings
        return (
            f"Experiment({self.scenario.robot.name}, controller {self.description['controller']},"
            f" {st.duration:g} s at {st.rate:g} Hz)"
        )

    def run(self, progress: Any = None, on_tick: Any = None) -> SimulationResult:
        """Simulate from the scenario's start configuration, at rest.

        A task-space run's log gets the desired and actual tool points (``p_d``, ``p_tool``)
        and, with a tool axis, ``axis_error`` (:meth:`~constrained_control.task.TaskPlan.annotate`).
        """
        with self._lock:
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


#: The run length [s] when ``[simulation] duration`` is not given, in joint space.
DEFAULT_DURATION = 10.0
#: What a task path's run adds to the path's own duration when ``duration`` is not given [s]:
#: the tool comes to rest at the path's end, and the last 20 % of the run (the "final" metrics)
#: then cover the end of the path and the settling.
TASK_SETTLE = 1.0


def resolve_duration(scenario: Scenario, task: TaskPlan | None, duration: float | None) -> float:
    """The run length [s]: ``duration`` if given, else ``[simulation] duration``, else the task
    path's duration plus :data:`TASK_SETTLE` (so a path is never cut short), else
    :data:`DEFAULT_DURATION`."""
    if duration is not None:
        return float(duration)
    spec_duration = _spec_of(scenario).simulation.duration
    if spec_duration is not None:
        return float(spec_duration)
    if task is not None:
        return float(task.path.duration) + TASK_SETTLE
    return DEFAULT_DURATION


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
                    relative=tr.relative,
                    names=part.position_names,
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
    """Riccati gains from ``[controller]`` (paper form or weights).

    Defaults: α = 1, Γ = 5 (the paper's) and ``Rinv = "inertia"``, R⁻¹ = ``bandwidth`` ×
    M2*(q0) with ``M2`` = M2*(q0) (the paper's R⁻¹ = 20 on its arm, where M2* = 1 kg m²).
    """
    try:
        if spec.Q is not None and spec.R is not None:
            R = np.asarray(spec.R, dtype=float)
            R = np.eye(p) * float(R) if R.ndim == 0 else (np.diag(R) if R.ndim == 1 else R)
            return solve_riccati(np.asarray(spec.Q, dtype=float), R)
        alpha = spec.alpha if spec.alpha is not None else 1.0
        Gamma = spec.Gamma if spec.Gamma is not None else 5.0
        Rinv: Any = spec.Rinv if spec.Rinv is not None else "inertia"
        if isinstance(Rinv, str):
            if M2 is None:
                raise SpecError(where, "[controller]", "Rinv = 'inertia' needs M2*(q0)")
            Rinv = spec.bandwidth * 0.5 * (M2 + M2.T)
        return gains_from_paper(alpha, Gamma, Rinv, spec.K, p=p)
    except ConstrainedControlError as exc:
        _add_context(exc, where, "[controller]")
        raise


def check_reference(
    scenario: Scenario,
    reference: TaskReference,
    duration: float,
    samples: int = 200,
    limits: bool | None = None,
) -> float:
    """Walk Ω(x2d(t)) over the run and return the worst partition conditioning met.

    The controller's partition is fixed for the run (x2 must keep its meaning), so a desired
    motion that leaves the reachable manifold, or drives J1 singular, is refused before the
    run rather than found as a divergence. With ``limits`` (None: the spec's ``[robot]
    limits``, true by default) the full desired configuration q = (Ω(x2d(t)), x2d(t)) and its
    velocity q̇ = T2 ẋ2d(t) are held to the URDF's joint position and velocity limits of the
    model after locking (:func:`constrained_control.task.check_joint_limits`) at the same
    ``samples`` times, and x2d(t), ẋ2d(t) alone at 10 × as many.

    Raises:
        InfeasibleConstraint: x2d(t) has no Ω(x2d(t)) at some t (says when).
        SingularPartition: cond(J1) along x2d(t) exceeds 100 (says when and how much).
        JointLimitOnPath: A joint past its position or velocity limit (the time, the joint, the
            value and the limit).
    """
    from .errors import InfeasibleConstraint, SingularPartition
    from .reduced import partition_condition
    from .task import check_joint_limits

    if limits is None:
        limits = scenario.spec.robot.limits if scenario.spec is not None else True
    dyn = scenario.dynamics
    part = dyn.ensure_partition(scenario.q0)
    q = scenario.q0.copy()
    worst = 0.0
    times = np.linspace(0.0, duration, samples)
    Q = np.empty((samples, q.size))
    Qd = np.zeros((samples, q.size))
    for k, t in enumerate(times):
        ref = reference.motion.sample(float(t))
        q[part.p_idx] = ref.x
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
            J1inv = np.linalg.inv(J1)
            cond = partition_condition(J, J1inv)
            # q̇ = T2 ẋ2d: the q2 rows ẋ2d, the q1 rows −J1⁻¹ J2 ẋ2d
            Qd[k, part.p_idx] = ref.xd
            Qd[k, part.f_idx] = -J1inv @ (J.take(part.p_idx, axis=1) @ ref.xd)
        except np.linalg.LinAlgError:
            cond = float("inf")
        Q[k] = q
        worst = max(worst, cond)
        if not cond <= 100.0:
            raise SingularPartition(
                cond,
                part.force_names,
                f"along the desired trajectory the force coordinates {part.force_names} become "
                f"singular at t = {t:.2f} s (cond(J1) = {cond:.3g}); change the trajectory or "
                "[partition] force_coordinates",
            )
    if limits:
        model = scenario.robot.model
        names = scenario.robot.joint_names_v
        fix_p = "reduce the amplitude, move the start or the surface, or set [robot] limits = false"
        fix_v = "slow the trajectory (omega, times) or set [robot] limits = false"
        what = "the desired trajectory"
        check_joint_limits(model, names, times, Q, Qd, what, fix_p, fix_v)
        dense = np.linspace(0.0, duration, 10 * samples)
        Q2 = np.tile(Q[0], (dense.size, 1))
        Qd2 = np.zeros_like(Q2)
        for k, t in enumerate(dense):
            ref = reference.motion.sample(float(t))
            Q2[k, part.p_idx], Qd2[k, part.p_idx] = ref.x, ref.xd
        check_joint_limits(model, names, dense, Q2, Qd2, what, fix_p, fix_v)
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
        InvalidArgument: An override of the wrong type or value (``duration = "1"``,
            ``seed = 1.5``, an unknown controller ...).
        ConstrainedControlError: Bad gains, inconsistent plant parameters, bad settings.
    """
    if not isinstance(scenario, Scenario):
        raise InvalidArgument("scenario", "a Scenario (load_scenario(path))", scenario)
    _check_overrides(controller, duration, seed, reference_condition)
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
    run_duration = resolve_duration(scenario, task, duration)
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
            locked_joints=robot.locked,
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
    except ConstrainedControlError as exc:
        _add_context(exc, where, "[plant]")
        raise
    sides = build_sides(scenario, reference)
    try:
        plant = TruthPlant(
            plant_robot,
            scenario.constraint.constraints,
            disturbance,
            baumgarte,
            limits=spec.robot.limits,
            sides=sides,
        )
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
        "force_feedforward": cs.feedforward_kind,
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
            ctrl = ComputedTorqueController(
                dyn, reference, ct.kp, ct.kd, cs.rate, force_feedforward=cs.feedforward_kind
            )
            description.update(kp=ct.kp, kd=ct.kd)
        else:
            gains = build_gains(cs, p, where, dyn.compute(scenario.q0).M2)
            robust = None
            bound = None
            auto = None
            rs = cs.robust
            rho0 = 0.0 if rs.rho == "bounds" else float(rs.rho)
            if kind == "mnif" and rs.rho == "bounds":
                theta = parameter_bounds(
                    robot.urdf_path,
                    uncertainty,
                    payload,
                    overrides,
                    seed=plant_seed + 1,
                    locked_joints=robot.locked,
                )
                bound = RegressorBound(theta, disturbance.bound(), gains.alpha, rs.margin)
            auto, epsilon = _sampled_layer(
                scenario, reference, gains, cs, kind, rho0, bound, run_duration,
                sim.max_position_error,
            )  # fmt: skip
            if kind == "mnif":
                layer = BoundaryLayer(rs.layer_kind, rs.rate, rs.floor)
                robust = RobustTerm(rho0, epsilon, layer, rs.metric_kind)
                description.update(
                    rho=rs.rho,
                    epsilon=epsilon,
                    layer=rs.layer_kind,
                    layer_rate=rs.rate,
                    layer_metric=rs.metric_kind,
                )
                if auto is not None:
                    description["layer_auto"] = auto.describe()
            ctrl = MnifController(
                dyn, reference, gains, cs.force_gain, robust, cs.rate, bound, name=kind,
                force_feedforward=cs.feedforward_kind,
            )  # fmt: skip
            ctrl.auto_layer = auto
            description.update(
                alpha=gains.alpha,
                Gamma=gains.T12.tolist(),
                Rinv=gains.Rinv.tolist(),
                K=gains.K.tolist(),
                riccati_residual=gains.residual(),
                force_gain=cs.force_gain,
            )
        settings = SimulationSettings(
            duration=run_duration,
            rate=cs.rate,
            substeps=sim.substeps,
            integrator=sim.integrator,
            drift=sim.drift,
            max_position_error=sim.max_position_error,
            max_torque=sim.max_torque,
            position_tolerance=sim.tolerance.position,
            force_tolerance=sim.tolerance.force,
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
        limits=spec.robot.limits,
        contact_sides=[float(x) for x in sides],
        tolerance={"position": settings.position_tolerance, "force": settings.force_tolerance},
    )
    return Experiment(
        scenario, reference, ctrl, plant, plant_text, settings, noise, description, task
    )


def _check_overrides(controller: Any, duration: Any, seed: Any, reference_condition: Any) -> None:
    """Refuse overrides of :func:`build_experiment` of the wrong type or value."""

    def real(x: Any) -> bool:
        return isinstance(x, int | float) and not isinstance(x, bool)

    if controller is not None and controller not in CONTROLLER_KINDS:
        raise InvalidArgument("controller", f"one of {', '.join(CONTROLLER_KINDS)}", controller)
    if duration is not None and not (real(duration) and math.isfinite(duration) and duration > 0):
        raise InvalidArgument("duration", "a finite number of seconds > 0", duration)
    if seed is not None and not (isinstance(seed, int | np.integer) and not isinstance(seed, bool)):
        raise InvalidArgument("seed", "a whole number (int)", seed)
    if seed is not None and not 0 <= seed < 2**63:
        raise InvalidArgument("seed", "a whole number from 0 to 2**63 - 1", seed)
    if reference_condition is not None and not real(reference_condition):
        raise InvalidArgument(
            "reference_condition", "a number (check_reference's)", reference_condition
        )


def _sampled_layer(
    scenario: Scenario,
    reference: TaskReference,
    gains: RiccatiGains,
    cs: ControllerSpec,
    kind: str,
    rho: float,
    bound: RegressorBound | None,
    duration: float,
    max_position_error: float,
) -> tuple[LayerFloor | None, float]:
    """Walk the reference for what the sampled controller can realise (control.sampling).

    Warns (:class:`SampledStabilityWarning`) when the optimal term alone is unstable at the
    rate; for ``epsilon = "auto"`` returns the automatic layer and ε (the floor's width, over
    the floor for ``exponential_floor``), warning (:class:`LightCoordinateWarning`) about
    coordinates too light for the rate (:meth:`LayerFloor.too_light` against
    ``max_position_error``). Returns (None, ε given) otherwise.

    Raises:
        InvalidGains: ``sampled_stability`` when ``epsilon = "auto"`` has no floor.
    """
    rs = cs.robust
    given = rs.epsilon if isinstance(rs.epsilon, float | int) else math.nan
    if kind not in ("mnif", "optimal"):
        return None, float(given)
    metric = rs.metric_kind if kind == "mnif" else "euclidean"
    walk = walk_reference(
        scenario.dynamics, reference, scenario.q0, duration, cs.rate, gains.Rinv, rho, bound,
        metric=metric,
    )  # fmt: skip
    if cs.Q is not None:
        form = "weights"
    else:
        form = "inertia" if cs.Rinv is None or cs.Rinv == "inertia" else "given"
    unstable = optimal_term_advice(walk, cs.rate, form, cs.bandwidth)
    auto = kind == "mnif" and rs.epsilon == "auto"
    if unstable and auto:
        raise InvalidGains("sampled_stability", f'{unstable}; epsilon = "auto" has no floor then')
    if unstable:
        warnings.warn(unstable, SampledStabilityWarning, stacklevel=3)
    if not auto:
        return None, float(given)
    floor = layer_floor(walk, cs.rate, rs.epsilon_margin, gains.T12)
    limit = max_position_error
    if floor.too_light(limit):
        warnings.warn(floor.light_warning(limit), LightCoordinateWarning, stacklevel=3)
    shrinking = rs.layer_kind == "exponential_floor" and rs.floor > 0.0
    epsilon = floor.width / rs.floor if shrinking else floor.width
    return floor, epsilon


def build_sides(scenario: Scenario, reference: TaskReference) -> np.ndarray:
    """The side s of each constraint row for the truth plant (README "Contact that only
    pushes"; :func:`~constrained_control.simulation.outcome.contact_sides`): the unilateral
    rows of the spec's ``[[constraint]]`` tables (``bilateral``), their side from the start
    configuration as the spec gives it (``[initial]``, before projection) and the desired force
    λd after its ramp. A task-space path (``space = "task"``) starts at its inverse-kinematics
    solution, on the surface, ``[initial]`` being only the posture it is sought near: there the
    side is the desired force's.

    Raises:
        SpecError: A desired force that pulls on a unilateral row (``[[constraint]] #i``).
    """
    from .errors import PullingContact
    from .scenario import _initial_configuration

    spec = _spec_of(scenario)
    where = str(scenario.path or "<dict>")
    cs = scenario.constraint
    bilateral = [c.bilateral for c in spec.constraint]
    if not unilateral_rows(cs, bilateral):
        return np.zeros(cs.m)
    if is_task_space(scenario):  # the start is planned on the surface, not given
        q_given = np.asarray(scenario.q0, dtype=float)
    else:
        q_given = _initial_configuration(scenario.robot, spec, where)
    try:
        return contact_sides(cs, q_given, reference.force.value, bilateral)
    except PullingContact as exc:
        raise SpecError(where, f"[[constraint]] #{exc.constraint + 1}", str(exc)) from exc


def _add_context(exc: Exception, where: str, table: str) -> None:
    """Prefix an error's one-line message with the spec file and table it comes from."""
    msg = str(exc)
    if not msg.startswith(where):
        exc.args = (f"{where}: {table}: {msg}",)


#: The overrides :func:`load_experiment` takes (those of :func:`build_experiment`).
OVERRIDES = ("controller", "duration", "seed", "reference_condition")


def load_experiment(path: str | Path, **overrides: Any) -> Experiment:
    """:func:`load_scenario` then :func:`build_experiment` (with its keyword overrides).

    Raises:
        InvalidArgument: An unknown override, or one of the wrong type (before the spec is
            read).
    """
    for key in overrides:
        if key not in OVERRIDES:
            raise InvalidArgument(key, f"one of the overrides {', '.join(OVERRIDES)}", key)
    _check_overrides(*(overrides.get(key) for key in OVERRIDES))
    return build_experiment(load_scenario(path), **overrides)


def default_out_dir(spec_path: str | Path) -> Path:
    """``runs/<spec stem>`` under the current folder."""
    return Path("runs") / Path(spec_path).stem


__all__ = [
    "CONTROLLER_KINDS",
    "OVERRIDES",
    "Experiment",
    "build_experiment",
    "build_gains",
    "build_reference",
    "build_sides",
    "default_out_dir",
    "is_task_space",
    "load_experiment",
    "plan_task_path",
]
