"""The handover scene in one pybullet client: floor, Sawyer, table, object and a seated person.

The world frame is the robot's base frame (the top of the pedestal), so every pose in a
`RobotConfig` and every handover target is a world position. The person sits facing the robot
(toward -x) with their chest behind the paper's handover grid (x 0.8–1.0, y ±0.2,
z 0.15–0.35 m); the table stands to the robot's left (+y), which is the person's right, at the
pick-up place. Nothing in the scene stands in the arm's way between the start pose, the grid and
the pick-up place; the person's hand and arm are drawn but have no collision shape, because the
simulated person acts on the object through forces and a constraint, never through contact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from opto_cli.robot.types import Payload, RobotConfig

MODEL_PATH = Path(__file__).resolve().parent / "sawyer.urdf"

ARM_JOINTS = tuple(f"right_j{k}" for k in range(7))
HAND_LINK = "right_hand"
TIP_LINK = "right_gripper_tip"

Pose = tuple[tuple[float, float, float], tuple[float, float, float, float]]
ORIGIN: Pose = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))


@dataclass(frozen=True)
class RobotModel:
    """The arm in the scene: its URDF, its joints, the hand (the link the controller moves),
    the grasp point (where the gripper holds the object) and the base's pose in the world
    (the study's frame). The Sawyer's base is the world's origin; another arm stands on a
    pedestal where the arm file's frame puts it (ros-sim)."""

    urdf: Path
    joints: tuple[str, ...]
    hand: str
    tip: str
    base: Pose = ORIGIN
    tip_beyond: float = 0.0  # m past the tip link along its z axis (a gripper not modelled)


SAWYER = RobotModel(MODEL_PATH, ARM_JOINTS, HAND_LINK, TIP_LINK)
PEDESTAL = (0.2, 0.2)  # m: another arm's pedestal, from the floor to its base

FLOOR_Z = -0.913  # m: the floor, at the bottom of the pedestal's feet

# The object: an upright cylinder the size of a drinking glass.
OBJECT_RADIUS = 0.03  # m
OBJECT_HEIGHT = 0.12  # m
OBJECT_MASS = 0.25  # kg

TABLE_SIZE = (0.60, 0.55, 0.03)  # m: length (x), width (y), top thickness
# The person, seated facing -x on a high chair so that their chest is at the grid's height.
SEAT_Z = FLOOR_Z + 0.62  # m: top of the seat
TORSO_X = 1.42  # m: centre of the torso (its front, the chest, is at TORSO_X - 0.11)
TORSO_SIZE = (0.22, 0.38, 0.58)  # m: depth, width, hip to shoulder
SHOULDER = (TORSO_X, 0.2, SEAT_Z + 0.55)  # the person's right shoulder (the robot's +y side)
HAND_REST = (1.18, 0.16, SEAT_Z + 0.17)  # where the person's hand rests, on the right thigh
EYE = (TORSO_X - 0.08, 0.0, SEAT_Z + 0.78)  # the seated person's eyes, above the chest
LOOK = (0.45, 0.0, 0.05)  # where they look: the robot reaching toward them
HAND_SIZE = (0.08, 0.035, 0.09)  # m: the hand as a box (width, thickness, length along the arm)
UPPER_ARM = 0.31  # m, shoulder to elbow
FOREARM = 0.31  # m, elbow to the centre of the hand

WOOD = (0.62, 0.45, 0.28, 1.0)
FLOOR = (0.85, 0.85, 0.82, 1.0)
SKIN = (0.87, 0.68, 0.55, 1.0)
SHIRT = (0.2, 0.35, 0.6, 1.0)
TROUSERS = (0.25, 0.25, 0.3, 1.0)
CHAIR = (0.15, 0.15, 0.15, 1.0)
OBJECT_COLOUR = (0.1, 0.55, 0.3, 1.0)


@dataclass(frozen=True)
class Scene:
    """Body and link ids of one loaded scene, and the geometry the controller needs."""

    robot: int
    joints: tuple[int, ...]  # pybullet joint indices of right_j0..right_j6
    lower: tuple[float, ...]  # joint limits, rad
    upper: tuple[float, ...]
    efforts: tuple[float, ...]  # N·m
    velocities: tuple[float, ...]  # rad/s
    hand: int  # link index of right_hand
    tip: int  # link index of right_gripper_tip
    tip_offset: float  # m from right_hand to the grasp point, along the hand's z axis
    object: int
    object_rest: tuple[float, float, float]  # the object's centre resting at the pick-up place
    table: int
    table_top: float  # m, z of the table's top surface
    person: tuple[int, ...]  # the person's static body parts (and chair)
    obstacles: tuple[int, ...]  # everything static the arm must not touch: floor, table, person
    moving_links: frozenset[int]  # the robot's links that move (right_l0 and beyond)
    hand_body: int  # the person's hand (visual only, like the arm)
    arm_body: int  # the person's right upper arm
    forearm_body: int  # and forearm
    floor: int
    tip_beyond: float = 0.0  # m from the tip link to the grasp point, along the link's z axis


def grasp_point(p: Any, c: int, sc: Scene) -> tuple[Any, Any]:
    """Where the gripper holds the object (position, orientation): the tip link, or past it."""
    tip = p.getLinkState(sc.robot, sc.tip, computeForwardKinematics=1, physicsClientId=c)
    if not sc.tip_beyond:
        return tip[4], tip[5]
    pos, orn = p.multiplyTransforms(tip[4], tip[5], (0.0, 0.0, sc.tip_beyond), (0.0, 0.0, 0.0, 1.0))
    return pos, orn


def load_robot(
    p: Any, client: int, model: RobotModel = SAWYER, visuals: bool = True
) -> tuple[int, dict[str, int], dict[str, int]]:
    """Load the arm's model; return its id and joint-name and link-name index maps. Without
    `visuals` its visual meshes are not read: nothing draws it, and its physics is the same
    (collision shapes and inertias are the file's either way), in a tenth of the CPU for the
    Panda's and the UR5e's meshes (0.6 -> 0.06 s)."""
    flags = p.URDF_USE_INERTIA_FROM_FILE | (0 if visuals else p.URDF_IGNORE_VISUAL_SHAPES)
    robot = p.loadURDF(
        str(model.urdf),
        basePosition=model.base[0],
        baseOrientation=model.base[1],
        useFixedBase=True,
        flags=flags,
        physicsClientId=client,
    )
    joints: dict[str, int] = {}
    links: dict[str, int] = {}
    for i in range(p.getNumJoints(robot, physicsClientId=client)):
        info = p.getJointInfo(robot, i, physicsClientId=client)
        joints[info[1].decode()] = i
        links[info[12].decode()] = i
    return robot, joints, links


def _descendants(p: Any, client: int, robot: int, joint: int) -> set[int]:
    """The links moved by `joint`: its child link and every link below it."""
    parents = {
        i: p.getJointInfo(robot, i, physicsClientId=client)[16]
        for i in range(p.getNumJoints(robot, physicsClientId=client))
    }
    found = {joint}
    for i in sorted(parents):
        if parents[i] in found:
            found.add(i)
    return found


def tip_offset(
    p: Any, client: int, robot: int, links: dict[str, int], model: RobotModel = SAWYER
) -> float:
    """The grasp point's distance from the hand (along the hand's z axis), read from the model."""
    hand = p.getLinkState(
        robot, links[model.hand], computeForwardKinematics=1, physicsClientId=client
    )
    tip = p.getLinkState(
        robot, links[model.tip], computeForwardKinematics=1, physicsClientId=client
    )
    return math.dist(hand[4], tip[4])


def object_rest(config: RobotConfig, offset: float) -> tuple[float, float, float]:
    """Where the object's centre rests: under the gripper at the pick pose (pointing down)."""
    x, y, z = config.pick
    return (x, y, z - offset)


def build_scene(
    p: Any,
    client: int,
    config: RobotConfig,
    payload: Payload | None = None,
    model: RobotModel = SAWYER,
    visuals: bool = True,
) -> Scene:
    """Create every body of the handover scene in `client` (gravity and timestep included).

    The object is the drinking glass below, or the protocol's `payload`: a box of its size and
    mass standing on the same table (the table stays where the glass puts it, so the arm's
    plans and the planner's twin are the same for every object). The arm is the Sawyer, or
    `model` (ros-sim's other arms); without `visuals`, without its meshes (`load_robot`), for a
    scene nothing draws."""
    p.resetSimulation(physicsClientId=client)
    p.setGravity(0, 0, -9.81, physicsClientId=client)
    p.setTimeStep(config.timestep, physicsClientId=client)
    p.setPhysicsEngineParameter(
        numSolverIterations=int(config.solver_iterations),
        deterministicOverlappingPairs=1,
        physicsClientId=client,
    )

    robot, joint_ids, link_ids = load_robot(p, client, model, visuals)
    joints = tuple(joint_ids[name] for name in model.joints)
    infos = [p.getJointInfo(robot, j, physicsClientId=client) for j in joints]
    offset = tip_offset(p, client, robot, link_ids, model) + model.tip_beyond
    for link in range(-1, p.getNumJoints(robot, physicsClientId=client)):
        p.changeDynamics(robot, link, linearDamping=0, angularDamping=0, physicsClientId=client)

    def box(
        half: tuple[float, float, float],
        pos: tuple[float, float, float],
        colour: tuple[float, float, float, float],
        collide: bool = True,
        orn: tuple[float, float, float, float] = (0, 0, 0, 1),
    ) -> int:
        vis = p.createVisualShape(
            p.GEOM_BOX, halfExtents=half, rgbaColor=colour, physicsClientId=client
        )
        col = (
            p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=client)
            if collide
            else -1
        )
        return int(
            p.createMultiBody(
                baseMass=0,
                baseCollisionShapeIndex=col,
                baseVisualShapeIndex=vis,
                basePosition=pos,
                baseOrientation=orn,
                physicsClientId=client,
            )
        )

    def capsule(
        radius: float,
        length: float,
        pos: tuple[float, float, float],
        colour: tuple[float, float, float, float],
        orn: tuple[float, float, float, float] = (0, 0, 0, 1),
    ) -> int:
        vis = p.createVisualShape(
            p.GEOM_CAPSULE, radius=radius, length=length, rgbaColor=colour, physicsClientId=client
        )
        return int(
            p.createMultiBody(
                baseMass=0,
                baseVisualShapeIndex=vis,
                basePosition=pos,
                baseOrientation=orn,
                physicsClientId=client,
            )
        )

    floor_col = p.createCollisionShape(
        p.GEOM_BOX, halfExtents=(6.0, 6.0, 0.01), physicsClientId=client
    )
    floor_vis = p.createVisualShape(
        p.GEOM_BOX, halfExtents=(6.0, 6.0, 0.001), rgbaColor=FLOOR, physicsClientId=client
    )
    floor = p.createMultiBody(
        baseMass=0,
        baseCollisionShapeIndex=floor_col,
        baseVisualShapeIndex=floor_vis,
        basePosition=(0.5, 0, FLOOR_Z - 0.01),
        physicsClientId=client,
    )

    # The table: its top carries the object at the pick-up place; it extends away from the
    # robot's centre line so that the reach paths (|y| <= 0.2) stay clear of it.
    rest = object_rest(config, offset)
    top = rest[2] - OBJECT_HEIGHT / 2
    side = 1.0 if rest[1] >= 0 else -1.0
    tx, ty = rest[0], rest[1] + side * 0.12
    lx, ly, lz = TABLE_SIZE
    table = box((lx / 2, ly / 2, lz / 2), (tx, ty, top - lz / 2), WOOD)
    legs = []
    leg_h = top - lz - FLOOR_Z
    for sx in (-1, 1):
        for sy in (-1, 1):
            legs.append(
                box(
                    (0.02, 0.02, leg_h / 2),
                    (tx + sx * (lx / 2 - 0.04), ty + sy * (ly / 2 - 0.04), FLOOR_Z + leg_h / 2),
                    WOOD,
                )
            )

    if model != SAWYER:  # the Sawyer's model has its own pedestal; another arm stands on this
        (bx, by, bz), _ = model.base
        column = (PEDESTAL[0] / 2, PEDESTAL[1] / 2, (bz - FLOOR_Z) / 2)
        legs.append(box(column, (bx, by, (bz + FLOOR_Z) / 2), CHAIR))

    # The person and their chair, static. Their right (robot +y) hand does the handover.
    d, w, h = TORSO_SIZE
    parts = [
        box((d / 2, w / 2, h / 2), (TORSO_X, 0, SEAT_Z + h / 2), SHIRT),
        box((0.06, 0.05, 0.05), (TORSO_X, 0, SEAT_Z + h + 0.05), SKIN),  # neck
        box((0.1, 0.08, 0.115), (TORSO_X - 0.01, 0, SEAT_Z + h + 0.2), SKIN),  # head
        box((0.23, 0.075, 0.07), (TORSO_X - 0.2, 0.1, SEAT_Z + 0.07), TROUSERS),  # thighs
        box((0.23, 0.075, 0.07), (TORSO_X - 0.2, -0.1, SEAT_Z + 0.07), TROUSERS),
        box(
            (0.05, 0.05, (SEAT_Z - FLOOR_Z) / 2),
            (TORSO_X - 0.4, 0.1, (SEAT_Z + FLOOR_Z) / 2),
            TROUSERS,
        ),  # shins
        box(
            (0.05, 0.05, (SEAT_Z - FLOOR_Z) / 2),
            (TORSO_X - 0.4, -0.1, (SEAT_Z + FLOOR_Z) / 2),
            TROUSERS,
        ),
        box((0.24, 0.24, 0.025), (TORSO_X - 0.05, 0, SEAT_Z - 0.025), CHAIR),  # seat
        box((0.025, 0.22, 0.28), (TORSO_X + 0.16, 0, SEAT_Z + 0.3), CHAIR),  # backrest
        box(
            (0.03, 0.03, (SEAT_Z - 0.05 - FLOOR_Z) / 2),
            (TORSO_X - 0.05, 0, (SEAT_Z - 0.05 + FLOOR_Z) / 2),
            CHAIR,
        ),  # post
    ]
    # The left arm hangs along the body, resting on the left thigh.
    parts.append(
        capsule(
            0.04,
            0.42,
            (TORSO_X - 0.1, -0.23, SEAT_Z + 0.33),
            SHIRT,
            orn=p.getQuaternionFromEuler((0, -0.5, 0)),
        ),
    )
    hand_half = (HAND_SIZE[0] / 2, HAND_SIZE[1] / 2, HAND_SIZE[2] / 2)
    hand_body = box(hand_half, HAND_REST, SKIN, collide=False)
    arm_body = capsule(0.045, UPPER_ARM - 0.07, SHOULDER, SHIRT)
    forearm_body = capsule(0.035, FOREARM - 0.09, SHOULDER, SKIN)

    if payload is None:
        obj_col = p.createCollisionShape(
            p.GEOM_CYLINDER, radius=OBJECT_RADIUS, height=OBJECT_HEIGHT, physicsClientId=client
        )
        obj_vis = p.createVisualShape(
            p.GEOM_CYLINDER,
            radius=OBJECT_RADIUS,
            length=OBJECT_HEIGHT,
            rgbaColor=OBJECT_COLOUR,
            physicsClientId=client,
        )
        mass = OBJECT_MASS
    else:
        half = tuple(v / 2 for v in payload.size)
        obj_col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=client)
        obj_vis = p.createVisualShape(
            p.GEOM_BOX, halfExtents=half, rgbaColor=OBJECT_COLOUR, physicsClientId=client
        )
        mass = payload.mass
        rest = (rest[0], rest[1], top + payload.size[2] / 2)
    obj = p.createMultiBody(
        baseMass=mass,
        baseCollisionShapeIndex=obj_col,
        baseVisualShapeIndex=obj_vis,
        basePosition=rest,
        physicsClientId=client,
    )
    p.changeDynamics(obj, -1, lateralFriction=0.8, physicsClientId=client)
    # The held object passes between the fingers and never pushes the arm: the grasp is a
    # constraint, so contacts between them would only fight it.
    for link in range(-1, p.getNumJoints(robot, physicsClientId=client)):
        p.setCollisionFilterPair(robot, obj, link, -1, 0, physicsClientId=client)

    return Scene(
        robot=robot,
        joints=joints,
        lower=tuple(float(i[8]) for i in infos),
        upper=tuple(float(i[9]) for i in infos),
        efforts=tuple(float(i[10]) for i in infos),
        velocities=tuple(float(i[11]) for i in infos),
        hand=link_ids[model.hand],
        tip=link_ids[model.tip],
        tip_offset=offset,
        object=obj,
        object_rest=rest,
        table=table,
        table_top=top,
        person=tuple(parts),
        obstacles=(floor, table, *legs, *parts),
        moving_links=frozenset(_descendants(p, client, robot, joint_ids[model.joints[0]])),
        hand_body=hand_body,
        arm_body=arm_body,
        forearm_body=forearm_body,
        floor=floor,
        tip_beyond=model.tip_beyond,
    )


