"""Robot servers that each break the robot protocol in one way (never used by a command).

The faults a lab's first adapter makes, or a real arm in trouble: `FaultyServer(fault, robot)`
is the reference server (`RobotServer`) with one of `FAULTS` injected. The tests run each
against the client (a session must pause, never record the fault as a success) and against
`opto robot check` (which must name it). `practice` is the protocol's practice handover: the
faults that hide "whenever the value is not the practice value" spare it, as the broken servers
the checker once passed did.
"""

from __future__ import annotations

import socket
import struct
import threading
import time
from dataclasses import dataclass
from typing import Any

from opto_cli.robot import Backend, Robot
from opto_cli.robot.control import HandoverControl, SafetyStop
from opto_cli.robot.server import RobotServer, _Handler
from opto_cli.robot.types import HandoverRequest, HandoverResult
from opto_cli.robot.wire import encode

FAULTS: dict[str, str] = {
    "estop": "every handover after the first `after` answers estop (protocol 1: fault)",
    "fast": "peak speed 100 m/s whenever v_max is not the practice value",
    "negative_force": "release force -5 N whenever f_min is not the practice value",
    "no_release": "a success whose timeline has no robot release",
    "out_of_order": "the robot's activities out of order",
    "other_target": "a target that is not the one asked",
    "far": "reached 100 mm off the target, and not reported no_trajectory",
    "person_too_long": "the person active 32.8 s inside a 7.4 s handover",
    "zero": "a success with peak speed 0 m/s and release force 0 N",
    "huge_duration": "a duration of 1e308 s",
    "capped": "caps v_max at 0.5, says so in its workspace, and applies 0.5 (protocol 2)",
    "narrow": "a workspace narrower than the protocol's ranges",
    "reset": "resets the connection after `after` handovers on it",
    "early": "answers a handover with the id of the next request",
    "typed_workspace": "answers a handover with a reply of type workspace",
    "other_key": "echoes another handover's key (protocol 2)",
    "drip": "sends its reply a byte every 0.2 s",
    "twice": "ignores the key record: a repeated key runs the handover again (protocol 2)",
    "estop_error": "every handover after the first `after` answers the error robot_error",
    "estop_stopped": "every handover after the first `after` answers estop (protocol 1: fault) "
    "where the arm stopped, 0.2 m short, with duration -1",
    "protective_no_trajectory": "every handover after the first `after` answers no_trajectory "
    "with the detail 'protective stop'",
    "halted": "every handover after the first `after` answers an outcome no protocol has, halted",
    "grasp_early": "the person grasps a quarter into the robot's reach, before the object is there",
    "instant": "a success that takes 0 s, every interval [0, 0]",
    "echoed": "claims `measured` and reports the V_max and F_min asked, exactly, as the peak "
    "speed and release force",
    "capped_quiet": "caps v_max at 0.5 without a word: applies 0.5, and echoes and reports "
    "the speed asked (protocol 2)",
    "cancel_ignored": "answers a cancel stopping, and the handover finishes anyway (protocol 3)",
    "repeats_unseen": "answers every key as repeated, from a record of keys never sent "
    "(protocol 2)",
}
STOPS = ("estop", "estop_error", "estop_stopped", "protective_no_trajectory", "halted")
"""The faults that are a safety stop, however the server words it: a session must pause on
each and resume only once the experimenter confirms the robot is clear."""
SESSION_FAULTS = tuple(
    f for f in FAULTS if f not in ("twice", "echoed", "capped_quiet", "cancel_ignored")
)
"""The faults a session sees at their first handover (`twice` shows only when a key is sent
again, `capped_quiet` only across speeds, `cancel_ignored` only on a cancel: `opto robot check`
sends them; `echoed` shows on the third success in a row, tested on its own)."""


@dataclass(frozen=True)
class Practice:
    """The practice values a fault spares."""

    v_max: float = 0.4
    f_min: float = 17.0


