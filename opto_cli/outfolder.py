"""Output folders (`--out`) that never overwrite a user's files, and a matplotlib that writes
nothing under the home folder.

`opto analyze --out`, `opto simulate algorithm|replicate|calibrate|power --out` write files
of fixed names (report.md, summary.csv, …) into a folder that may already exist and hold the
user's own files of those names. Each command names its files first (`check`), and is refused,
before any work, when the folder holds one of them that opto did not write there or that was
changed since; a file it wrote and nobody touched is written anew (a rerun to the same folder).
What it wrote is listed, with each file's sha256, in the folder's `.opto-outputs.json` (`record`).

matplotlib keeps a font cache and reads a config under `~/.cache/matplotlib` and
`~/.config/matplotlib`, creating them: `quiet_matplotlib` points `MPLCONFIGDIR` at a folder of
this user's own under the system's temporary folder first (unless the user set one).
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import hashlib
import json
import os
import shutil
import stat
import tempfile
from collections.abc import Iterable
from pathlib import Path

from opto_cli.errors import OptoError

MANIFEST = ".opto-outputs.json"


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _manifest(out: Path) -> dict[str, str]:
    path = out / MANIFEST
    if path.is_symlink() or not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return {}  # unreadable: nothing counts as opto's, so nothing is overwritten
    files = data.get("files") if isinstance(data, dict) else None
    return {str(k): str(v) for k, v in files.items()} if isinstance(files, dict) else {}


def check(out: Path, names: Iterable[str], option: str = "--out") -> None:
    """Refuse (OptoError) when `out` is not a folder, or holds one of `names` that opto did
    not write there (or that changed since it did). Called before the command's work."""
    if not os.path.lexists(out):
        return
    if not out.is_dir():
        raise OptoError(f"{option} {out} exists and is not a folder", hint="Name a folder.")
    known = _manifest(out)
    clash = []
    for name in names:
        path = out / name
        if not os.path.lexists(path):
            continue
        mine = path.is_file() and not path.is_symlink() and known.get(name) == _sha256(path)
        if not mine:
            clash.append(name)
    if clash:
        raise OptoError(
            f"{out} already holds {', '.join(clash)}, not written there by opto (or changed "
            "since): nothing is overwritten",
            hint=f"Choose a new {option} folder, or move those files away first.",
        )


