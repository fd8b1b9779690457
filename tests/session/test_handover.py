"""The handover step: its rows, the session clock, and what a failure leaves on record."""

from __future__ import annotations

import pytest

from opto_cli.robot import RejectedReplyError
from opto_cli.robot.types import HandoverRequest, HandoverResult
from opto_cli.rows import Handover
from opto_cli.session import storage
from opto_cli.session.handover import derive_seed
from opto_cli.session.plan import RunHandover
from opto_cli.session.safety import RobotPauseError
from opto_cli.testing.fakes import FakeRobot
from opto_cli.vocab import ACTIVITIES, HANDOVERS
from tests.session.conftest import Opened, open_new


def test_a_handover_is_one_row_its_activities_and_its_time_on_the_clock(opened: Opened) -> None:
    step = opened.step()
    assert isinstance(step, RunHandover)
    opened.handover()(step)
    (row,) = opened.log.records.handovers
    assert (row.handover, row.phase, row.success) == (1, "practice_before", True)
    assert row.sim_start == 0 and row.peak_speed is not None
    (text,) = storage.read_rows(opened.log.writer.path, HANDOVERS)
    assert (text["handover"], text["phase"], text["success"]) == ("1", "practice_before", "true")
    assert text["sim_start"] == "0" and text["peak_speed"] != ""
    assert opened.log.clock.seconds == float(storage.fmt_float(row.duration))
    assert len(storage.read_rows(opened.log.writer.path, ACTIVITIES)) == 7
    assert storage.read_records(opened.log.writer.path, Handover) == [row]
    (_params, seed) = opened.robot.calls[0]
    assert seed == derive_seed(opened.design.seed, step.key.text())


def test_a_robot_that_measures_nothing_leaves_its_cells_empty(opened: Opened) -> None:
    step = opened.step()
    assert isinstance(step, RunHandover)
    opened.handover(measured=False)(step)
    row = opened.log.records.handovers[0]
    assert [row.peak_speed, row.release_force, row.reached_x] == [None, None, None]
    text = storage.read_rows(opened.log.writer.path, HANDOVERS)[0]
    assert [text[k] for k in ("peak_speed", "release_force", "reached_x")] == ["", "", ""]


def test_a_failed_handover_is_logged_and_a_third_in_a_row_pauses(
    protocol: object, data_dir: object
) -> None:
    session = open_new(protocol, data_dir, FakeRobot(lambda params, seed: True))  # type: ignore[arg-type]
    handover = session.handover()
    for n in range(1, 3):
        step = session.step()
        assert isinstance(step, RunHandover)
        handover(step)
        assert session.log.records.events[-1].detail == f"handover {n}: no_release"
    step = session.step()
    assert isinstance(step, RunHandover)
    with pytest.raises(RobotPauseError, match="3 handovers failed in a row"):
        handover(step)
    session.log.writer.close()


class Rejects(FakeRobot):
    def handover_request(self, request: HandoverRequest) -> HandoverResult:
        raise RejectedReplyError("a speed above the cap", "peak_speed")


def test_a_rejected_result_is_a_failure_on_record_and_pauses(
    protocol: object, data_dir: object
) -> None:
    session = open_new(protocol, data_dir, Rejects())  # type: ignore[arg-type]
    step = session.step()
    assert isinstance(step, RunHandover)
    with pytest.raises(RobotPauseError, match="rejected: a speed above the cap"):
        session.handover()(step)
    row = session.log.records.handovers[0]
    assert (row.success, row.failure, row.peak_speed) == (False, "rejected", None)
    text = storage.read_rows(session.log.writer.path, HANDOVERS)[0]
    assert (text["success"], text["failure"], text["peak_speed"]) == ("false", "rejected", "")
    assert session.log.records.events[-1].detail == ("handover 1: rejected (a speed above the cap)")
    session.log.writer.close()
