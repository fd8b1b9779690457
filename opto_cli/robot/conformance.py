"""`opto robot check`: does a robot server speak the robot protocol as a session needs it?

Each check is named, and says what it saw. The checker asks what a session asks, the way a
session asks it: `hello` first on every connection, each handover through the client
(`remote.RemoteRobot`), so every result meets the same rules a session applies
(`wire.check_result`: speed, force and position plausible for what was asked, the timeline in
order and inside the handover; in protocol 2 the key and the applied parameters echoed; in
protocol 3 every listed control applied). The handovers use the protocol's ranges: the eight
corners of the x, y, z grid, each parameter's minimum and maximum (the others at their practice
values), the practice handover, a dozen in a row on one connection and more after a reconnect;
protocol 2 adds a repeated key and a cancel. Protocol 3's list of controls must be sound (each
once, opto's in their units, a range [low, high], the paper's five among them) and hold every
control the protocol sets, over the protocol's range.

The checks in `MOVING` command real motions: `opto robot check` asks before it runs them
(`--yes` in a script).
"""

from __future__ import annotations

import itertools
import math
import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from opto_cli.protocol import Protocol
from opto_cli.robot import RejectedReplyError, RobotConnectionError
from opto_cli.robot.controls import CONTROLS, PAPER
from opto_cli.robot.remote import (
    ERROR_CODES,
    PROTOCOL_VERSION,
    PROTOCOL_VERSIONS,
    Address,
    Connection,
    DeadlineError,
    RemoteRobot,
    error_text,
)
from opto_cli.robot.types import Controls, HandoverRequest, HandoverResult, PersonTiming
from opto_cli.robot.wire import (
    ECHOED_IN_A_ROW,
    FORCE_TOLERANCE,
    PARAMETERS,
    TIME_SLACK,
    ProtocolViolationError,
    RejectedResultError,
    Tolerances,
    check_ranges,
    check_result,
    controls_from_wire,
    params_to_wire,
    person_to_wire,
    result_from_wire,
    speed_tolerance,
)

STATES_2 = ("stopping", "not_running")  # a version-2 cancel reply's states (3 adds finishing)
SEQUENCE = 12  # handovers in a row on one connection (then two more after a reconnect)
CHECK_NAMES = (
    "connect",
    "version",
    "hello",
    "workspace",
    "strict",
    "corners",
    "grid",
    "measured",
    "sequence",
    "repeat",
    "cancel",
    "results",
    "deadline",
    "malformed",
)
RELEASE_TOLERANCE = 0.05  # s: the robot's release interval against the release_delay asked
ROBOT_RELEASE = ("robot", "release")
MOVING = ("corners", "grid", "measured", "sequence", "repeat", "cancel")
"""The checks that command motions (`repeat` only when the server breaks the rule it checks)."""


def moving_handovers() -> int:
    """How many handovers the moving checks ask for, at most."""
    return 8 + 2 * len(CONTROLS) + 1 + 1 + SEQUENCE + 2 + 1 + 1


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
    token: str = field(default_factory=lambda: secrets.token_hex(4))
    version: int = 1
    capabilities: tuple[str, ...] = ()
    controls: tuple[str, ...] = PAPER  # what a handover message carries (protocol 3: listed)
    handovers: int = 0  # answered with a result the client accepted
    successes: int = 0
    echoed: int = 0  # successes whose peak speed and release force are the V_max and F_min asked
    rejected: list[str] = field(default_factory=list)  # what the client refused, and why
    late: list[str] = field(default_factory=list)  # no whole reply within the deadline
    slowest: float = 0.0
    measured_key: str = ""
    measured_request: HandoverRequest | None = None
    measured_result: HandoverResult | None = None

    @property
    def tolerances(self) -> Tolerances:
        return Tolerances(reach=self.protocol.robot.reach_tolerance)


def run_checks(address: Address, protocol: Protocol) -> list[Check]:
    """Every check, in order; a check that cannot run says why and fails."""
    state = _State(address, protocol, protocol.person)
    checks: list[Check] = []
    steps: list[tuple[str, Callable[[_State], str]]] = [
        ("connect", _connect),
        ("version", _version),
        ("hello", _hello),
        ("workspace", _workspace),
        ("strict", _strict),
        ("corners", _corners),
        ("grid", _grid),
        ("measured", _measured),
        ("sequence", _sequence),
        ("repeat", _repeat),
        ("cancel", _cancel),
        ("results", _results),
        ("deadline", _deadline),
        ("malformed", _malformed),
    ]
    assert tuple(name for name, _ in steps) == CHECK_NAMES
    for name, step in steps:
        try:
            checks.append(Check(name, True, step(state)))
        except (
            _CheckFailedError,
            RobotConnectionError,
            ProtocolViolationError,
            RejectedResultError,
        ) as exc:
            message = exc.message if isinstance(exc, RobotConnectionError) else str(exc)
            checks.append(Check(name, False, message))
        if name == "connect" and not checks[-1].passed:
            checks += [Check(n, False, "not run: no connection") for n, _ in steps[1:]]
            break
    return checks


