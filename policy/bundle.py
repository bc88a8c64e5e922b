"""Model bundles: a folder with `weights.npz` (plain float32 arrays) and `manifest.json`.

The manifest says everything needed to use the weights safely: architecture
and training preset, window size, thresholds, keypoint order, normalisation
statistics, the training data's fingerprint, CV metrics, creation time, the
parent version and the version id. The version id is a content hash of the
weights and the manifest, so a bundle cannot change without changing its id;
`save_bundle` never writes into an existing bundle and `load_bundle` refuses a
bundle whose content no longer matches its id.

Loading never unpickles: weights are read with `numpy.load(allow_pickle=False)`.

Formats: 1 holds one `HandoverCNN` per classifier (float32 tensors `<classifier>/<tensor>`); 2 adds
`model_kind`: `cnn` (as format 1) or `ensemble` (policy.ensemble: per classifier whose entry says
`model: ensemble`, the CNN, the logistic baseline and gradient-boosted trees, probabilities
averaged), whose extra arrays are
`<classifier>/logistic.<name>` and `<classifier>/hgb.<name>` (float64 / int, kept as saved). Bundles
of format 1 load as kind `cnn`, unchanged (same id). An ensemble bundle may record `context_rule`
(policy.temporal): its logistic and boosting members then read that rule's context vector after
their window inputs, and the runner keeps the frames the rule needs.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError

from policy.ensemble import (
    MODEL_KINDS,
    NumpyEnsemble,
    NumpyForest,
    NumpyLogistic,
    check_model_kind,
    split_member_arrays,
)
from policy.features import FEATURE_RULES, LEGACY_RULE, PUBLISHED_RECIPE, FeatureRecipe
from policy.keypoints import KEYPOINT_FIELDS, KEYPOINT_NAMES
from policy.labels import CLASSIFIERS, WINDOW_STEPS, classes_of
from policy.network_numpy import Architecture, NumpyHandoverCNN
from policy.temporal import context_rule
from policy.vocabulary import STEP_S

if TYPE_CHECKING:  # torch is imported only when a torch model is asked for (fine-tuning)
    from policy.model import HandoverCNN

BUNDLE_FORMAT = 2  # written; READ_FORMATS are read
READ_FORMATS: tuple[int, ...] = (1, 2)
MANIFEST_FILE = "manifest.json"
WEIGHTS_FILE = "weights.npz"
# The published decision rule: the first class whose probability exceeds its threshold.
DEFAULT_THRESHOLDS: dict[str, tuple[float, ...]] = {
    "episode_start": (0.6, 0.4),
    "transfer_start": (0.6, 0.4),
    "transfer_complete": (0.6, 0.4),
    "otp": (0.4, 0.5, 0.1),
}
DEFAULT_VOTE_WINDOW_S = 0.5


class BundleError(ValueError):
    """A bundle cannot be used by this code; the message says what and where."""


class ClassifierEntry(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    classes: list[str]
    thresholds: list[float]
    input_mean: list[float]
    input_std: list[float]
    training_samples: int | None = None
    epochs: int | None = None
    model: str | None = None  # format 2: this classifier's kind, `cnn` or `ensemble` (absent: `cnn`)


class BundleManifest(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    format_version: int
    version_id: str
    parent_version: str | None = None
    created_at: str
    architecture: dict
    preset: dict
    seed: int
    window_steps: int
    step_seconds: float
    vote_window_s: float
    keypoint_order: list[str]
    keypoint_fields: list[str]
    classifiers: dict[str, ClassifierEntry]
    training_data: dict  # fingerprint, sessions, ...
    cv_metrics: dict | None = None
    command: str | None = None
    weights_digest: str
    # The feature rule the weights were trained with (policy.features); absent in bundles made
    # before the rule was recorded, which used `raw-v1`. `recipe`: augmentation and over-sampling.
    feature_rule: str | None = None
    recipe: dict | None = None
    # Format 2: `cnn` or `ensemble` (policy.ensemble); absent in format 1, which holds CNNs only.
    model_kind: str | None = None
    # The recommended proposal floor per timing classifier and the rule that chose it on the bundle's own
    # training sessions (policy.proposal_floor); absent: none (the console's floor is then 0).
    proposal_floor: dict | None = None
    # The temporal-context rule (policy.temporal) the ensemble members read beside the window; absent:
    # none (every bundle made before it was recorded).
    context_rule: str | None = None


class PolicyBundle:
    """A loaded, checked bundle: numpy models for the runtime, torch models for fine-tuning."""

    def __init__(
        self,
        manifest: BundleManifest,
        weights: dict[str, dict[str, np.ndarray]],
        path: Path | None,
        members: dict[str, dict[str, np.ndarray]] | None = None,
    ):
        """`weights[classifier]`: the CNN's tensors; `members[classifier]`: an ensemble's other arrays
        (`logistic.*`, `hgb.*`), empty for a CNN bundle."""
        self.manifest, self.weights, self.path = manifest, weights, path
        self.members = members or {name: {} for name in manifest.classifiers}
        self.numpy_models: dict[str, NumpyHandoverCNN | NumpyEnsemble] = {}
        for name, entry in manifest.classifiers.items():
            try:
                cnn = NumpyHandoverCNN(
                    weights[name],
                    np.array(entry.input_mean),
                    np.array(entry.input_std),
                    manifest.window_steps,
                )
            except (KeyError, ValueError) as exc:
                raise BundleError(
                    f"{path}: weights of classifier {name!r} do not fit HandoverCNN ({exc})"
                ) from exc
            self.numpy_models[name] = cnn
            if (entry.model or self.model_kind) == "ensemble":  # an entry without `model`: the bundle's kind
                _, logistic, forest = split_member_arrays(self.members.get(name, {}))
                try:
                    self.numpy_models[name] = NumpyEnsemble(
                        cnn, NumpyLogistic(**logistic), NumpyForest.from_arrays(forest), self.context_width
                    )
                except (KeyError, TypeError, ValueError) as exc:
                    raise BundleError(
                        f"{path}: ensemble members of classifier {name!r} are incomplete or broken ({exc})"
                    ) from exc

    @property
    def model_kind(self) -> str:
        """`cnn` (format 1 and plain bundles) or `ensemble` (one classifier or more is an ensemble: a
        personalised bundle keeps the generic ensembles of the classifiers it did not adapt)."""
        return self.manifest.model_kind or "cnn"

    @property
    def version(self) -> str:
        return self.manifest.version_id

    @property
    def context_rule(self) -> str | None:
        """The temporal-context rule its ensembles read (policy.temporal), or None."""
        return self.manifest.context_rule

    @property
    def context_width(self) -> int:
        return context_rule(self.context_rule).width if self.context_rule else 0

    @property
    def feature_rule(self) -> str:
        """The rule that turns raw pose windows into this bundle's inputs (policy.features.apply_rule)."""
        return self.manifest.feature_rule or LEGACY_RULE

    @property
    def recipe(self) -> FeatureRecipe:
        """How its training windows were made (the published recipe for bundles that do not say)."""
        recorded = self.manifest.recipe or {}
        return FeatureRecipe(
            self.feature_rule,
            augment=bool(recorded.get("augment", PUBLISHED_RECIPE.augment)),
            otp_oversampling=recorded.get("otp_oversampling", PUBLISHED_RECIPE.otp_oversampling),
            model=self.model_kind,
            context=self.context_rule,
        )

    @property
    def classifiers(self) -> tuple[str, ...]:
        return tuple(self.manifest.classifiers)

    def thresholds(self, classifier: str) -> tuple[float, ...]:
        return tuple(self.manifest.classifiers[classifier].thresholds)

    def torch_model(self, classifier: str) -> HandoverCNN:
        """The classifier's CNN in torch (for an ensemble, its CNN member)."""
        from policy.model import HandoverCNN

        entry = self.manifest.classifiers[classifier]
        return HandoverCNN.from_weights(
            self.weights[classifier],
            np.array(entry.input_mean),
            np.array(entry.input_std),
            self.manifest.window_steps,
        )


