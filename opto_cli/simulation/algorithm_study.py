"""Algorithm studies and the noise calibration: the OA against simulated participants, no robot.

Pure Python over the exact OA (`opto_cli.algorithm`, its `stochastic` reading included) and the
simulated participant (`opto_cli.simulation.participant`): no handovers, no files, no clock. The
questions are keyed as a session keys them (`tuning/<parameter>/<comparison>`, `evaluation/<trial>`)
and the evaluation's trials are built as the session builds them, so a simulated participant answers
here exactly as in `opto run --simulated` with the same seed (a failed handover aside, whose pair is
shown again and answered the same).

- `run_study`: per reading, parameter and person: comparisons, the tuned value, its distance
  from the person's ideal in steps; `summarise` turns that into the study's table.
- `identification`, `calibration_table` and `calibrate`: how often a simulated participant names
  their tuned handover in the evaluation, against the paper's scores (Section V-C).

Both run in chunks of people that a `opto_cli.simulation.engine.Pool` (processes or Ray tasks) can
take.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import as_completed
from dataclasses import dataclass, replace
from decimal import Decimal
from typing import TYPE_CHECKING, Any, Literal

from opto_cli import algorithm
from opto_cli.algorithm import stochastic
from opto_cli.algorithm.stochastic_settings import Settings
from opto_cli.errors import OptoError
from opto_cli.protocol import Parameter, Protocol
from opto_cli.session.plan import Trial, evaluation_trials
from opto_cli.simulation.engine import Pool, ProcessPool, process_pool
from opto_cli.simulation.participant import SimulatedParticipant, draw, seed_for
from opto_cli.simulation.population import Population

if TYPE_CHECKING:  # pandas is imported where a frame is made: a worker's chunk needs none
    import pandas as pd

STOCHASTIC = "stochastic"
"""The study's name for: the `[oa.stochastic]` group tuned together, the rest sequentially."""

PAPER_IDENTIFICATION: Mapping[str, float] = {"v_max": 0.75, "f_min": 0.58, "x": 0.53}
"""Share of evaluation trials in which the paper's participants named their own handover
(Section V-C: speed 0.75, force 0.58, location 0.53; the location trial moves x)."""

SECONDS_PER_COMPARISON = 50.0
"""Section IV-D: "Each extra trial adds approximately 50 seconds to the tuning phase"."""

PopulationKind = Literal["protocol", "uniform"]


def study_readings() -> tuple[str, ...]:
    """Every reading the algorithm study can run: the OA's single-parameter ones and stochastic."""
    return (*algorithm.READINGS, *algorithm.GROUP_READINGS)


def check_readings(readings: Sequence[str]) -> tuple[str, ...]:
    """The readings, validated (OptoError naming the unknown one and the known ones)."""
    known = study_readings()
    if not readings:
        raise OptoError(f"no reading given; expected some of: {', '.join(known)}")
    for r in readings:
        if r not in known:
            raise OptoError(f"unknown reading {r!r}; expected some of: {', '.join(known)}")
    return tuple(dict.fromkeys(readings))


# --- one person -------------------------------------------------------------------------------


def tune(
    protocol: Protocol, person: SimulatedParticipant, name: str, reading: str
) -> algorithm.State:
    """One parameter tuned by the OA under `reading`, the person answering every pair."""
    state = algorithm.start(protocol.spec(name, reading))
    while not state.done:
        o1, o2 = state.pair
        key = f"tuning/{name}/{state.comparisons + 1}"
        state = state.choose(person.choose(name, o1, o2, key))
    return state


def tune_group(
    protocol: Protocol, person: SimulatedParticipant, settings: Settings
) -> stochastic.State:
    """The stochastic group tuned together, the person comparing reference and new option."""
    spec = protocol.stochastic_spec(f"{person.seed}/{settings.label}", settings)
    state = stochastic.start(spec)
    while not state.done:
        ref, new = state.pair
        key = f"tuning/{settings.label}/{state.comparisons + 1}"
        state = state.choose(person.choose_many(ref, new, key))
    return state


def identify(person: SimulatedParticipant, trial: Trial, recognition: float | None = None) -> bool:
    """Whether the person names the tuned handover of `trial` as their own (judging with the
    recognition noise `recognition`, default theirs)."""
    answer = person.identify(
        trial.parameter,
        trial.tuned_value,
        trial.moved_value,
        trial.tuned_slot,
        f"evaluation/{trial.number}",
        recognition,
    )
    return answer == trial.tuned_slot


def nearest_distance(param: Parameter, ideal: float) -> float:
    """Distance in steps from `ideal` to the nearest value the OA can show (grid or midpoint)."""
    return min(abs(v - ideal) for v in _shown(param)) / float(param.step)


