"""A bundle's recommended proposal floor: the least "go" confidence worth an operator's attention.

The rule (`FLOOR_RULE`), computed on the bundle's own training sessions, never on simulated studies: each
session is streamed row by row through a `PolicyRunner` with the decision point the robot state implies
(`policy.shadow.decision_points_of`), as the console does. At a floor f a proposal goes out where the
runner says "go" with the point's timing "go" probability >= f; a *go onset* is the first such step of a
run. An onset is real when its row is a "go" row of the bundle's label rule (`policy.labels.timing_positives`:
the label window before that decision), else spurious; a decision is detected when the runner says "go"
with p >= f on one of its label-window rows. Per timing classifier the floor is the lowest f on a 0.01 grid at which spurious onsets
are at most `MAX_SPURIOUS_SHARE` of all onsets while at least `MIN_DETECTED_SHARE` of the decisions are
detected; if no f meets both, the highest f that still detects that share (missed cues cost the participant
waiting, a spurious proposal costs one "not now"); 0 when even f = 0 detects less.

Two sentences of why: a floor exists to drop the proposals an operator would turn down, so it is set where
the bundle's own "go" stops being mostly wrong; it must not drop the real decisions, so detection bounds it.
The constants are stated here, not tuned on `simstudy`.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from policy.bundle import (
    MANIFEST_FILE,
    WEIGHTS_FILE,
    BundleError,
    BundleManifest,
    PolicyBundle,
    load_bundle,
)
from policy.bundle import _version_id as version_id  # the id rule is the bundle module's
from policy.fact_session import FactSession
from policy.labels import PUBLISHED_LABELS, timing_positives
from policy.runner import PolicyRunner
from policy.shadow import decision_points_of
from policy.vocabulary import TIMING_CLASSIFIER, DecisionPoint

FLOOR_RULE = "go-onsets-v1"
MAX_SPURIOUS_SHARE = 0.10  # of all go onsets at the floor
MIN_DETECTED_SHARE = 0.95  # of the decisions (key times) with a confident go in their label window
GRID = tuple(i / 100 for i in range(100))  # 0.00 ... 0.99


@dataclass
class PointTrace:
    """One timing classifier's steps at its decision point: per step the row, "go" probability, the runner's
    decision, whether the row is a label-rule "go" row, and the waiting interval it belongs to."""

    probability: np.ndarray  # float64
    go: np.ndarray  # bool
    positive: np.ndarray  # bool
    interval: np.ndarray  # int64, unique per (session, waiting interval)
    row: np.ndarray  # int64

    @classmethod
    def concat(cls, traces: Sequence[PointTrace]) -> PointTrace:
        offset, parts = 0, []
        for t in traces:  # interval ids stay unique across sessions
            parts.append((t.probability, t.go, t.positive, t.interval + offset, t.row))
            offset += int(t.interval.max()) + 1 if len(t.interval) else 0
        columns = list(zip(*parts)) if parts else [[np.zeros(0)]] * 5
        return cls(*(np.concatenate(c) for c in columns))


@dataclass(frozen=True)
class FloorCounts:
    floor: float
    onsets: int
    spurious: int
    decisions: int
    detected: int

    @property
    def spurious_share(self) -> float:
        return self.spurious / self.onsets if self.onsets else 0.0

    @property
    def detected_share(self) -> float:
        return self.detected / self.decisions if self.decisions else 1.0


def trace_session(bundle: PolicyBundle, session: FactSession, labels: str) -> dict[str, PointTrace]:
    """Stream `session` through a runner of `bundle`; one trace per timing classifier."""
    points = decision_points_of(session)
    runner = PolicyRunner(bundle, robot_id=f"floor:{session.name}")
    pose, times = session.pose, session.time
    steps: dict[str, list[tuple[int, float, bool]]] = {TIMING_CLASSIFIER[p]: [] for p in DecisionPoint}
    for r in range(len(session)):
        point = points[r] or None
        step = runner.push(pose[r], float(times[r]), point)
        if point is None or not step.ready:
            continue
        name = TIMING_CLASSIFIER[DecisionPoint(point)]
        out = step.outputs[name]
        steps[name].append((r, float(out.probabilities[out.classes.index("go")]), bool(step.go)))
    # a waiting interval: a run of rows at one decision point (it ends at that decision's key time)
    change = np.r_[True, points[1:] != points[:-1]]
    interval_of_row = np.cumsum(change) - 1
    traces = {}
    for name, rows in steps.items():
        r = np.array([s[0] for s in rows], np.int64)
        traces[name] = PointTrace(
            probability=np.array([s[1] for s in rows], np.float64),
            go=np.array([s[2] for s in rows], bool),
            positive=timing_positives(session, name, labels)[r] if len(r) else np.zeros(0, bool),
            interval=interval_of_row[r].astype(np.int64),
            row=r,
        )
    return traces


def counts_at(trace: PointTrace, floor: float) -> FloorCounts:
    """Onsets, spurious onsets, decisions and detected decisions if proposals need "go" with p >= floor."""
    fire = trace.go & (trace.probability >= floor)
    first = np.r_[True, (trace.interval[1:] != trace.interval[:-1]) | (trace.row[1:] != trace.row[:-1] + 1)]
    onset = fire & (first | ~np.r_[False, fire[:-1]])
    return FloorCounts(
        floor=floor,
        onsets=int(onset.sum()),
        spurious=int((onset & ~trace.positive).sum()),
        decisions=len(np.unique(trace.interval)),
        detected=len(np.unique(trace.interval[fire & trace.positive])),
    )


def choose_floor(counts: Sequence[FloorCounts]) -> FloorCounts:
    """The rule's floor among `counts` (one per grid value, ascending)."""
    keeps = [c for c in counts if c.detected_share >= MIN_DETECTED_SHARE]
    if not keeps:
        return counts[0]
    meets = [c for c in keeps if c.spurious_share <= MAX_SPURIOUS_SHARE]
    return meets[0] if meets else keeps[-1]


