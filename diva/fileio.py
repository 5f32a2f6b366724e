"""Safe file helpers shared by logs, models and results: atomic writes, format-checked JSON."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any


def made_public(path: Path | str, folder: bool = False) -> Path:
    """Give a file from ``mkstemp`` (0600) or a folder from ``mkdtemp`` (0700) the mode
    ``open()`` or ``mkdir()`` would have given it: 0666 or 0777 less the process's umask,
    so that what a command writes reads like anything else the user makes."""
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(path, (0o777 if folder else 0o666) & ~mask)
    return Path(path)


def atomic_write(path: Path, write: Callable[[IO[bytes]], Any]) -> None:
    """Call ``write`` on a temporary file beside ``path``, then rename it onto ``path``.

    An interrupted write leaves ``path`` as it was and no temporary file behind. An
    OSError (a full disk, a folder that refuses files) is raised again naming ``path``,
    not the temporary file the user never asked for.
    """
    atomic_write_all([(path, write)])


def atomic_write_all(files: list[tuple[Path, Callable[[IO[bytes]], Any]]]) -> None:
    """:func:`atomic_write` for files that belong together (a model's ``.npz`` and its
    ``.json`` copy): every one is written to its temporary file before any is renamed, so
    a write that fails (a full disk, a folder that refuses files) leaves all of them as they
    were. The renames then follow one another: only a rename that fails, or an interrupt
    between two, can leave the first file new and the next one old."""
    written: list[tuple[str, Path]] = []
    try:
        for path, write in files:
            try:
                fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
            except OSError as exc:
                raise _naming(exc, path) from None
            written.append((tmp, path))
            try:
                with os.fdopen(fd, "wb") as f:
                    write(f)
                made_public(tmp)
            except OSError as exc:
                raise _naming(exc, path) from None
        for tmp, path in written:
            try:
                os.replace(tmp, path)
            except OSError as exc:
                raise _naming(exc, path) from None
    finally:
        for tmp, _path in written:
            if os.path.exists(tmp):
                os.unlink(tmp)


def _naming(exc: OSError, path: Path) -> OSError:
    """The same OSError (kind, errno and reason) with ``path`` as its file name."""
    if exc.errno is None:
        return OSError(f"{path}: could not be written ({exc})")
    return OSError(exc.errno, exc.strerror, str(path))


def replace_folder(new: Path, folder: Path) -> None:
    """Put the complete folder ``new`` in the place of ``folder``; an old ``folder`` is moved
    aside first (``.NAME.*.old``) and deleted only once ``new`` is in place, never deleted
    before. Between the two renames (an instant) ``folder`` is absent and both copies exist."""
    if not folder.exists():
        os.replace(new, folder)
        return
    old = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".old", dir=folder.parent))
    os.replace(folder, old)  # onto the empty placeholder
    os.replace(new, folder)
    shutil.rmtree(old)


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as indented JSON, atomically, making the folders it goes in."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda f: f.write(json.dumps(data, indent=2).encode()))


MAX_JSON_BYTES = 64 * 2**20  # a format-checked JSON file larger than this is refused unread


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """A JSON object's members, refusing a key given twice (``json`` keeps the last)."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            shown = key if len(key) <= 60 else key[:60] + "..."
            raise ValueError(f"the key {shown!r} is given twice in one object")
        out[key] = value
    return out


def loads_strict(text: str | bytes) -> Any:
    """``json.loads`` that refuses an object naming a key twice (a ``ValueError``): of two
    ``"features"``, Python's json keeps the last without a word, and a model or a log
    would then be read as something other than what its first reader sees."""
    return json.loads(text, object_pairs_hook=_unique_keys)


def read_format_json(path: Path, fmt: str, version: int | tuple[int, ...], error: type[Exception]) -> dict:
    """Read a JSON object whose 'format' field must match and whose 'version' must be
    ``version`` (or one of them); else ``error`` with a message naming the file and the field.
    A file of more than MAX_JSON_BYTES is refused before it is read."""
    versions = (version,) if isinstance(version, int) else tuple(version)
    size = path.stat().st_size
    if size > MAX_JSON_BYTES:
        raise error(f"{path}: {size:,} bytes; a {fmt} file of at most {MAX_JSON_BYTES:,} is read")
    try:
        meta = loads_strict(path.read_text())
    except (ValueError, RecursionError) as exc:  # bad JSON or UTF-8, huge integers, nesting
        raise error(f"{path}: not valid JSON ({type(exc).__name__}: {exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != fmt:
        raise error(f"{path}: field 'format' must be {fmt!r}")
    if meta.get("version") not in versions or isinstance(meta.get("version"), bool):
        raise error(f"{path}: unsupported 'version' {meta.get('version')!r}")
    return meta
