"""Processes: no worker of `opto simulate` outlives its driver, and Ctrl-C stops it cleanly."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

OPTO = Path(sys.executable).parent / "opto"


def descendants(pid: int) -> set[int]:
    """Every process below `pid`, from /proc (children of children included)."""
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            parents[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    found: set[int] = set()
    frontier = {pid}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def start_cohort(tmp_path: Path, seed: int = 3, participants: int = 4) -> subprocess.Popen[str]:
    args = ["simulate", "cohort", "--participants", str(participants), "--workers", "2"]
    args += ["--seed", str(seed)]
    return subprocess.Popen(
        [str(OPTO), *args, "--data", str(tmp_path / "data")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=_as_in_the_foreground,
    )


def _as_in_the_foreground() -> None:
    """SIGINT at its default, as a terminal's foreground job has it, whatever this process
    inherited (a shell's background job ignores it, and an ignored signal is inherited)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def wait_for_workers(driver: subprocess.Popen[str], n: int) -> set[int]:
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        workers = {p for p in descendants(driver.pid) if "spawn" in _cmdline(p)}
        if len(workers) >= n:
            return workers
        time.sleep(0.2)
    raise AssertionError("the workers never started")


def mid_session(data: Path, rows: int = 3) -> None:
    """Until a session is running with `rows` handovers recorded: a kill then lands inside it.
    (A fixed sleep after the workers started let an idle machine finish both sessions first.)"""
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        for session in data.glob("*/S*"):
            try:
                running = '"status": "running"' in (session / "session.json").read_text()
                recorded = (session / "handovers.csv").read_text().count("\n") - 1
            except OSError:  # not written yet
                continue
            if running and recorded >= rows:
                return
        time.sleep(0.02)
    raise AssertionError(f"no session was ever running with {rows} handovers in {data}")


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_no_worker_outlives_a_killed_driver(tmp_path: Path, sig: signal.Signals) -> None:
    driver = start_cohort(tmp_path)
    workers = wait_for_workers(driver, 2)
    mid_session(tmp_path / "data")
    os.kill(driver.pid, sig)
    driver.wait(timeout=60)
    deadline = time.monotonic() + 30
    while any(alive(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not any(alive(p) for p in workers)


@pytest.mark.slow
def test_ctrl_c_stops_the_cohort_cleanly_and_a_rerun_goes_on(tmp_path: Path) -> None:
    driver = start_cohort(tmp_path)
    wait_for_workers(driver, 2)
    mid_session(tmp_path / "data")
    os.killpg(driver.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the whole group
    out, err = driver.communicate(timeout=120)
    assert driver.returncode == 130, f"stdout:\n{out}\nstderr:\n{err}"
    assert "Traceback" not in out + err
    assert "Interrupted: finished participants are kept" in err
    statuses = [
        p.read_text().split('"status": "')[1].split('"')[0]
        for p in (tmp_path / "data").rglob("session.json")
    ]
    assert statuses and set(statuses) <= {"paused", "complete"}


@pytest.mark.slow
def test_a_killed_cohort_resumes_to_the_rows_of_an_uninterrupted_one(
    tmp_path: Path, process_cohort: Path
) -> None:
    """Its workers write rows without an fsync each (`storage.regenerable`); a SIGKILL of the
    whole run loses none of them: the rerun resumes each session where it stopped and ends
    with the tables of a run never interrupted (wall-clock columns and events aside). Two
    people, one a worker, both mid-session at the kill: what holds for them holds for any
    number, and each session resumed costs most of the test's time."""
    from opto_cli.session import storage
    from opto_cli.simulation import cohort
    from tests.test_cohort import recorded

    driver = start_cohort(tmp_path, seed=1, participants=2)  # the shared reference's first 2
    mid_session(tmp_path / "data")
    os.killpg(driver.pid, signal.SIGKILL)
    driver.wait(timeout=60)
    data = tmp_path / "data"
    statuses = [s.status for p in data.iterdir() for s in storage.sessions(p)]
    assert "running" in statuses
    again = subprocess.run(
        [str(OPTO), "simulate", "cohort", "-n", "2", "-w", "2", "--seed", "1", "--data", str(data)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert again.returncode == 0, again.stderr
    for member in cohort.members(2, 1):
        got = recorded(data, member.participant)
        want = recorded(process_cohort, member.participant)
        for table in ("handovers.csv", "choices.csv", "tuned.csv", "evaluation.csv"):
            assert got[table] == want[table], (member.participant, table)
