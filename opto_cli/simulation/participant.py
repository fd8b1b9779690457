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

The answer model has named parts, each a standard piece of psychophysics, each tied to what
the paper reports:

- `threshold.<parameter>` (steps), a discrimination threshold (the just-noticeable difference):
  when the two options' distances from the ideal differ by less, the handovers feel the same.
  Two handovers one small step apart are hard to tell apart (V-C: "the handovers were still
  relatively similar to each other"), and an OA that shows indistinguishable pairs meets this.
- `choice.lapse`, a lapse rate: that share of answers is given at random whatever the pair
  (attention lapses; Wichmann & Hill 2001), so even a clear pair is sometimes answered wrongly.
- the indifference rule: a person who feels no difference keeps the previous winner, which the
  OA shows first (option 1) after the first comparison (a status-quo default). Under the
  Algorithm 1 readings it meets the four-in-a-row stop rather than walking on through pairs
  nobody could tell apart; under `study-code` it keeps the midpoint once it has won. With
  `choice.no_preference = true` they say so instead: they answer `0` (no preference) for a
  pair inside their threshold, and each OA reading applies its own rule for it
  (`opto_cli.algorithm`). Absent, the switch is off: the paper's participants had no such
  answer, and `protocols/handover.toml` replicates them. Lapses stay 1 or 2, the evaluation's
  answers too (one who feels no difference there guesses), and so does `choose_many` (the
  stochastic group: no threshold there).
- `recognition.<parameter>` (steps), recognition in the evaluation as its own, noisier task:
  naming one's own handover later is a judgement against a remembered ideal, not two handovers
  side by side (memory noise), so it takes its own noise; an indifferent person guesses.
  The paper's evaluation scores (V-C: speed 0.75, force 0.58, location 0.53) are lower than the
  consistency of the tuning answers implies (DESIGN.md: one noise cannot give both).
- `choice.p_right`, handedness: the share of right-handed people; a person who does not keep
  the side at the centre wants it on their dominant hand's side (V-B: all 8 of 30 who moved it).
- the fluency effect of a handover near one's ideal (`timing.discomfort_delay`,
  `timing.discomfort_pull`): they react sooner and pull more briskly, which shortens the
  functional delay after tuning (V-E: F-DEL down).
