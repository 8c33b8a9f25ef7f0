"""The output folder of a run (``--out``): checked before any work, recordings staged inside it
and published by rename, and the staging folders of crashed runs removed at the next run.

Why inside: the output folder may be its own file system (a Docker volume, an NFS share, a
tmpfs). A rename from anywhere else into it fails there (``EXDEV``, "Invalid cross-device
link"); a rename within it is atomic. So a run writes its recordings into a hidden folder of
the output folder, ``.staging-<run key 16>-<origin>-<pid>-<random>``, and renames each
complete file into the output folder itself (:func:`publish`). A process killed while it
writes leaves that folder behind, with nothing else: the published names appear only whole.

Stale staging folders (:func:`stale_staging_dirs`) are removed by the next run into the same
folder (:func:`make_staging_dir`): those made on this machine and PID namespace (the
``<origin>``: host name and PID namespace) by a process that is no longer alive, and any
older than :data:`STALE_STAGING_AGE_S` (made elsewhere, where the PID cannot be checked; a
recordings step takes seconds to minutes). Folders of live runs are left alone.
"""

from __future__ import annotations

import os
import re
import shutil
import socket
import time
import uuid
from collections.abc import Sequence
from pathlib import Path

from trackdeg.errors import OutputDirError

#: Name prefix of a staging folder inside the output folder.
STAGING_PREFIX = ".staging-"

#: Characters of the run key in a staging folder's name.
STAGING_KEY_CHARS = 16

#: Age [s] after which a staging folder is stale whoever made it (6 h).
STALE_STAGING_AGE_S = 6 * 3600.0

_STAGING_NAME = re.compile(
    rf"^{re.escape(STAGING_PREFIX)}(?P<key>[0-9a-zA-Z]*)-(?P<origin>.+)-(?P<pid>\d+)-(?P<token>[0-9a-f]+)$")
_UNSAFE = re.compile(r"[^0-9A-Za-z.]+")


def origin() -> str:
    """Where this process runs, as a file-name part: the host name and, on Linux, the inode of
    this process's PID namespace (two containers with the same host name see different PIDs).
    Only staging folders of this origin are checked for a live PID."""
    host = _UNSAFE.sub("_", socket.gethostname()) or "host"
    try:
        ns = str(Path("/proc/self/ns/pid").readlink())  # 'pid:[4026531836]'
    except OSError:
        return host
    digits = "".join(c for c in ns if c.isdigit())
    return f"{host}.{digits}" if digits else host


