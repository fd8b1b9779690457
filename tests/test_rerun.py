"""A rerun over an existing folder matches what is on disk or refuses (issue 21, class 1).

The corpus: every simulate command that writes a folder (cohort, replicate; each on the process
and the Ray engine's driver path) × every way a rerun can differ (seed, protocol, participant
model, and for a replication's cohort folder a participant it would not run) × the state the
sessions on disk are in (complete, paused). Each case is refused with exit 2, one message
naming the difference, no Traceback, and nothing written; the matching rerun is reported as
what it is (every participant already complete).
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.errors import OptoError
from opto_cli.protocol import Protocol, load_protocol
from opto_cli.session import storage
from opto_cli.simulation import cohort, replicate, rerun
from opto_cli.simulation.engine import Engine

from .conftest import PROTOCOL

runner = CliRunner()


def fake_session(
    participant_dir: Path, protocol: Protocol, seed: int, status: str = "complete"
) -> Path:
    """A session as a simulated run leaves it (session.json as session._open writes it)."""
    meta: dict[str, Any] = {
        "participant": participant_dir.name,
        "kind": "full",
        "protocol": storage.protocol_record(protocol),
        "reading": protocol.reading,
        "seed": seed,
        "answers": "simulated",
        "answer_sources": ["simulated"],
        "pilot": True,
        "phase": "done" if status == "complete" else "tuning",
    }
    with storage.SessionWriter.create(participant_dir, meta) as writer:
        writer.update(status=status)
        return writer.path


def fake_cohort(folder: Path, protocol: Protocol, n: int, seed: int, status: str) -> None:
    for member in cohort.members(n, seed):
        fake_session(folder / member.participant, protocol, member.seed, status)


def variant(tmp_path: Path, change: str) -> Path:
    """The paper's protocol with one change: to the participant model, or elsewhere."""
    text = PROTOCOL.read_text(encoding="utf-8")
    if change == "participant model":
        old = "[participant.noise]\n"
        at = text.index(old)
        text = text[:at] + text[at:].replace("v_max = 0.75", "v_max = 0.7", 1)
    else:
        text = text.replace('title = "', 'title = "Changed: ', 1)
    path = tmp_path / f"{change.replace(' ', '_')}.toml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def model_protocol(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return variant(tmp_path_factory.mktemp("p"), "participant model")


