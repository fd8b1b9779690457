"""Writes outside what was asked: every command that writes into an --out folder × every file
name it writes, pre-placed there by the user, is refused before any work (exit 2, one
message, the file untouched); its own untouched output is written anew on a rerun, and its
output changed by hand is not. matplotlib's folder is this user's own (that it writes nothing
under the home folder, test_examples judges on the README's `opto analyze data/ --out results/`,
a process of its own with a home of its own)."""

from __future__ import annotations

import errno
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from opto_cli import outfolder
from opto_cli.analysis import report
from opto_cli.cli import app
from opto_cli.errors import OptoError
from opto_cli.simulation import power, replicate, study_run

from .conftest import POWER_ARGS, figures_copied_from, once_per_run

FIXTURES = Path(__file__).resolve().parent / "fixtures"
STUDY, STUDY_PROTOCOL = FIXTURES / "study", FIXTURES / "protocol.toml"
runner = CliRunner()

# (command, the files it writes into OUT); OUT is appended as --out OUT
WRITERS: dict[str, tuple[list[str], list[str]]] = {
    "analyze": (
        ["analyze", str(STUDY), "--protocol", str(STUDY_PROTOCOL), "--spss"],
        report.output_names(spss=True),
    ),
    "analyze --participant": (
        ["analyze", str(STUDY), "--protocol", str(STUDY_PROTOCOL), "--participant", "P01"],
        ["tuning_paths_P01.png"],
    ),
    "simulate algorithm": (
        ["simulate", "algorithm", "-n", "5", "--readings", "inclusive", "-w", "1"],
        list(study_run.STUDY_FILES),
    ),
    "simulate replicate": (
        ["simulate", "replicate", "-n", "2", "--cohorts", "1", "-w", "1"],
        list(replicate.FILES),
    ),
    "simulate power": (POWER_ARGS, list(power.FILES)),  # the suite's power_run: reruns resume
    "simulate calibrate": (["simulate", "calibrate", "-n", "5", "-w", "1"], ["calibration.csv"]),
    "simulate calibrate --joint": (
        ["simulate", "calibrate", "--joint", "-n", "5", "--rounds", "1", "-w", "1"],
        ["fit.csv"],
    ),
}
CASES = [(writer, name) for writer, (_, names) in WRITERS.items() for name in names]


@pytest.fixture(scope="session")
def algorithm_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`simulate algorithm`'s WRITERS args with `--out`, run once per test run (`once_per_run`;
    it exits 0): the first run its rerun and stopped tests go on from, each on a copy of its
    own."""

    def make(folder: Path) -> str:
        args, _ = WRITERS["simulate algorithm"]
        first = runner.invoke(app, [*args, "--out", str(folder / "out")])
        assert first.exit_code == 0, first.output
        return ""

    return once_per_run(tmp_path_factory, "outfolder-algorithm", make)[0] / "out"


def _first_run(writer: str, request: pytest.FixtureRequest) -> Path:
    """The first --out run of `writer`'s args (exit 0) that its rerun and stopped tests go on
    from, each on a copy of its own: analyze's is the suite's `fixture_study_out`, simulate
    algorithm's this file's `algorithm_out`, simulate power's the suite's `power_run` (its
    cohorts run once a test run; a rerun resumes them)."""
    if writer == "simulate power":
        return Path(request.getfixturevalue("power_run").out)
    fixture = {"analyze": "fixture_study_out", "simulate algorithm": "algorithm_out"}[writer]
    return Path(request.getfixturevalue(fixture))


FIGURE_DRAWN = {
    "simulate algorithm": ("opto_cli.simulation.study_run.study_drawing.draw", "study.png"),
    "simulate power": ("opto_cli.simulation.power.power_figure.draw", "power.png"),
}
"""Each simulate writer's figure: the function that draws it (the PNG's path its last
argument) and the file's name."""


def _figures_copied(mp: pytest.MonkeyPatch, writer: str, first: Path) -> None:
    """A rerun's figures, which these tests do not judge (tests/analysis, test_study_figure
    and test_power do), copied from `first`, the first run's folder, instead of drawn again:
    analyze's five (`figures_copied_from`), a simulate writer's one (`FIGURE_DRAWN`)."""
    if writer == "analyze":
        figures_copied_from(mp, first)
        return
    target, name = FIGURE_DRAWN[writer]

    def copy(*args: object) -> None:
        shutil.copyfile(first / name, str(args[-1]))

    mp.setattr(target, copy)


def test_the_corpus_covers_every_writer_and_file() -> None:
    assert len(CASES) == 11 + 1 + 3 + 3 + 3 + 1 + 1  # 7 writers, 23 files; x 2 kinds below


