"""Issue 29.4 and 29.6: several parameters tuned at once. `[oa.groups.NAME]` names parameters a
session tunes together (the stochastic reading); `protocols/seven-parameters.toml` is the
paper's five plus release_delay and retract_speed with the position (x, y, z) one group. It
validates, runs to complete in process and through `opto robot serve`, pauses and resumes inside
a group (an undo in it too), a simulated cohort of it is analysed and `power` runs on it; a
group may hold renamed parameters or the new controls, a protocol may have two, and an objects
protocol tunes its group once per object. Bad input (part 7) is refused with one message naming
the file, the key and what is expected (exit 2)."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.protocol import Protocol, ProtocolError, load_protocol, parse_protocol
from opto_cli.rows import Choice, Evaluation, Event, Handover, Tuned
from opto_cli.session import replay, run_session, storage
from opto_cli.session.answers import FileAnswers
from opto_cli.session.plan import Design, Records
from opto_cli.testing.fakes import FakeRobot
from opto_cli.vocab import CHOICES, EVENTS_TABLE, HANDOVERS, TUNED
from tests.cohort_fakes import extrapolated_cohort
from tests.conftest import once_per_run
from tests.served import run_served, run_simulated
from tests.test_session import simulate

ROOT = Path(__file__).resolve().parent.parent
SEVEN = ROOT / "protocols" / "seven-parameters.toml"
PAPER = ROOT / "protocols" / "handover.toml"
OBJECTS = ROOT / "protocols" / "objects.toml"
HOLD = Path(__file__).parent / "protocols" / "hold.toml"
NAMES = ["v_max", "x", "y", "z", "f_min", "release_delay", "retract_speed"]
POSITION = ["x", "y", "z"]
GROUP = '\n[oa.groups.position]\nparameters = ["x", "y", "z"]\n'
runner = CliRunner()


def invoke(*args: str) -> tuple[int, str]:
    result = runner.invoke(app, list(args), env={"COLUMNS": "120"})
    return result.exit_code, result.output


def _with_group(text: str, tables: str = GROUP) -> str:
    """A protocol's text with `tables` added at the end of its `[oa]` table."""
    at = text.index("\n[parameters.")
    return text[:at] + tables + text[at:]


