"""The read-aloud gate: once per phase and per tuned parameter, its script on the simulated clock,
and a pause there on record."""

from __future__ import annotations

from pathlib import Path

from opto_cli.protocol import Protocol
from opto_cli.session.answers import Answer
from opto_cli.session.gate import Gate
from tests.session.conftest import Listed, Opened, open_new


def test_a_gate_shows_each_phase_once_and_reads_its_script_on_the_clock(
    protocol: Protocol, data_dir: Path
) -> None:
    opened = open_new(protocol, data_dir, simulated=True)
    step = opened.step()
    gate = Gate(opened.protocol, opened.log, opened.screen, Listed())
    assert gate(step) is None and gate(step) is None
    ((_title, text),) = opened.screen.gates
    assert opened.protocol.scripts["practice_before"] in text
    assert opened.log.clock.seconds == opened.log.clock.read_aloud(text)
    opened.log.writer.close()


def test_a_pause_at_a_gate_is_logged_with_its_phase(opened: Opened) -> None:
    gate = Gate(opened.protocol, opened.log, opened.screen, Listed(gates=[Answer("p", None)]))
    assert gate(opened.step()) == "paused at the prompt"
    (event,) = opened.log.records.events
    assert (event.event, event.phase) == ("pause", "practice_before")
