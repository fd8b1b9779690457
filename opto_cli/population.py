"""Where simulated participants come from: the protocol's `[participant]` table, typed.

The protocol loader parses the table once with `parse_population`; `opto_cli.participant`
draws people from the result. See that module for what each key means.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any, Literal

from opto_cli.robot.types import PersonTiming

Distribution = Literal["normal", "uniform", "centre_or_side"]


class PopulationError(ValueError):
    """A bad `[participant]` table; `key` is relative to it."""

    def __init__(self, key: str, expected: str) -> None:
        super().__init__(f"participant.{key}: {expected}")
        self.key = key
        self.expected = expected


@dataclass(frozen=True)
class IdealDistribution:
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

    def with_noise(self, factor: float) -> Population:
        """The same people with every noise multiplied by `factor` (0: perfectly consistent)."""
        return replace(self, noise={k: v * factor for k, v in self.noise.items()})

    def with_uniform_ideals(self) -> Population:
        """The same noise and timing, ideals drawn uniformly over each parameter's range."""
        return replace(self, ideal={k: IdealDistribution("uniform") for k in self.ideal})


def parse_population(
    table: Mapping[str, Any], midpoints: Mapping[str, float], person: PersonTiming
) -> Population:
    """A `[participant]` table, validated (PopulationError names the bad key).

    `midpoints` are the protocol's parameters (a normal ideal without a mean is centred on the
    range), `person` the protocol's `[person]` timing that the population's timing varies.
    """
    for key in table:
        if key not in ("ideal", "noise", "timing"):
            raise PopulationError(key, "unknown key; expected one of: ideal, noise, timing")
    ideal_table = _table(table, "ideal")
    noise_table = _table(table, "noise")
    ideal: dict[str, IdealDistribution] = {}
    noise: dict[str, float] = {}
    for name, midpoint in midpoints.items():
        ideal[name] = _ideal(ideal_table.get(name), name, midpoint)
        value = noise_table.get(name, 0.0)
        if not _is_number(value) or value < 0:
            raise PopulationError(f"noise.{name}", f"expected a number ≥ 0 (steps), got {value!r}")
        noise[name] = float(value)
    for key in ideal_table:
        if key not in midpoints:
            raise PopulationError(f"ideal.{key}", "unknown parameter")
    for key in noise_table:
        if key not in midpoints:
            raise PopulationError(f"noise.{key}", "unknown parameter")
    timing_table = dict(_table(table, "timing"))
    timing_sd = timing_table.pop("sd", 0.1)
    discomfort = timing_table.pop("discomfort_delay", 0.1)
    discomfort_pull = timing_table.pop("discomfort_pull", 0.0)
    for key, value in (
        ("sd", timing_sd),
        ("discomfort_delay", discomfort),
        ("discomfort_pull", discomfort_pull),
    ):
        if not _is_number(value) or value < 0:
            raise PopulationError(f"timing.{key}", f"expected a number ≥ 0, got {value!r}")
    names = {f.name for f in fields(PersonTiming)}
    timing_values: dict[str, float] = {}
    for key, value in timing_table.items():
        if key not in names:
            raise PopulationError(
                f"timing.{key}",
                f"unknown key; expected one of: {', '.join(sorted(names))}, sd, "
                "discomfort_delay, discomfort_pull",
            )
        if not _is_number(value) or value <= 0:
            raise PopulationError(f"timing.{key}", f"expected a number > 0, got {value!r}")
        timing_values[key] = float(value)
    timing = replace(person, **timing_values)
    return Population(
        ideal, noise, timing, float(timing_sd), float(discomfort), float(discomfort_pull)
    )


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
