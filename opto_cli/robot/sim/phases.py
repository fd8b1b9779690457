"""The phases of one simulated handover, on an `Episode`'s clock (`sim.py` describes them).

`handover` runs them in order: `pick`, the move to the start pose, `reach`, then a `Pull` (the
robot holds still and watches its wrist while the person reacts, reaches, grasps and pulls; a
pull above F_min releases the object) and the person's `restore` of the object to its place, or
the robot's retract still holding it (`Pull.no_release`). Each phase takes the fast path where
the episode is fast (`sim.py`: what touches nothing is followed kinematically).
"""

from __future__ import annotations

import functools
import math

from opto_cli.robot.sim import scene
from opto_cli.robot.sim.episode import CLEARANCE, Episode, Trajectory, Vec
from opto_cli.robot.sim.person import (
    PERSON_HOLD_FORCE,
    PERSON_REACH,
    approach,
    carry,
    carry_steps,
    hand_path,
    hold_in_place,
)
from opto_cli.robot.types import Failure, HandoverResult, Interval

TOPPED_OUT = 0.5  # s at the person's strongest pull after which nothing more will happen (fast)
LANDING = 0.25  # s the object is stepped on the table after the carry (fast)
SPEED_EVERY = 2  # steps between samples of the hand position for the speed measurement
DROP_DISTANCE = 0.03  # m: an object further than this from where it belongs was dropped
EXTRAPOLATE_AFTER = 24  # steps of a pull stepped before the rest is extrapolated (0.1 s)


def handover(
    ep: Episode, reach_: Trajectory, retract: Trajectory, planned_peak: float
) -> HandoverResult:
    """Every phase of the handover, from the initial state to the result."""
    grasp = pick(ep)
    k0 = ep.k
    if ep.fast:
        ep.jump(ep.rig.move)
    else:
        ep.follow(ep.rig.move)
    ep.mark("robot", "move", k0, ep.k)
    peak = reach(ep, reach_, planned_peak)
    return Pull(ep, grasp, reach_[0][-1], peak, retract).run()


def pick(ep: Episode) -> int:
    """Down to the object, close the gripper, lift: returns the grasp constraint."""
    p, c, sc, rig = ep.p, ep.c, ep.sc, ep.rig
    if ep.fast:  # free space, then the gripper closes on an object at rest
        ep.jump(rig.descend)
        ep.k += round(rig.config.pick_delay / ep.dt)
    else:
        ep.follow(rig.descend)
        ep.hold(rig.descend[0][-1], round(rig.config.pick_delay / ep.dt))
    tip = p.getLinkState(sc.robot, sc.tip, computeForwardKinematics=1, physicsClientId=c)
    obj_pos, obj_orn = p.getBasePositionAndOrientation(sc.object, physicsClientId=c)
    grasp, rel_pos, rel_orn = scene.grasp_where_it_is(p, c, sc, tip, obj_pos, obj_orn)
    ep.constraints.append(grasp)
    if ep.fast:
        ep.carried = (rel_pos, rel_orn)
        ep.jump(rig.lift)
    else:
        ep.follow(rig.lift)
    ep.mark("robot", "pick", 0, ep.k)
    return grasp


def reach(ep: Episode, trajectory: Trajectory, planned_peak: float) -> float:
    """The reach, sampling the hand's position every few steps; returns the peak speed."""
    command, tick, hand = ep.rig.command, ep.tick, ep.hand
    k0 = ep.k
    every = SPEED_EVERY
    if ep.fast:  # kinematic, then the settling steps at the full rate
        ep.jump(trajectory)
        ep.mark("robot", "reach", k0, ep.k)
        if ep.shortcuts and ep.rig.clear(CLEARANCE):
            # What is stepped from here (the settling, the tare, the pull, the release)
            # moves the arm and the object by millimetres: nothing can touch, so collision
            # detection (a third of a step's time) finds nothing; off until the handover
            # ends (`SimRobot.run`), checked again before the release (`Pull.release`).
            ep.rig.collide(False)
            ep.uncollided = True
        for _ in range(4 * every):
            tick()
        return planned_peak
    peak2 = 0.0
    last = hand()
    # Sample through the reach and a few steps after it, while the arm settles.
    extra = [ep.rig.zero] * (4 * every)
    targets = trajectory[0] + [trajectory[0][-1]] * len(extra)
    for i, (q, qd) in enumerate(zip(targets, trajectory[1] + extra, strict=True)):
        command(targetPositions=q, targetVelocities=qd)
        tick()
        if i == len(trajectory[0]) - 1:
            ep.mark("robot", "reach", k0, ep.k)
        if i % every == every - 1:
            now = hand()
            d2 = (now[0] - last[0]) ** 2 + (now[1] - last[1]) ** 2 + (now[2] - last[2]) ** 2
            peak2 = max(peak2, d2)
            last = now
    return math.sqrt(peak2) / (every * ep.dt)


