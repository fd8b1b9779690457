"""Wall time of a whole simulated session on the simulated Sawyer (the CI smoke run).

Run: .venv/bin/python bench/bench_session.py [--repeat N]. Aim: under a minute here.
"""

from __future__ import annotations

import argparse
import csv
import sys
import tempfile
import time
from pathlib import Path

from opto_cli.protocol import load_protocol
from opto_cli.session import run_session
from opto_cli.session.answers import SimulatedAnswers
from opto_cli.simulation import participant


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    protocol = load_protocol()
    for i in range(args.repeat):
        seed = args.seed + i
        with tempfile.TemporaryDirectory() as tmp:
            person = participant.draw(protocol, seed)
            started = time.perf_counter()
            outcome = run_session(
                protocol, Path(tmp), "BENCH", lambda skip, p=person: SimulatedAnswers(p), seed=seed
            )
            wall = time.perf_counter() - started
            with (outcome.info.path / "handovers.csv").open(newline="") as handle:
                handovers = list(csv.DictReader(handle))
            sim = sum(float(row["duration"]) for row in handovers)
            print(
                f"session seed {seed}: {outcome.status}, {len(handovers)} handovers, "
                f"{wall:.1f} s wall, {sim:.0f} s simulated ({sim / wall:.0f}x real time), "
                f"{wall / len(handovers) * 1000:.0f} ms per handover"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
