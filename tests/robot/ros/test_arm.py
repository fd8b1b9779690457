"""Arm files: the shipped ones load, and a wrong one is refused naming the key (no ROS needed).

Also the ROS-less path: without rospy the ROS commands stop with one message and a way forward."""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from opto_cli import limits
from opto_cli.cli import app
from opto_cli.errors import OptoError
from opto_cli.robot.ros import robotiq
from opto_cli.robot.ros.arm import Frame, load_arm
from opto_cli.robot.ros.messages import action_messages, definitions
from opto_cli.robot.sim.scene import MODEL_PATH
from tests.robot.ros.conftest import ROOT

ARMS = ROOT / "protocols" / "arms"
SAWYER = (ARMS / "sawyer.toml").read_text(encoding="utf-8")
runner = CliRunner()


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "arm.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_the_sawyer_file_names_intera_s_interfaces() -> None:
    arm = load_arm(ARMS / "sawyer.toml")
    assert arm.joints == tuple(f"right_j{k}" for k in range(7))
    assert arm.urdf == MODEL_PATH and arm.robot_description is None
    assert arm.topics() == {
        "joints.states": "/robot/joint_states",
        "force.topic": "/robot/limb/right/endpoint_state",
        "gripper.command": "/io/end_effector/right_gripper/command",
        "gripper.state": "/io/end_effector/right_gripper/state",
        "robot_state.topic": "/robot/state",
    }
    assert arm.actions() == {"trajectory.action": "/robot/limb/right/follow_joint_trajectory"}
    assert arm.force.type == "intera_core_msgs/EndpointState"
    assert load_arm(None) == arm  # the default


def test_the_ros_control_file_uses_the_standard_interfaces() -> None:
    arm = load_arm(ARMS / "ros_control.toml")
    assert arm.urdf is None and arm.robot_description == "/robot_description"
    assert arm.joints == ()  # from the URDF
    assert arm.force.type == "geometry_msgs/WrenchStamped"
    assert arm.gripper.interface == "gripper_action"
    assert arm.actions() == {
        "trajectory.action": "/arm_controller/follow_joint_trajectory",
        "gripper.action": "/gripper_controller/gripper_cmd",
    }
    assert arm.robot_state is not None and arm.robot_state.type == "std_msgs/Bool"


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ('states = "/robot/joint_states"', 'states = "robot joint states"', "joints.states"),
        ('states = "/robot/joint_states"', "", "missing joints.states"),
        ('axis = "norm"', 'axis = "w"', "force.axis: expected one of norm, x, y, z"),
        ('type = "intera_core_msgs/EndpointState"', 'type = "x/Y"', "force.type"),
        ('interface = "intera_io"', 'interface = "hands"', "gripper.interface"),
        ("tool_speed = 1.0", "tool_speed = -1.0", "limits.tool_speed: expected a number > 0"),
        ("tool_speed = 1.0", "tool_speed = 1.0\nspeed = 2", "unknown key limits.speed"),
        ('urdf = "sawyer"', 'urdf = "nowhere.urdf"', "kinematics.urdf: expected an existing"),
        ('urdf = "sawyer"', "", "give exactly one of urdf and robot_description"),
        ('urdf = "sawyer"', 'urdf = "sawyer"\nrobot_description = "/r"', "exactly one of"),
        ("rest = [0.00, -1.18,", "rest = [-1.18,", "kinematics.rest: expected 7 joint positions"),
        ("[limits]", "[limitz]", "unknown key limitz"),
        ('name = "Sawyer (Intera 5)"', 'name = ""', "name: expected the arm's name"),
        ("[joints]", "[frame]\nxyz = [0.1, 0.2]\n[joints]", "frame.xyz: expected three numbers"),
        ("[joints]", "[frame]\nrpy = [0, 0, true]\n[joints]", "frame.rpy: expected three"),
        ("[joints]", "[frame]\nxyz = [0, 0, nan]\n[joints]", "frame.xyz: expected three"),
        ("[joints]", "[frame]\nz = 0.2\n[joints]", "unknown key frame.z"),
        ("[joints]", '[sim]\nmodel = "kuka"\n[joints]', "sim.model: expected an existing URDF"),
        ("[joints]", "[sim]\ntip_link = 3\n[joints]", "sim.tip_link: expected a link name"),
        (
            "[joints]",
            "[sim]\ntip_beyond = -0.1\n[joints]",
            "sim.tip_beyond: expected a number >= 0",
        ),
    ],
)
def test_a_wrong_arm_file_is_refused_naming_the_key(
    tmp_path: Path, old: str, new: str, message: str
) -> None:
    assert old in SAWYER
    path = write(tmp_path, SAWYER.replace(old, new, 1))
    with pytest.raises(OptoError) as caught:
        load_arm(path)
    assert message in str(caught.value)
    assert str(path) in str(caught.value)


