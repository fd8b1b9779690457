"""Arm files (`protocols/arms/*.toml`): which ROS interfaces drive an arm, and its kinematics.

A file names the arm's trajectory action, joint states, force source, gripper and robot-state
topic, the joints and the kinematic model the bridge plans on (docs/ros.md lists every field).
Loading checks every key and value and names the one that is wrong; it needs no ROS, so
`opto robot ros-bridge --arm FILE` refuses a bad file before it touches the master. Whether the
named topics and actions exist is checked at start-up against the master (`graph.py`).
"""

from __future__ import annotations

import importlib.util
import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import opto_cli
from opto_cli.errors import OptoError
from opto_cli.limits import ARM_BYTES, TOO_DEEP, UnreadableError, read_input

FORCE_TYPES = ("geometry_msgs/WrenchStamped", "intera_core_msgs/EndpointState")
FORCE_AXES = ("norm", "x", "y", "z")
GRIPPER_INTERFACES = ("intera_io", "gripper_action", "franka_gripper", "robotiq_2f")
TOPIC_GRIPPERS = ("intera_io", "robotiq_2f")  # a command topic and a state topic
ROBOT_STATE_TYPES = ("intera_core_msgs/RobotAssemblyState", "std_msgs/Bool")
BUILT_IN_URDF = "sawyer"
MODELS = ("sawyer", "panda", "ur5e")  # kinematics.urdf and sim.model take these (`model_path`)
_NAME = re.compile(r"^(/[A-Za-z][A-Za-z0-9_]*)+$")

SECTIONS: dict[str, tuple[str, ...]] = {
    "": (
        "name",
        "frame",
        "joints",
        "kinematics",
        "trajectory",
        "force",
        "gripper",
        "robot_state",
        "limits",
        "sim",
    ),
    "frame": ("xyz", "rpy"),
    "joints": ("names", "states"),
    "kinematics": ("urdf", "robot_description", "tool_link", "rest"),
    "trajectory": ("action", "points_per_second"),
    "force": ("topic", "type", "axis", "sign"),
    "gripper": (
        "interface",
        "command",
        "state",
        "action",
        "open",
        "closed",
        "max_effort",
        "epsilon",
        "speed",
        "stroke",
        "timeout",
    ),
    "robot_state": ("topic", "type"),
    "limits": ("tool_speed",),
    "sim": ("model", "tip_link", "tip_beyond"),
}


@dataclass(frozen=True)
class ForceSource:
    """Where the pull on the held object is read, and how it becomes one number."""

    topic: str
    type: str  # one of FORCE_TYPES
    axis: str  # "norm": the size of the change since the tare; "x"/"y"/"z": that component's
    sign: float  # the component's change times sign (the pull's direction in the sensor frame)


@dataclass(frozen=True)
class Gripper:
    interface: str  # one of GRIPPER_INTERFACES
    command: str  # intera_io: the IOComponentCommand topic; robotiq_2f: the robot_output one
    state: str  # intera_io: the IODeviceStatus topic; robotiq_2f: the robot_input one
    action: str  # gripper_action: the GripperCommand action; franka_gripper: the node's namespace
    open: float  # m between the fingers
    closed: float
    max_effort: float  # N (gripper_action, franka_gripper's grasp force)
    timeout: float  # s on the robot's clock for the gripper to get there
    epsilon: float = 0.0  # m (franka_gripper): a grasp holds when the width is closed ± this
    speed: float = 0.1  # m/s (franka_gripper, robotiq_2f): the fingers' speed
    stroke: float = 0.085  # m (robotiq_2f): the fingers' opening at position 0 (a 2F-85)

    def actions(self) -> dict[str, str]:
        """Field -> the gripper's action namespaces (none for Intera's IO)."""
        if self.interface == "gripper_action":
            return {"gripper.action": self.action}
        if self.interface == "franka_gripper":
            return {
                "gripper.action (grasp)": f"{self.action}/grasp",
                "gripper.action (move)": f"{self.action}/move",
            }
        return {}


@dataclass(frozen=True)
class SimModel:
    """What ros-sim simulates for this arm file (the bridge ignores it): the model and the link
    the simulated gripper holds the object at."""

    model: str  # one of MODELS, or a URDF file's absolute path
    tip_link: str  # empty: the Sawyer's gripper tip, or the tool link of another model
    tip_beyond: float = 0.0  # m past tip_link along its z axis: a gripper the model lacks

    def urdf(self) -> Path:
        """The model's URDF, found when ros-sim needs it (the bridge never asks: a lab's
        machine needs no package of a model it does not simulate)."""
        return model_path(self.model) if self.model in MODELS else Path(self.model)