def _along_z(u: tuple[float, float, float]) -> tuple[float, float, float, float]:
    """The rotation taking the z axis onto the unit vector `u` (quaternion x, y, z, w)."""
    ux, uy, uz = u
    ax, ay = -uy, ux  # the axis z × u, whose z component is 0
    s = math.hypot(ax, ay)
    if s < 1e-9:
        return (0.0, 0.0, 0.0, 1.0) if uz > 0 else (1.0, 0.0, 0.0, 0.0)
    half = math.atan2(s, uz) / 2
    k = math.sin(half) / s
    return (ax * k, ay * k, 0.0, math.cos(half))


def arm_segments(
    hand: tuple[float, float, float] | list[float],
) -> tuple[Pose, Pose, tuple[float, float, float, float]]:
    """Poses of the upper arm and forearm reaching from the right shoulder to `hand`, and the
    hand's orientation (along the forearm). The elbow bends down and outward; beyond the arm's
    length the shoulder leans toward the hand."""
    hx, hy, hz = hand[0], hand[1], hand[2]
    sx, sy, sz = SHOULDER
    dx, dy, dz = hx - sx, hy - sy, hz - sz
    d = math.sqrt(dx * dx + dy * dy + dz * dz)
    ux, uy, uz = dx / d, dy / d, dz / d
    reach = UPPER_ARM + FOREARM - 1e-3
    if d > reach:
        sx, sy, sz = hx - ux * reach, hy - uy * reach, hz - uz * reach
        d = reach
    # elbow: the two segments' circle, at its lowest-and-outermost point
    a = (UPPER_ARM**2 - FOREARM**2 + d * d) / (2 * d)
    h = math.sqrt(max(UPPER_ARM**2 - a * a, 0.0))
    bx, by, bz = 0.0, 0.45, -1.0  # bend hint: down, and out to the person's right (+y)
    dot = bx * ux + by * uy + bz * uz
    nx, ny, nz = bx - dot * ux, by - dot * uy, bz - dot * uz
    n = math.sqrt(nx * nx + ny * ny + nz * nz) or 1.0
    ex, ey, ez = sx + a * ux + h * nx / n, sy + a * uy + h * ny / n, sz + a * uz + h * nz / n

    def segment(p0: tuple[float, float, float], p1: tuple[float, float, float]) -> Pose:
        vx, vy, vz = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
        length = math.sqrt(vx * vx + vy * vy + vz * vz) or 1.0
        centre = (p0[0] + vx / 2, p0[1] + vy / 2, p0[2] + vz / 2)
        return centre, _along_z((vx / length, vy / length, vz / length))

    upper = segment((sx, sy, sz), (ex, ey, ez))
    fore = segment((ex, ey, ez), (hx, hy, hz))
    return upper, fore, fore[1]