def default_bundle_path() -> Path:
    """The small bundle shipped with the package (trained on synthesised sessions; see its manifest)."""
    return Path(__file__).resolve().parent / "bundles" / "default"


def weights_digest(weights: Mapping[str, Mapping[str, np.ndarray]]) -> str:
    digest = hashlib.sha256()
    for classifier in sorted(weights):
        for key in sorted(weights[classifier]):
            array = np.ascontiguousarray(weights[classifier][key])
            digest.update(f"{classifier}/{key}:{array.dtype.str}:{array.shape}".encode())
            digest.update(array.tobytes())
    return digest.hexdigest()


def _version_id(manifest_fields: dict) -> str:
    body = {k: v for k, v in manifest_fields.items() if k != "version_id"}
    return "hc-" + hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()[:16]


def save_bundle(
    out_dir: str | Path,
    classifiers: Mapping[str, tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]],
    preset: dict,
    seed: int,
    training_data: dict,
    *,
    training_samples: Mapping[str, int] | None = None,
    epochs: Mapping[str, int] | None = None,
    thresholds: Mapping[str, tuple[float, ...]] | None = None,
    parent_version: str | None = None,
    cv_metrics: dict | None = None,
    command: str | None = None,
    recipe: FeatureRecipe = PUBLISHED_RECIPE,
    members: Mapping[str, Mapping[str, np.ndarray]] | None = None,
    proposal_floor: dict | None = None,
) -> PolicyBundle:
    """Write a new bundle; `classifiers[name] = (weights, input_mean, input_std)`, trained on windows made
    by `recipe` (its feature rule is what the runtime will apply). `members[name]`: an ensemble's other
    arrays (policy.ensemble.member_arrays); with them the bundle is of kind `ensemble`, else `cnn`
    (the recorded recipe says which). Refuses an existing bundle."""
    out = Path(out_dir)
    if out.exists() and any(out.iterdir()):
        raise BundleError(
            f"{out}: already exists and is not empty; bundle versions are immutable, choose a new folder"
        )
    thresholds = {**DEFAULT_THRESHOLDS, **(thresholds or {})}
    weights = {
        name: {k: np.asarray(v, np.float32) for k, v in w.items()} for name, (w, _, _) in classifiers.items()
    }
    extra = {name: {k: np.asarray(v) for k, v in (members or {}).get(name, {}).items()} for name in weights}
    unknown = sorted(set(members or {}) - set(weights))
    if unknown:
        raise BundleError(f"ensemble members given for {unknown}, which are not among the classifiers")
    kinds = {name: "ensemble" if extra[name] else "cnn" for name in weights}
    kind = "ensemble" if "ensemble" in kinds.values() else "cnn"
    recipe = replace(recipe, model=kind, context=recipe.context if kind == "ensemble" else None)
    fields = {
        "format_version": BUNDLE_FORMAT,
        "version_id": "",
        "parent_version": parent_version,
        "created_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "architecture": Architecture().as_dict(),
        "preset": preset,
        "seed": seed,
        "window_steps": WINDOW_STEPS,
        "step_seconds": STEP_S,
        "vote_window_s": DEFAULT_VOTE_WINDOW_S,
        "keypoint_order": list(KEYPOINT_NAMES),
        "keypoint_fields": list(KEYPOINT_FIELDS),
        "classifiers": {
            name: {
                "classes": list(classes_of(name)),
                "thresholds": list(thresholds[name]),
                "input_mean": [float(v) for v in mean],
                "input_std": [float(v) for v in std],
                "training_samples": (training_samples or {}).get(name),
                "epochs": (epochs or {}).get(name),
                "model": kinds[name],
            }
            for name, (_, mean, std) in classifiers.items()
        },
        "training_data": training_data,
        "cv_metrics": cv_metrics,
        "command": command,
        "weights_digest": weights_digest(_all_arrays(weights, extra)),
        "feature_rule": recipe.rule,
        "recipe": recipe.as_dict(),
        "model_kind": kind,
        "context_rule": recipe.context,
        "proposal_floor": proposal_floor,
    }
    fields["version_id"] = _version_id(fields)
    manifest = BundleManifest.model_validate(fields)
    bundle = PolicyBundle(manifest, weights, out, extra)  # checks the weights fit before anything is written
    _check_compatible(manifest, out)
    out.mkdir(parents=True, exist_ok=True)
    flat = {
        f"{name}/{key}": array for name, w in _all_arrays(weights, extra).items() for key, array in w.items()
    }
    with open(out / WEIGHTS_FILE, "wb") as f:
        np.savez(f, **flat)
    (out / MANIFEST_FILE).write_text(json.dumps(manifest.model_dump(), indent=1) + "\n")
    return bundle


