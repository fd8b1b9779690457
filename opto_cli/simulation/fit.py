"""The joint fit: the simulated participant's answer model against the paper's Results at once.

`opto simulate calibrate --joint` fits the parts of the answer model
(`opto_cli.simulation.participant`) that decide what a participant answers, by simulation, against
every target those answers decide (paper, section V). Measured without the robot: the OA, the
answers and the evaluation are the robot-free part of a session, and a simulated session answers
exactly as they do here (`opto_cli.simulation.algorithm_study`), so a thousand people cost about a
second.

The loss is stated: the sum over `FIT_TARGETS` of ((simulated − paper) / scale)². A target's
scale is the paper's SD (a mean's term is below 1 exactly when the simulated mean lies inside
the paper's mean ± SD, the band `opto simulate replicate` checks) or, for a share the paper
reports without one, the binomial SD at the paper's count.

The search is a coordinate search over a grid per fitted part (`FIT_PARTS`): from a stated
start (`--start`: the middle of every part's span unless told; the protocol's values only when
told), each part in turn is set to the best of `points` values across its span, with the others
held; then the spans shrink by half around the best values, for `rounds` rounds. The same people
(seeds) are used for every candidate (common random numbers), which makes the loss a step
function of the parts: simplex and gradient methods (scipy's Nelder–Mead, L-BFGS) stop on its
first flat step; a grid does not care. The result is where the search ended, never the file's
values for being there: it depends on the start, the protocol's other parts, the seed, the
number of people, the rounds and the points, all of which the `# fitted` line records, so its
command gives back exactly the values it wrote, on any file.

The loss is flat along some parts: the paper's figures pin a part down only as far as one of
them moves with it. `loss_profiles` measures that (the loss along each part with the others
held at the fitted values; `--profile`), and docs/simulated-studies.md keeps a measured one.

What it does not fit: the robot-side parts (per-handover failure rates, which are the paper's
counts; the reset time and the fluency effects), whose targets need the simulated Sawyer and
are checked by `opto simulate replicate`.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import math
import os
import stat
import statistics
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from opto_cli import outfolder
from opto_cli.caches import BoundedCache
from opto_cli.errors import OptoError
from opto_cli.protocol import Protocol, parse_protocol
from opto_cli.protocol.edit import set_values
from opto_cli.session.plan import Trial, evaluation_trials
from opto_cli.simulation.algorithm_study import identify, people_chunks, tune
from opto_cli.simulation.engine import Engine, Pool, pool
from opto_cli.simulation.participant import SimulatedParticipant, draw, seed_for
from opto_cli.simulation.population import Population
from opto_cli.vocab import PARAMETERS


@dataclass(frozen=True)
class FitTarget:
    """One figure of the paper's Results and the scale its distance is measured in."""

    name: str
    paper: float
    scale: float
    source: str


def _binomial_sd(p: float, n: int) -> float:
    return math.sqrt(p * (1 - p) / n)


FIT_TARGETS: tuple[FitTarget, ...] = (
    FitTarget("comparisons_total_mean", 19.2, 1.5, "V-B: 19.2 ± 1.5 comparisons"),
    FitTarget("comparisons_total_sd", 1.5, 1.5, "V-B: the SD 1.5"),
    FitTarget("comparisons_z_mean", 4.1, 0.9, "V-B: height 4.1 ± 0.9, the most"),
    FitTarget("comparisons_z_sd", 0.9, 0.9, "V-B: the SD 0.9"),
    FitTarget("comparisons_y_mean", 3.2, 0.5, "V-B: side 3.2 ± 0.5, the fewest"),
    FitTarget("comparisons_y_sd", 0.5, 0.5, "V-B: the SD 0.5"),
    FitTarget("evaluation_score_mean", 3.19, 0.92, "V-C: 3.19 ± 0.92 of 5"),
    FitTarget("evaluation_score_sd", 0.92, 0.92, "V-C: the SD 0.92"),
    FitTarget("identified_v_max", 0.75, _binomial_sd(0.75, 60), "V-C: speed 0.75 (60 trials)"),
    FitTarget("identified_f_min", 0.58, _binomial_sd(0.58, 60), "V-C: force 0.58 (60 trials)"),
    FitTarget("identified_x", 0.53, _binomial_sd(0.53, 30), "V-C: location 0.53 (30 trials)"),
    FitTarget("side_centre_share", 22 / 30, _binomial_sd(22 / 30, 30), "V-B: 22 of 30 centre"),
    # 8 of 8: scaled by the binomial SD at the Jeffreys estimate (8.5 / 9), since at 1 it is 0
    FitTarget(
        "side_dominant_share",
        1.0,
        _binomial_sd(8.5 / 9, 8),
        "V-B: the other 8 all the dominant side",
    ),
)