class _CheckFailedError(Exception):
    pass


# -- talking to the server ----------------------------------------------------------------------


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


def _robot(state: _State) -> RemoteRobot:
    """A fresh connection through the client: hello, and the client's rules on every reply."""
    return RemoteRobot(state.address, state.protocol.robot.reach_tolerance)


def _run(state: _State, robot: RemoteRobot, params: Controls, what: str, n: int) -> HandoverResult:
    """One handover through the client; the check fails naming what the client refused."""
    request = HandoverRequest(
        params, state.person, 1000 + state.handovers, f"opto-check/{state.token}/{what}/{n}"
    )
    started = time.monotonic()
    try:
        result = robot.handover_request(request)
    except RejectedReplyError as exc:
        state.rejected.append(f"{what} {_describe(params)}: {exc.message}")
        raise _CheckFailedError(f"{_describe(params)}: {exc.message}") from None
    except DeadlineError as exc:
        state.late.append(f"{what} {_describe(params)}")
        raise _CheckFailedError(f"{_describe(params)}: {exc.message}") from None
    state.slowest = max(state.slowest, time.monotonic() - started)
    state.handovers += 1
    if result.success:
        state.successes += 1
        state.echoed += (result.peak_speed, result.release_force) == (
            params["v_max"],
            params["f_min"],
        )
    if result.failure in ("estop", "protective_stop", "controller_fault", "fault"):
        detail = f" ({result.detail})" if result.detail else ""
        raise _CheckFailedError(
            f"{_describe(params)}: the robot reports a safety stop, {result.failure}{detail}: "
            "clear it and check again"
        )
    if result.failure in ("cancelled", "unknown"):
        raise _CheckFailedError(f"{_describe(params)}: the handover ended {result.failure}")
    if what == "measured":
        state.measured_key = request.key
        state.measured_request = request
        state.measured_result = result
    return result


def _describe(params: Controls) -> str:
    return "(" + ", ".join(f"{name} {params[name]:g}" for name in PARAMETERS) + ")"


def _practice(state: _State) -> Controls:
    return state.protocol.practice_params()


def _span(state: _State, control: str) -> tuple[float, float]:
    """The protocol's range of a control (its practice value's alone when no parameter sets it)."""
    p = state.protocol.parameter_of(control)
    if p is None:
        value = _practice(state)[control]
        return value, value
    return float(p.minimum), float(p.maximum)


# -- the checks ---------------------------------------------------------------------------------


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
        raise _CheckFailedError(f"hello refused: {error_text(reply)}")
    if reply.get("type") != "hello":
        raise _CheckFailedError(f"the reply to hello has type {reply.get('type')!r}, not hello")
    if reply.get("protocol") not in PROTOCOL_VERSIONS:
        raise _CheckFailedError(
            f"the server speaks protocol {reply.get('protocol')!r}, not "
            f"{' or '.join(map(str, PROTOCOL_VERSIONS))}"
        )
    state.version = int(reply["protocol"])
    return f"protocol {state.version}"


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
    said = f"{robot}; capabilities: {', '.join(caps) or 'none'}"
    if state.version >= 2:
        for name in ("firmware", "adapter"):
            if not isinstance(reply.get(name, ""), str):
                raise _CheckFailedError(f"{name}: expected text, got {reply.get(name)!r}")
        if state.version >= 3:
            said += "; " + _controls(state, reply.get("controls"))
    beyond = [
        f"{p.control} (parameter {n})" if n != p.control else n
        for n, p in state.protocol.parameters.items()
        if p.control not in state.controls
    ]
    if state.version < 3 and beyond:
        raise _CheckFailedError(
            f"protocol {state.version} carries the paper's five controls only, not "
            f"{', '.join(beyond)}, which the protocol sets (protocol 3 lists more)"
        )
    if state.version >= 2:
        echo = reply.get("echo")
        if not isinstance(echo, list) or set(echo) != set(state.controls):
            raise _CheckFailedError(
                f"echo: protocol {state.version} echoes every control a handover carries "
                f"({', '.join(state.controls)}), got {echo!r}"
            )
        said += f"; firmware {reply.get('firmware') or '?'}, adapter {reply.get('adapter') or '?'}"
    return said


