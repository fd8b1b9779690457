"""Joint-space plans for the hand's motions, by inverse kinematics on a kinematic twin.

The twin is a second copy of the scene in its own headless pybullet client: solving IK there
(which moves the twin's joints) never disturbs the simulation, and a plan depends only on its
inputs, never on what the simulated robot did before. Plans are cached on their inputs, and a
closed planner's twin is kept loaded for the next planner of the same scene. The twin also
checks every waypoint for contact between the arm and the table, the floor or the person: a
plan through them is no plan (as MoveIt would find no collision-free trajectory).

Two kinds of plan, both "joint positions as a function of the distance the hand has travelled",
so the controller can time either with a trapezoidal speed profile:
- a line: the hand on a straight Cartesian line, solved waypoint by waypoint, each from its
  predecessor (the reach, the descent to the object);
- a joint move: straight in joint space between two solved poses, the hand's arc length measured
  by forward kinematics (the moves between fixed poses).

IK is pybullet's damped least squares with joint limits. The first pass pulls the redundant
joints toward Rethink's `neutral` pose, which keeps the arm elbow-up with the gripper pointing
forward and down at every handover target; refinement passes restart from the previous answer
without that pull and converge to well under a millimetre. The reach is position-only IK: forcing
one orientation along the whole line costs several times the joint speed (measured while choosing
this: wrist flips, and at 0.8 m/s rates beyond 3x Rethink's joint limits), while the neutral pull
keeps the gripper tilted 30-45 degrees toward the person anyway. Where the gripper meets the table
(descent, lift) the orientation is held straight down.
"""

from __future__ import annotations

import math
import os
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from opto_cli.caches import BoundedCache
from opto_cli.robot.sim import motion, urdf
from opto_cli.robot.sim.motion import Quat, Vec3
from opto_cli.robot.sim.scene import Pose, Scene, build_scene
from opto_cli.robot.types import RobotConfig

Joints = tuple[float, ...]

# Rethink's `neutral` pose (named_poses.yaml): the rest pose that picks the IK solution family.
NEUTRAL: Joints = (0.00, -1.18, 0.00, 2.18, 0.00, 0.57, 3.3161)
DOWN: Quat = (0.0, 1.0, 0.0, 0.0)  # the hand's z axis pointing straight down, fingers along y
SPACING = 0.02  # m between IK waypoints on a line; joints are interpolated linearly between
JOINT_SAMPLES = 24  # forward-kinematics samples measuring a joint move's hand path
MAX_JUMP = 0.35  # rad: a larger joint change between neighbouring waypoints is an IK flip
MAX_BOW = 2e-4  # m: how far the hand may stray from the line between waypoints
MAX_REFINE = 4  # at most 2**4 waypoints between two regular ones
_POSITION_EPS = 5e-5  # m: refinement stops when the hand is this close to the waypoint
_ANGLE_EPS = 1e-3  # rad


PLAN_CACHE = 1024  # plans kept (a line's waypoints: a few kB; the server runs for days;
# a sweep's worker meets every reach of Table I's grid, two plans each)


@dataclass(frozen=True)
class Plan:
    """Joint positions along a motion, as a function of the hand's travelled distance."""

    s: NDArray[np.float64]  # distance the hand has travelled at each sample, m (increasing)
    q: NDArray[np.float64]  # joint positions at each sample, rad, shape (n, 7)
    reached: Vec3  # where the last sample puts the hand (forward kinematics)
    error: float  # worst distance between a waypoint and where its solution puts the hand, m
    ok: bool  # within tolerance everywhere, without an IK flip, touching nothing

    @property
    def length(self) -> float:
        return float(self.s[-1])

    @property
    def end(self) -> Joints:
        return tuple(float(v) for v in self.q[-1])

    def reversed(self) -> Plan:
        """The same motion run backwards (a lift is a descent reversed)."""
        return Plan(
            s=self.length - self.s[::-1],
            q=self.q[::-1].copy(),
            reached=self.reached,
            error=self.error,
            ok=self.ok,
        )


@dataclass(frozen=True)
class ArmModel:
    """Another arm's kinematics: its URDF alone, without the handover scene around it (only
    the chain from the root to `tool_link`: `urdf.chain`), its base where the arm file's frame
    puts it, so that plans and forward kinematics are in the study's frame."""

    urdf: Path
    tool_link: str
    joints: tuple[str, ...] = ()  # empty: the movable joints from the root to tool_link
    rest: tuple[float, ...] = ()  # IK rest pose; empty: the middle of each joint's range
    base: Pose = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))  # the base in the study's frame


PoseCache = BoundedCache[tuple[Any, ...], tuple[Joints, float]]
PlanCache = BoundedCache[tuple[Any, ...], Plan]
TWINS = 8  # twins (pick-up places and tolerances) whose Sawyer plans a process keeps