@dataclass(frozen=True)
class FitPart:
    """A fitted part of the answer model: its protocol key, its span and its decimals."""

    name: str
    key: str  # where it lives in the protocol's [participant] tables
    low: float
    high: float
    decimals: int
    tuning: bool = True
    """Whether the tuning hears it (False: the recognition noise, heard in the evaluation only)."""


FIT_PARTS: tuple[FitPart, ...] = (
    FitPart("noise", "participant.noise (every parameter)", 0.0, 2.0, 2),
    FitPart("threshold", "participant.threshold (every parameter)", 0.0, 2.0, 2),
    FitPart("lapse", "participant.choice.lapse", 0.0, 0.1, 3),
    FitPart("recognition_v_max", "participant.recognition.v_max", 0.0, 20.0, 2, tuning=False),
    FitPart(
        "recognition_x", "participant.recognition.x (y and z take it)", 0.0, 20.0, 2, tuning=False
    ),
    FitPart("recognition_f_min", "participant.recognition.f_min", 0.0, 20.0, 2, tuning=False),
    FitPart("p_centre", "participant.ideal.y.p_centre", 0.5, 1.0, 3),
)
PARTS = {p.name: p for p in FIT_PARTS}


def current(pop: Population) -> dict[str, float]:
    """The fitted parts as the population has them (a per-parameter part: its mean)."""
    return {
        "noise": statistics.fmean(pop.noise.values()),
        "threshold": statistics.fmean(pop.thresholds.values()),
        "lapse": pop.lapse,
        "recognition_v_max": pop.recognition_noise["v_max"],
        "recognition_x": pop.recognition_noise["x"],
        "recognition_f_min": pop.recognition_noise["f_min"],
        "p_centre": pop.ideal["y"].p_centre,
    }


def apply(pop: Population, values: Mapping[str, float]) -> Population:
    """The population with the fitted parts set to `values`."""
    recognition = dict(pop.recognition_noise)
    recognition.update(
        v_max=values["recognition_v_max"],
        x=values["recognition_x"],
        y=values["recognition_x"],
        z=values["recognition_x"],
        f_min=values["recognition_f_min"],
    )
    ideal = dict(pop.ideal)
    ideal["y"] = replace(ideal["y"], p_centre=values["p_centre"])
    return replace(
        pop,
        noise=dict.fromkeys(pop.noise, values["noise"]),
        threshold=dict.fromkeys(pop.noise, values["threshold"]),
        lapse=values["lapse"],
        recognition=recognition,
        ideal=ideal,
    )


@dataclass(frozen=True)
class Person:
    """What one simulated person's tuning and evaluation gave, as the targets need it."""

    comparisons: Mapping[str, int]
    correct: Mapping[str, int]  # evaluation trials named right, per moved parameter
    trials: Mapping[str, int]
    centre: bool  # the side tuned to the range's centre (the midpoint)
    dominant: bool  # the side tuned off the centre toward the dominant hand (+y: right)


@dataclass(frozen=True)
class Tuned:
    """One simulated person after tuning: who they are, their comparisons, the evaluation's
    trials of what they tuned, and where the side ended (centre, or the dominant hand's)."""

    person: SimulatedParticipant
    comparisons: Mapping[str, int]
    trials: tuple[Trial, ...]
    centre: bool
    dominant: bool


