"""Streaming policy: one `PolicyRunner` per robot, `BatchedPolicy` for a server with several.

Push one pose frame per 0.1 s step with its timestamp and the robot's current
decision point; get the probabilities of the classifiers relevant there and a
decision by the published rule:

1. per step, the class is the first class whose probability exceeds its
   threshold (binary `go`/`wait` [0.6, 0.4], OTP LEFT/MIDDLE/RIGHT
   [0.4, 0.5, 0.1]); if none does, the most probable class;
2. the decision is the majority of the per-step classes over the last 0.5 s
   (a tie goes to the most recent of the tied classes).

Missing keypoints (confidence 0 or NaN) are handled explicitly: the keypoint
keeps its last seen coordinates (zeros before it was ever seen, as FACT
writes before the first pose message) and its confidence is set to 0; the
count is reported on every step. The window then goes through the bundle's
feature rule (policy.features, the same function training used); under
`body-v1` a keypoint not seen reads (0, 0, 0) whatever it carried. A frame is refused with `FrameRejected`
when it has the wrong shape, NaN/inf coordinates on a keypoint it claims to
see (confidence > 0), a confidence outside [0, 1], or a timestamp going
backwards. A gap of more than `max_gap_s` between frames empties the window
(a window must be 5 consecutive steps), so no prediction is made until it
has refilled.

A bundle with a temporal-context rule (policy.temporal) also gets, per step, the context vector of
the last frames (up to 5 s, kept cleaned as above, restarted with the window after a gap or a
reset, padded like a session start), built by the same function training used.

The step's fast paths give the reference computation's numbers bit for bit (tests/policy/
test_context_builder.py): the body-v1 window by policy.body_window, the context vector by
policy.context_builder, a decision point's models together by policy.joint_models (CNNs in one
pass, boosted trees in one walk of all nodes' branches).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from policy.body_window import BodyWindow
from policy.bundle import PolicyBundle
from policy.context_builder import ContextBuilder
from policy.ensemble import model_probabilities
from policy.features import BODY_V1, apply_rule
from policy.joint_models import DecisionModels
from policy.keypoints import KEYPOINT_NAMES, NUM_KEYPOINTS, POSE_DIM, VALUES_PER_KEYPOINT
from policy.labels import WINDOW_STEPS
from policy.temporal import FrameHistory
from policy.vocabulary import CLASSIFIERS_AT, OTP_CLASSIFIER, DecisionPoint

DEFAULT_MAX_GAP_S = 0.35  # > 3 missed steps of STEP_S (0.1 s)
_EPS = 1e-6


class FrameRejected(ValueError):
    """A pose frame the runner will not use; `reason` says why."""

    def __init__(self, robot_id: str, reason: str):
        self.robot_id, self.reason = robot_id, reason
        super().__init__(f"robot {robot_id!r}: pose frame refused: {reason}")


@dataclass(frozen=True)
class ClassifierOutput:
    classifier: str
    classes: tuple[str, ...]
    probabilities: tuple[float, ...]
    step_class: str  # this step's class by the threshold rule
    decision: str  # majority of the step classes in the vote window
    votes: int  # step classes in the vote window
    thresholds: tuple[float, ...]


@dataclass(frozen=True)
class PolicyStep:
    robot_id: str
    timestamp: float
    decision_point: str | None
    model_version: str
    outputs: Mapping[str, ClassifierOutput]  # empty until the window is full, or with no decision point
    vote_window_s: float
    missing_keypoints: int
    window_steps: int  # frames in the window (a prediction needs WINDOW_STEPS)
    note: str = ""

    @property
    def ready(self) -> bool:
        return bool(self.outputs)

    @property
    def timing(self) -> ClassifierOutput | None:
        """The binary classifier of this decision point."""
        return next((o for name, o in self.outputs.items() if name != OTP_CLASSIFIER), None)

    @property
    def go(self) -> bool:
        timing = self.timing
        return timing is not None and timing.decision == "go"

    @property
    def otp(self) -> str | None:
        out = self.outputs.get(OTP_CLASSIFIER)
        return out.decision if out else None


def first_over_threshold(probabilities: np.ndarray, thresholds: tuple[float, ...]) -> int:
    """The published per-step rule: first class whose probability exceeds its threshold, else the most probable."""
    for i, (p, t) in enumerate(zip(probabilities, thresholds)):
        if p > t:
            return i
    return int(np.argmax(probabilities))


def majority(history: deque[tuple[float, int]]) -> int:
    counts: dict[int, int] = {}
    for _, c in history:
        counts[c] = counts.get(c, 0) + 1
    best = max(counts.values())
    for _, c in reversed(history):  # ties go to the most recent
        if counts[c] == best:
            return c
    raise AssertionError("empty vote history")


def decision_point_name(decision_point: object) -> str | None:
    """Accept None, a `DecisionPoint` or its text; the text (a `PolicyStep.decision_point`)."""
    if decision_point is None:
        return None
    name = str(getattr(decision_point, "value", decision_point))
    if name not in CLASSIFIERS_AT:
        raise ValueError(
            f"unknown decision point {name!r}; expected one of {', '.join(p.value for p in DecisionPoint)}"
        )
    return name


def _validate_thresholds(bundle: PolicyBundle, classifier: str, thresholds) -> tuple[float, ...]:
    if classifier not in bundle.manifest.classifiers:
        raise ValueError(f"model {bundle.version} has no classifier {classifier!r}")
    values = tuple(float(t) for t in thresholds)
    expected = len(bundle.manifest.classifiers[classifier].classes)
    if len(values) != expected or not all(0.0 <= t <= 1.0 for t in values):
        raise ValueError(f"{classifier} needs {expected} thresholds in [0, 1], got {list(values)}")
    return values


@dataclass
class _Pending:
    """A pushed frame waiting for its classifiers' probabilities (lets BatchedPolicy batch the forward pass)."""

    timestamp: float
    decision_point: str | None
    classifiers: tuple[str, ...]
    window: np.ndarray | None  # (WINDOW_STEPS, 100) copy, or None when not ready
    missing: int
    context: np.ndarray | None = None  # the bundle's context vector when ready and it has a rule
    note: str = ""
    probabilities: dict[str, np.ndarray] = field(default_factory=dict)


