"""The protocol's messages and the plausibility rules the client and the checker share."""

from __future__ import annotations

import re
from dataclasses import replace

import pytest
from hypothesis import given
from hypothesis import strategies as st

from opto_cli.robot.types import Controls, HandoverResult, Interval, PersonTiming
from opto_cli.robot.wire import (
    ProtocolViolationError,
    RejectedResultError,
    Tolerances,
    check_applied,
    check_ranges,
    check_result,
    decode,
    encode,
    params_to_wire,
    result_from_wire,
    result_to_wire,
    within_ranges,
)
from opto_cli.testing.fakes import FakeRobot

TOL = Tolerances(reach=0.01)
ASKED = Controls(v_max=0.4, x=0.9, y=0.0, z=0.25, f_min=17.0)

params = st.builds(
    Controls,
    v_max=st.floats(0.05, 2.0),
    x=st.floats(0.4, 1.2),
    y=st.floats(-0.5, 0.5),
    z=st.floats(0.0, 0.6),
    f_min=st.floats(1.0, 60.0),
)


def good(asked: Controls = ASKED) -> HandoverResult:
    return FakeRobot().handover(asked, PersonTiming(), 1)


def field_of(result: HandoverResult, asked: Controls = ASKED) -> str:
    with pytest.raises(RejectedResultError) as caught:
        check_result(asked, result, TOL, timeline=True, measured=True)
    return caught.value.field


@given(params)
def test_a_plausible_result_passes_and_survives_the_wire(asked: Controls) -> None:
    result = good(asked)
    check_result(asked, result, TOL, timeline=True, measured=True)
    assert result_from_wire(decode(encode(result_to_wire(result))), 2) == result
    assert check_applied(asked, params_to_wire(asked)) == asked


@given(params, st.floats(1.2, 1e308))
def test_a_speed_above_the_cap_is_rejected_at_every_value(asked: Controls, factor: float) -> None:
    result = replace(good(asked), peak_speed=asked["v_max"] * factor + 0.06)
    assert field_of(result, asked) == "result.peak_speed"


def test_each_impossible_value_names_its_field() -> None:
    base = good()
    person = Interval("person", "reach", 0.0, 32.8)
    robot = [i for i in base.timeline if i.agent == "robot"]
    cases = {
        "result.peak_speed": replace(base, peak_speed=100.0),
        "result.release_force": replace(base, release_force=-5.0),
        "result.reached": replace(base, reached=(1.0, 0.0, 0.25)),
        "result.target": replace(base, target=(1.0, 0.0, 0.25)),
        "result.duration": replace(base, duration=1e308),
        "result.timeline[6]": replace(base, timeline=(*base.timeline[:6], person)),
        "result.timeline[1]": replace(base, timeline=(robot[1], robot[0])),
        "result.timeline": replace(
            base, timeline=tuple(i for i in base.timeline if i.activity != "release")
        ),
    }
    for name, result in cases.items():
        assert field_of(result) == name, name
    zero = replace(base, peak_speed=0.0)
    assert field_of(zero) == "result.peak_speed"
    assert field_of(replace(base, release_force=0.0)) == "result.release_force"
    check_result(ASKED, zero, TOL, timeline=True, measured=False)  # echoed, not measured


def test_a_stopped_arm_may_be_anywhere_but_not_another_target() -> None:
    stop = replace(good(), success=False, failure="estop", reached=(0.1, 0.1, 0.1), timeline=())
    check_result(ASKED, stop, TOL, timeline=True)
    assert field_of(replace(stop, target=(0.0, 0.0, 0.0))) == "result.target"


def test_applied_must_be_what_was_asked() -> None:
    capped = params_to_wire(ASKED) | {"v_max": 0.5}
    with pytest.raises(RejectedResultError, match=r"applied 0\.5, not the 0\.6 asked") as caught:
        check_applied(ASKED.replace(v_max=0.6), capped)
    assert caught.value.field == "applied.v_max"
    with pytest.raises(RejectedResultError, match="missing f_min"):
        check_applied(ASKED, {k: v for k, v in params_to_wire(ASKED).items() if k != "f_min"})


@given(params)
def test_a_float32_echo_is_the_value_asked_and_one_step_more_is_not(asked: Controls) -> None:
    """ROS messages carry float32: the asked value held in one is what was applied; the next
    float32 up is another value, and the message prints it in full."""
    import numpy as np

    as32 = {k: float(np.float32(v)) for k, v in params_to_wire(asked).items()}
    assert check_applied(asked, as32) == Controls(**as32)
    v = np.float32(asked["v_max"])
    other = float(np.nextafter(np.nextafter(v, np.float32(np.inf)), np.float32(np.inf)))
    with pytest.raises(RejectedResultError, match=re.escape(f"applied {other!r}, not the")):
        check_applied(asked, as32 | {"v_max": other})


def _timeline(result: HandoverResult, *extra: Interval) -> HandoverResult:
    return replace(result, timeline=(*result.timeline, *extra))


