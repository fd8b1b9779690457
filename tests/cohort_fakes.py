"""Stand-ins for a cohort's session, run in its spawned workers.

Apart from the tests that use them so that a worker imports this module alone (the cohort's
own imports), not a test module's (pandas, the CLI): a worker starts in a second less."""

from __future__ import annotations

import os
import time
from pathlib import Path

from opto_cli.protocol import Protocol
from opto_cli.simulation import cohort


def fake_runner(protocol: Protocol, data_dir: Path, member: cohort.Member) -> cohort.MemberResult:
    """Stands in for a session: SIM002 raises, SIM004 kills its worker process."""
    if member.participant == "SIM002":
        raise RuntimeError("the simulated robot fell over")
    if member.participant == "SIM004":
        os._exit(3)
    time.sleep(0.2)
    return cohort.MemberResult(member.participant, member.seed, "complete", 0.2, "somewhere")


def pid_runner(protocol: Protocol, data_dir: Path, member: cohort.Member) -> cohort.MemberResult:
    """Stands in for a session: says which folder it was given and which process ran it (and
    leaves a mark there)."""
    time.sleep(0.05)
    data_dir.mkdir(parents=True, exist_ok=True)
    (data_dir / f"{member.participant}.ran").touch()
    return cohort.MemberResult(
        member.participant, member.seed, "complete", 0.05, f"{data_dir}|{os.getpid()}"
    )


def extrapolated_cohort(path: Path, data_dir: Path, participants: int = 2, seed: int = 2) -> None:
    """`opto simulate cohort -n 2 --seed 2 -w 1 --protocol PATH --data DATA_DIR` run with the
    simulated robot's extrapolated pull (opto_cli.robot.sim): sessions for a test that judges
    their analysis, not the physics of their pulls, in a fifth of the time; all complete."""
    from opto_cli.protocol import load_protocol

    members = cohort.members(participants, seed)
    results = cohort.run_cohort(
        load_protocol(path), data_dir, members, workers=1, pull="extrapolated"
    )
    assert [r.status for r in results] == ["complete"] * participants, results