def test_the_panda_file_places_the_study_and_uses_franka_s_gripper() -> None:
    arm = load_arm(ARMS / "panda.toml")
    assert arm.frame == Frame(xyz=(-0.45, 0.0, 0.2), rpy=(0.0, 0.0, 0.0))
    assert arm.frame.base_in_study() == ((0.45, 0.0, -0.2), (0.0, 0.0, 0.0, 1.0))
    assert arm.robot_description == "/robot_description" and arm.tool_link == "panda_hand"
    assert arm.gripper.interface == "franka_gripper"
    assert (arm.gripper.closed, arm.gripper.epsilon, arm.gripper.open) == (0.06, 0.03, 0.08)
    assert arm.actions() == {
        "trajectory.action": "/position_joint_trajectory_controller/follow_joint_trajectory",
        "gripper.action (grasp)": "/franka_gripper/grasp",
        "gripper.action (move)": "/franka_gripper/move",
    }
    assert arm.sim.urdf().name == "panda.urdf" and arm.sim.tip_link == "panda_grasptarget"
    assert load_arm(ARMS / "sawyer.toml").frame == Frame()  # the paper's: the base's own


def test_the_ur5e_file_uses_a_robotiq_on_its_registers() -> None:
    arm = load_arm(ARMS / "ur5e.toml")
    assert arm.frame == Frame(xyz=(-0.25, 0.0, 0.0))
    assert arm.tool_link == "tool0" and arm.robot_description == "/robot_description"
    assert arm.gripper.interface == "robotiq_2f" and arm.gripper.stroke == 0.085
    assert arm.topics()["gripper.command"] == "/Robotiq2FGripperRobotOutput"
    assert arm.topics()["gripper.state"] == "/Robotiq2FGripperRobotInput"
    assert arm.actions() == {
        "trajectory.action": "/scaled_pos_joint_traj_controller/follow_joint_trajectory"
    }
    assert arm.sim.urdf().name == "ur5e.urdf" and arm.sim.tip_beyond == 0.15


def test_the_ur5e_file_loads_for_the_bridge_without_the_model_package(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """On a lab's machine the bridge reads the UR5e's URDF from /robot_description: only
    ros-sim needs airo-models, and says so."""
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util,
        "find_spec",
        lambda name, *a: None if name == "airo_models" else real(name, *a),
    )
    arm = load_arm(ARMS / "ur5e.toml")
    assert arm.sim.model == "ur5e"
    with pytest.raises(OptoError, match="airo-models, which is not installed"):
        arm.sim.urdf()


def test_a_robotiq_s_registers_span_its_stroke_speed_and_force() -> None:
    assert robotiq.command(0.085, 0.02, 20.0, 0.085) == {
        "rACT": 1, "rGTO": 1, "rATR": 0, "rPR": 0, "rSP": 0, "rFR": 0,
    }  # fmt: skip
    closed = robotiq.command(0.0, 0.15, 235.0, 0.085)
    assert (closed["rPR"], closed["rSP"], closed["rFR"]) == (255, 255, 255)
    assert robotiq.command(0.2, 1.0, 500.0, 0.085)["rPR"] == 0  # clamped to the registers
    assert robotiq.position(0.0425, 0.085) == 128
    assert robotiq.width(robotiq.position(0.03, 0.14), 0.14) == pytest.approx(0.03, abs=0.0003)


def test_a_franka_gripper_needs_its_epsilon(tmp_path: Path) -> None:
    text = (ARMS / "panda.toml").read_text(encoding="utf-8")
    path = write(tmp_path, text.replace("epsilon = 0.03", "epsilon = 0"))
    with pytest.raises(OptoError, match=re.escape("gripper.epsilon: expected a number > 0")):
        load_arm(path)
    with pytest.raises(OptoError, match=re.escape("missing gripper.epsilon")):
        load_arm(write(tmp_path, re.sub(r"\nepsilon = .*", "", text)))


@pytest.mark.parametrize(
    ("xyz", "rpy"),
    [((-0.45, 0.0, 0.2), (0.0, 0.0, 0.0)), ((0.3, -0.1, 0.25), (0.2, -0.4, 2.5))],
)
def test_the_frame_s_inverse_takes_study_points_back_to_the_base(
    xyz: tuple[float, float, float], rpy: tuple[float, float, float]
) -> None:
    """A study point p is at R p + t in the base's frame (R from roll, pitch, yaw about fixed
    axes, as URDF's origin): the base's pose in the study maps that back to p."""
    frame = Frame(xyz, rpy)
    r, pitch, y = rpy
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    ry = np.array(
        [[np.cos(pitch), 0, np.sin(pitch)], [0, 1, 0], [-np.sin(pitch), 0, np.cos(pitch)]]
    )
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    rotation = rz @ ry @ rx
    (bx, by, bz), (qx, qy, qz, qw) = frame.base_in_study()
    for point in ((0.9, 0.0, 0.25), (0.8, -0.2, 0.15), (1.0, 0.2, 0.35)):
        in_base = rotation @ np.array(point) + np.array(xyz)
        u = np.array([qx, qy, qz])  # the base's orientation in the study turns it back
        v = in_base
        back = v + 2 * qw * np.cross(u, v) + 2 * np.cross(u, np.cross(u, v))
        assert np.allclose(back + np.array([bx, by, bz]), point, atol=1e-12)