def make(out: Path, named: Path | None = None, option: str = "--out") -> None:
    """Make the folder `out` (and its parents), or say why it cannot be (OptoError, naming
    `named`, the folder asked for, when `out` is made for it)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        # a file where a folder must be: mkdir says "File exists" of the file itself
        why = "Not a directory" if isinstance(exc, FileExistsError) else exc.strerror
        raise OptoError(
            f"cannot write to {named or out}: {why}", f"Pass another {option} folder."
        ) from None


class Staged:
    """An --out folder written whole: the command writes into `folder`, a staging folder beside
    `out` (the same file system), and on leaving the `with` block without an error the new
    outputs take their place at once, so a stopped or failed run (killed, a disk full) leaves
    the old outputs or the new, never some of each, and a rerun works.

    How: when `out` does not exist the staging folder is renamed to it. Else every other entry
    of `out` (the user's files, opto's other outputs) is hard-linked into the staging folder
    (the files themselves untouched), and the two folders are swapped in one `renameat2`
    (RENAME_EXCHANGE); what the old folder held besides opto's replaced outputs and those
    links (a file the user added meanwhile) is moved back, and the rest deleted. A subfolder
    of `out` (the user's, an earlier replicate's `cohort_k/`) is linked across as a tree of
    new folders holding links to its files. Where that cannot be (a file system without hard
    links or exchange) the outputs are moved in one by one, the manifest last. A staging
    folder left by a killed run (its process gone) is cleared by the next run: only opto's
    outputs and links are deleted, anything else is moved back.
    """

    def __init__(self, out: Path, option: str = "--out") -> None:
        self.out = Path(os.path.realpath(out)) if out.is_symlink() else out
        self.option = option
        self.folder = self.out
        self._kept: list[Path] = []

    def __enter__(self) -> Staged:
        make(self.out.parent, self.out, self.option)
        for stale in self.out.parent.glob(f".{self.out.name}.opto-*.staging"):
            _clear_stale(stale, self.out)
        prefix = f".{self.out.name}.opto-{os.getpid()}-"
        try:
            self.folder = Path(
                tempfile.mkdtemp(prefix=prefix, suffix=".staging", dir=self.out.parent)
            )
        except OSError as exc:
            raise OptoError(
                f"cannot write to {self.out}: {exc.strerror}", f"Pass another {self.option} folder."
            ) from None
        return self

    def keep(self, paths: Iterable[Path]) -> list[Path]:
        """Record `paths` (files written into `folder`) for the manifest; their paths in `out`."""
        kept = [p for p in paths if p.parent == self.folder and p.is_file()]
        self._kept += kept
        return [self.out / p.name for p in kept]

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, *_: object
    ) -> None:
        if kind is not None:
            shutil.rmtree(self.folder, ignore_errors=True)
            if isinstance(error, OSError) and isinstance(error.filename, str):
                staged = str(self.folder)  # the message names the file in `out`
                if error.filename.startswith(staged):
                    error.filename = str(self.out) + error.filename[len(staged) :]
            return
        try:
            self._commit()
        except BaseException:
            if self.folder.is_dir():  # not swapped in: nothing of `out` changed
                shutil.rmtree(self.folder, ignore_errors=True)
            raise

    def _commit(self) -> None:
        check(self.out, [p.name for p in self._kept], self.option)  # changed meanwhile?
        known = _manifest(self.out)
        known.update((p.name, _sha256(p)) for p in self._kept)
        mine = {p.name for p in self._kept} | {MANIFEST}
        for name in list(known):
            if name not in mine and not (self.out / name).is_file():
                del known[name]
        _write_manifest(self.folder, known)
        if not os.path.lexists(self.out):
            umask = os.umask(0o022)
            os.umask(umask)
            self.folder.chmod(0o777 & ~umask)  # as mkdir would make it, not mkdtemp's 0o700
            self.folder.rename(self.out)
            return
        linked: set[str] = set()
        whole = True
        for entry in os.scandir(self.out):
            if entry.name in mine:
                continue
            linked.add(entry.name)  # before: a failed link leaves nothing of it behind
            try:
                if entry.is_dir(follow_symlinks=False):
                    _link_tree(Path(entry.path), self.folder / entry.name)
                else:
                    os.link(entry.path, self.folder / entry.name, follow_symlinks=False)
            except OSError:
                whole = False
                break
        if whole:
            self.folder.chmod(stat.S_IMODE(self.out.stat().st_mode))
            whole = _exchange(self.folder, self.out)
        if not whole:  # one by one, the manifest last
            for name in linked:
                _remove(self.folder / name)
            for p in self._kept:
                (self.folder / p.name).replace(self.out / p.name)
            (self.folder / MANIFEST).replace(self.out / MANIFEST)
            shutil.rmtree(self.folder, ignore_errors=True)
            return
        old = self.folder  # now the old folder
        for entry in os.scandir(old):
            if entry.name not in mine and entry.name not in linked:  # added meanwhile
                with contextlib.suppress(OSError):
                    if not os.path.lexists(self.out / entry.name):
                        Path(entry.path).rename(self.out / entry.name)
            elif entry.name in linked and entry.is_dir(follow_symlinks=False):
                _move_back(Path(entry.path), self.out / entry.name)
        shutil.rmtree(old, ignore_errors=True)


def _link_tree(source: Path, target: Path) -> None:
    """`target`: a new folder of `source`'s mode holding a link to each of its files, the
    same for each subfolder (the files themselves never copied or opened)."""
    target.mkdir()
    for entry in os.scandir(source):
        if entry.is_dir(follow_symlinks=False):
            _link_tree(Path(entry.path), target / entry.name)
        else:
            os.link(entry.path, target / entry.name, follow_symlinks=False)
    target.chmod(stat.S_IMODE(source.stat().st_mode))


def _remove(path: Path) -> None:
    """A link or a linked tree (removing a link leaves the file it names), if made."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif os.path.lexists(path):
        path.unlink()