_SAWYER_CACHES: BoundedCache[tuple[Vec3, float], tuple[PoseCache, PlanCache]] = BoundedCache(TWINS)


def sawyer_caches(config: RobotConfig) -> tuple[PoseCache, PlanCache]:
    """The poses and plans of the Sawyer's twin in `config`'s scene, shared by every planner of
    this process whose twin is the same: a plan depends on the scene's geometry (the table
    and the object stand where `pick` puts them) and on `reach_tolerance`, and on nothing else
    of the configuration (its physics is never stepped), and each IK solve starts from joint
    positions it sets. So a plan is the same whichever planner makes it (a session's robot,
    the stepped robot a test compares it with, the next session's, a robot of another delay
    or speed) and is made once."""
    key = (config.pick, config.reach_tolerance)
    with _SAWYER_CACHES._lock:
        caches = _SAWYER_CACHES.lookup(key)
        if caches is None:
            caches = _SAWYER_CACHES[key] = (BoundedCache(64), BoundedCache(PLAN_CACHE))
        return caches


TwinKey = tuple[Vec3, float, float]
IDLE_TWINS = 4  # Sawyer twins a process keeps loaded for the next planner, once theirs closed
_IDLE: list[tuple[TwinKey, int, int, Scene]] = []  # (its scene's key, process, client, bodies)
_IDLE_LOCK = threading.Lock()


def _twin_key(config: RobotConfig) -> TwinKey:
    """What of `config` the twin's scene is built from (`build_scene`): where the object and
    so the table stand, and the physics settings it sets (a twin is never stepped)."""
    return (config.pick, config.timestep, config.solver_iterations)


def _take_twin(key: TwinKey) -> tuple[int, Scene] | None:
    """A loaded twin of this scene that no planner holds, if one is kept (loading one is two
    thirds of opening the simulated robot: a client, the URDF and the scene's bodies)."""
    with _IDLE_LOCK:
        for i, (k, pid, client, scene) in enumerate(_IDLE):
            if k == key and pid == os.getpid():
                del _IDLE[i]
                return client, scene
    return None


def _keep_twin(p: Any, key: TwinKey, client: int, scene: Scene) -> None:
    """Keep a closed planner's twin for the next (its joints are set before every use, so
    the plans it makes are those of a new one); the oldest beyond IDLE_TWINS disconnected."""
    with _IDLE_LOCK:
        _IDLE.append((key, os.getpid(), client, scene))
        old = _IDLE[:-IDLE_TWINS] if len(_IDLE) > IDLE_TWINS else []
        del _IDLE[: len(old)]
    for _, pid, c, _ in old:
        if pid == os.getpid():
            p.disconnect(physicsClientId=c)


