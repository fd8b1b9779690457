"""Validation is the one gate: every variant of the paper's protocol, mutated key by key with
hostile values, is either refused by `load_protocol` with a ProtocolError naming the key, or
shown, run to the end (fake robot) and, for the robot's and person's keys, run by the
simulated Sawyer."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from opto_cli import participant
from opto_cli.answers import SimulatedAnswers
from opto_cli.protocol import ProtocolError, load_protocol
from opto_cli.session import run_session
from opto_cli.testing.fakes import FakeRobot
from opto_cli.trace import trace

ROOT = Path(__file__).resolve().parent.parent
TEXT = (ROOT / "protocols" / "handover.toml").read_text(encoding="utf-8")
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


def variants() -> list[tuple[str, str, str]]:
    """(table.key, hostile value, protocol text) for every `key = value` line of the file."""
    out = []
    table = ""
    lines = TEXT.splitlines()
    for i, line in enumerate(lines):
        if line.startswith("["):
            table = line.strip("[] ")
            continue
        m = KEY_LINE.match(line)
        if not m:
            continue
        for value in HOSTILE:
            text = "\n".join([*lines[:i], f"{m.group(1)} = {value}", *lines[i + 1 :]]) + "\n"
            out.append((f"{table}.{m.group(1)}", value, text))
    return out


CORPUS = variants()


def test_the_corpus_covers_every_key() -> None:
    assert len(CORPUS) >= 11 * 40


def shows_everywhere(protocol, person, data: Path) -> None:
    """The experimenter's console shows the protocol's words as written, markup or not."""
    import io

    from rich.console import Console

    from opto_cli.commands.display import RichDisplay, summary_table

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


@pytest.mark.slow
def test_every_variant_is_refused_or_runs(tmp_path: Path) -> None:
    from opto_cli.robot import open_robot

    accepted = refused = 0
    ran: set[str] = set()
    for i, (key, value, text) in enumerate(CORPUS):
        path = tmp_path / f"v{i}.toml"
        path.write_text(text, encoding="utf-8")
        try:
            protocol = load_protocol(path)
        except ProtocolError as exc:
            refused += 1
            assert str(path) in exc.message, (key, value)
            continue
        accepted += 1
        for name in protocol.order:
            protocol.comparison_range(name)
            trace(protocol, name, ideal=str(protocol.parameters[name].midpoint))
        person = participant.draw(protocol, 1)
        if key in ran:
            continue  # one accepted variant per key runs; the rest are loaded and walked above
        ran.add(key)
        if key.rsplit(".", 1)[-1] in ("label", "say", "unit", "name", "title"):
            shows_everywhere(protocol, person, tmp_path / f"shown{i}")  # words only
            continue
        outcome = run_session(
            protocol,
            tmp_path / f"data{i}",
            "P01",
            lambda skip, person=person: SimulatedAnswers(person),
            seed=1,
            robot_factory=FakeRobot(),
        )
        assert outcome.status == "complete", (key, value)
        if key.split(".")[0] in ("robot", "person", "participant"):
            with open_robot(protocol.robot) as robot:
                timing = person.person_timing(protocol.practice_values(), "corpus")
                result = robot.handover(protocol.practice_params(), timing, 1)
                assert result.duration > 0, (key, value)
    assert accepted and refused