_SHOWN: dict[tuple[Decimal, Decimal, Decimal], tuple[float, ...]] = {}
"""The values the OA can show for a range (min, step, max), each worked out once a process."""


def _shown(param: Parameter) -> tuple[float, ...]:
    key = (param.minimum, param.step, param.maximum)
    if key not in _SHOWN:
        _SHOWN[key] = tuple(float(v) for v in (*param.grid(), param.midpoint))
    return _SHOWN[key]


# --- the algorithm study ---------------------------------------------------------------------


@dataclass(frozen=True)
class StudyConfig:
    """What an algorithm study runs: readings, how many people, and who they are."""

    readings: tuple[str, ...]
    participants: int
    seed: int = 1
    noise: float = 1.0  # multiplies the protocol's fitted noise; 0 = perfectly consistent
    population: PopulationKind = "protocol"
    no_preference: bool | None = None  # answer 0 inside the threshold (None: the protocol's)

    def __post_init__(self) -> None:
        check_readings(self.readings)
        if self.participants < 1:
            raise OptoError(f"participants must be at least 1, got {self.participants}")
        if not (self.noise >= 0 and math.isfinite(self.noise)):
            raise OptoError(f"noise must be a finite number ≥ 0, got {self.noise}")
        if self.population not in ("protocol", "uniform"):
            raise OptoError(f"population must be protocol or uniform, got {self.population!r}")


def study_population(protocol: Protocol, config: StudyConfig) -> Population:
    pop = protocol.population.with_noise(config.noise)
    if config.no_preference is not None:
        pop = replace(pop, no_preference=config.no_preference)
    return pop.with_uniform_ideals() if config.population == "uniform" else pop


def simulate_person(
    protocol: Protocol,
    pop: Population,
    index: int,
    config: StudyConfig,
    settings: Settings,
) -> list[dict[str, Any]]:
    """Rows (one per reading and parameter) for the `index`-th simulated person of the study."""
    person = draw(protocol, seed_for(config.seed, index), pop)
    rows: list[dict[str, Any]] = []
    for reading in config.readings:
        results: dict[str, tuple[Decimal, int, str, str]] = {}
        zeros: dict[str, int] = {}  # no-preference answers per parameter
        base = protocol.reading if reading == STOCHASTIC else reading
        for name in protocol.order:
            if reading == STOCHASTIC and name in settings.group:
                if settings.label not in results:
                    group = tune_group(protocol, person, settings)
                    for member, value in group.result.items():
                        results[member] = (
                            value,
                            group.comparisons,
                            settings.label,
                            str(group.stop_reason),
                        )
                    results[settings.label] = (Decimal(0), group.comparisons, "", "")
                continue
            state = tune(protocol, person, name, base)
            results[name] = (state.result, state.comparisons, name, str(state.stop_reason))
            zeros[name] = state.choices.count(0)
        for name in protocol.order:
            if name not in results:  # a group member outside the tuning order
                continue
            value, comparisons, unit, stop = results[name]
            param = protocol.parameters[name]
            ideal = person.ideal[name]
            distance = person.distance(name, value)
            rows.append(
                {
                    "participant": index,
                    "seed": person.seed,
                    "reading": reading,
                    "parameter": name,
                    "unit": unit,
                    "ideal": ideal,
                    "result": str(value),
                    "comparisons": comparisons,
                    "no_preference": zeros.get(name, 0),
                    "stop_reason": stop,
                    "distance": distance,
                    "nearest": distance <= nearest_distance(param, ideal) + 1e-9,
                    "within_one": distance <= 1.0 + 1e-9,
                }
            )
    return rows


def _chunk(
    protocol: Protocol, config: StudyConfig, indices: range
) -> tuple[int, list[dict[str, Any]]]:
    pop = study_population(protocol, config)
    settings = protocol.stochastic
    rows: list[dict[str, Any]] = []
    for i in indices:
        rows.extend(simulate_person(protocol, pop, i, config, settings))
    return len(indices), rows


