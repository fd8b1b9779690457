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

The noise defaults are calibrated (`opto simulate calibrate`, `opto_cli.study.calibrate`) so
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

from opto_cli.population import Population
from opto_cli.protocol import Protocol
from opto_cli.robot.limits import clip_person
from opto_cli.robot.types import PersonTiming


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
        return clip_person(
            replace(
                self.timing,
                reaction_time=(self.timing.reaction_time + self.discomfort_delay * off) * jitter,
                pull_rate=self.timing.pull_rate / (1.0 + self.discomfort_pull * off) * pull_jitter,
            )
        )

    def _distance(self, parameter: str, value: Decimal) -> float:
        return abs(float(value) - self.ideal[parameter]) / self.steps[parameter]


def seed_for(seed: int, index: int) -> int:
    """The seed of the `index`-th person of a cohort or study with seed `seed` (31 bits)."""
    digest = hashlib.sha256(f"{seed}/participant/{index}".encode()).hexdigest()
    return int(digest[:8], 16) & 0x7FFFFFFF


def draw(protocol: Protocol, seed: int, pop: Population | None = None) -> SimulatedParticipant:
    """The simulated participant of `seed`: the same seed gives the same person."""
    pop = pop or protocol.population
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
