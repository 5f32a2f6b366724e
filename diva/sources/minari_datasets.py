"""DiVA logs as Minari datasets (Farama's format for offline RL), and back.

Needs the ``minari`` extra (``pip install 'diva-rl[minari]'``). One trajectory of T frames
is one episode of T observations and T - 1 steps, as the env would give it:

* observations: uint8 (T, 240, 320, 1), the ``DiVAFollow-v0`` observation space; stored
  raw (Minari's lossy JPEG encoding is off), so a round trip gives the same frames;
* actions: (T - 1,) the action taken at each step, in ``Discrete(6)`` (every action);
* rewards: the env's reward, 1.0 when the leader is visible in the step's next frame, from
  the log's ground truth; NaN for real logs, which have none;
* terminations: the env's, True for a step into a frame where the env's ``lost_after = 3``
  rule ends the episode (three unseen frames in a row; infos ``lost`` marks those frames).
  A naive run is recorded for its whole length, past such a step, so they may come before
  the end: each transition is labelled as the env would label it. Real logs have none.
  truncations: True at the last step unless it terminates;
* infos, (T,) each: ``action`` (the action taken at every frame, the last one included),
  ``time_s``, and the ground-truth columns the log has (``visible``, ``bearing``,
  ``distance``, ``gt_action``).

The dataset's ``description`` holds the logs' metadata as JSON, so reading an export gives
back the trajectories that were written. Episodes of other Minari datasets are read as
naive runs: their image observations in time order, every action AHEAD.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from arena.actions import Action
from diva.fileio import made_public
from diva.sources.trajectory import (
    MAX_CONTROL_STEPS,
    MAX_FRAME_PIXELS,
    TRUTH_COLUMNS,
    LogError,
    Trajectory,
    check_columns,
    fit_frame,
    json_default,
    stack_frames,
)

# namespace/name-vN: path components of letters, digits, '_', '.' and '-', none of them
# '.' or '..' (an id is a folder path under the datasets' root and must stay inside it)
DATASET_ID = re.compile(
    r"^((?!\.\.?/)[A-Za-z0-9_.-]+/)*[A-Za-z0-9_][A-Za-z0-9_.]*(-[A-Za-z0-9_.]+)*-v[0-9]+$"
)
ENV_ID = "diva_gym:DiVAFollow-v0"
DESCRIPTION_FORMAT = "diva-minari-export"
LOST_AFTER = 3
MAX_EPISODES = 100_000  # episodes of one dataset, bounded before Minari reads them
MAX_METADATA_BYTES = 16 * 2**20


def require_minari() -> Any:
    try:
        import minari
    except ImportError:
        raise LogError("Minari datasets need minari: pip install 'diva-rl[minari]'") from None
    return minari


def datasets_root() -> Path:
    """Minari's local root: ``$MINARI_DATASETS_PATH``, else ``~/.minari/datasets``."""
    root = os.environ.get("MINARI_DATASETS_PATH")
    return Path(root) if root else Path.home() / ".minari" / "datasets"


def is_dataset(path: str | os.PathLike) -> bool:
    """A Minari dataset folder (holding ``data/metadata.json``), its ``data`` folder, or
    the id of a dataset in the local root (``namespace/name-v0``)."""
    path = Path(path)
    if path.is_dir():
        return (path / "data" / "metadata.json").is_file() or (
            path.name == "data" and (path / "metadata.json").is_file()
        )
    return not path.exists() and bool(DATASET_ID.match(str(path))) and is_dataset(datasets_root() / path)


def read_dataset(path: str | os.PathLike, fit: str = "crop") -> list[Trajectory]:
    """The episodes of a Minari dataset (a folder or a local id) as trajectories; images of
    another shape are fitted to 320 x 240 as :func:`~diva.sources.trajectory.fit_frame` says."""
    path = Path(path)
    folder = path if path.is_dir() else datasets_root() / path
    data = folder if folder.name == "data" and not (folder / "data").is_dir() else folder / "data"
    minari = require_minari()
    check_dataset_size(data / "metadata.json", path)
    check_observation_sizes(data / "main_data.hdf5", path)
    try:
        dataset = minari.MinariDataset(data)
        episodes = list(dataset.iterate_episodes())
        description = dataset.storage.metadata.get("description") or ""
    except Exception as exc:  # h5py/arrow and Minari's own errors
        raise LogError(f"{path}: not a readable Minari dataset ({type(exc).__name__}: {exc})") from None
    if not episodes:
        raise LogError(f"{path}: the Minari dataset holds no episodes")
    metas = _exported_metas(description, len(episodes))
    return [_trajectory(e, metas[i], f"{path} episode {e.id}", fit) for i, e in enumerate(episodes)]


