"""The power sweep against one session: `opto simulate power` in wall time, as a multiple of one
`opto run --simulated` session measured in the same run (issue 22 asks for 3 sizes × 10
cohorts within 60× on 2 cores).

    .venv/bin/python bench/bench_power.py [--sizes 10,20,30] [--cohorts 10] [--workers 2]
        [--sessions 3]

Both are the real commands in fresh processes (start-up, pybullet's scene and the writes
included): first `--sessions` single sessions (`opto run --participant B01 --simulated --seed
S`), their median the unit; then the power run into a temporary folder. Cohorts are nested, so
the power run simulates cohorts × max(sizes) sessions (300 for the issue's sweep, not the 600 of
3 sizes × 10 cohorts run apart) and analyses each cohort once per size.

Where the time goes, from the sessions' own clocks (session.json's started_at and ended_at):
start-up (the command's start to its first session's), the sessions (their summed time, and
per worker), the tail (the last session's end to the command's end: the last cohort's
analysis, the report and its figure) and the workers' idle share; and the analysis of one
cohort at every size, timed here after the run (`power.outcomes` on each nested subset), which
the run overlaps with the workers' sessions. The machine's load (`os.getloadavg`) is printed
before and after: on a shared machine the wall ratio is only as good as the load was even, so
the CPU seconds of both (`RUSAGE_CHILDREN`: the command and its workers) are given too, and the
ratio they imply on idle cores (the sweep's CPU over the cores, against one session's CPU).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

OPTO = [sys.executable, "-c", "from opto_cli.cli import run; run()"]


def children_cpu() -> float:
    """CPU seconds (user + system) of every finished child process and theirs (the workers)."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def one_session(seed: int) -> tuple[float, float]:
    with tempfile.TemporaryDirectory(prefix="opto-bench-session-") as tmp:
        command = [
            *OPTO,
            "run",
            "--participant",
            "B01",
            "--simulated",
            "--seed",
            str(seed),
            "--data",
            str(Path(tmp) / "data"),
        ]
        cpu = children_cpu()
        start = time.perf_counter()
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
        return time.perf_counter() - start, children_cpu() - cpu


def analysis_seconds(folder: Path, sizes: list[int]) -> float:
    from opto_cli.analysis.load import load_study
    from opto_cli.simulation import power

    power.outcomes(load_study(folder), 0.05)  # pandas and scipy imported, as in the run
    start = time.perf_counter()
    study = load_study(folder)
    ids = study.participants
    for n in sizes:
        power.outcomes(power.subset(study, ids[:n]), 0.05)
    return time.perf_counter() - start


def session_spans(out: Path) -> list[tuple[float, float]]:
    """(start, end) in seconds since the epoch of every session of the power run."""
    spans = []
    for meta in out.glob("cohort_*/*/S*/session.json"):
        m = json.loads(meta.read_text())
        if m.get("status") == "complete" and m.get("kind") == "full":
            start = datetime.fromisoformat(m["started_at"]).timestamp()
            spans.append((start, datetime.fromisoformat(m["ended_at"]).timestamp()))
    return spans


def load() -> str:
    return "load " + " ".join(f"{x:.1f}" for x in os.getloadavg())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sizes", default="10,20,30")
    parser.add_argument("--cohorts", type=int, default=10)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--sessions", type=int, default=3)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    sizes = sorted({int(s) for s in args.sizes.split(",")})

    print(f"before: {load()} (1, 5, 15 min) on {os.cpu_count()} cores")
    timed = [one_session(args.seed + i) for i in range(args.sessions)]
    singles = [wall for wall, _ in timed]
    unit = statistics.median(singles)
    unit_cpu = statistics.median(cpu for _, cpu in timed)
    print(
        f"one session (opto run --simulated): median {unit:.2f} s of "
        f"{', '.join(f'{s:.2f}' for s in singles)}; CPU {unit_cpu:.2f} s"
    )
    with tempfile.TemporaryDirectory(prefix="opto-bench-power-") as tmp:
        out = Path(tmp) / "power"
        command = [
            *OPTO,
            "simulate",
            "power",
            "--participants",
            ",".join(map(str, sizes)),
            "--cohorts",
            str(args.cohorts),
            "--seed",
            str(args.seed),
            "--workers",
            str(args.workers),
            "--out",
            str(out),
        ]
        began = time.time()
        cpu = children_cpu()
        start = time.perf_counter()
        done = subprocess.run(command, check=True, capture_output=True, text=True)
        wall = time.perf_counter() - start
        sweep_cpu = children_cpu() - cpu
        ended = time.time()
        for line in done.stdout.splitlines():
            if line.startswith("cohort "):
                print(f"  {line}")
        spans = session_spans(out)
        analysis = analysis_seconds(out / "cohort_1", sizes)
    sessions = args.cohorts * max(sizes)
    print(
        f"power {args.sizes} × {args.cohorts} cohorts ({sessions} sessions, {args.workers} "
        f"workers): {wall:.1f} s = {wall / unit:.1f}× one session"
    )
    cores = min(args.workers, os.cpu_count() or 1)
    print(
        f"  CPU {sweep_cpu:.0f} s = {sweep_cpu / unit_cpu:.1f}× one session's; on {cores} idle "
        f"cores that is {sweep_cpu / cores / unit_cpu:.1f}× one session's wall time (the "
        "ratio a shared machine's load does not move)"
    )
    if len(spans) == sessions:
        busy = sum(e - s for s, e in spans)
        first, last = min(s for s, _ in spans), max(e for _, e in spans)
        startup, tail = first - began, ended - last
        idle = args.workers * (last - first) - busy
        print(
            f"  start-up {startup:.1f} s; sessions {busy:.0f} s in all, {busy / sessions:.2f} s "
            f"each, {busy / args.workers:.0f} s a worker; workers idle "
            f"{idle / (args.workers * (last - first)):.0%} of the sweep; tail {tail:.1f} s"
        )
    else:
        print(f"  {len(spans)} complete sessions found of {sessions}: no split")
    print(
        f"  the analysis of one cohort at {len(sizes)} sizes {analysis:.2f} s "
        f"(≈ {analysis * args.cohorts:.0f} s of the run, in the driver, beside the workers)"
    )
    print(f"after: {load()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
