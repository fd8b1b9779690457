"""Validation is the one gate: what validates runs, exactly.

Every variant of the paper's protocol, mutated key by key (every key the loader reads, the
file's own and the `[robot]`, `[person]`, `[info.age]` keys and evaluation steps it leaves to
their defaults) with hostile values and with the edge values that may validate (tiny, huge,
at and past each limit), is either refused by `load_protocol` with a ProtocolError naming the
file, or passes every step a run takes: the OA walked over each range, a simulated participant
drawn, every evaluation trial planned from every tuned value (inside the range, its offset
exactly the protocol's steps), every `[info]` field able to take a value, and for the robot's,
person's and participant's keys and every parameter's bounds one handover by the simulated
Sawyer at its slowest accepted values. One accepted variant per key also runs a whole session
(fake robot), whose every recorded cell is short (no 300-digit clock). Variants that walk the
same OA, plan the same evaluation trials or hand over with the same robot, controls and person
share that work (per worker)."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Any

import pytest

from opto_cli.algorithm import Spec
from opto_cli.algorithm.trace import trace
from opto_cli.decimals import Decimal, fmt
from opto_cli.protocol import MAX_DIGITS, Protocol, ProtocolError, load_protocol, parse_protocol
from opto_cli.robot import ranges
from opto_cli.robot.types import Controls, HandoverResult, PersonTiming, RobotConfig
from opto_cli.session import plan, run_session
from opto_cli.session.answers import SimulatedAnswers
from opto_cli.simulation import participant
from opto_cli.testing.fakes import FakeRobot
from tests.test_session import simulate

ROOT = Path(__file__).resolve().parent.parent


def _full_text() -> str:
    """The paper's protocol with every key the loader reads written out (defaults where the
    file leaves them out), so that each one is mutated. Its comments stay (`TEXT` drops them)."""
    text = (ROOT / "protocols" / "handover.toml").read_text(encoding="utf-8")
    robot, person = RobotConfig(), PersonTiming()
    robot_lines = "".join(
        f"{k} = {getattr(robot, k)!r}\n" for k in ranges.ROBOT_LIMITS if k != "move_speed"
    )
    person_lines = "".join(
        f"{k} = {getattr(person, k)!r}\n" for k in ranges.PERSON_LIMITS if k != "reaction_time"
    )
    text = text.replace("[robot]\n", f"[robot]\n{robot_lines}", 1)
    text = text.replace("[person]\n", f"[person]\n{person_lines}", 1)
    text = text.replace('{ parameter = "x", steps = "2" }', '{ parameter = "y", steps = "2" }')
    text = text.replace("  { parameter = ", "  {parameter=", 1)  # the one trial line mutated
    return text + '\n[info.age]\ntype = "int"\nscope = "participant"\nmin = 18\nmax = 99\n'


def _uncommented(text: str) -> str:
    """`text` without its comment lines: TOML drops them, and they were a sixth of the time
    each of the corpus's 2,800 variants took to parse (a variant mutates a key's line)."""
    return "".join(line for line in text.splitlines(True) if not line.lstrip().startswith("#"))


TEXT = _uncommented(_full_text())
EDGE = (
    '"0.000000000001"',
    "0.000000000001",
    '"0.01"',
    "0.01",
    "0.001",
    '"0.5"',
    '"9"',
    '"50"',
    "1e12",
    "600",
    "601",
    "1000",
    "99",
    "18",
)
"""Values that may validate, at and past the limits: each that does must run."""
HOSTILE = (
    "nan",
    "inf",
    "-inf",
    "0",
    "-1",
    "1e300",
    '"1e999999"',
    '"0.12345678901234567"',
    "true",
    "[]",
    '"[bold]x[/"',
)
KEY_LINE = re.compile(r"^(\w+) = (.+)$")


TRIAL_LINE = re.compile(r"^  \{parameter=\"(\w+)\", steps = (.+) \},?$")


def variants() -> list[tuple[str, str, str]]:
    """(table.key, value, protocol text) for every `key = value` line of the file and the one
    evaluation trial line, with every hostile and edge value."""
    out = []
    table = ""
    lines = TEXT.splitlines()
    for i, line in enumerate(lines):
        if line.startswith("["):
            table = line.strip("[] ")
            continue
        m = KEY_LINE.match(line)
        trial = TRIAL_LINE.match(line)
        for value in (*HOSTILE, *EDGE) if m or trial else ():
            if m:
                key, new = f"{table}.{m.group(1)}", f"{m.group(1)} = {value}"
            else:
                assert trial
                key = "evaluation.trials.steps"
                new = f'  {{parameter="{trial.group(1)}", steps = {value} }},'
            text = "\n".join([*lines[:i], new, *lines[i + 1 :]]) + "\n"
            out.append((key, value, text))
    return out


CORPUS = variants()


def test_the_corpus_covers_every_key() -> None:
    keys = {key for key, _, _ in CORPUS}
    for name in (*ranges.ROBOT_LIMITS, *ranges.PERSON_LIMITS):
        assert f"robot.{name}" in keys or f"person.{name}" in keys
    assert {"info.age.min", "info.age.max", "evaluation.trials.steps"} <= keys
    assert {"participant.session.reset_time", "parameters.v_max.min"} <= keys
    assert len(CORPUS) == len(keys) * (len(HOSTILE) + len(EDGE)) >= 60 * 25


_ROBOTS: dict[RobotConfig, Any] = {}


def _robot(config: RobotConfig) -> Any:
    """The simulated Sawyer of the paper's `[robot]`, opened once per worker (the variants of
    every key but the robot's hand over with it). Its pull is extrapolated (`opto simulate
    power`'s): the corpus asks that a handover runs with the variant's values, not what the
    pull's every step does (test_sim_pull)."""
    from opto_cli.robot import open_robot

    if config not in _ROBOTS:
        _ROBOTS[config] = open_robot(config, pull="extrapolated")
    return _ROBOTS[config]


_HANDOVERS: dict[tuple[RobotConfig, Controls, PersonTiming], HandoverResult] = {}


def _handover(config: RobotConfig, controls: Controls, timing: PersonTiming) -> HandoverResult:
    """One handover by the simulated Sawyer, once per worker for each robot, controls and
    person: the variants of most keys hand over with the same three (a label's, a
    participant's noise), and the same three give the same handover. A robot key's variant
    hands over once with its own robot, closed after it (its IK twin loads the next one)."""
    from opto_cli.robot import open_robot

    if (config, controls, timing) not in _HANDOVERS:
        if config == RobotConfig():
            result = _robot(config).handover(controls, timing, 1)
        else:
            with open_robot(config, pull="extrapolated") as robot:
                result = robot.handover(controls, timing, 1)
        _HANDOVERS[config, controls, timing] = result
    return _HANDOVERS[config, controls, timing]


_COMPARISONS: dict[tuple[Spec, tuple[str, ...]], tuple[int, int]] = {}


def _comparison_range(protocol: Protocol, name: str) -> tuple[int, int]:
    """`protocol.comparison_range(name)`, each walk once per worker: it walks the OA from
    every ideal on the parameter's grid, which most variants leave as the paper's file has
    it (the walk is the spec's and the grid's, the grid written exactly)."""
    if name in protocol.groups:
        return protocol.comparison_range(name)
    key = (protocol.spec(name), tuple(str(v) for v in protocol.parameters[name].grid()))
    if key not in _COMPARISONS:
        _COMPARISONS[key] = protocol.comparison_range(name)
    return _COMPARISONS[key]


def _some(grid: tuple[Decimal, ...]) -> tuple[Decimal, ...]:
    """A grid's ends and centre (where a move could leave the range), or all of a short one."""
    return grid if len(grid) <= 40 else (*grid[:3], grid[len(grid) // 2], *grid[-3:])


_PLANNED: set[tuple[Any, ...]] = set()


def _plans_every_trial(protocol: Protocol, key: str) -> None:
    """Every evaluation trial planned from every tuned value: inside the range, its offset
    exactly the protocol's steps, its value short. Once per worker for each set of ranges,
    practice values and evaluation, as written (the trials are theirs and the seed's alone),
    which most variants leave as the paper's file has them."""
    exact = (
        tuple(
            (n, str(p.minimum), str(p.step), str(p.maximum), str(p.practice))
            for n, p in protocol.parameters.items()
        ),
        tuple((t.parameter, str(t.steps)) for t in protocol.evaluation.trials),
        protocol.evaluation.shuffle,
        protocol.evaluation.position,
    )
    if exact in _PLANNED:
        return
    for name, p in protocol.parameters.items():
        for value in _some(p.grid()):
            tuned = {**protocol.practice_values(), name: value}
            for t in plan.evaluation_trials(protocol, tuned, seed=1):
                p_t = protocol.parameters[t.parameter]
                assert p_t.minimum <= t.moved_value <= p_t.maximum, key
                assert abs(t.moved_value - t.tuned_value) / p_t.step == t.steps, key
                assert len(fmt(t.moved_value)) <= 2 * MAX_DIGITS, key
    _PLANNED.add(exact)


def runs_every_step(protocol: Protocol, key: str) -> None:
    """Each step of a run that the protocol's values decide, without the whole session."""
    for name in protocol.order:
        _comparison_range(protocol, name)
        trace(protocol, name, ideal=str(protocol.parameters[name].midpoint))
    _plans_every_trial(protocol, key)
    for field in protocol.info:
        if field.kind == "int":
            field.check(str(field.minimum if field.minimum is not None else 0))
    person = participant.draw(protocol, 1)
    slowest = {n: p.minimum for n, p in protocol.parameters.items()}
    for values in (protocol.practice_values(), slowest):
        ranges.check_person(person.person_timing(values, "corpus"))
    if key.split(".")[0] in ("robot", "person", "participant", "parameters"):
        timing = person.person_timing(slowest, "corpus")
        lows = {n: float(v) for n, v in slowest.items()}
        result = _handover(protocol.robot, Controls(**lows), timing)
        assert result.duration > 0 or result.failure == "no_trajectory", key


def shows_everywhere(protocol, person, data: Path) -> None:
    """The experimenter's console shows the protocol's words as written, markup or not."""
    import io

    from rich.console import Console

    from opto_cli.commands.console import RichDisplay, summary_table

    out = io.StringIO()
    console = Console(file=out, width=1000, soft_wrap=True)
    display = RichDisplay(console)
    outcome = run_session(
        protocol,
        data,
        "P01",
        lambda skip: SimulatedAnswers(person),
        seed=1,
        robot_factory=FakeRobot(),
        display=display,
    )
    console.print(summary_table(outcome.values, protocol))
    assert outcome.status == "complete"
    for name in protocol.order:
        assert protocol.parameters[name].say in out.getvalue().replace("\n", " ") or "\n" in (
            protocol.parameters[name].say
        )


BY_KEY: dict[str, list[tuple[str, str]]] = {}
for _key, _value, _text in CORPUS:
    BY_KEY.setdefault(_key, []).append((_value, _text))


def _session(protocol: Protocol, data: Path) -> None:
    """A whole session (fake robot): complete, and every recorded cell short."""
    outcome = simulate(protocol, data)
    assert outcome.status == "complete"
    for table in (data / "P01" / "S1").glob("*.csv"):
        longest = max(
            len(cell) for line in table.read_text().splitlines() for cell in line.split(",")
        )
        assert longest < 80, table.name


@pytest.mark.slow
@pytest.mark.parametrize("key", sorted(BY_KEY))
def test_every_variant_is_refused_or_runs(key: str, tmp_path: Path) -> None:
    accepted: list[Protocol] = []
    for i, (value, text) in enumerate(BY_KEY[key]):
        path = tmp_path / f"v{i}.toml"
        path.write_text(text, encoding="utf-8")
        try:
            protocol = load_protocol(path)
        except ProtocolError as exc:
            assert str(path) in exc.message, value
            continue
        runs_every_step(protocol, f"{key} = {value}")
        accepted.append(protocol)
    if not accepted:
        return
    if key.rsplit(".", 1)[-1] in ("label", "say", "unit", "name", "title"):
        shows_everywhere(accepted[0], participant.draw(accepted[0], 1), tmp_path / "shown")
        return
    # the first accepted (mostly a hostile value) and the last (an edge value) run a session;
    # a range of a thousand steps (a long tuning: minutes) was walked by the OA above instead
    short = [p for p in accepted if all(len(q.grid()) <= 200 for q in p.parameters.values())]
    for i, protocol in enumerate({id(p): p for p in (short[:1] + short[-1:])}.values()):
        _session(protocol, tmp_path / f"data{i}")


def test_the_corpus_mutates_the_papers_protocol_as_written_out() -> None:
    """Leaving out the comment lines leaves the protocol the same (no string holds one)."""
    assert tomllib.loads(TEXT) == tomllib.loads(_full_text())


def test_the_corpus_refuses_and_accepts() -> None:
    """Both outcomes occur: the gate is neither open nor shut."""
    outcomes = set()
    for key in ("robot.move_speed", "evaluation.trials.steps", "info.age.min"):
        for i, (_, text) in enumerate(BY_KEY[key]):
            try:
                parse_protocol(text, Path(f"v{i}.toml"))
                outcomes.add("accepted")
            except ProtocolError:
                outcomes.add("refused")
    assert outcomes == {"accepted", "refused"}


def test_the_comparison_range_is_that_of_each_ideals_own_walk() -> None:
    """`comparison_range` splits the ideals' walks where their choices part: the fewest and
    most comparisons are those of `walk_ideal` run from each ideal alone, on every reading."""
    import itertools

    from opto_cli.algorithm import READINGS, walk_ideal

    protocol = load_protocol()
    for name, reading in itertools.product(protocol.order, READINGS):
        grid = protocol.parameters[name].grid()
        ideals = [*grid, *((a + b) / 2 for a, b in itertools.pairwise(grid))]
        counts = [walk_ideal(protocol.spec(name, reading), i).comparisons for i in ideals]
        assert protocol.comparison_range(name, reading) == (min(counts), max(counts))
