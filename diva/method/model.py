"""A value model: features plus a fitted value estimator, with safe persistence.

On disk a model is one ``NAME.npz`` written atomically (``diva.method.model_file``): the
weights, the metadata (format, feature settings, estimator and its parameters, the
controller's settings: action set, mode, margin and transition model) and a checksum
of both, with a readable ``NAME.json`` copy of the metadata beside it. Nothing loaded
executes code, and every field is validated. Version 1-2 pairs (``.npz`` + ``.json``)
still load; version 1 (before the controller's settings were saved) with the paper
pipeline's controller.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from diva.method.features import KeypointGrid
from diva.method.model_file import (
    FORMAT,
    READABLE_VERSIONS,
    VERSION,
    ModelFileError,
    model_path,
    read_model_file,
    write_model_file,
)
from diva.method.ranking import RankSVM, RegressionValue
from diva.method.settings import ControllerSettings

ESTIMATORS = {"RankSVM": RankSVM, "RegressionValue": RegressionValue}
__all__ = ["FORMAT", "READABLE_VERSIONS", "VERSION", "ModelFileError", "ValueModel"]


class ValueModel:
    """``features`` (a :class:`KeypointGrid`) and a fitted ``estimator`` (RankSVM or
    RegressionValue) whose value is V(x) = <w, x> + b over the flat grid, and the
    ``controller`` settings (:class:`ControllerSettings`) it was made for; the paper
    pipeline's by default."""

    def __init__(
        self,
        features: KeypointGrid,
        estimator: RankSVM | RegressionValue,
        controller: ControllerSettings | None = None,
    ) -> None:
        if not hasattr(estimator, "coef_"):
            raise ValueError("estimator must be fitted (it has no coef_)")
        if len(estimator.coef_) != features.n_features:
            raise ValueError(
                f"estimator has {len(estimator.coef_)} weights but the features give "
                f"{features.n_features} ({features!r})"
            )
        if controller is not None and not isinstance(controller, ControllerSettings):
            raise ValueError(f"controller must be a ControllerSettings, got {controller!r}")
        self.features = features
        self.estimator = estimator
        self.controller = controller if controller is not None else ControllerSettings()
        self.weights = np.asarray(estimator.coef_, dtype=np.float64)
        self.intercept = float(getattr(estimator, "intercept_", 0.0))
        self.weight_grid = self.weights.reshape(features.grid_shape)

    def values(self, frames: np.ndarray) -> np.ndarray:
        """V of each frame: (N, 240, 320) uint8 -> (N,) float64 (a single frame gives (1,))."""
        return self.features.transform(frames) @ self.weights + self.intercept

    def value_of_grid(self, grid: np.ndarray) -> float:
        """V of one feature grid of shape ``features.grid_shape``."""
        return float(np.tensordot(grid, self.weight_grid, axes=2)) + self.intercept

    # -- persistence ------------------------------------------------------------------------
    def metadata(self, notes: dict[str, Any] | None = None) -> dict[str, Any]:
        est = self.estimator
        return {
            "format": FORMAT,
            "version": VERSION,
            "features": {
                "kind": "KeypointGrid",
                **self.features.params(),
                "grid_shape": list(self.features.grid_shape),
            },
            "estimator": {"class": type(est).__name__, "params": _jsonable(est.get_params())},
            "controller": self.controller.params(),
            "n_weights": int(len(self.weights)),
            "notes": notes or {},
        }

    def save(self, path: str | os.PathLike, notes: dict[str, Any] | None = None) -> Path:
        """Write the model as one ``.npz`` (weights, metadata and their checksum, written to a
        temporary file then renamed) and a readable ``.json`` copy of the metadata beside
        it. ``path`` gets ``.npz`` appended unless it ends in ``.npz``. Returns the path."""
        npz = model_path(path)
        npz.parent.mkdir(parents=True, exist_ok=True)
        arrays = {
            "weights": self.weights,
            "intercept": np.array(self.intercept, dtype=np.float64),
            "grid_shape": np.array(self.features.grid_shape, dtype=np.int64),
        }
        write_model_file(npz, arrays, self.metadata(notes))
        return npz

    @classmethod
    def load(cls, path: str | os.PathLike, features: KeypointGrid | None = None) -> ValueModel:
        """Read a model saved by :meth:`save` (or a version 1-2 pair of ``.npz`` and ``.json``).

        Every field is validated; anything else raises a :class:`ModelFileError` naming the
        file and the field. ``features``, when given, must match the file's feature settings.
        """
        npz = model_path(path)
        return cls._from_contents(npz, *read_model_file(npz), features)

    @classmethod
    def from_bytes(
        cls, data: bytes, name: str = "model.npz", features: KeypointGrid | None = None
    ) -> ValueModel:
        """Read a model from the bytes of its version-3 ``.npz`` (``Path(f).read_bytes()``,
        or a model sent to another machine by value), validated as :meth:`load` validates a
        file; ``name`` stands for the file in the errors."""
        npz = Path(name)
        return cls._from_contents(npz, *read_model_file(npz, data), features)

    @classmethod
    def _from_contents(
        cls, npz: Path, meta: dict[str, Any], arrays: dict[str, np.ndarray], features: KeypointGrid | None
    ) -> ValueModel:
        source = npz if meta["version"] == VERSION else npz.with_suffix(".json")
        stored = _features_of(meta, source)
        if features is not None and features.params() != stored.params():
            diff = [k for k in stored.params() if stored.params()[k] != features.params()[k]]
            raise ModelFileError(
                f"{npz}: made for other feature settings ({', '.join(diff)}): file has "
                f"{stored.params()}, asked for {features.params()}"
            )
        estimator = _estimator_of(meta, source)
        # version 1 files predate the controller's settings; later ones must hold them
        controller_params = _field(meta, "controller", dict, source, {} if meta["version"] == 1 else None)
        try:
            controller = ControllerSettings.from_params(controller_params)
        except (TypeError, ValueError, OverflowError) as exc:
            raise ModelFileError(f"{source}: bad field 'controller' ({exc})") from None
        weights, intercept = _weights_of(arrays, stored, meta, npz, source)
        estimator.coef_ = weights
        estimator.n_features_in_ = len(weights)
        if isinstance(estimator, RegressionValue):
            estimator.intercept_ = intercept
        elif intercept != 0.0:
            raise ModelFileError(f"{npz}: field 'intercept' must be 0 for a RankSVM, got {intercept!r}")
        return cls(features or stored, estimator, controller)