def _tuned(protocol: Protocol, pop: Population, seed: int, indices: range) -> list[Tuned]:
    mid_y = protocol.parameters["y"].midpoint if "y" in protocol.parameters else None
    out = []
    for i in indices:
        person = draw(protocol, seed_for(seed, i), pop)
        states = {name: tune(protocol, person, name, protocol.reading) for name in protocol.order}
        tuned = {**protocol.practice_values(), **{n: s.result for n, s in states.items()}}
        trials = tuple(evaluation_trials(protocol, tuned, person.seed))
        side = tuned.get("y")
        centre = mid_y is not None and side == mid_y
        toward = 1 if person.dominant == "right" else -1
        dominant = side is not None and not centre and (side - (mid_y or 0)) * toward > 0
        comparisons = {n: s.comparisons for n, s in states.items()}
        out.append(Tuned(person, comparisons, trials, centre, dominant))
    return out


def tunings(
    protocol: Protocol, pop: Population, people: int, seed: int, pool: Pool | None = None
) -> list[Tuned]:
    """`people` people of `seed` drawn from `pop`, each having tuned every parameter; with
    `pool` in chunks, a task each."""
    if pool is None:
        return _tuned(protocol, pop, seed, range(people))
    chunks = people_chunks(people, pool.workers, 100)
    parts = pool.map(_tuned, [(protocol, pop, seed, c) for c in chunks])
    return [p for part in parts for p in part]


def judged(everyone: Sequence[Tuned], pop: Population) -> list[Person]:
    """The people's evaluations judged with `pop`'s recognition noise (the tuning never
    hears it: `tunings` of a population that differs from `pop` in it alone give the same)."""
    recognition = pop.recognition_noise
    out = []
    for t in everyone:
        correct: dict[str, int] = {}
        trials: dict[str, int] = {}
        for trial in t.trials:
            name = trial.parameter
            trials[name] = trials.get(name, 0) + 1
            correct[name] = correct.get(name, 0) + identify(t.person, trial, recognition[name])
        out.append(Person(t.comparisons, correct, trials, t.centre, t.dominant))
    return out


def measure(
    protocol: Protocol, pop: Population, people: int, seed: int, pool: Pool | None = None
) -> dict[str, float]:
    """Every fit target's simulated figure for `people` people drawn from `pop`."""
    return figures(judged(tunings(protocol, pop, people, seed, pool), pop))


KEPT_TUNINGS = 4
"""How many sets of tuned people `Measure` keeps: the search's best is often not the values it
tuned last (a part's candidates tried after it), and the next part starts from the best."""


class Measure:
    """`measure` of the protocol's population with fitted parts set to values, for many values
    on the same people (`people` of `seed`): values that differ only in parts the tuning never
    hears (`FitPart.tuning`) reuse the people tuned for them, kept for the last `KEPT_TUNINGS`
    values of the parts it hears."""

    def __init__(self, protocol: Protocol, people: int, seed: int, pool: Pool | None) -> None:
        self.protocol, self.people, self.seed, self.pool = protocol, people, seed, pool
        self._tuned: BoundedCache[tuple[float, ...], list[Tuned]] = BoundedCache(KEPT_TUNINGS)

    def __call__(self, values: Mapping[str, float]) -> dict[str, float]:
        pop = apply(self.protocol.population, values)
        key = tuple(values[p.name] for p in FIT_PARTS if p.tuning)
        tuned = self._tuned.lookup(key)
        if tuned is None:
            tuned = self._tuned[key] = tunings(
                self.protocol, pop, self.people, self.seed, self.pool
            )
        return figures(judged(tuned, pop))


