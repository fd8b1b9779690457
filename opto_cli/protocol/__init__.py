"""Load and validate a study protocol (TOML) into frozen objects.

A bad file is rejected with one `ProtocolError` naming the file, the key and what was expected,
so that `opto protocol validate` and every command that reads a protocol can show it as is.
"""

from __future__ import annotations

import bisect
import dataclasses
import functools
import hashlib
import itertools
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import opto_cli
from opto_cli import algorithm
from opto_cli.algorithm import stochastic_settings
from opto_cli.decimals import WHOLE_DIGITS, fmt, parse_whole
from opto_cli.errors import OptoError
from opto_cli.limits import INFO_CHARS, PROTOCOL_BYTES, TOO_DEEP, UnreadableError, read_input
from opto_cli.protocol._fields import MAX_DIGITS, Fields, ProtocolError, is_number, kind_of
from opto_cli.protocol._objects import Blocks, HandedObject, ObjectReader
from opto_cli.protocol._parameters import PARAMETER_NAME, Parameter, ParameterReader
from opto_cli.robot import ranges
from opto_cli.robot.config import PersonTiming, RobotConfig
from opto_cli.robot.controls import Controls
from opto_cli.robot.controls import defaults as controls_defaults
from opto_cli.simulation.population import Population, PopulationError, parse_population
from opto_cli.vocab import PARTICIPANT_ID

if TYPE_CHECKING:
    from opto_cli.algorithm import stochastic as stochastic_mod

__all__ = [
    "DEFAULT_INFO",
    "MAX_DIGITS",
    "PARAMETER_NAME",
    "Blocks",
    "Evaluation",
    "EvaluationTrial",
    "HandedObject",
    "InfoField",
    "Parameter",
    "Protocol",
    "ProtocolError",
    "default_protocol_path",
    "load_protocol",
    "parse_protocol",
]

Position = Literal["random", "first", "second"]


@dataclass(frozen=True)
class EvaluationTrial:
    """One evaluation trial: the tuned handover against one with `parameter` moved `steps`."""

    parameter: str
    steps: Decimal


@dataclass(frozen=True)
class Evaluation:
    """The evaluation phase: its trials, where the tuned handover is shown, in what order."""

    trials: tuple[EvaluationTrial, ...]
    position: Position
    shuffle: bool
    blind: bool = True
    """The experimenter's screen hides which handover is tuned and the values until the end."""


@dataclass(frozen=True)
class InfoField:
    """One item of session information (PsychoPy's experiment-info dialog, declared here)."""

    name: str
    label: str
    scope: Literal["participant", "session"]
    kind: Literal["text", "int", "choice"] = "text"
    minimum: int | None = None
    maximum: int | None = None
    choices: tuple[str, ...] = ()

    def check(self, text: str) -> str:
        """The value as stored, or ValueError saying what this field takes."""
        value = " ".join(text.split())
        if len(value) > INFO_CHARS:
            raise ValueError(f"{self.name}: {len(value):,} characters; at most {INFO_CHARS:,}")
        if self.kind == "int":
            try:
                number = parse_whole(value)
            except ValueError as exc:
                raise ValueError(f"{self.name}: {exc}") from None
            if (self.minimum is not None and number < self.minimum) or (
                self.maximum is not None and number > self.maximum
            ):
                raise ValueError(f"{self.name}: {number} is outside {self.minimum}–{self.maximum}")
            return str(number)
        if self.kind == "choice":  # any case; a unique beginning stands for its choice (f)
            typed = value.strip().casefold()
            for choice in self.choices:
                if choice.casefold() == typed:
                    return choice
            starts = [c for c in self.choices if typed and c.casefold().startswith(typed)]
            if len(starts) == 1:
                return starts[0]
            raise ValueError(
                f"{self.name}: {value!r} is not one of {', '.join(self.choices)}"
                + (f" (it begins {' and '.join(starts)})" if starts else "")
            )
        return value


