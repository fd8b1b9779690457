"""Simulated cohorts: the full protocol for many simulated participants, in parallel processes.

Each participant `SIM001`, `SIM002`, ... runs `opto_cli.session.run_simulated` in a worker
process of its own (pybullet keeps one physics server per process) with the seed
`participant.seed_for(cohort_seed, index)`, the same person as index `index` of an algorithm
study with that seed. A participant whose folder already holds a complete session is skipped,
an unfinished one is resumed, and a failure in one participant (a user-fixable `OptoError`, any
other exception, even a worker process that dies) is recorded and the others go on.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Literal

from opto_cli import storage
from opto_cli.errors import OptoError
from opto_cli.participant import seed_for
from opto_cli.protocol import Protocol

Status = Literal["complete", "skipped", "failed"]
PREFIX = "SIM"


@dataclass(frozen=True)
class Member:
    """One simulated participant of a cohort."""

    index: int  # 0-based; the id is numbered from 1
    participant: str
    seed: int


@dataclass(frozen=True)
class MemberResult:
    """What happened to one participant: complete (run now), skipped (done before) or failed."""

    participant: str
    seed: int
    status: Status
    seconds: float = 0.0
    session: str = ""
    error: str = ""


def members(participants: int, seed: int) -> list[Member]:
    """The cohort's participants: SIM001... (wider when there are more than 999)."""
    if participants < 1:
        raise OptoError(f"a cohort needs at least 1 participant, got {participants}")
    width = max(3, len(str(participants)))
    return [Member(i, f"{PREFIX}{i + 1:0{width}d}", seed_for(seed, i)) for i in range(participants)]


def completed_session(data_dir: Path, participant: str) -> storage.SessionInfo | None:
    """The participant's complete full-protocol session, if there is one."""
    for info in storage.sessions(data_dir / participant):
        if info.kind == "full" and info.status == "complete":
            return info
    return None


def run_member(protocol: Protocol, data_dir: Path, member: Member) -> MemberResult:
    """Run (or resume) one participant; never raises (the error is in the result)."""
    from opto_cli import session  # imported in the worker: it brings the robot along

    start = time.perf_counter()
    try:
        info = session.run_simulated(protocol, data_dir, member.participant, member.seed)
    except OptoError as exc:
        message = exc.message
    except Exception as exc:
        last = traceback.extract_tb(exc.__traceback__)[-1]
        where = f" ({Path(last.filename).name}:{last.lineno})"
        message = f"{type(exc).__name__}: {exc}{where}"
    else:
        return MemberResult(
            member.participant,
            member.seed,
            "complete",
            time.perf_counter() - start,
            str(info.path),
        )
    return MemberResult(
        member.participant, member.seed, "failed", time.perf_counter() - start, error=message
    )


def run_cohort(
    protocol: Protocol,
    data_dir: Path,
    cohort: Iterable[Member],
    *,
    workers: int,
    on_result: Callable[[MemberResult], None] | None = None,
    runner: Callable[[Protocol, Path, Member], MemberResult] = run_member,
) -> list[MemberResult]:
    """Every member's result, in cohort order; `on_result` hears each as it comes in.

    Members with a complete session are skipped without starting a process. The rest run in a
    pool of `workers` spawned processes. A worker that dies breaks the pool and every member
    still in it; those are run again, each in a process of its own (`workers` at a time), so
    only the one that kills its process counts as failed.
    """
    if workers < 1:
        raise OptoError(f"--workers must be at least 1, got {workers}")
    results: dict[str, MemberResult] = {}
    order: list[str] = []
    pending: list[Member] = []

    def record(result: MemberResult) -> None:
        results[result.participant] = result
        if on_result:
            on_result(result)

    for member in cohort:
        order.append(member.participant)
        done = completed_session(data_dir, member.participant)
        if done is None:
            pending.append(member)
        else:
            record(MemberResult(member.participant, member.seed, "skipped", session=str(done.path)))
    suspects: list[Member] = []
    if pending:
        with ProcessPoolExecutor(
            min(workers, len(pending)), mp_context=get_context("spawn")
        ) as pool:
            futures = {pool.submit(runner, protocol, data_dir, m): m for m in pending}
            for future in as_completed(futures):
                member = futures[future]
                try:
                    record(future.result())
                except BrokenProcessPool:
                    suspects.append(member)
                except Exception as exc:
                    record(_failed(member, exc))
    if suspects:
        with ThreadPoolExecutor(min(workers, len(suspects))) as threads:
            isolated = [
                threads.submit(_isolated, runner, protocol, data_dir, m)
                for m in sorted(suspects, key=lambda m: m.index)
            ]
            for done_future in as_completed(isolated):
                record(done_future.result())
    return [results[p] for p in order]


def _isolated(
    runner: Callable[[Protocol, Path, Member], MemberResult],
    protocol: Protocol,
    data_dir: Path,
    member: Member,
) -> MemberResult:
    """Run one member in a process of its own: a dying process then names its member."""
    with ProcessPoolExecutor(1, mp_context=get_context("spawn")) as pool:
        try:
            return pool.submit(runner, protocol, data_dir, member).result()
        except BrokenProcessPool:
            return MemberResult(
                member.participant, member.seed, "failed", error="its worker process died"
            )
        except Exception as exc:
            return _failed(member, exc)


def _failed(member: Member, exc: BaseException) -> MemberResult:
    return MemberResult(
        member.participant, member.seed, "failed", error=f"{type(exc).__name__}: {exc}"
    )
