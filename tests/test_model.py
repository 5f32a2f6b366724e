"""diva.method.model: ValueModel values and safe persistence (diva.method.model_file)."""

from __future__ import annotations

import io
import json
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from diva.method.features import KeypointGrid
from diva.method.model import ModelFileError, ValueModel
from diva.method.model_file import checksum
from diva.method.ranking import RankSVM, RegressionValue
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


@pytest.mark.parametrize("estimator", [RankSVM(), RegressionValue(alpha=10.0)], ids=["ranksvm", "regression"])
def test_the_value_is_the_estimators_weights_dotted_with_the_grid_plus_its_intercept(estimator):
    features = KeypointGrid(block=16)
    model = ValueModel(features, fitted(estimator, features))
    frame = textured_blob(100)
    grid = features(frame)
    assert grid.sum() > 0
    # V = <w, phi(s)> + b, written out from the fitted estimator's own attributes
    expected = float(estimator.coef_ @ grid.ravel()) + float(getattr(estimator, "intercept_", 0.0))
    assert model.values(frame).shape == (1,)
    assert model.values(frame)[0] == pytest.approx(expected, rel=1e-9, abs=1e-12)
    assert model.value_of_grid(grid) == pytest.approx(expected, rel=1e-9, abs=1e-12)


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


def test_unfitted_estimator_is_refused():
    with pytest.raises(ValueError, match="fitted"):
        ValueModel(KeypointGrid(), RankSVM())


def saved(tmp_path, estimator=None, block: int = 16, **kwargs) -> Path:
    features = KeypointGrid(block=block)
    return ValueModel(features, fitted(estimator or RankSVM(), features), **kwargs).save(tmp_path / "m")


def members(path: Path) -> tuple[dict, dict]:
    """The metadata and the arrays of a single-file model, read here without the loader."""
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in ("weights", "intercept", "grid_shape")}
        return json.loads(str(data["metadata"])), arrays


def rewrite(path: Path, meta: dict | None = None, sign: bool = True, **arrays) -> None:
    """Rewrite a single-file model with changed metadata or arrays, its checksum recomputed
    (``sign=False``: the old one kept), so that validation reaches the changed field."""
    old_meta, old_arrays = members(path)
    with np.load(path, allow_pickle=False) as data:
        old_sum = str(data["sha256"])
    meta = old_meta if meta is None else meta
    arrays = {**old_arrays, **arrays}
    text = json.dumps(meta)
    digest = checksum(arrays, text) if sign else old_sum
    np.savez(path, **arrays, metadata=np.array(text), sha256=np.array(digest))


def test_one_file_holds_weights_metadata_and_checksum(tmp_path):
    path = saved(tmp_path)
    meta, _ = members(path)
    assert meta["version"] == 3 and meta["features"]["block"] == 16
    assert json.loads(path.with_suffix(".json").read_text()) == meta  # the readable copy
    path.with_suffix(".json").unlink()  # the loader never needs the copy
    assert ValueModel.load(path).features == KeypointGrid(block=16)
    path.with_suffix(".json").write_text("{stale: a killed save's leftover")
    assert ValueModel.load(path).features == KeypointGrid(block=16)


def test_a_name_with_a_dot_is_kept_whole(tmp_path):
    features = KeypointGrid(block=16)
    model = ValueModel(features, fitted(RankSVM(), features))
    one, two = model.save(tmp_path / "run.1"), model.save(tmp_path / "run.2")
    assert (one.name, two.name) == ("run.1.npz", "run.2.npz")
    assert ValueModel.load(tmp_path / "run.1").features == features
    assert model.save(tmp_path / "m.npz").name == "m.npz"


def test_refuses_object_arrays_and_corrupt_files(tmp_path):
    path = saved(tmp_path)
    np.savez(
        path,
        weights=np.array([object()] * 300, dtype=object),
        intercept=np.array(0.0),
        grid_shape=np.array([15, 20]),
    )
    with pytest.raises(ModelFileError, match="weights"):
        ValueModel.load(path)
    path.write_bytes(b"not a zip file")
    with pytest.raises(ModelFileError, match=r"m\.npz"):
        ValueModel.load(path)
    with pytest.raises(ModelFileError, match="no such"):
        ValueModel.load(tmp_path / "missing")


