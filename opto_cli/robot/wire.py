"""The robot protocol's messages (docs/robot-protocol.md): framing, vocabulary, and validation.

Nothing here opens a socket or loads a simulator: the client (`remote.py`), the reference
server (`server.py`) and the conformance check (`conformance.py`) all read and write messages
through this module, so the three agree on what a message is and on what a plausible result is.
A message that is not the protocol raises `ProtocolViolationError`; a result that parses but
cannot be true (a speed above the cap, a reach 100 mm off, a person active after the handover
ended) raises `RejectedResultError`, which names the field.
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any

from opto_cli.robot.controls import CONTROLS, PAPER
from opto_cli.robot.types import Controls, HandoverResult, Interval, Payload, PersonTiming
from opto_cli.vocab import (
    AGENTS,
    PERSON_ACTIVITIES,
    RECOVERABLE_FAILURES,
    ROBOT_ACTIVITIES,
    SAFETY_STOPS,
    STOP_CODES,
    Failure,
)

PARAMETERS = PAPER
"""The controls a version-1 or -2 handover message carries (`params`, `applied`, protocol 2's
`echo`): the paper's five, by name, in this order (`robot.controls.PAPER`); version 3 carries
the controls the server lists in `hello`."""

PROTOCOL_VERSIONS = (1, 2, 3)
"""The versions opto speaks; it offers the newest and falls back to the newest the server
speaks (docs/robot-protocol.md). Version 3's `hello` lists the controls the robot applies."""
PROTOCOL_VERSION = PROTOCOL_VERSIONS[-1]

CAPABILITIES = ("timeline", "measured")
"""What a server may offer: `timeline` (results carry each agent's activity intervals),
`measured` (peak speed, release force and reached position are measured, not echoed), and in
version 2 `progress` (progress messages while a handover runs)."""

OUTCOMES_V1 = ("success", "no_trajectory", "no_release", "drop", "fault")
OUTCOMES_V2 = ("success", *RECOVERABLE_FAILURES, *STOP_CODES, "cancelled", "unknown")
"""Version 2's outcomes: success; a recoverable failure (the pair is shown again); a safety
stop (not safe to go on: the session pauses and the experimenter confirms before resuming);
`cancelled` (the client cancelled it, or the connection dropped); `unknown` (a repeated key
whose result the server does not know: the arm may have moved)."""

KNOWN_OUTCOMES = ("success", *OUTCOMES_V1, *OUTCOMES_V2)

STOP_WORDS: tuple[tuple[str, Failure], ...] = (
    ("protective", "protective_stop"),
    ("collision", "protective_stop"),
    ("safety stop", "protective_stop"),
    ("emergency", "estop"),
    ("e-stop", "estop"),
    ("estop", "estop"),
    ("fault", "controller_fault"),
)
"""Words in a recoverable failure's detail that say it was no such thing (a driver that reports
its protective stop as `no_trajectory`), and the safety stop each names."""


_STOPS: dict[object, Failure] = {code: code for code in SAFETY_STOPS}


def stop_code(outcome: object, detail: object = "") -> Failure | None:
    """The safety stop a handover's stated outcome amounts to, or None when it is recoverable,
    a success, `cancelled` or `unknown` (which pause without one).

    A stop code is itself; a recoverable failure whose detail speaks of a stop or a fault is that
    stop (`STOP_WORDS`); an outcome the client does not know is `controller_fault`: what cannot
    be classified as recoverable is never taken for it."""
    if outcome in _STOPS:
        return _STOPS[outcome]
    if outcome not in KNOWN_OUTCOMES:
        return "controller_fault"
    if outcome in RECOVERABLE_FAILURES and isinstance(detail, str):
        said = detail.lower()
        for word, code in STOP_WORDS:
            if word in said:
                return code
    return None


ERROR_CODES = (
    "bad_json",
    "bad_request",
    "unknown_type",
    "unsupported_version",
    "robot_error",
    "hello_first",
    "busy",
    "key_conflict",
    "too_many_connections",
)

MAX_LINE = 1 << 20  # bytes: a longer line is not a message of this protocol
MAX_KEY = 256  # characters of a handover key
SPEED_TOLERANCE = 0.05  # m/s, or 10% of V_max when more: a peak speed above the cap
FORCE_TOLERANCE = 2.0  # N: release force against F_min
FORCE_LIMIT = 1000.0  # N: no pull on a handed object is larger
TIME_SLACK = 1e-3  # s: an interval may end this much after the handover's duration
ECHO_TOLERANCE = 1e-9  # relative: an echoed parameter is the one asked up to float printing
ECHOED_IN_A_ROW = 3  # successes reporting exactly the V_max and F_min asked: not measured
FLOAT32_EPSILON = 2.0**-23  # relative: one step of a float32 (ROS messages' float32 fields)