class Pull:
    """The wait at the target and what ends it: the robot holds still, zeroes its wrist's
    force reading `settle_time` after the reach and watches the pull, while the person reacts,
    reaches, grasps and pulls; `release` on a pull above F_min, else `no_release`.

    Made when the reach has ended: it plans the person's approach from where the object is."""

    def __init__(
        self, ep: Episode, grasp: int, hold_q: list[float], peak: float, retract: Trajectory
    ) -> None:
        p, c, sc, cfg, dt = ep.p, ep.c, ep.sc, ep.rig.config, ep.dt
        person = ep.person
        self.ep, self.grasp, self.peak, self.retract = ep, grasp, peak, retract
        self.k_stop = k_stop = round(ep.timeline["robot"][-1].end / dt)  # the reach's end
        ep.rig.command(targetPositions=hold_q, targetVelocities=ep.rig.zero)

        # The person's plan: react, reach to the side of the object facing them, then pull
        # toward their chest (with the seed's jitter in where they hold and which way).
        self.obj = obj = p.getBasePositionAndOrientation(sc.object, physicsClientId=c)[0]
        self.direction, ep.grip = approach(obj, scene.SHOULDER, ep.grip_jitter, ep.pull_jitter)
        grip_at = (obj[0] + ep.grip[0], obj[1] + ep.grip[1], obj[2] + ep.grip[2])
        self.hand_in = hand_path(scene.HAND_REST, grip_at, person.reach_speed, dt)
        self.k_timeout = k_stop + round(cfg.release_timeout / dt)
        self.k_react = k_stop + round(ep.reaction / dt)
        if math.dist(grip_at, scene.SHOULDER) > PERSON_REACH:
            self.k_react = self.k_timeout + 1  # out of their reach: they stay seated and wait
        self.k_grasp = self.k_react + len(self.hand_in)
        self.k_tare = min(k_stop + round(cfg.settle_time / dt), self.k_grasp)

        self.pull_step = person.pull_rate * dt
        self.read = functools.partial(p.getConstraintState, grasp, physicsClientId=c)
        self.tare = self.read()
        self.reached = ep.hand()
        self.force = 0.0  # the person's pull, N
        self.measured = 0.0  # the robot's reading of it, N
        self.computed: tuple[Vec, float, Vec, float] | None = None  # set: extrapolated

    def run(self) -> HandoverResult:
        if self.watch():
            return self.release()
        self.ep.still_clear()
        return self.no_release()

    def watch(self) -> bool:
        """Step the wait until the wrist reads a pull above F_min (True) or the release
        timeout (False); the fast path skips the stillness, and extrapolates the pull."""
        ep = self.ep
        p, c, sc, dt = ep.p, ep.c, ep.sc, ep.dt
        k_timeout, k_react, k_grasp, k_tare = (
            self.k_timeout,
            self.k_react,
            self.k_grasp,
            self.k_tare,
        )
        direction, obj, hand_in = self.direction, self.obj, self.hand_in
        pull_step, max_pull, f_min = self.pull_step, ep.person.max_pull, ep.params["f_min"]
        read = self.read
        push, frame_kind = p.applyExternalForce, p.WORLD_FRAME
        tick, show, draw = ep.tick, ep.rig.show_person, ep.draw
        tare = self.tare
        reached = self.reached
        force = 0.0  # the person's pull, N
        measured = 0.0  # the robot's reading of it, N
        fast = ep.fast
        k_topped = -1  # when the pull reached max_pull
        still = round(TOPPED_OUT / dt)
        extrapolate = ep.extrapolate and ep.uncollided
        first: tuple[Vec, float] | None = None  # the object and the pull halfway there
        computed: tuple[Vec, float, Vec, float] | None = None  # set: the rest is extrapolated
        while ep.k < k_timeout:
            k = ep.k
            if fast and k_tare < k < k_grasp:  # holding still until they grasp
                ep.k = min(k_grasp, k_timeout)
                continue
            if fast and k_topped >= 0 and k - k_topped >= still:  # a pull that stays too weak
                ep.k = k_timeout
                continue
            if k_topped < 0 and force >= max_pull:
                k_topped = k
            if k >= k_grasp:
                force = min(force + pull_step, max_pull)
                f = (force * direction[0], force * direction[1], force * direction[2])
                push(sc.object, -1, f, obj, frame_kind, physicsClientId=c)
            elif draw and k >= k_react:
                show(tuple(hand_in[k - k_react]))
            tick()
            if ep.k == k_tare:
                tare = read()
                xyz = p.getLinkState(
                    sc.robot, sc.hand, computeForwardKinematics=1, physicsClientId=c
                )[4]
                reached = (xyz[0], xyz[1], xyz[2])
            elif ep.k > k_tare:
                f = read()
                measured = math.sqrt(
                    (f[0] - tare[0]) ** 2 + (f[1] - tare[1]) ** 2 + (f[2] - tare[2]) ** 2
                )
                if measured > f_min:
                    break
            if extrapolate and ep.k > k_grasp:
                if first is None and ep.k - k_grasp >= EXTRAPOLATE_AFTER // 2:
                    first = (ep.object_position(), force)
                elif first and ep.k > k_tare and ep.k - k_grasp >= EXTRAPOLATE_AFTER:
                    last = (ep.object_position(), force)
                    ep.k, force, measured = extrapolate_pull(
                        ep.k, k_timeout, force, measured - force, pull_step, max_pull, f_min
                    )
                    if measured > f_min:
                        computed = (*first, *last)
                        break
        else:
            self.reached = reached
            return False
        self.reached, self.force, self.measured, self.computed = reached, force, measured, computed
        return True

    def release(self) -> HandoverResult:
        """The gripper opens while the person keeps pulling; then they restore the object."""
        ep = self.ep
        p, c, sc, dt = ep.p, ep.c, ep.sc, ep.dt
        direction, obj, grasp = self.direction, self.obj, self.grasp
        pull_step, max_pull = self.pull_step, ep.person.max_pull
        push, frame_kind, tick = p.applyExternalForce, p.WORLD_FRAME, ep.tick
        force, computed = self.force, self.computed
        k_trigger = ep.k
        ep.mark("robot", "wait", self.k_stop, k_trigger)
        k_open = k_trigger + round(ep.params["release_delay"] / dt)
        while computed is None and ep.k < k_open:
            force = min(force + pull_step, max_pull)
            f = (force * direction[0], force * direction[1], force * direction[2])
            push(sc.object, -1, f, obj, frame_kind, physicsClientId=c)
            tick()
        ep.still_clear()
        p.removeConstraint(grasp, physicsClientId=c)
        ep.constraints.remove(grasp)
        if computed is not None:  # the release, extrapolated: the pull grows on, the object
            # gives way in proportion to it (as it did over the last half of what was stepped)
            (x1, y1, z1), f1, (x2, y2, z2), f2 = computed
            while ep.k < k_open:
                force = min(force + pull_step, max_pull)
                ep.k += 1
            share = (force - f2) / (f2 - f1) if f2 > f1 else 0.0
            held = (x2 + (x2 - x1) * share, y2 + (y2 - y1) * share, z2 + (z2 - z1) * share)
            orn = p.getBasePositionAndOrientation(sc.object, physicsClientId=c)[1]
            p.resetBasePositionAndOrientation(sc.object, held, orn, physicsClientId=c)
        ep.mark("robot", "release", k_trigger, ep.k)
        ep.mark("person", "wait", 0, self.k_react)
        ep.mark("person", "reach", self.k_react, self.k_grasp)
        ep.mark("person", "grasp_pull", self.k_grasp, ep.k)
        failure = restore(ep, self.retract)
        return ep.result(failure, self.reached, self.peak, self.measured)

    def no_release(self) -> HandoverResult:
        """The pull never exceeded F_min in time: the person lets go of it where they are and
        returns their hand to rest; the robot retracts, still holding the object."""
        ep = self.ep
        p, c, sc, dt = ep.p, ep.c, ep.sc, ep.dt
        k_react, k_grasp, hand_in, retract = self.k_react, self.k_grasp, self.hand_in, self.retract
        k = ep.k
        ep.mark("robot", "wait", self.k_stop, k)
        ep.mark("person", "wait", 0, min(k, k_react))
        hand_at: Vec = scene.HAND_REST
        if k > k_react:
            ep.mark("person", "reach", k_react, min(k, k_grasp))
            if k > k_grasp:
                ep.mark("person", "grasp_pull", k_grasp, k)
            x, y, z = hand_in[min(k - k_react, len(hand_in) - 1)]
            hand_at = (float(x), float(y), float(z))
        hand_back = hand_path(hand_at, scene.HAND_REST, ep.person.reach_speed, dt)
        k_person_end = k + len(hand_back) + round(ep.person.rest_time / dt)
        k_robot_end = k + len(retract[0])
        command, tick, show, draw = ep.rig.command, ep.tick, ep.rig.show_person, ep.draw
        targets, velocities = retract
        if ep.fast:  # the retract, still holding the object, touches nothing
            ep.jump(retract)
            ep.k = max(k_robot_end, k_person_end)
        while ep.k < max(k_robot_end, k_person_end):
            i = ep.k - k
            if i < len(targets):
                command(targetPositions=targets[i], targetVelocities=velocities[i])
            if draw and i < len(hand_back):
                show(tuple(hand_back[i]))
            tick()
        ep.mark("robot", "retract", k, k_robot_end)
        if k > k_react:
            ep.mark("person", "restore", k, k_person_end)
        else:  # they never started: their wait runs on to the end
            ep.timeline["person"][-1] = Interval("person", "wait", 0.0, k_person_end * dt)
        tip = p.getLinkState(sc.robot, sc.tip, computeForwardKinematics=1, physicsClientId=c)[4]
        obj = p.getBasePositionAndOrientation(sc.object, physicsClientId=c)[0]
        lost = math.dist(tip, obj) > DROP_DISTANCE
        return ep.result("drop" if lost else "no_release", self.reached, self.peak, 0.0)


