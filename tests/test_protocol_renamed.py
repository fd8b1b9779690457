"""A protocol's own parameters (issue 29 part 1): `tests/protocols/renamed.toml` names the paper's
parameters its own way (`speed` sets the robot's v_max, `height` its z, `grip` its f_min) and
drops the side (y, which runs at the robot's default). It validates, runs to complete in process
and through a robot server with handovers.csv columns named by it, and a simulated cohort of it
is analysed per declared parameter."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.protocol import ProtocolError, load_protocol
from opto_cli.robot.controls import CONTROLS
from opto_cli.rows import Handover
from opto_cli.session import storage
from opto_cli.vocab import HANDOVERS, PARAMETERS, SCHEMAS
from tests.cohort_fakes import extrapolated_cohort
from tests.served import run_served, run_simulated

RENAMED = Path(__file__).parent / "protocols" / "renamed.toml"
NAMES = ["speed", "x", "height", "grip"]
runner = CliRunner()


def invoke(*args: str) -> tuple[int, str]:
    result = runner.invoke(app, list(args), env={"COLUMNS": "120"})
    return result.exit_code, result.output


def _header(session: Path) -> list[str]:
    return (session / HANDOVERS).read_text().splitlines()[0].split(",")


def _expected_header() -> list[str]:
    fixed = list(SCHEMAS[HANDOVERS])
    at = fixed.index(PARAMETERS[0])
    return [*fixed[:at], *NAMES, *fixed[at + len(PARAMETERS) :]]


def test_it_validates_with_its_own_parameters_and_their_controls() -> None:
    code, out = invoke("protocol", "validate", str(RENAMED))
    assert code == 0, out
    assert "4 parameters (speed, x, height, grip)" in out
    protocol = load_protocol(RENAMED)
    assert list(protocol.parameters) == NAMES and list(protocol.order) == NAMES
    assert {n: p.control for n, p in protocol.parameters.items()} == {
        "speed": "v_max",
        "x": "x",
        "height": "z",
        "grip": "f_min",
    }
    practice = protocol.practice_params()
    assert practice["v_max"] == 0.4 and practice["z"] == 0.25 and practice["f_min"] == 17.0
    assert practice["y"] == CONTROLS["y"].default  # no parameter sets it: the robot's default
    assert protocol.stochastic.group == ("x", "height")  # the position's declared parameters


@pytest.mark.usefixtures("fake_robot")  # the session's records, not its physics
def test_a_simulated_session_completes_with_the_protocols_columns(tmp_path: Path) -> None:
    data = tmp_path / "data"
    code, out = run_simulated(RENAMED, data)
    assert code == 0, out
    assert "Session complete" in out and "Grip (grip)" in out
    session = data / "P01" / "S1"
    assert storage.read_meta(session)["status"] == "complete"
    assert _header(session) == _expected_header()
    handovers = storage.read_rows(session, HANDOVERS)
    assert {r["parameter"] for r in handovers if r["phase"] == "tuning"} == set(NAMES)
    first = handovers[0]
    assert (first["speed"], first["height"], first["grip"]) == ("0.4", "0.25", "17")
    assert "y" not in first and "v_max" not in first
    tuned = {r["parameter"] for r in storage.read_rows(session, "tuned.csv")}
    assert tuned == set(NAMES)
    again = runner.invoke(app, ["sessions", str(data)], env={"COLUMNS": "120"})
    assert again.exit_code == 0 and "complete" in again.output, again.output


def test_a_simulated_session_runs_through_a_robot_server(tmp_path: Path) -> None:
    data = tmp_path / "data"
    code, out = run_served(load_protocol(RENAMED), data)
    assert code == 0, out
    session = data / "P01" / "S1"
    assert storage.read_meta(session)["status"] == "complete"
    assert _header(session) == _expected_header()
    rows = storage.read_rows(session, HANDOVERS)
    assert all(r["peak_speed"] for r in rows if r["success"] == "true")  # measured by the server


@pytest.mark.slow
def test_a_cohort_of_it_is_analysed_per_declared_parameter(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The `--out` analysis without its figures (`report.write(figures=False)`): what is judged
    is trials.csv's columns, not the figures (tests/analysis draws and reads them)."""
    import functools

    from opto_cli.analysis import report

    monkeypatch.setattr(report, "write", functools.partial(report.write, figures=False))
    data = tmp_path / "sim"
    extrapolated_cohort(RENAMED, data)  # opto simulate cohort --protocol: test_protocol_hold
    code, out = invoke("analyze", str(data), "--format", "json")
    assert code == 0, out
    stats = json.loads(out)
    assert list(stats["parameters"]) == NAMES
    assert set(stats["tuned"]) == set(NAMES)
    assert set(stats["comparisons"]["per_parameter"]) == set(NAMES)
    assert set(stats["evaluation"]["per_parameter"]) == {"speed", "x", "grip"}
    code, out = invoke("analyze", str(data), "--out", str(tmp_path / "results"))
    assert code == 0, out
    trials = (tmp_path / "results" / "trials.csv").read_text().splitlines()[0].split(",")
    assert trials[trials.index("attempt") + 1 : trials.index("choice")] == NAMES


