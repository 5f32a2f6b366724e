"""A folder of logs written safely: one writer at a time, nothing mixed, nothing lost.

* :func:`folder_lock` holds an exclusive ``flock`` on ``.NAME.lock`` beside the folder for
  the whole recording, so a second writer is refused at once instead of interleaving.
* :func:`staging_folder` and :func:`replace_folder` (``diva.fileio``'s, shared with the
  trajectory writer) overwrite a folder by recording a complete new copy beside it and
  renaming it into place; the old copy is deleted only once the new one is in place.
* :func:`next_index` numbers appended runs after the last one; :func:`debris` finds what
  killed writers leave (hidden ``.partial`` trajectories, staging and old copies).
"""

from __future__ import annotations

import fcntl
import re
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from diva.fileio import made_public, replace_folder
from diva.sources.trajectory import LogError

__all__ = ["debris", "folder_lock", "is_empty", "next_index", "replace_folder", "staging_folder"]


@contextmanager
def folder_lock(folder: Path) -> Iterator[None]:
    """Hold the writer's lock of ``folder`` (``LogError`` if another process holds it)."""
    folder.parent.mkdir(parents=True, exist_ok=True)
    lock_path = folder.parent / f".{folder.name}.lock"
    with open(lock_path, "a") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise LogError(f"{folder}: another process is writing into it ({lock_path} is locked)") from None
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def is_empty(folder: Path) -> bool:
    return not folder.exists() or not any(folder.iterdir())


def staging_folder(folder: Path) -> Path:
    """A new hidden folder beside ``folder`` to record a complete replacement into."""
    folder.parent.mkdir(parents=True, exist_ok=True)
    return made_public(
        tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".recording", dir=folder.parent), folder=True
    )


def next_index(folder: Path, prefix: str) -> int:
    """One more than the highest NNN of ``folder/PREFIX_NNN`` (0 when there is none)."""
    pattern = re.compile(rf"{re.escape(prefix)}_(\d+)")
    numbers = (
        [int(m.group(1)) for p in folder.iterdir() if (m := pattern.fullmatch(p.name))]
        if folder.exists()
        else []
    )
    return max(numbers, default=-1) + 1


def debris(folder: Path) -> list[Path]:
    """What killed writers left: partial trajectories inside ``folder``, staging and old
    copies beside it."""
    inside = sorted(folder.glob(".*.partial")) if folder.exists() else []
    beside = sorted(
        p
        for p in folder.parent.glob(f".{folder.name}.*")
        if p.suffix in (".recording", ".old") and p.is_dir()
    )
    return inside + beside
