"""A value model: features plus a fitted value estimator, with safe persistence.

On disk a model is two files written atomically: ``NAME.npz`` (the weights,
loaded with ``allow_pickle=False``) and ``NAME.json`` (readable metadata: format,
feature settings, estimator and its parameters, the controller's settings: action
set, mode, margin and transition model). Nothing loaded executes code. Files of
version 1 (before the controller's settings were saved) load with the paper
pipeline's controller.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from diva.controller import ControllerSettings
from diva.features import KeypointGrid
from diva.fileio import atomic_write, read_format_json
from diva.ranking import RankSVM, RegressionValue

FORMAT = "diva-value-model"
VERSION = 2
READABLE_VERSIONS = (1, 2)
ESTIMATORS = {"RankSVM": RankSVM, "RegressionValue": RegressionValue}


class ModelFileError(ValueError):
    """A model file that cannot be used; the message names the file and the field."""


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
        """Write ``path`` (.npz) and its .json beside it, each to a temporary file then renamed."""
        npz = Path(path).with_suffix(".npz")
        meta_path = npz.with_suffix(".json")
        npz.parent.mkdir(parents=True, exist_ok=True)
        meta = self.metadata(notes)
        atomic_write(
            npz,
            lambda f: np.savez(
                f,
                weights=self.weights,
                intercept=np.array(self.intercept),
                grid_shape=np.array(self.features.grid_shape),
            ),
        )
        atomic_write(meta_path, lambda f: f.write(json.dumps(meta, indent=2).encode()))
        return npz

    @classmethod
    def load(cls, path: str | os.PathLike, features: KeypointGrid | None = None) -> ValueModel:
        """Read a model saved by :meth:`save`.

        ``features``, when given, must match the file's feature settings; a model
        made for other settings is refused with a :class:`ModelFileError`.
        """
        npz = Path(path).with_suffix(".npz")
        meta_path = npz.with_suffix(".json")
        for p in (npz, meta_path):
            if not p.is_file():
                raise ModelFileError(f"{p}: no such model file")
        meta = read_format_json(meta_path, FORMAT, READABLE_VERSIONS, ModelFileError)
        try:
            controller = ControllerSettings.from_params(meta.get("controller", {}))
        except (TypeError, ValueError) as exc:
            raise ModelFileError(f"{meta_path}: bad field 'controller' ({exc})") from None
        try:
            fmeta = meta["features"]
            stored = KeypointGrid(fmeta["detector"], fmeta["block"], fmeta["threshold"])
            est_meta = meta["estimator"]
            est_cls = ESTIMATORS[est_meta["class"]]
            params = dict(est_meta["params"])
        except KeyError as exc:
            raise ModelFileError(f"{meta_path}: missing or unknown field {exc}") from None
        except (TypeError, ValueError) as exc:
            raise ModelFileError(f"{meta_path}: bad field 'features' ({exc})") from None
        if features is not None and features.params() != stored.params():
            diff = [k for k in stored.params() if stored.params()[k] != features.params()[k]]
            raise ModelFileError(
                f"{npz}: made for other feature settings ({', '.join(diff)}): file has "
                f"{stored.params()}, asked for {features.params()}"
            )
        try:
            with np.load(npz, allow_pickle=False) as data:
                weights = np.asarray(data["weights"], dtype=np.float64)
                intercept = float(data["intercept"])
                grid_shape = tuple(int(v) for v in data["grid_shape"])
        except ValueError as exc:
            raise ModelFileError(f"{npz}: refused ({exc}); object arrays are never loaded") from None
        except KeyError as exc:
            raise ModelFileError(f"{npz}: missing array {exc}") from None
        except (OSError, EOFError) as exc:
            raise ModelFileError(f"{npz}: not a readable .npz file ({exc})") from None
        if grid_shape != stored.grid_shape or weights.shape != (stored.n_features,):
            raise ModelFileError(
                f"{npz}: field 'weights' has shape {weights.shape} for grid {grid_shape}, but the "
                f"feature settings give {stored.grid_shape}"
            )
        if not np.isfinite(weights).all() or not np.isfinite(intercept):
            raise ModelFileError(f"{npz}: field 'weights' holds NaN or infinite values")
        estimator = est_cls(**params)
        estimator.coef_ = weights
        estimator.n_features_in_ = len(weights)
        if est_cls is RegressionValue:
            estimator.intercept_ = intercept
        return cls(features or stored, estimator, controller)


def _jsonable(params: dict[str, Any]) -> dict[str, Any]:
    return {k: (v.item() if isinstance(v, np.generic) else v) for k, v in params.items()}
