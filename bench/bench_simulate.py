"""How fast `opto simulate` is: a cohort on the process pool and on a local Ray, the driver's
write rate, and the algorithm study's throughput.

    .venv/bin/python bench/bench_simulate.py [--participants 30] [--sessions 200]
        [--study 10000] [--skip-cohort] [--skip-study] [--skip-ray]

The cohort runs the real command (`opto simulate cohort`) in a fresh process into a temporary
folder: on the process pool with 1 and 2 workers (30 people: one cohort of `opto simulate
replicate`), then with `--engine ray` on a local Ray of 1 and of 2
CPUs (wall time, start-up and Ray's own start included). The write rate replays one simulated
participant's session `--sessions` times through `cohort.write_session`, which is what the Ray
driver does with every session a worker returns (one durable write per table), and once row by
row (`SessionWriter.append`, one fsync per row, as a session on the process engine writes).
The algorithm study runs in this process through the library, default readings and calibrated
noise, on 1 and 2 processes and on a local Ray of 2 CPUs.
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

from opto_cli.protocol import load_protocol  # noqa: E402
from opto_cli.session import storage  # noqa: E402
from opto_cli.simulation import algorithm_study, cohort  # noqa: E402
from opto_cli.simulation.engine import Engine, pool  # noqa: E402
from opto_cli.vocab import TABLES  # noqa: E402


def cohort_seconds(participants: int, workers: int, engine: str) -> float:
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
            "--engine",
            engine,
        ]
        start = time.perf_counter()
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
        return time.perf_counter() - start


def write_rates(sessions: int) -> None:
    protocol = load_protocol()
    (member,) = cohort.members(1, 1)
    result, rows = cohort.run_in_memory(protocol, member)
    assert rows is not None, result.error
    per_session = sum(len(rows.tables[t]) for t in TABLES)
    with tempfile.TemporaryDirectory(prefix="opto-bench-write-") as tmp:
        start = time.perf_counter()
        for i in range(sessions):
            meta = {**rows.meta, "participant": f"W{i:05d}"}
            cohort.write_session(Path(tmp), cohort.SessionRows(meta, rows.tables))
        seconds = time.perf_counter() - start
        print(
            f"driver write (write_session, one write per table): {sessions} sessions × "
            f"{per_session} rows in {seconds:.2f} s: {sessions / seconds:.0f} sessions/s, "
            f"{sessions * per_session / seconds:,.0f} rows/s"
        )
        start = time.perf_counter()
        with storage.SessionWriter.create(Path(tmp) / "ROWWISE", rows.meta) as writer:
            for table in TABLES:
                for row in rows.tables[table]:
                    writer.append(table, row)
        seconds = time.perf_counter() - start
        print(
            f"row by row (SessionWriter.append, fsync each): {per_session} rows in "
            f"{seconds:.2f} s: {per_session / seconds:,.0f} rows/s"
        )


def study_rate(participants: int, engine: Engine) -> tuple[float, float]:
    protocol = load_protocol()
    config = algorithm_study.StudyConfig(algorithm_study.study_readings(), participants, seed=1)
    start = time.perf_counter()
    if engine.name == "ray":
        with pool(engine) as ray_pool:
            algorithm_study.run_study(protocol, config, pool=ray_pool)
    else:
        algorithm_study.run_study(protocol, config, workers=engine.workers)
    seconds = time.perf_counter() - start
    return seconds, participants / seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=30)  # a replicated cohort
    parser.add_argument("--sessions", type=int, default=200)
    parser.add_argument("--study", type=int, default=10000)
    parser.add_argument("--skip-cohort", action="store_true")
    parser.add_argument("--skip-study", action="store_true")
    parser.add_argument("--skip-ray", action="store_true")
    args = parser.parse_args()
    n = args.participants
    print(f"machine: {os.cpu_count()} cores, Python {sys.version.split()[0]}")
    if not args.skip_cohort:
        runs = [("process", 1), ("process", 2)]
        runs += [] if args.skip_ray else [("ray", 1), ("ray", 2)]
        for engine, workers in runs:
            seconds = cohort_seconds(n, workers, engine)
            print(
                f"cohort of {n}, --engine {engine:7} --workers {workers}: {seconds:7.1f} s wall "
                f"({seconds / n:.1f} s per participant, {n / seconds:.3f} sessions/s)"
            )
    write_rates(args.sessions)
    if not args.skip_study:
        readings = ",".join(algorithm_study.study_readings())
        engines = [Engine("process", 1), Engine("process", 2)]
        engines += [] if args.skip_ray else [Engine("ray", 2)]
        for engine in engines:
            seconds, rate = study_rate(args.study, engine)
            print(
                f"algorithm study, {args.study} participants × {readings}, {engine.name} "
                f"{engine.workers} worker{'s' if engine.workers > 1 else ''}: {seconds:.1f} s, "
                f"{rate:.0f} participants/s"
            )


if __name__ == "__main__":
    main()