def test_an_arm_file_that_is_not_toml_or_not_there(tmp_path: Path) -> None:
    with pytest.raises(OptoError, match="not valid TOML"):
        load_arm(write(tmp_path, "name = ["))
    with pytest.raises(OptoError, match="no such file"):
        load_arm(tmp_path / "missing.toml")
    with pytest.raises(OptoError, match="nested too deep"):
        load_arm(write(tmp_path, "x = " + "[" * 50_000 + "]" * 50_000))
    latin = tmp_path / "latin.toml"
    latin.write_bytes(b"name = 'Schwei\xdfroboter'\n")
    with pytest.raises(OptoError, match="not UTF-8"):
        load_arm(latin)


def special(tmp_path: Path, kind: str) -> Path:
    if kind == "fifo":
        path = tmp_path / "arm.fifo"
        os.mkfifo(path)
        return path
    if kind == "folder":
        return tmp_path
    if kind == "device":
        return Path("/dev/zero")
    path = tmp_path / "big.toml"  # one byte over the limit, sparse
    with path.open("wb") as f:
        f.truncate(limits.ARM_BYTES + 1)
    return path


@pytest.mark.parametrize("kind", ["fifo", "folder", "device", "oversize"])
@pytest.mark.parametrize("command", ["ros-bridge", "ros-sim"])
def test_an_arm_argument_that_is_no_regular_file_is_refused(
    tmp_path: Path, kind: str, command: str
) -> None:
    """A FIFO without a writer is never waited on, /dev/zero never read without end."""
    result = runner.invoke(app, ["robot", command, "--arm", str(special(tmp_path, kind))])
    assert result.exit_code == 2, result.output
    assert "arm file" in result.output and "Traceback" not in result.output


def test_a_bad_arm_file_is_exit_2_before_ros_is_touched(tmp_path: Path) -> None:
    path = write(tmp_path, SAWYER.replace('axis = "norm"', 'axis = "w"'))
    for command in ("ros-bridge", "ros-sim"):
        result = runner.invoke(app, ["robot", command, "--arm", str(path)])
        assert result.exit_code == 2, result.output
        assert "force.axis" in result.output
        assert "Traceback" not in result.output


def test_the_message_definitions_cover_what_the_bridge_speaks() -> None:
    control = definitions("control_msgs")
    for name in ("Goal", "Result", "Feedback", "ActionGoal", "ActionResult", "ActionFeedback"):
        assert f"FollowJointTrajectory{name}" in control
        assert f"GripperCommand{name}" in control
    assert "trajectory_msgs/JointTrajectory trajectory" in control["FollowJointTrajectoryGoal"]
    intera = definitions("intera_core_msgs")
    assert {"RobotAssemblyState", "EndpointState", "IOComponentCommand", "IODeviceStatus"} <= set(
        intera
    )
    assert set(definitions("robotiq_2f_gripper_control")) == {
        "Robotiq2FGripper_robot_input",
        "Robotiq2FGripper_robot_output",
    }
    franka = definitions("franka_gripper")
    assert {"GraspGoal", "GraspResult", "MoveGoal", "MoveResult", "GraspEpsilon"} <= set(franka)
    assert franka["GraspResult"] == "bool success\nstring error"  # no `stalled`
    with pytest.raises(ValueError, match="separated by ---"):
        action_messages("Broken", "int32 a\n---\nint32 b\n")


def test_without_ros_the_ros_commands_say_how_to_install_it(tmp_path: Path) -> None:
    """A fresh process that cannot see the system's packages (OPTO_ROS_PYTHONPATH elsewhere)."""
    env = {**os.environ, "OPTO_ROS_PYTHONPATH": str(tmp_path / "no-ros")}
    opto = Path(sys.executable).with_name("opto")
    for command in ("ros-bridge", "ros-sim"):
        done = subprocess.run(
            [str(opto), "robot", command], env=env, capture_output=True, text=True, timeout=120
        )
        out = done.stdout + done.stderr
        assert done.returncode == 2, out
        assert "ROS 1 is not installed here" in out and "make ros" in out
        assert "Traceback" not in out
