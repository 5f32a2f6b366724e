"""diva.model: ValueModel values and safe persistence."""

from __future__ import annotations

import json

import numpy as np
import pytest

from diva.features import KeypointGrid
from diva.model import ModelFileError, ValueModel
from diva.ranking import RankSVM, RegressionValue
from tests.test_features import textured_blob


def fitted(estimator, features: KeypointGrid):
    rng = np.random.default_rng(0)
    X = rng.poisson(0.05, size=(40, features.n_features)).astype(float)
    t = np.tile(np.arange(10), 4)
    X[:, :50] += (10 - t)[:, None] * 0.1
    return estimator.fit(X, -t.astype(float), np.repeat(np.arange(4), 10))


@pytest.mark.parametrize("estimator", [RankSVM(C=1e-3), RegressionValue(alpha=10.0)])
def test_save_load_round_trip(tmp_path, estimator):
    features = KeypointGrid(detector="fast", block=16)
    model = ValueModel(features, fitted(estimator, features))
    frames = np.stack([textured_blob(100), textured_blob(220)])
    path = model.save(tmp_path / "m")
    assert path.suffix == ".npz" and path.with_suffix(".json").is_file()
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["features"]["block"] == 16 and meta["estimator"]["class"] == type(estimator).__name__
    loaded = ValueModel.load(path)
    np.testing.assert_allclose(loaded.values(frames), model.values(frames))
    assert loaded.features == features
    assert loaded.estimator.get_params() == estimator.get_params()
    assert not list(tmp_path.glob(".*tmp"))  # no temporary file left behind


def test_values_shape():
    features = KeypointGrid(block=16)
    model = ValueModel(features, fitted(RankSVM(), features))
    assert model.values(textured_blob(100)).shape == (1,)
    grid = features(textured_blob(100))
    assert model.value_of_grid(grid) == pytest.approx(model.values(textured_blob(100))[0])


def test_refuses_other_feature_settings(tmp_path):
    features = KeypointGrid(block=16)
    path = ValueModel(features, fitted(RankSVM(), features)).save(tmp_path / "m")
    with pytest.raises(ModelFileError, match="block"):
        ValueModel.load(path, features=KeypointGrid(block=4))
    # the same block but another detector or threshold: other features too
    with pytest.raises(ModelFileError, match="threshold"):
        ValueModel.load(path, features=KeypointGrid(block=16, threshold=120))
    with pytest.raises(ModelFileError, match="detector"):
        ValueModel.load(path, features=KeypointGrid("orb", block=16))
    assert ValueModel.load(path, features=KeypointGrid(block=16)).features == features
    with pytest.raises(ValueError, match="weights"):
        ValueModel(KeypointGrid(block=4), fitted(RankSVM(), features))


def test_refuses_object_arrays_and_corrupt_files(tmp_path):
    features = KeypointGrid(block=16)
    path = ValueModel(features, fitted(RankSVM(), features)).save(tmp_path / "m")
    np.savez(
        path,
        weights=np.array([object()] * 300, dtype=object),
        intercept=np.array(0.0),
        grid_shape=np.array([15, 20]),
    )
    with pytest.raises(ModelFileError, match="object arrays"):
        ValueModel.load(path)
    path.write_bytes(b"not a zip file")
    with pytest.raises(ModelFileError, match=r"m\.npz"):
        ValueModel.load(path)
    path.with_suffix(".json").write_text("{broken")
    with pytest.raises(ModelFileError, match=r"m\.json"):
        ValueModel.load(path)
    with pytest.raises(ModelFileError, match="no such"):
        ValueModel.load(tmp_path / "missing")


def test_refuses_weights_of_the_wrong_size(tmp_path):
    features = KeypointGrid(block=16)
    path = ValueModel(features, fitted(RankSVM(), features)).save(tmp_path / "m")
    np.savez(path, weights=np.zeros(10), intercept=np.array(0.0), grid_shape=np.array([15, 20]))
    with pytest.raises(ModelFileError, match="weights"):
        ValueModel.load(path)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("field", ["weights", "intercept"])
def test_refuses_non_finite_weights(tmp_path, bad, field):
    features = KeypointGrid(block=16)
    path = ValueModel(features, fitted(RankSVM(), features)).save(tmp_path / "m")
    arrays = {"weights": np.zeros(300), "intercept": np.array(0.0), "grid_shape": np.array([15, 20])}
    arrays[field] = np.where(np.arange(arrays[field].size) == 0, bad, arrays[field].ravel()).reshape(
        arrays[field].shape
    )
    np.savez(path, **arrays)
    with pytest.raises(ModelFileError, match="NaN or infinite"):
        ValueModel.load(path)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"version": 99}, "version"),
        ({"version": True}, "version"),
        ({"version": None}, "version"),
        ({"format": "someone-elses-model"}, "format"),
    ],
)
def test_refuses_other_formats_and_versions(tmp_path, change, field):
    features = KeypointGrid(block=16)
    path = ValueModel(features, fitted(RankSVM(), features)).save(tmp_path / "m")
    meta_path = path.with_suffix(".json")
    meta = json.loads(meta_path.read_text())
    meta_path.write_text(json.dumps({**meta, **change}))
    with pytest.raises(ModelFileError, match=rf"m\.json: .*'{field}'"):
        ValueModel.load(path)
    del meta[field]
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(ModelFileError, match=field):
        ValueModel.load(path)


def test_unfitted_estimator_is_refused():
    with pytest.raises(ValueError, match="fitted"):
        ValueModel(KeypointGrid(), RankSVM())


def test_controller_settings_are_saved_with_the_model(tmp_path):
    from diva.controller import ControllerSettings
    from diva.transition import TransitionModel

    features = KeypointGrid(block=16)
    settings = ControllerSettings("speed", "forward", 0.0, TransitionModel(64, wrap=False, scale=1.1))
    path = ValueModel(features, fitted(RankSVM(), features), settings).save(tmp_path / "m")
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["version"] == 2 and meta["controller"]["actions"] == "speed"
    assert ValueModel.load(path).controller == settings
    meta["controller"]["transition"]["scale"] = 5.0
    path.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(ModelFileError, match=r"m\.json: bad field 'controller'.*scale"):
        ValueModel.load(path)
    meta["controller"] = {"actions": "speed", "colour": "red"}
    path.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(ModelFileError, match="controller"):
        ValueModel.load(path)


def test_a_version_1_file_loads_with_the_paper_pipelines_controller(tmp_path):
    from diva.controller import ControllerSettings

    features = KeypointGrid(block=16)
    path = ValueModel(features, fitted(RankSVM(), features)).save(tmp_path / "m")
    meta = json.loads(path.with_suffix(".json").read_text())
    del meta["controller"]
    meta["version"] = 1
    path.with_suffix(".json").write_text(json.dumps(meta))
    assert ValueModel.load(path).controller == ControllerSettings()
    for bad in (3, True, "2"):
        meta["version"] = bad
        path.with_suffix(".json").write_text(json.dumps(meta))
        with pytest.raises(ModelFileError, match="version"):
            ValueModel.load(path)
