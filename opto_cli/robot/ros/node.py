"""Joining the ROS graph: the master, this node, and the start-up check of an arm's interfaces.

Every ROS command binds to the loopback address unless ROS_IP or ROS_HOSTNAME says otherwise
(a real robot's master is another machine: then ROS_IP must be this machine's address on the
robot's network, docs/ros.md). A master that does not answer, or an interface the arm file names
that nobody offers, is one OptoError that names it.
"""

from __future__ import annotations

import functools
import os
import threading
import time
import warnings
from collections.abc import Callable
from types import ModuleType
from typing import Any

from opto_cli.errors import OptoError
from opto_cli.robot.ros import require_rospy
from opto_cli.robot.ros.arm import Arm


def master_uri() -> str:
    return os.environ.get("ROS_MASTER_URI") or "http://127.0.0.1:11311"


def init(name: str, clock: bool = True) -> ModuleType:
    """rospy, with this process a node called `name` (signals left to the caller). Without
    `clock`, rospy's time is not kept from /clock under simulated time: that subscription
    woke the node at every tick of the robot's clock (a third of the bridge's CPU) for the
    few stamps it puts on goals; the caller sets the time where it stamps (`GoalIds`)."""
    if not (os.environ.get("ROS_IP") or os.environ.get("ROS_HOSTNAME")):
        os.environ["ROS_IP"] = "127.0.0.1"  # loopback only, unless the lab says otherwise
    os.environ.setdefault("ROS_MASTER_URI", master_uri())
    rospy = require_rospy()
    from opto_cli.robot.ros import messages

    messages.define()
    import rosgraph

    if not rosgraph.is_master_online():
        raise OptoError(
            f"no ROS master at {master_uri()}",
            hint="Start one with roscore (or set ROS_MASTER_URI to the robot's master, e.g. "
            "http://sawyer.local:11311).",
        )
    rospy.init_node(name, anonymous=False, disable_signals=True, disable_rostime=not clock)
    rospy.core.add_preshutdown_hook(lambda reason: _reason.append(str(reason)))
    return rospy


def _state(caller: str) -> tuple[dict[str, set[str]], dict[str, set[str]], dict[str, str]]:
    import rosgraph

    master = rosgraph.Master(caller)
    publishers, subscribers, _ = master.getSystemState()
    types = dict(master.getTopicTypes())
    return (
        {topic: set(nodes) for topic, nodes in publishers},
        {topic: set(nodes) for topic, nodes in subscribers},
        types,
    )


def _expected_types(arm: Arm) -> dict[str, str]:
    out = {
        arm.joint_states: "sensor_msgs/JointState",
        arm.force.topic: arm.force.type,
        f"{arm.trajectory_action}/status": "actionlib_msgs/GoalStatusArray",
    }
    if arm.gripper.interface == "intera_io":
        out[arm.gripper.command] = "intera_core_msgs/IOComponentCommand"
        out[arm.gripper.state] = "intera_core_msgs/IODeviceStatus"
    if arm.gripper.interface == "robotiq_2f":
        out[arm.gripper.command] = "robotiq_2f_gripper_control/Robotiq2FGripper_robot_output"
        out[arm.gripper.state] = "robotiq_2f_gripper_control/Robotiq2FGripper_robot_input"
    for ns in arm.gripper.actions().values():
        out[f"{ns}/status"] = "actionlib_msgs/GoalStatusArray"
    if arm.robot_state is not None:
        out[arm.robot_state.topic] = arm.robot_state.type
    return out


def missing_interfaces(arm: Arm, me: str) -> list[str]:
    """What the arm file names that the graph does not offer (or offers with another type)."""
    publishers, subscribers, types = _state(me)
    problems: list[str] = []
    wanted: list[tuple[str, str, str]] = []  # (field, topic, who must be there)
    for key, topic in arm.topics().items():
        role = "subscriber" if key == "gripper.command" else "publisher"
        wanted.append((key, topic, role))
    for key, ns in arm.actions().items():
        wanted.append((key, f"{ns}/status", "publisher"))
        wanted.append((key, f"{ns}/goal", "subscriber"))
    expected = _expected_types(arm)
    for key, topic, role in wanted:
        table = publishers if role == "publisher" else subscribers
        others = {n for n in table.get(topic, set()) if n != me}
        if not others:
            what = (
                "action"
                if topic.endswith(("/status", "/goal")) and key in arm.actions()
                else ("topic")
            )
            name = arm.actions()[key] if what == "action" else topic
            problems.append(f"{key} = {name!r}: no {what} of that name on the ROS master")
            continue
        want = expected.get(topic)
        if want is not None and types.get(topic) not in (None, want):
            problems.append(f"{key} = {topic!r} carries {types[topic]}, not {want}")
    return list(dict.fromkeys(problems))