def test_a_changed_byte_is_refused(tmp_path):
    path = saved(tmp_path)
    meta, arrays = members(path)
    weights = arrays["weights"].copy()
    weights[7] += 1e-9
    rewrite(path, sign=False, weights=weights)  # the old checksum
    with pytest.raises(ModelFileError, match="sha256"):
        ValueModel.load(path)
    path = saved(tmp_path)
    rewrite(path, meta={**meta, "notes": {"x": 1}}, sign=False)
    with pytest.raises(ModelFileError, match="sha256"):
        ValueModel.load(path)


@pytest.mark.parametrize("cut", [0, 10, 100, 1000, -200, -22, -1])
def test_truncated_files_are_refused(tmp_path, cut):
    path = saved(tmp_path)
    path.write_bytes(path.read_bytes()[:cut])
    with pytest.raises(ModelFileError, match=r"m\.npz"):
        ValueModel.load(path)


def test_from_bytes_is_load_without_a_file(tmp_path):
    """A model read from its bytes (as the priming sweep sends it to Ray workers) is the
    model read from its file; the same validation refuses damaged bytes, naming ``name``."""
    from diva.method.settings import ControllerSettings
    from diva.method.transition import TransitionModel

    controller = ControllerSettings("speed", "forward", 0.0, TransitionModel(64, wrap=False, scale=1.1))
    path = saved(tmp_path, controller=controller)
    reference = ValueModel.load(path)
    model = ValueModel.from_bytes(path.read_bytes(), "diva_speed.npz")
    np.testing.assert_array_equal(model.weights, reference.weights)
    assert model.features == reference.features and model.controller == reference.controller
    assert model.estimator.get_params() == reference.estimator.get_params()
    with pytest.raises(ModelFileError, match="block"):
        ValueModel.from_bytes(path.read_bytes(), features=KeypointGrid(block=4))
    good = path.read_bytes()
    for cut in (0, 100, -22):
        with pytest.raises(ModelFileError, match=r"^diva_speed\.npz: "):
            ValueModel.from_bytes(good[:cut], "diva_speed.npz")
    weights = reference.weights.copy()
    weights[7] += 1e-9
    rewrite(path, sign=False, weights=weights)  # a valid file but for its old checksum
    with pytest.raises(ModelFileError, match=r"^model\.npz: field 'sha256'"):
        ValueModel.from_bytes(path.read_bytes())
    with pytest.raises(TypeError, match="bytes"):
        ValueModel.from_bytes(str(path))  # a path is for load()


def test_from_bytes_refuses_the_pair_format(tmp_path):
    """Versions 1-2 keep their metadata in a second file, which bytes cannot bring."""
    path = saved(tmp_path)
    meta, arrays = members(path)
    np.savez(path, **arrays)
    with pytest.raises(ModelFileError, match=r"m\.npz: field 'metadata' is missing.*version 3"):
        ValueModel.from_bytes(path.read_bytes(), "m.npz")


def test_random_byte_flips_never_crash_and_never_load_changed(tmp_path):
    """Each of 200 seeded bit flips gives a ModelFileError naming the file, or (a byte the
    zip and npy formats ignore) the very same model."""
    path = saved(tmp_path)
    good = path.read_bytes()
    reference = ValueModel.load(path)
    rng = np.random.default_rng(0)
    refused = 0
    for position in rng.integers(0, len(good), 200):
        flipped = bytearray(good)
        flipped[position] ^= 1 << int(rng.integers(8))
        path.write_bytes(bytes(flipped))
        try:
            model = ValueModel.load(path)
        except ModelFileError as exc:
            assert "m.npz" in str(exc)
            refused += 1
            continue
        np.testing.assert_array_equal(model.weights, reference.weights)
        assert model.features == reference.features and model.controller == reference.controller
    assert refused > 150