DEFAULT_INFO: tuple[InfoField, ...] = (
    InfoField("experimenter", "Experimenter", "session"),
    InfoField("age", "Age (years)", "participant", "int", 18, 99),
    InfoField(
        "gender",
        "Gender",
        "participant",
        "choice",
        choices=("female", "male", "non-binary", "prefer not to say"),
    ),
    InfoField(
        "handedness",
        "Handedness",
        "participant",
        "choice",
        choices=("right", "left", "ambidextrous"),
    ),
    InfoField("notes", "Notes", "session"),
)
"""Asked when a protocol has no `[info]`: what the paper's Participants paragraph reports."""


@functools.lru_cache(maxsize=1024)
def _spec(
    minimum: str, step: str, maximum: str, reading: str, same_choice_limit: int
) -> algorithm.Spec:
    """An OA spec (frozen), made and checked once per set of values (`Protocol.spec`)."""
    return algorithm.Spec(
        Decimal(minimum), Decimal(step), Decimal(maximum), reading, same_choice_limit
    )


@dataclass(frozen=True)
class Protocol:
    """A validated study protocol."""

    path: Path
    sha256: str
    name: str
    title: str
    parameters: Mapping[str, Parameter]
    order: tuple[str, ...]
    reading: str
    same_choice_limit: int
    practice_before: int
    practice_after: int
    evaluation: Evaluation
    robot: RobotConfig
    person: PersonTiming
    population: Population
    """Where simulated participants come from (`[participant]`, typed)."""
    stochastic: stochastic_settings.Settings
    """`[oa.stochastic]`: the group the stochastic reading tunes together, and its limits
    (the algorithm study's `stochastic` reading)."""
    text: str = dataclasses.field(default="", repr=False, compare=False)
    """The file's text as read: it travels with every session (`session.json`)."""
    scripts: Mapping[str, str] = dataclasses.field(default_factory=dict)
    """`[script]`: what the experimenter reads aloud before each phase (by phase name)."""
    info: tuple[InfoField, ...] = ()
    """`[info]`: the session information asked at the start (`DEFAULT_INFO` when absent)."""
    objects: Mapping[str, HandedObject] = dataclasses.field(default_factory=dict)
    """`[objects.NAME]`: what is handed over (empty: the robot's own object, no `object` column)."""
    blocks: Blocks | None = None
    """`[blocks]`: the object of each block (the protocol once per object); None without objects."""
    groups: Mapping[str, stochastic_settings.Settings] = dataclasses.field(default_factory=dict)
    """`[oa.groups.NAME]`: parameters a session tunes together (the stochastic reading), each
    group at its parameters' place in `order`."""

    @functools.cached_property
    def steps(self) -> tuple[str, ...]:
        """What the tuning phase tunes, in order: each parameter of `order` on its own, and
        each group (by its name) once, in place of its parameters. Worked out once (the
        protocol is frozen): a session's plan asks at every step."""
        out: list[str] = []
        for name in self.order:
            unit = self.group_of(name) or name
            if unit not in out:
                out.append(unit)
        return tuple(out)

    def group_of(self, parameter: str) -> str | None:
        """The group that tunes `parameter`, if one does."""
        return next((g for g, s in self.groups.items() if parameter in s.group), None)

    def spec(self, name: str, reading: str | None = None) -> algorithm.Spec:
        """The OA spec of one parameter, under the protocol's reading unless one is given."""
        p = self.parameters[name]
        bounds = (str(p.minimum), str(p.step), str(p.maximum))  # exact: 0.10 is not 0.1 here
        return _spec(*bounds, reading or self.reading, self.same_choice_limit)

    def stochastic_spec(
        self, seed: str, settings: stochastic_settings.Settings | None = None
    ) -> stochastic_mod.Spec:
        """The stochastic tuner of the group (`[oa.stochastic]`, or one of `groups`), starting
        at the practice values."""
        from opto_cli.algorithm import stochastic as stochastic_mod

        s = settings or self.stochastic
        dims = tuple(
            stochastic_mod.Dimension(
                name=name, minimum=p.minimum, step=p.step, maximum=p.maximum, start=p.practice
            )
            for name in s.group
            for p in (self.parameters[name],)
        )
        return stochastic_mod.Spec(
            dimensions=dims,
            max_comparisons=s.max_comparisons,
            max_rejections=s.max_rejections,
            scale=s.scale,
            seed=seed,
        )

    def practice_values(self) -> dict[str, Decimal]:
        return {name: p.practice for name, p in self.parameters.items()}

    def practice_params(self) -> Controls:
        return self.controls(self.practice_values())

    def controls(self, values: Mapping[str, Decimal]) -> Controls:
        """The robot's float controls from the parameters' exact values (the only place Decimal
        meets float); a control no parameter sets runs at its default, or at the `[robot]`
        setting that is its default (`release_delay`, `move_speed` for `retract_speed`)."""
        return Controls(
            {
                **controls_defaults(self.robot),
                **{p.control: float(values[n]) for n, p in self.parameters.items()},
            }
        )

    def parameter_of(self, control: str) -> Parameter | None:
        """The parameter that sets `control`, if one does."""
        return next((p for p in self.parameters.values() if p.control == control), None)

    def comparison_range(self, name: str, reading: str | None = None) -> tuple[int, int]:
        """Fewest and most comparisons for a participant who answers consistently.

        Walks the OA for an ideal at every grid value and halfway between neighbours; a
        group (`name` one of `groups`) stops after max_rejections (the reference kept each
        time) or max_comparisons, whichever comes first, at the most max_comparisons.
        """
        if name in self.groups:
            g = self.groups[name]
            return min(g.max_rejections, g.max_comparisons), g.max_comparisons
        grid = self.parameters[name].grid()
        ideals = list(grid) + [(a + b) / 2 for a, b in itertools.pairwise(grid)]
        counts = _ideal_walk_lengths(self.spec(name, reading), ideals)
        return min(counts), max(counts)


