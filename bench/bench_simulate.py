"""How fast `opto simulate` is: a 30-participant cohort with 1 and 2 workers, and the
algorithm study's throughput.

    .venv/bin/python bench/bench_simulate.py [--participants 30] [--study 10000] [--skip-cohort]

The cohort runs the real command (`opto simulate cohort`) in a fresh process into a temporary
folder, once per worker count (wall time, start-up included). The algorithm study runs in this
process through the library (what `opto simulate algorithm` runs), with the default readings
and calibrated noise, on 1 and 2 processes.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from opto_cli import study  # noqa: E402
from opto_cli.protocol import load_protocol  # noqa: E402


def cohort_seconds(participants: int, workers: int) -> float:
    with tempfile.TemporaryDirectory(prefix="opto-bench-") as tmp:
        command = [
            sys.executable,
            "-c",
            "from opto_cli.cli import app; app()",
            "simulate",
            "cohort",
            "--participants",
            str(participants),
            "--seed",
            "1",
            "--data",
            str(Path(tmp) / "data"),
            "--workers",
            str(workers),
        ]
        start = time.perf_counter()
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
        return time.perf_counter() - start


def study_rate(participants: int, workers: int) -> tuple[float, float]:
    protocol = load_protocol()
    config = study.StudyConfig(study.study_readings(), participants, seed=1)
    start = time.perf_counter()
    study.run_study(protocol, config, workers=workers)
    seconds = time.perf_counter() - start
    return seconds, participants / seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=30)
    parser.add_argument("--study", type=int, default=10000)
    parser.add_argument("--skip-cohort", action="store_true")
    args = parser.parse_args()
    print(f"machine: {os.cpu_count()} cores, Python {sys.version.split()[0]}")
    if not args.skip_cohort:
        one = cohort_seconds(args.participants, 1)
        print(f"cohort of {args.participants}, 1 worker:  {one:7.1f} s wall")
        two = cohort_seconds(args.participants, 2)
        print(
            f"cohort of {args.participants}, 2 workers: {two:7.1f} s wall "
            f"(speed-up {one / two:.2f}×, {two / args.participants:.1f} s per participant)"
        )
    readings = ",".join(study.study_readings())
    for workers in (1, 2):
        seconds, rate = study_rate(args.study, workers)
        print(
            f"algorithm study, {args.study} participants × {readings}, {workers} process"
            f"{'es' if workers > 1 else ''}: {seconds:.1f} s, {rate:.0f} participants/s"
        )


if __name__ == "__main__":
    main()