def extrapolate_pull(
    k: int,
    k_timeout: int,
    force: float,
    offset: float,
    pull_step: float,
    max_pull: float,
    f_min: float,
) -> tuple[int, float, float]:
    """The rest of a pull, not stepped: the step on which the pull (grown as the stepped loop
    grows it) plus the wrist reading's `offset` first exceeds F_min, the pull and that reading
    then; or the timeout, if it does not in time or has topped out below F_min."""
    while k < k_timeout:
        if force >= max_pull and force + offset <= f_min:  # topped out: it never will
            return k_timeout, force, force + offset
        force = min(force + pull_step, max_pull)
        k += 1
        if force + offset > f_min:
            break
    return k, force, force + offset


def restore(ep: Episode, retract: Trajectory) -> Failure | None:
    """The robot retracts while the person carries the object back, puts it down, returns
    their hand to rest and settles. Returns "drop" if the object did not end up there."""
    p, c, sc, dt, person = ep.p, ep.c, ep.sc, ep.dt, ep.person
    ep.carried = None
    if ep.fast:
        return restore_fast(ep, retract)
    held_pos, held_orn = p.getBasePositionAndOrientation(sc.object, physicsClientId=c)
    holder = hold_in_place(p, c, sc.object, held_pos, held_orn)
    ep.constraints.append(holder)
    p.changeConstraint(holder, maxForce=PERSON_HOLD_FORCE, physicsClientId=c)
    rest = sc.object_rest
    down = (rest[0], rest[1], rest[2] + 0.002)
    path, upright = carry(held_pos, held_orn, rest, person.carry_speed, dt)
    n = len(path)
    g = ep.grip
    hand_back = hand_path(
        (down[0] + g[0], down[1] + g[1], down[2] + g[2]),
        scene.HAND_REST,
        person.reach_speed,
        dt,
    )
    pivots, turns = path.tolist(), upright.tolist()
    k0 = ep.k
    k_placed = k0 + n
    k_home = k_placed + len(hand_back)
    k_person_end = k_home + round(person.rest_time / dt)
    k_robot_end = k0 + len(retract[0])
    command, tick, show, draw = ep.rig.command, ep.tick, ep.rig.show_person, ep.draw
    change = p.changeConstraint
    targets, velocities = retract
    while ep.k < max(k_robot_end, k_person_end):
        i = ep.k - k0
        if i < len(targets):
            command(targetPositions=targets[i], targetVelocities=velocities[i])
        elif i == len(targets):
            command(targetPositions=targets[-1], targetVelocities=ep.rig.zero)
        if i < n:
            pos = pivots[i]
            change(
                holder,
                jointChildPivot=pos,
                jointChildFrameOrientation=turns[i],
                maxForce=PERSON_HOLD_FORCE,
                physicsClientId=c,
            )
            if draw:
                show((pos[0] + g[0], pos[1] + g[1], pos[2] + g[2]))
        elif i == n:  # put down: let go
            p.removeConstraint(holder, physicsClientId=c)
            ep.constraints.remove(holder)
        elif draw and ep.k < k_home:
            show(tuple(hand_back[ep.k - k_placed]))
        tick()
    ep.mark("robot", "retract", k0, k_robot_end)
    ep.mark("person", "restore", k0, k_person_end)
    obj = p.getBasePositionAndOrientation(sc.object, physicsClientId=c)[0]
    return "drop" if math.dist(obj, rest) > DROP_DISTANCE else None