def figures(everyone: Sequence[Person]) -> dict[str, float]:
    """The targets' figures from the people (sample SDs, shares of trials)."""

    def mean_sd(values: list[float]) -> tuple[float, float]:
        sd = statistics.stdev(values) if len(values) > 1 else 0.0
        return statistics.fmean(values), sd

    out: dict[str, float] = {}
    series = {
        "comparisons_total": [float(sum(p.comparisons.values())) for p in everyone],
        "comparisons_z": [float(p.comparisons.get("z", 0)) for p in everyone],
        "comparisons_y": [float(p.comparisons.get("y", 0)) for p in everyone],
        "evaluation_score": [float(sum(p.correct.values())) for p in everyone],
    }
    for name, values in series.items():
        out[f"{name}_mean"], out[f"{name}_sd"] = mean_sd(values)
    for name in ("v_max", "f_min", "x"):
        trials = sum(p.trials.get(name, 0) for p in everyone)
        right = sum(p.correct.get(name, 0) for p in everyone)
        out[f"identified_{name}"] = right / trials if trials else math.nan
    out["side_centre_share"] = sum(p.centre for p in everyone) / len(everyone)
    off = [p for p in everyone if not p.centre]
    out["side_dominant_share"] = sum(p.dominant for p in off) / len(off) if off else math.nan
    return out


def terms(figures: Mapping[str, float]) -> dict[str, float]:
    """Each target's term of the loss, ((simulated − paper) / scale)²; NaN where unmeasured."""
    return {t.name: ((figures[t.name] - t.paper) / t.scale) ** 2 for t in FIT_TARGETS}


def loss(figures: Mapping[str, float]) -> float:
    """The fit's loss: the sum of the measured targets' terms."""
    return sum(v for v in terms(figures).values() if not math.isnan(v))


@dataclass(frozen=True)
class FitResult:
    """What the fit gives: the values where the search ended, their figures and loss; the
    protocol's values (the `start_*` fields, shown as "before") with theirs; and what the search
    was: where it started, the seed and number of its people, its rounds and points."""

    values: Mapping[str, float]
    figures: Mapping[str, float]
    loss: float
    start_values: Mapping[str, float]
    start_figures: Mapping[str, float]
    start_loss: float
    evaluations: int
    people: int
    seed: int
    rounds: int
    points: int = 9
    search_start: Mapping[str, float] | None = None
    """Where the search started (every part); None: the middle of every part's span."""


def middle() -> dict[str, float]:
    """The middle of every part's span, at the part's decimals: the search's default start."""
    return {p.name: round((p.low + p.high) / 2, p.decimals) for p in FIT_PARTS}


def check_start(values: Mapping[str, float]) -> dict[str, float]:
    """A start given by value (`--start NAME=VALUE,…`), checked: known parts inside their spans,
    at the part's decimals; parts not named start mid-span."""
    out = middle()
    for name, value in values.items():
        part = PARTS.get(name)
        if part is None:
            raise OptoError(
                f"unknown fit part {name!r}", hint=f"Parts: {', '.join(p.name for p in FIT_PARTS)}"
            )
        if not part.low <= value <= part.high or round(value, part.decimals) != value:
            raise OptoError(
                f"--start {name}={value:g}: a start lies in the part's span {part.low:g}–"
                f"{part.high:g}, at most {part.decimals} decimals"
            )
        out[name] = value
    return out