class PolicyRunner:
    """The policy for one robot: a 5-step window, per-classifier vote histories, live settings."""

    def __init__(
        self,
        bundle: PolicyBundle,
        robot_id: str = "robot",
        vote_window_s: float | None = None,
        max_gap_s: float = DEFAULT_MAX_GAP_S,
    ):
        self.robot_id = robot_id
        self.max_gap_s = max_gap_s
        self._window = np.zeros((WINDOW_STEPS, POSE_DIM), np.float32)
        self._last_coords = np.zeros((NUM_KEYPOINTS, 3), np.float64)
        self._filled = 0
        self._history = FrameHistory()
        self._last_timestamp: float | None = None
        self._decision_point: str | None = None
        self._votes: dict[str, deque[tuple[float, int]]] = {}
        self.set_bundle(bundle)
        self.set_vote_window(bundle.manifest.vote_window_s if vote_window_s is None else vote_window_s)

    @property
    def model_version(self) -> str:
        """The running bundle's version (what every `PolicyStep` records)."""
        return self.bundle.version

    # ------------------------------------------------------------ settings
    def set_bundle(self, bundle: PolicyBundle) -> None:
        """Switch model version (hot swap); thresholds revert to the bundle's, votes restart."""
        self.bundle = bundle
        self._context = (
            ContextBuilder(bundle.context_rule, bundle.feature_rule) if bundle.context_rule else None
        )
        self._body = BodyWindow(WINDOW_STEPS) if bundle.feature_rule == BODY_V1 else None
        self._joint: dict[tuple, DecisionModels] = {}  # per decision point's models (policy.joint_models)
        self.thresholds = {name: bundle.thresholds(name) for name in bundle.classifiers}
        self._votes.clear()

    def set_thresholds(self, classifier: str, thresholds) -> None:
        self.thresholds[classifier] = _validate_thresholds(self.bundle, classifier, thresholds)

    def set_vote_window(self, seconds: float) -> None:
        if not (0.0 < float(seconds) <= 10.0):
            raise ValueError(f"vote window must be in (0, 10] seconds, got {seconds}")
        self.vote_window_s = float(seconds)

    def reset(self) -> None:
        """Forget the window, the last seen keypoints and the votes (e.g. a new participant)."""
        self._filled = 0
        self._history.clear()
        self._last_coords[:] = 0.0
        self._last_timestamp = None
        self._votes.clear()

    # ------------------------------------------------------------ stepping
    def push(self, frame, timestamp: float, decision_point: object = None) -> PolicyStep:
        """Add one pose frame ((25, 4) or (100,)) and evaluate the classifiers of `decision_point`."""
        pending = self.prepare(frame, timestamp, decision_point)
        if pending.window is not None:
            windows = pending.window[None]
            context = None if pending.context is None else pending.context[None]
            models = tuple(self.bundle.numpy_models[name] for name in pending.classifiers)
            if models not in self._joint:  # keyed by the model objects themselves
                self._joint[models] = DecisionModels(models)
            probabilities = self._joint[models].probabilities(windows, context)
            for name, probs in zip(pending.classifiers, probabilities):
                pending.probabilities[name] = probs[0]
        return self.complete(pending)

    def prepare(self, frame, timestamp: float, decision_point: object = None) -> _Pending:
        point = decision_point_name(decision_point)
        timestamp = float(timestamp)
        if not np.isfinite(timestamp):
            raise FrameRejected(self.robot_id, f"timestamp {timestamp} is not finite")
        gap = 0.0 if self._last_timestamp is None else timestamp - self._last_timestamp
        if gap < 0:
            raise FrameRejected(
                self.robot_id, f"timestamp {timestamp} is before the previous frame's {self._last_timestamp}"
            )
        pose, missing = self._clean(frame)  # may refuse; nothing has changed state before this line
        note = ""
        if gap > self.max_gap_s:
            self._filled, note = 0, f"gap of {gap:.2f} s: window restarted"
            self._history.clear()
        self._last_timestamp = timestamp
        self._window[:-1] = self._window[1:]
        self._window[-1] = pose
        self._filled = min(self._filled + 1, WINDOW_STEPS)
        self._history.push(pose)
        if point != self._decision_point:
            self._votes.clear()  # votes for one question never count for the next
            self._decision_point = point
        classifiers = CLASSIFIERS_AT[point] if point else ()
        classifiers = tuple(c for c in classifiers if c in self.bundle.numpy_models)
        ready = self._filled == WINDOW_STEPS and bool(classifiers)
        if not note and point and self._filled < WINDOW_STEPS:
            note = f"window filling ({self._filled}/{WINDOW_STEPS} steps)"
        window = self._rule_window() if ready else None
        context = None
        if ready and self._context is not None:  # policy.temporal's vector, bit for bit (context_builder)
            context = self._context.vector(self._history.history(self._context.steps))
        return _Pending(timestamp, point, classifiers, window, missing, context, note)

    def _rule_window(self) -> np.ndarray:
        """The window under the bundle's feature rule, as training computes it (body-v1 by
        policy.body_window: policy.features.apply_rule's numbers, bit for bit)."""
        if self._body is not None:
            return self._body.window(self._window)
        return apply_rule(self._window, self.bundle.feature_rule)

    def complete(self, pending: _Pending) -> PolicyStep:
        outputs: dict[str, ClassifierOutput] = {}
        for name, probs in pending.probabilities.items():
            thresholds = self.thresholds[name]
            step_class = first_over_threshold(probs, thresholds)
            votes = self._votes.setdefault(name, deque())
            votes.append((pending.timestamp, step_class))
            while votes and pending.timestamp - votes[0][0] > self.vote_window_s - _EPS:
                votes.popleft()
            classes = tuple(self.bundle.manifest.classifiers[name].classes)
            outputs[name] = ClassifierOutput(
                classifier=name,
                classes=classes,
                probabilities=tuple(probs.tolist()),  # Python floats of the same values
                step_class=classes[step_class],
                decision=classes[majority(votes)],
                votes=len(votes),
                thresholds=thresholds,
            )
        return PolicyStep(
            robot_id=self.robot_id,
            timestamp=pending.timestamp,
            decision_point=pending.decision_point,
            model_version=self.bundle.version,
            outputs=outputs,
            vote_window_s=self.vote_window_s,
            missing_keypoints=pending.missing,
            window_steps=self._filled,
            note=pending.note,
        )

    def _clean(self, frame) -> tuple[np.ndarray, int]:
        try:
            a = np.array(frame, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise FrameRejected(self.robot_id, f"not a numeric array ({exc})") from None
        if a.shape == (POSE_DIM,):
            a = a.reshape(NUM_KEYPOINTS, VALUES_PER_KEYPOINT)
        if a.shape != (NUM_KEYPOINTS, VALUES_PER_KEYPOINT):
            raise FrameRejected(self.robot_id, f"shape {a.shape}, expected (25, 4) or (100,)")
        conf = a[:, 3]
        conf[np.isnan(conf)] = 0.0  # unknown confidence = not seen
        if np.any((conf < 0) | (conf > 1)):
            bad = [KEYPOINT_NAMES[i] for i in np.flatnonzero((conf < 0) | (conf > 1))]
            raise FrameRejected(self.robot_id, f"confidence outside [0, 1] for {', '.join(bad)}")
        seen = conf > 0
        broken = seen & ~np.isfinite(a[:, :3]).all(axis=1)
        if broken.any():
            names = ", ".join(KEYPOINT_NAMES[i] for i in np.flatnonzero(broken))
            raise FrameRejected(self.robot_id, f"NaN or infinite coordinates with confidence > 0 for {names}")
        self._last_coords[seen] = a[seen, :3]
        a[~seen, :3] = self._last_coords[~seen]
        return a.reshape(-1), int(NUM_KEYPOINTS - seen.sum())


class BatchedPolicy:
    """Runners for many robots evaluated together: one forward pass per (model version, classifier)."""

    def __init__(self, bundle: PolicyBundle):
        self.bundle = bundle
        self.runners: dict[str, PolicyRunner] = {}

    def runner(self, robot_id: str) -> PolicyRunner:
        """The robot's runner, created on first use with the default bundle."""
        if robot_id not in self.runners:
            self.runners[robot_id] = PolicyRunner(self.bundle, robot_id)
        return self.runners[robot_id]

    def step(
        self, frames: Mapping[str, tuple[object, float, object]]
    ) -> dict[str, PolicyStep | FrameRejected]:
        """frames[robot_id] = (frame, timestamp, decision_point); a refused frame is returned, not raised."""
        results: dict[str, PolicyStep | FrameRejected] = {}
        pending: dict[str, _Pending] = {}
        groups: dict[tuple[str, str], list[str]] = {}
        for robot_id, (frame, timestamp, point) in frames.items():
            runner = self.runner(robot_id)
            try:
                p = runner.prepare(frame, timestamp, point)
            except (FrameRejected, ValueError) as exc:
                results[robot_id] = (
                    exc if isinstance(exc, FrameRejected) else FrameRejected(robot_id, str(exc))
                )
                continue
            pending[robot_id] = p
            if p.window is not None:
                for name in p.classifiers:
                    groups.setdefault((runner.bundle.version, name), []).append(robot_id)
        for (_, name), robot_ids in groups.items():
            model = self.runners[robot_ids[0]].bundle.numpy_models[name]
            windows = np.stack([pending[r].window for r in robot_ids])
            contexts = [pending[r].context for r in robot_ids]
            context = None if contexts[0] is None else np.stack(contexts)  # one bundle: all or none
            probs = model_probabilities(model, windows, context)
            for r, row in zip(robot_ids, probs):
                pending[r].probabilities[name] = row
        for robot_id, p in pending.items():
            results[robot_id] = self.runners[robot_id].complete(p)
        return results