def check_dataset_size(metadata: Path, where: Path) -> None:
    """The episode count a dataset's ``metadata.json`` declares, bounded before Minari
    allocates for it: a whole number of at most MAX_EPISODES (a missing or unreadable file
    is Minari's to judge)."""
    try:
        size = metadata.stat().st_size
        if size > MAX_METADATA_BYTES:
            raise LogError(
                f"{metadata}: {size:,} bytes; a dataset's metadata of at most {MAX_METADATA_BYTES:,}"
            )
        declared = json.loads(metadata.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return
    episodes = declared.get("total_episodes") if isinstance(declared, dict) else None
    if episodes is not None and not (
        isinstance(episodes, int) and not isinstance(episodes, bool) and 0 <= episodes <= MAX_EPISODES
    ):
        raise LogError(
            f"{where}: {metadata.name} field 'total_episodes' is {episodes!r}; "
            f"at most {MAX_EPISODES:,} episodes are read"
        )


def check_observation_sizes(hdf5: Path, where: Path) -> None:
    """Each episode's image observations bounded by the shape its HDF5 file declares,
    before Minari reads them: at most MAX_CONTROL_STEPS + 1 frames of at most
    MAX_FRAME_PIXELS pixels (a small file may declare a huge compressed array). Another
    storage, or a file h5py cannot open, is Minari's to judge."""
    try:
        import h5py

        file = h5py.File(hdf5, "r")
    except (ImportError, OSError):
        return
    with file:
        for name, group in file.items():
            observations = group.get("observations") if isinstance(group, h5py.Group) else None
            if not isinstance(observations, h5py.Dataset) or observations.ndim < 3:
                continue  # a vector or a dict of observations: refused later, as not images
            shape = observations.shape
            if shape[0] > MAX_CONTROL_STEPS + 1 or shape[1] * shape[2] > MAX_FRAME_PIXELS:
                raise LogError(
                    f"{where} {name}: observations of shape {shape}; at most {MAX_CONTROL_STEPS + 1:,} "
                    f"images of {MAX_FRAME_PIXELS:,} pixels are read"
                )


def _exported_metas(description: str, n: int) -> list[dict]:
    try:
        exported = json.loads(description)
    except ValueError:
        exported = None
    if isinstance(exported, dict) and exported.get("format") == DESCRIPTION_FORMAT:
        metas = exported.get("trajectories")
        if isinstance(metas, list) and len(metas) == n and all(isinstance(m, dict) for m in metas):
            return metas
    return [{"source": "real"} for _ in range(n)]


def _trajectory(episode: Any, meta: dict, where: str, fit: str) -> Trajectory:
    observations = np.asarray(episode.observations)
    if len(observations) == 0:
        raise LogError(f"{where}: no observations")
    if observations.ndim not in (3, 4) or observations.dtype != np.uint8:
        raise LogError(
            f"{where}: observations must be 8-bit images, got {observations.dtype} {observations.shape}"
        )
    if observations.ndim == 4 and observations.shape[3] not in (1, 3):
        raise LogError(f"{where}: observations of {observations.shape[3]} channels (grey or RGB only)")
    if observations.ndim == 4 and observations.shape[3] == 1:
        observations = observations[:, :, :, 0]
    elif observations.ndim == 4:  # Gymnasium's images are RGB
        observations = observations[:, :, :, ::-1]
    frames = stack_frames(
        [fit_frame(o, f"{where} observation {i}", False, fit) for i, o in enumerate(observations)], where
    )
    infos = episode.infos or {}
    n = len(frames)
    columns = {}
    for name in ("action", "time_s", *TRUTH_COLUMNS):
        if name in infos:
            columns[name] = np.asarray(infos[name])
            if columns[name].shape != (n,):
                raise LogError(
                    f"{where}: infos[{name!r}] has shape {columns[name].shape} for {n} observations"
                )
    actions = columns.pop("action", np.full(n, int(Action.AHEAD)))
    times = columns.pop("time_s", None)
    truth = columns
    check_columns(where, times if times is not None else np.zeros(n), truth, actions)
    actions = actions.astype(np.int64)
    times = None if times is None else times.astype(np.float64)
    if "visible" in truth:
        truth["visible"] = truth["visible"].astype(bool)
    try:
        return Trajectory(frames, actions, times, truth or None, {**meta, "origin": where})
    except LogError as exc:
        raise LogError(f"{where}: {exc}") from None


def _episode(index: int, trajectory: Trajectory) -> Any:
    from minari.data_collector import EpisodeBuffer

    steps = len(trajectory) - 1
    truth = trajectory.truth or {}
    rewards = (
        np.asarray(truth["visible"][1:], dtype=np.float64) if "visible" in truth else np.full(steps, np.nan)
    )
    infos: dict[str, np.ndarray] = {
        "action": trajectory.actions.astype(np.int64),
        "time_s": trajectory.times.astype(np.float64),
    }
    infos.update({c: np.asarray(v) for c, v in truth.items()})
    if "visible" in truth:
        infos["lost"] = _lost(np.asarray(truth["visible"], dtype=bool))
    terminations = list(infos["lost"][1:]) if "lost" in infos else [False] * steps
    return EpisodeBuffer(
        id=index,
        seed=trajectory.meta.get("seed"),
        observations=trajectory.frames[:, :, :, None],
        actions=trajectory.actions[:-1].astype(np.int64),
        rewards=list(rewards),
        terminations=[bool(t) for t in terminations],
        truncations=[False] * (steps - 1) + [not terminations[-1]],
        infos=infos,
    )


def _lost(visible: np.ndarray) -> np.ndarray:
    """True where the env's tracker would end the episode: ``LOST_AFTER`` unseen frames."""
    run = np.zeros(len(visible), dtype=int)
    for i, seen in enumerate(visible):
        run[i] = 0 if seen else (run[i - 1] + 1 if i else 1)
    return run >= LOST_AFTER


@contextmanager
def _root(path: Path) -> Iterator[None]:
    """Minari writes under ``$MINARI_DATASETS_PATH``: point it at ``path`` for a while."""
    before = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(path)
    try:
        yield
    finally:
        if before is None:
            del os.environ["MINARI_DATASETS_PATH"]
        else:
            os.environ["MINARI_DATASETS_PATH"] = before


def check_dataset_id(dataset_id: str, overwrite: bool = False) -> Path:
    """The folder the dataset ``dataset_id`` would be written to, or a LogError for an id
    that is not ``namespace/name-v0`` or names a dataset that exists (unless ``overwrite``):
    the check an export makes first, so that a recording can make it before its work."""
    if not DATASET_ID.match(dataset_id):
        raise LogError(f"Minari dataset id {dataset_id!r} must look like 'namespace/name-v0'")
    _check_with_minari(dataset_id)
    target = datasets_root() / dataset_id
    if target.exists() and not overwrite:
        raise LogError(f"{target}: Minari dataset {dataset_id!r} exists (pass overwrite to replace it)")
    return target


def _check_with_minari(dataset_id: str) -> None:
    """Minari's own rules for an id (a namespace of two characters or more, no dots), where
    :data:`DATASET_ID` is looser: refused before any work, not when the dataset is written."""
    try:
        from minari.dataset.minari_dataset import parse_dataset_id
        from minari.namespace import validate_namespace
    except ImportError:  # no Minari, or another layout of it: its writer judges
        return
    try:
        namespace, _, _ = parse_dataset_id(dataset_id)
        if namespace is not None:
            validate_namespace(namespace)
    except (ValueError, TypeError) as exc:
        raise LogError(f"Minari dataset id {dataset_id!r}: Minari refuses it ({exc})") from None


def export_dataset(
    trajectories: list[Trajectory], dataset_id: str, overwrite: bool = False, author: str | None = None
) -> Path:
    """Write ``trajectories`` as the Minari dataset ``dataset_id`` in the local root
    (:func:`datasets_root`); returns its folder. The dataset is written beside the root's
    datasets and renamed into place when complete (Minari's ids are folder paths)."""
    check_dataset_id(dataset_id, overwrite)
    if not trajectories:
        raise LogError("no trajectories to export")
    short = [i for i, t in enumerate(trajectories) if len(t) < 2]
    if short:
        raise LogError(f"trajectory {short[0]} has one frame: a Minari episode needs a step")
    minari = require_minari()
    import gymnasium as gym

    root = datasets_root()
    target = root / dataset_id
    root.mkdir(parents=True, exist_ok=True)
    staging = made_public(tempfile.mkdtemp(prefix=".diva-export.", dir=root), folder=True)
    try:
        with _root(staging), warnings.catch_warnings():
            # Minari's advice to give a code link, an e-mail and an eval env: logs have none
            warnings.filterwarnings("ignore", category=UserWarning, module="minari.utils")
            minari.create_dataset_from_buffers(
                dataset_id,
                [_episode(i, t) for i, t in enumerate(trajectories)],
                observation_space=gym.spaces.Box(0, 255, (240, 320, 1), np.uint8),
                action_space=gym.spaces.Discrete(len(Action)),
                algorithm_name="naive runs (DiVA logs)",
                author=author,
                description=json.dumps(
                    {
                        "format": DESCRIPTION_FORMAT,
                        "env": ENV_ID,
                        "trajectories": [t.meta for t in trajectories],
                    },
                    default=json_default,
                ),
                jpeg_encoding=False,
            )
        namespace = dataset_id.rsplit("/", 1)[0] if "/" in dataset_id else None
        if namespace and not (root / namespace).is_dir():
            from minari.namespace import create_namespace

            with _root(root):
                create_namespace(namespace)
        target.parent.mkdir(parents=True, exist_ok=True)
        from diva.fileio import replace_folder

        replace_folder(staging / dataset_id, target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return target
