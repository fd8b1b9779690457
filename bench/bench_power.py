"""The power sweep against one session: `opto simulate power` in wall time, as a multiple of one
`opto run --simulated` session measured in the same run (issue 22 asks for 3 sizes × 10
cohorts within 60× on 2 cores).

    .venv/bin/python bench/bench_power.py [--sizes 10,20,30] [--cohorts 10] [--workers 2]
        [--sessions 3]

Both are the real commands in fresh processes (start-up, pybullet's scene and the writes
included): first `--sessions` single sessions (`opto run --participant B01 --simulated --seed
S`), their median the unit; then the power run into a temporary folder. Cohorts are nested, so
the power run simulates cohorts × max(sizes) sessions (300 for the issue's sweep, not the 600 of
3 sizes × 10 cohorts run apart) and analyses each cohort once per size. Where the time goes:
the command's own lines give each cohort's end, and this script times the analysis of one
cohort at every size after the run (`power.outcomes` on each nested subset) to split sessions
from analysis.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

OPTO = [sys.executable, "-c", "from opto_cli.cli import run; run()"]


def one_session(seed: int) -> float:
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
        start = time.perf_counter()
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
        return time.perf_counter() - start


def analysis_seconds(folder: Path, sizes: list[int]) -> float:
    from opto_cli import power
    from opto_cli.analysis.load import load_study

    start = time.perf_counter()
    study = load_study(folder)
    ids = study.participants
    for n in sizes:
        power.outcomes(power.subset(study, ids[:n]), 0.05)
    return time.perf_counter() - start


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sizes", default="10,20,30")
    parser.add_argument("--cohorts", type=int, default=10)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--sessions", type=int, default=3)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    sizes = sorted({int(s) for s in args.sizes.split(",")})

    singles = [one_session(args.seed + i) for i in range(args.sessions)]
    unit = statistics.median(singles)
    print(
        f"one session (opto run --simulated): median {unit:.2f} s of "
        f"{', '.join(f'{s:.2f}' for s in singles)}"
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
        start = time.perf_counter()
        done = subprocess.run(command, check=True, capture_output=True, text=True)
        wall = time.perf_counter() - start
        for line in done.stdout.splitlines():
            if line.startswith("cohort "):
                print(f"  {line}")
        analysis = analysis_seconds(out / "cohort_1", sizes)
    sessions = args.cohorts * max(sizes)
    print(
        f"power {args.sizes} × {args.cohorts} cohorts ({sessions} sessions, {args.workers} "
        f"workers): {wall:.1f} s = {wall / unit:.0f}× one session; {wall / sessions:.2f} s a "
        f"session; the analysis of one cohort at {len(sizes)} sizes {analysis:.2f} s "
        f"(≈ {analysis * args.cohorts:.0f} s of the run)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
