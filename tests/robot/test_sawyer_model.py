"""The project's Sawyer model: the real robot's kinematics, found as package data."""

from __future__ import annotations

import math
from collections.abc import Iterator
from importlib import resources
from typing import Any

import pytest

from opto_cli.robot.sim import bullet, scene

# Joint positions (right_j0..right_j6, rad) and the right_hand position (m, base frame) that
# Rethink's reference description of the Sawyer gives for them: computed once with pybullet
# 3.2.7 from the reference URDF, kept here as numbers so the tests need nothing outside the
# package. Rethink's `neutral` and `shipping` poses, all zeros, and nine seeded random poses
# within 80% of the joint limits.
GOLDEN = [
    ([0.0, -1.18, 0.0, 2.18, 0.0, 0.57, 3.3161], [0.449598, 0.1603, 0.215754]),
    ([0.0, -1.57, 0.0, 2.79, 0.0, -2.79, 3.3161], [0.218884, 0.1603, 0.47586]),
    ([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [1.0155, 0.1603, 0.317]),
    ([-1.515, 1.818, 0.422, 1.632, -1.116, -1.845, 2.157], [0.328692, 0.328661, 0.093523]),
    ([0.097, 1.509, 0.703, -1.482, 0.04, 0.844, 2.128], [0.471996, -0.093502, -0.198539]),
    ([-1.043, 0.804, -0.382, 1.69, 0.45, -1.634, 3.271], [0.053573, -0.205161, -0.303466]),
    ([0.714, -2.424, 2.055, 1.938, -0.735, 1.836, -1.671], [-0.318871, 0.393295, 0.385942]),
    ([0.944, -2.782, -0.867, -0.998, 2.015, -1.679, -2.104], [-0.554891, -0.354443, 0.045901]),
    ([-0.159, 1.773, 0.226, -2.147, 0.008, -0.039, -3.227], [0.481357, -0.014969, 0.130006]),
    ([-0.329, -0.463, -0.661, -0.898, 1.322, 0.647, 1.441], [0.578838, 0.261493, 0.958219]),
    ([1.834, 0.232, -0.076, -0.613, -0.916, -2.217, -3.424], [-0.399966, 0.702334, 0.303609]),
    ([0.972, 0.178, -0.827, -0.152, 2.134, 2.105, -2.556], [0.244508, 0.821632, 0.446829]),
]

# Rethink's joint limits: (lower, upper) rad, effort N·m, velocity rad/s.
LIMITS = {
    "right_j0": (-3.0503, 3.0503, 80.0, 1.74),
    "right_j1": (-3.8095, 2.2736, 80.0, 1.328),
    "right_j2": (-3.0426, 3.0426, 40.0, 1.957),
    "right_j3": (-3.0439, 3.0439, 40.0, 1.957),
    "right_j4": (-2.9761, 2.9761, 9.0, 3.485),
    "right_j5": (-2.9761, 2.9761, 9.0, 3.485),
    "right_j6": (-4.7124, 4.7124, 9.0, 4.545),
}


Model = tuple[Any, int, int, dict[str, int], dict[str, int]]


@pytest.fixture(scope="module")
def model() -> Iterator[Model]:
    """pybullet, a client, and the model loaded in it with its joint and link indices."""
    p = bullet.pybullet()
    client = p.connect(p.DIRECT)
    robot, joints, links = scene.load_robot(p, client)
    yield p, client, robot, joints, links
    p.disconnect(physicsClientId=client)


def test_the_urdf_ships_inside_the_package() -> None:
    urdf = resources.files("opto_cli.robot.sim").joinpath("sawyer.urdf")
    assert urdf.is_file()
    assert "right_hand" in urdf.read_text()


@pytest.mark.parametrize(("q", "expected"), GOLDEN)
def test_forward_kinematics_matches_the_reference_within_1_mm(
    model: Model, q: list[float], expected: list[float]
) -> None:
    p, client, robot, joints, links = model
    for name, value in zip(scene.ARM_JOINTS, q, strict=True):
        p.resetJointState(robot, joints[name], value, physicsClientId=client)
    state = p.getLinkState(
        robot, links["right_hand"], computeForwardKinematics=1, physicsClientId=client
    )
    assert math.dist(state[4], expected) < 1e-3


def test_the_arm_has_rethinks_joints_and_limits(model: Model) -> None:
    p, client, robot, joints, _ = model
    movable = [
        p.getJointInfo(robot, i, physicsClientId=client)[1].decode()
        for i in range(p.getNumJoints(robot, physicsClientId=client))
        if p.getJointInfo(robot, i, physicsClientId=client)[2] != p.JOINT_FIXED
    ]
    assert movable == list(scene.ARM_JOINTS)
    for name, limits in LIMITS.items():
        info = p.getJointInfo(robot, joints[name], physicsClientId=client)
        assert info[8:12] == pytest.approx(limits)


def test_the_arm_weighs_what_the_real_one_does(model: Model) -> None:
    p, client, robot, _, links = model
    # Rethink's link masses, right_l0 .. right_l6, kg
    masses = [5.3213, 4.505, 1.745, 2.5097, 1.1136, 1.5625, 0.3292]
    for k, mass in enumerate(masses):
        info = p.getDynamicsInfo(robot, links[f"right_l{k}"], physicsClientId=client)
        assert info[0] == pytest.approx(mass)
