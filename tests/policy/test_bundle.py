"""Model bundles: save/load round trip, immutability, clear errors on mismatch, the shipped default."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from policy.bundle import BundleError, default_bundle_path, load_bundle, save_bundle
from policy.labels import CLASSIFIERS, classes_of
from policy.model import HandoverCNN


def _classifiers(seed: int = 0):
    torch.manual_seed(seed)
    out = {}
    for name in CLASSIFIERS:
        model = HandoverCNN(len(classes_of(name)))
        out[name] = (model.weights(), np.full(100, 0.1), np.full(100, 2.0))
    return out


def _save(path, **kw):
    kw.setdefault("training_data", {"fingerprint": "abc", "sessions": ["p1"]})
    return save_bundle(path, _classifiers(), preset={"name": "fast"}, seed=0, **kw)


def test_round_trip_keeps_weights_manifest_and_predictions(tmp_path):
    saved = _save(
        tmp_path / "b",
        parent_version="hc-parent",
        cv_metrics={"otp": 0.7},
        command="handover-console train x",
    )
    loaded = load_bundle(tmp_path / "b")
    assert loaded.version == saved.version and loaded.version.startswith("hc-")
    m = loaded.manifest
    assert m.parent_version == "hc-parent" and m.cv_metrics == {"otp": 0.7}
    assert m.window_steps == 5 and m.keypoint_order[0] == "nose" and m.created_at
    assert m.classifiers["otp"].thresholds == [0.4, 0.5, 0.1]
    assert m.classifiers["episode_start"].thresholds == [0.6, 0.4]
    assert m.classifiers["otp"].input_std == [2.0] * 100
    x = np.random.default_rng(0).normal(size=(3, 5, 100)).astype(np.float32)
    for name in CLASSIFIERS:
        assert np.allclose(
            loaded.numpy_models[name].probabilities(x), saved.numpy_models[name].probabilities(x)
        )
        with torch.no_grad():
            via_torch = torch.softmax(loaded.torch_model(name)(torch.from_numpy(x)), -1).numpy()
        assert np.allclose(via_torch, loaded.numpy_models[name].probabilities(x), atol=1e-5)


def test_weights_are_plain_arrays_loadable_without_pickle(tmp_path):
    _save(tmp_path / "b")
    with np.load(tmp_path / "b" / "weights.npz", allow_pickle=False) as npz:
        assert "otp/out.weight" in npz.files and npz["otp/out.weight"].shape == (3, 8)


def test_a_bundle_is_never_overwritten(tmp_path):
    _save(tmp_path / "b")
    with pytest.raises(BundleError, match="immutable"):
        _save(tmp_path / "b")


def _edit_manifest(path, change):
    manifest_path = path / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    change(manifest)
    manifest_path.write_text(json.dumps(manifest))


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda m: m.update(window_steps=7), "window of 7 steps"),
        (lambda m: m["keypoint_order"].reverse(), "keypoint order differs"),
        (lambda m: m["architecture"].update(conv_filters=[8, 8]), "architecture"),
        (lambda m: m.update(format_version=9), "bundle format 9"),
        (lambda m: m["classifiers"]["otp"].update(classes=["A", "B", "C"]), "classes"),
        (lambda m: m["classifiers"]["otp"].update(thresholds=[0.5]), "1 thresholds for 3 classes"),
        (lambda m: m.update(seed=5), "does not match version id"),
        (lambda m: m.update(surprise=1), "unreadable manifest"),
    ],
)
def test_mismatches_fail_with_a_clear_message(tmp_path, change, message):
    _save(tmp_path / "b")
    _edit_manifest(tmp_path / "b", change)
    with pytest.raises(BundleError, match=message) as info:
        load_bundle(tmp_path / "b")
    assert str(tmp_path / "b") in str(info.value)


def test_changed_weights_are_detected(tmp_path):
    _save(tmp_path / "b")
    npz_path = tmp_path / "b" / "weights.npz"
    with np.load(npz_path) as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays["otp/out.bias"] = arrays["otp/out.bias"] + 1
    np.savez(npz_path, **arrays)
    with pytest.raises(BundleError, match="digest"):
        load_bundle(tmp_path / "b")


def test_not_a_bundle(tmp_path):
    with pytest.raises(BundleError, match="not a model bundle"):
        load_bundle(tmp_path)


def test_the_shipped_default_bundle_loads_and_records_how_it_was_made(tmp_path):
    bundle = load_bundle(default_bundle_path())
    assert set(bundle.classifiers) == set(CLASSIFIERS)
    assert bundle.manifest.command and "handover-console train" in bundle.manifest.command
    assert bundle.manifest.training_data["fingerprint"]
    assert bundle.manifest.cv_metrics is not None
    # a copy elsewhere is the same version
    shutil.copytree(default_bundle_path(), tmp_path / "copy")
    assert load_bundle(tmp_path / "copy").version == bundle.version