def _controls(state: _State, listed: Any) -> str:
    """Protocol 3's `controls`: sound, and covering every control the protocol sets over its
    range; `state.controls` becomes those a handover carries (the listed ones opto knows)."""
    try:
        spans = controls_from_wire(listed)
    except ProtocolViolationError as exc:
        raise _CheckFailedError(str(exc)) from None
    state.controls = tuple(name for name in CONTROLS if name in spans)
    lacking = [
        f"{p.control} (parameter {n})" if n != p.control else n
        for n, p in state.protocol.parameters.items()
        if p.control not in spans
    ]
    if lacking:
        raise _CheckFailedError(
            f"controls: the robot lists no {', '.join(lacking)}, which the protocol sets"
        )
    wanted = {p.control: _span(state, p.control) for p in state.protocol.parameters.values()}
    narrow = check_ranges({n: list(span) for n, span in spans.items()}, wanted)
    if narrow:
        raise _CheckFailedError("controls narrower than the protocol: " + "; ".join(narrow))
    unknown = [name for name in spans if name not in CONTROLS]
    return f"controls {', '.join(spans)}" + (
        f" ({', '.join(unknown)} unknown to opto: run at the robot's defaults)" if unknown else ""
    )


def _workspace(state: _State) -> str:
    conn = _open(state)
    try:
        _hello_reply(conn, state)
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
        wanted = {p.control: _span(state, p.control) for p in state.protocol.parameters.values()}
        lacking = check_ranges(ranges, wanted)
        if lacking:
            raise _CheckFailedError("narrower than the protocol: " + "; ".join(lacking))
    if statement is not None and not isinstance(statement, str):
        raise _CheckFailedError(f"statement: expected text, got {statement!r}")
    parts = [
        f"ranges for {', '.join(ranges)} cover the protocol's" if ranges else "",
        "a statement" if statement else "",
    ]
    return " and ".join(p for p in parts if p)


def _strict(state: _State) -> str:
    """A request before hello gets a reply (a lenient server) or `hello_first` (a strict one)."""
    conn = _open(state)
    try:
        reply = conn.request({"type": "workspace"}, state.address.connect_timeout)
    finally:
        conn.close()
    if reply.get("type") == "workspace":
        return "answered before hello (lenient); the checker says hello first everywhere"
    if reply.get("type") == "error" and reply.get("error") == "hello_first":
        return "refused before hello (strict: hello_first); the checker says hello first"
    if state.version == 1 and reply.get("type") == "error" and reply.get("error") == "bad_request":
        return (
            "refused before hello (bad_request, protocol 1's only error code); the checker "
            "says hello first"
        )
    raise _CheckFailedError(
        f"a request before hello got {reply.get('type')!r} "
        f"{error_text(reply) if reply.get('type') == 'error' else ''}: expected an answer or "
        "the error hello_first"
    )


def _corners(state: _State) -> str:
    base = _practice(state)
    tol = state.protocol.robot.reach_tolerance
    reached = unreachable = 0
    robot = _robot(state)
    try:
        spans = [_span(state, n) for n in ("x", "y", "z")]
        for n, (x, y, z) in enumerate(itertools.product(*spans), start=1):
            params = base.replace(x=x, y=y, z=z)
            result = _run(state, robot, params, "corners", n)
            if result.failure == "no_trajectory":
                unreachable += 1
            elif math.dist(result.reached, (x, y, z)) <= tol:
                reached += 1
    finally:
        robot.close()
    return f"{reached} of 8 reached, {unreachable} reported unreachable"


def _close_to_asked(state: _State, params: Controls, result: HandoverResult) -> list[str]:
    """With `measured`, a success's peak speed and release force against what was asked."""
    if not result.success or "measured" not in state.capabilities:
        return []
    problems = []
    if "timeline" in state.capabilities and "release_delay" in state.controls:
        held = [i.end - i.start for i in result.timeline if (i.agent, i.activity) == ROBOT_RELEASE]
        if held and abs(held[0] - params["release_delay"]) > RELEASE_TOLERANCE:
            problems.append(
                f"the release took {held[0]:g} s for release_delay "
                f"{params['release_delay']:g} s (± {RELEASE_TOLERANCE:g})"
            )
    speed_tol = speed_tolerance(params["v_max"], state.tolerances)
    if abs(result.peak_speed - params["v_max"]) > speed_tol:
        problems.append(
            f"peak speed {result.peak_speed:g} m/s for V_max {params['v_max']:g} (± {speed_tol:g})"
        )
    if abs(result.release_force - params["f_min"]) > FORCE_TOLERANCE:
        problems.append(
            f"release force {result.release_force:g} N for F_min {params['f_min']:g} "
            f"(± {FORCE_TOLERANCE:g})"
        )
    return problems