class ProtocolViolationError(ValueError):
    """A message that is not what the protocol says (the text says what is wrong)."""


class RejectedResultError(ValueError):
    """A result that parses but cannot be what happened; `field` names the culprit."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field


# -- framing ----------------------------------------------------------------------------------


def encode(message: dict[str, Any]) -> bytes:
    """One message as one line of JSON (no NaN or infinity: they are not JSON)."""
    return json.dumps(message, allow_nan=False, separators=(",", ":")).encode() + b"\n"


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not JSON")


def decode(line: bytes) -> dict[str, Any]:
    """One line as a message object; ProtocolViolationError when it is not a JSON object.

    NaN and Infinity are refused (they are not JSON), and so is nesting too deep for the
    parser: the line is answered, never a crash."""
    try:
        message = json.loads(line.decode("utf-8"), parse_constant=_no_constant)
    except RecursionError:
        raise ProtocolViolationError("not a line of JSON (nested too deep)") from None
    except (UnicodeDecodeError, ValueError) as exc:
        raise ProtocolViolationError(f"not a line of JSON ({exc})") from None
    if not isinstance(message, dict):
        raise ProtocolViolationError("not a JSON object")
    return message


def request_id(message: dict[str, Any]) -> int | None:
    """The request's id when it is an integer (anything else is answered with id null)."""
    rid = message.get("id")
    return rid if isinstance(rid, int) and not isinstance(rid, bool) else None


# -- values -----------------------------------------------------------------------------------