def test_the_person_grasps_only_once_the_robot_has_reached() -> None:
    base = good()
    reach = next(i for i in base.timeline if i.activity == "reach")
    early = _timeline(base, Interval("person", "grasp_pull", reach.end - 0.1, reach.end + 0.5))
    with pytest.raises(RejectedResultError, match="before the robot's reach ends"):
        check_result(ASKED, early, TOL, timeline=True)
    check_result(  # at the moment the reach ends: fine
        ASKED,
        _timeline(base, Interval("person", "grasp_pull", reach.end, reach.end + 0.5)),
        TOL,
        timeline=True,
    )


def test_the_robot_releases_only_once_the_person_pulls() -> None:
    base = good()
    release = next(i for i in base.timeline if i.activity == "release")
    late = _timeline(base, Interval("person", "grasp_pull", release.start + 0.1, release.end))
    with pytest.raises(RejectedResultError, match=r"releases at .* before the person pulls"):
        check_result(ASKED, late, TOL, timeline=True)


def test_a_success_takes_time_and_so_does_its_reach() -> None:
    base = good()
    instant = replace(
        base,
        duration=0.0,
        timeline=tuple(replace(i, start=0.0, end=0.0) for i in base.timeline),
    )
    assert field_of(instant) == "result.duration"
    frozen = tuple(
        replace(i, end=i.start) if i.activity == "reach" and i.agent == "robot" else i
        for i in base.timeline
    )
    with pytest.raises(RejectedResultError, match=r"reach .* takes no time"):
        check_result(ASKED, replace(base, timeline=frozen), TOL, timeline=True)
    failed = replace(instant, success=False, failure="no_release")  # nothing claimed: kept
    check_result(ASKED, failed, TOL, timeline=True)


def test_outcomes_are_per_version() -> None:
    wire = result_to_wire(replace(good(), success=False, failure="estop"))
    assert result_from_wire(wire, 2).failure == "estop"
    with pytest.raises(ProtocolViolationError, match=r"result\.outcome"):
        result_from_wire(wire, 1)
    fault = wire | {"outcome": "fault"}
    assert result_from_wire(fault, 1).failure == "fault"
    with pytest.raises(ProtocolViolationError, match=r"result\.outcome"):
        result_from_wire(fault, 2)


def test_lines_that_are_not_json_are_refused_not_crashed() -> None:
    for line in (b"[" * 50_000, b'{"id": NaN}', b'{"a": Infinity}', b"\xff", b"[1]"):
        with pytest.raises(ProtocolViolationError):
            decode(line)
    with pytest.raises(ValueError):
        encode({"id": float("nan")})


def test_ranges_name_the_parameter_and_the_part_a_robot_lacks() -> None:
    wanted = {"v_max": (0.1, 1.0), "x": (0.5, 1.1)}
    assert check_ranges({"v_max": [0, 5], "x": [-3, 3]}, wanted) == []
    assert check_ranges({"v_max": [0, 0.5], "x": [0.6, 3]}, wanted) == [
        "v_max: the robot's range [0, 0.5] lacks part of the protocol's [0.1, 1]",
        "x: the robot's range [0.6, 3] lacks part of the protocol's [0.5, 1.1]",
    ]
    assert within_ranges(ASKED, {"v_max": [0, 0.3]}) is not None
    assert within_ranges(ASKED, {"v_max": [0, 5]}) is None


def test_version_3_controls_are_checked_when_listed() -> None:
    from opto_cli.robot.wire import controls_from_wire, controls_to_wire, params_from_wire

    five = {"v_max": (0.01, 5.0), "x": (-3.0, 3.0), "y": (-3.0, 3.0), "z": (-3.0, 3.0)}
    five["f_min"] = (0.0, 1000.0)
    listed = controls_to_wire({**five, "release_delay": (0.0, 2.0)})
    assert controls_from_wire(listed) == {**five, "release_delay": (0.0, 2.0)}
    assert controls_from_wire([*listed, {"name": "grip_width", "unit": "mm", "range": [0, 9]}])
    bad = [
        ("not a list", "expected a list"),
        ([*listed, listed[0]], "listed twice"),
        ([{**listed[0], "unit": "km/h"}, *listed[1:]], "v_max is in m/s"),
        ([{**listed[0], "range": [2, 1]}, *listed[1:]], "2 is above 1"),
        ([{**listed[0], "range": [0]}, *listed[1:]], "expected [low, high]"),
        (listed[1:], "missing v_max"),
    ]
    for value, words in bad:
        with pytest.raises(ProtocolViolationError, match=re.escape(words)):
            controls_from_wire(value)
    seven = {**{n: 1.0 for n in five}, "release_delay": 0.2}
    names = (*five, "release_delay")
    assert params_from_wire(seven, names=names, exact=True)["release_delay"] == 0.2
    with pytest.raises(ProtocolViolationError, match=re.escape("params.hold: not a control")):
        params_from_wire({**seven, "hold": 1.0}, names=names, exact=True)
    assert params_from_wire({**seven, "hold": 1.0})["release_delay"] == 0.3  # v2: the five