def _move_back(old: Path, new: Path) -> None:
    """What `old` (a folder linked across as `new`) holds that `new` does not: a file added
    while the folders were linked and swapped, moved into `new`. The rest are links to what
    `new` holds, deleted with `old`."""
    with contextlib.suppress(OSError):
        for entry in os.scandir(old):
            twin = new / entry.name
            if entry.is_dir(follow_symlinks=False) and twin.is_dir() and not twin.is_symlink():
                _move_back(Path(entry.path), twin)
            elif not os.path.lexists(twin):
                Path(entry.path).rename(twin)


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one step (Linux's renameat2 with RENAME_EXCHANGE); False where the
    system or its file system cannot."""
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (AttributeError, OSError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    if renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    error = ctypes.get_errno()
    if error in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EXDEV):
        return False
    raise OSError(error, os.strerror(error), str(b))


def _clear_stale(stale: Path, out: Path) -> None:
    """Clear a staging folder whose run is gone: a link to an entry of `out` or a file its own
    manifest lists (unchanged) is deleted, as is everything of one never swapped in (no
    manifest: opto's outputs only); anything else (a file the user added while the folders
    swapped) is moved back into `out`. The folder of a running process is left alone."""
    pid = stale.name.removeprefix(f".{out.name}.opto-").split("-", 1)[0]
    if not pid.isdigit() or not stale.is_dir() or stale.is_symlink():
        return
    try:
        os.kill(int(pid), 0)
        return  # still running
    except ProcessLookupError:
        pass
    except OSError:
        return
    known = _manifest(stale)
    listed = (stale / MANIFEST).is_file()
    for entry in os.scandir(stale):
        path = Path(entry.path)
        twin = out / entry.name
        with contextlib.suppress(OSError):
            if os.path.lexists(twin) and os.path.samestat(
                entry.stat(follow_symlinks=False), twin.lstat()
            ):
                path.unlink()
            elif entry.is_dir(follow_symlinks=False) and twin.is_dir() and not twin.is_symlink():
                _move_back(path, twin)  # a linked subfolder: its links go, anything else back
                shutil.rmtree(path)
            elif (
                not listed
                or entry.name == MANIFEST
                or (entry.is_file(follow_symlinks=False) and known.get(entry.name) == _sha256(path))
            ):
                if entry.is_dir(follow_symlinks=False):
                    shutil.rmtree(path)
                else:
                    path.unlink()
            elif out.is_dir() and not os.path.lexists(twin):
                path.rename(twin)
    with contextlib.suppress(OSError):
        stale.rmdir()


def _write_manifest(out: Path, known: dict[str, str]) -> None:
    text = json.dumps({"written_by": "opto", "files": dict(sorted(known.items()))}, indent=2)
    fd, tmp = tempfile.mkstemp(prefix=f"{MANIFEST}.", suffix=".tmp", dir=out)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text + "\n")
        Path(tmp).replace(out / MANIFEST)
    finally:
        Path(tmp).unlink(missing_ok=True)


def record(out: Path, paths: Iterable[Path]) -> None:
    """List `paths` (files just written into `out`) in its manifest, with their sha256."""
    known = _manifest(out)
    for path in paths:
        if path.parent == out and path.is_file():
            known[path.name] = _sha256(path)
    _write_manifest(out, known)


def quiet_matplotlib() -> None:
    """Point matplotlib's config and cache at `<tmp>/opto-matplotlib-<uid>` (made private to
    this user; a folder of that name someone else owns is not used: a fresh one is made)."""
    if os.environ.get("MPLCONFIGDIR"):
        return
    os.environ["MPLCONFIGDIR"] = str(private_temp_folder("opto-matplotlib-"))


def private_temp_folder(prefix: str) -> Path:
    """`<tmp>/<prefix><uid>`, made private to this user; when a folder of that name is not
    this user's alone (another owner, a link, group- or world-writable) a fresh one is made."""
    uid = os.getuid() if hasattr(os, "getuid") else 0
    folder = Path(tempfile.gettempdir()) / f"{prefix}{uid}"
    with contextlib.suppress(FileExistsError):
        folder.mkdir(mode=0o700)
    try:
        info = folder.lstat()
        ours = stat.S_ISDIR(info.st_mode) and info.st_uid == uid and not info.st_mode & 0o022
    except OSError:
        ours = False
    return folder if ours else Path(tempfile.mkdtemp(prefix=prefix))