@pytest.fixture(scope="module")
def other_protocol(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return variant(tmp_path_factory.mktemp("p"), "protocol")


def test_the_variants_differ_as_named(protocol: Protocol, model_protocol, other_protocol) -> None:
    model, other = load_protocol(model_protocol), load_protocol(other_protocol)
    assert rerun.participant_model(model.text) != rerun.participant_model(protocol.text)
    assert rerun.participant_model(other.text) == rerun.participant_model(protocol.text)
    assert len({protocol.sha256, model.sha256, other.sha256}) == 3


def tree(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


CHANGES = ("seed", "protocol", "participant model")
STATES = ("complete", "paused")
COMMANDS = ("cohort", "replicate")
ENGINES = ("process", "ray")


def _args(command: str, folder: Path, seed: int, protocol_file: Path | None) -> list[str]:
    where = ["--data", str(folder)] if command == "cohort" else ["--out", str(folder)]
    extra = ["--cohorts", "1"] if command == "replicate" else []
    chosen = ["--protocol", str(protocol_file)] if protocol_file else []
    return ["simulate", command, "-n", "2", "--seed", str(seed), *extra, *where, *chosen]


@pytest.mark.parametrize(
    ("command", "change", "state"), list(itertools.product(COMMANDS, CHANGES, STATES))
)
def test_a_rerun_that_differs_is_refused_and_writes_nothing(
    tmp_path: Path,
    protocol: Protocol,
    model_protocol: Path,
    other_protocol: Path,
    command: str,
    change: str,
    state: str,
) -> None:
    folder = tmp_path / "out"
    sessions = folder if command == "cohort" else folder / "cohort_1"
    fake_cohort(sessions, protocol, 2, 1, state)
    before = tree(folder)
    seed = 2 if change == "seed" else 1
    chosen = {"protocol": other_protocol, "participant model": model_protocol}.get(change)
    result = runner.invoke(app, _args(command, folder, seed, chosen))
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    assert f"differs in its {change}" in result.output
    assert "SIM001 S1" in result.output and "2 sessions differ" in result.output
    assert "nothing was run" in result.output
    assert "already complete" not in result.output
    assert tree(folder) == before


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("change", CHANGES)
def test_the_library_refuses_before_any_member_runs(
    tmp_path: Path,
    protocol: Protocol,
    model_protocol: Path,
    other_protocol: Path,
    change: str,
    engine: str,
) -> None:
    """The rule lives in run_cohort: no engine, no caller can skip it."""
    fake_cohort(tmp_path, protocol, 2, 1, "complete")
    asked = {"protocol": other_protocol, "participant model": model_protocol}.get(change)
    chosen = load_protocol(asked) if asked else protocol
    ran: list[str] = []

    def never(p: Protocol, d: Path, m: cohort.Member) -> cohort.MemberResult:
        ran.append(m.participant)
        raise AssertionError("ran")

    with pytest.raises(OptoError, match=f"differs in its {change}"):
        cohort.run_cohort(
            chosen,
            tmp_path,
            cohort.members(3, 2 if change == "seed" else 1),
            workers=1,
            runner=never,
            engine=Engine(engine, 1),
        )
    assert ran == []


@pytest.mark.parametrize("command", COMMANDS)
def test_a_matching_rerun_reports_what_is_on_disk(
    tmp_path: Path, protocol: Protocol, command: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = tmp_path / "out"
    sessions = folder if command == "cohort" else folder / "cohort_1"
    fake_cohort(sessions, protocol, 2, 1, "complete")
    scored: list[Path] = []
    monkeypatch.setattr(replicate, "score", lambda f, hands: scored.append(f) or _scores())
    result = runner.invoke(app, _args(command, folder, 1, None))
    assert result.exit_code == 0, result.output
    if command == "cohort":
        assert "0 run, 2 already complete, 0 failed" in result.output
    else:
        assert scored == [sessions]
        assert json.loads((folder / "replication.json").read_text())["seeds"] == [1]


def test_aborted_and_torn_sessions_are_no_evidence(tmp_path: Path, protocol: Protocol) -> None:
    """A session aborted, or a Ray import cut short, is redone: it does not block a rerun."""
    first = cohort.members(1, 1)[0]
    fake_session(tmp_path / first.participant, protocol, 999, "aborted")
    torn = fake_session(tmp_path / first.participant, protocol, 998, "running")
    meta = json.loads((torn / "session.json").read_text())
    (torn / "session.json").write_text(json.dumps({**meta, rerun.IMPORTING: True}))
    cohort.check_folder(protocol, tmp_path, [first])


def test_a_replication_folder_with_more_participants_is_refused(
    tmp_path: Path, protocol: Protocol
) -> None:
    """-n 3 then -n 2: the cohort's analysis would count SIM003, which this run did not run."""
    fake_cohort(tmp_path / "cohort_1", protocol, 3, 1, "complete")
    with pytest.raises(OptoError, match="would not run SIM003") as caught:
        replicate.check(protocol, tmp_path, 2, 1, 1)
    assert "--participants" in (caught.value.hint or "")
    assert replicate.check(protocol, tmp_path, 3, 1, 1)  # the same size matches


def test_every_cohort_folder_is_checked_before_the_first_runs(
    tmp_path: Path, protocol: Protocol
) -> None:
    fake_cohort(tmp_path / "cohort_1", protocol, 1, 1, "complete")
    fake_cohort(tmp_path / "cohort_2", protocol, 1, 99, "complete")  # not seed 2's
    with pytest.raises(OptoError, match="cohort 2"):
        replicate.run(protocol, tmp_path, 1, 2, 1, Engine("process", 1))


def _scores() -> dict[str, Any]:
    return {t.name: ((1.0, 0.5) if t.tested else 1.0) for t in replicate.TARGETS}


@pytest.mark.parametrize("on_disk", [None, "stepped", "extrapolated"])
def test_a_power_folder_of_the_other_pull_is_refused(
    tmp_path: Path, protocol: Protocol, on_disk: str | None
) -> None:
    """A power run's sessions name their pull (session.json `runs`); a session from before the
    choice existed was stepped. A rerun with the other pull would mix the two: refused."""
    from opto_cli.simulation import power

    out = tmp_path / "power"
    folder = out / "cohort_1"
    for member in cohort.members(2, 4):
        path = fake_session(folder / member.participant, protocol, member.seed)
        if on_disk is not None:
            meta = json.loads((path / "session.json").read_text())
            meta["runs"] = [{"backend": "simulated", "pull": on_disk}]
            (path / "session.json").write_text(json.dumps(meta))
    was = on_disk or "stepped"
    power.plan(protocol, out, [2], 1, 4, pull=was)  # the same pull: nothing differs
    other = "stepped" if was == "extrapolated" else "extrapolated"
    with pytest.raises(OptoError, match=f"pulls were {was}, this run's would be {other}"):
        power.plan(protocol, out, [2], 1, 4, pull=other)
    assert rerun.session_pull({"runs": [{"pull": "stepped"}, {"pull": "extrapolated"}]}) == (
        "extrapolated"
    )