def fit(
    protocol: Protocol,
    people: int = 1000,
    seed: int = 1,
    *,
    parts: Sequence[str] | None = None,
    rounds: int = 3,
    points: int = 9,
    start: Mapping[str, float] | None = None,
    pool: Pool | None = None,
    progress: Callable[[str, float, float], None] | None = None,
) -> FitResult:
    """The coordinate search (module docstring) from `start` (default: mid-span); the protocol's
    values are measured beside it, never searched from unless given as `start`.

    `parts` limits which parts move (default: all of `FIT_PARTS`; the others stay at the
    protocol's values); `progress(part, value, loss)` sees every candidate tried.
    """
    missing = [n for n in PARAMETERS if n not in protocol.parameters]  # the paper's five
    if missing:
        raise OptoError(
            f"the joint fit is against the paper's Results, which need its parameters; "
            f"this protocol has no {', '.join(missing)}",
            hint="Use opto simulate calibrate without --joint (the evaluation scores alone).",
        )
    chosen = list(parts) if parts is not None else [p.name for p in FIT_PARTS]
    for name in chosen:
        if name not in PARTS:
            raise OptoError(
                f"unknown fit part {name!r}", hint=f"Parts: {', '.join(p.name for p in FIT_PARTS)}"
            )
    if rounds < 1 or points < 2:
        raise OptoError("a fit needs at least 1 round and 2 points per part")
    origin = check_start(start or {})
    base = protocol.population
    measured = Measure(protocol, people, seed, pool)
    evaluations = 0
    cache: dict[tuple[float, ...], tuple[dict[str, float], float]] = {}

    def evaluate(values: Mapping[str, float]) -> tuple[dict[str, float], float]:
        nonlocal evaluations
        key = tuple(values[p.name] for p in FIT_PARTS)
        if key not in cache:
            evaluations += 1
            figs = measured(values)
            cache[key] = (figs, loss(figs))
        return cache[key]

    before = {k: round(v, PARTS[k].decimals) for k, v in current(base).items()}
    before_figs, before_loss = evaluate(before)
    best = {**before, **{name: origin[name] for name in chosen}}
    first = dict(best)
    _, best_loss = evaluate(best)
    spans = {name: PARTS[name].high - PARTS[name].low for name in chosen}
    for _ in range(rounds):
        for name in chosen:
            part = PARTS[name]
            half = spans[name] / 2
            lo = max(part.low, best[name] - half)
            hi = min(part.high, best[name] + half)
            candidates = {
                round(lo + (hi - lo) * k / (points - 1), part.decimals) for k in range(points)
            }
            for value in sorted(candidates):
                trial = {**best, name: value}
                _, trial_loss = evaluate(trial)
                if progress:
                    progress(name, value, trial_loss)
                if trial_loss < best_loss - 1e-12:
                    best, best_loss = trial, trial_loss
            spans[name] /= 2
    figs, _ = evaluate(best)
    return FitResult(
        best,
        figs,
        best_loss,
        before,
        before_figs,
        before_loss,
        evaluations,
        people,
        seed,
        rounds,
        points,
        None if start is None else first,
    )


def protocol_values(values: Mapping[str, float], protocol: Protocol) -> dict[str, dict[str, Any]]:
    """Fitted values as the protocol's tables hold them: {table: {key: value}}."""
    v = values
    names = list(protocol.parameters)
    recognition = {n: v["recognition_x"] for n in names}
    recognition.update(v_max=v["recognition_v_max"], f_min=v["recognition_f_min"])
    return {
        "participant.noise": dict.fromkeys(names, v["noise"]),
        "participant.threshold": dict.fromkeys(names, v["threshold"]),
        "participant.recognition": {n: recognition[n] for n in names},
        "participant.choice": {"lapse": v["lapse"]},
        "participant.ideal.y": {"p_centre": v["p_centre"]},
    }


def start_text(result: FitResult) -> str:
    """The search's start as `--start` takes it: `mid`, or every part's value."""
    if result.search_start is None:
        return "mid"
    return ",".join(f"{p.name}={result.search_start[p.name]:g}" for p in FIT_PARTS)


def parse_start(text: str, protocol: Protocol) -> dict[str, float] | None:
    """`--start`: `mid` (None: every part mid-span), `protocol` (the protocol's own values) or
    `NAME=VALUE,…` (parts not named: mid-span), checked (`check_start`)."""
    if text == "mid":
        return None
    if text == "protocol":
        return {k: round(v, PARTS[k].decimals) for k, v in current(protocol.population).items()}
    values: dict[str, float] = {}
    for item in text.split(","):
        name, sep, value = item.partition("=")
        try:
            number = float(value) if sep else math.nan
        except ValueError:
            number = math.nan
        if not math.isfinite(number):
            raise OptoError(
                f"--start {text!r}: expected mid, protocol or NAME=VALUE,… (a number each)",
                hint="For example --start noise=0.75,lapse=0.008.",
            )
        values[name.strip()] = number
    return check_start(values)