def _ideal_walk_lengths(spec: algorithm.Spec, ideals: list[Decimal]) -> list[int]:
    """`algorithm.walk_ideal(spec, ideal).comparisons` for every ideal (in no set order), the
    walks' shared first pairs taken once: the ideals are split at each pair by the choice
    `walk_ideal` makes for each of them, so a choice is made once for all the ideals that make
    it there (a thousand-step range walks its 2,001 ideals with half the choices). The ideals
    are kept sorted, so a split is a bisection: `nearer` picks a pair's first option for a run
    of them at that option's end (every one, when the two are equal). An ideal left alone
    walks on as `walk_ideal` does."""
    lengths: list[int] = []
    pending: list[tuple[algorithm.State, list[Decimal]]] = [(algorithm.start(spec), sorted(ideals))]
    while pending:
        state, here = pending.pop()
        if state.done:
            lengths += [state.comparisons] * len(here)
            continue
        pair = state.pair
        if len(here) == 1:  # no split left: the rest is this ideal's `walk_ideal` loop
            (ideal,) = here
            while not state.done:
                state = state.choose(algorithm.nearer(state.pair, ideal))
            lengths.append(state.comparisons)
            continue
        if pair[0] <= pair[1]:  # the first option's run is the low end
            cut = bisect.bisect_left(here, True, key=lambda i: algorithm.nearer(pair, i) == 2)
            first, second = here[:cut], here[cut:]
        else:
            cut = bisect.bisect_left(here, True, key=lambda i: algorithm.nearer(pair, i) == 1)
            first, second = here[cut:], here[:cut]
        pending.extend((state.choose(c), part) for c, part in ((1, first), (2, second)) if part)
    return lengths


def default_protocol_path() -> Path:
    """The paper's protocol: the checkout's `protocols/handover.toml`, or the installed copy."""
    found = opto_cli.shipped_file("handover.toml")
    if found is not None:
        return found
    raise OptoError(
        "the default protocol protocols/handover.toml is not installed",
        hint="Pass one with --protocol FILE.",
    )


def load_protocol(path: Path | None = None) -> Protocol:
    """Read, validate and freeze a protocol file (the default one when `path` is None)."""
    path = path if path is not None else default_protocol_path()
    try:
        raw = read_input(path, PROTOCOL_BYTES)
    except UnreadableError as exc:
        raise ProtocolError(path, None, exc.reason) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ProtocolError(path, None, "is not UTF-8 text") from None
    return parse_protocol(text, path, hashlib.sha256(raw).hexdigest())