def recommended_floor(
    bundle: PolicyBundle, sessions: Sequence[FactSession], labels: str | None = None, progress: bool = False
) -> dict:
    """The manifest's `proposal_floor` entry for `bundle` from its training `sessions` (streamed under the
    bundle's own label rule unless `labels` says another)."""
    from tqdm import tqdm

    labels = labels or bundle.manifest.training_data.get("labels") or PUBLISHED_LABELS
    per_session = [
        trace_session(bundle, s, labels)
        for s in tqdm(sessions, desc="proposal floor", unit="session", disable=not progress)
    ]
    out: dict[str, dict] = {}
    for name in sorted({TIMING_CLASSIFIER[p] for p in DecisionPoint}):
        trace = PointTrace.concat([t[name] for t in per_session])
        chosen = choose_floor([counts_at(trace, f) for f in GRID])
        base = counts_at(trace, 0.0)
        out[name] = {
            "floor": chosen.floor,
            "onsets": chosen.onsets,
            "spurious_share": round(chosen.spurious_share, 4),
            "detected_share": round(chosen.detected_share, 4),
            "decisions": chosen.decisions,
            "spurious_share_at_0": round(base.spurious_share, 4),
            "detected_share_at_0": round(base.detected_share, 4),
        }
    return {
        "rule": FLOOR_RULE,
        "max_spurious_share": MAX_SPURIOUS_SHARE,
        "min_detected_share": MIN_DETECTED_SHARE,
        "labels": labels,
        "sessions": [s.name for s in sessions],
        "classifiers": out,
    }


def floor_at(manifest_floor: dict | None, point: DecisionPoint) -> float:
    """The recorded floor for a proposal at `point` (0 when the bundle records none)."""
    if not manifest_floor:
        return 0.0
    entry = manifest_floor.get("classifiers", {}).get(TIMING_CLASSIFIER[point])
    return float(entry["floor"]) if entry else 0.0


def with_proposal_floor(
    bundle: PolicyBundle, floor: dict, out_dir: str | Path, keep_parent: bool = False
) -> PolicyBundle:
    """A new bundle in `out_dir`: `bundle`'s weights (the same file) and manifest with `proposal_floor` set,
    its parent the old version (`keep_parent`: the old one's parent, for `train`'s scratch bundle); bundles
    are immutable, so the version id changes. Refuses an existing folder."""
    if bundle.path is None:
        raise BundleError("the bundle has no folder to copy its weights from")
    out = Path(out_dir)
    if out.exists() and any(out.iterdir()):
        raise BundleError(f"{out}: already exists and is not empty; bundle versions are immutable")
    fields = json.loads((bundle.path / MANIFEST_FILE).read_text())
    fields.update(
        proposal_floor=floor,
        parent_version=bundle.manifest.parent_version if keep_parent else bundle.version,
        created_at=datetime.now(UTC).isoformat(timespec="seconds"),
        version_id="",
    )
    fields["version_id"] = version_id(fields)
    BundleManifest.model_validate(fields)  # the field is known to this code before anything is written
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(bundle.path / WEIGHTS_FILE, out / WEIGHTS_FILE)
    (out / MANIFEST_FILE).write_text(json.dumps(fields, indent=1) + "\n")
    return load_bundle(out)


def inherited_floor(base: PolicyBundle, adapted: Iterable[str]) -> dict | None:
    """The floor a bundle derived from `base` keeps (personalisation): `base`'s entries for the timing
    classifiers not adapted, whose weights are `base`'s, so the rule's result on its sessions still holds."""
    floor = base.manifest.proposal_floor
    if not floor:
        return None
    adapted = set(adapted)
    kept = {name: entry for name, entry in floor.get("classifiers", {}).items() if name not in adapted}
    return {**floor, "classifiers": kept, "inherited_from": base.version} if kept else None
