"""A robot behind a TCP server: the client side of the robot protocol (docs/robot-protocol.md).

Newline-delimited JSON over one TCP connection, standard library only. Every request carries an
`id` and gets exactly one reply with the same `id`. The client says `hello` on connecting and
refuses a server that speaks another protocol version. A connection that cannot be made, a reply
that does not come within its timeout, a dropped connection or a reply that is not the protocol
raise `RobotConnectionError`: the session pauses on it, and `--resume` re-runs the handover that
was in flight once the robot is back.

This module imports no pybullet: it is what `opto run --robot tcp://…` loads, and what the
session needs to recognise a lost robot.
"""

from __future__ import annotations

import contextlib
import json
import math
import socket
from dataclasses import asdict, dataclass, fields
from typing import Any
from urllib.parse import parse_qs, urlsplit

from opto_cli.errors import OptoError
from opto_cli.robot import ClosesOnExit, RobotConnectionError
from opto_cli.robot.types import (
    HandoverParams,
    HandoverResult,
    Interval,
    PersonTiming,
)
from opto_cli.vocab import AGENTS, FAILURES, PARAMETERS

PROTOCOL_VERSION = 1
"""The robot protocol's version: a change that an old peer would misread bumps it."""

CAPABILITIES = ("timeline", "measured")
"""What a server may offer: `timeline` (results carry each agent's activity intervals),
`measured` (peak speed, release force and reached position are measured, not echoed)."""

ERROR_CODES = ("bad_json", "bad_request", "unknown_type", "unsupported_version", "robot_error")

DEFAULT_CONNECT_TIMEOUT = 5.0  # s to connect and to get the hello reply
DEFAULT_HANDOVER_TIMEOUT = 120.0  # s for one handover's reply (a real one takes ~15 s)
MAX_LINE = 1 << 20  # bytes: a longer line is not a message of this protocol


class ProtocolViolationError(ValueError):
    """A message that is not what the protocol says (the text says what is wrong)."""


# -- the wire format --------------------------------------------------------------------------


def encode(message: dict[str, Any]) -> bytes:
    """One message as one line of JSON (no NaN or infinity: they are not JSON)."""
    return json.dumps(message, allow_nan=False, separators=(",", ":")).encode() + b"\n"


