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

The search is a coordinate search over a grid per fitted part (`FIT_PARTS`): it starts from
the middle of every part's span (not from the protocol's values), each part in turn is set to
the best of `points` values across its span, with the others held; then the spans shrink by
half around the best values, for `rounds` rounds. The same people (seeds) are used for every
candidate (common random numbers), which makes the loss a step function of the parts: simplex
and gradient methods (scipy's Nelder–Mead, L-BFGS) stop on its first flat step; a grid does not
care. The result is the search's end or, when they are better (lower loss, or equal), the
protocol's own values. So a fit depends on the protocol's other parts, the seed, the people,
the rounds and the points, never on the values it replaces, and its result is a fixed point:
the same command on the protocol it wrote gives back exactly the values it wrote.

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

import pandas as pd

from opto_cli import outfolder
from opto_cli.errors import OptoError
from opto_cli.protocol import Protocol, parse_protocol
from opto_cli.protocol.edit import set_values
from opto_cli.session.plan import evaluation_trials
from opto_cli.simulation.algorithm_study import identify, tune
from opto_cli.simulation.engine import Engine, Pool, pool
from opto_cli.simulation.participant import draw, seed_for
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


FIT_PARTS: tuple[FitPart, ...] = (
    FitPart("noise", "participant.noise (every parameter)", 0.0, 2.0, 2),
    FitPart("threshold", "participant.threshold (every parameter)", 0.0, 2.0, 2),
    FitPart("lapse", "participant.choice.lapse", 0.0, 0.1, 3),
    FitPart("recognition_v_max", "participant.recognition.v_max", 0.0, 20.0, 2),
    FitPart("recognition_x", "participant.recognition.x (y and z take it)", 0.0, 20.0, 2),
    FitPart("recognition_f_min", "participant.recognition.f_min", 0.0, 20.0, 2),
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


def _people(protocol: Protocol, pop: Population, seed: int, indices: range) -> list[Person]:
    mid_y = protocol.parameters["y"].midpoint if "y" in protocol.parameters else None
    out = []
    for i in indices:
        person = draw(protocol, seed_for(seed, i), pop)
        states = {name: tune(protocol, person, name, protocol.reading) for name in protocol.order}
        tuned = {**protocol.practice_values(), **{n: s.result for n, s in states.items()}}
        correct: dict[str, int] = {}
        trials: dict[str, int] = {}
        for trial in evaluation_trials(protocol, tuned, person.seed):
            trials[trial.parameter] = trials.get(trial.parameter, 0) + 1
            correct[trial.parameter] = correct.get(trial.parameter, 0) + identify(person, trial)
        side = tuned.get("y")
        centre = mid_y is not None and side == mid_y
        toward = 1 if person.dominant == "right" else -1
        dominant = side is not None and not centre and (side - (mid_y or 0)) * toward > 0
        out.append(
            Person({n: s.comparisons for n, s in states.items()}, correct, trials, centre, dominant)
        )
    return out


def measure(
    protocol: Protocol, pop: Population, people: int, seed: int, pool: Pool | None = None
) -> dict[str, float]:
    """Every fit target's simulated figure for `people` people drawn from `pop`."""
    if pool is None:
        everyone = _people(protocol, pop, seed, range(people))
    else:
        size = max(100, math.ceil(people / (pool.workers * 2)))
        chunks = [range(i, min(i + size, people)) for i in range(0, people, size)]
        parts = pool.map(_people, [(protocol, pop, seed, c) for c in chunks])
        everyone = [p for part in parts for p in part]
    return figures(everyone)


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
    """What the fit gives: the values, their figures and loss, and the protocol's values (the
    `start_*` fields, shown as "before") with theirs."""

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
    kept: bool = False
    """The protocol's own values were at least as good as the search's end, and are kept."""
    search_loss: float = math.nan
    """The loss where the search from mid-span ended (the values' loss, when not kept)."""


def fit(
    protocol: Protocol,
    people: int = 1000,
    seed: int = 1,
    *,
    parts: Sequence[str] | None = None,
    rounds: int = 3,
    points: int = 9,
    pool: Pool | None = None,
    progress: Callable[[str, float, float], None] | None = None,
) -> FitResult:
    """The coordinate search (module docstring): from mid-span, against the protocol's values.

    `parts` limits which parts move (default: all of `FIT_PARTS`); `progress(part, value,
    loss)` sees every candidate tried.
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
    base = protocol.population
    evaluations = 0
    cache: dict[tuple[float, ...], tuple[dict[str, float], float]] = {}

    def evaluate(values: Mapping[str, float]) -> tuple[dict[str, float], float]:
        nonlocal evaluations
        key = tuple(values[p.name] for p in FIT_PARTS)
        if key not in cache:
            evaluations += 1
            figs = measure(protocol, apply(base, values), people, seed, pool)
            cache[key] = (figs, loss(figs))
        return cache[key]

    start = {k: round(v, PARTS[k].decimals) for k, v in current(base).items()}
    start_figs, start_loss = evaluate(start)
    # the search starts mid-span, so what the protocol holds cannot steer it (module docstring)
    middle = {
        name: round((PARTS[name].low + PARTS[name].high) / 2, PARTS[name].decimals)
        for name in chosen
    }
    best = {**start, **middle}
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
    search_loss = best_loss
    kept = start_loss <= best_loss
    if kept:
        best, best_loss = start, start_loss
    figs, _ = evaluate(best)
    return FitResult(
        best,
        figs,
        best_loss,
        start,
        start_figs,
        start_loss,
        evaluations,
        people,
        seed,
        rounds,
        kept,
        search_loss,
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


def note(result: FitResult, when: dt.date, source: Path | None = None) -> str:
    """The `# fitted …` line the protocol keeps under each fitted table: the command that
    gives these values again (run on the file it wrote, or on its input: the same seed, the same
    people, the same rounds)."""
    if source is not None and source.is_absolute():  # as typed from here, when it is below
        with contextlib.suppress(ValueError):
            source = source.relative_to(Path.cwd())
    given = f" --protocol {source}" if source is not None else ""
    return (
        f"{when.isoformat()}: opto simulate calibrate --joint --participants {result.people} "
        f"--seed {result.seed} --rounds {result.rounds}{given} "
        f"(loss {result.loss:.3g}, from {result.start_loss:.3g})"
    )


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


@dataclass(frozen=True)
class JointFit:
    """A joint fit that ran: its result, each target's loss term before and after, and what
    it wrote."""

    result: FitResult
    seconds: float
    before: dict[str, float]
    after: dict[str, float]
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
    out: Path | None = None,
    write: Path | None = None,
    in_place: bool = False,
    progress: Callable[[str, float, float], None] | None = None,
    on_start: Callable[[], None] | None = None,
) -> JointFit:
    """`opto simulate calibrate --joint`: the fit (`fit`) on `engine`'s workers; with `out`,
    the table written there (`FIT_FILE`); with `write` (a new file) or `in_place`, the
    protocol with the fitted values (`write_protocol`). Where it writes is checked first
    (`outfolder.check`, `check_target`), not after the whole fit; `on_start` hears that they
    passed and the fit begins, `progress(part, value, loss)` every candidate."""
    if out is not None:
        outfolder.check(out, [FIT_FILE])
    target = check_target(protocol, write) if write or in_place else None
    if on_start:
        on_start()
    start = time.perf_counter()
    with pool(engine) as people:
        result = fit(protocol, participants, seed, rounds=rounds, pool=people, progress=progress)
    seconds = time.perf_counter() - start
    before, after = terms(result.start_figures), terms(result.figures)
    path = None
    try:
        if out is not None:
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
                (path,) = stage.keep([stage.folder / FIT_FILE])
        if target is not None:
            write_protocol(target, result, protocol)
    except (OptoError, OSError) as exc:
        return JointFit(result, seconds, before, after, path, target, exc)
    return JointFit(result, seconds, before, after, path, target, None)