- the settling cost of an awkward handover (`timing.discomfort_rest`, s per step from the
  ideal): after taking the object at a speed, place or grip force they do not like, the person
  spends longer re-settling (adjusting grip and posture, returning the hand to rest) — active
  time in the timeline's `restore`. Near their ideal they settle at once and wait, relaxed, for
  the next handover. This is what raises H-IDLE, the share of task time the person is idle,
  after tuning (V-E: H-IDLE up, p < 0.01; without it a faster tuned robot only shortens the
  person's waiting and H-IDLE falls). It mirrors the paper's reading of R-IDLE (V-E): before
  tuning the phase a non-preferred location and force make effortful takes longer; here the
  person's own effortful phase does. A modelling assumption: the paper measures the metric,
  not why; the reaction delay above makes the person *more* idle far from the ideal, so this
  part must outweigh it for H-IDLE to rise.
- `failures`: per handover, `weak_pull` (the pull stays below F_min until the robot's timeout:
  a `no_release`, run by the simulation), `fumble` (the person fumbles the grasp: a `drop`)
  and `robot_fault` (the controller finds no collision-free trajectory: a `no_trajectory`, as
  three of the paper's failures, V-A). Their sum is the paper's failure rate (0.54%, V-A).
- `session.reset_time` (s): the time between handovers in which nothing moves (the
  experimenter readies the next one), added to the session's clock, never stepped.
- `session.speaking_rate` (words a minute): the experimenter reads the protocol's `[script]`
  and each parameter's `say` sentence aloud before its phase or parameter; that time is added
  to the clock too (0: not timed). It is where the session's time outside tuning goes.

The protocol's values of the noise, threshold, lapse, recognition and the side's `p_centre` are
fitted together against the paper's Results (`opto simulate calibrate --joint`,
`opto_cli.simulation.fit`); `opto simulate calibrate` alone fits the recognition noise to the
evaluation scores (`opto_cli.simulation.algorithm_study.calibrate`).
"""

from __future__ import annotations

import functools
import hashlib
import math
import random
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from decimal import Decimal

from opto_cli.protocol import Protocol
from opto_cli.robot.ranges import clip_person
from opto_cli.robot.types import HandoverResult, PersonTiming
from opto_cli.simulation.population import Population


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
    discomfort_rest: float = 0.0  # s of extra settling (active) per step from the ideal
    recognition: Mapping[str, float] | None = None  # evaluation noise (None: `noise`)
    threshold: Mapping[str, float] | None = None  # steps (None: 0)
    lapse: float = 0.0
    dominant: str = "right"  # the dominant hand: "right" or "left"
    weak_pull: float = 0.0
    fumble: float = 0.0
    robot_fault: float = 0.0
    reset_time: float = 0.0
    speaking_rate: float = 0.0
    no_preference: bool = False  # answer 0 for a pair inside the threshold (else keep option 1)
    release: str | None = "f_min"
    """The parameter that sets the robot's release force (control f_min): a weak pull tops out
    below its value (None: the protocol tunes no release force, and no pull is weak)."""
    object_ideals: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    """The ideals for each object whose `[objects.NAME] ideal_shift` moves them (`holding`)."""

    def holding(self, name: str) -> SimulatedParticipant:
        """This person while the robot hands over the object `name` (themselves when it moves
        none of their ideals, or `name` is "": a protocol without objects)."""
        ideal = self.object_ideals.get(name)
        return self if ideal is None else replace(self, ideal=ideal, object_ideals={})

    def distance(self, parameter: str, value: Decimal | float) -> float:
        """How far `value` is from this person's ideal, in steps of the parameter."""
        return abs(float(value) - self.ideal[parameter]) / self.steps[parameter]

    def p_nearer(
        self, parameter: str, option_1: Decimal, option_2: Decimal, sigma: float | None = None
    ) -> float:
        """The chance of choosing the option nearer this person's ideal when they feel a
        difference (Φ(Δ/σ); `sigma` defaults to the tuning noise)."""
        d1, d2 = self._distance(parameter, option_1), self._distance(parameter, option_2)
        sigma = self.noise[parameter] if sigma is None else sigma
        return phi(abs(d1 - d2), sigma) if sigma > 0 else 1.0

    def feels_same(self, parameter: str, option_1: Decimal, option_2: Decimal) -> bool:
        """Whether the two options' distances differ by less than the discrimination threshold."""
        d1, d2 = self._distance(parameter, option_1), self._distance(parameter, option_2)
        return self._same(parameter, d1, d2)

    def _same(self, parameter: str, d1: float, d2: float) -> bool:
        """`feels_same` of two options at distances `d1`, `d2` from the ideal."""
        return abs(d1 - d2) < (self.threshold or {}).get(parameter, 0.0)

    def lapses(self, question: str) -> int | None:
        """1 or 2 at random when this answer is a lapse (probability `lapse`), else None."""
        if self.lapse <= 0:
            return None
        first, second, _ = draws(f"{self.seed}/lapse/{question}")
        if first < self.lapse:
            return 1 if second < 0.5 else 2
        return None

    def choose(self, parameter: str, option_1: Decimal, option_2: Decimal, question: str) -> int:
        """1 or 2 for the pair shown, or 0 (no preference, when the switch is on); `question`
        names which comparison it is (for the seed).

        A lapse answers at random; a pair below the threshold keeps the previous winner (option
        1, which the OA shows first), or with `no_preference` answers 0; otherwise the nearer
        option with probability Φ(Δ/σ).
        """
        lapse = self.lapses(f"choice/{question}")
        if lapse is not None:
            return lapse
        d1, d2 = self._distance(parameter, option_1), self._distance(parameter, option_2)
        if self._same(parameter, d1, d2):
            return 0 if self.no_preference else 1
        return self._judged(d1, d2, self.noise[parameter], question)

    def _judge(
        self, parameter: str, option_1: Decimal, option_2: Decimal, sigma: float, question: str
    ) -> int:
        d1, d2 = self._distance(parameter, option_1), self._distance(parameter, option_2)
        return self._judged(d1, d2, sigma, question)

    def _judged(self, d1: float, d2: float, sigma: float, question: str) -> int:
        """The nearer option (distances `d1`, `d2`) with probability Φ(Δ/σ) (`p_nearer`)."""
        nearer = 1 if d1 <= d2 else 2
        if sigma <= 0:
            return nearer
        if draws(f"{self.seed}/choice/{question}")[0] < phi(abs(d1 - d2), sigma):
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
        p = phi(abs(c1 - c2), 1.0)
        return nearer if draws(f"{self.seed}/choice/{question}")[0] < p else 3 - nearer

    def identify(
        self,
        parameter: str,
        tuned: Decimal,
        moved: Decimal,
        tuned_slot: int,
        question: str,
        recognition: float | None = None,
    ) -> int:
        """Which slot (1 or 2) this person names as their own in an evaluation trial.

        Recognition from memory, its own noisier judgement: they name the handover that feels
        nearer their remembered ideal with the recognition noise (`recognition`, default this
        person's); a lapse answers at random, and one who feels no difference (below the
        threshold) guesses.
        """
        shown = (tuned, moved) if tuned_slot == 1 else (moved, tuned)
        key = f"identify/{question}"
        lapse = self.lapses(f"choice/{key}")
        if lapse is not None:
            return lapse
        if self.feels_same(parameter, shown[0], shown[1]):
            return 1 if draws(f"{self.seed}/guess/{key}")[0] < 0.5 else 2
        sigma = (self.recognition or self.noise)[parameter] if recognition is None else recognition
        return self._judge(parameter, shown[0], shown[1], sigma, key)

    def failure_draws(self, handover: str) -> tuple[float, float, float]:
        """The uniform draws deciding a weak pull, a fumble and a robot fault of one handover."""
        return draws(f"{self.seed}/failure/{handover}")

    def outcome(self, result: HandoverResult, handover: str) -> HandoverResult:
        """The robot's result with the modelled fumbles and robot faults applied.

        A robot fault is a `no_trajectory` (nothing moved: an empty timeline, no time); a
        fumble turns a successful handover into a `drop` (its timeline kept). A weak pull is
        not here: `person_timing` gives the simulation a pull that never reaches F_min.
        """
        _, fumble, fault = self.failure_draws(handover)
        if fault < self.robot_fault:
            return replace(
                result,
                success=False,
                failure="no_trajectory",
                reached=result.target,
                peak_speed=0.0,
                release_force=0.0,
                duration=0.0,
                timeline=(),
            )
        if result.success and fumble < self.fumble:
            return replace(result, success=False, failure="drop")
        return result

    def person_timing(self, values: Mapping[str, Decimal], handover: str) -> PersonTiming:
        """The timing of one handover: slower to react and to pull, and longer to settle
        afterwards, the further it is from their ideal (mean distance in steps over the
        parameters), with a ±5% jitter on the reaction and the pull."""
        first, second, _ = draws(f"{self.seed}/timing/{handover}")
        off = sum(self._distance(name, values[name]) for name in self.ideal) / max(
            len(self.ideal), 1
        )
        jitter = 1.0 + 0.05 * (first * 2.0 - 1.0)
        pull_jitter = 1.0 + 0.05 * (second * 2.0 - 1.0)
        timing = replace(
            self.timing,
            reaction_time=(self.timing.reaction_time + self.discomfort_delay * off) * jitter,
            pull_rate=self.timing.pull_rate / (1.0 + self.discomfort_pull * off) * pull_jitter,
            rest_time=self.timing.rest_time + self.discomfort_rest * off,
        )
        release = self.release
        if (
            release is not None
            and release in values
            and self.failure_draws(handover)[0] < self.weak_pull
        ):
            # a weak pull: it tops out below F_min, and the robot times out (no_release)
            timing = replace(timing, max_pull=0.7 * float(values[release]))
        return clip_person(timing)

    def _distance(self, parameter: str, value: Decimal) -> float:
        return abs(float(value) - self.ideal[parameter]) / self.steps[parameter]


def phi(delta: float, sigma: float) -> float:
    """Φ(Δ/σ): the chance of choosing the nearer option, Δ nearer than the other (σ > 0)."""
    return 0.5 * (1.0 + math.erf(delta / (sigma * math.sqrt(2.0))))


@functools.lru_cache(maxsize=1 << 16)
def draws(stream: str) -> tuple[float, float, float]:
    """The first three uniform draws of `random.Random(stream)`, the stream of one answer.

    Remembered (the most recent 65,536 streams): seeding is most of an answer's cost, and the
    same person meets the same question again in another reading of a study, at another point
    of a fit's search or another noise of a calibration.
    """
    rng = random.Random(stream)
    return rng.random(), rng.random(), rng.random()


def seed_for(seed: int, index: int) -> int:
    """The seed of the `index`-th person of a cohort or study with seed `seed` (31 bits)."""
    digest = hashlib.sha256(f"{seed}/participant/{index}".encode()).hexdigest()
    return int(digest[:8], 16) & 0x7FFFFFFF


def draw(protocol: Protocol, seed: int, pop: Population | None = None) -> SimulatedParticipant:
    """The simulated participant of `seed`: the same seed gives the same person."""
    pop = pop or protocol.population
    rng = random.Random(f"{seed}/person")
    dominant = "right" if random.Random(f"{seed}/hand").random() < pop.p_right else "left"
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
                rng.random()  # (the draw of an older model's side; kept so the seeds stay)
                # the dominant hand's side: the robot's +y is the person's right
                sign = 1.0 if dominant == "right" else -1.0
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
    object_ideals = {  # no draw: a person's ideal for an object is theirs, moved
        held.name: {
            name: min(
                max(
                    value + held.ideal_shift.get(name, 0.0),
                    float(protocol.parameters[name].minimum),
                ),
                float(protocol.parameters[name].maximum),
            )
            for name, value in ideal.items()
        }
        for held in protocol.objects.values()
        if held.ideal_shift
    }
    return SimulatedParticipant(
        seed=seed,
        ideal=ideal,
        noise=dict(pop.noise),
        steps={name: float(p.step) for name, p in protocol.parameters.items()},
        timing=timing,
        discomfort_delay=pop.discomfort_delay,
        discomfort_pull=pop.discomfort_pull,
        discomfort_rest=pop.discomfort_rest,
        recognition=dict(pop.recognition_noise),
        threshold=dict(pop.thresholds),
        lapse=pop.lapse,
        dominant=dominant,
        weak_pull=pop.weak_pull,
        fumble=pop.fumble,
        robot_fault=pop.robot_fault,
        reset_time=pop.reset_time,
        speaking_rate=pop.speaking_rate,
        no_preference=pop.no_preference,
        release=next((n for n, p in protocol.parameters.items() if p.control == "f_min"), None),
        object_ideals=object_ideals,
    )