def pid_alive(pid: int) -> bool:
    """True if a process ``pid`` exists in this PID namespace (signal 0)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # it exists, owned by another user
        return True
    return True


def _nearest_existing(path: Path) -> Path:
    for candidate in (path, *path.parents):
        if candidate.exists() or candidate.is_symlink():
            return candidate
    return Path(path.anchor or ".")


def check_out_dir(out_dir: str | os.PathLike[str]) -> Path:
    """``out_dir`` as an absolute path if a run can write its recordings there; it is neither
    created nor changed (a run that fails before its recordings leaves no folder behind).

    Raises
    ------
    trackdeg.errors.OutputDirError
        If ``out_dir`` is a file (or a broken link), or does not exist and its nearest existing
        parent is a file or not writable, or exists and is not writable.
    """
    out = Path(out_dir).expanduser().absolute()
    if out.exists():
        if not out.is_dir():
            raise OutputDirError(f"output folder {out} is a file, not a folder; give a folder for the recordings "
                                 "(--out DIR)")
        if not os.access(out, os.W_OK | os.X_OK):
            raise OutputDirError(f"output folder {out} is not writable by this user (uid {os.getuid()})")
        return out
    if out.is_symlink():
        raise OutputDirError(f"output folder {out} is a broken symbolic link (to {out.readlink()})")
    parent = _nearest_existing(out.parent)
    if not parent.is_dir():
        raise OutputDirError(f"output folder {out} cannot be created: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputDirError(f"output folder {out} cannot be created: {parent} is not writable by this user "
                             f"(uid {os.getuid()})")
    return out


def staging_name(run_key: str) -> str:
    """A new staging folder name: ``.staging-<key16>-<origin>-<pid>-<random>``."""
    key = re.sub(r"[^0-9A-Za-z]", "", run_key)[:STAGING_KEY_CHARS]
    return f"{STAGING_PREFIX}{key}-{origin()}-{os.getpid()}-{uuid.uuid4().hex[:8]}"


def is_stale(folder: Path, *, now: float | None = None, here: str | None = None) -> bool:
    """True if ``folder`` (a staging folder) belongs to no live run: made at this
    :func:`origin` by a process that is gone, or older than :data:`STALE_STAGING_AGE_S`."""
    match = _STAGING_NAME.match(folder.name)
    if match is None:
        return False
    try:
        age = (time.time() if now is None else now) - folder.stat().st_mtime
    except FileNotFoundError:
        return False
    if age > STALE_STAGING_AGE_S:
        return True
    if match["origin"] != (origin() if here is None else here):
        return False
    pid = int(match["pid"])
    return pid != os.getpid() and not pid_alive(pid)


def stale_staging_dirs(out_dir: str | os.PathLike[str]) -> list[Path]:
    """The stale staging folders in ``out_dir`` (:func:`is_stale`), sorted by name."""
    out = Path(out_dir)
    if not out.is_dir():
        return []
    here = origin()
    return sorted(p for p in out.glob(f"{STAGING_PREFIX}*") if p.is_dir() and not p.is_symlink()
                  and is_stale(p, here=here))


def legacy_staging_dirs(out_dir: str | os.PathLike[str], *, now: float | None = None) -> list[Path]:
    """Staging folders that trackdeg 0.1/0.2 made *beside* ``out_dir``
    (``.<name>.staging-<random>``, no PID in the name), older than :data:`STALE_STAGING_AGE_S`."""
    out = Path(out_dir).absolute()
    now = time.time() if now is None else now
    found = []
    try:
        for p in out.parent.glob(f".{out.name}.staging-*"):
            if p.is_dir() and not p.is_symlink() and now - p.stat().st_mtime > STALE_STAGING_AGE_S:
                found.append(p)
    except OSError:
        return []
    return sorted(found)


def clean_stale_staging(out_dir: str | os.PathLike[str]) -> list[Path]:
    """Remove :func:`stale_staging_dirs` of ``out_dir`` and :func:`legacy_staging_dirs` beside
    it (best effort: a folder that cannot be removed stays); returns those removed."""
    removed = []
    for folder in [*stale_staging_dirs(out_dir), *legacy_staging_dirs(out_dir)]:
        shutil.rmtree(folder, ignore_errors=True)
        if not folder.exists():
            removed.append(folder)
    return removed


def make_staging_dir(out_dir: str | os.PathLike[str], run_key: str) -> Path:
    """Create ``out_dir`` if needed (after :func:`check_out_dir`), remove its stale staging
    folders, and create a new, empty staging folder inside it (:func:`staging_name`)."""
    out = check_out_dir(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputDirError(f"output folder {out} cannot be created: {err.strerror or err}") from None
    clean_stale_staging(out)
    staging = out / staging_name(run_key)
    try:
        staging.mkdir()
    except OSError as err:
        raise OutputDirError(f"cannot write into output folder {out}: {err.strerror or err}") from None
    return staging


def _fsync(path: Path, *, directory: bool = False) -> None:
    """Flush ``path`` to its device (best effort: some file systems refuse it for folders)."""
    try:
        fd = os.open(path, os.O_RDONLY | (os.O_DIRECTORY if directory else 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def publish(files: Sequence[Path], out_dir: str | os.PathLike[str]) -> list[Path]:
    """Move complete files of a staging folder of ``out_dir`` into ``out_dir`` itself (each
    flushed, then renamed: one file system, so each name appears whole or not at all), flush
    the folder; returns the new paths in the order given.

    Raises
    ------
    trackdeg.errors.OutputDirError
        If a file is not in a folder of ``out_dir`` (a rename could cross file systems).
    """
    out = Path(out_dir).absolute()
    moved = []
    for f in files:
        f = Path(f).absolute()
        if f.parent.parent != out:
            raise OutputDirError(f"{f} is not staged inside the output folder {out}")
        _fsync(f)
    for f in files:
        target = out / Path(f).name
        Path(f).replace(target)
        moved.append(target)
    _fsync(out, directory=True)
    return moved