def _all_arrays(weights: Mapping[str, Mapping], members: Mapping[str, Mapping]) -> dict[str, dict]:
    return {name: {**w, **members.get(name, {})} for name, w in weights.items()}


def _check_compatible(manifest: BundleManifest, where: Path) -> None:
    problems = []
    rule = manifest.feature_rule or LEGACY_RULE
    if rule not in FEATURE_RULES:
        problems.append(
            f"feature rule {rule!r} is unknown to this code (knows {', '.join(FEATURE_RULES)}); "
            "its inputs cannot be computed"
        )
    if manifest.format_version not in READ_FORMATS:
        problems.append(
            f"bundle format {manifest.format_version}, this code reads formats "
            + ", ".join(str(f) for f in READ_FORMATS)
        )
    if manifest.model_kind is not None:
        try:
            check_model_kind(manifest.model_kind)
        except ValueError as exc:
            problems.append(str(exc))
    if manifest.context_rule is not None:
        try:
            context_rule(manifest.context_rule)
        except ValueError as exc:
            problems.append(f"{exc}; its context cannot be computed")
    if manifest.architecture != Architecture().as_dict():
        problems.append(
            f"architecture {manifest.architecture} differs from this code's {Architecture().as_dict()}"
        )
    if manifest.window_steps != WINDOW_STEPS:
        problems.append(f"window of {manifest.window_steps} steps, this code uses {WINDOW_STEPS}")
    if manifest.keypoint_order != list(KEYPOINT_NAMES) or manifest.keypoint_fields != list(KEYPOINT_FIELDS):
        problems.append(
            "keypoint order differs from policy/keypoints.py (features would be read in the wrong places)"
        )
    for name, entry in manifest.classifiers.items():
        if name not in CLASSIFIERS:
            problems.append(f"unknown classifier {name!r}")
            continue
        if entry.classes != list(classes_of(name)):
            problems.append(
                f"classifier {name!r} has classes {entry.classes}, expected {list(classes_of(name))}"
            )
        if entry.model is not None and entry.model not in MODEL_KINDS:
            problems.append(f"classifier {name!r} is of unknown model kind {entry.model!r}")
        if len(entry.thresholds) != len(entry.classes):
            problems.append(
                f"classifier {name!r} has {len(entry.thresholds)} thresholds for {len(entry.classes)} classes"
            )
        if len(entry.input_mean) != len(entry.input_std) or len(entry.input_mean) != Architecture().features:
            problems.append(f"classifier {name!r} normalisation stats have the wrong length")
    if problems:
        raise BundleError(f"{where}: incompatible bundle: " + "; ".join(problems))


