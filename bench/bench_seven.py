"""Cost per handover of a simulated session of protocols/seven-parameters.toml (seven parameters,
the position tuned together as one group) against one of the paper's protocol (issue 29).

Two measures, the protocols run alternately for the same seeds (this machine is shared: only
alternate runs compare): on the simulated Sawyer (what `opto run --simulated` costs), and on a
made-up robot (`testing.fakes.FakeRobot`, stating every control), which leaves only the
session's own work per handover (the plan replaying the tuners, the rows written and read).
Each figure is CPU time of this process, which the simulated Sawyer runs in.

Run: .venv/bin/python bench/bench_seven.py [--repeat N] [--fake-repeat N].
"""

from __future__ import annotations

import argparse
import csv
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from opto_cli.protocol import Protocol, load_protocol
from opto_cli.robot import Robot
from opto_cli.robot.controls import CONTROLS
from opto_cli.session import run_session
from opto_cli.session.answers import SimulatedAnswers
from opto_cli.simulation import participant
from opto_cli.testing.fakes import FakeRobot

ROOT = Path(__file__).resolve().parent.parent
SEVEN = ROOT / "protocols" / "seven-parameters.toml"


class EveryControl(FakeRobot):
    """The made-up robot, stating every control the simulated Sawyer applies."""

    controls = tuple(CONTROLS)


def one(protocol: Protocol, seed: int, robot: Callable[..., Robot] | None) -> tuple[float, int]:
    """CPU seconds of this process (the simulated Sawyer runs in it; on a loaded machine its
    wall time says little) and handovers of one simulated session."""
    with tempfile.TemporaryDirectory() as tmp:
        person = participant.draw(protocol, seed)
        started = time.process_time()
        outcome = run_session(
            protocol,
            Path(tmp),
            "BENCH",
            lambda skip, p=person: SimulatedAnswers(p),
            seed=seed,
            robot_factory=robot,
        )
        wall = time.process_time() - started
        assert outcome.status == "complete", outcome.status
        with (outcome.info.path / "handovers.csv").open(newline="") as handle:
            count = sum(1 for _ in csv.DictReader(handle))
    return wall, count


def compare(
    protocols: dict[str, Protocol], repeat: int, seed: int, robot: Callable[[], Robot] | None
) -> dict[str, list[float]]:
    """CPU ms per handover of each protocol, run alternately over `repeat` seeds."""
    per: dict[str, list[float]] = {name: [] for name in protocols}
    for i in range(repeat):
        for name, protocol in protocols.items():
            wall, count = one(protocol, seed + i, robot() if robot else None)
            per[name].append(wall / count * 1000)
            print(f"  {name} seed {seed + i}: {count} handovers, {wall:.2f} s CPU, "
                  f"{wall / count * 1000:.1f} ms per handover")  # fmt: skip
    return per


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=3, help="sessions on the simulated Sawyer")
    parser.add_argument("--fake-repeat", type=int, default=10, help="sessions on the fake robot")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    protocols = {"handover": load_protocol(), "seven-parameters": load_protocol(SEVEN)}
    for title, repeat, robot in (
        ("made-up robot (the session's own work)", args.fake_repeat, EveryControl),
        ("simulated Sawyer", args.repeat, None),
    ):
        print(f"{title}:")
        per = compare(protocols, repeat, args.seed, robot)
        paper, seven = (statistics.median(per[n]) for n in protocols)
        print(
            f"{title}: median CPU ms per handover, paper {paper:.1f}, seven-parameters "
            f"{seven:.1f} (ratio {seven / paper:.2f})"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