def restore_fast(ep: Episode, retract: Trajectory) -> Failure | None:
    """`restore` where nothing can touch followed kinematically: the arm at the end of its
    retract, the object carried through the air to just above its place, upright, let go
    there and stepped at the full rate while it lands; the rest is added to the clock."""
    p, c, sc, dt, person = ep.p, ep.c, ep.sc, ep.dt, ep.person
    held_pos = p.getBasePositionAndOrientation(sc.object, physicsClientId=c)[0]
    rest = sc.object_rest
    down = (rest[0], rest[1], rest[2] + 0.002)
    n = carry_steps(held_pos, rest, person.carry_speed, dt)
    g = ep.grip
    hand_back = hand_path(
        (down[0] + g[0], down[1] + g[1], down[2] + g[2]),
        scene.HAND_REST,
        person.reach_speed,
        dt,
    )
    k0 = ep.k
    k_person_end = k0 + n + len(hand_back) + round(person.rest_time / dt)
    k_robot_end = k0 + len(retract[0])
    ep.jump(retract)
    ep.k = k0
    if ep.shortcuts:  # the landing is always the same: stepped once (`SimRobot._land`)
        landed, upright = ep.rig.landed
        p.resetBasePositionAndOrientation(sc.object, landed, upright, physicsClientId=c)
    else:
        p.resetBasePositionAndOrientation(sc.object, down, (0.0, 0.0, 0.0, 1.0), physicsClientId=c)
        p.resetBaseVelocity(sc.object, (0, 0, 0), (0, 0, 0), physicsClientId=c)
        for _ in range(round(LANDING / dt)):
            ep.tick()
    ep.k = max(k_robot_end, k_person_end)
    ep.mark("robot", "retract", k0, k_robot_end)
    ep.mark("person", "restore", k0, k_person_end)
    obj = p.getBasePositionAndOrientation(sc.object, physicsClientId=c)[0]
    return "drop" if math.dist(obj, rest) > DROP_DISTANCE else None