def note(result: FitResult, when: dt.date, source: Path | None = None) -> str:
    """The `# fitted …` line the protocol keeps under each fitted table: the command that
    gives these values again, the search's start, its people (`--participants` people of
    `--seed`), rounds and points recorded; run on the file it wrote or on its input, it gives
    the same values, since the search never starts from the file's values unless told to."""
    if source is not None and source.is_absolute():  # as typed from here, when it is below
        with contextlib.suppress(ValueError):
            source = source.relative_to(Path.cwd())
    given = f" --protocol {source}" if source is not None else ""
    return (
        f"{when.isoformat()}: opto simulate calibrate --joint --participants {result.people} "
        f"--seed {result.seed} --rounds {result.rounds} --points {result.points} "
        f"--start {start_text(result)}{given} (loss {result.loss:.4g})"
    )


PROFILE_POINTS = 21
"""Grid points across each part's span in the profile (`loss_profiles`), the fitted value added."""
PROFILE_RISE = 1.0
"""The profile's region: values whose loss is within this of the fitted loss (one target moved
by its whole scale, a paper's SD)."""
PINNED_SHARE = 0.25
"""A part is pinned down when its region spans at most this share of its span."""


@dataclass(frozen=True)
class Profile:
    """The loss along one part with the others held at the fitted values (`loss_profiles`)."""

    part: str
    fitted: float
    values: tuple[float, ...]
    losses: tuple[float, ...]
    terms: tuple[Mapping[str, float], ...]
    low: float
    """The region: the grid values next to the fitted one whose loss is within PROFILE_RISE of
    the fitted loss, from `low` to `high`."""
    high: float

    @property
    def share(self) -> float:
        """The region's share of the part's span."""
        part = PARTS[self.part]
        return (self.high - self.low) / (part.high - part.low)

    @property
    def pinned(self) -> bool:
        return self.share <= PINNED_SHARE

    def movers(self, count: int = 3) -> list[tuple[str, float]]:
        """The targets whose terms change most along the profile (largest minus smallest):
        the paper's figures that pin this part, if any does."""
        ranges = {
            t.name: max(x[t.name] for x in self.terms) - min(x[t.name] for x in self.terms)
            for t in FIT_TARGETS
        }
        ranked = sorted(ranges.items(), key=lambda kv: -kv[1])
        return [(name, r) for name, r in ranked[:count] if r > 0]


def loss_profiles(
    protocol: Protocol,
    values: Mapping[str, float],
    people: int,
    seed: int,
    *,
    points: int = PROFILE_POINTS,
    pool: Pool | None = None,
    progress: Callable[[str, float, float], None] | None = None,
) -> list[Profile]:
    """The identifiability report's data: for each part of `FIT_PARTS`, the loss at `points`
    values across its span (and at its fitted value), the others held at `values`, on the same
    people as the fit (`people` of `seed`)."""
    measured = Measure(protocol, people, seed, pool)
    out = []
    for part in FIT_PARTS:
        grid = {
            round(part.low + (part.high - part.low) * k / (points - 1), part.decimals)
            for k in range(points)
        }
        grid.add(values[part.name])
        ordered = sorted(grid)
        losses: list[float] = []
        terms_: list[dict[str, float]] = []
        for value in ordered:
            figs = measured({**values, part.name: value})
            terms_.append(terms(figs))
            losses.append(loss(figs))
            if progress:
                progress(part.name, value, losses[-1])
        at = ordered.index(values[part.name])
        limit = losses[at] + PROFILE_RISE
        lo = hi = at
        while lo > 0 and losses[lo - 1] <= limit:
            lo -= 1
        while hi < len(ordered) - 1 and losses[hi + 1] <= limit:
            hi += 1
        out.append(
            Profile(
                part.name,
                values[part.name],
                tuple(ordered),
                tuple(losses),
                tuple(terms_),
                ordered[lo],
                ordered[hi],
            )
        )
    return out


