"""Output folders (`--out`) that never overwrite a user's files, and a matplotlib that writes
nothing under the home folder.

`opto analyze --out`, `opto simulate algorithm|replicate|calibrate --out` write files of fixed
names (report.md, summary.csv, …) into a folder that may already exist and hold the user's own
files of those names. Each command names its files first (`check`), and is refused, before any
work, when the folder holds one of them that opto did not write there or that was changed
since; a file it wrote and nobody touched is written anew (a rerun to the same folder). What it
wrote is listed, with each file's sha256, in the folder's `.opto-outputs.json` (`record`).

matplotlib keeps a font cache and reads a config under `~/.cache/matplotlib` and
`~/.config/matplotlib`, creating them: `quiet_matplotlib` points `MPLCONFIGDIR` at a folder of
this user's own under the system's temporary folder first (unless the user set one).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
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


def make(out: Path) -> None:
    """Make the folder `out` (and its parents), or say why it cannot be (OptoError)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OptoError(
            f"cannot write to {out}: {exc.strerror}", "Pass another --out folder."
        ) from None


def record(out: Path, paths: Iterable[Path]) -> None:
    """List `paths` (files just written into `out`) in its manifest, with their sha256."""
    known = _manifest(out)
    for path in paths:
        if path.parent == out and path.is_file():
            known[path.name] = _sha256(path)
    text = json.dumps({"written_by": "opto", "files": dict(sorted(known.items()))}, indent=2)
    fd, tmp = tempfile.mkstemp(prefix=f"{MANIFEST}.", suffix=".tmp", dir=out)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text + "\n")
        Path(tmp).replace(out / MANIFEST)
    finally:
        Path(tmp).unlink(missing_ok=True)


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
