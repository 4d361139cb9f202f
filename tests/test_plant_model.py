"""The truth plant's model (simulation.perturb): perturbed URDFs, their checks and θ bounds."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from constrained_control import FrameNotFound, RobotLoadError, load_robot
from constrained_control.robot import Robot, resolve_example_robot
from constrained_control.simulation.perturb import (
    InconsistentInertia,
    InvalidUncertainty,
    LinkOverride,
    Payload,
    Uncertainty,
    dynamic_parameters,
    parameter_bounds,
    perturb_urdf,
    two_link_parameters,
)

from conftest import ROBOTS

TWO_LINK = ROBOTS / "two_link" / "two_link.urdf"
G = 9.8
UR5_PATH, UR5_DIRS = resolve_example_robot("ur5")
MODEST = Uncertainty(mass_scale=(0.9, 1.1), inertia_scale=(0.8, 1.2), com_offset=0.01)


def load_text(text: str, tmp_path: Path, name: str, **kwargs) -> Robot:
    path = tmp_path / f"{name}.urdf"
    path.write_text(text, encoding="utf-8")
    return load_robot(path, **kwargs)


def link_masses(text: str) -> dict[str, float]:
    """Link name → mass [kg] of every link with an <inertial> in URDF text."""
    root = ET.fromstring(text)
    return {
        link.get("name"): float(link.find("inertial/mass").get("value"))
        for link in root.findall("link")
        if link.find("inertial/mass") is not None
    }


def mesh_names(text: str) -> list[str]:
    return [m.get("filename") for m in ET.fromstring(text).iter("mesh")]


def total_mass(model: pin.Model) -> float:
    return float(sum(model.inertias[i].mass for i in range(model.njoints)))


# 1. The paper's (a, b, c) ---------------------------------------------------------------


def test_nominal_abc_reproduces_the_two_link_urdf(tmp_path, two_link):
    text = perturb_urdf(TWO_LINK, overrides=[two_link_parameters(0.8, 0.2, 0.4)])
    plant = load_text(text, tmp_path, "nominal", gravity=[0.0, 0.0, -G])
    m0, m1 = two_link.model, plant.model
    d0, d1 = m0.createData(), m1.createData()
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 2)
        assert np.max(np.abs(pin.crba(m1, d1, q) - pin.crba(m0, d0, q))) <= 1e-12
        g0 = pin.computeGeneralizedGravity(m0, d0, q)
        assert np.max(np.abs(pin.computeGeneralizedGravity(m1, d1, q) - g0)) <= 1e-12


def test_other_abc_gives_the_closed_form_m_and_g(tmp_path):
    a, b, c = 1.1, 0.35, 0.5
    text = perturb_urdf(TWO_LINK, overrides=[two_link_parameters(a, b, c)])
    plant = load_text(text, tmp_path, "abc", gravity=[0.0, 0.0, -G])
    model, data = plant.model, plant.model.createData()
    rng = np.random.default_rng(2)
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 2)
        qs, qe = q
        M = np.array([[a + b + 2 * c * np.cos(qe), b + c * np.cos(qe)], [b + c * np.cos(qe), b]])
        Gv = np.array([a * G * np.cos(qs) + c * G * np.cos(qs + qe), c * G * np.cos(qs + qe)])
        assert np.max(np.abs(pin.crba(model, data, q) - M)) <= 1e-12
        assert np.max(np.abs(pin.computeGeneralizedGravity(model, data, q) - Gv)) <= 1e-12


def test_two_link_parameters_mapping():
    o = two_link_parameters(1.1, 0.35, 0.5)
    assert o.link == "link2"
    assert o.mass == pytest.approx(1.1, abs=1e-15)
    assert o.com == pytest.approx((0.5 / 1.1, 0.0, 0.0), abs=1e-15)
    i2 = 0.35 - 0.5**2 / 1.1
    assert o.inertia == pytest.approx((i2, i2, i2, 0.0, 0.0, 0.0), abs=1e-15)
    # The nominal point mass: I2 = b − c²/a rounds to −3e-17, kept as exactly zero.
    assert two_link_parameters(0.8, 0.2, 0.4).inertia == (0.0,) * 6


# 2. Unphysical (a, b, c) ------------------------------------------------------------------


def test_unphysical_abc_is_refused():
    with pytest.raises(InconsistentInertia, match=r"a b < c\^2 makes M indefinite") as info:
        two_link_parameters(0.3, 0.1, 0.8)
    assert info.value.link == "link2"
    assert "(0.3, 0.1, 0.8)" in str(info.value)
    assert "\n" not in str(info.value)
    with pytest.raises(InconsistentInertia, match="a = m2 l1"):
        two_link_parameters(-0.5, 0.1, 0.1)


# 3. Random draws on the UR5 -----------------------------------------------------------------


def test_identity_perturbation_round_trips_the_ur5():
    text = perturb_urdf(UR5_PATH)
    m0 = pin.buildModelFromUrdf(str(UR5_PATH))
    m1 = pin.buildModelFromXML(text)
    assert np.max(np.abs(dynamic_parameters(m1) - dynamic_parameters(m0))) <= 1e-15
    for i in range(m0.njoints):
        delta = m0.jointPlacements[i].inverse() * m1.jointPlacements[i]
        assert np.max(np.abs(delta.homogeneous - np.eye(4))) <= 1e-15
    assert [f.name for f in m1.frames] == [f.name for f in m0.frames]


def test_ur5_draws_stay_in_the_box_and_are_seeded(tmp_path):
    box = Uncertainty(mass_scale=(0.8, 1.25), inertia_scale=(0.5, 2.0), com_offset=0.02)
    nominal = link_masses(UR5_PATH.read_text(encoding="utf-8"))
    massive = [name for name, m in nominal.items() if m > 0]
    assert len(massive) == 7
    texts = {}
    for seed in range(5):
        texts[seed] = perturb_urdf(UR5_PATH, uncertainty=box, seed=seed)
        drawn = link_masses(texts[seed])
        for name, m in nominal.items():
            if m > 0:
                assert 0.8 * m - 1e-12 <= drawn[name] <= 1.25 * m + 1e-12, name
            else:
                assert drawn[name] == 0.0, name  # massless links get no draw
        # each link its own draw: the factors are not all equal
        factors = [drawn[n] / nominal[n] for n in massive]
        assert np.ptp(factors) > 1e-3
    assert perturb_urdf(UR5_PATH, uncertainty=box, seed=3) == texts[3]
    for s1, s2 in [(0, 1), (1, 2), (3, 4)]:
        assert link_masses(texts[s1]) != link_masses(texts[s2])

    # mesh names are untouched and still resolve; what yourdfpy drops is copied back
    meshes = mesh_names(texts[0])
    assert meshes and all(m.startswith("package://example-robot-data/") for m in meshes)
    assert sorted(meshes) == sorted(mesh_names(UR5_PATH.read_text(encoding="utf-8")))
    assert texts[0].count("<transmission ") == 6 and texts[0].count("<gazebo>") == 1
    robot = load_text(texts[0], tmp_path, "ur5_drawn", package_dirs=UR5_DIRS)
    geoms = robot.visual_model.geometryObjects
    assert len(geoms) >= 7
    assert all(Path(g.meshPath).is_file() for g in geoms)


def test_ur5_com_and_inertia_draws_are_bounded():
    box = Uncertainty(inertia_scale=(0.5, 2.0), com_offset=0.02)
    m0 = pin.buildModelFromUrdf(str(UR5_PATH))
    for seed in range(5):
        m1 = pin.buildModelFromXML(perturb_urdf(UR5_PATH, uncertainty=box, seed=seed))
        for i in range(1, m0.njoints):
            y0, y1 = m0.inertias[i], m1.inertias[i]
            assert abs(y1.mass - y0.mass) <= 1e-12  # mass scale (1, 1): masses exact
            # Each UR5 body holds one massive link, so its COM moves by at most 0.02 per axis
            assert np.max(np.abs(y1.lever - y0.lever)) <= 0.02 + 1e-12
            # inertia about the COM: eigenvalues scaled into [0.5, 2] × nominal
            e0, e1 = np.linalg.eigvalsh(y0.inertia), np.linalg.eigvalsh(y1.inertia)
            assert np.all(e1 >= 0.5 * e0 - 1e-12) and np.all(e1 <= 2.0 * e0 + 1e-12)


def test_invalid_uncertainty_boxes_are_refused():
    with pytest.raises(InvalidUncertainty, match="low <= high"):
        Uncertainty(mass_scale=(1.2, 0.8))
    with pytest.raises(InvalidUncertainty, match="0 < low"):
        Uncertainty(mass_scale=(0.0, 1.0))
    with pytest.raises(InvalidUncertainty, match="com_offset"):
        Uncertainty(com_offset=-0.1)


# 4. Payload --------------------------------------------------------------------------------


def test_payload_adds_its_mass(tmp_path):
    payload = Payload("wrist_3_link", 0.5, com=(0.0, 0.0, 0.05))
    text = perturb_urdf(UR5_PATH, payload=payload)
    assert '<link name="payload">' in text
    assert '<joint name="payload_joint" type="fixed">' in text
    m0 = pin.buildModelFromUrdf(str(UR5_PATH))
    m1 = load_text(text, tmp_path, "payload").model
    assert abs(total_mass(m1) - total_mass(m0) - 0.5) <= 1e-12
    assert abs(m1.inertias[m1.njoints - 1].mass - m0.inertias[m0.njoints - 1].mass - 0.5) <= 1e-12


# 5. Refusals -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("override", "pattern"),
    [
        (LinkOverride("link2", mass=-1.0), "mass -1.0 kg is not positive"),
        (LinkOverride("link2", mass=float("nan")), "not a finite number"),
        (LinkOverride("link2", com=(0.5, float("inf"), 0.0)), "not finite"),
        (
            LinkOverride("link2", inertia=(1.0, 1.0, 1.0, 2.0, 0.0, 0.0)),
            "not positive semi-definite",
        ),
        (
            LinkOverride("link2", inertia=(1.0, 1.0, 3.0, 0.0, 0.0, 0.0)),
            r"violates the triangle inequality \(principal moments 1, 1, 3",
        ),
    ],
)
def test_inconsistent_links_are_refused(override, pattern):
    with pytest.raises(InconsistentInertia, match=pattern) as info:
        perturb_urdf(TWO_LINK, overrides=[override])
    assert info.value.link == "link2"
    assert str(info.value).startswith("link 'link2': ")
    assert "\n" not in str(info.value)


def test_override_of_a_massless_link_needs_a_mass():
    # link1 has no <inertial>: giving only a COM leaves it without mass
    with pytest.raises(InconsistentInertia, match="link 'link1'"):
        perturb_urdf(TWO_LINK, overrides=[LinkOverride("link1", com=(0.5, 0.0, 0.0))])
    text = perturb_urdf(TWO_LINK, overrides=[LinkOverride("link1", mass=0.3, com=(0.5, 0, 0))])
    assert link_masses(text)["link1"] == 0.3


def test_bad_payloads_are_refused():
    with pytest.raises(InconsistentInertia, match="link 'payload': mass"):
        perturb_urdf(UR5_PATH, payload=Payload("wrist_3_link", -0.5))
    with pytest.raises(InconsistentInertia, match="triangle"):
        perturb_urdf(UR5_PATH, payload=Payload("wrist_3_link", 0.5, inertia=(0, 0, 1, 0, 0, 0)))


def test_unknown_links_are_refused():
    with pytest.raises(FrameNotFound) as info:
        perturb_urdf(TWO_LINK, overrides=[LinkOverride("link3", mass=1.0)])
    assert info.value.name == "link3"
    assert info.value.valid == ["base", "link1", "link2", "tip"]
    assert "link2" in str(info.value)
    with pytest.raises(FrameNotFound, match="'gripper'"):
        perturb_urdf(UR5_PATH, payload=Payload("gripper", 0.5))


def test_overrides_apply_after_draws_and_keep_unset_fields():
    box = Uncertainty(mass_scale=(0.5, 2.0), com_offset=0.05)
    drawn = pin.buildModelFromXML(perturb_urdf(TWO_LINK, uncertainty=box, seed=7))
    both = pin.buildModelFromXML(
        perturb_urdf(TWO_LINK, uncertainty=box, seed=7, overrides=[LinkOverride("link2", 0.6)])
    )
    y_drawn, y_both = drawn.inertias[2], both.inertias[2]
    assert abs(y_drawn.mass - 0.8) > 1e-6  # the draw moved it ...
    assert y_both.mass == 0.6  # ... the override replaced it
    assert np.max(np.abs(y_both.lever - y_drawn.lever)) <= 1e-15  # the drawn COM is kept


# 6. Dynamic parameters ---------------------------------------------------------------------


@pytest.mark.parametrize("payload", [None, Payload("wrist_3_link", 0.7, (0.01, 0.0, 0.04))])
def test_regressor_times_theta_is_rnea(payload):
    text = perturb_urdf(UR5_PATH, uncertainty=MODEST, payload=payload, seed=3)
    model = pin.buildModelFromXML(text)
    data = model.createData()
    theta = dynamic_parameters(model)
    assert theta.shape == (10 * (model.njoints - 1),)
    rng = np.random.default_rng(4)
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, model.nq)
        v, a = rng.normal(size=model.nv), rng.normal(size=model.nv)
        Y = pin.computeJointTorqueRegressor(model, data, q, v, a)
        assert np.max(np.abs(Y @ theta - pin.rnea(model, data, q, v, a))) <= 1e-10


# 7. Parameter bounds -----------------------------------------------------------------------


def test_parameter_bounds_cover_fresh_draws():
    bound = parameter_bounds(UR5_PATH, MODEST, samples=64, seed=0)
    theta0 = dynamic_parameters(pin.buildModelFromUrdf(str(UR5_PATH)))
    assert bound.shape == theta0.shape
    assert np.all(bound > 0)  # every UR5 body has a massive link, every entry moves
    for seed in range(1000, 1200):  # bounds used seeds 0..63 (+ the box corners)
        theta = dynamic_parameters(
            pin.buildModelFromXML(perturb_urdf(UR5_PATH, uncertainty=MODEST, seed=seed))
        )
        assert np.all(np.abs(theta - theta0) <= bound), seed


def test_parameter_bounds_are_zero_for_a_degenerate_box():
    assert np.all(parameter_bounds(UR5_PATH, Uncertainty(), samples=8) == 0.0)
    assert np.all(parameter_bounds(UR5_PATH, None) == 0.0)


def test_parameter_bounds_count_the_whole_payload():
    payload = Payload("wrist_3_link", 0.5, com=(0.0, 0.0, 0.05))
    bound = parameter_bounds(UR5_PATH, Uncertainty(), payload=payload, samples=8)
    assert np.all(bound[:-10] == 0.0)  # only the last body carries it
    assert abs(bound[-10] - 1.1 * 0.5) <= 1e-12  # its full mass, with the 1.1 margin
    assert abs(bound[-7] - 1.1 * 0.5 * 0.05) <= 1e-12  # m cz (wrist_3 and payload z agree)


def test_parameter_bounds_with_locked_joints_match_the_reduced_model():
    path, _ = resolve_example_robot("panda")
    locked = ("panda_finger_joint1", "panda_finger_joint2")
    box = Uncertainty(mass_scale=(0.95, 1.05))
    bound = parameter_bounds(path, box, samples=16, locked_joints=locked)
    nominal = load_robot(path, locked_joints=locked)
    theta0 = dynamic_parameters(nominal.model)
    assert bound.shape == (10 * 7,)
    rng_seeds = range(500, 540)
    for seed in rng_seeds:
        plant = pin.buildModelFromXML(perturb_urdf(path, uncertainty=box, seed=seed))
        reduced = pin.buildReducedModel(
            plant, [plant.getJointId(j) for j in locked], pin.neutral(plant)
        )
        assert np.all(np.abs(dynamic_parameters(reduced) - theta0) <= bound), seed


def test_mass_only_bounds_are_the_corner_plants():
    # θ is linear in each link's mass factor, so the extremes are the all-low / all-high plants
    # (each UR5 body holds one massive link); the bound is them × 1.1 (+1e-12 slack).
    bound = parameter_bounds(UR5_PATH, Uncertainty(mass_scale=(0.9, 1.1)), samples=4)
    theta0 = dynamic_parameters(pin.buildModelFromUrdf(str(UR5_PATH)))
    extremes = [
        np.abs(
            dynamic_parameters(
                pin.buildModelFromXML(
                    perturb_urdf(UR5_PATH, uncertainty=Uncertainty(mass_scale=(s, s)))
                )
            )
            - theta0
        )
        for s in (0.9, 1.1)
    ]
    expected = 1.1 * np.maximum(*extremes)
    assert np.max(np.abs(bound - expected) - 1e-12 * (expected > 0)) <= 1e-12


def test_unsafe_or_clashing_urdfs_are_refused(tmp_path):
    evil = tmp_path / "evil.urdf"
    evil.write_text(
        '<?xml version="1.0"?><!DOCTYPE r [<!ENTITY a "x">]><robot name="r"><link name="l"/>'
        "</robot>",
        encoding="utf-8",
    )
    with pytest.raises(RobotLoadError, match="DOCTYPE"):
        perturb_urdf(evil)
    text = perturb_urdf(UR5_PATH, payload=Payload("wrist_3_link", 0.5))
    twice = tmp_path / "twice.urdf"
    twice.write_text(text, encoding="utf-8")
    with pytest.raises(RobotLoadError, match="already has a link 'payload'"):
        perturb_urdf(twice, payload=Payload("wrist_3_link", 0.5))