def check_interfaces(arm: Arm, me: str, wait: float) -> None:
    """Wait up to `wait` s for every interface of the arm file; OptoError naming the missing."""
    deadline = time.monotonic() + wait
    while True:
        problems = missing_interfaces(arm, me)
        if not problems or time.monotonic() >= deadline:
            break
        time.sleep(0.2)
    if problems:
        raise OptoError(
            f"arm file {arm.path}: " + "; ".join(problems),
            hint="Check the names against `rostopic list` on the robot's master (and that the "
            "driver runs: Intera's trajectory action needs `rosrun intera_interface "
            "joint_trajectory_action_server.py`).",
        )


def robot_description(arm: Arm, wait: float) -> str:
    """The URDF text the arm file's robot_description parameter holds."""
    import rospy

    assert arm.robot_description is not None
    deadline = time.monotonic() + wait
    while True:
        try:
            value: Any = rospy.get_param(arm.robot_description)
        except KeyError:
            value = None
        if (isinstance(value, str) and value.strip()) or time.monotonic() >= deadline:
            break
        time.sleep(0.2)
    if not isinstance(value, str) or not value.strip():
        raise OptoError(
            f"arm file {arm.path}: kinematics.robot_description = {arm.robot_description!r}: "
            "no URDF in that parameter on the ROS master",
            hint="The driver's launch file loads it (rosparam get /robot_description); or give "
            "kinematics.urdf, a path.",
        )
    return value


def simple_client(ns: str, spec: Any) -> Any:
    """actionlib's SimpleActionClient for the action `ns` of type `spec`, with its goal handle
    set before any callback of the goal can run (`_tracked_client_type`)."""
    return _tracked_client_type()(ns, spec)


@functools.cache
def _tracked_client_type() -> Any:
    """SimpleActionClient whose `send_goal` and callbacks take one lock. actionlib's own sends
    the goal and only then keeps its handle: a status from a quick server, heard in between
    (a loaded machine switches threads there), was dropped with "Got a transition callback on
    a goal handle that we're not tracking" (one goal in fifty, over a check), and the goal's
    ACTIVE with it."""
    from actionlib import SimpleActionClient

    class TrackedClient(SimpleActionClient):  # type: ignore[misc]  # actionlib is untyped
        def __init__(self, ns: str, spec: Any) -> None:
            self._sending = threading.RLock()
            super().__init__(ns, spec)

        def send_goal(
            self,
            goal: Any,
            done_cb: Any = None,
            active_cb: Any = None,
            feedback_cb: Any = None,
        ) -> None:
            with self._sending:
                super().send_goal(goal, done_cb, active_cb, feedback_cb)

        def _handle_transition(self, gh: Any) -> None:
            with self._sending:
                super()._handle_transition(gh)

        def _handle_feedback(self, gh: Any, feedback: Any) -> None:
            with self._sending:
                super()._handle_feedback(gh, feedback)

    return TrackedClient


def action_connected(client: Any) -> bool:
    """Whether an actionlib client is connected to its server, without waiting.

    actionlib's own `wait_for_server` waits on the ROS clock, which stands still under
    simulated time until /clock runs (and its timeout cannot be "look once"); this is the same
    test it makes, done once: a status message came, and its sender is on the goal and cancel
    topics and publishes the result and feedback this client hears.
    """
    inner = getattr(client, "action_client", client)  # a SimpleActionClient wraps one
    status = inner.last_status_msg
    if not status:
        return False
    server = status._connection_header["callerid"]
    if not (
        inner.pub_goal.impl.has_connection(server) and inner.pub_cancel.impl.has_connection(server)
    ):
        return False
    return all(
        any(c.callerid_pub == server for c in sub.impl.connections)
        for sub in (inner.result_sub, inner.feedback_sub)
    )


def simulated_time() -> bool:
    """Whether the master says the graph runs on simulated time (/use_sim_time, /clock)."""
    import rospy

    return bool(rospy.get_param("/use_sim_time", False))


class GoalIds:
    """Names each goal an actionlib client sends: `next` (set before `send_goal`) becomes the
    goal's id, as the robot protocol's key does (docs/robot-protocol.md, "How the messages map
    to ROS actions"); unset, actionlib's own generated id. actionlib has no argument for it, so
    this replaces its goal manager's id generator on this one client.

    With `clock` (a node `init` without /clock, on simulated time), rospy's time is set to
    `clock()` first, the robot's clock as the node last heard it: the goal's id and header are
    stamped as they were from /clock (an action server takes a goal stamped before the one it
    runs for an old one)."""

    def __init__(self, client: Any, clock: Callable[[], float] | None = None) -> None:
        inner = getattr(client, "action_client", client)
        self._default = inner.manager._generate_id
        self._clock = clock
        self.next = ""
        inner.manager._generate_id = self._generate

    def _generate(self) -> Any:
        import rospy
        from actionlib_msgs.msg import GoalID

        if self._clock is not None:
            rospy.rostime._set_rostime(rospy.Time.from_sec(self._clock()))
        name, self.next = self.next, ""
        if not name:
            return self._default()
        return GoalID(id=name, stamp=rospy.Time.now())


