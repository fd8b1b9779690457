"""Another arm's URDF as labs have it: `package://` meshes that resolve only in a ROS workspace,
and a gripper's finger joints beside the arm's. The planner loads the chain from the root to the
tool link, shapes left out (`robot/sim/urdf.py`), and its kinematics are the full model's."""

from __future__ import annotations

import re
from pathlib import Path

import pybullet_data
import pytest

from opto_cli.robot.config import RobotConfig
from opto_cli.robot.sim import bullet, urdf
from opto_cli.robot.sim.planner import ArmModel, Planner

PANDA = Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf"
ARM = tuple(f"panda_joint{k}" for k in range(1, 8))
READY = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)


def description(tmp_path: Path) -> Path:
    """The Panda's URDF as franka_description's driver puts it on /robot_description: every
    mesh a package:// path, written where no package is (as the bridge writes its copy)."""
    text = PANDA.read_text(encoding="utf-8")
    text = re.sub(
        r'filename="package://meshes/', 'filename="package://franka_description/meshes/', text
    )
    assert text.count("package://franka_description/meshes/") >= 20
    assert "panda_finger_joint1" in text
    path = tmp_path / "robot_description.urdf"
    path.write_text(text, encoding="utf-8")
    return path


def test_a_description_with_package_meshes_and_fingers_plans_as_the_full_model(
    tmp_path: Path,
) -> None:
    p = bullet.pybullet()
    planner = Planner(p, RobotConfig(), ArmModel(description(tmp_path), "panda_hand", (), READY))
    try:
        assert planner.joint_names == ARM  # the fingers are not the arm's
        c = p.connect(p.DIRECT)  # the full model, meshes and fingers, from pybullet's folder
        try:
            full = p.loadURDF(str(PANDA), useFixedBase=True, physicsClientId=c)
            names = {
                p.getJointInfo(full, i, physicsClientId=c)[1].decode(): i
                for i in range(p.getNumJoints(full, physicsClientId=c))
            }
            hand = next(
                i
                for i in range(p.getNumJoints(full, physicsClientId=c))
                if p.getJointInfo(full, i, physicsClientId=c)[12] == b"panda_hand"
            )
            for q in (READY, (0.3, -0.2, 0.1, -1.9, 0.4, 1.2, -0.5)):
                for name, value in zip(ARM, q, strict=True):
                    p.resetJointState(full, names[name], value, physicsClientId=c)
                state = p.getLinkState(full, hand, computeForwardKinematics=1, physicsClientId=c)
                assert planner.forward(q) == pytest.approx(state[4], abs=1e-9)
        finally:
            p.disconnect(physicsClientId=c)
        q, err = planner.pose((0.45, 0.1, 0.4))
        assert err < 1e-3
    finally:
        planner.close()


def test_the_chain_keeps_inertia_and_drops_shapes_fingers_and_mimics() -> None:
    text, movable = urdf.chain(PANDA.read_text(encoding="utf-8"), "panda_grasptarget")
    assert movable == ARM
    assert "mesh" not in text and "finger" not in text and "mimic" not in text
    assert text.count("<inertial") == text.count("<link ")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("<robot><link name='a'/>", "not well-formed XML"),
        ("<sdf/>", "root element is <sdf>"),
        ("<robot><link name='a'/></robot>", "no link 'tool0'"),
        (
            "<robot><link name='a'/><link name='tool0'/><joint name='j' type='fixed'>"
            "<parent link='b'/><child link='tool0'/></joint></robot>",
            "parent link 'b' is not a link",
        ),
    ],
)
def test_a_urdf_the_chain_cannot_be_read_from_says_why(text: str, message: str) -> None:
    with pytest.raises(urdf.UrdfError, match=re.escape(message)):
        urdf.chain(text, "tool0")


def test_joint_names_must_be_the_chain_s_in_order(tmp_path: Path) -> None:
    p = bullet.pybullet()
    swapped = (ARM[1], ARM[0], *ARM[2:])
    with pytest.raises(ValueError, match="in order: panda_joint1, panda_joint2"):
        Planner(p, RobotConfig(), ArmModel(description(tmp_path), "panda_hand", swapped))