class Planner:
    """IK and forward kinematics of the hand (`right_hand`) on a headless twin of the Sawyer.

    With a `model`, the twin is that arm's URDF alone: the same plans for another arm (the ROS
    bridge's), with no table or person to check against (that arm's driver guards its cell).
    """

    def __init__(self, p: Any, config: RobotConfig, model: ArmModel | None = None) -> None:
        self._p = p
        self.tolerance = config.reach_tolerance
        self._rest: Joints = NEUTRAL
        self._twin: tuple[TwinKey, Scene] | None = None  # the Sawyer's, kept when closed
        if model is None:
            key = _twin_key(config)
            taken = _take_twin(key)
            if taken is None:
                self._c = p.connect(p.DIRECT)
                twin = build_scene(p, self._c, config, visuals=False)  # never drawn
            else:
                self._c, twin = taken
            self._twin = (key, twin)
            self._robot = twin.robot
            self._joints = list(twin.joints)
            self._hand = twin.hand
            self._moving = twin.moving_links
            self._obstacles = frozenset(twin.obstacles)
            self._lower = list(twin.lower)
            self._upper = list(twin.upper)
        else:
            self._c = p.connect(p.DIRECT)
            try:
                self._load_model(model)
            except ValueError:
                self.close()  # no client left behind by a model that does not load
                raise
        self.joint_count = len(self._joints)
        self._ranges = [u - lo for lo, u in zip(self._lower, self._upper, strict=True)]
        self._poses: PoseCache
        self._plans: PlanCache
        if model is None:
            self._poses, self._plans = sawyer_caches(config)
        else:  # another arm's twin: its own model, its own plans
            self._poses, self._plans = BoundedCache(64), BoundedCache(PLAN_CACHE)

    def _load_model(self, model: ArmModel) -> None:
        p, c = self._p, self._c
        try:
            text = model.urdf.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ValueError(f"cannot read the URDF {model.urdf} ({exc})") from None
        try:
            reduced, movable = urdf.chain(text, model.tool_link)
        except urdf.UrdfError as exc:
            raise ValueError(str(exc)) from None
        if model.joints and model.joints != movable:
            # pybullet's IK answers for every movable joint: the arm must be all of them
            raise ValueError(
                f"joints.names must be the URDF's movable joints from its root to "
                f"{model.tool_link}, in order: {', '.join(movable) or 'none'}"
            )
        fd, name = tempfile.mkstemp(prefix="opto-chain-", suffix=".urdf")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as out:
                out.write(reduced)
            self._robot = p.loadURDF(
                name,
                basePosition=model.base[0],
                baseOrientation=model.base[1],
                useFixedBase=True,
                # its meshes unread: a twin is never drawn (`scene.load_robot`)
                flags=p.URDF_USE_INERTIA_FROM_FILE | p.URDF_IGNORE_VISUAL_SHAPES,
                physicsClientId=c,
            )
        except p.error as exc:
            raise ValueError(f"cannot load the URDF {model.urdf} ({exc})") from None
        finally:
            Path(name).unlink(missing_ok=True)
        infos = [
            p.getJointInfo(self._robot, i, physicsClientId=c)
            for i in range(p.getNumJoints(self._robot, physicsClientId=c))
        ]
        by_link = {info[12].decode(): info for info in infos}
        self._hand = int(by_link[model.tool_link][0])
        chosen = [info for info in infos if info[2] != p.JOINT_FIXED]
        self._joints = [int(info[0]) for info in chosen]
        self.joint_names = tuple(info[1].decode() for info in chosen)
        self._lower = [float(info[8]) for info in chosen]
        self._upper = [float(info[9]) for info in chosen]
        self._moving = frozenset(range(len(infos)))
        self._obstacles = frozenset()
        if model.rest:
            if len(model.rest) != len(chosen):
                raise ValueError(f"rest has {len(model.rest)} positions for {len(chosen)} joints")
            self._rest = tuple(model.rest)
        else:
            self._rest = tuple(
                (lo + hi) / 2 for lo, hi in zip(self._lower, self._upper, strict=True)
            )

    def close(self) -> None:
        if self._c >= 0:
            if self._twin is not None:
                _keep_twin(self._p, self._twin[0], self._c, self._twin[1])
            else:
                self._p.disconnect(physicsClientId=self._c)
            self._c = -1

    def _set(self, q: Joints) -> None:
        """Put the twin's joints at `q`: one call for all of them (a call per joint was a third
        of planning a reach; the positions set are the same)."""
        if len(q) != len(self._joints):
            raise ValueError(f"{len(q)} joint positions for {len(self._joints)} joints")
        self._p.resetJointStatesMultiDof(
            self._robot, self._joints, [[v] for v in q], physicsClientId=self._c
        )

    def _hand_state(self) -> tuple[Vec3, Quat]:
        state = self._p.getLinkState(
            self._robot, self._hand, computeForwardKinematics=1, physicsClientId=self._c
        )
        return tuple(state[4]), tuple(state[5])

    def touches(self, q: Joints) -> bool:
        """Whether the arm at `q` touches the floor, the table or the person."""
        if not self._obstacles:
            return False
        self._set(q)
        return self._touching()

    def _touching(self) -> bool:
        """`touches` at the joint positions last set (`solve` and `forward` leave the twin at
        the positions they return or measured: no second reset of the same ones)."""
        if not self._obstacles:
            return False
        p = self._p
        p.performCollisionDetection(physicsClientId=self._c)
        for contact in p.getContactPoints(bodyA=self._robot, physicsClientId=self._c):
            if contact[3] in self._moving and contact[2] in self._obstacles and contact[8] < 0:
                return True
        return False

    def forward(self, q: Joints) -> Vec3:
        """Hand position at joint positions `q`."""
        self._set(q)
        return self._hand_state()[0]

    def solve(
        self, pos: Vec3, orn: Quat | None, seed: Joints, passes: int = 6
    ) -> tuple[Joints, float]:
        """Joint positions putting the hand at `pos` (and `orn`, if given), starting at `seed`.

        Returns the solution and its position error in metres.
        """
        p = self._p
        q = seed
        self._set(q)
        err = math.inf
        for k in range(passes):
            kwargs = {
                "lowerLimits": self._lower,
                "upperLimits": self._upper,
                "jointRanges": self._ranges,
                "restPoses": list(self._rest if k == 0 else q),
                "maxNumIterations": 40,
                "residualThreshold": 1e-6,
                "physicsClientId": self._c,
            }
            if orn is None:
                raw = p.calculateInverseKinematics(self._robot, self._hand, pos, **kwargs)
            else:
                raw = p.calculateInverseKinematics(self._robot, self._hand, pos, orn, **kwargs)
            q = tuple(float(v) for v in raw)
            self._set(q)
            at, turned = self._hand_state()
            err = math.dist(at, pos)
            angle = 0.0
            if orn is not None:
                dot = abs(sum(a * b for a, b in zip(turned, orn, strict=True)))
                angle = 2.0 * math.acos(min(1.0, dot))
            if err < _POSITION_EPS and angle < _ANGLE_EPS:
                break
        return q, err

    def pose(self, pos: Vec3, orn: Quat | None = None) -> tuple[Joints, float]:
        """A joint solution for one of the protocol's fixed poses, from `neutral` (cached)."""
        key = (pos, orn)
        cached = self._poses.lookup(key)
        if cached is None:
            cached = self._poses[key] = self.solve(pos, orn, self._rest, passes=20)
        return cached

    def line(self, start: Vec3, end: Vec3, seed: Joints, orn: Quat | None = None) -> Plan:
        """Plan the hand's straight line from `start` to `end`, the arm beginning at `seed`.

        Each waypoint is solved from its predecessor's solution, so the arm moves continuously.
        The plan stops at the first waypoint it cannot reach within the tolerance (`ok` False).
        """
        key = ("line", start, end, seed, orn)
        cached = self._plans.lookup(key)
        if cached is not None:
            return cached
        s, points = motion.line_waypoints(start, end, SPACING)
        solved: list[tuple[float, Joints]] = [(0.0, seed)]
        worst = 0.0
        ok = True
        for i in range(1, len(points)):
            previous = solved[-1][1]
            q, err = self.solve(points[i], orn, previous)
            jump = max(abs(a - b) for a, b in zip(q, previous, strict=True))
            worst = max(worst, err)
            if err > self.tolerance or jump > MAX_JUMP or self._touching():  # the twin at q
                ok = False
                solved.append((float(s[i]), q))
                break
            self._refine(
                (float(s[i - 1]), points[i - 1], previous), (float(s[i]), points[i], q), orn, solved
            )
            solved.append((float(s[i]), q))
        ss = [d for d, _ in solved]
        qs = [q for _, q in solved]
        plan = Plan(
            s=np.asarray(ss, dtype=np.float64),
            q=np.asarray(qs, dtype=np.float64),
            reached=self.forward(qs[-1]),
            error=worst,
            ok=ok,
        )
        self._plans[key] = plan
        return plan

    def _refine(
        self,
        a: tuple[float, Vec3, Joints],
        b: tuple[float, Vec3, Joints],
        orn: Quat | None,
        out: list[tuple[float, Joints]],
        depth: int = 0,
    ) -> None:
        """Waypoints to insert between the solved waypoints `a` and `b` (distance, position,
        joints), appended to `out` in order, where interpolating the joints linearly would bow
        the hand off the line: near the edge of the workspace a straight joint step curves, and
        the hand would run faster than the profile says."""
        (s0, p0, q0), (s1, p1, q1) = a, b
        mid_q = tuple((u + v) / 2 for u, v in zip(q0, q1, strict=True))
        mid_p: Vec3 = ((p0[0] + p1[0]) / 2, (p0[1] + p1[1]) / 2, (p0[2] + p1[2]) / 2)
        if depth >= MAX_REFINE or math.dist(self.forward(mid_q), mid_p) <= MAX_BOW:
            return
        q_mid, _ = self.solve(mid_p, orn, q0)
        mid = ((s0 + s1) / 2, mid_p, q_mid)
        self._refine(a, mid, orn, out, depth + 1)
        out.append((mid[0], q_mid))
        self._refine(mid, b, orn, out, depth + 1)

    def joint_move(self, q0: Joints, q1: Joints) -> Plan:
        """Straight in joint space from `q0` to `q1`; `s` is the hand's arc length (cached)."""
        key = ("joints", q0, q1)
        cached = self._plans.lookup(key)
        if cached is not None:
            return cached
        a = np.asarray(q0, dtype=np.float64)
        b = np.asarray(q1, dtype=np.float64)
        u = np.linspace(0.0, 1.0, JOINT_SAMPLES + 1)
        qs = a[None, :] + u[:, None] * (b - a)[None, :]
        points: list[Vec3] = []
        clear = True  # until a sample touches: no more checks after it, as `any` stops
        for q in qs:
            points.append(self.forward(tuple(float(v) for v in q)))
            clear = clear and not self._touching()  # the twin at q
        steps = [math.dist(points[i], points[i + 1]) for i in range(len(points) - 1)]
        # A move that turns the joints without moving the hand still takes time: count each
        # radian of the largest joint change as 0.1 m of travel (at least).
        s = np.concatenate([[0.0], np.cumsum(steps)])
        floor = u * 0.1 * float(np.max(np.abs(b - a)))
        s = np.maximum(s, floor)
        s = np.maximum.accumulate(s)
        plan = Plan(s=s, q=qs, reached=points[-1], error=0.0, ok=clear)
        self._plans[key] = plan
        return plan