def wait_for_action(client: Any, name: str, wait: float, where: str) -> None:
    """Wait up to `wait` s of wall time for `client`'s server; OptoError naming the action."""
    deadline = time.monotonic() + wait
    while not action_connected(client):
        if time.monotonic() > deadline:
            raise OptoError(
                f"{where}: the action {name!r} does not answer (its topics exist, but no "
                f"server connected within {wait:g} s)",
                hint="Is the driver's action server running (and this machine reachable from "
                "it: ROS_IP)?",
            )
        time.sleep(0.02)


class MasterWatch:
    """The ROS master, asked for its pid every `period` s from a thread. One that does not
    answer is `gone()` (a lost driver is then named as the master's loss, not the driver's);
    one that answers with another pid (a restarted roscore) is told this node's topics and
    services again (`reregister`), and `on_new_master()` is called: rospy registers them
    only at start-up, so a node would never hear a driver that registered with the new one."""

    def __init__(self, on_new_master: Callable[[], None] | None = None, period: float = 0.5):
        self.uri = master_uri()
        self._on_new_master = on_new_master
        self._period = period
        self._gone_since: float | None = None
        self._pid = self._ask()
        threading.Thread(target=self._run, name="master-watch", daemon=True).start()

    def _ask(self) -> int | None:
        import rosgraph
        import rospy

        try:
            return int(rosgraph.Master(rospy.get_name(), master_uri=self.uri).getPid())
        except (OSError, rosgraph.MasterException):
            return None

    def _run(self) -> None:
        import rosgraph
        import rospy

        while not rospy.is_shutdown():
            time.sleep(self._period)
            pid = self._ask()
            if pid is None:
                if self._gone_since is None:
                    self._gone_since = time.monotonic()
                continue
            self._gone_since = None
            if pid != self._pid and not rospy.is_shutdown():
                try:
                    reregister()
                    if self._on_new_master is not None:
                        self._on_new_master()
                except (OSError, rosgraph.MasterException):
                    continue  # gone again before it heard everything: asked again next time
                self._pid = pid

    def gone(self) -> str | None:
        """Why the master is not there (how long it has not answered), or None."""
        since = self._gone_since
        if since is None:
            return None
        return f"the ROS master at {self.uri} has not answered for {time.monotonic() - since:.0f} s"


def reregister() -> None:
    """Register this node's publishers, subscribers and services with the master again (as
    rospy's `RegManager.start` does at start-up), and connect each subscriber to the
    publishers the master names."""
    import rosgraph
    import rospy
    from rospy.impl.registration import (
        RegManager,
        get_registration_listeners,
        get_service_manager,
        get_topic_manager,
    )

    master = rosgraph.Master(rospy.get_name(), master_uri=master_uri())
    uri = rospy.core.get_node_uri()
    managers = [x for x in get_registration_listeners().listeners if isinstance(x, RegManager)]
    for topic, kind in get_topic_manager().get_publications():
        master.registerPublisher(topic, kind, uri)
    for topic, kind in get_topic_manager().get_subscriptions():
        publishers = master.registerSubscriber(topic, kind, uri)
        for manager in managers:
            manager.publisher_update(topic, publishers)
    for service, service_uri in get_service_manager().get_services():
        master.registerService(service, service_uri, uri)


def shutdown_reason() -> str:
    """Why ROS shut this node down, in ROS's words."""
    return _reason[0] if _reason else "no reason given"


_reason: list[str] = []


def synchronous_publisher(topic: str, data_class: Any) -> Any:
    """A publisher that writes each message in the caller's thread (queue_size None), without
    rospy's SyntaxWarning that a queue_size should be given: here none is the choice.

    ros-sim's 120 Hz streams and 10 Hz states are written in its physics loop, so a slow listener
    slows the simulated clock (as a busy machine does) instead of losing samples, and no hand-off
    thread per connection costs half the node's CPU (0.22 -> 0.11 CPU s per simulated second,
    bridge connected; the hand-off held the loop's GIL longer than the writing, py-spy --gil).
    The bridge's watch topic is written so too: ros-sim keeps in step with what it is told."""
    import rospy

    with warnings.catch_warnings():
        warnings.filterwarnings(
            "ignore",
            message="The publisher should be created with an explicit keyword",
            category=SyntaxWarning,
        )
        return rospy.Publisher(topic, data_class, queue_size=None)