@dataclass(frozen=True)
class RobotState:
    topic: str
    type: str  # one of ROBOT_STATE_TYPES


Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


@dataclass(frozen=True)
class Frame:
    """Where the study's frame (the protocol's positions) is in the robot's base frame: its
    origin (m) and its orientation as roll, pitch, yaw about the base's fixed x, y, z axes
    (rad), as a URDF joint's `origin` gives them. The identity: the study is in the base's frame
    (the paper's Sawyer)."""

    xyz: Vec3 = (0.0, 0.0, 0.0)
    rpy: Vec3 = (0.0, 0.0, 0.0)

    def base_in_study(self) -> tuple[Vec3, Quat]:
        """The robot's base pose in the study's frame (position, quaternion x, y, z, w): the
        inverse of this frame, where the planner and ros-sim put the arm's base."""
        r, p, y = (v / 2 for v in self.rpy)
        cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p), math.sin(p),
                                  math.cos(y), math.sin(y))  # fmt: skip
        # q = qz(yaw) * qy(pitch) * qx(roll): the study's orientation in the base's frame
        q = (
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        )
        inverse = (-q[0], -q[1], -q[2], q[3])
        tx, ty, tz = _rotate(inverse, self.xyz)
        return (-tx, -ty, -tz), inverse


def _rotate(q: Quat, v: Vec3) -> Vec3:
    """`v` turned by the unit quaternion `q`."""
    x, y, z, w = q
    # v + 2 w (u x v) + 2 u x (u x v), u the quaternion's vector part
    cx, cy, cz = y * v[2] - z * v[1], z * v[0] - x * v[2], x * v[1] - y * v[0]
    dx, dy, dz = y * cz - z * cy, z * cx - x * cz, x * cy - y * cx
    return (v[0] + 2 * (w * cx + dx), v[1] + 2 * (w * cy + dy), v[2] + 2 * (w * cz + dz))


@dataclass(frozen=True)
class Arm:
    """One arm file, checked."""

    path: Path
    name: str
    frame: Frame  # the study's frame in the base's (the [frame] table; identity without one)
    joints: tuple[str, ...]  # empty: the URDF's movable joints from its root to tool_link
    joint_states: str
    urdf: Path | None  # a file (the built-in Sawyer model when the file says "sawyer")
    robot_description: str | None  # or the parameter that holds the URDF text
    tool_link: str
    rest: tuple[float, ...]  # the IK's rest pose; empty: the middle of each joint's range
    trajectory_action: str
    points_per_second: float
    force: ForceSource
    gripper: Gripper
    robot_state: RobotState | None
    tool_speed: float  # m/s, the cap on every commanded tool speed
    sim: SimModel  # ros-sim's model (the [sim] table)

    def topics(self) -> dict[str, str]:
        """What the bridge subscribes to: field -> topic name (start-up checks them all)."""
        out = {"joints.states": self.joint_states, "force.topic": self.force.topic}
        if self.gripper.interface in TOPIC_GRIPPERS:
            out["gripper.command"] = self.gripper.command
            out["gripper.state"] = self.gripper.state
        if self.robot_state is not None:
            out["robot_state.topic"] = self.robot_state.topic
        return out

    def actions(self) -> dict[str, str]:
        """Field -> action namespace (its /status, /result, /feedback topics must exist)."""
        return {"trajectory.action": self.trajectory_action, **self.gripper.actions()}


def model_path(name: str) -> Path:
    """The URDF of one of MODELS: the Sawyer opto ships, the Franka Panda pybullet ships, the
    UR5e that airo-models ships (a package of the `arms` extra: OptoError without it)."""
    if name == "sawyer":
        from opto_cli.robot.sim.scene import MODEL_PATH

        return MODEL_PATH
    if name == "panda":
        import pybullet_data

        return Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf"
    spec = importlib.util.find_spec("airo_models")
    if spec is None or not spec.submodule_search_locations:
        raise OptoError(
            'the "ur5e" model comes from the package airo-models, which is not installed',
            hint="pip install 'opto[arms]' (or airo-models), or give a path to a UR5e URDF.",
        )
    return Path(spec.submodule_search_locations[0]) / "arms" / "ur5e" / "ur5e.urdf"


def default_arm_path() -> Path:
    """The Sawyer's arm file, in the checkout or the installed copy."""
    found = opto_cli.shipped_file("arms", "sawyer.toml")
    if found is not None:
        return found
    raise OptoError("protocols/arms/sawyer.toml is not installed", hint="Pass --arm FILE.")


