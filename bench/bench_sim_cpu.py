"""CPU per handover of simulated sessions on the simulated Sawyer, and how much of it is physics.

Runs the sessions of seeds 1..N of a protocol in this one process (as a cohort's worker or a
test process does: plans made by one session's robot serve the next), and prints the CPU
seconds of the process per handover, with the share of `stepSimulation` and of IK
(`calculateInverseKinematics`), each call timed in CPU seconds. CPU, not wall time: on a shared
machine only CPU seconds of alternate runs compare.

Run: .venv/bin/python bench/bench_sim_cpu.py [--protocol PATH] [--seeds N].
"""

from __future__ import annotations

import argparse
import csv
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from opto_cli.protocol import load_protocol
from opto_cli.robot.sim import bullet
from opto_cli.session import run_session
from opto_cli.session.answers import SimulatedAnswers
from opto_cli.simulation import participant

TIMED = ("stepSimulation", "calculateInverseKinematics")


def timed(p: Any, name: str, spent: dict[str, list[float]]) -> None:
    """Wrap pybullet's `name` (before any robot binds it) to add its calls and CPU seconds."""
    inner: Callable[..., Any] = getattr(p, name)
    spent[name] = [0.0, 0.0]

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t = time.process_time()
        try:
            return inner(*args, **kwargs)
        finally:
            entry = spent[name]
            entry[0] += 1
            entry[1] += time.process_time() - t

    setattr(p, name, wrapper)


def answers_of(person: Any) -> Callable[[Any], SimulatedAnswers]:
    """The session's answerer: the simulated participant `person`."""
    return lambda skip: SimulatedAnswers(person)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--protocol", type=Path, default=None)
    parser.add_argument("--seeds", type=int, default=4)
    args = parser.parse_args()
    p = bullet.pybullet()
    spent: dict[str, list[float]] = {}
    for name in TIMED:
        timed(p, name, spent)
    protocol = load_protocol(args.protocol)
    cpu, handovers = 0.0, 0
    for seed in range(1, args.seeds + 1):
        with tempfile.TemporaryDirectory() as tmp:
            person = participant.draw(protocol, seed)
            started = time.process_time()
            outcome = run_session(protocol, Path(tmp), "BENCH", answers_of(person), seed=seed)
            cpu += time.process_time() - started
            assert outcome.status == "complete", outcome.status
            with (outcome.info.path / "handovers.csv").open(newline="") as handle:
                handovers += sum(1 for _ in csv.DictReader(handle))
    each = 1000 * cpu / handovers
    print(f"{handovers} handovers in {args.seeds} sessions: {each:.1f} ms CPU each")
    for name, (calls, seconds) in spent.items():
        print(
            f"  {name}: {calls / handovers:.0f} calls a handover, "
            f"{1000 * seconds / handovers:.1f} ms ({100 * seconds / cpu:.0f}%)"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
