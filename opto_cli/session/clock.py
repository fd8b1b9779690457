"""The simulated session clock (handovers.csv `sim_start`): a simulated participant's session
runs on it, through each handover, the reset after it (nothing moves: added, not stepped;
participant.py), each answer's response time and each text read aloud. For anyone else only
the handovers move it."""

from __future__ import annotations

from opto_cli.protocol import Protocol
from opto_cli.rows import Choice, Evaluation
from opto_cli.session.plan import Records
from opto_cli.session.scripts import SessionScripts, parameter_script, reading_time
from opto_cli.simulation.participant import SimulatedParticipant


class SimClock:
    """Seconds on the session clock (`seconds`), rebuilt from the records on a resume."""

    def __init__(
        self,
        protocol: Protocol,
        person: SimulatedParticipant,
        simulated: bool,
        records: Records,
        scripts: SessionScripts | None = None,
    ) -> None:
        self.protocol = protocol
        self.scripts = scripts if scripts is not None else SessionScripts(protocol.scripts)
        """What the session reads aloud (the gates' texts), timed on a resume as when read."""
        self.simulated = simulated
        self.reset = person.reset_time if simulated else 0.0
        """Seconds between one handover and the next (a simulated participant's reset)."""
        self._rate = person.speaking_rate if simulated else 0.0
        self.seconds = (
            sum(row.duration + self.reset for row in records.handovers)
            + sum(self.answer_time(row) for row in records.choices)
            + sum(self.answer_time(row) for row in records.evaluation)
            + self._script_time(records)
        )

    def answer_time(self, row: Choice | Evaluation) -> float:
        """A simulated participant's answer on the session clock (0 for anyone else)."""
        return (row.response_time or 0.0) if self.simulated else 0.0

    def read_aloud(self, text: str) -> float:
        """Seconds the experimenter takes to read `text` aloud, on a simulated session's clock
        (`participant.session.speaking_rate`; 0 for anyone else)."""
        return reading_time(text, self._rate)

    def _script_time(self, records: Records) -> float:
        """The read-aloud time of every gate the recorded handovers have passed (a gate adds
        its own only before its phase's or parameter's first handover: as resumed)."""
        seen = records.handovers
        phases = dict.fromkeys((row.object, row.phase) for row in seen)  # each block reads
        tuned = dict.fromkeys((row.object, row.parameter) for row in seen if row.phase == "tuning")
        scripts = self.scripts.texts
        return sum(self.read_aloud(scripts.get(phase, "")) for _, phase in phases) + sum(
            self.read_aloud(parameter_script(self.protocol, name))
            for _, name in tuned
            if name in self.protocol.parameters
        )
