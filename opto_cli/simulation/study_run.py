"""`opto simulate algorithm` and `opto simulate calibrate` (alone) as library functions.

The robot-free study of `opto_cli.simulation.algorithm_study`, run on the engine asked for (local
processes, or a Ray pool: `opto_cli.simulation.engine`), and what it writes into --out: never over a
user's file of the same name (`opto_cli.outfolder`: checked before anything runs). A folder or file
that cannot be written once the work is done does not lose the work: the result comes back with the
error (`unwritten`), and the command shows the tables first, then the error. The command draws the
tables;
`figures.study` draws study.png from what `study_figure` prepares.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

from opto_cli import outfolder
from opto_cli.errors import OptoError
from opto_cli.protocol import Protocol
from opto_cli.simulation import algorithm_study as study
from opto_cli.simulation.engine import Engine, pool
from opto_cli.simulation.figures import study as study_drawing

if TYPE_CHECKING:
    import numpy.typing as npt

STUDY_FILES = ("study_runs.csv", "study_summary.csv", "study.png")
NO_PREFERENCE_FILE = "no_preference.csv"
CALIBRATION_FILE = "calibration.csv"
"""What these functions write into --out."""


@dataclass(frozen=True)
class StudyRun:
    """An algorithm study that ran: its rows, their summary, and how it ran."""

    runs: pd.DataFrame
    summary: pd.DataFrame
    seconds: float
    processes: int
    """The local processes it ran in (`study.processes`); with Ray see `ray`."""
    ray: str | None
    """The Ray pool's label (`Ray, 8 CPUs`), when it ran on Ray."""
    written: list[Path]
    """The files written into --out (none without it)."""
    unwritten: OptoError | OSError | None
    """Why --out was not written (a folder that cannot be made, a file that cannot be
    written), else None."""


@dataclass(frozen=True)
class NoPreferenceRun:
    """The study run without and with the answer 0 (`study.compare_no_preference`)."""

    table: pd.DataFrame
    seconds: float
    written: Path | None
    unwritten: OptoError | OSError | None
    """As `StudyRun.unwritten`."""


@dataclass(frozen=True)
class Calibration:
    """The noise calibration: a row per parameter, the protocol's noise as it stands (its
    `calibration_table`), and the lines for its [participant.recognition] table."""

    rows: list[study.CalibrationRow]
    now: dict[str, study.CalibrationRow]
    noise: dict[str, float]
    written: Path | None
    unwritten: OptoError | OSError | None
    """As `StudyRun.unwritten`."""


@dataclass(frozen=True)
class StudyFigure:
    """What study.png shows (`figures.study` draws it): per reading, the mean distance from the
    ideal per parameter with the half-width of its 95% interval, and each participant's
    comparisons over every parameter."""

    readings: list[str]
    parameters: list[str]
    means: list[pd.Series[float]]
    halves: list[pd.Series[float]]
    totals: list[npt.NDArray[Any]]
    seconds_per_comparison: float
    title: str


def algorithm_study(
    protocol: Protocol,
    config: study.StudyConfig,
    engine: Engine,
    out: Path | None = None,
    progress: Callable[[int], None] | None = None,
    on_start: Callable[[], None] | None = None,
) -> StudyRun:
    """`config`'s study on `engine`, summarised; with `out`, its rows, summary and figure
    written there (`STUDY_FILES`). `on_start` hears that the checks passed and the study
    begins, `progress(k)` each time k more people are done."""
    if out is not None:
        outfolder.check(out, STUDY_FILES)
    if on_start:
        on_start()
    start = time.perf_counter()
    label = None
    if engine.name == "ray":
        with pool(engine) as ray_pool:
            runs = study.run_study(protocol, config, progress=progress, pool=ray_pool)
            label = ray_pool.label
    else:
        runs = study.run_study(protocol, config, workers=engine.workers, progress=progress)
    seconds = time.perf_counter() - start
    summary = study.summarise(runs)
    written: list[Path] = []
    unwritten = None
    if out is not None:
        try:
            written = _write_study(out, runs, summary, config)
        except (OptoError, OSError) as exc:
            unwritten = exc
    processes = study.processes(config.participants, engine.workers)
    return StudyRun(runs, summary, seconds, processes, label, written, unwritten)


