"""Where simulated participants come from: the protocol's `[participant]` table, typed.

The protocol loader parses the table once with `parse_population`; `opto_cli.simulation.participant`
draws people from the result. See that module for what each key means.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any, Literal

from opto_cli.robot.config import PersonTiming

Distribution = Literal["normal", "uniform", "centre_or_side"]


class PopulationError(ValueError):
    """A bad `[participant]` table; `key` is relative to it."""

    def __init__(self, key: str, expected: str) -> None:
        super().__init__(f"participant.{key}: {expected}")
        self.key = key
        self.expected = expected


@dataclass(frozen=True)
class IdealDistribution:
    """Where one parameter's ideal value lies across people (`[participant.ideal]`)."""

    kind: Distribution
    mean: float = 0.0
    sd: float = 0.0
    p_centre: float = 0.0
    p_right: float = 0.5


@dataclass(frozen=True)
class Population:
    """Where simulated participants come from."""

    ideal: Mapping[str, IdealDistribution]
    noise: Mapping[str, float]
    timing: PersonTiming
    timing_sd: float  # relative spread of each timing value between people
    discomfort_delay: float
    discomfort_pull: float = 0.0
    discomfort_rest: float = 0.0  # s of extra settling after the handover per step from the ideal
    recognition: Mapping[str, float] | None = None  # evaluation noise, steps (None: `noise`)
    threshold: Mapping[str, float] | None = None  # discrimination threshold, steps (None: 0)
    lapse: float = 0.0  # share of answers given at random
    p_right: float = 0.9  # share of right-handed people
    weak_pull: float = 0.0  # per handover: the pull stays below F_min until the timeout
    fumble: float = 0.0  # per handover: the person fumbles the grasp and drops the object
    robot_fault: float = 0.0  # per handover: the robot's controller finds no trajectory
    reset_time: float = 0.0  # s between handovers, nothing moving (added to the clock)
    speaking_rate: float = 0.0  # words a minute the script is read aloud at (0: not timed)
    no_preference: bool = False  # answer 0 (no preference) for pairs inside the threshold

    def with_noise(self, factor: float) -> Population:
        """The same people with every noise multiplied by `factor` (0: perfectly consistent):
        tuning and recognition noise, threshold and lapse alike."""
        return replace(
            self,
            noise={k: v * factor for k, v in self.noise.items()},
            recognition={k: v * factor for k, v in self.recognition_noise.items()},
            threshold={k: v * factor for k, v in self.thresholds.items()},
            lapse=min(self.lapse * factor, 1.0),
        )

    @property
    def recognition_noise(self) -> Mapping[str, float]:
        return self.recognition if self.recognition is not None else self.noise

    @property
    def thresholds(self) -> Mapping[str, float]:
        return self.threshold if self.threshold is not None else dict.fromkeys(self.noise, 0.0)

    def with_uniform_ideals(self) -> Population:
        """The same noise and timing, ideals drawn uniformly over each parameter's range."""
        return replace(self, ideal={k: IdealDistribution("uniform") for k in self.ideal})


SESSION_LIMITS = {"reset_time": (0.0, 600.0), "speaking_rate": (10.0, 1000.0)}
"""`[participant.session]`: s between handovers (as `person.rest_time`), words a minute (a
slow reader to an auctioneer); 0 leaves either out. Bounded so a session's clock stays a
handful of digits (`reset_time = 1e300` wrote 300-digit clock cells)."""
TIMING_LIMITS = {
    "sd": 10.0,
    "discomfort_delay": 60.0,
    "discomfort_pull": 1000.0,
    "discomfort_rest": 600.0,
}
"""`[participant.timing]`'s spread and discomfort slopes (per step from the ideal): past these
every drawn person sits at a timing limit anyway, and a product with them stays finite."""