def parse_protocol(text: str, origin: Path, sha256: str | None = None) -> Protocol:
    """Validate a protocol's text; `origin` names it in errors (a file, or a session.json).

    Sessions carry their protocol's text, so `opto analyze` rebuilds it from there with this.
    """
    digest = sha256 or hashlib.sha256(text.encode("utf-8")).hexdigest()
    try:
        data = tomllib.loads(text.removeprefix("\ufeff"))  # a byte-order mark is fine
    except tomllib.TOMLDecodeError as exc:
        raise ProtocolError(origin, None, f"is not valid TOML: {exc}") from None
    except RecursionError:
        raise ProtocolError(origin, None, TOO_DEEP) from None
    return dataclasses.replace(_Reader(origin).protocol(data, digest), text=text)


OA_KEYS = ("reading", "same_choice_limit", "order", "stochastic", "groups")
"""The keys `[oa]` takes; any other (a typo such as `[oa.grups]`) is refused, naming them."""


class _Reader(Fields):
    """The whole protocol, with the file's path at hand; its parameters are `ParameterReader`'s."""

    def protocol(self, data: Mapping[str, Any], sha256: str) -> Protocol:
        self.unknown(
            data,
            (
                "study",
                "oa",
                "parameters",
                "practice",
                "evaluation",
                "robot",
                "person",
                "participant",
                "script",
                "info",
                "objects",
                "blocks",
            ),
            "",
        )
        study = self.table(data, "study")
        name = self.get(study, "name", "study.", str, "a short name")
        title = study.get("title", name)
        params = ParameterReader(self.path)
        parameters = params.parameters(self.table(data, "parameters"))
        oa_table = self.table(data, "oa")
        self.unknown(oa_table, OA_KEYS, "oa.")
        reading = self.get(
            oa_table, "reading", "oa.", str, f"one of {', '.join(algorithm.READINGS)}"
        )
        if reading not in algorithm.READINGS:
            raise self.error(
                "oa.reading", f"expected one of {', '.join(algorithm.READINGS)}, got {reading!r}"
            )
        limit = self.get(oa_table, "same_choice_limit", "oa.", int, "a whole number ≥ 2")
        if limit < 2:
            raise self.error("oa.same_choice_limit", f"expected a whole number ≥ 2, got {limit}")
        order = params.order(oa_table, parameters)
        stochastic = oa_table.get("stochastic", {})
        if not isinstance(stochastic, dict):
            raise self.error("oa.stochastic", f"expected a table, got {kind_of(stochastic)}")
        try:
            settings = stochastic_settings.parse_settings(
                stochastic, parameters, params.default_group(parameters)
            )
        except stochastic_settings.SettingsError as exc:
            raise self.error(f"oa.stochastic.{exc.key}", exc.expected) from None
        groups = params.groups(oa_table.get("groups", {}), parameters, order)
        practice = self.table(data, "practice")
        before = self.count(practice, "before", "practice.")
        after = self.count(practice, "after", "practice.")
        evaluation = self.evaluation(self.table(data, "evaluation"), parameters)
        robot = self.dataclass_table(data.get("robot", {}), "robot", RobotConfig)
        person = self.dataclass_table(data.get("person", {}), "person", PersonTiming)
        for key, check, value in (
            ("robot", ranges.check_config, robot),
            ("person", ranges.check_person, person),
        ):
            try:
                check(value)
            except ranges.LimitError as exc:
                raise self.error(f"{key}.{exc.key}", exc.expected) from None
        participant = data.get("participant", {})
        if not isinstance(participant, dict):
            raise self.error("participant", f"expected a table, got {kind_of(participant)}")
        midpoints = {n: float(p.midpoint) for n, p in parameters.items()}
        try:
            population = parse_population(participant, midpoints, person)
        except PopulationError as exc:
            raise self.error(f"participant.{exc.key}", exc.expected) from None
        try:
            ranges.check_person(population.timing)
        except ranges.LimitError as exc:
            raise self.error(f"participant.timing.{exc.key}", exc.expected) from None
        proto = Protocol(
            path=self.path,
            sha256=sha256,
            name=name,
            title=str(title),
            parameters=parameters,
            order=order,
            reading=reading,
            same_choice_limit=limit,
            practice_before=before,
            practice_after=after,
            evaluation=evaluation,
            robot=robot,
            person=person,
            population=population,
            stochastic=settings,
            groups=groups,
            scripts=self.scripts(data.get("script", {})),
            info=self.info(data.get("info")),
            **self.objects(data, parameters),
        )
        for name in order:  # the reading's own limits on a range (e.g. bayes: at most 33 values)
            try:
                proto.spec(name)
            except ValueError as exc:
                raise self.error(
                    f"parameters.{name}", f"{exc} (oa.reading = {reading!r})"
                ) from None
        return proto

    def objects(
        self, data: Mapping[str, Any], parameters: Mapping[str, Parameter]
    ) -> dict[str, Any]:
        """`objects` and `blocks` for `Protocol` (neither when the protocol declares none)."""
        if "objects" not in data and "blocks" not in data:
            return {}
        reader = ObjectReader(self.path)
        objects = reader.objects(data["objects"], parameters) if "objects" in data else {}
        if "blocks" not in data:
            raise self.error(
                "blocks", 'missing table (expected objects = ["NAME", …], the object of each block)'
            )
        return {"objects": objects, "blocks": reader.blocks(data["blocks"], objects)}

    def count(self, table: Mapping[str, Any], key: str, where: str) -> int:
        value: int = self.get(table, key, where, int, "a whole number of handovers ≥ 0")
        if value < 0:
            raise self.error(f"{where}{key}", f"expected a whole number ≥ 0, got {value}")
        return value

    def evaluation(
        self, table: Mapping[str, Any], parameters: Mapping[str, Parameter]
    ) -> Evaluation:
        self.unknown(table, ("position", "shuffle", "trials", "blind"), "evaluation.")
        blind = table.get("blind", True)
        if not isinstance(blind, bool):
            raise self.error("evaluation.blind", f"expected true or false, got {blind!r}")
        position = table.get("position", "random")
        if position not in ("random", "first", "second"):
            raise self.error(
                "evaluation.position", f"expected random, first or second, got {position!r}"
            )
        shuffle = table.get("shuffle", False)
        if not isinstance(shuffle, bool):
            raise self.error("evaluation.shuffle", f"expected true or false, got {shuffle!r}")
        raw = self.get(table, "trials", "evaluation.", list, "a list of {parameter, steps}")
        trials = []
        for i, item in enumerate(raw):
            where = f"evaluation.trials[{i}]."
            if not isinstance(item, dict):
                raise self.error(where[:-1], f"expected {{parameter, steps}}, got {kind_of(item)}")
            self.unknown(item, ("parameter", "steps"), where)
            name = self.get(item, "parameter", where, str, "a parameter name")
            if name not in parameters:
                raise self.error(
                    f"{where}parameter",
                    f"unknown parameter {name!r}; expected one of: {', '.join(parameters)}",
                )
            steps = self.decimal(item, "steps", where)
            if steps <= 0:
                raise self.error(
                    f"{where}steps", f"expected a positive number of steps, got {fmt(steps)}"
                )
            p = parameters[name]
            move, room = steps * p.step, (p.maximum - p.minimum) / 2
            if move > room:
                raise self.error(
                    f"{where}steps",
                    f"expected at most {fmt(room / p.step)} steps of {fmt(p.step)} (half the "
                    f"range {fmt(p.minimum)}–{fmt(p.maximum)}: a move toward the centre from "
                    f"any tuned value stays inside it), got {fmt(steps)}",
                )
            exponent = move.normalize().as_tuple().exponent
            assert isinstance(exponent, int)
            if exponent < -MAX_DIGITS:
                raise self.error(
                    f"{where}steps",
                    f"expected steps × step ({fmt(steps)} × {fmt(p.step)}) to have at most "
                    f"{MAX_DIGITS} decimals, got {fmt(move)}",
                )
            trials.append(EvaluationTrial(name, steps))
        return Evaluation(tuple(trials), position, shuffle, blind)

    def scripts(self, table: Any) -> dict[str, str]:
        """`[script]`: one read-aloud text per phase (`practice_before` … `evaluation`), and
        `evaluation_followup`, read instead of `evaluation` by an `opto evaluate` session on a
        later day than the tuning."""
        if not isinstance(table, dict):
            raise self.error("script", f"expected a table, got {kind_of(table)}")
        phases = (
            "practice_before",
            "tuning",
            "practice_after",
            "evaluation",
            "evaluation_followup",
        )
        self.unknown(table, phases, "script.")
        out = {}
        for phase in phases:
            if phase in table:
                text = self.get(table, phase, "script.", str, "the words read aloud")
                out[phase] = " ".join(text.split())
        return out

    def info(self, table: Any) -> tuple[InfoField, ...]:
        """`[info.NAME]` tables: label, scope (participant|session), and a typed check."""
        if table is None:
            return DEFAULT_INFO
        if not isinstance(table, dict):
            raise self.error("info", f"expected a table of fields, got {kind_of(table)}")
        fields = []
        for name, row in table.items():
            where = f"info.{name}."
            if not isinstance(row, dict):
                raise self.error(f"info.{name}", f"expected a table, got {kind_of(row)}")
            if not PARTICIPANT_ID.fullmatch(name):
                raise self.error(f"info.{name}", "expected a name of letters, digits, - and _")
            self.unknown(row, ("label", "scope", "type", "min", "max", "choices"), where)
            label = (
                self.get(row, "label", where, str, "the question's label")
                if "label" in (row)
                else name
            )
            scope = row.get("scope", "session")
            if scope not in ("participant", "session"):
                raise self.error(f"{where}scope", f"expected participant or session, got {scope!r}")
            kind = row.get("type", "text")
            if kind not in ("text", "int", "choice"):
                raise self.error(f"{where}type", f"expected text, int or choice, got {kind!r}")
            takes = {"min": "int", "max": "int", "choices": "choice"}
            for key, needs in takes.items():  # a key of another type's would do nothing
                if key in row and kind != needs:
                    raise self.error(
                        f"{where}{key}",
                        f'only a type = "{needs}" field takes {key}; this one is {kind}',
                    )
            low = high = None
            if kind == "int":
                low = self.get(row, "min", where, int, "a whole number") if "min" in row else None
                high = self.get(row, "max", where, int, "a whole number") if "max" in row else None
            choices: tuple[str, ...] = ()
            if kind == "choice":
                raw = self.get(row, "choices", where, list, "a list of answers")
                if not raw or not all(isinstance(c, str) and c for c in raw):
                    raise self.error(f"{where}choices", "expected a list of non-empty strings")
                choices = tuple(raw)
            for bound, number in (("min", low), ("max", high)):
                if number is not None and len(str(abs(number))) > WHOLE_DIGITS:
                    raise self.error(
                        f"{where}{bound}",
                        f"expected at most {WHOLE_DIGITS} digits (what a typed value may have), "
                        f"got {number}",
                    )
            if low is not None and high is not None and low > high:
                raise self.error(f"{where}min", f"expected min ≤ max, got min {low} and max {high}")
            fields.append(InfoField(name, label, scope, kind, low, high, choices))
        return tuple(fields)

    def dataclass_table(self, table: Any, key: str, cls: type[Any]) -> Any:
        if not isinstance(table, dict):
            raise self.error(key, f"expected a table, got {kind_of(table)}")
        fields = {f.name: f for f in dataclasses.fields(cls)}
        defaults = cls()
        values: dict[str, Any] = {}
        for name, value in table.items():
            full = f"{key}.{name}"
            if name not in fields:
                raise self.error(full, f"unknown key; expected one of: {', '.join(fields)}")
            default = getattr(defaults, name)
            if isinstance(default, tuple):
                if not (
                    isinstance(value, list)
                    and len(value) == len(default)
                    and all(is_number(v) for v in value)
                ):
                    raise self.error(
                        full, f"expected a list of {len(default)} numbers, got {value!r}"
                    )
                values[name] = tuple(float(v) for v in value)
            else:
                if not is_number(value):
                    raise self.error(full, f"expected a number, got {kind_of(value)} {value!r}")
                values[name] = float(value)
                if values[name] < 0:
                    raise self.error(full, f"expected a number ≥ 0, got {value!r}")
        return cls(**values)