def _field(meta: dict, name: str, kind: type, source: Path, default: Any = None) -> Any:
    if name not in meta:
        if default is not None:
            return default
        raise ModelFileError(f"{source}: missing field {name!r}")
    value = meta[name]
    if not isinstance(value, kind) or isinstance(value, bool) and kind is not bool:
        raise ModelFileError(f"{source}: field {name!r} must be a {kind.__name__}, got {value!r}")
    return value


def _features_of(meta: dict, source: Path) -> KeypointGrid:
    fmeta = _field(meta, "features", dict, source)
    if fmeta.get("kind", "KeypointGrid") != "KeypointGrid":
        raise ModelFileError(f"{source}: field 'features.kind' must be 'KeypointGrid', got {fmeta['kind']!r}")
    unknown = set(fmeta) - {"kind", "detector", "block", "threshold", "grid_shape"}
    if unknown:
        raise ModelFileError(f"{source}: unknown field 'features.{sorted(unknown)[0]}'")
    try:
        features = KeypointGrid(fmeta["detector"], fmeta["block"], fmeta["threshold"])
    except KeyError as exc:
        raise ModelFileError(f"{source}: missing field 'features.{exc.args[0]}'") from None
    except (TypeError, ValueError) as exc:
        raise ModelFileError(f"{source}: bad field 'features' ({exc})") from None
    if isinstance(fmeta["block"], bool) or isinstance(fmeta["threshold"], bool):
        raise ModelFileError(f"{source}: field 'features' holds a bool where a number belongs")
    if "grid_shape" in fmeta and fmeta["grid_shape"] != list(features.grid_shape):
        raise ModelFileError(
            f"{source}: field 'features.grid_shape' is {fmeta['grid_shape']!r}, but block "
            f"{features.block} gives {list(features.grid_shape)}"
        )
    return features


def _estimator_of(meta: dict, source: Path) -> RankSVM | RegressionValue:
    emeta = _field(meta, "estimator", dict, source)
    name = emeta.get("class")
    if not isinstance(name, str) or name not in ESTIMATORS:
        raise ModelFileError(
            f"{source}: field 'estimator.class' must be one of {sorted(ESTIMATORS)}, got {name!r}"
        )
    est_cls = ESTIMATORS[name]
    params = emeta.get("params", {})
    if not isinstance(params, dict):
        raise ModelFileError(f"{source}: field 'estimator.params' must be an object, got {params!r}")
    unknown = set(params) - set(est_cls().get_params())
    if unknown:
        raise ModelFileError(f"{source}: unknown field 'estimator.params.{sorted(unknown)[0]}' for {name}")
    estimator = est_cls(**params)
    try:
        estimator._validate_params()
    except (TypeError, ValueError, OverflowError) as exc:
        raise ModelFileError(f"{source}: bad field 'estimator.params' ({exc})") from None
    return estimator


def _weights_of(arrays: dict, features: KeypointGrid, meta: dict, npz: Path, source: Path):
    weights = np.asarray(arrays["weights"], dtype=np.float64)
    intercept = float(arrays["intercept"])
    grid_shape = tuple(int(v) for v in arrays["grid_shape"])
    if grid_shape != features.grid_shape:
        raise ModelFileError(
            f"{npz}: field 'grid_shape' is {grid_shape}, but the feature settings give {features.grid_shape}"
        )
    if weights.shape != (features.n_features,):
        rows, columns = features.grid_shape
        raise ModelFileError(
            f"{npz}: field 'weights' has shape {weights.shape}; a grid of {rows} x {columns} needs "
            f"({features.n_features},) (a file cut short or edited?)"
        )
    if "n_weights" in meta and (type(meta["n_weights"]) is not int or meta["n_weights"] != len(weights)):
        raise ModelFileError(
            f"{source}: field 'n_weights' is {meta['n_weights']!r}, the file has {len(weights)}"
        )
    if not np.isfinite(weights).all():
        raise ModelFileError(f"{npz}: field 'weights' holds NaN or infinite values")
    if not np.isfinite(intercept):
        raise ModelFileError(f"{npz}: field 'intercept' is {intercept!r}, not a finite number")
    # V sums weights times counts of at most block x block keypoints a cell: it must stay finite
    with np.errstate(over="ignore"):
        largest = float(np.abs(weights).sum()) * features.block**2 + abs(intercept)
    if not largest < 1e300:
        raise ModelFileError(
            f"{npz}: field 'weights' is so large that V overflows (sum of |w| {largest:.3g})"
        )
    return weights, intercept


def _jsonable(params: dict[str, Any]) -> dict[str, Any]:
    return {k: (v.item() if isinstance(v, np.generic) else v) for k, v in params.items()}