class _Runs:
    """A backend that counts what it ran (a repeated key must not run twice)."""

    def __init__(self, robot: Robot | Backend) -> None:
        self.inner = robot
        self.stops_mid_handover = not isinstance(robot, Robot) and robot.stops_mid_handover
        self.keys: list[str] = []
        self.lock = threading.Lock()

    def run(self, request: HandoverRequest, control: HandoverControl) -> HandoverResult:
        with self.lock:
            self.keys.append(request.key)
        if isinstance(self.inner, Robot):
            return self.inner.handover(request.params, request.person, request.seed)
        return self.inner.run(request, control)

    def safety(self) -> SafetyStop | None:
        return None if isinstance(self.inner, Robot) else self.inner.safety()


class FaultyServer(RobotServer):
    """The reference server with `fault` (a key of FAULTS) injected; `after` counts handovers
    for `estop` (across connections) and `reset` (per connection)."""

    def __init__(
        self,
        fault: str,
        robot: Robot | Backend,
        *,
        after: int = 1,
        practice: Practice = Practice(),
        **kwargs: Any,
    ) -> None:
        if fault not in FAULTS:
            raise ValueError(f"fault {fault!r} is not one of {', '.join(FAULTS)}")
        self.fault = fault
        self.after = after
        self.practice = practice
        self.runs = _Runs(robot)
        self.handovers = 0
        self._count_lock = threading.Lock()
        if fault == "narrow":
            kwargs["workspace"] = {"ranges": {"x": [0.85, 1.0]}, "statement": "a small arm"}
        if fault == "capped":
            kwargs["workspace"] = {"ranges": {"v_max": [0, 0.5]}, "statement": "caps v_max"}
        super().__init__(self.runs, **kwargs)
        if fault in ("reset", "drip"):
            self.RequestHandlerClass = _FaultyHandler

    # -- what the record does ------------------------------------------------------------------

    def _handover(
        self, rid: int | None, message: dict[str, Any], version: int, conn: Any
    ) -> dict[str, Any]:
        if self.fault == "capped" and isinstance(message.get("params"), dict):
            asked = message["params"].get("v_max")
            if isinstance(asked, int | float) and asked > 0.5:
                message = {**message, "params": {**message["params"], "v_max": 0.5}}
                reply = super()._handover(rid, message, version, conn)
                if "applied" in reply:
                    reply["applied"]["v_max"] = 0.5
                return reply
        if self.fault == "capped_quiet" and isinstance(message.get("params"), dict):
            asked = message["params"].get("v_max")
            if isinstance(asked, int | float) and asked > 0.5:
                message = {**message, "params": {**message["params"], "v_max": 0.5}}
                reply = super()._handover(rid, message, version, conn)
                if "applied" in reply:
                    reply["applied"]["v_max"] = asked
                if reply.get("type") == "result" and reply["result"]["outcome"] == "success":
                    reply["result"]["peak_speed"] = asked
                return reply
        if self.fault == "twice" and version >= 2:
            message = {**message, "key": f"{message.get('key')}#{time.monotonic_ns()}"}
            reply = super()._handover(rid, message, version, conn)
            if "key" in reply:
                reply["key"] = str(reply["key"]).split("#", 1)[0]
            return reply
        return super()._handover(rid, message, version, conn)

    def reply_to(self, message: dict[str, Any], conn: Any = None) -> dict[str, Any]:
        stopped = False
        if message.get("type") == "handover" and self.fault in STOPS:
            with self._count_lock:
                self.handovers += 1
                stopped = self.handovers > self.after
        reply = super().reply_to(message, conn)
        if self.fault == "cancel_ignored" and reply.get("type") == "cancel":
            reply["state"] = "stopping"
        if stopped and self.fault == "estop_error":
            return {
                "id": reply.get("id"),
                "type": "error",
                "error": "robot_error",
                "message": "emergency stop button pressed",
            }
        if reply.get("type") == "result":
            self._tamper(reply, message, conn, stopped)
        return reply

    def _tamper(
        self, reply: dict[str, Any], message: dict[str, Any], conn: Any, stopped: bool
    ) -> None:
        result = reply["result"]
        params = message.get("params") or {}
        f = self.fault
        v2 = (getattr(conn, "version", None) or 1) >= 2
        if f in ("estop", "estop_stopped") and stopped:
            result.update(
                outcome="estop" if v2 else "fault",
                detail="emergency stop button pressed",
                timeline=[],
            )
            if f == "estop_stopped":
                result.update(reached=[result["target"][0] - 0.2, *result["target"][1:]])
                result.update(duration=-1)
        elif f == "protective_no_trajectory" and stopped:
            result.update(
                outcome="no_trajectory",
                detail="protective stop",
                reached=result["target"],
                peak_speed=0.0,
                release_force=0.0,
                timeline=[],
            )
        elif f == "halted" and stopped:
            result.update(outcome="halted", detail="the arm halted", timeline=[])
        elif f == "fast" and params.get("v_max") != self.practice.v_max:
            result["peak_speed"] = 100.0
        elif f == "negative_force" and params.get("f_min") != self.practice.f_min:
            result["release_force"] = -5.0
        elif f == "no_release" and result["outcome"] == "success":
            result["timeline"] = [
                i
                for i in result["timeline"]
                if not (i["agent"] == "robot" and i["activity"] == "release")
            ]
        elif f == "out_of_order":
            robot = [i for i in result["timeline"] if i["agent"] == "robot"]
            person = [i for i in result["timeline"] if i["agent"] == "person"]
            result["timeline"] = list(reversed(robot)) + person
        elif f == "other_target":
            result["target"] = [result["target"][0] + 0.1, *result["target"][1:]]
        elif f == "far":
            result["reached"] = [result["reached"][0] + 0.1, *result["reached"][1:]]
        elif f == "person_too_long":
            result["duration"] = 7.4
            result["timeline"] = [
                {**i, "end": min(i["end"], 7.4), "start": min(i["start"], 7.4)}
                for i in result["timeline"]
            ] + [{"agent": "person", "activity": "restore", "start": 0.0, "end": 32.8}]
        elif f == "zero" and result["outcome"] == "success":
            result["peak_speed"] = 0.0
            result["release_force"] = 0.0
        elif f == "huge_duration":
            result["duration"] = 1e308
        elif f == "grasp_early" and result["outcome"] == "success":
            reach = next(
                i for i in result["timeline"] if (i["agent"], i["activity"]) == ("robot", "reach")
            )
            grasp = reach["start"] + (reach["end"] - reach["start"]) / 4
            result["timeline"] = [i for i in result["timeline"] if i["agent"] == "robot"] + [
                {"agent": "person", "activity": "wait", "start": 0.0, "end": grasp - 0.2},
                {"agent": "person", "activity": "reach", "start": grasp - 0.2, "end": grasp},
                {"agent": "person", "activity": "grasp_pull", "start": grasp, "end": grasp + 0.5},
            ]
        elif f == "instant" and result["outcome"] == "success":
            result["duration"] = 0.0
            result["timeline"] = [{**i, "start": 0.0, "end": 0.0} for i in result["timeline"]]
        elif f == "echoed" and result["outcome"] == "success":
            result["peak_speed"] = params.get("v_max")
            result["release_force"] = params.get("f_min")
        elif f == "repeats_unseen" and "repeated" in reply:
            reply["repeated"] = True
        elif f == "early" and isinstance(reply.get("id"), int):
            reply["id"] += 1
        elif f == "typed_workspace":
            reply["type"] = "workspace"
        elif f == "other_key" and "key" in reply:
            reply["key"] = f"{reply['key']}/other"


class _FaultyHandler(_Handler):
    """The faults that live on the socket: a reset, a dripping reply."""

    server: FaultyServer

    def setup(self) -> None:
        self.count = 0

    def _dispatch(self, conn: Any, message: dict[str, Any]) -> None:
        server = self.server
        if message.get("type") == "handover" and server.fault == "reset":
            self.count += 1
            if self.count > server.after:
                sock: socket.socket = self.request
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
                sock.close()  # with linger 0: a reset, not a close
                conn.closed = True
                return
        if server.fault == "drip" and message.get("type") == "handover":
            reply = server.reply_to(message, conn)
            for byte in encode(reply):
                try:
                    self.request.sendall(bytes([byte]))
                except OSError:
                    return
                time.sleep(0.2)
            return
        super()._dispatch(conn, message)