@pytest.mark.parametrize(("writer", "name"), CASES)
@pytest.mark.parametrize("kind", ["file", "symlink"])
def test_a_users_file_is_never_overwritten(
    tmp_path: Path, writer: str, name: str, kind: str
) -> None:
    out = tmp_path / "out"
    out.mkdir()
    mine = tmp_path / "mine.txt"
    mine.write_text("the user's own")
    if kind == "file":
        (out / name).write_text("the user's own")
    else:
        (out / name).symlink_to(mine)
    args, _ = WRITERS[writer]
    result = runner.invoke(app, [*args, "--out", str(out)])
    assert result.exit_code == 2, result.output
    shown = " ".join(result.output.split())
    assert f"already holds {name}" in shown and "nothing is overwritten" in shown
    assert "Traceback" not in result.output
    assert mine.read_text() == "the user's own"
    assert sorted(p.name for p in out.iterdir()) == [name]  # nothing else written either
    assert (out / name).read_text() == "the user's own"


@pytest.mark.slow
@pytest.mark.parametrize("writer", ["analyze", "simulate algorithm"])
def test_a_rerun_rewrites_its_own_output_but_not_one_changed_by_hand(
    tmp_path: Path, writer: str, request: pytest.FixtureRequest
) -> None:
    out = tmp_path / "out"
    args, names = WRITERS[writer]
    first = _first_run(writer, request)
    shutil.copytree(first, out)
    assert {n for n in names} <= {p.name for p in out.iterdir()}
    (out / "notes.txt").write_text("unrelated")  # other files are not its business
    with pytest.MonkeyPatch.context() as patched:
        _figures_copied(patched, writer, first)
        again = runner.invoke(app, [*args, "--out", str(out)])
    assert again.exit_code == 0, again.output
    changed = out / names[0]
    changed.write_text("edited by hand")
    refused = runner.invoke(app, [*args, "--out", str(out)])
    assert refused.exit_code == 2 and f"already holds {names[0]}" in " ".join(
        refused.output.split()
    )
    assert changed.read_text() == "edited by hand" and (out / "notes.txt").exists()


def test_an_out_that_is_a_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "out"
    path.write_text("x")
    with pytest.raises(OptoError, match="exists and is not a folder"):
        outfolder.check(path, ["report.md"])


def test_a_manifest_that_does_not_read_protects_everything(tmp_path: Path) -> None:
    (tmp_path / "report.md").write_text("x")
    (tmp_path / outfolder.MANIFEST).write_text("{not json")
    with pytest.raises(OptoError, match=r"already holds report\.md"):
        outfolder.check(tmp_path, ["report.md"])
    outfolder.record(tmp_path, [tmp_path / "report.md"])
    outfolder.check(tmp_path, ["report.md"])  # now listed as written, unchanged


def test_matplotlib_folder_is_this_users_own(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("MPLCONFIGDIR", "")  # restored (or removed) after the test
    monkeypatch.delenv("MPLCONFIGDIR")
    monkeypatch.setattr("tempfile.tempdir", str(tmp_path))
    shared = tmp_path / f"opto-matplotlib-{os.getuid()}"
    shared.mkdir(mode=0o777)
    shared.chmod(0o777)  # writable by anyone: not used
    outfolder.quiet_matplotlib()
    chosen = Path(os.environ["MPLCONFIGDIR"])
    assert chosen != shared and chosen.is_dir() and chosen.parent == tmp_path


def _snapshot(folder: Path) -> dict[str, tuple[bytes, int]]:
    return {
        p.name: (p.read_bytes() if p.is_file() else b"folder", p.stat().st_ino)
        for p in sorted(folder.iterdir())
    }


def _tree(folder: Path) -> dict[str, bytes]:
    """Every file under `folder`'s subfolders, by its path there."""
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.parent != folder
    }


def _no_staging_left(parent: Path) -> None:
    assert [p.name for p in parent.iterdir() if p.name.endswith(".staging")] == []


def _fail_mid_write(kind: str) -> Exception:
    if kind == "disk full":
        return OSError(errno.ENOSPC, "No space left on device")
    return RuntimeError("stopped mid-write")