def number(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ProtocolViolationError(f"{what}: expected a finite number, got {value!r}")
    return float(value)


def point(value: Any, what: str) -> tuple[float, float, float]:
    if not isinstance(value, list) or len(value) != 3:
        raise ProtocolViolationError(f"{what}: expected [x, y, z], got {value!r}")
    return (number(value[0], what), number(value[1], what), number(value[2], what))


def params_to_wire(params: Controls, names: Sequence[str] = PARAMETERS) -> dict[str, float]:
    """The controls `names` of a handover (versions 1 and 2: the paper's five)."""
    return {name: params[name] for name in names}


def params_from_wire(
    value: Any,
    what: str = "params",
    names: Sequence[str] = PARAMETERS,
    defaults: Mapping[str, float] | None = None,
    exact: bool = False,
) -> Controls:
    """A handover's controls: every one of `names` present, the rest at `defaults` (else the
    controls' own). `exact` (version 3) refuses a name that is not one of `names`; versions 1
    and 2 ignore what they do not know."""
    if not isinstance(value, dict):
        raise ProtocolViolationError(f"{what}: expected an object, got {value!r}")
    missing = [name for name in names if name not in value]
    if missing:
        raise ProtocolViolationError(f"{what}: missing {', '.join(missing)}")
    if exact:
        extra = [str(name) for name in value if name not in names]
        if extra:
            raise ProtocolViolationError(
                f"{what}.{extra[0][:40]}: not a control this robot applies (it applies "
                f"{', '.join(names)})"
            )
    given = {name: number(value[name], f"{what}.{name}") for name in names}
    return Controls({**(defaults or {}), **given})


def controls_to_wire(ranges: Mapping[str, tuple[float, float]]) -> list[dict[str, Any]]:
    """Version 3's `hello` `controls`: each control the robot applies, its unit and range."""
    return [
        {"name": name, "unit": CONTROLS[name].unit, "range": [low, high]}
        for name, (low, high) in ranges.items()
    ]


def controls_from_wire(value: Any) -> dict[str, tuple[float, float]]:
    """Version 3's `hello` `controls` as name -> (low, high); ProtocolViolationError for a
    list that is not sound: not a list, a control twice, one opto knows in another unit, a
    range that is not [low, high] with low <= high, or one of the paper's five left out
    (every robot applies them)."""
    if not isinstance(value, list) or not value:
        raise ProtocolViolationError(f"controls: expected a list of controls, got {value!r:.60}")
    out: dict[str, tuple[float, float]] = {}
    for n, item in enumerate(value):
        what = f"controls[{n}]"
        if not isinstance(item, dict):
            raise ProtocolViolationError(f"{what}: expected an object, got {item!r:.60}")
        name, unit, span = item.get("name"), item.get("unit"), item.get("range")
        if not isinstance(name, str) or not name:
            raise ProtocolViolationError(f"{what}.name: expected a name, got {name!r:.60}")
        if name in out:
            raise ProtocolViolationError(f"{what}.name: {name!r} is listed twice")
        if not isinstance(unit, str):
            raise ProtocolViolationError(f"{what}.unit: expected text, got {unit!r:.60}")
        known = CONTROLS.get(name)
        if known is not None and unit != known.unit:
            raise ProtocolViolationError(
                f"{what}.unit: {name} is in {known.unit}, not {unit[:20]!r}"
            )
        if not isinstance(span, list) or len(span) != 2:
            raise ProtocolViolationError(f"{what}.range: expected [low, high], got {span!r:.60}")
        low, high = number(span[0], f"{what}.range"), number(span[1], f"{what}.range")
        if low > high:
            raise ProtocolViolationError(f"{what}.range: {low:g} is above {high:g}")
        out[name] = (low, high)
    missing = [name for name in PARAMETERS if name not in out]
    if missing:
        raise ProtocolViolationError(
            f"controls: missing {', '.join(missing)} (every robot applies the paper's five)"
        )
    return out


def person_to_wire(person: PersonTiming) -> dict[str, float]:
    return {k: float(v) for k, v in asdict(person).items()}


def person_from_wire(value: Any) -> PersonTiming:
    """The person's timing; a key left out takes its default (a real robot may ignore it)."""
    if value is None:
        return PersonTiming()
    if not isinstance(value, dict):
        raise ProtocolViolationError(f"person: expected an object, got {value!r}")
    known = {f.name for f in fields(PersonTiming)}
    return PersonTiming(**{k: number(v, f"person.{k}") for k, v in value.items() if k in known})


def payload_to_wire(payload: Payload) -> dict[str, Any]:
    """A robot protocol 3 handover's `object`: what is in the gripper (a protocol's object)."""
    return {"name": payload.name, "mass": payload.mass, "size": list(payload.size)}


def payload_from_wire(value: Any) -> Payload | None:
    """A handover's `object` (None when the request names none: the robot's own)."""
    if value is None:
        return None
    if not isinstance(value, dict):
        raise ProtocolViolationError(f"object: expected an object, got {value!r:.60}")
    name = value.get("name")
    if not isinstance(name, str) or not name or len(name) > MAX_KEY:
        raise ProtocolViolationError(f"object.name: expected the object's name, got {name!r:.60}")
    mass = number(value.get("mass"), "object.mass")
    size = point(value.get("size"), "object.size")
    if mass <= 0 or min(size) <= 0:
        raise ProtocolViolationError(
            f"object: expected a mass and a size above 0, got {mass} kg and {list(size)} m"
        )
    return Payload(name, mass, size)


def handover_key(value: Any) -> str:
    """A version-2 handover key: a non-empty string of at most MAX_KEY characters."""
    if not isinstance(value, str) or not value or len(value) > MAX_KEY:
        raise ProtocolViolationError(
            f"key: expected the handover's key (text of 1 to {MAX_KEY} characters), got "
            f"{value!r:.60}"
        )
    return value


def result_to_wire(result: HandoverResult) -> dict[str, Any]:
    wire: dict[str, Any] = {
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
    if result.detail:
        wire["detail"] = result.detail
    return wire


def result_from_wire(value: Any, version: int = 1) -> HandoverResult:
    """A handover result as the server sent it; ProtocolViolationError naming what is wrong.

    This is the shape only; `check_result` says whether it can be true."""
    if not isinstance(value, dict):
        raise ProtocolViolationError(f"result: expected an object, got {value!r}")
    outcomes = OUTCOMES_V2 if version >= 2 else OUTCOMES_V1
    outcome = value.get("outcome")
    if outcome not in outcomes:
        raise ProtocolViolationError(
            f"result.outcome: expected one of {', '.join(outcomes)}, got {outcome!r}"
        )
    for key in ("target", "reached", "peak_speed", "release_force", "duration"):
        if key not in value:
            raise ProtocolViolationError(f"result: missing {key}")
    duration = number(value["duration"], "result.duration")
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
        start = number(item.get("start"), f"{what}.start")
        end = number(item.get("end"), f"{what}.end")
        timeline.append(Interval(agent, activity, start, end))
    detail = value.get("detail", "")
    return HandoverResult(
        success=outcome == "success",
        failure=None if outcome == "success" else outcome,
        target=point(value["target"], "result.target"),
        reached=point(value["reached"], "result.reached"),
        peak_speed=number(value["peak_speed"], "result.peak_speed"),
        release_force=number(value["release_force"], "result.release_force"),
        duration=duration,
        timeline=tuple(timeline),
        detail=detail[:500] if isinstance(detail, str) else "",
    )


# -- plausibility -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Tolerances:
    """How far a result may be from what was asked and still be what happened."""

    reach: float = 0.01  # m: the protocol's [robot] reach_tolerance
    duration: float = 3600.0  # s: no handover lasts an hour (a simulated robot's clock is its
    # own: a 12 s handover may come back in 0.3 s, so the client's deadline is no bound on it)
    speed: float = SPEED_TOLERANCE
    force: float = FORCE_TOLERANCE


def speed_tolerance(v_max: float, tol: Tolerances) -> float:
    return max(tol.speed, 0.1 * v_max)


def check_result(
    asked: Controls,
    result: HandoverResult,
    tol: Tolerances,
    *,
    timeline: bool,
    measured: bool = True,
) -> None:
    """RejectedResultError naming the first field of `result` that cannot be true of a
    handover asked `asked`; the same rules for the client, the checker and every version.

    A safety stop, a cancelled or unknown handover is checked for shape only: a stopped arm
    may be anywhere, and it is a failure either way."""
    where = (asked["x"], asked["y"], asked["z"])
    if any(abs(a - b) > 1e-9 for a, b in zip(result.target, where, strict=True)):
        raise RejectedResultError(
            "result.target", f"{list(result.target)} is not the target asked, {list(where)}"
        )
    if not 0 <= result.duration <= tol.duration:
        raise RejectedResultError(
            "result.duration", f"{result.duration:g} s is not between 0 and {tol.duration:g} s"
        )
    stopped = result.failure in (*SAFETY_STOPS, "cancelled", "unknown")
    if stopped:
        return
    cap = asked["v_max"] + speed_tolerance(asked["v_max"], tol)
    if not 0 <= result.peak_speed <= cap:
        raise RejectedResultError(
            "result.peak_speed",
            f"{result.peak_speed:g} m/s for V_max {asked['v_max']:g} (at most {cap:g})",
        )
    if not 0 <= result.release_force <= FORCE_LIMIT:
        raise RejectedResultError(
            "result.release_force", f"{result.release_force:g} N is not between 0 and 1000 N"
        )
    if result.failure != "no_trajectory":
        off = math.dist(result.reached, where)
        if off > tol.reach:
            raise RejectedResultError(
                "result.reached",
                f"{off * 1000:.1f} mm off the target (tolerance {tol.reach * 1000:g} mm) and "
                "not reported no_trajectory",
            )
    if result.success and measured:
        if result.peak_speed <= 0:
            raise RejectedResultError("result.peak_speed", "0 m/s in a successful handover")
        if abs(result.release_force - asked["f_min"]) > tol.force:
            raise RejectedResultError(
                "result.release_force",
                f"{result.release_force:g} N released for F_min {asked['f_min']:g} "
                f"(± {tol.force:g} N)",
            )
    check_timeline(result, timeline=timeline)


def check_timeline(result: HandoverResult, *, timeline: bool) -> None:
    """Activities known, inside the handover, each agent's in the protocol's order, and with
    `timeline` a successful handover's robot reaching and releasing."""
    known = {"robot": ROBOT_ACTIVITIES, "person": PERSON_ACTIVITIES}
    last: dict[str, tuple[int, float]] = {}
    for n, i in enumerate(result.timeline):
        what = f"result.timeline[{n}]"
        if i.activity not in known[i.agent]:
            raise RejectedResultError(
                f"{what}.activity",
                f"{i.activity!r} of the {i.agent} is not one of {', '.join(known[i.agent])}",
            )
        if i.end < i.start:
            raise RejectedResultError(what, f"ends ({i.end:g}) before it starts ({i.start:g})")
        if i.start < 0 or i.end > result.duration + TIME_SLACK:
            raise RejectedResultError(
                what,
                f"{i.agent} {i.activity} [{i.start:g}, {i.end:g}] lies outside the handover "
                f"(0 to {result.duration:g} s)",
            )
        rank = known[i.agent].index(i.activity)
        before = last.get(i.agent)
        if before is not None and (rank < before[0] or i.start < before[1] - TIME_SLACK):
            raise RejectedResultError(
                what,
                f"{i.agent} {i.activity} at {i.start:g} s comes out of order (after "
                f"{known[i.agent][before[0]]})",
            )
        last[i.agent] = (rank, i.start)
    check_causality(result)
    if timeline and result.timeline:
        robot = {i.activity for i in result.timeline if i.agent == "robot"}
        if not robot:
            raise RejectedResultError(
                "result.timeline", "the server offers timelines, but this one has no robot activity"
            )
        if result.success and not {"reach", "release"} <= robot:
            raise RejectedResultError(
                "result.timeline", "a successful handover without the robot's reach and release"
            )
    elif timeline and result.success:
        raise RejectedResultError(
            "result.timeline", "the server offers timelines, but this successful one is empty"
        )


def check_causality(result: HandoverResult) -> None:
    """What one agent does that needs the other: the person grasps the object only once the
    robot has reached (its reach ended), and the robot releases only once the person pulls
    (their grasp_pull began); a successful handover takes time, and so does its reach."""
    first: dict[tuple[str, str], Interval] = {}
    for i in result.timeline:
        first.setdefault((i.agent, i.activity), i)
    reach, release = first.get(("robot", "reach")), first.get(("robot", "release"))
    grasp = first.get(("person", "grasp_pull"))
    if reach is not None and grasp is not None and grasp.start < reach.end - TIME_SLACK:
        raise RejectedResultError(
            "result.timeline",
            f"the person grasps at {grasp.start:g} s, before the robot's reach ends at "
            f"{reach.end:g} s: the object is not there yet",
        )
    if release is not None and grasp is not None and release.start < grasp.start - TIME_SLACK:
        raise RejectedResultError(
            "result.timeline",
            f"the robot releases at {release.start:g} s, before the person pulls at "
            f"{grasp.start:g} s",
        )
    if not result.success:
        return
    if result.duration <= 0:
        raise RejectedResultError(
            "result.duration", f"{result.duration:g} s for a successful handover: one takes time"
        )
    if reach is not None and reach.end - reach.start <= 0:
        raise RejectedResultError(
            "result.timeline",
            f"the robot's reach [{reach.start:g}, {reach.end:g}] takes no time in a successful "
            "handover",
        )


def check_applied(asked: Controls, applied: Any, names: Sequence[str] = PARAMETERS) -> Controls:
    """A version-2 or -3 result's `applied` controls (`names`), which must be the ones asked."""
    try:
        echoed = params_from_wire(applied, "applied", names)
    except ProtocolViolationError as exc:
        raise RejectedResultError("applied", str(exc).removeprefix("applied: ")) from None
    for name in names:
        a, b = asked[name], echoed[name]
        if not echoes(a, b):
            raise RejectedResultError(
                f"applied.{name}", f"the robot applied {b!r}, not the {a!r} asked"
            )
    return echoed


def echoes(asked: float, echoed: float) -> bool:
    """`echoed` is `asked` up to float printing, or `asked` held in a float32 (a ROS message's
    float32 field gives 0.4 back as 0.4000000059604645)."""
    if abs(asked - echoed) <= ECHO_TOLERANCE * max(1.0, abs(asked)):
        return True
    as32 = struct.unpack("<f", struct.pack("<f", asked))[0] if abs(asked) < 3e38 else asked
    return abs(as32 - echoed) <= FLOAT32_EPSILON * abs(as32) / 2


def check_ranges(ranges: Any, wanted: dict[str, tuple[float, float]]) -> list[str]:
    """What a workspace's `ranges` lack of the protocol's: one sentence per parameter."""
    problems = []
    if not isinstance(ranges, dict):
        return [f"no ranges to compare with the protocol's {', '.join(wanted)}"]
    for name, (low, high) in wanted.items():
        span = ranges.get(name)
        if span is None:
            continue  # a parameter the robot states no bound for: its statement covers it
        if (
            not isinstance(span, list)
            or len(span) != 2
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in span)
        ):
            problems.append(f"{name}: range {span!r} is not [low, high]")
            continue
        if span[0] > low or span[1] < high:
            problems.append(
                f"{name}: the robot's range [{span[0]:g}, {span[1]:g}] lacks part of the "
                f"protocol's [{low:g}, {high:g}]"
            )
    return problems


def within_ranges(params: Controls, ranges: Any, names: Sequence[str] = PARAMETERS) -> str | None:
    """Why `params` lie outside a workspace's `ranges` (None when inside, or no ranges)."""
    if not isinstance(ranges, dict):
        return None
    for name in names:
        span = ranges.get(name)
        if isinstance(span, list | tuple) and len(span) == 2:
            value = params[name]
            low, high = span
            if not (low <= value <= high) or (name == "v_max" and value <= 0):
                return f"params.{name}: {value:g} is outside the robot's range [{low:g}, {high:g}]"
    return None