def decode(line: bytes) -> dict[str, Any]:
    """One line as a message object; ProtocolViolationError when it is not a JSON object."""
    try:
        message = json.loads(line.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise ProtocolViolationError(f"not a line of JSON ({exc})") from None
    if not isinstance(message, dict):
        raise ProtocolViolationError("not a JSON object")
    return message


def _number(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ProtocolViolationError(f"{what}: expected a finite number, got {value!r}")
    return float(value)


def _point(value: Any, what: str) -> tuple[float, float, float]:
    if not isinstance(value, list) or len(value) != 3:
        raise ProtocolViolationError(f"{what}: expected [x, y, z], got {value!r}")
    return (_number(value[0], what), _number(value[1], what), _number(value[2], what))


def _object(message: dict[str, Any], key: str) -> dict[str, Any]:
    value = message.get(key)
    if not isinstance(value, dict):
        raise ProtocolViolationError(f"{key}: expected an object, got {value!r}")
    return value


def params_to_wire(params: HandoverParams) -> dict[str, float]:
    return {name: getattr(params, name) for name in PARAMETERS}


def params_from_wire(value: Any) -> HandoverParams:
    if not isinstance(value, dict):
        raise ProtocolViolationError(f"params: expected an object, got {value!r}")
    missing = [name for name in PARAMETERS if name not in value]
    if missing:
        raise ProtocolViolationError(f"params: missing {', '.join(missing)}")
    return HandoverParams(**{name: _number(value[name], f"params.{name}") for name in PARAMETERS})


def person_to_wire(person: PersonTiming) -> dict[str, float]:
    return {k: float(v) for k, v in asdict(person).items()}


def person_from_wire(value: Any) -> PersonTiming:
    """The person's timing; a key left out takes its default (a real robot may ignore it)."""
    if value is None:
        return PersonTiming()
    if not isinstance(value, dict):
        raise ProtocolViolationError(f"person: expected an object, got {value!r}")
    known = {f.name for f in fields(PersonTiming)}
    return PersonTiming(**{k: _number(v, f"person.{k}") for k, v in value.items() if k in known})


def result_to_wire(result: HandoverResult) -> dict[str, Any]:
    return {
        "outcome": "success" if result.success else result.failure,
        "target": list(result.target),
        "reached": list(result.reached),
        "peak_speed": result.peak_speed,
        "release_force": result.release_force,
        "duration": result.duration,
        "timeline": [
            {"agent": i.agent, "activity": i.activity, "start": i.start, "end": i.end}
            for i in result.timeline
        ],
    }


def result_from_wire(value: Any) -> HandoverResult:
    """A handover result as the server sent it; ProtocolViolationError naming what is wrong."""
    if not isinstance(value, dict):
        raise ProtocolViolationError(f"result: expected an object, got {value!r}")
    outcome = value.get("outcome")
    if outcome != "success" and outcome not in FAILURES:
        raise ProtocolViolationError(
            f"result.outcome: expected success or one of {', '.join(FAILURES)}, got {outcome!r}"
        )
    for key in ("target", "reached", "peak_speed", "release_force", "duration"):
        if key not in value:
            raise ProtocolViolationError(f"result: missing {key}")
    duration = _number(value["duration"], "result.duration")
    if duration < 0:
        raise ProtocolViolationError(f"result.duration: negative ({duration})")
    raw_timeline = value.get("timeline", [])
    if not isinstance(raw_timeline, list):
        raise ProtocolViolationError(f"result.timeline: expected a list, got {raw_timeline!r}")
    timeline = []
    for n, item in enumerate(raw_timeline):
        what = f"result.timeline[{n}]"
        if not isinstance(item, dict):
            raise ProtocolViolationError(f"{what}: expected an object, got {item!r}")
        agent, activity = item.get("agent"), item.get("activity")
        if agent not in AGENTS:
            raise ProtocolViolationError(f"{what}.agent: expected robot or person, got {agent!r}")
        if not isinstance(activity, str) or not activity:
            raise ProtocolViolationError(f"{what}.activity: expected a name, got {activity!r}")
        start = _number(item.get("start"), f"{what}.start")
        end = _number(item.get("end"), f"{what}.end")
        if end < start:
            raise ProtocolViolationError(f"{what}: ends ({end}) before it starts ({start})")
        timeline.append(Interval(agent, activity, start, end))
    return HandoverResult(
        success=outcome == "success",
        failure=None if outcome == "success" else outcome,
        target=_point(value["target"], "result.target"),
        reached=_point(value["reached"], "result.reached"),
        peak_speed=_number(value["peak_speed"], "result.peak_speed"),
        release_force=_number(value["release_force"], "result.release_force"),
        duration=duration,
        timeline=tuple(timeline),
    )


# -- the address ------------------------------------------------------------------------------

MAX_PORT = 65535


@dataclass(frozen=True)
class Address:
    """`tcp://HOST:PORT[?connect_timeout=S&handover_timeout=S]`."""

    host: str
    port: int
    connect_timeout: float = DEFAULT_CONNECT_TIMEOUT
    handover_timeout: float = DEFAULT_HANDOVER_TIMEOUT

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"tcp://{host}:{self.port}"


def parse_address(text: str) -> Address:
    """The robot server's address; OptoError saying what is wrong with it."""
    hint = "For example tcp://127.0.0.1:5757 (optionally ?connect_timeout=5&handover_timeout=120)."
    try:  # urlsplit itself raises on a malformed [IPv6] host, .port on a port past 65535
        parts = urlsplit(text)
        port = parts.port
        host = parts.hostname
    except ValueError:
        raise OptoError(f"robot address {text!r} is not tcp://HOST:PORT", hint=hint) from None
    if parts.scheme != "tcp" or not host or port is None or parts.path not in ("", "/"):
        raise OptoError(f"robot address {text!r} is not tcp://HOST:PORT", hint=hint)
    if not 1 <= port <= MAX_PORT:
        raise OptoError(f"robot address {text!r}: the port must be 1–{MAX_PORT}", hint=hint)
    timeouts = {
        "connect_timeout": DEFAULT_CONNECT_TIMEOUT,
        "handover_timeout": DEFAULT_HANDOVER_TIMEOUT,
    }
    for key, values in parse_qs(parts.query, keep_blank_values=True).items():
        if key not in timeouts:
            raise OptoError(f"robot address {text!r}: unknown option {key!r}", hint=hint)
        try:
            seconds = float(values[-1])
        except ValueError:
            seconds = math.nan
        if not (math.isfinite(seconds) and seconds > 0):
            raise OptoError(
                f"robot address {text!r}: {key} must be a number of seconds > 0", hint=hint
            )
        timeouts[key] = seconds
    return Address(host, port, **timeouts)


# -- the client -------------------------------------------------------------------------------


class Connection:
    """One connection to a robot server: send a request, read its reply, with a timeout."""

    def __init__(self, address: Address) -> None:
        self.address = address
        self._next_id = 0
        try:
            self._sock = socket.create_connection(
                (address.host, address.port), timeout=address.connect_timeout
            )
        except OSError as exc:
            raise RobotConnectionError(
                f"cannot connect to the robot server at {address.url} ({_reason(exc)})",
                hint="Start the robot's server (opto robot serve for the simulated Sawyer) "
                "and check the address.",
            ) from None
        self._file = self._sock.makefile("rb")

    def send_raw(self, data: bytes) -> None:
        try:
            self._sock.sendall(data)
        except OSError as exc:
            self.close()
            raise RobotConnectionError(
                f"the connection to the robot server at {self.address.url} was lost "
                f"({_reason(exc)})"
            ) from None

    def read(self, timeout: float, what: str) -> dict[str, Any]:
        """The next message; RobotConnectionError on a timeout, a drop or a broken line."""
        try:
            self._sock.settimeout(timeout)
            line = self._file.readline(MAX_LINE + 1)
        except TimeoutError:
            self.close()
            raise RobotConnectionError(
                f"the robot server at {self.address.url} sent no reply to {what} within "
                f"{timeout:g} s"
            ) from None
        except OSError as exc:
            self.close()
            raise RobotConnectionError(
                f"the connection to the robot server at {self.address.url} was lost during "
                f"{what} ({_reason(exc)})"
            ) from None
        if not line.endswith(b"\n"):
            self.close()
            if not line:
                raise RobotConnectionError(
                    f"the robot server at {self.address.url} closed the connection during {what}"
                )
            raise RobotConnectionError(
                f"the robot server at {self.address.url} sent a broken line during {what}"
            )
        try:
            return decode(line)
        except ProtocolViolationError as exc:
            self.close()
            raise RobotConnectionError(
                f"the robot server at {self.address.url} broke the protocol during {what}: {exc}"
            ) from None

    def request(self, message: dict[str, Any], timeout: float) -> dict[str, Any]:
        """Send one request and return its reply (an error reply is returned, not raised)."""
        self._next_id += 1
        rid = self._next_id
        what = f"the {message.get('type')} request"
        self.send_raw(encode({"id": rid, **message}))
        reply = self.read(timeout, what)
        if reply.get("id") != rid:
            self.close()
            raise RobotConnectionError(
                f"the robot server at {self.address.url} broke the protocol during {what}: "
                f"the reply's id is {reply.get('id')!r}, not {rid}"
            )
        return reply

    def close(self) -> None:
        for part in (self._file, self._sock):
            with contextlib.suppress(OSError):
                part.close()


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc) or type(exc).__name__


def error_text(reply: dict[str, Any]) -> str:
    error = reply.get("error")
    message = reply.get("message")
    return f"{error}: {message}" if message else str(error)


class RemoteRobot(ClosesOnExit):
    """The `Robot` protocol over a TCP connection to a robot server."""

    backend = "tcp"

    def __init__(self, address: Address) -> None:
        self.address = address
        self.spec = address.url
        self._conn: Connection | None = Connection(address)
        try:
            reply = self._conn.request(
                {"type": "hello", "protocol": PROTOCOL_VERSION, "client": _client()},
                address.connect_timeout,
            )
            if reply.get("type") == "error":
                raise RobotConnectionError(
                    f"the robot server at {address.url} refused the hello: {error_text(reply)}",
                    hint=f"opto speaks robot protocol {PROTOCOL_VERSION} (docs/robot-protocol.md).",
                )
            if reply.get("protocol") != PROTOCOL_VERSION:
                raise RobotConnectionError(
                    f"the robot server at {address.url} speaks robot protocol "
                    f"{reply.get('protocol')!r}; opto speaks {PROTOCOL_VERSION}",
                    hint="Update the server or opto so that the versions agree.",
                )
            robot = reply.get("robot")
            self.robot_name = robot if isinstance(robot, str) and robot else "unnamed robot"
            caps = reply.get("capabilities")
            self.capabilities = (
                tuple(c for c in caps if isinstance(c, str)) if isinstance(caps, list) else ()
            )
        except BaseException:
            self.close()
            raise
        self.name = f"{self.robot_name} via {address.url}"

    def _connection(self) -> Connection:
        if self._conn is None:
            raise RobotConnectionError(
                f"the connection to the robot server at {self.address.url} was lost earlier"
            )
        return self._conn

    def workspace(self) -> dict[str, Any]:
        """The server's `workspace` reply (ranges and/or a statement)."""
        return self._call({"type": "workspace"}, self.address.connect_timeout)

    def handover(self, params: HandoverParams, person: PersonTiming, seed: int) -> HandoverResult:
        reply = self._call(
            {
                "type": "handover",
                "params": params_to_wire(params),
                "person": person_to_wire(person),
                "seed": seed,
            },
            self.address.handover_timeout,
        )
        try:
            return result_from_wire(reply.get("result"))
        except ProtocolViolationError as exc:
            self.close()
            raise RobotConnectionError(
                f"the robot server at {self.address.url} sent a malformed result: {exc}"
            ) from None

    def _call(self, message: dict[str, Any], timeout: float) -> dict[str, Any]:
        conn = self._connection()
        try:
            reply = conn.request(message, timeout)
        except RobotConnectionError:
            self._conn = None
            raise
        if reply.get("type") == "error":
            raise RobotConnectionError(
                f"the robot server at {self.address.url} answered the {message['type']} "
                f"request with an error: {error_text(reply)}"
            )
        return reply

    def close(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None


def _client() -> str:
    from opto_cli import __version__

    return f"opto {__version__}"


def open_remote(text: str) -> RemoteRobot:
    """Connect to the robot server at `tcp://HOST:PORT` and say hello."""
    return RemoteRobot(parse_address(text))