def _write_study(
    out: Path, runs: pd.DataFrame, summary: pd.DataFrame, config: study.StudyConfig
) -> list[Path]:
    with outfolder.Staged(out) as stage:  # in place whole, or not at all
        runs_path, summary_path, figure_path = (stage.folder / name for name in STUDY_FILES)
        runs.to_csv(runs_path, index=False)
        summary.to_csv(summary_path, index=False, float_format="%.4f")
        study_drawing.draw(study_figure(runs, summary, config), figure_path)
        return stage.keep([summary_path, runs_path, figure_path])


def study_figure(
    runs: pd.DataFrame, summary: pd.DataFrame, config: study.StudyConfig
) -> StudyFigure:
    """study.png's content from the study's rows and summary."""
    readings = list(dict.fromkeys(summary["reading"]))
    params = list(dict.fromkeys(runs["parameter"]))
    means, halves, totals = [], [], []
    for reading in readings:
        per = runs[runs["reading"] == reading].groupby("parameter")["distance"]
        means.append(per.mean().reindex(params))
        halves.append((1.96 * per.std(ddof=1) / per.count().pow(0.5)).reindex(params).fillna(0.0))
        r = runs[runs["reading"] == reading].drop_duplicates(["participant", "unit"])
        totals.append(r.groupby("participant")["comparisons"].sum().to_numpy())
    title = (
        f"{config.participants} simulated participants, noise × {config.noise:g}, "
        f"{config.population} ideals, seed {config.seed}"
    )
    return StudyFigure(readings, params, means, halves, totals, study.SECONDS_PER_COMPARISON, title)


def no_preference_study(
    protocol: Protocol,
    config: study.StudyConfig,
    engine: Engine,
    out: Path | None = None,
    progress: Callable[[int], None] | None = None,
    on_start: Callable[[], None] | None = None,
) -> NoPreferenceRun:
    """The same people without and with the answer 0 (`study.run_no_preference_study`); with
    `out`, the comparison written there (`NO_PREFERENCE_FILE`). `on_start` as in
    `algorithm_study`; `progress(k)` counts both runs' people."""
    if out is not None:
        outfolder.check(out, (NO_PREFERENCE_FILE,))
    if on_start:
        on_start()
    start = time.perf_counter()
    if engine.name == "ray":
        with pool(engine) as ray_pool:
            table = study.run_no_preference_study(
                protocol, config, progress=progress, pool=ray_pool
            )
    else:
        table = study.run_no_preference_study(
            protocol, config, workers=engine.workers, progress=progress
        )
    seconds = time.perf_counter() - start
    path, unwritten = None, None
    if out is not None:
        try:
            with outfolder.Staged(out) as stage:  # in place whole, or not at all
                staged = stage.folder / NO_PREFERENCE_FILE
                table.to_csv(staged, index=False, float_format="%.4f")
                (path,) = stage.keep([staged])
        except (OptoError, OSError) as exc:
            path, unwritten = None, exc
    return NoPreferenceRun(table, seconds, path, unwritten)


def calibration(
    protocol: Protocol,
    participants: int,
    seed: int,
    engine: Engine,
    out: Path | None = None,
    progress: Callable[[str, float, float], None] | None = None,
    on_start: Callable[[], None] | None = None,
) -> Calibration:
    """The recognition noise per parameter at which `participants` simulated people name their
    tuned handover as often as the paper's did (`study.calibrate`), on `engine`; with `out`,
    the rows written there (`CALIBRATION_FILE`). `on_start` as in `algorithm_study`;
    `progress(parameter, sigma, share)` sees every evaluation."""
    if out is not None:
        outfolder.check(out, [CALIBRATION_FILE])
    if not study.calibration_targets(protocol):
        raise OptoError(
            "the protocol's evaluation moves none of v_max, f_min or x: nothing to calibrate"
        )
    if on_start:
        on_start()
    with pool(engine) as people:
        rows = study.calibrate(protocol, participants, seed, progress=progress, pool=people)
        now = study.calibration_table(protocol, participants, seed, pool=people)
    noise = study.noise_for_protocol(rows, protocol)
    path, unwritten = None, None
    if out is not None:
        try:
            with outfolder.Staged(out) as stage:  # in place whole, or not at all
                staged = stage.folder / CALIBRATION_FILE
                pd.DataFrame([r.__dict__ for r in rows]).to_csv(staged, index=False)
                (path,) = stage.keep([staged])
        except (OptoError, OSError) as exc:
            path, unwritten = None, exc
    return Calibration(rows, {r.parameter: r for r in now}, noise, path, unwritten)