def test_a_header_declaring_a_huge_array_is_refused_before_allocating(tmp_path):
    path = saved(tmp_path)
    meta, arrays = members(path)
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, arrays["weights"])
    header_end = buffer.getvalue().index(b"\n") + 1
    huge = buffer.getvalue()[:header_end].replace(b"(300,)", b"(1000000000000,)")
    text = json.dumps(meta)
    with zipfile.ZipFile(path, "w") as archive:  # a valid zip whose weights.npy lies about its size
        archive.writestr("weights.npy", huge + buffer.getvalue()[header_end:])
        for name in ("intercept", "grid_shape"):
            member = io.BytesIO()
            np.lib.format.write_array(member, arrays[name])
            archive.writestr(f"{name}.npy", member.getvalue())
        for name, value in (("metadata", text), ("sha256", checksum(arrays, text))):
            member = io.BytesIO()
            np.lib.format.write_array(member, np.array(value))
            archive.writestr(f"{name}.npy", member.getvalue())
    with pytest.raises(ModelFileError, match="'weights' must be a 1-d array"):
        ValueModel.load(path)


@pytest.mark.parametrize(
    ("bad", "field"),
    [
        ({"weights": np.zeros(10)}, "weights"),
        ({"weights": np.zeros(300, dtype=complex)}, "weights"),
        ({"weights": np.array(["1.0"] * 300)}, "weights"),
        ({"intercept": np.zeros(2)}, "intercept"),
        ({"grid_shape": np.array([15.7, 20.2])}, "grid_shape"),
        ({"grid_shape": np.array([16, 20])}, "weights"),
    ],
)
def test_refuses_weights_of_the_wrong_size_or_kind(tmp_path, bad, field):
    path = saved(tmp_path)
    rewrite(path, **bad)
    with pytest.raises(ModelFileError, match=field):
        ValueModel.load(path)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("field", ["weights", "intercept"])
def test_refuses_non_finite_weights(tmp_path, bad, field):
    path = saved(tmp_path, RegressionValue(alpha=10.0))
    _, arrays = members(path)
    value = arrays[field].astype(np.float64).copy()
    value.flat[0] = bad
    rewrite(path, **{field: value})
    expected = "field 'weights' holds NaN or infinite" if field == "weights" else "field 'intercept' is "
    with pytest.raises(ModelFileError, match=expected):  # the field named is the one that is bad
        ValueModel.load(path)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"version": 99}, "version"),
        ({"version": True}, "version"),
        ({"version": None}, "version"),
        ({"version": 2}, "version"),  # a single file is version 3
        ({"format": "someone-elses-model"}, "format"),
    ],
)
def test_refuses_other_formats_and_versions(tmp_path, change, field):
    path = saved(tmp_path)
    meta, _ = members(path)
    rewrite(path, meta={**meta, **change})
    with pytest.raises(ModelFileError, match=rf"m\.npz: .*'{field}'"):
        ValueModel.load(path)
    del meta[field]
    rewrite(path, meta=meta)
    with pytest.raises(ModelFileError, match=field):
        ValueModel.load(path)


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda m: m["estimator"]["params"].update(C="abc"), "estimator.params"),
        (lambda m: m["estimator"]["params"].update(C=-5), "estimator.params"),
        (lambda m: m["estimator"]["params"].update(C=True), "estimator.params"),
        (lambda m: m["estimator"]["params"].update(loss="bogus"), "estimator.params"),
        (lambda m: m["estimator"]["params"].update(colour="red"), "estimator.params.colour"),
        (lambda m: m["estimator"].update({"class": "Pickle"}), "estimator.class"),
        (lambda m: m["features"].update(kind="SURF"), "features.kind"),
        (lambda m: m["features"].update(grid_shape=[16, 20]), "features.grid_shape"),
        (lambda m: m["features"].update(block=3), "features"),
        (lambda m: m["features"].update(threshold="20"), "features"),
        (lambda m: m["features"].pop("detector"), "features.detector"),
        (lambda m: m.update(n_weights=12), "n_weights"),
        (lambda m: m.update(features=[1, 2]), "features"),
        (lambda m: m.update(controller="speed"), "controller"),
        (lambda m: m["controller"].update(margin=10**400), "controller"),
        (lambda m: m["controller"].update(margin=True), "controller"),
        (lambda m: m["controller"].update(scales=[True]), "controller"),
        (lambda m: m["controller"]["transition"].update(scale=10**400), "controller"),
        (lambda m: m["estimator"].update({"class": ["RankSVM"]}), "estimator.class"),
        (lambda m: m["estimator"].update(params=[1]), "estimator.params"),
        (lambda m: m.update(version=3.0), "version"),
        (lambda m: m.update(n_weights=300.0), "n_weights"),
        (lambda m: m.pop("controller"), "controller"),
    ],
)
def test_every_field_is_validated(tmp_path, edit, field):
    path = saved(tmp_path)
    meta, _ = members(path)
    edit(meta)
    rewrite(path, meta=meta)
    with pytest.raises(ModelFileError, match=re.escape(field)):
        ValueModel.load(path)


