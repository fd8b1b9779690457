"""Faults on purpose, for the tests of `opto simulate cohort --engine ray` (never used by a
command): a participant whose Ray worker dies once, or whose simulation raises.

Each is a picklable callable with the signature of `cohort.run_in_memory`, which Ray ships to
its workers by reference (this module is installed, unlike the tests).
"""

from __future__ import annotations

import os
import signal
from dataclasses import dataclass
from pathlib import Path

from opto_cli.protocol import Protocol
from opto_cli.session import storage
from opto_cli.simulation import cohort


@dataclass(frozen=True)
class DieOnce:
    """`participant`'s worker SIGKILLs itself the first time (a marker file remembers it);
    everyone else, and the second try, run as usual (`cohort.run_in_memory`, with `pull`)."""

    participant: str
    marker: Path
    pull: str = "stepped"

    def __call__(
        self, protocol: Protocol, member: cohort.Member
    ) -> tuple[cohort.MemberResult, cohort.SessionRows | None]:
        if member.participant == self.participant:
            try:
                fd = os.open(self.marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                pass
            else:
                os.write(fd, f"{os.getpid()}\n".encode())
                os.close(fd)
                os.kill(os.getpid(), signal.SIGKILL)
        return cohort.run_in_memory(protocol, member, self.pull)


@dataclass(frozen=True)
class Raises:
    """`participant`'s simulation raises; everyone else runs `fake` (a quick stand-in session
    of no rows) or, with `fake=False`, as usual."""

    participant: str
    fake: bool = True

    def __call__(
        self, protocol: Protocol, member: cohort.Member
    ) -> tuple[cohort.MemberResult, cohort.SessionRows | None]:
        if member.participant == self.participant:
            raise RuntimeError(f"the simulated robot of {member.participant} fell over")
        if not self.fake:
            return cohort.run_in_memory(protocol, member)
        meta: dict[str, object] = {"participant": member.participant, "kind": "full"}
        meta |= {"seed": member.seed, "protocol": storage.protocol_record(protocol)}
        meta |= {"status": "complete", "session": "S1"}
        result = cohort.MemberResult(member.participant, member.seed, "complete")
        return result, cohort.SessionRows(meta)