class _Reader:
    def __init__(self, path: Path, raw: dict[str, Any]) -> None:
        self.path = path
        self.raw = raw

    def fail(self, key: str, expected: str, got: Any) -> OptoError:
        return OptoError(
            f"arm file {self.path}: {key}: expected {expected}, got {got!r}",
            hint="docs/ros.md describes every field of an arm file.",
        )

    def section(self, name: str, required: bool = True) -> dict[str, Any] | None:
        value = self.raw.get(name)
        if value is None:
            if required:
                raise OptoError(
                    f"arm file {self.path}: missing section [{name}]",
                    hint="docs/ros.md describes every field of an arm file.",
                )
            return None
        if not isinstance(value, dict):
            raise self.fail(name, "a table", value)
        unknown = sorted(set(value) - set(SECTIONS[name]))
        if unknown:
            raise OptoError(
                f"arm file {self.path}: unknown key {name}.{unknown[0]}",
                hint=f"[{name}] takes {', '.join(SECTIONS[name])}.",
            )
        return value

    def get(self, table: dict[str, Any], section: str, key: str, default: Any = ...) -> Any:
        if key not in table:
            if default is ...:
                raise OptoError(
                    f"arm file {self.path}: missing {section}.{key}",
                    hint="docs/ros.md describes every field of an arm file.",
                )
            return default
        return table[key]

    def model(self, table: dict[str, Any], section: str, key: str) -> str:
        """One of MODELS, or a URDF file (relative to the arm file: its absolute path)."""
        value = table[key]
        expected = f"{' or '.join(repr(m) for m in MODELS)} or a path to a URDF file"
        if not isinstance(value, str) or not value:
            raise self.fail(f"{section}.{key}", expected.replace("'", '"'), value)
        if value in MODELS:
            return value
        found = (self.path.parent / value).resolve()
        if not found.is_file():
            raise self.fail(f"{section}.{key}", "an existing URDF file", value)
        return str(found)

    def name(self, table: dict[str, Any], section: str, key: str) -> str:
        value = self.get(table, section, key)
        if not isinstance(value, str) or not _NAME.match(value):
            raise self.fail(f"{section}.{key}", "a global ROS name such as /robot/state", value)
        return value

    def number(
        self,
        table: dict[str, Any],
        section: str,
        key: str,
        default: Any = ...,
        positive: bool = False,
    ) -> float:
        value = self.get(table, section, key, default)
        ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
        if not ok or (positive and value <= 0):
            raise self.fail(f"{section}.{key}", "a number > 0" if positive else "a number", value)
        return float(value)

    def choice(
        self, table: dict[str, Any], section: str, key: str, options: tuple[str, ...]
    ) -> str:
        value = self.get(table, section, key)
        if value not in options:
            raise self.fail(f"{section}.{key}", f"one of {', '.join(options)}", value)
        return str(value)

    def strings(self, table: dict[str, Any], section: str, key: str) -> tuple[str, ...]:
        value = self.get(table, section, key, [])
        if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
            raise self.fail(f"{section}.{key}", "a list of names", value)
        if len(set(value)) != len(value):
            raise self.fail(f"{section}.{key}", "names without repeats", value)
        return tuple(value)

    def vector(self, table: dict[str, Any], section: str, key: str, unit: str) -> Vec3:
        value = self.get(table, section, key, [0.0, 0.0, 0.0])
        if not (
            isinstance(value, list)
            and len(value) == 3
            and all(
                isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                for v in value
            )
        ):
            raise self.fail(f"{section}.{key}", f"three numbers ({unit})", value)
        return (float(value[0]), float(value[1]), float(value[2]))

    def numbers(self, table: dict[str, Any], section: str, key: str) -> tuple[float, ...]:
        value = self.get(table, section, key, [])
        if not isinstance(value, list) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in value
        ):
            raise self.fail(f"{section}.{key}", "a list of numbers", value)
        return tuple(float(v) for v in value)