def load_bundle(path: str | Path) -> PolicyBundle:
    """Load and check a bundle folder; raises BundleError naming the folder and the mismatch."""
    where = Path(path)
    manifest_path, weights_path = where / MANIFEST_FILE, where / WEIGHTS_FILE
    if not manifest_path.is_file() or not weights_path.is_file():
        raise BundleError(f"{where}: not a model bundle (needs {MANIFEST_FILE} and {WEIGHTS_FILE})")
    try:
        raw = json.loads(manifest_path.read_text())
        manifest = BundleManifest.model_validate(raw)
    except (json.JSONDecodeError, ValidationError) as exc:
        raise BundleError(f"{manifest_path}: unreadable manifest: {exc}") from exc
    _check_compatible(manifest, where)
    try:
        with np.load(weights_path, allow_pickle=False) as npz:
            flat = {key: npz[key] for key in npz.files}
    except (OSError, ValueError) as exc:
        raise BundleError(f"{weights_path}: unreadable weights ({exc})") from exc
    arrays: dict[str, dict[str, np.ndarray]] = {}
    for key, array in flat.items():
        classifier, _, name = key.partition("/")
        arrays.setdefault(classifier, {})[name] = array
    if set(arrays) != set(manifest.classifiers):
        raise BundleError(
            f"{where}: weights hold classifiers {sorted(arrays)}, manifest lists {sorted(manifest.classifiers)}"
        )
    if weights_digest(arrays) != manifest.weights_digest:
        raise BundleError(
            f"{where}: weights do not match the manifest's digest (bundle modified after creation?)"
        )
    if _version_id(raw) != manifest.version_id:  # as written: bundles without `feature_rule` keep their id
        raise BundleError(
            f"{where}: manifest content does not match version id {manifest.version_id} (edited by hand?)"
        )
    weights, members = {}, {}
    for classifier, named in arrays.items():
        cnn, _, _ = split_member_arrays(named)
        weights[classifier] = cnn
        members[classifier] = {k: v for k, v in named.items() if k not in cnn}
    return PolicyBundle(manifest, weights, where, members)
