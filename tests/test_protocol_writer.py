"""The protocol file's writer (`opto simulate calibrate --joint --write FILE | --in-place`):
every writer × every hostile file (read-only, mode 600/444, symlink, hard link, CRLF, a
pre-placed temporary link, an existing target, a folder it cannot write, TOML forms a line
editor would break) either writes exactly what it says, keeping the file's form, mode and
links, or refuses with one message before the fit runs."""

from __future__ import annotations

import datetime as dt
import os
import stat
from collections.abc import Callable
from pathlib import Path

import pytest
from typer.testing import CliRunner

from opto_cli.cli import app
from opto_cli.errors import OptoError
from opto_cli.protocol import load_protocol
from opto_cli.simulation import fit

ROOT = Path(__file__).resolve().parent.parent
TEXT = (ROOT / "protocols" / "handover.toml").read_text(encoding="utf-8")
runner = CliRunner()

# valid TOML for the same tables, in the forms the first hostile pass tried
FORMS: dict[str, Callable[[str], str]] = {
    "as written": lambda t: t,
    "CRLF": lambda t: t.replace("\n", "\r\n"),
    "quoted headers": lambda t: t.replace("[participant.noise]", '[participant."noise"]'),
    "quoted keys": lambda t: t.replace("\nlapse = ", '\n"lapse" = '),
    "no fitted lines": lambda t: (
        "\n".join(line for line in t.splitlines() if not line.startswith("# fitted ")) + "\n"
    ),
}


def _values(protocol):  # type: ignore[no-untyped-def]
    return {**fit.current(protocol.population), "noise": 0.8, "lapse": 0.013, "p_centre": 0.71}


def _result(protocol):  # type: ignore[no-untyped-def]
    return fit.FitResult(_values(protocol), {}, 3.0, {}, {}, 5.0, 10, 400, 7, 2)


def _write(path: Path, dest: Path | None) -> str:
    protocol = load_protocol(path)
    target = fit.check_target(protocol, dest)
    return fit.write_protocol(target, _result(protocol), protocol, dt.date(2026, 12, 13))


def _reads_fitted(path: Path) -> None:
    pop = load_protocol(path).population
    assert set(pop.noise.values()) == {0.8} and pop.lapse == 0.013
    assert pop.ideal["y"].p_centre == 0.71


@pytest.mark.parametrize("form", sorted(FORMS))
@pytest.mark.parametrize("in_place", [False, True])
def test_every_form_is_edited_keeping_the_rest(tmp_path: Path, form: str, in_place: bool) -> None:
    text = FORMS[form](TEXT)
    path = tmp_path / "p.toml"
    path.write_bytes(text.encode())
    dest = None if in_place else tmp_path / "fitted.toml"
    _write(path, dest)
    written = path if in_place else dest
    assert written is not None
    _reads_fitted(written)
    new = written.read_bytes().decode()
    if not in_place:
        assert path.read_bytes().decode() == text  # the input never rewritten
    crlf = "\r\n" in text
    assert (new.count("\r\n") == new.count("\n")) if crlf else "\r" not in new
    kept = [line for line in text.splitlines() if line.startswith("#") and "fitted" not in line]
    assert all(line in new.splitlines() for line in kept)  # every comment stays
    assert new.count("# fitted 2026-12-13") == 5


def _key_lines(body: str) -> list[str]:
    """A table's `key = value` lines, not its comments (a `# fitted` line's command has `=`)."""
    return [ln for ln in body.splitlines() if "=" in ln and not ln.lstrip().startswith("#")]


def _table_moved(into: str, name: str) -> str:
    """The paper's protocol with `[participant.NAME]` written as an inline table or as
    dotted keys of `[participant]` instead of under its own header."""
    head, _, tail = TEXT.partition(f"[participant.{name}]\n")
    body, _, after = tail.partition("\n\n")
    pairs = [
        (ln.split("=")[0].strip(), ln.split("=")[1].split("#")[0].strip())
        for ln in _key_lines(body)
    ]
    if into == "inline":
        lines = f"{name} = {{ " + ", ".join(f"{k} = {v}" for k, v in pairs) + " }\n"
    else:
        lines = "".join(f"{name}.{k} = {v}\n" for k, v in pairs)
    return head + after.replace(
        "[participant.choice]\n", f"[participant]\n{lines}\n[participant.choice]\n", 1
    )


@pytest.mark.parametrize("into", ["inline", "dotted"])
def test_inline_and_dotted_tables_are_edited_in_their_form(tmp_path: Path, into: str) -> None:
    path = tmp_path / "p.toml"
    path.write_text(_table_moved(into, "threshold"))
    assert load_protocol(path).population == load_protocol().population  # the same model
    _write(path, tmp_path / "out.toml")
    _reads_fitted(tmp_path / "out.toml")
    new = (tmp_path / "out.toml").read_text()
    assert ("threshold = { " in new) if into == "inline" else ("threshold.x = " in new)
    assert "[participant.threshold]" not in new


def _refused(path: Path, dest: Path | None, match: str) -> None:
    with pytest.raises(OptoError, match=match):
        fit.check_target(load_protocol(path), dest)


@pytest.mark.parametrize("mode", [0o600, 0o640, 0o664])
def test_in_place_keeps_the_mode(tmp_path: Path, mode: int) -> None:
    path = tmp_path / "p.toml"
    path.write_text(TEXT)
    path.chmod(mode)
    _write(path, None)
    assert stat.S_IMODE(path.stat().st_mode) == mode
    _reads_fitted(path)


