"""Issue 29's done-when example (part 2): `tests/protocols/hold.toml` is the paper's protocol
with `v_max` renamed `speed`, the side (y) dropped and a `hold` bound to the simulated Sawyer's
`release_delay`. It validates and runs to complete in process and through a robot protocol 3
server, with handovers.csv columns named by it and the hold measured in activities.csv; a robot
that lacks release_delay (a protocol-2 server, the manual robot) is refused before the session
starts, naming it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.protocol import load_protocol
from opto_cli.robot.controls import CONTROLS
from opto_cli.session import storage
from opto_cli.vocab import HANDOVERS, PARAMETERS, SCHEMAS
from tests.served import run_served, run_simulated

HOLD = Path(__file__).parent / "protocols" / "hold.toml"
NAMES = ["speed", "x", "z", "f_min", "hold"]
runner = CliRunner()


def invoke(*args: str) -> tuple[int, str]:
    result = runner.invoke(app, list(args), env={"COLUMNS": "120"})
    return result.exit_code, result.output


def _expected_header() -> list[str]:
    fixed = list(SCHEMAS[HANDOVERS])
    at = fixed.index(PARAMETERS[0])
    return [*fixed[:at], *NAMES, *fixed[at + len(PARAMETERS) :]]


def _check_complete(session: Path) -> None:
    assert storage.read_meta(session)["status"] == "complete"
    assert (session / HANDOVERS).read_text().splitlines()[0].split(",") == _expected_header()
    handovers = storage.read_rows(session, HANDOVERS)
    assert {r["parameter"] for r in handovers if r["phase"] == "tuning"} == set(NAMES)
    assert "y" not in handovers[0] and "v_max" not in handovers[0]
    holds = {r["handover"]: float(r["hold"]) for r in handovers if r["success"] == "true"}
    assert len(set(holds.values())) > 1  # the hold was tuned
    releases = {
        a["handover"]: float(a["end"]) - float(a["start"])
        for a in storage.read_rows(session, "activities.csv")
        if a["agent"] == "robot" and a["activity"] == "release"
    }
    for handover, hold in holds.items():  # the hold asked is the release measured
        assert abs(releases[handover] - hold) < 1 / 240 / 2, handover


def test_it_validates_with_a_parameter_on_a_new_control() -> None:
    code, out = invoke("protocol", "validate", str(HOLD))
    assert code == 0, out
    assert "5 parameters (speed, x, z, f_min, hold)" in out
    protocol = load_protocol(HOLD)
    assert protocol.parameters["hold"].control == "release_delay"
    assert protocol.parameters["speed"].control == "v_max"
    practice = protocol.practice_params()
    assert practice["release_delay"] == 0.3 and practice["v_max"] == 0.4
    assert practice["y"] == CONTROLS["y"].default
    assert practice["retract_speed"] == protocol.robot.move_speed  # its [robot] default


@pytest.mark.slow
def test_a_simulated_session_completes_in_process(tmp_path: Path) -> None:
    data = tmp_path / "data"
    code, out = run_simulated(HOLD, data)
    assert code == 0, out
    assert "Session complete" in out and "Hold (hold)" in out
    _check_complete(data / "P01" / "S1")


def test_the_manual_robot_is_refused_naming_the_control(tmp_path: Path) -> None:
    data = tmp_path / "data"
    args = ["run", "--participant", "P01", "--data", str(data), "--robot", "manual"]
    code, out = invoke(*args, "--protocol", str(HOLD))
    assert code == 2, out
    assert "release_delay (parameter hold)" in " ".join(out.split())
    assert "manual" in out
    assert not data.exists() or not any(data.iterdir())


def _serve(tmp_path: Path, versions: tuple[int, ...]) -> tuple[int, str, Path, dict[str, Any]]:
    """`opto run --simulated` of hold.toml through an in-process `RobotServer` speaking
    `versions` (the simulated Sawyer behind it): exit code, output, data folder, session.json
    (empty when nothing was written)."""
    from opto_cli.robot.controls import defaults

    protocol = load_protocol(HOLD)
    data = tmp_path / "data"
    code, out = run_served(protocol, data, versions=versions, defaults=defaults(protocol.robot))
    session = data / "P01" / "S1"
    meta = storage.read_meta(session) if (session / "session.json").exists() else {}
    return code, out, data, meta


@pytest.mark.slow
def test_a_simulated_session_runs_through_a_protocol_3_server(tmp_path: Path) -> None:
    code, out, data, meta = _serve(tmp_path, (1, 2, 3))
    assert code == 0, out
    _check_complete(data / "P01" / "S1")
    (run,) = meta["runs"]
    assert run["protocol"] == 3 and "release_delay" in run["echo"]
    assert {c["name"]: c["unit"] for c in run["controls"]}["release_delay"] == "s"


def test_a_protocol_2_server_is_refused_before_the_session_starts(tmp_path: Path) -> None:
    code, out, data, meta = _serve(tmp_path, (1, 2))
    assert code == 2, out
    said = " ".join(out.split())
    assert "has no control release_delay (parameter hold)" in said and "sim via tcp://" in said
    assert not meta and (not data.exists() or not any(data.iterdir()))


@pytest.mark.slow
def test_a_cohort_of_it_is_analysed_per_declared_parameter(tmp_path: Path) -> None:
    """On the extrapolated pull: what is judged is the analysis of the declared parameters,
    not the physics of the pulls."""
    data = tmp_path / "sim"
    code, out = invoke(
        "simulate", "cohort", "-n", "2", "--seed", "2", "-w", "1", "--data", str(data),
        "--protocol", str(HOLD), "--pull", "extrapolated",
    )  # fmt: skip
    assert code == 0 and "2 run" in out, out
    code, out = invoke("analyze", str(data), "--format", "json")
    assert code == 0, out
    stats = json.loads(out)
    assert list(stats["parameters"]) == NAMES
    assert set(stats["tuned"]) == set(stats["comparisons"]["per_parameter"]) == set(NAMES)