def _grid(state: _State) -> str:
    base = _practice(state)
    done = []
    reaches: dict[float, float] = {}  # V_max -> the reach's time, at the practice position
    robot = _robot(state)
    try:
        n = 0
        for name in CONTROLS:
            if state.protocol.parameter_of(name) is None or name not in state.controls:
                continue
            for value in _span(state, name):
                n += 1
                params = base.replace(**{name: value})
                result = _run(state, robot, params, "grid", n)
                problems = _close_to_asked(state, params, result)
                if problems:
                    raise _CheckFailedError(f"{name} = {value:g}: " + "; ".join(problems))
                done.append(f"{name} {value:g}: {result.failure or 'ok'}")
                if name not in ("x", "y", "z"):
                    reaches.update(_reach_time(params, result))
        low, high = _span(state, "v_max")
        if "timeline" in state.capabilities and base["v_max"] < high and low in reaches:
            middle = (base["v_max"] + high) / 2  # a cap between the practice speed and the top
            params = base.replace(v_max=middle)
            reaches.update(_reach_time(params, _run(state, robot, params, "grid", n + 1)))
            _shrinking(reaches)
    finally:
        robot.close()
    return f"{len(done)} handovers at each parameter's minimum and maximum: " + ", ".join(done)


def _reach_time(params: Controls, result: HandoverResult) -> dict[float, float]:
    """{V_max: how long the robot's reach took}, for a success that says."""
    reach = [i for i in result.timeline if (i.agent, i.activity) == ("robot", "reach")]
    return {params["v_max"]: reach[0].end - reach[0].start} if result.success and reach else {}


def _shrinking(reaches: dict[float, float]) -> None:
    """The same reach takes less time at each higher V_max: an arm that caps the speed (and
    says it applied the speed asked) takes as long at every speed above the cap."""
    speeds = sorted(reaches)
    for slow, fast in itertools.pairwise(speeds):
        if reaches[fast] >= reaches[slow] - TIME_SLACK:
            raise _CheckFailedError(
                f"the reach took {reaches[fast]:.3f} s at V_max {fast:g} and {reaches[slow]:.3f} s "
                f"at {slow:g}: it does not get shorter as the speed asked grows (a cap?)"
            )


def _measured(state: _State) -> str:
    params = _practice(state)
    robot = _robot(state)
    try:
        result = _run(state, robot, params, "measured", 1)
    finally:
        robot.close()
    if not result.success:
        raise _CheckFailedError(f"the handover at the practice values failed: {result.failure}")
    problems = _close_to_asked(state, params, result)
    if problems:
        raise _CheckFailedError("; ".join(problems))
    if "measured" in state.capabilities and state.echoed == state.successes >= ECHOED_IN_A_ROW:
        raise _CheckFailedError(
            f"in every one of {state.successes} successful handovers the peak speed and release "
            "force are exactly the V_max and F_min asked: echoed, not measured (a robot that "
            "does not measure them leaves out the `measured` capability)"
        )
    off = math.dist(result.reached, (params["x"], params["y"], params["z"]))
    if "measured" not in state.capabilities:
        return "not measured (no `measured` capability): the values are echoed, not checked"
    return (
        f"peak {result.peak_speed:.3f} m/s (V_max {params['v_max']:g}), release "
        f"{result.release_force:.2f} N (F_min {params['f_min']:g}), {off * 1000:.1f} mm off"
    )


def _sequence(state: _State) -> str:
    params = _practice(state)
    robot = _robot(state)
    try:
        for n in range(1, SEQUENCE + 1):
            try:
                _run(state, robot, params, "sequence", n)
            except RobotConnectionError as exc:
                raise _CheckFailedError(
                    f"handover {n} of {SEQUENCE} in a row on one connection: {exc.message}"
                ) from None
    finally:
        robot.close()
    robot = _robot(state)  # a session's resume: a new connection
    try:
        for n in range(SEQUENCE + 1, SEQUENCE + 3):
            try:
                _run(state, robot, params, "sequence", n)
            except RobotConnectionError as exc:
                raise _CheckFailedError(f"after a reconnect: {exc.message}") from None
    finally:
        robot.close()
    return f"{SEQUENCE} handovers in a row on one connection, 2 more after a reconnect"