def test_a_read_only_protocol_is_refused_in_place_and_copied_to_a_new_file(tmp_path: Path) -> None:
    path = tmp_path / "p.toml"
    path.write_text(TEXT)
    path.chmod(0o444)
    _refused(path, None, "read-only")
    assert path.read_text() == TEXT and stat.S_IMODE(path.stat().st_mode) == 0o444
    _write(path, tmp_path / "new.toml")
    _reads_fitted(tmp_path / "new.toml")


def test_a_symlinked_protocol_is_edited_through_its_link(tmp_path: Path) -> None:
    real = tmp_path / "real.toml"
    real.write_text(TEXT)
    link = tmp_path / "link.toml"
    link.symlink_to(real)
    _write(link, None)
    assert link.is_symlink() and link.resolve() == real
    _reads_fitted(real)


def test_a_hard_linked_protocol_is_refused_in_place(tmp_path: Path) -> None:
    path = tmp_path / "p.toml"
    path.write_text(TEXT)
    os.link(path, tmp_path / "other.toml")
    _refused(path, None, "2 hard links")
    _write(path, tmp_path / "new.toml")  # a new file is fine: both links keep the old text
    assert path.read_text() == TEXT == (tmp_path / "other.toml").read_text()
    assert path.stat().st_nlink == 2


@pytest.mark.parametrize("kind", ["file", "symlink", "dangling symlink", "folder"])
def test_an_existing_target_is_never_overwritten(tmp_path: Path, kind: str) -> None:
    path = tmp_path / "p.toml"
    path.write_text(TEXT)
    outside = tmp_path / "outside.txt"
    outside.write_text("keep")
    dest = tmp_path / "new.toml"
    if kind == "file":
        dest.write_text("keep")
    elif kind == "symlink":
        dest.symlink_to(outside)
    elif kind == "dangling symlink":
        dest.symlink_to(tmp_path / "nowhere")
    else:
        dest.mkdir()
    _refused(path, dest, "exists")
    assert outside.read_text() == "keep"


@pytest.mark.parametrize("dest", [None, "new.toml"])
def test_a_pre_placed_temporary_link_is_not_written_through(
    tmp_path: Path, dest: str | None
) -> None:
    path = tmp_path / "p.toml"
    path.write_text(TEXT)
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    victim = outside / "victim.txt"
    victim.write_text("keep")
    name = dest or path.name
    for guess in (f".{name}.fit.tmp", f".{name}.tmp", f"{name}.tmp", f".{name}.swp"):
        (tmp_path / guess).symlink_to(victim)
    _write(path, tmp_path / dest if dest else None)
    assert victim.read_text() == "keep"
    leftovers = {p.name for p in tmp_path.iterdir()} - {"p.toml", "elsewhere", dest or ""}
    assert all((tmp_path / n).is_symlink() for n in leftovers)  # the temporary file is gone


def test_a_folder_that_cannot_take_a_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "p.toml"
    path.write_text(TEXT)
    _refused(path, tmp_path / "missing" / "new.toml", "cannot write a file in")
    if os.geteuid() != 0:
        folder = tmp_path / "ro"
        folder.mkdir()
        folder.chmod(0o555)
        _refused(path, folder / "new.toml", "cannot write a file in")


def test_dotted_keys_at_the_top_missing_keys_are_added_where_they_mean_the_table(
    tmp_path: Path,
) -> None:
    head, _, tail = TEXT.partition("[participant.noise]\n")
    body, _, after = tail.partition("\n\n")
    first = _key_lines(body)[0]
    key, value = first.split("=")[0].strip(), first.split("=")[1].split("#")[0].strip()
    path = tmp_path / "p.toml"
    # one of the noise keys given (the rest default): the fit adds the others
    path.write_text(f"participant.noise.{key} = {value}\n" + head + after)
    _write(path, tmp_path / "new.toml")
    _reads_fitted(tmp_path / "new.toml")


def test_a_form_the_editor_cannot_keep_is_refused_before_the_fit(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """What set_values refuses (test_protocol_edit: an edit that would not read back) is
    refused by check_target, before a fit, naming the file."""

    def cannot(*args: object) -> str:
        raise ValueError("cannot edit it in its form (the result would change other values)")

    monkeypatch.setattr(fit, "set_values", cannot)
    path = tmp_path / "p.toml"
    path.write_text(TEXT)
    with pytest.raises(OptoError, match=f"{path}: the fit cannot write its values into this"):
        fit.check_target(load_protocol(path), tmp_path / "new.toml")
    assert not (tmp_path / "new.toml").exists()


def test_the_command_refuses_before_fitting(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def no_fit(*args: object, **kwargs: object) -> None:
        raise AssertionError("the fit ran")

    monkeypatch.setattr(fit, "fit", no_fit)
    path = tmp_path / "p.toml"
    path.write_text(TEXT)
    (tmp_path / "taken.toml").write_text("x")
    ro = tmp_path / "ro.toml"
    ro.write_text(TEXT)
    ro.chmod(0o444)
    linked = tmp_path / "linked.toml"
    linked.write_text(TEXT)
    os.link(linked, tmp_path / "linked2.toml")
    cases = [
        (["-p", str(path), "--write", str(tmp_path / "taken.toml")], "exists"),
        (["-p", str(ro), "--in-place"], "read-only"),
        (["-p", str(linked), "--in-place"], "hard links"),
        (["-p", str(path), "--write", str(tmp_path / "no" / "x.toml")], "cannot write a file"),
    ]
    for args, message in cases:
        result = runner.invoke(app, ["simulate", "calibrate", "--joint", "-w", "1", *args])
        assert result.exit_code == 2, (args, result.output)
        assert message in " ".join(result.output.split()), args
        assert "Traceback" not in result.output
        assert result.output.count("Error") <= 1
