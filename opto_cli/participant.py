"""The simulated participant: who they are (drawn from a population) and how they answer.

Pure and seeded: every answer depends only on the participant's seed and on which question it
is (a comparison of one parameter, an evaluation trial, a handover), never on how many runs or
processes it took to get there, so a resumed simulated session answers as an uninterrupted one.

The population lives in the protocol's `[participant]` table:

- `ideal.<parameter>`: where each person's preferred value is drawn from: `normal` (mean, sd,
  clipped to the range), `uniform` (over the range), or `centre_or_side` (the centre with
  probability `p_centre`, else a side drawn as `normal` with the sign of the dominant hand,
  right with probability `p_right`).
- `noise.<parameter>`: choice noise in steps. The chance of choosing the option nearer the ideal
  is Φ(Δ / noise), Δ the difference of the two options' distances from the ideal, in steps.
  Zero noise always picks the nearer option (ties: the one shown first).
- `timing`: the person's handover timing (`opto_cli.robot.types.PersonTiming` fields, each
  varied between people by the relative `sd`), `discomfort_delay`, the extra reaction time (s)
  per step of distance from their ideal, and `discomfort_pull`, the relative slow-down of their
  pull per step: a handover near their preference is taken sooner and more fluently.

The noise defaults are calibrated (`opto simulate --calibrate`, `opto_cli.study.calibrate`) so
that a simulated participant names their tuned handover in the evaluation about as often as the
paper's participants did.
"""

from __future__ import annotations

import hashlib
import math
import random
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from decimal import Decimal
from typing import TYPE_CHECKING, Any, Literal

from opto_cli.robot.types import PersonTiming

if TYPE_CHECKING:
    from opto_cli.protocol import Protocol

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


@dataclass(frozen=True)
class SimulatedParticipant:
    """One simulated person: their ideal values, choice noise and handover timing."""

    seed: int
    ideal: Mapping[str, float]
    noise: Mapping[str, float]
    steps: Mapping[str, float]
    timing: PersonTiming
    discomfort_delay: float
    discomfort_pull: float = 0.0

    def distance(self, parameter: str, value: Decimal | float) -> float:
        """How far `value` is from this person's ideal, in steps of the parameter."""
        return abs(float(value) - self.ideal[parameter]) / self.steps[parameter]

    def p_nearer(self, parameter: str, option_1: Decimal, option_2: Decimal) -> float:
        """The chance of choosing the option nearer this person's ideal."""
        d1, d2 = self._distance(parameter, option_1), self._distance(parameter, option_2)
        delta = abs(d1 - d2)
        sigma = self.noise[parameter]
        if sigma <= 0:
            return 1.0
        return 0.5 * (1.0 + math.erf(delta / (sigma * math.sqrt(2.0))))

    def choose(self, parameter: str, option_1: Decimal, option_2: Decimal, question: str) -> int:
        """1 or 2 for the pair shown; `question` names which comparison it is (for the seed)."""
        d1, d2 = self._distance(parameter, option_1), self._distance(parameter, option_2)
        nearer = 1 if d1 <= d2 else 2
        if self.noise[parameter] <= 0:
            return nearer
        rng = random.Random(f"{self.seed}/choice/{question}")
        if rng.random() < self.p_nearer(parameter, option_1, option_2):
            return nearer
        return 3 - nearer

    def choose_many(
        self,
        option_1: Mapping[str, Decimal],
        option_2: Mapping[str, Decimal],
        question: str,
    ) -> int:
        """1 or 2 for two handovers that differ in several parameters at once.

        Each option's discrepancy is the Euclidean length of its distances from the ideal, each
        in units of that parameter's noise (a parameter this person is sensitive to counts for
        more); the chance of choosing the option with the smaller discrepancy is Φ(Δ), Δ their
        difference. For one parameter this is exactly `choose`. With zero noise everywhere it
        picks the option nearer in steps (ties: the one shown first).
        """
        names = list(option_1)
        sigmas = [self.noise[n] for n in names]
        if all(s <= 0 for s in sigmas):
            c1 = math.hypot(*(self._distance(n, option_1[n]) for n in names))
            c2 = math.hypot(*(self._distance(n, option_2[n]) for n in names))
            return 1 if c1 <= c2 else 2
        floor = min(s for s in sigmas if s > 0) * 1e-6  # zero noise: perceived (almost) exactly
        w = {n: 1.0 / max(s, floor) for n, s in zip(names, sigmas, strict=True)}
        c1 = math.hypot(*(self._distance(n, option_1[n]) * w[n] for n in names))
        c2 = math.hypot(*(self._distance(n, option_2[n]) * w[n] for n in names))
        nearer = 1 if c1 <= c2 else 2
        p = 0.5 * (1.0 + math.erf(abs(c1 - c2) / math.sqrt(2.0)))
        rng = random.Random(f"{self.seed}/choice/{question}")
        return nearer if rng.random() < p else 3 - nearer

    def identify(
        self, parameter: str, tuned: Decimal, moved: Decimal, tuned_slot: int, question: str
    ) -> int:
        """Which slot (1 or 2) this person names as their own in an evaluation trial.

        They name the handover that feels nearer their ideal, with the same noise as a choice.
        """
        shown = (tuned, moved) if tuned_slot == 1 else (moved, tuned)
        return self.choose(parameter, shown[0], shown[1], f"identify/{question}")

    def person_timing(self, values: Mapping[str, Decimal], handover: str) -> PersonTiming:
        """The timing of one handover: slower to react and to pull the further it is from
        their ideal (mean distance in steps over the parameters), with a ±5% jitter each."""
        rng = random.Random(f"{self.seed}/timing/{handover}")
        off = sum(self._distance(name, values[name]) for name in self.ideal) / max(
            len(self.ideal), 1
        )
        jitter = 1.0 + 0.05 * (rng.random() * 2.0 - 1.0)
        pull_jitter = 1.0 + 0.05 * (rng.random() * 2.0 - 1.0)
        return replace(
            self.timing,
            reaction_time=(self.timing.reaction_time + self.discomfort_delay * off) * jitter,
            pull_rate=self.timing.pull_rate / (1.0 + self.discomfort_pull * off) * pull_jitter,
        )

    def _distance(self, parameter: str, value: Decimal) -> float:
        return abs(float(value) - self.ideal[parameter]) / self.steps[parameter]


