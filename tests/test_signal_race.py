"""A pause that claims to be saved is saved (issue 21, class 4).

Repeated SIGTERM, SIGINT and SIGHUP at random gaps while `opto run` stops: whatever the screen
says must be what the files say. "Everything is saved" only with `session.json` paused and a
`pause` row last in events.csv; never a Traceback. The race runs the real console script (the
keyboard on a pipe, the manual robot from a log: no pybullet), 12 schedules from a fixed seed,
each bounded in time; the in-process tests pin the cases the race can only hit by chance.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from opto_cli.protocol import Protocol
from opto_cli.rows import Record
from opto_cli.session import run_session, signals, storage
from opto_cli.session.answers import Answer, Answers
from opto_cli.testing.fakes import FakeRobot
from opto_cli.vocab import EVENTS_TABLE, TABLES

OPTO = Path(sys.executable).parent / "opto"
SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)
RUNS = 12
CLAIM = "Everything is saved"


def schedules(n: int, seed: int = 21) -> list[dict[str, Any]]:
    """n schedules: answers typed first, a wait, then 2-4 signals at gaps of 0-5 ms."""
    rng = random.Random(seed)
    out = []
    for k in range(n):
        first = SIGNALS[k % len(SIGNALS)]  # each signal leads some runs
        later = [rng.choice(SIGNALS) for _ in range(rng.randint(1, 3))]
        out.append(
            {
                "typed": "".join(rng.choice(["\n", "1\n"]) for _ in range(rng.randint(0, 8))),
                "wait": rng.uniform(0.0, 0.3),
                "signals": [first, *later],
                "gaps": [rng.uniform(0.0, 0.005) for _ in later],
            }
        )
    return out


def race(tmp_path: Path, plan: dict[str, Any]) -> tuple[int, str, Path]:
    tmp_path.mkdir()
    data = tmp_path / "data"
    log = tmp_path / "robot.log"
    log.write_text("ok\n" * 400)
    child = subprocess.Popen(
        [str(OPTO), "run", "--participant", "P01", "--data", str(data), "--view", "none"]
        + ["--robot", "manual", "--robot-log", str(log)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=tmp_path,
        start_new_session=True,
    )
    assert child.stdin is not None
    meta = data / "P01" / "S1" / "session.json"
    deadline = time.monotonic() + 30
    while not meta.exists():
        assert child.poll() is None, child.communicate()[0]
        assert time.monotonic() < deadline, "the session never started"
        time.sleep(0.01)
    child.stdin.write(plan["typed"])
    child.stdin.flush()  # the pipe stays open: the keyboard waits, it never sees end of input
    time.sleep(plan["wait"])
    for sig, gap in zip(plan["signals"], [0.0, *plan["gaps"]], strict=True):
        time.sleep(gap)
        if child.poll() is None:
            child.send_signal(sig)
    try:
        output, _ = child.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        child.kill()
        raise AssertionError(f"still running 30 s after {plan}") from None
    return child.returncode, output, meta.parent


@pytest.mark.slow
def test_repeated_signals_during_the_pause_never_make_a_false_claim(tmp_path: Path) -> None:
    paused = 0
    for k, plan in enumerate(schedules(RUNS)):
        code, output, folder = race(tmp_path / f"run{k}", plan)
        where = f"run {k} {plan}: exit {code}\n{output}"
        assert "Traceback" not in output, where
        status = json.loads((folder / "session.json").read_text())["status"]
        events = storage.read_rows(folder, EVENTS_TABLE)
        for table in TABLES:  # every table reads back: nothing torn
            storage.read_rows(folder, table)
        if CLAIM in output:
            assert status == "paused", where
            assert events[-1]["event"] == "pause", where
            assert code == 3, where  # paused
            paused += 1
        else:  # no claim: stopped before the session was armed, by the signal's default
            assert status == "running", where
            assert code != 0, where
    assert paused >= RUNS - 2, "the race hardly ever reached the pause: it tests nothing"


class Signalling(Answers):
    """A keyboard whose first answer never comes: `sig` arrives while it waits."""

    source = "keyboard"

    def __init__(self, sig: signal.Signals) -> None:
        self.sig = sig

    def pair(self, question: object) -> Answer:
        os.kill(os.getpid(), self.sig)
        time.sleep(1)  # the handler raises before this ends
        raise AssertionError("the signal did not stop the prompt")

    own = pair


@pytest.mark.parametrize("first", SIGNALS, ids=lambda s: s.name)
@pytest.mark.parametrize("second", SIGNALS, ids=lambda s: s.name)
@pytest.mark.parametrize("at", ["pause row", "status"])
def test_a_second_signal_while_the_pause_is_written_is_only_counted(
    protocol: Protocol,
    data_dir: Path,
    monkeypatch: pytest.MonkeyPatch,
    first: signal.Signals,
    second: signal.Signals,
    at: str,
) -> None:
    """The cases the race hits by chance, each forced: every first × second signal, arriving
    as the pause row is written or as session.json becomes paused."""
    append, update = storage.SessionWriter.append, storage.SessionWriter.update

    def append_then_signal(self: storage.SessionWriter, table: str, row: Any) -> Record:
        if at == "pause row" and table == EVENTS_TABLE and row.get("event") == "pause":
            os.kill(os.getpid(), second)
        return append(self, table, row)

    def update_then_signal(self: storage.SessionWriter, **changes: Any) -> None:
        if at == "status" and changes.get("status") == "paused":
            os.kill(os.getpid(), second)
        update(self, **changes)

    monkeypatch.setattr(storage.SessionWriter, "append", append_then_signal)
    monkeypatch.setattr(storage.SessionWriter, "update", update_then_signal)
    seen: list[signals.StopSignals] = []
    with signals.stop_signals() as guard:
        seen.append(guard)
        outcome = run_session(
            protocol,
            data_dir,
            "P01",
            lambda skip: Signalling(first),
            seed=1,
            robot_factory=FakeRobot(),
        )
    assert outcome.status == "paused"
    assert CLAIM in outcome.message
    assert storage.read_meta(outcome.info.path)["status"] == "paused"
    events = storage.read_rows(outcome.info.path, EVENTS_TABLE)
    assert events[-1]["event"] == "pause"
    assert [e["event"] for e in events].count("pause") == 1
    assert seen[0].later == [second.name]
    assert signal.getsignal(signal.SIGTERM) is not seen[0]._handle  # put back afterwards


def test_a_stop_noted_while_the_session_opened_pauses_it_as_its_loop_starts(
    protocol: Protocol, data_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A cohort's worker notes a SIGTERM that comes while its session opens (before the guard
    is armed): the session pauses at once, with its row, instead of running to its end past
    the driver's grace and being killed `running` (seen at a load of 13)."""
    monkeypatch.setattr(signals, "NOTED", ["SIGTERM"])
    outcome = run_session(
        protocol,
        data_dir,
        "P01",
        lambda skip: Signalling(signal.SIGINT),  # never reached: no pair is shown
        seed=1,
        robot_factory=FakeRobot(),
    )
    assert outcome.status == "paused", outcome.message
    assert "SIGTERM" in outcome.message and CLAIM in outcome.message
    assert storage.read_meta(outcome.info.path)["status"] == "paused"
    assert storage.read_rows(outcome.info.path, "handovers.csv") == []
    assert [e["event"] for e in storage.read_rows(outcome.info.path, EVENTS_TABLE)] == [
        "start",
        "pause",
    ]


