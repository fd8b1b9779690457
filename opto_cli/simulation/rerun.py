"""A rerun over an existing folder runs what is on disk, or refuses before it runs anything.

Simulated runs (`opto simulate cohort`, `opto simulate replicate`, and any later command that
writes simulated sessions into a folder) skip a participant whose session is complete and
resume an unfinished one. Their report ("0 run, 2 already complete", the seeds in
replication.json) is only true when those sessions came from the run now asked for: the same
participant seed, the same protocol file (sha256) and so the same participant model (the
protocol's `[participant]` tables, named apart because a fitted model is the usual change).
`check_rerun` compares every planned participant with the sessions on disk and refuses, naming
the first difference and how many differ, so a rerun never reports what it did not run.
"""

from __future__ import annotations

import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from opto_cli.errors import OptoError
from opto_cli.protocol import Protocol
from opto_cli.session import storage

IMPORTING = "importing"
"""`session.json` key of a session a Ray driver was still writing (cohort.IMPORTING): such a
session is aborted and run anew, so it is no evidence of what was run."""


@dataclass(frozen=True)
class Planned:
    """One participant a simulated run would run: its id, its participant seed and, when the
    run says, the simulated robot's pull (`stepped` or `extrapolated`: opto_cli.robot.sim)."""

    participant: str
    seed: int
    pull: str | None = None


@dataclass(frozen=True)
class Difference:
    """Where a session on disk differs from the run asked for."""

    participant: str
    session: str
    what: str  # seed | protocol | participant model | pull | participants
    detail: str


def check_rerun(
    folder: Path,
    protocol: Protocol,
    planned: Iterable[Planned],
    *,
    exact: bool = False,
    how: str = "",
) -> None:
    """Refuse (OptoError) when `folder` holds sessions another run made.

    Every full-protocol session of a planned participant that is not aborted must have the
    planned seed and the protocol's sha256. With `exact`, the folder may hold no other
    participant (a replication's cohort folder: its analysis would count them). `how` says how
    the run was asked for (`--seed 2`), for the message.
    """
    found = differences(folder, protocol, planned, exact=exact)
    if not found:
        return
    first = found[0]
    more = f" ({len(found)} sessions differ)" if len(found) > 1 else ""
    asked = f" ({how})" if how else ""
    raise OptoError(
        f"{folder} holds sessions of another run: {first.participant} {first.session} "
        f"differs in its {first.what}: {first.detail}{more}. This run{asked} would report them "
        "as its own, so nothing was run",
        hint=_HINTS[first.what] + " or choose another folder.",
    )


_HINTS = {
    "seed": "Rerun with the --seed it was made with,",
    "protocol": "Rerun with the protocol file it was made with (--protocol FILE),",
    "participant model": "Rerun with the protocol file it was made with (--protocol FILE),",
    "participants": "Rerun with as many participants as it holds (--participants N),",
    "pull": "Rerun with the --pull it was made with,",
}


def differences(
    folder: Path, protocol: Protocol, planned: Iterable[Planned], *, exact: bool = False
) -> list[Difference]:
    """Every session in `folder` that the planned run did not make (see `check_rerun`)."""
    plan = {p.participant: p for p in planned}
    found: list[Difference] = []
    if exact:
        for participant_dir in storage.iter_participants(folder):
            if participant_dir.name not in plan and storage.session_folders(participant_dir):
                found.append(
                    Difference(
                        participant_dir.name,
                        "",
                        "participants",
                        f"this run of {len(plan)} would not run {participant_dir.name}",
                    )
                )
    model = participant_model(protocol.text)
    for participant, want in plan.items():
        for info in storage.sessions(folder / participant):
            if info.kind != "full" or info.status == "aborted" or IMPORTING in info.meta:
                continue
            difference = _compare(info, want, protocol, model)
            if difference is not None:
                found.append(difference)
    return found


def _compare(
    info: storage.SessionInfo, want: Planned, protocol: Protocol, model: Any
) -> Difference | None:
    meta = info.meta
    record = meta.get("protocol") if isinstance(meta.get("protocol"), Mapping) else {}
    assert isinstance(record, Mapping)
    sha = str(record.get("sha256", ""))
    if sha != protocol.sha256:
        text = record.get("text")
        if isinstance(text, str) and participant_model(text) != model:
            return Difference(
                info.participant,
                info.session,
                "participant model",
                f"its protocol's [participant] tables ({record.get('path')}, sha256 "
                f"{sha[:12]}) are not those of {protocol.path} (sha256 {protocol.sha256[:12]})",
            )
        return Difference(
            info.participant,
            info.session,
            "protocol",
            f"it was run under {record.get('path')} (sha256 {sha[:12]}), this run uses "
            f"{protocol.path} (sha256 {protocol.sha256[:12]})",
        )
    if meta.get("seed") != want.seed:
        return Difference(
            info.participant,
            info.session,
            "seed",
            f"its participant seed is {meta.get('seed')}, this run's {want.participant} would "
            f"have {want.seed}",
        )
    pull = session_pull(meta)
    if want.pull is not None and pull != want.pull:
        return Difference(
            info.participant,
            info.session,
            "pull",
            f"its handovers' pulls were {pull}, this run's would be {want.pull}",
        )
    return None


def session_pull(meta: Mapping[str, Any]) -> str:
    """How the simulated robot ran a session's pulls: `extrapolated` if any run says so, else
    `stepped` (sessions from before the choice existed were all stepped)."""
    runs = meta.get("runs")
    runs = runs if isinstance(runs, list) else []
    pulls = [r.get("pull") for r in runs if isinstance(r, Mapping)]
    return "extrapolated" if "extrapolated" in pulls else "stepped"


def participant_model(text: str) -> Any:
    """The protocol text's `[participant]` tables (None when the text does not parse)."""
    try:
        return tomllib.loads(text.removeprefix("\ufeff")).get("participant")
    except (tomllib.TOMLDecodeError, RecursionError):
        return None