def population(protocol: Protocol) -> Population:
    """The protocol's population, validated (PopulationError names the bad key)."""
    table = protocol.participant
    for key in table:
        if key not in ("ideal", "noise", "timing"):
            raise PopulationError(key, "unknown key; expected one of: ideal, noise, timing")
    ideal_table = _table(table, "ideal")
    noise_table = _table(table, "noise")
    ideal: dict[str, IdealDistribution] = {}
    noise: dict[str, float] = {}
    for name, param in protocol.parameters.items():
        ideal[name] = _ideal(ideal_table.get(name), name, float(param.midpoint))
        value = noise_table.get(name, 0.0)
        if not _is_number(value) or value < 0:
            raise PopulationError(f"noise.{name}", f"expected a number ≥ 0 (steps), got {value!r}")
        noise[name] = float(value)
    for key in ideal_table:
        if key not in protocol.parameters:
            raise PopulationError(f"ideal.{key}", "unknown parameter")
    for key in noise_table:
        if key not in protocol.parameters:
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
    timing = replace(protocol.person, **timing_values)
    return Population(
        ideal, noise, timing, float(timing_sd), float(discomfort), float(discomfort_pull)
    )


def seed_for(seed: int, index: int) -> int:
    """The seed of the `index`-th person of a cohort or study with seed `seed` (31 bits)."""
    digest = hashlib.sha256(f"{seed}/participant/{index}".encode()).hexdigest()
    return int(digest[:8], 16) & 0x7FFFFFFF


def draw(protocol: Protocol, seed: int, pop: Population | None = None) -> SimulatedParticipant:
    """The simulated participant of `seed`: the same seed gives the same person."""
    pop = pop or population(protocol)
    rng = random.Random(f"{seed}/person")
    ideal: dict[str, float] = {}
    for name, param in protocol.parameters.items():
        lo, hi = float(param.minimum), float(param.maximum)
        dist = pop.ideal[name]
        if dist.kind == "uniform":
            value = rng.uniform(lo, hi)
        elif dist.kind == "centre_or_side":
            if rng.random() < dist.p_centre:
                value = dist.mean
            else:
                sign = 1.0 if rng.random() < dist.p_right else -1.0
                value = dist.mean + sign * abs(rng.gauss(dist.sd * 2.0, dist.sd))
        else:
            value = rng.gauss(dist.mean, dist.sd)
        ideal[name] = min(max(value, lo), hi)
    timing_values = {
        f.name: max(getattr(pop.timing, f.name) * (1.0 + rng.gauss(0.0, pop.timing_sd)), 1e-3)
        for f in fields(PersonTiming)
        if f.name not in ("max_pull",)
    }
    timing = replace(pop.timing, **timing_values)
    return SimulatedParticipant(
        seed=seed,
        ideal=ideal,
        noise=dict(pop.noise),
        steps={name: float(p.step) for name, p in protocol.parameters.items()},
        timing=timing,
        discomfort_delay=pop.discomfort_delay,
        discomfort_pull=pop.discomfort_pull,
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
                raise PopulationError(f"ideal.{name}.{key}", f"expected a number, got {value!r}")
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
    return isinstance(value, int | float) and not isinstance(value, bool)
