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
import math
import socket
import time
from dataclasses import dataclass, replace
from typing import Any
from urllib.parse import parse_qs, urlsplit

from opto_cli.errors import OptoError
from opto_cli.limits import cut
from opto_cli.robot import (
    KeyHolder,
    RejectedReplyError,
    Robot,
    RobotConnectionError,
    stopped_result,
)
from opto_cli.robot.control import SafetyStop
from opto_cli.robot.controls import CONTROLS
from opto_cli.robot.types import Controls, HandoverRequest, HandoverResult, PersonTiming
from opto_cli.robot.wire import (
    CAPABILITIES,
    ECHOED_IN_A_ROW,
    ERROR_CODES,
    MAX_LINE,
    PROTOCOL_VERSION,
    PROTOCOL_VERSIONS,
    ProtocolViolationError,
    RejectedResultError,
    Tolerances,
    check_applied,
    check_result,
    controls_from_wire,
    decode,
    encode,
    params_from_wire,
    params_to_wire,
    payload_to_wire,
    person_from_wire,
    person_to_wire,
    result_from_wire,
    result_to_wire,
    stop_code,
)

__all__ = [
    "CAPABILITIES",
    "ERROR_CODES",
    "MAX_LINE",
    "PROTOCOL_VERSION",
    "PROTOCOL_VERSIONS",
    "Address",
    "Connection",
    "ProtocolViolationError",
    "RejectedReplyError",
    "RemoteRobot",
    "decode",
    "encode",
    "open_remote",
    "params_from_wire",
    "params_to_wire",
    "parse_address",
    "person_from_wire",
    "person_to_wire",
    "result_from_wire",
    "result_to_wire",
]

DEFAULT_CONNECT_TIMEOUT = 5.0  # s to connect and to get the hello reply
DEFAULT_HANDOVER_TIMEOUT = 120.0  # s, in all, for one handover's result (a real one takes ~15 s)
CANCEL_GRACE = 2.0  # s to wait for the cancel's answer before the connection is closed


class DeadlineError(RobotConnectionError):
    """No (whole) reply before the deadline."""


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
    """One connection to a robot server: send a request, read its reply, before a deadline.

    The deadline is for the whole reply, however slowly it trickles in; a version-2 server's
    progress messages for the request are read and passed over (they keep nothing alive past
    the deadline)."""

    def __init__(self, address: Address) -> None:
        self.address = address
        self._next_id = 0
        self._buffer = b""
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
        self.progress = 0  # progress messages read so far

    def send_raw(self, data: bytes) -> None:
        try:
            self._sock.settimeout(self.address.connect_timeout)
            self._sock.sendall(data)
        except OSError as exc:
            self.close()
            raise RobotConnectionError(
                f"the connection to the robot server at {self.address.url} was lost "
                f"({_reason(exc)})"
            ) from None

    def _line(self, deadline: float, timeout: float, what: str) -> bytes:
        while True:
            newline = self._buffer.find(b"\n")
            if 0 <= newline <= MAX_LINE:
                line, self._buffer = self._buffer[: newline + 1], self._buffer[newline + 1 :]
                return line
            if newline > MAX_LINE or len(self._buffer) > MAX_LINE:
                self.close()
                raise RobotConnectionError(
                    f"the robot server at {self.address.url} sent a line longer than "
                    f"{MAX_LINE} bytes during {what}"
                )
            left = deadline - time.monotonic()
            if left <= 0:
                raise DeadlineError(
                    f"the robot server at {self.address.url} sent no reply to {what} within "
                    f"{timeout:g} s"
                )
            try:
                self._sock.settimeout(left)
                chunk = self._sock.recv(65536)
            except TimeoutError:
                continue
            except OSError as exc:
                self.close()
                raise RobotConnectionError(
                    f"the connection to the robot server at {self.address.url} was lost during "
                    f"{what} ({_reason(exc)})"
                ) from None
            if not chunk:
                self.close()
                if self._buffer:
                    raise RobotConnectionError(
                        f"the robot server at {self.address.url} sent a broken line during {what}"
                    )
                raise RobotConnectionError(
                    f"the robot server at {self.address.url} closed the connection during {what}"
                )
            self._buffer += chunk

    def read(
        self, timeout: float, what: str, deadline: float | None = None, keep_open: bool = False
    ) -> dict[str, Any]:
        """The next message; RobotConnectionError on a timeout, a drop or a broken line (the
        connection closed, but for a timeout with `keep_open`: then a cancel can follow)."""
        end = deadline if deadline is not None else time.monotonic() + timeout
        try:
            line = self._line(end, timeout, what)
        except DeadlineError:
            if not keep_open:
                self.close()
            raise
        try:
            return decode(line)
        except ProtocolViolationError as exc:
            self.close()
            raise RobotConnectionError(
                f"the robot server at {self.address.url} broke the protocol during {what}: {exc}"
            ) from None

    def send(self, message: dict[str, Any]) -> int:
        """Send one request with the next id; the id."""
        self._next_id += 1
        self.send_raw(encode({"id": self._next_id, **message}))
        return self._next_id

    def reply(
        self, rid: int, what: str, timeout: float, deadline: float, keep_open: bool = False
    ) -> dict[str, Any]:
        """The reply to request `rid` (progress messages for it passed over)."""
        while True:
            reply = self.read(timeout, what, deadline, keep_open)
            if reply.get("type") == "progress" and reply.get("id") == rid:
                self.progress += 1
                continue
            return reply

    def request(self, message: dict[str, Any], timeout: float) -> dict[str, Any]:
        """Send one request and return its reply (an error reply is returned, not raised)."""
        what = f"the {message.get('type')} request"
        rid = self.send(message)
        reply = self.reply(rid, what, timeout, time.monotonic() + timeout)
        if reply.get("id") != rid:
            self.close()
            raise RobotConnectionError(
                f"the robot server at {self.address.url} broke the protocol during {what}: "
                f"the reply's id is {reply.get('id')!r}, not {rid}"
            )
        return reply

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self._sock.close()


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc) or type(exc).__name__