@dataclass(frozen=True)
class Target:
    """Where a fit's values go, checked before the fit runs (`check_target`)."""

    source: Path
    """The protocol the fit starts from."""
    path: Path
    """The file written: a new one, or (in place) the source's own file, through a symlink."""
    in_place: bool
    text: str
    """The source's text when checked: a source changed during the fit is not overwritten."""


def check_target(protocol: Protocol, dest: Path | None) -> Target:
    """Where the fit will write (a new file `dest`, or the protocol in place when `dest` is
    None), refused now with a clear OptoError rather than after the fit: a file that exists
    (for a new one), a read-only, special or hard-linked file (in place), a folder that cannot
    take a file, or a protocol whose form the editor cannot keep (tried with its current
    values)."""
    source = protocol.path
    text = _read(source)
    if dest is None:
        path = source.resolve()  # a symlinked protocol: its target is edited, the link stays
        info = path.stat()
        if not stat.S_ISREG(info.st_mode):
            raise OptoError(f"{source} is not a regular file: it cannot be rewritten in place")
        if not os.access(path, os.W_OK) or not info.st_mode & stat.S_IWUSR:
            raise OptoError(
                f"{source} is read-only: the fit does not rewrite it",
                hint="Write the values to a new file: --write FILE.",
            )
        if info.st_nlink > 1:
            raise OptoError(
                f"{source} has {info.st_nlink} hard links: rewriting it by a rename would "
                "break them, and writing into it could leave it half-written",
                hint="Write the values to a new file: --write FILE.",
            )
    else:
        path = dest
        if os.path.lexists(dest):
            raise OptoError(
                f"{dest} exists: --write makes a new protocol file and overwrites none",
                hint="Name a new file, or rewrite the input with --in-place.",
            )
    folder = path.parent
    if not folder.is_dir() or not os.access(folder, os.W_OK | os.X_OK):
        raise OptoError(
            f"cannot write a file in {folder}", hint="Name a file in a writable folder."
        )
    try:
        set_values(text, protocol_values(current(protocol.population), protocol), "check")
    except ValueError as exc:
        raise OptoError(
            f"{source}: the fit cannot write its values into this file: {exc}",
            hint="Write the [participant] tables as plain [table] headers with key = value lines.",
        ) from None
    return Target(source, path, dest is None, text)


def _read(path: Path) -> str:
    try:
        return path.read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise OptoError(f"cannot read {path}: {exc}") from None


def write_protocol(
    target: Target, result: FitResult, protocol: Protocol, when: dt.date | None = None
) -> str:
    """Write the fitted values (every other byte of the protocol kept) to `target`, after
    checking that the new text loads. The bytes go to a temporary file of an unpredictable
    name made exclusively beside the target, then appear at once: renamed over the source
    (in place: its mode kept) or linked to the new name (never over an existing file).
    Returns the text."""
    given = None if target.in_place else target.source
    new = set_values(
        target.text,
        protocol_values(result.values, protocol),
        note(result, when or dt.date.today(), given),
    )
    parse_protocol(new, target.path)  # ProtocolError if the file would no longer load
    if target.in_place:
        check_target(protocol, None)  # still writable, still one link
        if _read(target.source) != target.text:
            raise OptoError(
                f"{target.source} changed while the fit ran: not overwritten",
                hint="Run the fit again, or write a new file with --write FILE.",
            )
        mode = stat.S_IMODE(target.path.stat().st_mode)
    else:
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask
    fd, tmp = tempfile.mkstemp(
        prefix=f".{target.path.name}.", suffix=".tmp", dir=target.path.parent
    )
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(new.encode("utf-8"))
            f.flush()
            os.fchmod(f.fileno(), mode)
            os.fsync(f.fileno())
        if target.in_place:
            Path(tmp).replace(target.path)
        else:
            try:
                os.link(tmp, target.path)  # fails if the name was taken meanwhile
            except FileExistsError:
                raise OptoError(
                    f"{target.path} appeared while the fit ran: not overwritten",
                    hint="Name a new file.",
                ) from None
    finally:
        Path(tmp).unlink(missing_ok=True)
    return new


