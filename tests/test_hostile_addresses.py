"""Addresses from the command line: every command that takes one refuses a bad one with one
message and exit 2 (no OverflowError, ValueError or traceback), before anything runs."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.errors import OptoError
from opto_cli.robot.remote import parse_address
from opto_cli.simulation import engine

runner = CliRunner()

BAD_ROBOT = (
    "tcp://[/]:1",
    "tcp://[::1:5",
    "tcp://h:0",
    "tcp://h:-1",
    "tcp://h:70000",
    "tcp://h:99999999999999999999",
    "tcp://:5757",
    "udp://h:5757",
    "tcp://h",
    "tcp://h:5757/x",
    "tcp://h:5757?connect_timeout=inf",
    "tcp://h:5757?nope=1",
    "",
    "[bold]x",
)
BAD_PORTS = ("-1", "70000", "65536", "99999999999999999999999")
BAD_RAY = ("ray://127.0.0.1:1", "ray://[/]:1", "ray://h", "ray://h:70000")


def invoke(*args: str) -> tuple[int, str]:
    result = runner.invoke(app, list(args), env={"COLUMNS": "250"})
    assert "Traceback" not in result.output, result.output
    return result.exit_code, result.output


@pytest.mark.parametrize("bad", BAD_ROBOT)
def test_the_one_parser_refuses_every_bad_robot_address(bad: str) -> None:
    with pytest.raises(OptoError, match="robot address"):
        parse_address(bad)


@pytest.mark.parametrize("bad", BAD_ROBOT)
def test_robot_check_and_run_refuse_a_bad_address(bad: str, tmp_path: Path) -> None:
    code, out = invoke("robot", "check", bad)
    assert code == 2 and "robot address" in out
    data = tmp_path / "data"
    code, out = invoke("run", "--participant", "P01", "--robot", bad, "--data", str(data))
    assert code == 2 and ("robot address" in out or "is not a robot" in out)
    assert not (data / "P01").exists()  # refused before a session exists


@pytest.mark.parametrize("port", BAD_PORTS)
def test_robot_serve_refuses_a_port_outside_0_to_65535(port: str) -> None:
    code, out = invoke("robot", "serve", "--port", port)
    assert code == 2 and "--port" in out


def test_a_good_address_still_parses() -> None:
    a = parse_address("tcp://[::1]:65535?handover_timeout=3")
    assert (a.host, a.port, a.handover_timeout, a.url) == ("::1", 65535, 3.0, "tcp://[::1]:65535")


@pytest.fixture
def no_ray_client(monkeypatch: pytest.MonkeyPatch) -> None:
    if importlib.util.find_spec("ray") is None:
        pytest.skip("Ray is not installed")
    real = importlib.util.find_spec

    def find_spec(name: str, *args: Any) -> Any:
        return None if name == "grpc" else real(name, *args)

    monkeypatch.setattr(engine.importlib.util, "find_spec", find_spec)


COMMANDS = (
    ("simulate", "cohort", "-n", "2"),
    ("simulate", "algorithm", "-n", "2"),
    ("simulate", "replicate", "-n", "2", "--cohorts", "2"),
    ("simulate", "calibrate", "-n", "2"),
)


@pytest.mark.parametrize("command", COMMANDS, ids=lambda c: c[1])
@pytest.mark.parametrize("address", BAD_RAY)
def test_every_ray_command_refuses_a_client_address_it_cannot_use(
    command: tuple[str, ...], address: str, no_ray_client: None, tmp_path: Path
) -> None:
    out_args = ("--data" if command[1] == "cohort" else "--out", str(tmp_path / "d"))
    code, out = invoke(*command, *out_args, "--engine", "ray", "--address", address)
    assert code == 2 and "--address" in out, out
    assert not (tmp_path / "d").exists()
