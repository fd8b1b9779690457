"""`opto robot check`: does a robot server speak the robot protocol as opto needs it?

Each check is named, and says what it saw. The handovers it asks for use the protocol's ranges:
the eight corners of the x, y, z grid (each must be reached, or reported unreachable as
`no_trajectory`) and one handover at the practice values whose measurements must be within
the tolerances below of what was asked. A malformed request must get an error reply, and the
server must go on answering on the same connection.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from opto_cli.protocol import Protocol, to_params
from opto_cli.robot import RobotConnectionError
from opto_cli.robot.remote import (
    ERROR_CODES,
    PROTOCOL_VERSION,
    PROTOCOL_VERSIONS,
    Address,
    Connection,
    ProtocolViolationError,
    params_to_wire,
    person_to_wire,
    result_from_wire,
)
from opto_cli.robot.types import HandoverParams, HandoverResult, PersonTiming
from opto_cli.vocab import PERSON_ACTIVITIES, ROBOT_ACTIVITIES

SPEED_TOLERANCE = 0.05  # m/s, or 10% of V_max when more: peak speed against V_max
FORCE_TOLERANCE = 2.0  # N: release force against F_min
TIME_SLACK = 1e-3  # s: an interval may end this much after the handover's duration
CHECK_NAMES = (
    "connect",
    "version",
    "hello",
    "workspace",
    "corners",
    "results",
    "measured",
    "malformed",
)


@dataclass(frozen=True)
class Check:
    name: str
    passed: bool
    detail: str


@dataclass
class _State:
    address: Address
    protocol: Protocol
    person: PersonTiming
    capabilities: tuple[str, ...] = ()
    results: list[tuple[str, Any]] = field(default_factory=list)


def run_checks(address: Address, protocol: Protocol) -> list[Check]:
    """Every check, in order; a check that cannot run says why and fails."""
    state = _State(address, protocol, protocol.person)
    checks: list[Check] = []
    steps: list[tuple[str, Callable[[_State], str]]] = [
        ("connect", _connect),
        ("version", _version),
        ("hello", _hello),
        ("workspace", _workspace),
        ("corners", _corners),
        ("measured", _measured),
        ("results", _results),
        ("malformed", _malformed),
    ]
    for name, step in steps:
        try:
            checks.append(Check(name, True, step(state)))
        except (_CheckFailedError, RobotConnectionError) as exc:
            checks.append(Check(name, False, str(exc)))
        if name == "connect" and not checks[-1].passed:
            checks += [Check(n, False, "not run: no connection") for n, _ in steps[1:]]
            break
    return checks


class _CheckFailedError(Exception):
    pass


def _open(state: _State) -> Connection:
    return Connection(state.address)


def _hello_reply(conn: Connection, state: _State) -> dict[str, Any]:
    """hello at the newest version, and again at 1 when the server speaks only that."""
    reply = conn.request(
        {"type": "hello", "protocol": PROTOCOL_VERSION, "client": "opto robot check"},
        state.address.connect_timeout,
    )
    supported = reply.get("supported")
    if reply.get("error") == "unsupported_version" and isinstance(supported, list):
        common = [v for v in PROTOCOL_VERSIONS if v in supported]
        if common:
            reply = conn.request(
                {"type": "hello", "protocol": max(common), "client": "opto robot check"},
                state.address.connect_timeout,
            )
    return reply


def _connect(state: _State) -> str:
    conn = _open(state)
    conn.close()
    return f"connected to {state.address.url}"


def _version(state: _State) -> str:
    conn = _open(state)
    try:
        reply = _hello_reply(conn, state)
    finally:
        conn.close()
    if reply.get("type") == "error":
        raise _CheckFailedError(f"hello refused: {reply.get('error')}: {reply.get('message')}")
    if reply.get("type") != "hello":
        raise _CheckFailedError(f"the reply to hello has type {reply.get('type')!r}, not hello")
    if reply.get("protocol") not in PROTOCOL_VERSIONS:
        raise _CheckFailedError(
            f"the server speaks protocol {reply.get('protocol')!r}, not "
            f"{' or '.join(map(str, PROTOCOL_VERSIONS))}"
        )
    return f"protocol {reply.get('protocol')}"


def _hello(state: _State) -> str:
    conn = _open(state)
    try:
        reply = _hello_reply(conn, state)
    finally:
        conn.close()
    robot, caps = reply.get("robot"), reply.get("capabilities")
    if not isinstance(robot, str) or not robot:
        raise _CheckFailedError(f"robot: expected the robot's name, got {robot!r}")
    if not isinstance(caps, list) or not all(isinstance(c, str) for c in caps):
        raise _CheckFailedError(f"capabilities: expected a list of names, got {caps!r}")
    state.capabilities = tuple(caps)
    return f"{robot}; capabilities: {', '.join(caps) or 'none'}"


def _workspace(state: _State) -> str:
    conn = _open(state)
    try:
        reply = conn.request({"type": "workspace"}, state.address.connect_timeout)
    finally:
        conn.close()
    if reply.get("type") != "workspace":
        raise _CheckFailedError(f"the reply has type {reply.get('type')!r}, not workspace")
    ranges, statement = reply.get("ranges"), reply.get("statement")
    if ranges is None and not isinstance(statement, str):
        raise _CheckFailedError("neither ranges nor a statement")
    if ranges is not None:
        if not isinstance(ranges, dict):
            raise _CheckFailedError(f"ranges: expected an object, got {ranges!r}")
        for name, span in ranges.items():
            ok = (
                isinstance(span, list)
                and len(span) == 2
                and all(isinstance(v, int | float) and not isinstance(v, bool) for v in span)
                and span[0] <= span[1]
            )
            if not ok:
                raise _CheckFailedError(f"ranges.{name}: expected [low, high], got {span!r}")
    if statement is not None and not isinstance(statement, str):
        raise _CheckFailedError(f"statement: expected text, got {statement!r}")
    parts = [
        f"ranges for {', '.join(ranges)}" if ranges else "",
        "a statement" if statement else "",
    ]
    return " and ".join(p for p in parts if p)


def _handover(state: _State, conn: Connection, params: HandoverParams, seed: int) -> Any:
    reply = conn.request(
        {
            "type": "handover",
            "params": params_to_wire(params),
            "person": person_to_wire(state.person),
            "seed": seed,
        },
        state.address.handover_timeout,
    )
    if reply.get("type") == "error":
        raise _CheckFailedError(f"error reply: {reply.get('error')}: {reply.get('message')}")
    raw = reply.get("result")
    state.results.append((_describe(params), raw))
    try:
        return result_from_wire(raw)
    except ProtocolViolationError as exc:
        raise _CheckFailedError(f"{_describe(params)}: malformed result: {exc}") from None


def _describe(params: HandoverParams) -> str:
    return f"({params.x:g}, {params.y:g}, {params.z:g})"


def _practice(state: _State) -> HandoverParams:
    p = state.protocol
    return to_params({name: p.parameters[name].practice for name in p.parameters})


def _corners(state: _State) -> str:
    p = state.protocol
    base = _practice(state)
    tol = p.robot.reach_tolerance
    reached, unreachable = 0, 0
    conn = _open(state)
    try:
        spans = [
            (float(p.parameters[n].minimum), float(p.parameters[n].maximum))
            for n in ("x", "y", "z")
        ]
        for seed, (x, y, z) in enumerate(itertools.product(*spans), start=1):
            params = replace(base, x=x, y=y, z=z)
            result = _handover(state, conn, params, seed)
            if result.failure == "no_trajectory":
                unreachable += 1
                continue
            off = math.dist(result.reached, (x, y, z))
            if off > tol:
                raise _CheckFailedError(
                    f"{_describe(params)}: reached {off * 1000:.1f} mm off (tolerance "
                    f"{tol * 1000:g} mm) and not reported no_trajectory"
                )
            reached += 1
    finally:
        conn.close()
    return f"{reached} of 8 reached, {unreachable} reported unreachable"


def _results(state: _State) -> str:
    if not state.results:
        raise _CheckFailedError("no results to check (the corners check got none)")
    timeline = "timeline" in state.capabilities
    for what, raw in state.results:
        try:
            result = result_from_wire(raw)
        except ProtocolViolationError as exc:
            raise _CheckFailedError(f"{what}: {exc}") from None
        _check_result(result, what, timeline)
    return f"{len(state.results)} results well formed" + (" with timelines" if timeline else "")


def _check_result(result: HandoverResult, what: str, timeline: bool) -> None:
    known = {"robot": ROBOT_ACTIVITIES, "person": PERSON_ACTIVITIES}
    for i in result.timeline:
        if i.activity not in known[i.agent]:
            raise _CheckFailedError(
                f"{what}: activity {i.activity!r} of the {i.agent} is not one of "
                f"{', '.join(known[i.agent])}"
            )
        if i.start < 0 or i.end > result.duration + TIME_SLACK:
            raise _CheckFailedError(
                f"{what}: {i.agent} {i.activity} [{i.start}, {i.end}] lies outside the "
                f"handover (0 to {result.duration} s)"
            )
    if timeline and not any(i.agent == "robot" for i in result.timeline):
        raise _CheckFailedError(
            f"{what}: the server offers timelines, but this one has no robot activity"
        )


def _measured(state: _State) -> str:
    params = _practice(state)
    conn = _open(state)
    try:
        result = _handover(state, conn, params, 100)
    finally:
        conn.close()
    if not result.success:
        raise _CheckFailedError(f"the handover at the practice values failed: {result.failure}")
    speed_tol = max(SPEED_TOLERANCE, 0.1 * params.v_max)
    off = math.dist(result.reached, (params.x, params.y, params.z))
    problems = []
    if abs(result.peak_speed - params.v_max) > speed_tol:
        problems.append(
            f"peak speed {result.peak_speed:g} m/s for V_max {params.v_max:g} (± {speed_tol:g})"
        )
    if abs(result.release_force - params.f_min) > FORCE_TOLERANCE:
        problems.append(
            f"release force {result.release_force:g} N for F_min {params.f_min:g} "
            f"(± {FORCE_TOLERANCE:g})"
        )
    if off > state.protocol.robot.reach_tolerance:
        problems.append(f"reached {off * 1000:.1f} mm off the target")
    if problems:
        raise _CheckFailedError("; ".join(problems))
    return (
        f"peak {result.peak_speed:.3f} m/s (V_max {params.v_max:g}), release "
        f"{result.release_force:.2f} N (F_min {params.f_min:g}), {off * 1000:.1f} mm off"
    )


def _malformed(state: _State) -> str:
    conn = _open(state)
    try:
        conn.send_raw(b"this is not json\n")
        reply = conn.read(state.address.connect_timeout, "a line that is not JSON")
        _expect_error(reply, "a line that is not JSON")
        bad = conn.request({"type": "handover", "seed": 1}, state.address.connect_timeout)
        _expect_error(bad, "a handover without params")
        again = _hello_reply(conn, state)
        if again.get("type") != "hello":
            raise _CheckFailedError("after the malformed requests, hello got no hello reply")
    finally:
        conn.close()
    return "error replies, and the connection still answers"


def _expect_error(reply: dict[str, Any], what: str) -> None:
    if reply.get("type") != "error":
        raise _CheckFailedError(f"{what} got a {reply.get('type')!r} reply, not an error")
    if reply.get("error") not in ERROR_CODES:
        raise _CheckFailedError(
            f"{what}: error code {reply.get('error')!r} is not one of the protocol's"
        )
