"""Regenerate the committed analysis examples in docs/ (`make docs`).

Writes a synthetic 30-person study (`opto_cli.testing.synthetic.write_study`, seed 2026, with
questionnaires) into a temporary folder, runs `opto analyze data --out results --participant
P01` on it through the CLI, and writes:

- docs/analysis_tuned.png, analysis_paths.png, analysis_evaluation.png,
  analysis_fluency.png, analysis_paths_P01.png: the run's figures;
- docs/analyze_example.txt: what the command printed, trimmed to four of its sections.

Synthetic participants, not study data: these show what the analysis draws and prints.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.protocol import load_protocol
from opto_cli.questionnaire import load_instruments
from opto_cli.testing.synthetic import write_study

DOCS = Path(__file__).resolve().parent
PARTICIPANTS = 30
SEED = 2026
PARTICIPANT = "P01"
FIGURES = {
    "tuned_values.png": "analysis_tuned.png",
    "tuning_paths.png": "analysis_paths.png",
    f"tuning_paths_{PARTICIPANT}.png": f"analysis_paths_{PARTICIPANT}.png",
    "evaluation.png": "analysis_evaluation.png",
    "fluency.png": "analysis_fluency.png",
}
SECTIONS = (
    "Data",
    "Tuned values against the range's midpoint",
    "Evaluation: naming one's own handover",
    "Fluency before",
)
"""The sections kept in analyze_example.txt (by the start of their title)."""

HEADER = (
    f"$ opto analyze data/ --out results/ --participant {PARTICIPANT}\n"
    f"(data/: {PARTICIPANTS} synthetic participants, not study data: "
    "opto_cli.testing.synthetic.write_study(\n"
    f" Path('data'), load_protocol(), {PARTICIPANTS}, seed={SEED}, "
    "instruments=load_instruments()); trimmed to\n"
    " four of its {total} sections. docs/analysis_*.png are the same run's figures; "
    "regenerate\n all with `make docs` (docs/make_docs.py).)\n"
)


def trim(output: str) -> tuple[str, int]:
    """The kept sections of the printed output (blank-line separated), and how many there were."""
    blocks = [b for b in output.strip("\n").split("\n\n") if b.strip()]
    kept = [b for b in blocks if b.lstrip().startswith(SECTIONS)]
    return "\n\n".join(kept) + "\n", len(blocks)


def main() -> int:
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="opto-docs-") as tmp:
        root = Path(tmp)
        write_study(
            root / "data", load_protocol(), PARTICIPANTS, seed=SEED, instruments=load_instruments()
        )
        here = Path.cwd()
        os.chdir(root)  # so that the output names the folders as a user typed them
        try:
            args = ["analyze", "data/", "--out", "results/", "--participant", PARTICIPANT]
            result = CliRunner().invoke(app, args, env={"COLUMNS": "100"})
        finally:
            os.chdir(here)
        if result.exit_code != 0:
            print(result.output, file=sys.stderr)
            return 1
        for produced, committed in FIGURES.items():
            shutil.copyfile(root / "results" / produced, DOCS / committed)
        text, total = trim(result.stdout)
        (DOCS / "analyze_example.txt").write_text(
            HEADER.format(total=total) + "\n" + text, encoding="utf-8"
        )
    names = ", ".join([*FIGURES.values(), "analyze_example.txt"])
    print(f"wrote docs/: {names} in {time.perf_counter() - started:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