def error_text(reply: dict[str, Any]) -> str:
    error = reply.get("error")
    message = reply.get("message")
    return cut(f"{error}: {message}" if message else str(error))


def _text(value: Any, limit: int = 200) -> str:
    return value[:limit] if isinstance(value, str) else ""


class RemoteRobot(Robot):
    """A `Robot` over a TCP connection to a robot server.

    It offers protocol 2 and falls back to 1 on the same connection when the server speaks
    only 1. Every result is checked as strictly as `opto robot check` checks (wire.check_result,
    against `reach_tolerance` and the handover deadline); one that fails raises
    RejectedReplyError naming the field. A handover past its deadline, or interrupted by
    Ctrl-C, is cancelled (protocol 2) before the connection closes."""

    backend = "tcp"

    def __init__(self, address: Address, reach_tolerance: float = 0.01) -> None:
        self.address = address
        self.spec = address.url
        self.tolerances = Tolerances(reach=reach_tolerance)
        self._conn: Connection | None = Connection(address)
        self.workspace_reply: dict[str, Any] = {}
        self.echoed = 0  # successes in a row reporting exactly the V_max and F_min asked
        try:
            reply = self._hello(PROTOCOL_VERSION)
            if reply.get("type") == "error" and reply.get("error") == "unsupported_version":
                supported = reply.get("supported")
                common = [
                    v for v in PROTOCOL_VERSIONS if isinstance(supported, list) and v in supported
                ]
                if common:
                    reply = self._hello(max(common))
            if reply.get("type") == "error":
                raise RobotConnectionError(
                    f"the robot server at {address.url} refused the hello: {error_text(reply)}",
                    hint=f"opto speaks robot protocol {_versions()} (docs/robot-protocol.md).",
                )
            version = reply.get("protocol")
            if reply.get("type") != "hello" or version not in PROTOCOL_VERSIONS:
                raise RobotConnectionError(
                    f"the robot server at {address.url} speaks robot protocol "
                    f"{version!r}; opto speaks {_versions()}",
                    hint="Update the server or opto so that the versions agree.",
                )
            self.version: int = int(version)
            robot = reply.get("robot")
            self.robot_name = robot if isinstance(robot, str) and robot else "unnamed robot"
            caps = reply.get("capabilities")
            self.capabilities = (
                tuple(c for c in caps if isinstance(c, str)) if isinstance(caps, list) else ()
            )
            self.firmware = _text(reply.get("firmware"))
            self.adapter = _text(reply.get("adapter"))
            echo = reply.get("echo")
            self.echo = (
                tuple(e for e in echo if isinstance(e, str)) if isinstance(echo, list) else ()
            )
            self.listed: dict[str, tuple[float, float]] = {}
            """Version 3: every control `hello` listed (those opto does not know too), range."""
            if self.version >= 3:
                try:
                    self.listed = controls_from_wire(reply.get("controls"))
                except ProtocolViolationError as exc:
                    raise RobotConnectionError(
                        f"the robot server at {address.url} lists its controls wrongly: {exc}",
                        hint="Fix the server's hello (docs/robot-protocol.md, version 3).",
                    ) from None
                self.controls = tuple(name for name in CONTROLS if name in self.listed)
                self.control_ranges = {name: self.listed[name] for name in self.controls}
            record = reply.get("record")
            instance = reply.get("instance")
            self.holder = KeyHolder(
                (record if record in ("durable", "volatile") else "unknown")
                if self.version >= 2
                else "none",
                _text(instance) if self.version >= 2 else "",
            )
            space = reply.get("workspace")
            if isinstance(space, dict):
                self.workspace_reply = space
            else:
                try:
                    self.workspace_reply = self.workspace()
                except RobotConnectionError:
                    if self._conn is None:  # lost, not merely refused: nothing can run
                        raise
        except BaseException:
            self.close()
            raise
        self.name = f"{self.robot_name} via {address.url}"

    def _hello(self, version: int) -> dict[str, Any]:
        conn = self._connection()
        return conn.request(
            {"type": "hello", "protocol": version, "client": _client()},
            self.address.connect_timeout,
        )

    def provenance(self) -> dict[str, Any]:
        """What session.json records of this robot for a run: who it is and what it offers."""
        space = {k: v for k, v in self.workspace_reply.items() if k in ("ranges", "statement")}
        return {
            "backend": self.backend,
            "address": self.spec,
            "robot": self.robot_name,
            "protocol": self.version,
            "capabilities": list(self.capabilities),
            "measured": "measured" in self.capabilities,
            "echo": list(self.echo),
            "firmware": self.firmware,
            "adapter": self.adapter,
            "workspace": space,
            **({"controls": controls_to_wire_listed(self.listed)} if self.version >= 3 else {}),
        }

    def key_holder(self) -> KeyHolder:
        """The server's record of keys, as its `hello` said (protocol 1: none)."""
        return self.holder

    def _connection(self) -> Connection:
        if self._conn is None:
            raise RobotConnectionError(
                f"the connection to the robot server at {self.address.url} was lost earlier"
            )
        return self._conn

    def workspace(self) -> dict[str, Any]:
        """The server's `workspace` reply (ranges and/or a statement)."""
        reply = self._call({"type": "workspace"}, self.address.connect_timeout)
        if reply.get("type") != "workspace":
            raise RobotConnectionError(
                f"the robot server at {self.address.url} answered workspace with a "
                f"{reply.get('type')!r} reply"
            )
        return reply

    def handover(self, params: Controls, person: PersonTiming, seed: int) -> HandoverResult:
        return self.handover_request(HandoverRequest(params, person, seed))

    def handover_request(self, request: HandoverRequest) -> HandoverResult:
        """Run one handover; the checked result, or RejectedReplyError / RobotConnectionError."""
        conn = self._connection()
        message: dict[str, Any] = {
            "type": "handover",
            "params": params_to_wire(request.params, self.controls),
            "person": person_to_wire(request.person),
            "seed": request.seed,
        }
        if request.payload is not None and self.version >= 3:
            message["object"] = payload_to_wire(request.payload)
        key = request.key or f"anonymous/{request.seed}/{time.monotonic_ns()}"
        if self.version >= 2:
            message["key"] = key
        timeout = self.address.handover_timeout
        what = "the handover request"
        rid: int | None = None
        try:
            rid = conn.send(message)
            reply = conn.reply(rid, what, timeout, time.monotonic() + timeout, keep_open=True)
        except DeadlineError as exc:
            self._cancel(conn, key)
            self.close()
            raise DeadlineError(
                f"{exc}; "
                + ("a cancel was sent" if self.version >= 2 else "the connection was closed")
            ) from None
        except RobotConnectionError:
            self._conn = None
            raise
        except KeyboardInterrupt:
            self._cancel(conn, key)
            self.close()
            raise
        if reply.get("type") == "error" and reply.get("id") == rid:
            error = reply.get("error")
            if error == "robot_error" or error not in ERROR_CODES:
                # the robot's own trouble (or words the client does not know): it may have
                # moved and stopped anywhere, so a safety stop, never a request to send again
                stop = SafetyStop("controller_fault", f"the server's error {error_text(reply)}")
                stopped = stopped_result(request.params, stop)
                return stopped if self.version >= 2 else replace(stopped, failure="fault")
            raise RobotConnectionError(
                f"the robot server at {self.address.url} answered the handover request with "
                f"an error: {error_text(reply)}"
            )
        try:
            return self._checked(request, reply, rid, key)
        except RejectedResultError as exc:
            self.close()
            said = reply.get("result")
            raise RejectedReplyError(
                f"the robot server at {self.address.url} sent a result opto cannot accept: {exc}",
                exc.field,
                stop_code(said.get("outcome"), said.get("detail"))
                if isinstance(said, dict)
                else None,
            ) from None

    def _checked(
        self, request: HandoverRequest, reply: dict[str, Any], rid: int, key: str
    ) -> HandoverResult:
        if reply.get("type") != "result":
            raise RejectedResultError("type", f"the reply is a {reply.get('type')!r}, not a result")
        if reply.get("id") != rid:
            raise RejectedResultError(
                "id", f"the reply's id is {reply.get('id')!r}, not the request's {rid}"
            )
        if self.version >= 2:
            if reply.get("key") != key:
                raise RejectedResultError(
                    "key", f"the reply's key is {str(reply.get('key'))[:80]!r}, not {key!r}"
                )
            check_applied(request.params, reply.get("applied"), self.controls)
            if reply.get("repeated") is True and not request.resent:
                raise RejectedResultError(
                    "repeated",
                    f"the server answers key {key[:80]!r} from its record, but opto never sent "
                    "it before: whatever it recorded under that key is not this handover",
                )
        try:
            result = result_from_wire(reply.get("result"), self.version)
        except ProtocolViolationError as exc:
            field = str(exc).split(":", 1)[0]
            raise RejectedResultError(field, str(exc).split(": ", 1)[-1]) from None
        check_result(
            request.params,
            result,
            self.tolerances,
            timeline="timeline" in self.capabilities,
            measured="measured" in self.capabilities,
        )
        if "measured" in self.capabilities and result.success:
            self._measured(request.params, result)
        code = stop_code(result.failure or "success", result.detail)
        if code is not None and code != result.failure:  # a stop reported as recoverable
            return replace(result, failure=code)
        return result

    def _measured(self, asked: Controls, result: HandoverResult) -> None:
        """A robot that says it measures does not report, success after success, exactly the
        V_max and F_min asked: those are echoes (a sensor's reading is never the set point to
        the last bit, three times running)."""
        echo = (result.peak_speed, result.release_force) == (asked["v_max"], asked["f_min"])
        self.echoed = self.echoed + 1 if echo else 0
        if self.echoed >= ECHOED_IN_A_ROW:
            raise RejectedResultError(
                "result.peak_speed",
                f"{self.echoed} successes in a row report exactly the V_max and F_min asked as "
                "the peak speed and release force: echoed, not measured (a robot that does not "
                "measure them leaves out the `measured` capability)",
            )

    def _cancel(self, conn: Connection, key: str) -> None:
        """Ask the server to stop the handover (protocol 2), and give it CANCEL_GRACE to say
        it heard; closing the connection afterwards stops it too (stop on disconnect)."""
        if self.version < 2:
            return
        with contextlib.suppress(RobotConnectionError, OSError):
            rid = conn.send({"type": "cancel", "key": key})
            deadline = time.monotonic() + CANCEL_GRACE
            while True:
                reply = conn.read(CANCEL_GRACE, "the cancel request", deadline)
                if reply.get("id") == rid:
                    return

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


def _versions() -> str:
    """The versions opto speaks, in words: `1, 2 and 3`."""
    *rest, last = map(str, PROTOCOL_VERSIONS)
    return f"{', '.join(rest)} and {last}" if rest else last


def controls_to_wire_listed(listed: dict[str, tuple[float, float]]) -> list[dict[str, Any]]:
    """What `hello` listed, as session.json `runs` records it (name, unit when opto knows the
    control, range)."""
    return [
        {
            "name": name,
            **({"unit": CONTROLS[name].unit} if name in CONTROLS else {}),
            "range": [lo, hi],
        }
        for name, (lo, hi) in listed.items()
    ]


def _client() -> str:
    from opto_cli import __version__

    return f"opto {__version__}"


def open_remote(text: str) -> RemoteRobot:
    """Connect to the robot server at `tcp://HOST:PORT` and say hello."""
    return RemoteRobot(parse_address(text))
