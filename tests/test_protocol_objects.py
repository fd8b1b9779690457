"""Issue 29.3: objects. `protocols/objects.toml` is the paper's protocol once per object, for two
objects of different mass, the blocks counterbalanced by participant number. It validates, runs
to complete in process (the stand-in robot) and through a robot protocol 3 server (the simulated
Sawyer) with an object on every row, resumes across its blocks, and the simulated scene holds
each object's box; a protocol without objects keeps its tables' columns; bad objects are refused
naming the file, the key and what is expected (exit 2)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
from collections import Counter
from pathlib import Path

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.protocol import Blocks, ProtocolError, load_protocol, parse_protocol
from opto_cli.robot.types import Payload
from opto_cli.session import storage
from opto_cli.session.log import read_records
from opto_cli.session.plan import Design, Finished, RunHandover, next_step
from opto_cli.simulation import participant
from opto_cli.vocab import CHOICES, EVALUATION, EVENTS_TABLE, HANDOVERS, OBJECT_TABLES, TUNED

ROOT = Path(__file__).resolve().parent.parent
OBJECTS = ROOT / "protocols" / "objects.toml"
PAPER = ROOT / "protocols" / "handover.toml"
runner = CliRunner()


def invoke(*args: str) -> tuple[int, str]:
    result = runner.invoke(app, list(args), env={"COLUMNS": "120"})
    return result.exit_code, result.output


def _run(data: Path, participant_id: str = "P02", *more: str) -> tuple[int, str]:
    args = ["run", "--participant", participant_id, "--data", str(data), "--seed", "3"]
    return invoke(*args, "--protocol", str(OBJECTS), *more)


def _check_complete(session: Path, order: list[str]) -> None:
    meta = storage.read_meta(session)
    assert meta["status"] == "complete" and meta["objects"] == order
    for table in OBJECT_TABLES:
        assert (session / table).read_text().splitlines()[0].endswith(",object"), table
    handovers = storage.read_rows(session, HANDOVERS)
    assert all(row["object"] in order for row in handovers)  # an object on every row
    blocks = list(dict.fromkeys(row["object"] for row in handovers))
    assert blocks == order  # one block per object, in the participant's order
    for name in order:
        rows = [row for row in handovers if row["object"] == name]
        assert [r["phase"] for r in rows][:5] == ["practice_before"] * 5
        assert rows[-1]["phase"] == "evaluation"
    tuned = storage.read_rows(session, TUNED)
    assert Counter(row["object"] for row in tuned) == dict.fromkeys(order, 5)
    choices = storage.read_rows(session, CHOICES)
    assert {row["object"] for row in choices} == set(order)
    trials = storage.read_rows(session, EVALUATION)
    assert Counter(row["object"] for row in trials) == dict.fromkeys(order, 5)
    assert storage.read_rows(session, EVENTS_TABLE)[-1]["object"] == order[-1]


def test_it_validates_and_the_paper_protocol_is_unchanged() -> None:
    code, out = invoke("protocol", "validate", str(OBJECTS))
    assert code == 0, out
    protocol = load_protocol(OBJECTS)
    assert protocol.blocks == Blocks(("light", "heavy"), "counterbalanced")
    light, heavy = protocol.objects["light"], protocol.objects["heavy"]
    assert light.mass < heavy.mass
    assert heavy.payload() == Payload("heavy", 1.2, (0.07, 0.07, 0.16))
    assert list(protocol.parameters) == list(load_protocol(PAPER).parameters)
    paper = load_protocol(PAPER)
    assert paper.objects == {} and paper.blocks is None
    assert paper.sha256 == hashlib.sha256(PAPER.read_bytes()).hexdigest()
    code, out = invoke("protocol", "show", str(OBJECTS))
    assert code == 0 and "Blocks: the phases above once per object, 2 in all" in out, out
    assert "Object heavy: 1.2 kg, 0.07 × 0.07 × 0.16 m" in out


def test_the_block_order_is_fixed_or_turned_by_participant_number() -> None:
    blocks = Blocks(("a", "b", "c"), "counterbalanced")
    assert blocks.for_participant("P01") == ("a", "b", "c")
    assert blocks.for_participant("P02") == ("b", "c", "a")
    assert blocks.for_participant("P3") == ("c", "a", "b")
    assert blocks.for_participant("s-4") == ("a", "b", "c")
    assert Blocks(("a", "b"), "fixed").for_participant("P02") == ("a", "b")
    with pytest.raises(ValueError, match="ends in the participant's number"):
        blocks.for_participant("anna")


@pytest.mark.usefixtures("fake_robot")  # the session's records, not its physics
def test_a_simulated_session_completes_in_process_with_an_object_on_every_row(
    tmp_path: Path,
) -> None:
    data = tmp_path / "data"
    code, out = _run(data, "P02", "--simulated")
    assert code == 0, out
    assert "Session complete" in out
    assert "Object heavy: 1.2 kg" in out and "Tuned with the object light:" in out
    assert out.index("Object heavy: 1.2 kg") < out.index("Object light: 0.2 kg")  # at the change
    _check_complete(data / "P02" / "S1", ["heavy", "light"])  # P02: turned once
    records = read_records(storage.SessionWriter.reopen(data / "P02" / "S1"))
    protocol, design = load_protocol(OBJECTS), Design(3, objects=("heavy", "light"))
    assert next_step(protocol, records, design) == Finished("light")
    first = dataclasses.replace(
        records,
        handovers=[r for r in records.handovers if r.object == "heavy"],
        choices=[r for r in records.choices if r.object == "heavy"],
        tuned=[r for r in records.tuned if r.object == "heavy"],
        evaluation=[r for r in records.evaluation if r.object == "heavy"],
    )  # the plan replays: the first block done, the second begins
    step = next_step(protocol, first, design)
    assert isinstance(step, RunHandover) and step.key.phase == "practice_before"
    assert step.object == "light" and step.key.text() == "light/practice_before///1//1"


@pytest.mark.usefixtures("fake_robot")  # the session's records, not its physics
def test_a_session_resumes_across_the_object_blocks(tmp_path: Path) -> None:
    answers = tmp_path / "answers.txt"
    answers.write_text("1\n" * 30 + "p\n" + "1\n" * 60)  # paused in the second block
    straight = tmp_path / "straight.txt"
    straight.write_text("1\n" * 90)
    code, out = _run(tmp_path / "a", "P01", "--choices", str(answers))
    assert code == 3, out
    session = tmp_path / "a" / "P01" / "S1"
    assert {r["object"] for r in storage.read_rows(session, HANDOVERS)} == {"light", "heavy"}
    shutil.copytree(tmp_path / "a", tmp_path / "c")  # a row moved to an object of no block
    edited = tmp_path / "c" / "P01" / "S1" / CHOICES
    lines = edited.read_text().splitlines(keepends=True)
    lines[3] = lines[3].replace(",light\n", ",mug\n")
    edited.write_text("".join(lines))
    code, out = _run(tmp_path / "c", "P01", "--choices", str(answers), "--resume")
    assert code == 2, out
    assert f"{edited}: row 3 (line 4): object 'mug' is not one of this session's blocks " in (
        " ".join(out.split())
    )
    code, out = _run(tmp_path / "a", "P01", "--choices", str(answers), "--resume")
    assert code == 0, out
    _check_complete(session, ["light", "heavy"])
    code, out = _run(tmp_path / "b", "P01", "--choices", str(straight))
    assert code == 0, out

    def shown(path: Path) -> list[tuple[str, ...]]:
        keep = ("phase", "parameter", "comparison", "trial", "slot", "attempt", "object")
        return [
            tuple(row[k] for k in (*keep, "v_max", "x", "y", "z", "f_min", "duration"))
            for row in storage.read_rows(path, HANDOVERS)
        ]

    assert shown(session) == shown(tmp_path / "b" / "P01" / "S1")


@pytest.mark.slow
def test_a_simulated_session_runs_through_a_protocol_3_server_holding_each_object(
    tmp_path: Path,
) -> None:
    from opto_cli.robot import open_robot
    from opto_cli.robot.controls import defaults
    from opto_cli.robot.server import RobotServer, serve_in_thread, simulated_workspace
    from opto_cli.robot.sim import SimRobot

    protocol = load_protocol(OBJECTS)
    held: list[Payload | None] = []
    # the pulls extrapolated: what is judged is each block's object held, not the pull's steps
    with open_robot(protocol.robot, pull="extrapolated") as sim:
        assert isinstance(sim, SimRobot) and sim.holding is None
        hold = sim.hold

        def recording(payload: Payload | None) -> None:
            held.append(payload)
            hold(payload)

        sim.hold = recording  # type: ignore[method-assign]
        server = RobotServer(
            sim,
            "127.0.0.1",
            0,
            name="sim",
            workspace=simulated_workspace(),
            versions=(1, 2, 3),
            defaults=defaults(protocol.robot),
        )
        serve_in_thread(server)
        try:
            code, out = _run(tmp_path / "data", "P02", "--simulated", "--robot", server.url)
        finally:
            server.shutdown()
            server.server_close()
    assert code == 0, out
    _check_complete(tmp_path / "data" / "P02" / "S1", ["heavy", "light"])
    objects = protocol.objects
    assert held == [objects["heavy"].payload(), objects["light"].payload()]


def test_the_simulated_scene_holds_the_objects_box(tmp_path: Path) -> None:
    from opto_cli.robot import open_robot
    from opto_cli.robot.sim import SimRobot

    protocol = load_protocol(OBJECTS)
    heavy = protocol.objects["heavy"].payload()
    with open_robot(protocol.robot) as sim:
        assert isinstance(sim, SimRobot)
        p, c, body = sim._p, sim._c, sim.scene.object
        assert p.getDynamicsInfo(body, -1, physicsClientId=c)[0] == pytest.approx(0.25)
        sim.hold(heavy)
        body = sim.scene.object
        assert sim.holding == heavy
        assert p.getDynamicsInfo(body, -1, physicsClientId=c)[0] == pytest.approx(1.2)
        shape = p.getCollisionShapeData(body, -1, physicsClientId=c)[0]
        assert shape[2] == p.GEOM_BOX and shape[3] == pytest.approx((0.07, 0.07, 0.16))
        result = sim.handover(protocol.practice_params(), protocol.person, 1)
        assert result.success, result


def test_the_simulated_participant_has_ideals_per_object() -> None:
    protocol = load_protocol(OBJECTS)
    person = participant.draw(protocol, 5)
    assert person.holding("light") is person  # no shift: the person's own ideals
    heavy = person.holding("heavy")
    shift = protocol.objects["heavy"].ideal_shift
    for name, value in person.ideal.items():
        p = protocol.parameters[name]
        moved = min(max(value + shift.get(name, 0.0), float(p.minimum)), float(p.maximum))
        assert heavy.ideal[name] == pytest.approx(moved), name
    assert heavy.ideal["v_max"] < person.ideal["v_max"] or person.ideal["v_max"] == 0.1
    paper = participant.draw(load_protocol(PAPER), 5)
    assert paper.object_ideals == {} and paper.holding("") is paper


@pytest.mark.usefixtures("fake_robot")  # the session's records, not its physics
def test_a_protocol_without_objects_keeps_its_columns(tmp_path: Path) -> None:
    data = tmp_path / "data"
    args = ["run", "--participant", "P01", "--data", str(data), "--simulated", "--seed", "3"]
    code, out = invoke(*args)
    assert code == 0, out
    session = data / "P01" / "S1"
    for table in OBJECT_TABLES:
        assert "object" not in (session / table).read_text().splitlines()[0].split(","), table
    assert "objects" not in storage.read_meta(session)


BAD = [
    (
        '[blocks]\nobjects = ["cup"]\n',
        "blocks.objects: object 'cup' is not declared; expected names from: none: declare "
        "each in an [objects.NAME] table",
    ),
    (
        '[objects.cup]\nmass = "0.2"\nsize = ["0.06", "0.06", "0.12"]\ndescription = "a cup"\n'
        '[blocks]\nobjects = ["cup", "mug"]\n',
        "blocks.objects: object 'mug' is not declared; expected names from: cup",
    ),
    (
        '[objects.cup]\nmass = "5"\nsize = ["0.06", "0.06", "0.12"]\ndescription = "a cup"\n'
        '[blocks]\nobjects = ["cup"]\n',
        "objects.cup.mass: expected a mass in kg above 0 and at most 4 (the Sawyer's rated "
        "payload), got 5",
    ),
    (
        '[objects.cup]\nmass = 0.2\nsize = ["0.06", "0.06", "0.12"]\ndescription = "a cup"\n'
        '[blocks]\nobjects = ["cup"]\n',
        'objects.cup.mass: expected a decimal string such as "0.2", got the float 0.2',
    ),
    (
        '[objects.cup]\nmass = "0.2"\nsize = ["0.06", "0.12"]\ndescription = "a cup"\n'
        '[blocks]\nobjects = ["cup"]\n',
        "objects.cup.size: expected a list of three decimal strings, the box's x, y and z in "
        "m, each in [0.01, 0.3], got 2 values",
    ),
    (
        '[objects.cup]\nmass = "0.2"\nsize = ["0.06", "0.06", "0.5"]\ndescription = "a cup"\n'
        '[blocks]\nobjects = ["cup"]\n',
        "objects.cup.size: expected a list of three decimal strings, the box's x, y and z in "
        "m, each in [0.01, 0.3], got 0.5",
    ),
    (
        '[objects.cup]\nmass = "0.2"\nsize = ["0.06", "0.06", "0.12"]\ndescription = "a cup"\n',
        'blocks: missing table (expected objects = ["NAME", …], the object of each block)',
    ),
    (
        '[objects.cup]\nmass = "0.2"\nsize = ["0.06", "0.06", "0.12"]\ndescription = "a cup"\n'
        "ideal_shift = { speed = 0.1 }\n"
        '[blocks]\nobjects = ["cup"]\n',
        "objects.cup.ideal_shift.speed: unknown parameter 'speed'; expected one of: v_max, x, "
        "y, z, f_min",
    ),
    (
        '[objects.cup]\nmass = "0.2"\nsize = ["0.06", "0.06", "0.12"]\ndescription = "a cup"\n'
        '[objects.mug]\nmass = "0.3"\nsize = ["0.06", "0.06", "0.12"]\ndescription = "a mug"\n'
        '[blocks]\nobjects = ["cup"]\n',
        "objects.mug: declared, but no block uses it (blocks.objects)",
    ),
    (
        '[objects.cup]\nmass = "0.2"\nsize = ["0.06", "0.06", "0.12"]\ndescription = "a cup"\n'
        '[blocks]\nobjects = ["cup", "cup"]\n',
        "blocks.objects: object 'cup' is listed twice; expected each object's block once",
    ),
    (
        '[objects.cup]\nmass = "0.2"\nsize = ["0.06", "0.06", "0.12"]\ndescription = "a cup"\n'
        '[blocks]\nobjects = ["cup"]\norder = "random"\n',
        "blocks.order: expected fixed or counterbalanced, got 'random'",
    ),
]


@pytest.mark.parametrize(("tables", "expected"), BAD)
def test_bad_objects_are_refused_naming_the_file_and_key(
    tmp_path: Path, tables: str, expected: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(PAPER.read_text() + "\n" + tables)
    code, out = invoke("protocol", "validate", str(path))
    assert code == 2, out
    assert f"{path}: {expected}" in " ".join(out.split())
    with pytest.raises(ProtocolError) as raised:
        parse_protocol(path.read_text(), path)
    assert raised.value.path == path and str(raised.value).startswith(f"{path}: ")


def test_a_counterbalanced_session_needs_a_numbered_participant(tmp_path: Path) -> None:
    data = tmp_path / "data"
    code, out = _run(data, "anna", "--simulated")
    assert code == 2, out
    said = " ".join(out.split())
    assert "participant 'anna': a counterbalanced object order needs an id" in said
    assert not data.exists() or not any(data.iterdir())
    code, out = invoke(
        "evaluate", "--participant", "anna", "--data", str(data), "--protocol", str(OBJECTS)
    )
    said = " ".join(out.split())
    assert code == 2 and "a counterbalanced object order needs an id" in said, out


@pytest.mark.usefixtures("fake_robot")  # the evaluation's records, not its physics
def test_opto_evaluate_runs_each_objects_evaluation_from_its_tuning(tmp_path: Path) -> None:
    """An objects protocol's evaluation alone (`opto evaluate`): one block per object in the
    participant's order, each evaluating that object's tuned values of the latest session
    that tuned every object; its trials record their object, and the study is analysed."""
    from opto_cli.session import run_session
    from opto_cli.session.answers import SimulatedAnswers
    from opto_cli.testing.fakes import FakeRobot

    protocol = load_protocol(OBJECTS)
    data = tmp_path / "data"
    code, out = invoke(
        "evaluate", "--participant", "P02", "--data", str(data), "--protocol", str(OBJECTS)
    )
    assert code == 2 and "no participant P02" in " ".join(out.split()), out
    person = participant.draw(protocol, 2)
    outcome = run_session(
        protocol, data, "P02", lambda skip: SimulatedAnswers(person), seed=2,
        robot_factory=FakeRobot(),
    )  # fmt: skip
    assert outcome.status == "complete"
    tuned = storage.read_rows(outcome.info.path, TUNED)
    code, out = invoke(
        "evaluate", "--participant", "P02", "--data", str(data), "--protocol", str(OBJECTS),
        "--simulated", "--seed", "7",
    )  # fmt: skip
    assert code == 0, out
    assert "Evaluated, tuned with the object heavy:" in out
    session = data / "P02" / "S2"
    meta = storage.read_meta(session)
    assert meta["kind"] == "evaluation" and meta["source_session"] == "S1"
    assert meta["objects"] == ["heavy", "light"]  # P02: the blocks turned by one
    assert meta["tuned"] == {
        name: {r["parameter"]: r["value"] for r in tuned if r["object"] == name}
        for name in ("light", "heavy")
    }
    trials = storage.read_rows(session, EVALUATION)
    assert [r["object"] for r in trials] == ["heavy"] * 5 + ["light"] * 5
    for row in trials:
        assert row["tuned_value"] == meta["tuned"][row["object"]][row["parameter"]]
    handovers = storage.read_rows(session, HANDOVERS)
    assert {r["phase"] for r in handovers} == {"evaluation"}
    code, out = invoke("analyze", str(data), "--format", "json")
    assert code == 0, out
    per_object = json.loads(out)["objects"]
    assert {o: per_object[o]["evaluation"]["score"]["trials"]["mean"] for o in per_object} == {
        "light": 10.0,
        "heavy": 10.0,
    }  # each object's 5 trials of the run and 5 of the evaluation


def test_robot_protocol_3_carries_the_object() -> None:
    from opto_cli.robot.wire import ProtocolViolationError, payload_from_wire, payload_to_wire

    heavy = load_protocol(OBJECTS).objects["heavy"].payload()
    assert payload_to_wire(heavy) == {"name": "heavy", "mass": 1.2, "size": [0.07, 0.07, 0.16]}
    assert payload_from_wire(payload_to_wire(heavy)) == heavy
    assert payload_from_wire(None) is None
    for bad, said in (
        ("box", "object: expected an object"),
        ({"name": 3, "mass": 1.0, "size": [0.1, 0.1, 0.1]}, "object.name"),
        ({"name": "box", "mass": 0.0, "size": [0.1, 0.1, 0.1]}, "a mass and a size above 0"),
        ({"name": "box", "mass": 1.0, "size": [0.1, 0.1]}, "object.size"),
    ):
        with pytest.raises(ProtocolViolationError, match=said):
            payload_from_wire(bad)


def test_the_docs_describe_the_object_keys_and_column() -> None:
    dictionary = (ROOT / "data" / "README.md").read_text(encoding="utf-8")
    section = dictionary.split("## object — ", 1)[1].split("\n## ", 1)[0]
    for table in OBJECT_TABLES:
        assert f"`{table}`" in section, table
    assert "| `objects` |" in dictionary  # session.json
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    for key in ("[objects.NAME]", "`mass`", "`size`", "`description`", "ideal_shift", "[blocks]"):
        assert key in readme, key
    code, out = invoke("protocol", "validate", "--help")
    said = " ".join(out.split())
    assert code == 0 and "[objects.NAME]" in said and "[blocks]" in said, out
    assert "counterbalanced" in said


@pytest.mark.usefixtures("fake_robot")  # the session's records, not its physics
def test_analyze_refuses_a_study_mixing_objects_and_none_naming_both(tmp_path: Path) -> None:
    data = tmp_path / "data"
    code, out = _run(data, "P01", "--simulated")
    assert code == 0, out
    args = ["run", "--participant", "P02", "--data", str(data), "--seed", "3", "--simulated"]
    code, out = invoke(*args, "--protocol", str(PAPER))
    assert code == 0, out
    code, out = invoke("analyze", str(data), "--include-pilot", "--allow-mixed-protocols")
    said = " ".join(out.split())
    assert code == 2, out
    assert "objects (objects light, heavy)" in said and "handover (no objects)" in said, out
    assert "never mixed" in said, out