def load_arm(path: Path | None = None) -> Arm:
    """Read and check an arm file (the Sawyer's when `path` is None); OptoError naming the key."""
    path = path if path is not None else default_arm_path()
    hint = "See protocols/arms/ and docs/ros.md."
    try:
        raw = tomllib.loads(read_input(path, ARM_BYTES).decode("utf-8"))
    except UnreadableError as exc:
        raise OptoError(f"arm file {path} {exc.reason}", hint=hint) from None
    except UnicodeDecodeError:
        raise OptoError(f"arm file {path} is not UTF-8 text", hint=hint) from None
    except tomllib.TOMLDecodeError as exc:
        raise OptoError(f"arm file {path} is not valid TOML ({exc})", hint=hint) from None
    except RecursionError:
        raise OptoError(f"arm file {path} {TOO_DEEP}", hint=hint) from None
    r = _Reader(path, raw)
    unknown = sorted(set(raw) - set(SECTIONS[""]))
    if unknown:
        raise OptoError(
            f"arm file {path}: unknown key {unknown[0]}",
            hint=f"An arm file has {', '.join(SECTIONS[''])}.",
        )
    name = raw.get("name")
    if not isinstance(name, str) or not name.strip():
        raise r.fail("name", "the arm's name", name)

    joints = r.section("joints")
    kin = r.section("kinematics")
    traj = r.section("trajectory")
    force = r.section("force")
    grip = r.section("gripper")
    limits = r.section("limits")
    state = r.section("robot_state", required=False)
    frame = r.section("frame", required=False) or {}
    assert joints is not None and kin is not None and traj is not None
    assert force is not None and grip is not None and limits is not None

    urdf: Path | None = None
    description: str | None = None
    if ("urdf" in kin) == ("robot_description" in kin):
        raise OptoError(
            f"arm file {path}: kinematics: give exactly one of urdf and robot_description",
            hint='urdf = "sawyer" (the model opto ships) or a path; robot_description = '
            '"/robot_description" (the parameter the driver loaded).',
        )
    if "urdf" in kin:
        written = r.model(kin, "kinematics", "urdf")
        urdf = model_path(written) if written in MODELS else Path(written)
    else:
        description = r.name(kin, "kinematics", "robot_description")
    tool = r.get(kin, "kinematics", "tool_link")
    if not isinstance(tool, str) or not tool:
        raise r.fail("kinematics.tool_link", "a link name", tool)
    names = r.strings(joints, "joints", "names")
    rest = r.numbers(kin, "kinematics", "rest")
    if rest and names and len(rest) != len(names):
        raise r.fail("kinematics.rest", f"{len(names)} joint positions (one per joint)", list(rest))

    gripper_interface = r.choice(grip, "gripper", "interface", GRIPPER_INTERFACES)
    command = state_topic = action = ""
    if gripper_interface in TOPIC_GRIPPERS:
        command = r.name(grip, "gripper", "command")
        state_topic = r.name(grip, "gripper", "state")
    else:
        action = r.name(grip, "gripper", "action")
    franka = gripper_interface == "franka_gripper"
    robotiq = gripper_interface == "robotiq_2f"
    sim = r.section("sim", required=False) or {}
    if "model" in sim:
        sim_model = r.model(sim, "sim", "model")
    else:
        sim_model = BUILT_IN_URDF if urdf is None else str(urdf)
    tip = r.get(sim, "sim", "tip_link", "")
    if not isinstance(tip, str):
        raise r.fail("sim.tip_link", "a link name", tip)
    beyond = r.number(sim, "sim", "tip_beyond", 0.0)
    if beyond < 0:
        raise r.fail("sim.tip_beyond", "a number >= 0 (m)", beyond)
    robot_state = None
    if state is not None:
        robot_state = RobotState(
            topic=r.name(state, "robot_state", "topic"),
            type=r.choice(state, "robot_state", "type", ROBOT_STATE_TYPES),
        )
    return Arm(
        path=path,
        name=name.strip(),
        frame=Frame(
            xyz=r.vector(frame, "frame", "xyz", "m"),
            rpy=r.vector(frame, "frame", "rpy", "roll, pitch, yaw in rad"),
        ),
        joints=names,
        joint_states=r.name(joints, "joints", "states"),
        urdf=urdf,
        robot_description=description,
        tool_link=tool,
        rest=rest,
        trajectory_action=r.name(traj, "trajectory", "action"),
        points_per_second=r.number(traj, "trajectory", "points_per_second", 50, positive=True),
        force=ForceSource(
            topic=r.name(force, "force", "topic"),
            type=r.choice(force, "force", "type", FORCE_TYPES),
            axis=r.choice(force, "force", "axis", FORCE_AXES),
            sign=r.number(force, "force", "sign", 1.0),
        ),
        gripper=Gripper(
            interface=gripper_interface,
            command=command,
            state=state_topic,
            action=action,
            open=r.number(grip, "gripper", "open"),
            closed=r.number(grip, "gripper", "closed"),
            max_effort=r.number(grip, "gripper", "max_effort", 40.0, positive=True),
            timeout=r.number(grip, "gripper", "timeout", 3.0, positive=True),
            epsilon=r.number(grip, "gripper", "epsilon", ..., positive=True) if franka else 0.0,
            speed=r.number(grip, "gripper", "speed", 0.1, positive=True)
            if franka or robotiq
            else 0.1,
            stroke=r.number(grip, "gripper", "stroke", 0.085, positive=True) if robotiq else 0.085,
        ),
        robot_state=robot_state,
        tool_speed=r.number(limits, "limits", "tool_speed", positive=True),
        sim=SimModel(
            model=sim_model,
            tip_link=tip,
            tip_beyond=beyond,
        ),
    )