def test_a_pause_that_could_not_be_recorded_does_not_say_saved(
    protocol: Protocol, data_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    update = storage.SessionWriter.update

    def full_disk(self: storage.SessionWriter, **changes: Any) -> None:
        if changes.get("status") == "paused":
            raise OSError(28, "No space left on device")
        update(self, **changes)

    monkeypatch.setattr(storage.SessionWriter, "update", full_disk)
    outcome = run_session(
        protocol,
        data_dir,
        "P01",
        lambda skip: Signalling(signal.SIGTERM),
        seed=1,
        robot_factory=FakeRobot(),
    )
    assert CLAIM not in outcome.message
    assert "could not be recorded" in outcome.message and "No space left" in outcome.message
    assert outcome.status == storage.read_meta(outcome.info.path)["status"] == "running"


@pytest.mark.parametrize("console_script", [True, False], ids=["opto", "in process"])
def test_once_stopped_the_console_script_ignores_signals_to_its_end(
    monkeypatch: pytest.MonkeyPatch, console_script: bool
) -> None:
    """The window after the guard and before the process ends: a SIGTERM there would kill an
    `opto` whose pause was saved (exit 143, not 3). In process the handlers found are restored."""
    import opto_cli

    monkeypatch.setattr(opto_cli, "HOLD_SIGNALS_AT_EXIT", console_script)
    before = {sig: signal.getsignal(sig) for sig in signals.STOP_SIGNALS}
    try:
        with signals.StopSignals() as guard:
            guard.hold()
        after = {sig: signal.getsignal(sig) for sig in signals.STOP_SIGNALS}
        assert after == ({sig: signal.SIG_IGN for sig in before} if console_script else before)
        with signals.StopSignals():  # a session that did not stop leaves them as they were
            pass
        assert {sig: signal.getsignal(sig) for sig in signals.STOP_SIGNALS} == after
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)


def test_a_signal_the_process_found_ignored_stays_ignored() -> None:
    """`nohup opto run …` (or `nohup opto simulate cohort …`, whose spawned workers inherit
    it): SIGHUP was ignored before the session, and a closed terminal must not pause a run
    meant to outlive it. The other stop signals are the guard's; on leaving, all are as found."""
    before = {sig: signal.getsignal(sig) for sig in signals.STOP_SIGNALS}
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        with signals.StopSignals() as guard:
            guard.arm()
            assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN
            assert signal.getsignal(signal.SIGTERM) == guard._handle
            os.kill(os.getpid(), signal.SIGHUP)
            time.sleep(0.01)  # a handler would have run by now (at the next bytecode)
            assert not guard.stopping
        assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN
        assert signal.getsignal(signal.SIGTERM) == before[signal.SIGTERM]
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)