def test_a_rank_svm_with_an_intercept_is_refused(tmp_path):
    path = saved(tmp_path)
    rewrite(path, intercept=np.array(0.5))
    with pytest.raises(ModelFileError, match="intercept"):
        ValueModel.load(path)


@settings(max_examples=150, deadline=None, derandomize=True)
@given(
    key=st.sampled_from(["features", "estimator", "controller", "version", "n_weights", "format"]),
    value=st.recursive(
        st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
        lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
        max_leaves=6,
    ),
)
def test_any_metadata_value_gives_a_model_or_a_model_file_error(tmp_path_factory, key, value):
    """Property: whatever value a top-level field holds, loading gives a ModelFileError or
    a model equal in weights to the original; never another exception."""
    path = saved(tmp_path_factory.mktemp("m"))
    meta, _ = members(path)
    reference = ValueModel.load(path)
    rewrite(path, meta={**meta, key: value})
    try:
        model = ValueModel.load(path)
    except ModelFileError:
        return
    # it loaded: what the file says, the model holds; fields not changed, as they were
    np.testing.assert_array_equal(model.weights, reference.weights)
    assert model.intercept == reference.intercept
    assert model.features.params() == (
        reference.features.params() if key != "features" else model.features.params()
    )
    if key == "controller":
        from diva.method.settings import ControllerSettings

        assert model.controller == ControllerSettings.from_params(value)
    else:
        assert model.controller == reference.controller
    if key != "estimator":
        assert model.estimator.get_params() == reference.estimator.get_params()


def test_pairs_of_versions_1_and_2_still_load_and_are_validated(tmp_path):
    from diva.method.settings import ControllerSettings

    path = saved(tmp_path)
    meta, arrays = members(path)
    np.savez(path, **arrays)  # the pair format: arrays in the .npz, metadata in the .json
    for version in (1, 2):
        legacy = {**meta, "version": version}
        if version == 1:
            del legacy["controller"]
        path.with_suffix(".json").write_text(json.dumps(legacy))
        model = ValueModel.load(path)
        assert model.features == KeypointGrid(block=16) and model.controller == ControllerSettings()
    for bad in (3, True, "2"):
        path.with_suffix(".json").write_text(json.dumps({**meta, "version": bad}))
        with pytest.raises(ModelFileError, match="version"):
            ValueModel.load(path)
    path.with_suffix(".json").write_text(json.dumps({**meta, "version": 2, "n_weights": 5}))
    with pytest.raises(ModelFileError, match=r"m\.json: field 'n_weights'"):
        ValueModel.load(path)
    path.with_suffix(".json").write_text("{broken")
    with pytest.raises(ModelFileError, match=r"m\.json"):
        ValueModel.load(path)
    path.with_suffix(".json").unlink()
    with pytest.raises(ModelFileError, match=r"m\.json: no such"):
        ValueModel.load(path)


def test_controller_settings_are_saved_with_the_model(tmp_path):
    from diva.method.settings import ControllerSettings
    from diva.method.transition import TransitionModel

    controller = ControllerSettings("speed", "forward", 0.0, TransitionModel(64, wrap=False, scale=1.1))
    path = saved(tmp_path, controller=controller)
    meta, _ = members(path)
    assert meta["controller"]["actions"] == "speed"
    assert ValueModel.load(path).controller == controller
    meta["controller"]["transition"]["scale"] = 5.0
    rewrite(path, meta=meta)
    with pytest.raises(ModelFileError, match=r"m\.npz: bad field 'controller'.*scale"):
        ValueModel.load(path)
    meta["controller"] = {"actions": "speed", "colour": "red"}
    rewrite(path, meta=meta)
    with pytest.raises(ModelFileError, match="controller"):
        ValueModel.load(path)


