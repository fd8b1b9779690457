"""`opto robot ros-sim`: the simulated Sawyer and the person opposite, as a ROS 1 robot.

The same pybullet scene as the in-process robot (`robot/scene.py`: the Sawyer, the table, the
object, the seated person) behind the interfaces an arm file names, as a lab's driver offers
them: a FollowJointTrajectory action (each goal followed under position control in the physics,
preemptible: a cancel holds the arm where it is), joint states, the wrist's force reading (the
grasp's reaction force, as the in-process wrist reads it), the gripper (Intera's IO command and
state, or a GripperCommand action) and the robot's state, with an e-stop that a test or a dry
run asserts through the `/opto_sim/estop` service. Simulated time is published on /clock at
`rate` times real time (at most real time while nothing goes on; `/use_sim_time` is set), so
every node agrees on the robot's clock as in a Gazebo setup, and a session runs faster than a
real one. The parameter
`/opto_sim/feedback_skew` (s, 0 by default) stamps the trajectory feedback that far from the
joint states, as a driver on two clocks would.

Here the robot is only a robot: the bridge decides every motion. The person is the in-process
one, but reacting to what they see rather than to a controller's plan: once the robot holds the
object still within their reach for their reaction time, they reach for it, grasp it and pull
toward their chest until the gripper opens; then they carry it back to the pick-up place, put it
down, return their hand and settle. If the robot moves away before letting go, they let go. Their
timing and the seed's jitter come from the bridge on `/opto_sim/person` (a real robot has no
such topic and ignores it), with the handover's object, whose box ros-sim then holds; what
they did is published on `/opto_sim/person_activity`, as a motion-capture node would, and the
bridge puts it in the handover's timeline. While the bridge watches the pull and times the hold
it says on `/opto_sim/watch` which force sample it has judged, and ros-sim keeps in step with it
(`SimArm.in_step`), so that the gripper opens on the step the bridge meant; once it is open,
ros-sim waits for the bridge's word that it heard so, so the release ends on that step, and then
for the retract's goal, so the retract starts on it (as it does once the bridge decided to keep
the object).

`serve` puts together the arm (`sim_arm.SimArm`: the physics, the motions, the gripper, the
e-stop), its person (`sim_person.ReactingPerson`) and its ROS interfaces (`sim_node.SimNode`).
"""

from __future__ import annotations

from typing import Any

from opto_cli.robot.ros.arm import Arm
from opto_cli.robot.ros.sim_arm import SimArm
from opto_cli.robot.ros.sim_node import (
    ESTOP_SERVICE,
    FEEDBACK_SKEW_PARAM,
    PERSON_ACTIVITY_TOPIC,
    PERSON_TOPIC,
    RELEASE_ESTOP_SERVICE,
    WATCH_TOPIC,
    SimNode,
)
from opto_cli.robot.types import RobotConfig

__all__ = [
    "ESTOP_SERVICE",
    "FEEDBACK_SKEW_PARAM",
    "PERSON_ACTIVITY_TOPIC",
    "PERSON_TOPIC",
    "RELEASE_ESTOP_SERVICE",
    "WATCH_TOPIC",
    "SimArm",
    "SimNode",
    "serve",
]


def serve(arm: Arm, config: RobotConfig, rate: float, ready: Any = None) -> str:
    """Run ros-sim until Ctrl-C or ROS shuts the node down (the reason is returned);
    `ready()` is called once it serves."""
    from opto_cli.robot.ros import node

    rospy = node.init("opto_ros_sim")

    def set_params() -> None:
        """Its parameters, on the master at start-up and on a restarted one."""
        rospy.set_param("/use_sim_time", True)
        if not rospy.has_param(FEEDBACK_SKEW_PARAM):  # set: each goal reads it from the cache
            rospy.set_param(FEEDBACK_SKEW_PARAM, 0.0)
        if arm.robot_description is not None:  # as a driver's launch file loads it
            rospy.set_param(arm.robot_description, arm.sim.urdf().read_text(encoding="utf-8"))

    set_params()
    sim = SimArm(arm, config, rate)
    interfaces = SimNode(sim)  # held while it serves (rospy keeps weak references)
    try:
        interfaces.advertise()
        node.MasterWatch(set_params)
        if ready is not None:
            ready()
        sim.run()
    finally:
        # after Ctrl-C: the motion under way ends, its goal answered, the action servers stop,
        # then ROS (the servers' threads end with it, and Python waits for them at exit)
        sim.close()
        if not rospy.is_shutdown():
            interfaces.close()
            rospy.signal_shutdown("ros-sim is stopping")
    return node.shutdown_reason()