def _write(tmp_path: Path, text: str, name: str = "grouped.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _check_group_session(session: Path, protocol: Protocol, group: str = "position") -> None:
    """Complete, the group's handovers naming it, its answers a row per parameter together."""
    members = list(protocol.groups[group].group)
    assert storage.read_meta(session)["status"] == "complete"
    handovers = storage.read_rows(session, HANDOVERS)
    tuning = [r for r in handovers if r["phase"] == "tuning"]
    assert group in {r["parameter"] for r in tuning}
    assert not {r["parameter"] for r in tuning} & set(members)  # the group's, never one alone
    choices = [r for r in storage.read_rows(session, CHOICES) if r["parameter"] in members]
    each = len(choices) // len(members)
    assert each and Counter(r["parameter"] for r in choices) == dict.fromkeys(members, each)
    for i in range(0, len(choices), len(members)):  # one answer: a row each, in group order
        answer = choices[i : i + len(members)]
        assert [r["parameter"] for r in answer] == members
        assert len({(r["comparison"], r["action"], r["choice"]) for r in answer}) == 1
    tuned = {r["parameter"]: r for r in storage.read_rows(session, TUNED)}
    assert set(tuned) == set(protocol.order)
    assert {tuned[m]["reading"] for m in members} == {"stochastic"}
    assert {tuned[m]["stop_reason"] for m in members} <= {"limit", "rejections"}
    assert len({tuned[m]["comparisons"] for m in members}) == 1
    assert replay.check(protocol, _records(session, protocol), _design(session)) is None


def _records(session: Path, protocol: Protocol) -> Records:
    return Records(
        handovers=storage.read_records(session, Handover, tuple(protocol.parameters)),
        choices=storage.read_records(session, Choice),
        tuned=storage.read_records(session, Tuned),
        evaluation=storage.read_records(session, Evaluation),
        events=storage.read_records(session, Event),
    )


def _design(session: Path) -> Design:
    meta = storage.read_meta(session)
    return Design(seed=int(meta["seed"]), objects=tuple(meta.get("objects") or ()))


def test_seven_parameters_validates_with_the_position_one_group() -> None:
    code, out = invoke("protocol", "validate", str(SEVEN))
    assert code == 0, out
    assert "7 parameters (v_max, x, y, z, f_min, release_delay, retract_speed)" in out
    assert "group position (x, y, z) together" in out
    protocol = load_protocol(SEVEN)
    assert list(protocol.order) == NAMES
    assert protocol.steps == ("v_max", "position", "f_min", "release_delay", "retract_speed")
    assert protocol.groups["position"].group == tuple(POSITION)
    assert protocol.comparison_range("position") == (4, 10)
    code, out = invoke("protocol", "show", str(SEVEN))
    assert code == 0, out
    assert "position (x+y+z, stochastic)" in " ".join(out.split())
    code, out = invoke("protocol", "validate", str(PAPER))
    assert code == 0 and "group" not in out, out  # the paper's protocol tunes one at a time
    assert load_protocol(PAPER).steps == load_protocol(PAPER).order


@pytest.mark.usefixtures("fake_robot")  # the session's records, not its physics
def test_a_simulated_session_of_it_completes_in_process(tmp_path: Path) -> None:
    data = tmp_path / "data"
    code, out = run_simulated(SEVEN, data)
    assert code == 0, out
    assert "Session complete" in out and "(position: x, y, z, together)" in out
    session = data / "P01" / "S1"
    header = (session / HANDOVERS).read_text().splitlines()[0].split(",")
    assert header[header.index("attempt") + 1 : header.index("success")] == NAMES
    _check_group_session(session, load_protocol(SEVEN))
    rows = storage.read_rows(session, HANDOVERS)
    moved = {(r["x"], r["y"], r["z"]) for r in rows if r["parameter"] == "position"}
    assert len(moved) > 2  # the three move together, not one after another


def test_a_simulated_session_of_it_runs_through_a_robot_server(tmp_path: Path) -> None:
    protocol = load_protocol(SEVEN)
    data = tmp_path / "data"
    code, out = run_served(protocol, data)
    assert code == 0, out
    session = data / "P01" / "S1"
    _check_group_session(session, protocol)
    rows = storage.read_rows(session, HANDOVERS)
    assert all(r["peak_speed"] for r in rows if r["success"] == "true")  # measured by the server


POWER_ARGS = ["simulate", "power", "-n", "2,3", "-k", "1", "-w", "1", "--protocol", str(SEVEN)]
"""`opto simulate power` of seven-parameters.toml: one cohort of 3 (seed 1, the default), the
pull extrapolated (the default)."""


@pytest.fixture(scope="session")
def seven_cohort(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small simulated cohort of seven-parameters.toml (`extrapolated_cohort`), shared by the
    analysis tests (made once per test run, `once_per_run`: they may be on two workers). Read
    only. Its 3 people of seed 1 on the extrapolated pull are `POWER_ARGS`'s cohort 1, which
    test_power_runs_on_it resumes from a copy (nothing runs again)."""

    def make(folder: Path) -> str:
        extrapolated_cohort(SEVEN, folder / "sim", participants=3, seed=1)
        return ""

    folder, _ = once_per_run(tmp_path_factory, "seven-cohort", make)
    return folder / "sim"


@pytest.mark.slow
def test_a_cohort_of_it_is_analysed_per_parameter_the_group_counted_once(
    seven_cohort: Path,
) -> None:
    code, out = invoke("analyze", str(seven_cohort), "--format", "json")
    assert code == 0, out
    stats = json.loads(out)
    assert list(stats["parameters"]) == NAMES
    assert set(stats["tuned"]) == set(NAMES)
    per = stats["comparisons"]["per_parameter"]
    assert set(per) == set(NAMES)
    assert per["x"]["comparisons"] == per["y"]["comparisons"] == per["z"]["comparisons"]
    once = sum(per[n]["comparisons"]["mean"] for n in NAMES if n not in ("y", "z"))
    assert stats["comparisons"]["total"]["comparisons"]["mean"] == pytest.approx(once)
    from opto_cli.analysis import load, plotdata
    from opto_cli.analysis import results as analysis

    found = analysis.analyse(load.load_study(seven_cohort))
    trials = found.trials  # trials.csv: the group's handovers carry the group's choice
    group_rows = trials[(trials["parameter"] == "position") & (trials["phase"] == "tuning")]
    assert len(group_rows) and group_rows["choice"].notna().all()
    paths = plotdata.tuning_paths(found.trials, found.order, found.groups)
    assert set(paths["parameter"]) == set(NAMES)  # each of the group's parameters has a path


@pytest.mark.slow
def test_power_runs_on_it(
    seven_cohort: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """On a copy of `seven_cohort` as its cohort 1: the power's analysis of it is judged, not
    the sessions' run, nor its figure, left blank (test_power draws and judges one)."""
    import shutil

    from opto_cli.simulation.figures import power as power_figure

    monkeypatch.setattr(power_figure, "draw", lambda report, target, path: path.touch())
    out_dir = tmp_path / "power"
    shutil.copytree(seven_cohort, out_dir / "cohort_1")
    code, out = invoke(*POWER_ARGS, "--out", str(out_dir))
    assert code == 0, out
    report = json.loads((out_dir / "power.json").read_text())
    assert {"tuned_x_vs_mid", "evaluation_above_chance"} <= set(report["effects"])


def _grouped_paper(tmp_path: Path) -> Protocol:
    return load_protocol(_write(tmp_path, _with_group(PAPER.read_text())))


def test_a_session_paused_inside_the_group_resumes_to_complete_after_an_undo(
    tmp_path: Path,
) -> None:
    protocol = _grouped_paper(tmp_path)
    data, answers = tmp_path / "data", tmp_path / "answers.txt"
    answers.write_text("1\n1\n1\n1\n2\n1\nu\n2\np\n")  # v_max's four, then in the group
    robot = FakeRobot()
    outcome = run_session(
        protocol, data, "P01", lambda skip: FileAnswers(answers, skip), seed=5, robot_factory=robot
    )
    assert outcome.status == "paused"
    session = data / "P01" / "S1"
    choices = storage.read_rows(session, CHOICES)
    undone = [r for r in choices if r["action"] == "undo"]
    assert [r["parameter"] for r in undone] == POSITION  # the group's answer taken back whole
    assert {r["comparison"] for r in undone} == {"2"}
    events = storage.read_rows(session, EVENTS_TABLE)
    assert any(r["event"] == "undo" and r["parameter"] == "position" for r in events)
    from opto_cli.session.listing import overview

    (row,) = overview(data)
    assert row.comparisons == 4 + 2  # v_max's four, the group's two answers standing (once)
    outcome = simulate(protocol, data, seed=5, resume=True, robot=robot)
    assert outcome.status == "complete"
    _check_group_session(session, protocol)


def test_a_group_row_edited_by_hand_is_refused_at_the_resume(tmp_path: Path) -> None:
    protocol = _grouped_paper(tmp_path)
    data, answers = tmp_path / "data", tmp_path / "answers.txt"
    answers.write_text("1\n1\n1\n1\n2\n1\np\n")
    args = ["run", "--participant", "P01", "--data", str(data), "--protocol", str(protocol.path)]
    args += ["--seed", "5"]
    run_session(
        protocol,
        data,
        "P01",
        lambda skip: FileAnswers(answers, skip),
        seed=5,
        robot_factory=FakeRobot(),
    )
    edited = data / "P01" / "S1" / CHOICES
    lines = edited.read_text().splitlines(keepends=True)
    y_row = next(i for i, line in enumerate(lines) if line.startswith("y,1,choose,"))
    cells = lines[y_row].split(",")
    cells[4] = "0.2" if cells[4] != "0.2" else "-0.2"  # y's option 2 no longer the group's draw
    lines[y_row] = ",".join(cells)
    edited.write_text("".join(lines))
    code, out = invoke(*args, "--choices", str(answers), "--resume")
    assert code == 2, out
    said = " ".join(out.split())
    assert f"{edited}: row {y_row}" in said and "of group position" in said, out


@pytest.mark.usefixtures("fake_robot")  # the session's records, not its physics
def test_two_groups_of_renamed_parameters_and_a_new_control_run_to_complete(
    tmp_path: Path,
) -> None:
    tables = (
        '\n[oa.groups.place]\nparameters = ["x", "z"]\n'
        '\n[oa.groups.letting_go]\nparameters = ["grip", "hold"]\nmax_comparisons = 6\n'
    )
    text = HOLD.read_text()
    assert 'order = ["speed", "x", "z", "f_min", "hold"]' in text
    text = text.replace("[parameters.f_min]", '[parameters.grip]\ncontrol = "f_min"').replace(
        'order = ["speed", "x", "z", "f_min", "hold"]',
        'order = ["speed", "x", "z", "grip", "hold"]',
    )
    text = text.replace("[participant.ideal.f_min]", "[participant.ideal.grip]")
    text = text.replace("\nf_min = ", "\ngrip = ")
    text = text.replace('{ parameter = "f_min"', '{ parameter = "grip"')
    path = _write(tmp_path, _with_group(text, tables))
    protocol = load_protocol(path)
    assert protocol.parameters["grip"].control == "f_min"
    assert protocol.parameters["hold"].control == "release_delay"
    assert protocol.steps == ("speed", "place", "letting_go")
    data = tmp_path / "data"
    code, out = run_simulated(path, data, seed=4)
    assert code == 0, out
    session = data / "P01" / "S1"
    _check_group_session(session, protocol, "place")
    _check_group_session(session, protocol, "letting_go")
    tuned = {r["parameter"]: r for r in storage.read_rows(session, TUNED)}
    assert int(tuned["hold"]["comparisons"]) <= 6


def test_an_objects_protocol_tunes_its_group_once_per_object(tmp_path: Path) -> None:
    protocol = load_protocol(_write(tmp_path, _with_group(OBJECTS.read_text())))
    data = tmp_path / "data"
    outcome = simulate(protocol, data, seed=2)
    assert outcome.status == "complete"
    session = data / "P01" / "S1"
    assert replay.check(protocol, _records(session, protocol), _design(session)) is None
    tuned = storage.read_rows(session, TUNED)
    for name in ("light", "heavy"):
        mine = [r for r in tuned if r["object"] == name]
        assert [r["parameter"] for r in mine] == ["v_max", "x", "y", "z", "f_min"]
        assert {r["reading"] for r in mine if r["parameter"] in POSITION} == {"stochastic"}
    handovers = storage.read_rows(session, HANDOVERS)
    assert {r["object"] for r in handovers if r["parameter"] == "position"} == {"light", "heavy"}


PART_7 = [
    # a group naming an undeclared parameter
    (
        PAPER,
        lambda t: _with_group(t, '\n[oa.groups.position]\nparameters = ["x", "w"]\n'),
        "oa.groups.position.parameters",
        "unknown parameter 'w'; expected names from: v_max, x, y, z, f_min",
    ),
    # a group of one, of parameters apart in the order, sharing a parameter, named as one
    (
        PAPER,
        lambda t: _with_group(t, '\n[oa.groups.position]\nparameters = ["x"]\n'),
        "oa.groups.position.parameters",
        "expected at least two parameters",
    ),
    (
        PAPER,
        lambda t: _with_group(t, '\n[oa.groups.ends]\nparameters = ["v_max", "f_min"]\n'),
        "oa.groups.ends.parameters",
        "expected parameters next to each other in oa.order",
    ),
    (
        PAPER,
        lambda t: _with_group(t, GROUP + '\n[oa.groups.low]\nparameters = ["z", "f_min"]\n'),
        "oa.groups.low.parameters",
        "'z' is already in oa.groups.position",
    ),
    (
        PAPER,
        lambda t: _with_group(t, '\n[oa.groups.x]\nparameters = ["y", "z"]\n'),
        "oa.groups.x",
        "'x' is already a parameter or a column; expected a name of its own",
    ),
    (
        PAPER,
        lambda t: _with_group(t, '\n[oa.groups.position]\nparameters = ["x", "y"]\nsize = 2\n'),
        "oa.groups.position.size",
        "unknown key; expected one of: parameters, max_comparisons, max_rejections, scale",
    ),
    # a parameter bound to an unknown control; two parameters on one control
    (
        HOLD,
        lambda t: t.replace('control = "release_delay"', 'control = "grip_width"'),
        "parameters.hold.control",
        "unknown robot control 'grip_width'; expected one of: v_max, x, y, z, f_min, "
        "release_delay, retract_speed",
    ),
    (
        HOLD,
        lambda t: t.replace('control = "release_delay"', 'control = "v_max"'),
        "parameters.hold.control",
        "control 'v_max' is already set by parameters.speed; expected one parameter per control",
    ),
    # an object used but not declared
    (
        OBJECTS,
        lambda t: t.replace('objects = ["light", "heavy"]', 'objects = ["light", "mug"]'),
        "blocks.objects",
        "object 'mug' is not declared; expected names from: light, heavy",
    ),
]


@pytest.mark.parametrize(("base", "change", "key", "expected"), PART_7)
def test_bad_input_names_the_file_the_key_and_what_is_expected(
    tmp_path: Path, base: Path, change: object, key: str, expected: str
) -> None:
    assert callable(change)
    text = base.read_text()
    changed = change(text)
    assert changed != text
    path = _write(tmp_path, changed, "bad.toml")
    code, out = invoke("protocol", "validate", str(path))
    assert code == 2, out
    assert f"{path}: {key}: {expected}" in " ".join(out.split()), out
    with pytest.raises(ProtocolError) as raised:
        parse_protocol(changed, path)
    assert str(raised.value).startswith(f"{path}: {key}: ")


def test_a_group_answer_cut_short_by_a_crash_is_dropped_and_asked_again(tmp_path: Path) -> None:
    protocol = _grouped_paper(tmp_path)
    data, answers = tmp_path / "data", tmp_path / "answers.txt"
    answers.write_text("1\n1\n1\n1\n2\n1\np\n")
    robot = FakeRobot()
    run_session(
        protocol, data, "P01", lambda skip: FileAnswers(answers, skip), seed=5, robot_factory=robot
    )
    session = data / "P01" / "S1"
    assert storage.read_meta(session)["groups"] == {"position": POSITION}
    choices = session / CHOICES
    lines = choices.read_text().splitlines(keepends=True)
    assert [line.split(",")[0] for line in lines[-3:]] == POSITION
    choices.write_text("".join(lines[:-1]) + lines[-1][:9])  # z's row torn: x's and y's written
    # as a crash in that write leaves it: the next comparison's handovers never ran
    handovers = session / HANDOVERS
    kept = [
        line
        for line in handovers.read_text().splitlines(keepends=True)
        if ",tuning,position,3," not in line
    ]
    handovers.write_text("".join(kept))
    dropped = storage.repair(session)
    assert dropped[CHOICES] == 1 + 2  # the torn line, then the answer's first two rows
    assert choices.read_text().splitlines(keepends=True) == lines[:-3]
    outcome = simulate(protocol, data, seed=5, resume=True, robot=robot)
    assert outcome.status == "complete"
    _check_group_session(session, protocol)