def test_opto_handover_sets_a_parameter_by_its_name_or_a_control_by_its_own() -> None:
    code, out = invoke(
        "handover", "--protocol", str(RENAMED), "--set", "speed=0.6", "--set", "y=0.1", "--json"
    )
    assert code == 0, out
    params = json.loads(out)["params"]
    assert params == {"v_max": 0.6, "x": 0.9, "y": 0.1, "z": 0.25, "f_min": 17.0}
    code, out = invoke("handover", "--protocol", str(RENAMED), "--set", "hold=2", "--json")
    assert code == 2 and "--set" in out and "speed, x, height, grip, v_max, y, z, f_min" in out


RENAMED_TEXT = RENAMED.read_text()


@pytest.mark.parametrize(
    ("old", "new", "key", "words"),
    [
        (
            'control = "v_max"',
            'control = "grip_width"',
            "parameters.speed.control",
            "unknown robot control 'grip_width'; expected one of: v_max, x, y, z, f_min, "
            "release_delay, retract_speed",
        ),
        (
            'control = "z"',
            'control = "x"',
            "parameters.height.control",
            "control 'x' is already set by parameters.x",
        ),
        (
            'order = ["speed", "x", "height", "grip"]',
            'order = ["speed", "y", "height", "grip"]',
            "oa.order",
            "unknown parameter 'y'; expected names from: speed, x, height, grip",
        ),
        (
            '{ parameter = "x", steps = "2" }',
            '{ parameter = "v_max", steps = "2" }',
            "evaluation.trials[0].parameter",
            "unknown parameter 'v_max'",
        ),
        (
            "[participant.ideal.height]",
            "[participant.ideal.z]",
            "participant.ideal.z",
            "unknown parameter",
        ),
        ("[parameters.grip]", "[parameters.Grip]", "parameters.Grip", "lowercase letters"),
        ("[parameters.grip]", "[parameters.duration]", "parameters.duration", "already a column"),
    ],
)
def test_bad_parameters_name_the_file_the_key_and_what_is_expected(
    tmp_path: Path, old: str, new: str, key: str, words: str
) -> None:
    assert old in RENAMED_TEXT
    path = tmp_path / "bad.toml"
    path.write_text(RENAMED_TEXT.replace(old, new, 1))
    with pytest.raises(ProtocolError) as caught:
        load_protocol(path)
    assert str(caught.value).startswith(f"{path}: {key}: "), caught.value
    assert words in str(caught.value), caught.value
    code, out = invoke("protocol", "validate", str(path))
    assert code == 2 and key in out, out


def test_protocol_show_says_which_control_each_parameter_sets() -> None:
    code, out = invoke("protocol", "show", str(RENAMED))
    assert code == 0, out
    assert "Robot controls: speed sets v_max, height sets z, grip sets f_min" in out
    assert "At the robot's defaults (no parameter sets them): y 0 m" in out
    code, out = invoke("protocol", "show")
    assert code == 0 and "Robot controls" not in out and "robot's defaults" not in out


def test_the_papers_targets_skip_or_refuse_what_does_not_apply(tmp_path: Path) -> None:
    from opto_cli.simulation import power

    protocol = load_protocol(RENAMED)
    names = [e.name for e in power.applicable(protocol)]
    assert names == [
        "tuned_x_vs_mid",
        "h_idle_after_tuning",
        "f_del_after_tuning",
        "r_idle_after_tuning",
        "evaluation_above_chance",
    ]
    assert power.applicable(load_protocol()) == power.EFFECTS
    code, out = invoke(
        "simulate", "replicate", "-n", "2", "-k", "1", "-w", "1", "--out", str(tmp_path / "r"),
        "--protocol", str(RENAMED),
    )  # fmt: skip
    assert code == 2 and "this protocol has no v_max, y, z, f_min" in out, out
    assert not (tmp_path / "r").exists()  # refused before anything ran
    code, out = invoke("simulate", "calibrate", "-n", "2", "-w", "1", "--joint", "-p", str(RENAMED))
    assert code == 2 and "this protocol has no v_max, y, z, f_min" in out, out


@pytest.mark.usefixtures("fake_robot")  # the session's records, not its physics
def test_a_paused_session_of_it_resumes_to_complete(tmp_path: Path) -> None:
    data, answers = tmp_path / "data", tmp_path / "choices.txt"
    answers.write_text("1\n2\n1\np\n")
    args = ["run", "--participant", "P01", "--data", str(data), "--protocol", str(RENAMED)]
    code, out = invoke(*args, "--choices", str(answers))
    assert code == 3, out
    session = data / "P01" / "S1"
    assert storage.header_parameters(session) == tuple(NAMES)
    seed = str(storage.read_meta(session)["seed"])
    code, out = invoke(*args, "--simulated", "--seed", seed, "--resume")
    assert code == 0 and "Session complete" in out, out
    assert storage.read_meta(session)["status"] == "complete"
    assert _header(session) == _expected_header()
    records = storage.read_records(session, Handover)
    assert all(list(r.values) == NAMES for r in records)


@pytest.mark.usefixtures("fake_robot")  # the session's records, not its physics
def test_a_session_a_ray_worker_returns_is_written_with_its_columns(tmp_path: Path) -> None:
    from opto_cli.simulation import cohort

    protocol = load_protocol(RENAMED)
    result, rows = cohort.run_in_memory(protocol, cohort.Member(0, "SIM001", 7))
    assert result.status == "complete" and rows is not None
    assert rows.parameters == tuple(NAMES)
    info = cohort.write_session(tmp_path, rows)
    assert _header(info.path) == _expected_header()
    assert storage.read_rows(info.path, HANDOVERS) == rows.tables[HANDOVERS]