FIT_FILE = "fit.csv"
"""What `joint_fit` writes into --out."""
PROFILE_FILE = "profile.csv"
"""What `joint_fit` writes into --out with `profile`: a row per part and grid value."""


@dataclass(frozen=True)
class JointFit:
    """A joint fit that ran: its result, each target's loss term before and after, and what
    it wrote."""

    result: FitResult
    seconds: float
    before: dict[str, float]
    after: dict[str, float]
    profiles: list[Profile] | None
    """The loss along each part at the fitted values, with `profile`."""
    written: Path | None
    """fit.csv, with --out."""
    target: Target | None
    """Where the fitted protocol goes, with --write or --in-place."""
    unwritten: OptoError | OSError | None
    """Why fit.csv or the protocol was not written (a folder that cannot be made, a target
    that changed while the fit ran), else None: the fit is shown all the same, then this."""


def joint_fit(
    protocol: Protocol,
    participants: int,
    seed: int,
    rounds: int,
    engine: Engine,
    *,
    points: int = 9,
    start: Mapping[str, float] | None = None,
    profile: bool = False,
    out: Path | None = None,
    write: Path | None = None,
    in_place: bool = False,
    progress: Callable[[str, float, float], None] | None = None,
    on_start: Callable[[], None] | None = None,
) -> JointFit:
    """`opto simulate calibrate --joint`: the fit (`fit`) on `engine`'s workers; with `out`,
    the table written there (`FIT_FILE`); with `write` (a new file) or `in_place`, the
    protocol with the fitted values (`write_protocol`); with `profile`, the loss along each
    part at the fitted values (`loss_profiles`, into `PROFILE_FILE` with `out`). Where it writes is
    checked first (`outfolder.check`, `check_target`), not after the whole fit; `on_start`
    hears that they passed and the fit begins, `progress(part, value, loss)` every candidate."""
    files = [FIT_FILE, PROFILE_FILE] if profile else [FIT_FILE]
    if out is not None:
        outfolder.check(out, files)
    target = check_target(protocol, write) if write or in_place else None
    if on_start:
        on_start()
    began = time.perf_counter()
    with pool(engine) as people:
        result = fit(
            protocol,
            participants,
            seed,
            rounds=rounds,
            points=points,
            start=start,
            pool=people,
            progress=progress,
        )
        profiles = (
            loss_profiles(
                protocol, result.values, participants, seed, pool=people, progress=progress
            )
            if profile
            else None
        )
    seconds = time.perf_counter() - began
    before, after = terms(result.start_figures), terms(result.figures)
    path = None
    try:
        if out is not None:
            import pandas as pd  # here, not at the top: a worker measuring people needs none

            rows = [
                {
                    "target": t.name,
                    "paper": t.paper,
                    "scale": t.scale,
                    "before": result.start_figures[t.name],
                    "after": result.figures[t.name],
                    "term_before": before[t.name],
                    "term_after": after[t.name],
                }
                for t in FIT_TARGETS
            ]
            with outfolder.Staged(out) as stage:  # in place whole, or not at all
                pd.DataFrame(rows).to_csv(stage.folder / FIT_FILE, index=False)
                staged = [stage.folder / FIT_FILE]
                if profiles is not None:
                    rows = [
                        {
                            "part": p.part,
                            "value": v,
                            "loss": lo,
                            **{f"term_{k}": x for k, x in t.items()},
                        }
                        for p in profiles
                        for v, lo, t in zip(p.values, p.losses, p.terms, strict=True)
                    ]
                    pd.DataFrame(rows).to_csv(stage.folder / PROFILE_FILE, index=False)
                    staged.append(stage.folder / PROFILE_FILE)
                path = stage.keep(staged)[0]
        if target is not None:
            write_protocol(target, result, protocol)
    except (OptoError, OSError) as exc:
        return JointFit(result, seconds, before, after, profiles, path, target, exc)
    return JointFit(result, seconds, before, after, profiles, path, target, None)
