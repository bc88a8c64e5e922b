"""Training data for the policy: FACT sessions reduced to what the classifiers need.

A one-hour session holds ~40 MB of float64 columns; the policy keeps only its
pose (float32), episode numbers and the samples of each classifier, so 20
sessions fit comfortably in memory. The fingerprint identifies the exact data
a model or a CV report came from.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from policy.fact_session import FactSession
from policy.features import PUBLISHED_RECIPE, FeatureRecipe, apply_rule, augment_windows, check_oversampling
from policy.labels import (
    CLASSIFIERS,
    PUBLISHED_LABELS,
    SampleSet,
    balance,
    check_labels,
    oversample_otp,
    session_samples,
    windows,
)


def _natural_key(path: Path) -> list:
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", path.name)]


def resolve_data_paths(items: Iterable[str | Path]) -> list[Path]:
    """FACT CSV files in the order given; a directory contributes its *.csv in natural order (p2 before p10)."""
    paths: list[Path] = []
    for item in items:
        path = Path(item)
        if path.is_dir():
            found = sorted(path.glob("*.csv"), key=_natural_key)
            if not found:
                raise ValueError(f"{path}: directory has no .csv files")
            paths.extend(found)
        elif path.is_file():
            paths.append(path)
        else:
            raise ValueError(f"{path}: no such file or directory")
    return paths


def session_fingerprint(session: FactSession) -> str:
    digest = hashlib.blake2b(digest_size=16)
    digest.update(f"{session.name}:{len(session)}".encode())
    for array in (session.episode, session.categories, np.ascontiguousarray(session.pose)):
        digest.update(np.ascontiguousarray(array).tobytes())
    return digest.hexdigest()


def combined_fingerprint(parts: Sequence[str]) -> str:
    return hashlib.blake2b("\n".join(parts).encode(), digest_size=16).hexdigest()


@dataclass
class PolicyData:
    names: list[str]
    poses: list[np.ndarray]  # float32 (rows, 100) per session
    session_episodes: list[np.ndarray]  # sorted unique episode numbers per session
    samples: dict[str, SampleSet]  # per classifier, timing negatives not yet down-sampled
    session_fingerprints: list[str]
    labels: str = PUBLISHED_LABELS  # the label rule of `samples` (policy.labels.LABEL_RULES)

    def __post_init__(self) -> None:
        check_labels(self.labels)

    @property
    def fingerprint(self) -> str:
        return combined_fingerprint(self.session_fingerprints)

    @classmethod
    def from_sessions(cls, sessions: Iterable[FactSession], labels: str = PUBLISHED_LABELS) -> PolicyData:
        data = cls([], [], [], {c: SampleSet.concat([]) for c in CLASSIFIERS}, [], labels)
        for session in sessions:
            data.add(session)
        return data

    @classmethod
    def load(
        cls, paths: Sequence[str | Path], progress: bool = True, labels: str = PUBLISHED_LABELS
    ) -> PolicyData:
        from policy.fact_csv import read_fact_csv

        files = resolve_data_paths(paths)
        data = cls.from_sessions([], labels)
        for path in tqdm(files, desc="reading FACT files", unit="file", disable=not progress):
            data.add(read_fact_csv(path))
        return data

    def add(self, session: FactSession) -> None:
        index = len(self.names)
        self.names.append(session.name)
        self.poses.append(np.ascontiguousarray(session.pose, np.float32))
        self.session_episodes.append(np.unique(session.episode))
        self.session_fingerprints.append(session_fingerprint(session))
        for classifier in CLASSIFIERS:
            new = session_samples(session, index, classifier, self.labels)
            self.samples[classifier] = SampleSet.concat([self.samples[classifier], new])

    def arrays(
        self,
        classifier: str,
        samples: SampleSet,
        rng: np.random.Generator,
        training: bool,
        oversample: bool | str | None = None,
        recipe: FeatureRecipe = PUBLISHED_RECIPE,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Windows and labels ready for a classifier, by `recipe`: timing sets balanced; when training,
        windows augmented (if the recipe says so) and OTP over-sampled (`oversample` overrides the
        recipe's mode); the feature rule applied to every window."""
        if classifier != "otp":
            samples = balance(samples, rng)
        w, labels = windows(self.poses, samples), samples.label.astype(np.int64)
        if training and recipe.augment:
            w = augment_windows(w, rng)
        w = apply_rule(w, recipe.rule)
        mode = recipe.otp_oversampling if oversample is None else check_oversampling(oversample)
        if classifier == "otp" and training and mode != "none":
            w, labels = oversample_otp(w, labels, rng, mirror=mode == "published")
        return w, labels