def _chunks(n: int, workers: int) -> list[range]:
    size = max(100, min(500, n // (max(workers, 1) * 4)))  # small studies stay in-process
    return [range(i, min(i + size, n)) for i in range(0, n, size)]


def people_chunks(n: int, workers: int, least: int) -> list[range]:
    """People 0 … n-1 in runs of at least `least`, about two a worker: a pool's tasks."""
    size = max(least, math.ceil(n / (workers * 2)))
    return [range(i, min(i + size, n)) for i in range(0, n, size)]


def processes(participants: int, workers: int) -> int:
    """How many processes `run_study` uses: one for small studies, else up to `workers`."""
    return 1 if workers <= 1 else min(workers, len(_chunks(participants, workers)))


def run_study(
    protocol: Protocol,
    config: StudyConfig,
    *,
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
    pool: Pool | None = None,
) -> pd.DataFrame:
    """One row per person, reading and parameter (see `simulate_person`), in person order.

    With `workers` > 1 the people are split over processes, or with `pool` (e.g. a Ray pool,
    `opto_cli.simulation.engine`) over its workers, one task per chunk of people; the rows are the
    same either way, since each person depends only on the study's seed and their index.
    `progress(k)` is told each time k more people are done.
    """
    import pandas as pd

    if pool is not None:
        chunks = _chunks(config.participants, pool.workers)
        parts = pool.map(
            _chunk,
            [(protocol, config, c) for c in chunks],
            on_done=lambda _i, part: progress(part[0]) if progress else None,
        )
        return pd.DataFrame([row for _, part in parts for row in part])
    chunks = _chunks(config.participants, workers)
    rows: list[dict[str, Any]] = []
    if processes(config.participants, workers) == 1:
        for chunk in chunks:
            done, part = _chunk(protocol, config, chunk)
            rows.extend(part)
            if progress:
                progress(done)
    else:
        by_chunk: dict[int, list[dict[str, Any]]] = {}
        with process_pool(processes(config.participants, workers)) as executor:
            futures = {
                executor.submit(_chunk, protocol, config, c): i for i, c in enumerate(chunks)
            }
            for future in as_completed(futures):
                done, part = future.result()
                by_chunk[futures[future]] = part
                if progress:
                    progress(done)
        for i in range(len(chunks)):
            rows.extend(by_chunk[i])
    return pd.DataFrame(rows)


def default_workers() -> int:
    return max(1, os.cpu_count() or 1)


SUMMARY_COLUMNS = (
    "reading",
    "parameter",
    "comparisons_mean",
    "comparisons_sd",
    "comparisons_min",
    "comparisons_max",
    "distance_mean",
    "nearest_share",
    "within_one_share",
    "seconds_mean",
    "n",
)


def summarise(runs: pd.DataFrame) -> pd.DataFrame:
    """The study's table: per reading, per parameter (and group) and in total.

    comparisons: mean, SD (sample), min and max per person; distance: mean distance of the tuned
    value from the ideal in steps; nearest: share tuned to the OA value nearest the ideal (or
    nearer); within_one: share within one step; seconds: comparisons × 50 s. A stochastic
    group's comparisons appear on the group's row (its members' rows leave them empty); the
    total row adds each person's comparisons over the tuning units.
    """
    import pandas as pd

    out: list[dict[str, Any]] = []
    for reading, runs_r in runs.groupby("reading", sort=False):
        order = list(dict.fromkeys(runs_r["parameter"]))
        units = runs_r.drop_duplicates(["participant", "unit"])
        for name in order:
            rows = runs_r[runs_r["parameter"] == name]
            unit = rows["unit"].iloc[0]
            grouped = unit != name
            out.append(_summary_row(reading, name, None if grouped else rows, rows))
            if grouped and name == _last_member(order, rows, runs_r, unit):
                members = runs_r[runs_r["unit"] == unit]
                group_units = units[units["unit"] == unit]
                out.append(_summary_row(reading, unit, group_units, members))
        per_person = units.groupby("participant")["comparisons"].sum().to_frame()
        out.append(_summary_row(reading, "total", per_person, runs_r))
    return pd.DataFrame(out, columns=list(SUMMARY_COLUMNS))


def _last_member(order: list[str], rows: pd.DataFrame, runs_r: pd.DataFrame, unit: str) -> str:
    members = [n for n in order if runs_r.loc[runs_r["parameter"] == n, "unit"].iloc[0] == unit]
    return members[-1]


def _summary_row(
    reading: Any, name: str, counts: pd.DataFrame | None, rows: pd.DataFrame
) -> dict[str, Any]:
    row: dict[str, Any] = {"reading": reading, "parameter": name}
    if counts is not None:
        c = counts["comparisons"].astype(float)
        row |= {
            "comparisons_mean": c.mean(),
            "comparisons_sd": c.std(ddof=1) if len(c) > 1 else 0.0,
            "comparisons_min": int(c.min()),
            "comparisons_max": int(c.max()),
            "seconds_mean": c.mean() * SECONDS_PER_COMPARISON,
        }
    row |= {
        "distance_mean": rows["distance"].mean(),
        "nearest_share": rows["nearest"].mean(),
        "within_one_share": rows["within_one"].mean(),
        "n": int(rows["participant"].nunique()),
    }
    return row


def run_no_preference_study(
    protocol: Protocol,
    config: StudyConfig,
    *,
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
    pool: Pool | None = None,
) -> pd.DataFrame:
    """The study run twice on the same people, the no-preference switch off then on
    (`compare_no_preference`'s table); `progress` counts both runs' people. With `workers`
    > 1 both runs share one pool of processes (as many, and the same chunks, as `run_study`)."""
    if pool is None and processes(config.participants, workers) > 1:
        with process_pool(processes(config.participants, workers)) as executor:
            shared = ProcessPool(executor, workers)
            return run_no_preference_study(protocol, config, progress=progress, pool=shared)
    runs = [
        run_study(
            protocol,
            replace(config, no_preference=on),
            workers=workers,
            progress=progress,
            pool=pool,
        )
        for on in (False, True)
    ]
    return compare_no_preference(runs[0], runs[1])


NO_PREFERENCE_COLUMNS = (
    "reading",
    "parameter",
    "comparisons_forced",
    "comparisons_forced_sd",
    "comparisons_allowed",
    "comparisons_allowed_sd",
    "distance_forced",
    "distance_allowed",
    "within_one_forced",
    "within_one_allowed",
    "no_preference_mean",
    "n",
)


def compare_no_preference(forced: pd.DataFrame, allowed: pd.DataFrame) -> pd.DataFrame:
    """What allowing no preference does: the same people (seeds) run without the answer
    (`forced`: a pair inside the threshold keeps option 1) and with it (`allowed`: they answer
    0), per reading and parameter and in total (`summarise`'s rows): comparisons (mean, SD per
    person), the mean distance from the ideal in steps, the share within one step, and the
    mean number of 0 answers per person."""
    import pandas as pd

    a, b = summarise(forced), summarise(allowed)
    keys = ["reading", "parameter"]
    merged = a.merge(b, on=keys, suffixes=("_forced", "_allowed"), validate="one_to_one")
    per_parameter = allowed.groupby(keys, sort=False)["no_preference"].mean()
    per_person = allowed.groupby(["reading", "participant"], sort=False)["no_preference"].sum()
    totals = per_person.groupby(level="reading", sort=False).mean().to_dict()
    by_parameter = per_parameter.to_dict()
    zeros = [
        float(totals[reading] if name == "total" else by_parameter.get((reading, name), 0.0))
        for reading, name in zip(merged["reading"], merged["parameter"], strict=True)
    ]
    out = pd.DataFrame(
        {
            "reading": merged["reading"],
            "parameter": merged["parameter"],
            "comparisons_forced": merged["comparisons_mean_forced"],
            "comparisons_forced_sd": merged["comparisons_sd_forced"],
            "comparisons_allowed": merged["comparisons_mean_allowed"],
            "comparisons_allowed_sd": merged["comparisons_sd_allowed"],
            "distance_forced": merged["distance_mean_forced"],
            "distance_allowed": merged["distance_mean_allowed"],
            "within_one_forced": merged["within_one_share_forced"],
            "within_one_allowed": merged["within_one_share_allowed"],
            "no_preference_mean": zeros,
            "n": merged["n_allowed"],
        }
    )
    return out.loc[:, list(NO_PREFERENCE_COLUMNS)]


# --- calibration -------------------------------------------------------------------------------


@dataclass(frozen=True)
class CalibrationRow:
    """One evaluated parameter: the paper's score, the simulated one, over n trials, at sigma."""

    parameter: str
    target: float
    simulated: float
    n: int
    sigma: float


def identification(
    protocol: Protocol,
    parameter: str,
    sigma: float,
    participants: int,
    seed: int,
    pop: Population | None = None,
    pool: Pool | None = None,
) -> tuple[float, int]:
    """(share correct, trials) of the evaluation trials of `parameter` at noise `sigma`.

    Each simulated person tunes `parameter` under the protocol's reading, then judges every
    evaluation trial of it; only that parameter's noise and tuning matter to those trials.
    The same people (seeds) for every sigma, so the share changes smoothly with sigma. With
    `pool` the people are split into chunks, one task each; the counts are the same.
    """
    return evaluated(protocol, parameter, participants, seed, pop, pool).share(sigma)


@dataclass(frozen=True)
class Evaluated:
    """Simulated people who tuned one parameter, each with the evaluation trials of it: what
    `identification` scores at any recognition noise. The tuning never hears that noise, so a
    calibration tunes its people once and judges their trials again at every sigma it tries."""

    parameter: str
    people: tuple[tuple[SimulatedParticipant, tuple[Trial, ...]], ...]

    def share(self, sigma: float) -> tuple[float, int]:
        """(share correct, trials) with the recognition noise of `parameter` at `sigma`."""
        correct = total = 0
        for person, trials in self.people:
            for trial in trials:
                correct += identify(person, trial, sigma)
                total += 1
        return (correct / total if total else math.nan), total


def evaluated(
    protocol: Protocol,
    parameter: str,
    participants: int,
    seed: int,
    pop: Population | None = None,
    pool: Pool | None = None,
) -> Evaluated:
    """`participants` people of `seed` drawn from `pop` (default the protocol's), each having
    tuned `parameter`, with their evaluation trials of it; with `pool` in chunks, a task each."""
    base = pop or protocol.population
    if pool is None:
        people = _evaluated(protocol, parameter, seed, base, range(participants))
    else:
        chunks = people_chunks(participants, pool.workers, 50)
        parts = pool.map(_evaluated, [(protocol, parameter, seed, base, c) for c in chunks])
        people = [p for part in parts for p in part]
    return Evaluated(parameter, tuple(people))


def _evaluated(
    protocol: Protocol, parameter: str, seed: int, pop: Population, indices: range
) -> list[tuple[SimulatedParticipant, tuple[Trial, ...]]]:
    out = []
    for i in indices:
        person = draw(protocol, seed_for(seed, i), pop)
        tuned = tune(protocol, person, parameter, protocol.reading).result
        values = {**protocol.practice_values(), parameter: tuned}
        trials = evaluation_trials(protocol, values, person.seed)
        out.append((person, tuple(t for t in trials if t.parameter == parameter)))
    return out


def calibration_targets(protocol: Protocol) -> dict[str, float]:
    """The paper's scores for the parameters this protocol's evaluation moves."""
    moved = {t.parameter for t in protocol.evaluation.trials}
    return {name: t for name, t in PAPER_IDENTIFICATION.items() if name in moved}


def calibration_table(
    protocol: Protocol, participants: int = 2000, seed: int = 2, pool: Pool | None = None
) -> list[CalibrationRow]:
    """The protocol's noise as it stands: simulated identification against the paper's."""
    pop = protocol.population
    rows = []
    for name, target in calibration_targets(protocol).items():
        sigma = pop.recognition_noise[name]
        share, n = identification(protocol, name, sigma, participants, seed, pop, pool)
        rows.append(CalibrationRow(name, target, share, n, sigma))
    return rows


def calibrate(
    protocol: Protocol,
    participants: int = 10000,
    seed: int = 1,
    *,
    sigma_max: float = 40.0,
    tolerance: float = 0.005,
    progress: Callable[[str, float, float], None] | None = None,
    pool: Pool | None = None,
) -> list[CalibrationRow]:
    """Per evaluated parameter, the noise (steps, 2 decimals) whose share meets the paper's.

    Bisection on sigma, the people tuned once per parameter (`evaluated`): the share falls
    from near 1 at zero noise toward chance as the noise grows. OptoError when a target is out
    of reach (above the zero-noise share, or at or below the share at `sigma_max`).
    `progress(parameter, sigma, share)` sees every evaluation.
    """
    pop = protocol.population
    rows = []
    for name, target in calibration_targets(protocol).items():
        people = evaluated(protocol, name, participants, seed, pop, pool)

        def share_at(sigma: float, name: str = name, people: Evaluated = people) -> float:
            share, _ = people.share(sigma)
            if progress:
                progress(name, sigma, share)
            return share

        lo, hi = 0.0, sigma_max
        s_lo, s_hi = share_at(lo), share_at(hi)
        if not s_hi < target <= s_lo:
            raise OptoError(
                f"{name}: target {target} is outside what the noise can reach "
                f"({s_hi:.3f} at sigma {hi} to {s_lo:.3f} at zero noise)"
            )
        while hi - lo > tolerance:
            mid = (lo + hi) / 2
            if share_at(mid) >= target:
                lo = mid
            else:
                hi = mid
        sigma = round((lo + hi) / 2, 2)
        share, n = people.share(sigma)
        rows.append(CalibrationRow(name, target, share, n, sigma))
    return rows


def noise_for_protocol(rows: Sequence[CalibrationRow], protocol: Protocol) -> dict[str, float]:
    """[participant.recognition] from a calibration: y and z take x's (the evaluation never
    moves them)."""
    found = {r.parameter: r.sigma for r in rows}
    out = {}
    for name in protocol.parameters:
        if name in found:
            out[name] = found[name]
        elif name in ("y", "z") and "x" in found:
            out[name] = found["x"]
        else:
            out[name] = protocol.population.recognition_noise[name]
    return out
