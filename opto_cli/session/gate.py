"""The read-aloud gates: before each phase and each tuned parameter the screen shows what the
experimenter reads aloud, and the keyboard waits for Enter (a scripted or simulated run goes
on, using no line of its file)."""

from __future__ import annotations

from opto_cli.protocol import Protocol
from opto_cli.session.answers import GATE_PROMPT, Answers
from opto_cli.session.choice import show_last_choice
from opto_cli.session.display import Display
from opto_cli.session.log import SessionLog
from opto_cli.session.plan import AskGroup, AskPair, RunHandover, Step, phase_of
from opto_cli.session.scripts import PHASE_TITLES, SessionScripts, parameter_script


class Gate:
    """The gate before `step`, once per phase and per tuned parameter."""

    def __init__(
        self,
        protocol: Protocol,
        log: SessionLog,
        display: Display,
        answers: Answers,
        scripts: SessionScripts | None = None,
    ) -> None:
        self.protocol = protocol
        self.scripts = scripts if scripts is not None else SessionScripts(protocol.scripts)
        """What this session reads aloud (`session_scripts`: a follow-up's evaluation's own)."""
        self.log = log
        self.display = display
        self.answers = answers
        self._gated: tuple[str, str, str | None] | None = None
        """The object, phase and parameter whose gate was passed last."""

    def __call__(self, step: Step) -> str | None:
        """None to go on; the cause when the experimenter paused at the gate (recorded)."""
        phase = phase_of(step)
        parameter = None
        if phase == "tuning" and isinstance(step, RunHandover | AskPair | AskGroup):
            parameter = step.key.parameter if isinstance(step, RunHandover) else step.parameter
        where = (step.object, phase, parameter)
        if where == self._gated or phase in ("done", None):
            return None
        first_of_phase = self._gated is None or self._gated[:2] != where[:2]
        new_object = step.object and (self._gated is None or self._gated[0] != step.object)
        self._gated = where
        texts = []
        title = PHASE_TITLES.get(phase, phase)
        if first_of_phase:
            self.display.choice("none yet")
        if new_object:  # the experimenter changes what the robot hands over before going on
            held = self.protocol.objects[step.object]
            self.display.note(f"Object {held.describe()}")
            if not self.scripts.texts.get(phase) and parameter is None:
                title, texts = f"Object {held.name}", [f"Place {held.description}."]
        seen = self.log.block.handovers
        clock = self.log.clock
        scripts = self.scripts.texts
        if first_of_phase and phase in self.scripts.notes:
            self.display.note(self.scripts.notes[phase])
        if first_of_phase and scripts.get(phase):
            texts.append(scripts[phase])
            if not any(row.phase == phase for row in seen):
                clock.seconds += clock.read_aloud(scripts[phase])
        if parameter is not None and parameter in self.protocol.groups:
            members = self.protocol.groups[parameter].group
            labels = " + ".join(self.protocol.parameters[n].label for n in members)
            title = f"{labels} ({parameter}: {', '.join(members)}, together)"
        elif parameter is not None:
            p = self.protocol.parameters[parameter]
            title = f"{p.label} ({parameter}, {p.describe()})"
        if parameter is not None:
            said = parameter_script(self.protocol, parameter)
            texts.append(said)
            if not any(r.phase == "tuning" and r.parameter == parameter for r in seen):
                clock.seconds += clock.read_aloud(said)
            self.display.choice("none yet")
            show_last_choice(self.protocol, self.log, self.display, parameter)
        if not texts:
            return None
        self.display.gate(title, " ".join(texts))
        answer = self.answers.gate(GATE_PROMPT)
        if answer is None:
            return None
        self.log.event("pause", phase=phase, parameter=parameter, detail=answer.cause)
        return answer.cause or "paused at the prompt"
