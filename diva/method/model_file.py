"""The model file: one ``.npz`` holding the weights, the metadata and a checksum.

Version 3 (written now) is a single file written atomically: the arrays ``weights``
(float64, n), ``intercept`` (float64, scalar), ``grid_shape`` (int, 2), ``metadata`` (the
metadata JSON as a unicode scalar) and ``sha256`` (the hex digest of all of them), so
there is no pair of files to get out of step and a changed byte is refused. A readable
copy of the metadata is written beside it as ``NAME.json`` after the ``.npz``; the loader
never reads that copy for a version-3 file.

Versions 1 and 2 (``NAME.npz`` with the arrays, ``NAME.json`` with the metadata) are still
read, and validated the same way. Reading never unpickles: every member's ``.npy`` header
is read and checked (dtype kind, shape, size) before its data, so a header that declares
10^12 elements is refused without allocating anything.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from diva.fileio import atomic_write_all, loads_strict

FORMAT = "diva-value-model"
VERSION = 3
READABLE_VERSIONS = (1, 2, 3)
MAX_WEIGHTS = 320 * 240  # block 1: one weight per pixel
MAX_METADATA_CHARS = 10_000_000
ARRAYS = {  # name: (allowed dtype kinds, allowed ndim)
    "weights": ("f", 1),
    "intercept": ("f", 0),
    "grid_shape": ("iu", 1),
}


class ModelFileError(ValueError):
    """A model file that cannot be used; the message names the file and the field."""


def model_path(path: str | os.PathLike) -> Path:
    """The ``.npz`` of a model path: ``m``, ``m.npz`` and ``m.json`` give ``m.npz``; a name
    with another dot is kept whole (``run.1`` gives ``run.1.npz``, never ``run.npz``)."""
    p = Path(path)
    if p.suffix in (".npz", ".json"):
        return p.with_suffix(".npz")
    return p.with_name(p.name + ".npz")


def checksum(arrays: dict[str, np.ndarray], metadata_text: str) -> str:
    """The sha256 of the arrays' dtypes, shapes and bytes, and of the metadata text."""
    h = hashlib.sha256()
    for name in sorted(ARRAYS):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}:{a.dtype.str}:{a.shape};".encode())
        h.update(a.tobytes())
    h.update(metadata_text.encode())
    return h.hexdigest()


def write_model_file(path: Path, arrays: dict[str, np.ndarray], metadata: dict[str, Any]) -> None:
    """Write the version-3 file and the readable ``.json`` copy beside it, both to temporary
    files before either replaces its path: a failed write (a full disk) leaves the old
    pair, never a new ``.npz`` beside an old ``.json``."""
    text = json.dumps(metadata, indent=2)
    members = {**arrays, "metadata": np.array(text), "sha256": np.array(checksum(arrays, text))}
    copy = path.with_suffix(".json")
    atomic_write_all([(path, lambda f: np.savez(f, **members)), (copy, lambda f: f.write(text.encode()))])