STOPPED = [
    ("analyze", "opto_cli.analysis.report.stats_json"),  # after its figures and tables
    ("simulate algorithm", "opto_cli.simulation.study_run.study_drawing.draw"),
    ("simulate power", "opto_cli.simulation.power.power_figure.draw"),  # after power.md
]
"""The corpus of --out runs stopped mid-write (issue 31.5): 3 writers, each stopped by an
error and by a full disk after some of its files: 6 cases."""


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["error", "disk full"])
@pytest.mark.parametrize(("writer", "target"), STOPPED)
def test_a_run_stopped_mid_write_leaves_the_old_outputs_and_a_rerun_works(
    tmp_path: Path,
    writer: str,
    target: str,
    kind: str,
    monkeypatch: pytest.MonkeyPatch,
    request: pytest.FixtureRequest,
) -> None:
    assert len(STOPPED) == 3
    out = tmp_path / "out"
    args, names = WRITERS[writer]
    first = _first_run(writer, request)
    shutil.copytree(first, out)
    (out / "notes.txt").write_text("the user's own")
    before = _snapshot(out)
    cohorts = _tree(out)

    def fail(*_: object, **__: object) -> None:
        raise _fail_mid_write(kind)

    with monkeypatch.context() as patched:
        patched.setattr(target, fail)
        if writer == "analyze":  # its staged figures are thrown away: copies
            figures_copied_from(patched, first)
        stopped = runner.invoke(app, [*args, "--out", str(out)])
    assert stopped.exit_code != 0
    assert _snapshot(out) == before  # the old outputs, every byte, and the user's file
    assert _tree(out) == cohorts  # power's cohort folders too, every file
    _no_staging_left(tmp_path)
    with monkeypatch.context() as patched:
        _figures_copied(patched, writer, first)
        again = runner.invoke(app, [*args, "--out", str(out)])
    assert again.exit_code == 0, again.output  # opto's own outputs are still its own
    assert (out / "notes.txt").read_text() == "the user's own"
    assert (out / "notes.txt").stat().st_ino == before["notes.txt"][1]
    assert set(names) <= {p.name for p in out.iterdir()}
    _no_staging_left(tmp_path)


def _rewrite(out: Path, text: str) -> None:
    with outfolder.Staged(out) as stage:
        (stage.folder / "report.md").write_text(text)
        stage.keep([stage.folder / "report.md"])
        assert (out / "report.md").read_text() != text
    assert (out / "report.md").read_text() == text
    assert (out / "notes.txt").read_text() == "the user's own"
    outfolder.check(out, ["report.md"])  # recorded: a rerun may write it anew


def test_a_staged_folder_takes_the_place_of_the_old_outputs_whole(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with outfolder.Staged(out) as stage:  # a new folder: the staging folder renamed
        (stage.folder / "report.md").write_text("first")
        assert stage.keep([stage.folder / "report.md"]) == [out / "report.md"]
        assert not out.exists()  # nothing in place before the end
    assert (out / "report.md").read_text() == "first"
    (out / "notes.txt").write_text("the user's own")
    inode = (out / "notes.txt").stat().st_ino
    folder = out.stat().st_ino
    _rewrite(out, "second")  # the folders swap in one step (a new folder in its place)
    assert out.stat().st_ino != folder
    assert (out / "notes.txt").stat().st_ino == inode  # the user's file, never copied
    (out / "kept" / "deeper").mkdir(parents=True)  # a subfolder: linked across as a tree
    (out / "kept" / "deeper" / "mine.csv").write_text("the user's own too")
    (out / "kept").chmod(0o750)
    deep = (out / "kept" / "deeper" / "mine.csv").stat().st_ino
    folder = out.stat().st_ino
    _rewrite(out, "third")
    assert out.stat().st_ino != folder  # swapped whole, subfolder and all
    assert (out / "kept" / "deeper" / "mine.csv").stat().st_ino == deep
    assert (out / "kept" / "deeper" / "mine.csv").stat().st_nlink == 1  # no link left behind
    assert stat.S_IMODE((out / "kept").stat().st_mode) == 0o750
    assert (out / "notes.txt").stat().st_ino == inode
    _no_staging_left(tmp_path)
    assert sorted(p.name for p in out.iterdir()) == [
        outfolder.MANIFEST,
        "kept",
        "notes.txt",
        "report.md",
    ]


def test_a_staging_folder_left_by_a_killed_run_is_cleared(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("the user's own")
    gone = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        text=True,
        capture_output=True,
        check=True,
    ).stdout.strip()
    (out / "kept").mkdir()
    (out / "kept" / "mine.csv").write_text("the user's own too")
    stale = tmp_path / f".out.opto-{gone}-x1.staging"  # killed while writing
    stale.mkdir()
    (stale / "report.md").write_text("half")
    (stale / "kept").mkdir()  # killed while linking the subfolder across
    os.link(out / "kept" / "mine.csv", stale / "kept" / "mine.csv")
    with outfolder.Staged(out) as stage:
        assert not stale.exists()
        (stage.folder / "report.md").write_text("whole")
        stage.keep([stage.folder / "report.md"])
    assert (out / "report.md").read_text() == "whole"
    assert (out / "notes.txt").read_text() == "the user's own"
    assert (out / "kept" / "mine.csv").read_text() == "the user's own too"
    assert (out / "kept" / "mine.csv").stat().st_nlink == 1
    _no_staging_left(tmp_path)