def _repeat(state: _State) -> str:
    if state.version < 2:
        return "not part of protocol 1 (a lost reply's handover runs again on --resume)"
    request, first = state.measured_request, state.measured_result
    if request is None or first is None:
        raise _CheckFailedError("not run: the measured check got no result to repeat")
    conn = _open(state)
    try:
        _hello_reply(conn, state)
        reply = conn.request(_handover_message(state, request), state.address.handover_timeout)
    finally:
        conn.close()
    if reply.get("type") != "result":
        raise _CheckFailedError(
            f"the key sent again got {reply.get('type')!r} "
            f"{error_text(reply) if reply.get('type') == 'error' else ''}"
        )
    if reply.get("repeated") is not True:
        raise _CheckFailedError(
            "the key sent again was run again (repeated is not true): a lost reply would move "
            "the arm twice"
        )
    again = result_from_wire(reply.get("result"), 2)
    if again != first:
        raise _CheckFailedError("the repeated key's result differs from the first")
    return "a key sent again is answered from the record (repeated), not run"


def _handover_message(state: _State, request: HandoverRequest) -> dict[str, Any]:
    return {
        "type": "handover",
        "key": request.key,
        "params": params_to_wire(request.params, state.controls),
        "person": person_to_wire(request.person),
        "seed": request.seed,
    }


def _cancel(state: _State) -> str:
    if state.version < 2:
        return "not part of protocol 1"
    params = _practice(state)
    request = HandoverRequest(params, state.person, 4242, f"opto-check/{state.token}/cancel/1")
    conn = _open(state)
    try:
        _hello_reply(conn, state)
        rid = conn.send(_handover_message(state, request))
        cid = conn.send({"type": "cancel", "key": request.key})
        deadline = time.monotonic() + state.address.handover_timeout
        replies: dict[int, dict[str, Any]] = {}
        while len(replies) < 2:
            message = conn.read(state.address.handover_timeout, "the cancel check", deadline)
            if message.get("type") == "progress":
                continue
            if message.get("id") not in (rid, cid):
                raise _CheckFailedError(
                    f"a reply with id {message.get('id')!r}, not {rid} or {cid}"
                )
            replies[message["id"]] = message
        answer = replies[cid]
        states = ("stopping", "finishing", "not_running") if state.version >= 3 else STATES_2
        if answer.get("type") != "cancel" or answer.get("state") not in states:
            raise _CheckFailedError(
                f"cancel got {answer.get('type')!r} (state {answer.get('state')!r}): expected a "
                f"cancel reply, {' or '.join(states)}"
            )
        result_reply = replies[rid]
        if result_reply.get("type") != "result" or result_reply.get("key") != request.key:
            raise _CheckFailedError(
                f"the cancelled handover got {result_reply.get('type')!r}, not its result"
            )
        result = result_from_wire(result_reply.get("result"), 2)
        if answer["state"] == "stopping" and state.version >= 3 and result.failure != "cancelled":
            raise _CheckFailedError(
                f"cancel answered stopping, yet the handover ended {result.failure or 'success'}: "
                "the arm went on (a server whose arm cannot stop mid-handover answers finishing)"
            )
        if result.failure != "cancelled":
            check_result(
                params,
                result,
                state.tolerances,
                timeline="timeline" in state.capabilities,
                measured="measured" in state.capabilities,
            )
        again = _hello_reply(conn, state)
        if again.get("type") != "hello":
            raise _CheckFailedError("after the cancel, hello got no hello reply")
    finally:
        conn.close()
    ended = (
        "cancelled"
        if result.failure == "cancelled"
        else f"finished first ({result.failure or 'success'})"
    )
    return f"cancel answered {answer['state']}; the handover ended {ended}; the server answers on"


def _results(state: _State) -> str:
    if state.rejected:
        raise _CheckFailedError(
            f"{len(state.rejected)} result(s) a session would refuse: "
            + "; ".join(state.rejected[:3])
        )
    if not state.handovers:
        raise _CheckFailedError("no results to check (the handover checks got none)")
    echoed = " with their keys and applied parameters" if state.version >= 2 else ""
    timeline = " and timelines" if "timeline" in state.capabilities else ""
    return f"{state.handovers} results meet the client's rules{echoed}{timeline}"


def _deadline(state: _State) -> str:
    if state.late:
        raise _CheckFailedError(
            f"no whole reply within {state.address.handover_timeout:g} s for "
            + ", ".join(state.late[:3])
        )
    return (
        f"every reply whole within {state.address.handover_timeout:g} s (the slowest "
        f"{state.slowest:.2f} s)"
    )


def _malformed(state: _State) -> str:
    conn = _open(state)
    try:
        _hello_reply(conn, state)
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