def read_model_file(npz: Path, data: bytes | None = None) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The metadata and the arrays of a model file of any readable version.

    ``data``, when given, is the whole ``.npz`` file as bytes (a model sent over a network,
    a model in a dataset), read instead of the file ``npz``, which then only names it in
    errors; it must be version 3, since versions 1 and 2 keep their metadata in a second
    file. Raises :class:`ModelFileError` naming the file and the field for anything else.
    """
    if data is None and not npz.is_file():
        where = "" if npz.is_absolute() else f" in {Path.cwd()} (a relative path is from the working folder)"
        raise ModelFileError(f"{npz}: no such model file{where}")
    if data is not None and not isinstance(data, (bytes, bytearray, memoryview)):
        raise TypeError(f"{npz}: data must be bytes, got {type(data).__name__}")
    try:
        with zipfile.ZipFile(npz if data is None else io.BytesIO(data)) as archive:
            names = {n.removesuffix(".npy") for n in archive.namelist()}
            missing = set(ARRAYS) - names
            if missing:
                raise ModelFileError(f"{npz}: missing array {sorted(missing)[0]!r}")
            arrays = {name: _read_member(archive, npz, name, *ARRAYS[name]) for name in ARRAYS}
            embedded = "metadata" in names
            if embedded:
                text = str(_read_member(archive, npz, "metadata", "U", 0, MAX_METADATA_CHARS))
                digest = str(_read_member(archive, npz, "sha256", "U", 0, 64))
    except ModelFileError:
        raise
    except (
        zipfile.BadZipFile,
        zlib.error,
        OSError,
        EOFError,
        ValueError,
        KeyError,
        RuntimeError,  # an encrypted member
        NotImplementedError,  # an unknown compression method
    ) as exc:
        raise ModelFileError(f"{npz}: not a readable .npz model file ({exc})") from None
    if embedded:
        if digest != checksum(arrays, text):
            raise ModelFileError(f"{npz}: field 'sha256' does not match the contents: the file is damaged")
        meta = _parse_metadata(text, npz)
        if meta.get("version") != VERSION:
            raise ModelFileError(f"{npz}: field 'version' must be {VERSION} in a single-file model")
    elif data is not None:
        raise ModelFileError(
            f"{npz}: field 'metadata' is missing: a model read from bytes must be version {VERSION} "
            "(versions 1 and 2 keep their metadata in the .json beside; load those from disk)"
        )
    else:
        meta = _read_metadata_beside(npz)
    return meta, arrays


def _read_metadata_beside(npz: Path) -> dict[str, Any]:
    """The metadata of a version 1 or 2 model: the ``.json`` beside its ``.npz``."""
    meta_path = npz.with_suffix(".json")
    if not meta_path.is_file():
        raise ModelFileError(f"{meta_path}: no such model file (the metadata of {npz.name})")
    size = meta_path.stat().st_size
    if size > MAX_METADATA_CHARS:
        raise ModelFileError(
            f"{meta_path}: {size:,} bytes, more than a model's metadata holds ({MAX_METADATA_CHARS:,})"
        )
    try:
        meta = _parse_metadata(meta_path.read_text(), meta_path)
    except UnicodeDecodeError as exc:
        raise ModelFileError(f"{meta_path}: not valid JSON ({exc})") from None
    if meta.get("version") == VERSION:
        raise ModelFileError(f"{meta_path}: field 'version' 3 needs the metadata inside {npz.name}")
    return meta


def _parse_metadata(text: str, source: Path) -> dict[str, Any]:
    try:
        meta = loads_strict(text)
    except (ValueError, RecursionError) as exc:  # bad JSON, a 5,000-digit integer, nested too deep
        raise ModelFileError(f"{source}: not valid JSON ({type(exc).__name__}: {exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ModelFileError(f"{source}: field 'format' must be {FORMAT!r}")
    version = meta.get("version")
    if type(version) is not int or version not in READABLE_VERSIONS:
        raise ModelFileError(f"{source}: unsupported 'version' {version!r}")
    return meta


def _read_member(archive: zipfile.ZipFile, npz: Path, name: str, kinds: str, ndim: int, limit: int = 0):
    """One ``.npy`` member, its header checked before any data is read."""
    limit = limit or MAX_WEIGHTS
    with archive.open(f"{name}.npy") as f:
        raw = f.read(limit * 8 + 4096 if kinds != "U" else limit * 4 + 4096)
    buffer = io.BytesIO(raw)
    version = np.lib.format.read_magic(buffer)
    shape, fortran, dtype = _read_header(buffer, version)
    size = int(np.prod(shape, dtype=np.int64)) if shape else 1
    if dtype.kind not in kinds or dtype.hasobject or len(shape) != ndim or size > limit:
        raise ModelFileError(
            f"{npz}: field {name!r} must be a {ndim}-d array of kind {kinds!r} with at most {limit} "
            f"values, got {dtype} {shape}"
        )
    buffer.seek(0)
    return np.lib.format.read_array(buffer, allow_pickle=False)


def _read_header(buffer: io.BytesIO, version: tuple[int, int]):
    if version == (1, 0):
        return np.lib.format.read_array_header_1_0(buffer)
    if version == (2, 0):
        return np.lib.format.read_array_header_2_0(buffer)
    raise ValueError(f"unsupported .npy version {version}")