def parse_population(
    table: Mapping[str, Any], midpoints: Mapping[str, float], person: PersonTiming
) -> Population:
    """A `[participant]` table, validated (PopulationError names the bad key).

    `midpoints` are the protocol's parameters (a normal ideal without a mean is centred on the
    range), `person` the protocol's `[person]` timing that the population's timing varies.
    """
    known = (
        "ideal",
        "noise",
        "recognition",
        "threshold",
        "choice",
        "failures",
        "session",
        "timing",
    )
    for key in table:
        if key not in known:
            raise PopulationError(key, f"unknown key; expected one of: {', '.join(known)}")
    ideal_table = _table(table, "ideal")
    ideal: dict[str, IdealDistribution] = {}
    for name, midpoint in midpoints.items():
        ideal[name] = _ideal(ideal_table.get(name), name, midpoint)
    for key in ideal_table:
        if key not in midpoints:
            raise PopulationError(f"ideal.{key}", "unknown parameter")
    noise = _per_parameter(table, "noise", midpoints, {})
    recognition = (
        _per_parameter(table, "recognition", midpoints, noise) if "recognition" in table else None
    )
    threshold = _per_parameter(table, "threshold", midpoints, {}) if "threshold" in table else None
    choice_table = dict(_table(table, "choice"))
    no_preference = choice_table.pop("no_preference", False)  # absent: off, as in the paper
    if not isinstance(no_preference, bool):
        raise PopulationError(
            "choice.no_preference", f"expected true or false, got {no_preference!r}"
        )
    choice = _scalars(
        {"choice": choice_table},
        "choice",
        {"lapse": 0.0, "p_right": 0.9},
        probability=True,
        also=("no_preference",),
    )
    failures = _scalars(
        table, "failures", {"weak_pull": 0.0, "fumble": 0.0, "robot_fault": 0.0}, probability=True
    )
    session = _scalars(
        table, "session", {"reset_time": 0.0, "speaking_rate": 0.0}, probability=False
    )
    for key, value in session.items():
        low, high = SESSION_LIMITS[key]
        if value and not low <= value <= high:
            raise PopulationError(
                f"session.{key}", f"expected 0 or a number in [{low:g}, {high:g}], got {value!r}"
            )
    timing_table = dict(_table(table, "timing"))
    timing_sd = timing_table.pop("sd", 0.1)
    discomfort = timing_table.pop("discomfort_delay", 0.1)
    discomfort_pull = timing_table.pop("discomfort_pull", 0.0)
    discomfort_rest = timing_table.pop("discomfort_rest", 0.0)
    for key, value in (
        ("sd", timing_sd),
        ("discomfort_delay", discomfort),
        ("discomfort_pull", discomfort_pull),
        ("discomfort_rest", discomfort_rest),
    ):
        if not _is_number(value) or not 0 <= value <= TIMING_LIMITS[key]:
            raise PopulationError(
                f"timing.{key}",
                f"expected a number in [0, {TIMING_LIMITS[key]:g}], got {value!r}",
            )
    names = {f.name for f in fields(PersonTiming)}
    timing_values: dict[str, float] = {}
    for key, value in timing_table.items():
        if key not in names:
            raise PopulationError(
                f"timing.{key}",
                f"unknown key; expected one of: {', '.join(sorted(names))}, sd, "
                "discomfort_delay, discomfort_pull, discomfort_rest",
            )
        if not _is_number(value) or value <= 0:
            raise PopulationError(f"timing.{key}", f"expected a number > 0, got {value!r}")
        timing_values[key] = float(value)
    timing = replace(person, **timing_values)
    return Population(
        ideal,
        noise,
        timing,
        float(timing_sd),
        float(discomfort),
        float(discomfort_pull),
        float(discomfort_rest),
        recognition=recognition,
        threshold=threshold,
        **choice,
        **failures,
        **session,
        no_preference=no_preference,
    )


def _per_parameter(
    table: Mapping[str, Any], key: str, midpoints: Mapping[str, float], default: Mapping[str, float]
) -> dict[str, float]:
    """A `[participant.<key>]` table of one number ≥ 0 (steps) per parameter."""
    sub = _table(table, key)
    for name in sub:
        if name not in midpoints:
            raise PopulationError(f"{key}.{name}", "unknown parameter")
    out: dict[str, float] = {}
    for name in midpoints:
        value = sub.get(name, default.get(name, 0.0))
        if not _is_number(value) or value < 0:
            raise PopulationError(f"{key}.{name}", f"expected a number ≥ 0 (steps), got {value!r}")
        out[name] = float(value)
    return out


def _scalars(
    table: Mapping[str, Any],
    key: str,
    defaults: Mapping[str, float],
    probability: bool,
    also: tuple[str, ...] = (),
) -> dict[str, float]:
    """A `[participant.<key>]` table of named numbers ≥ 0 (probabilities: at most 1); `also`
    names the table's other keys, read by the caller."""
    sub = _table(table, key)
    out = dict(defaults)
    for name, value in sub.items():
        if name not in defaults:
            raise PopulationError(
                f"{key}.{name}", f"unknown key; expected one of: {', '.join([*defaults, *also])}"
            )
        if not _is_number(value) or value < 0 or (probability and value > 1):
            what = "a probability in [0, 1]" if probability else "a number ≥ 0"
            raise PopulationError(f"{key}.{name}", f"expected {what}, got {value!r}")
        out[name] = float(value)
    return out


def _table(table: Mapping[str, Any], key: str) -> Mapping[str, Any]:
    value = table.get(key, {})
    if not isinstance(value, dict):
        raise PopulationError(key, "expected a table")
    return value


def _ideal(raw: Any, name: str, midpoint: float) -> IdealDistribution:
    if raw is None:
        return IdealDistribution("uniform")
    if not isinstance(raw, dict):
        raise PopulationError(
            f"ideal.{name}", 'expected a table such as {distribution = "uniform"}'
        )
    kind = raw.get("distribution", "normal")
    if kind not in ("normal", "uniform", "centre_or_side"):
        raise PopulationError(
            f"ideal.{name}.distribution",
            f"expected normal, uniform or centre_or_side, got {kind!r}",
        )
    allowed = {"distribution", "mean", "sd", "p_centre", "p_right"}
    values: dict[str, float] = {}
    for key, value in raw.items():
        if key not in allowed:
            raise PopulationError(
                f"ideal.{name}.{key}", f"unknown key; expected one of: {', '.join(sorted(allowed))}"
            )
        if key != "distribution":
            if not _is_number(value):
                raise PopulationError(
                    f"ideal.{name}.{key}", f"expected a finite number, got {value!r}"
                )
            values[key] = float(value)
    for key in ("p_centre", "p_right"):
        if not 0.0 <= values.get(key, 0.5) <= 1.0:
            raise PopulationError(f"ideal.{name}.{key}", "expected a probability in [0, 1]")
    if values.get("sd", 0.0) < 0:
        raise PopulationError(f"ideal.{name}.sd", "expected a number ≥ 0")
    if kind in ("normal", "centre_or_side") and "mean" not in values:
        values["mean"] = midpoint
    return IdealDistribution(kind, **values)


def _is_number(value: Any) -> bool:
    """A finite int or float (TOML admits nan and inf; no population value can be either)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