def participant_camera() -> tuple[float, float, float, tuple[float, float, float]]:
    """pybullet's window camera (distance, yaw, pitch in degrees, target) at the person's eyes,
    so the window shows what the participant sees. pybullet puts the camera at target +
    distance * (sin yaw cos pitch, -cos yaw cos pitch, -sin pitch)."""
    d = [e - t for e, t in zip(EYE, LOOK, strict=True)]
    distance = math.sqrt(sum(v * v for v in d))
    pitch = -math.degrees(math.asin(d[2] / distance))
    yaw = math.degrees(math.atan2(d[0], -d[1]))
    return distance, yaw, pitch, LOOK


def grasp_where_it_is(
    p: Any, c: int, sc: Scene, tip: Any, obj_pos: Any, obj_orn: Any
) -> tuple[int, Any, Any]:
    """Fix the object to the tool as they stand (the gripper closed on it): the constraint and
    the object's pose in the tool's frame."""
    inv_pos, inv_orn = p.invertTransform(tip[4], tip[5])
    rel_pos, rel_orn = p.multiplyTransforms(inv_pos, inv_orn, obj_pos, obj_orn)
    grasp = p.createConstraint(
        sc.robot,
        sc.tip,
        sc.object,
        -1,
        p.JOINT_FIXED,
        (0, 0, 0),
        rel_pos,
        (0, 0, 0),
        rel_orn,
        (0, 0, 0, 1),
        physicsClientId=c,
    )
    return int(grasp), rel_pos, rel_orn