def test_deeply_nested_json_is_refused_not_a_crash(tmp_path):
    path = saved(tmp_path)
    meta, arrays = members(path)
    deep = "[" * 100_000 + "]" * 100_000
    text = json.dumps(meta)[:-1] + ', "notes": ' + deep + "}"
    np.savez(path, **arrays, metadata=np.array(text), sha256=np.array(checksum(arrays, text)))
    with pytest.raises(ModelFileError, match=r"m\.npz: not valid JSON"):
        ValueModel.load(path)


def test_a_huge_integer_in_the_metadata_is_a_model_file_error(tmp_path):
    path = saved(tmp_path)
    meta, arrays = members(path)
    text = json.dumps(meta)[:-1] + ', "big": ' + "9" * 5000 + "}"
    np.savez(path, **arrays, metadata=np.array(text), sha256=np.array(checksum(arrays, text)))
    with pytest.raises(ModelFileError, match="not valid JSON"):
        ValueModel.load(path)


def test_a_model_written_before_the_rooms_loads_and_decides_as_it_did():
    """tests/data/model_before_rooms.npz was written by diva 0.1.0 (a6dac47), before diva/
    moved into rooms; the values and decisions below were computed by that release."""
    from diva.method.controller import DivaController

    model = ValueModel.load(Path(__file__).parent / "data" / "model_before_rooms.npz")
    assert model.controller.actions == "paper" and model.features.threshold == 40
    rng = np.random.default_rng(7)
    frames = rng.integers(0, 256, size=(6, 240, 320), dtype=np.uint8)
    frames[:, :, :160] //= 4
    then = [0.00327403936807227, -0.012159813683618174, 0.004809807494651349, 0.009271236504808687]
    then += [-0.0002929956883046686, 0.008682585012446628]
    np.testing.assert_allclose(model.values(frames), then, rtol=1e-12, atol=0)
    controller = DivaController(model)
    assert [int(controller.act(f)) for f in frames] == [1] * 6
    np.testing.assert_allclose(
        controller.last_values, [0.01793210194236727, 0.13289383948643796, -0.004722957674511789], rtol=1e-12
    )


def test_weights_of_the_wrong_length_and_a_wrong_grid_are_named_apart(tmp_path):
    """An audit's model cut to 100 weights said "(100,) for grid (60, 80), but the feature
    settings give (60, 80)": the count a grid needs is what the message must give."""
    path = saved(tmp_path, block=16)  # a 15 x 20 grid: 300 weights
    rewrite(path, weights=np.zeros(100))
    with pytest.raises(
        ModelFileError, match=r"field 'weights' has shape \(100,\); a grid of 15 x 20 needs \(300,\)"
    ):
        ValueModel.load(path)
    path = saved(tmp_path / "g", block=16)
    rewrite(path, grid_shape=np.array([60, 80]))
    with pytest.raises(
        ModelFileError, match=r"field 'grid_shape' is \(60, 80\), but the feature settings give \(15, 20\)"
    ):
        ValueModel.load(path)


def test_a_missing_model_names_the_folder_a_relative_path_was_looked_for_in(tmp_path, monkeypatch):
    """roslaunch runs its nodes in ROS_HOME, not where it was started: a relative model path
    that is not there says where it was looked for."""
    from diva.method.model_file import read_model_file

    monkeypatch.chdir(tmp_path)
    with pytest.raises(ModelFileError) as relative:
        read_model_file(Path("models/diva.npz"))
    assert str(relative.value) == (
        f"models/diva.npz: no such model file in {tmp_path} (a relative path is from the working folder)"
    )
    with pytest.raises(ModelFileError) as absolute:
        read_model_file(tmp_path / "diva.npz")
    assert str(absolute.value) == f"{tmp_path / 'diva.npz'}: no such model file"
