"""What session.json says of where a session's data came from: the session information
given (`--info`, its history kept when a value is replaced) and, for every run, the robot
that ran it (`runs`) and the experimenter's confirmation after a safety stop."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from opto_cli.errors import OptoError
from opto_cli.protocol import Protocol
from opto_cli.session import storage
from opto_cli.session.log import SessionLog
from opto_cli.session.safety import stop_text


def record_info(
    protocol: Protocol,
    participant_dir: Path,
    writer: storage.SessionWriter,
    info: Mapping[str, str],
) -> list[str]:
    """Session information: per-participant fields to participant.json, the rest to the
    session's own session.json (`info`). Returns a line for each value that replaces another.

    The history is kept in session.json: `participant_info` holds what this session was
    given for the participant, `info_replaced` each earlier value it replaced (key: the old
    value, and for a participant's field the session that holds it, when one does). So a
    participant's age given at S1 and again, differently, at S2 keeps both, S2 saying which
    it replaced; participant.json holds the latest, as analysis reads it.
    """
    scope = {f.name: f.scope for f in protocol.info}
    per_participant = {k: v for k, v in info.items() if scope.get(k) == "participant"}
    per_session = {k: v for k, v in info.items() if scope.get(k) == "session"}
    known = storage.participant_info(participant_dir)
    replaced: dict[str, str] = dict(writer.meta.get("info_replaced") or {})
    lines = []
    for key, value in per_participant.items():
        if key in known and known[key] != value:
            replaced[key] = known[key]
            lines.append(
                f"{key}: {value} replaces {known[key]}, recorded for {participant_dir.name} "
                f"before; both are kept ({writer.meta['session']}'s session.json names the old one)"
            )
    session_info: dict[str, str] = dict(writer.meta.get("info") or {})
    for key, value in per_session.items():
        if key in session_info and session_info[key] != value:
            replaced[f"session.{key}"] = session_info[key]
            lines.append(
                f"{key}: {value} replaces {session_info[key]} for this session "
                "(session.json keeps the old one)"
            )
    if per_participant:
        storage.update_participant_info(participant_dir, per_participant)
        given = {**(writer.meta.get("participant_info") or {}), **per_participant}
        writer.update(participant_info=given)
    if per_session:
        writer.update(info={**session_info, **per_session})
    if replaced:
        writer.update(info_replaced=replaced)
    return lines


def check_info(protocol: Protocol, given: Mapping[str, str]) -> dict[str, str]:
    """`--info key=value` pairs checked against the protocol's fields (OptoError otherwise)."""
    fields = {f.name: f for f in protocol.info}
    out = {}
    for key, value in given.items():
        field = fields.get(key)
        if field is None:
            raise OptoError(
                f"--info {key}: the protocol asks no such information",
                hint=f"Its fields: {', '.join(fields) or 'none'}.",
            )
        try:
            out[key] = field.check(value)
        except ValueError as exc:
            raise OptoError(f"--info {exc}") from None
    return out


def measured(said: Mapping[str, Any]) -> bool:
    """Whether the robot measures speed, force and position (its `provenance`)."""
    return bool(said.get("measured", True))


def record_run(log: SessionLog, said: Mapping[str, Any], resumed: bool, robot_clear: bool) -> None:
    """session.json `runs`: this run's robot (`said`: its `Robot.provenance`; every run,
    resumes included), and the experimenter's confirmation when the session paused on a
    safety stop."""
    meta = log.meta
    stop = meta.get("robot_stop")
    if resumed and robot_clear and isinstance(stop, dict):
        log.event(
            "robot_clear",
            detail=f"the experimenter confirmed the robot is clear after {stop_text(stop)}",
        )
        log.writer.update(robot_stop=None)
    runs = [*(meta.get("runs") or []), {"started_at": storage.now(), **said}]
    log.writer.update(runs=runs)
    if said.get("backend") != "simulated":  # a lab's robot: which one ran, in events.csv
        words = [
            f"{k} {said[k]}"
            for k in ("address", "protocol", "firmware", "adapter", "values")
            if said.get(k)
        ]
        words.append("measured" if measured(said) else "not measured")
        log.event("robot", detail=f"{said.get('robot')}: " + ", ".join(words))
