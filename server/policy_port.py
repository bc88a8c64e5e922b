"""What a LiveSession needs from the policy (`PolicyLike`): `push(frame, timestamp, decision_point) -> PolicyStep`,
its live settings, `reset`, and the model it runs (`bundle`, `model_version`, `set_bundle` for a hot swap).

The real one is `policy.runner.PolicyRunner` over a model bundle. `ConstantPolicy`
always says "go" at every decision point with a fixed OTP: a scripted stand-in
for studies that need deterministic proposals, and for the server's tests. It has
no model (`bundle` is None), so a hot swap refuses it (server/hot_swap.py).
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np

from policy.bundle import DEFAULT_THRESHOLDS, PolicyBundle
from policy.runner import ClassifierOutput, PolicyStep, decision_point_name
from policy.vocabulary import CLASSIFIERS_AT, OTP_CLASSIFIER

OTP_CLASSES = ("LEFT", "MIDDLE", "RIGHT")
BINARY_CLASSES = ("go", "wait")


class PolicyLike(Protocol):
    vote_window_s: float
    thresholds: dict[str, tuple[float, ...]]
    bundle: PolicyBundle | None  # the model it runs; None for a policy without one (ConstantPolicy)

    @property
    def model_version(self) -> str: ...  # what every prediction records

    def push(self, frame: np.ndarray, timestamp: float, decision_point: object = None) -> PolicyStep: ...

    def set_thresholds(self, classifier: str, thresholds) -> None: ...

    def set_vote_window(self, seconds: float) -> None: ...

    def reset(
        self,
    ) -> None: ...  # forget the pose window and the votes (arming, a pose clock that jumped back)

    def set_bundle(self, bundle: PolicyBundle) -> None: ...  # hot swap; only where `bundle` is not None


def apply_policy_settings(
    policy: PolicyLike, thresholds: dict[str, list[float]] | None, vote_window_s: float | None
) -> None:
    """Raises ValueError naming the classifier or value that does not fit."""
    for classifier, values in (thresholds or {}).items():
        policy.set_thresholds(classifier, values)
    if vote_window_s is not None:
        policy.set_vote_window(vote_window_s)


class ConstantPolicy:
    """Says "go" with probability `go_p` and picks `otp` at every decision point."""

    model_version = "constant-1"
    bundle: PolicyBundle | None = None  # no model: nothing to hot swap

    def __init__(
        self, robot_id: str = "robot", go_p: float = 0.9, otp: str = "MIDDLE", vote_window_s: float = 0.5
    ):
        self.robot_id, self.go_p, self.otp, self.vote_window_s = robot_id, go_p, otp, vote_window_s
        self.thresholds = dict(DEFAULT_THRESHOLDS)  # the published rule's

    def set_thresholds(self, classifier: str, thresholds) -> None:
        values = tuple(float(t) for t in thresholds)
        if classifier not in self.thresholds or len(values) != len(self.thresholds[classifier]):
            raise ValueError(
                f"{classifier!r}: expected one of {sorted(self.thresholds)} with as many thresholds as classes"
            )
        self.thresholds[classifier] = values

    def set_vote_window(self, seconds: float) -> None:
        self.vote_window_s = float(seconds)

    def reset(self) -> None:
        """Nothing to forget: it keeps no window."""

    def set_bundle(self, bundle: PolicyBundle) -> None:
        raise ValueError(f"{type(self).__name__} has no model to swap")

    def push(self, frame: np.ndarray, timestamp: float, decision_point: object = None) -> PolicyStep:
        point = decision_point_name(decision_point)
        outputs: dict[str, ClassifierOutput] = {}
        for name in CLASSIFIERS_AT.get(point, ()) if point else ():
            if name == OTP_CLASSIFIER:
                probs = tuple(0.8 if c == self.otp else 0.1 for c in OTP_CLASSES)
                classes, decision = OTP_CLASSES, self.otp
            else:
                probs, classes = (self.go_p, 1.0 - self.go_p), BINARY_CLASSES
                decision = "go" if self.go_p > self.thresholds[name][0] else "wait"
            outputs[name] = ClassifierOutput(
                classifier=name,
                classes=classes,
                probabilities=probs,
                step_class=decision,
                decision=decision,
                votes=1,
                thresholds=self.thresholds[name],
            )
        return PolicyStep(
            robot_id=self.robot_id,
            timestamp=timestamp,
            decision_point=point,
            model_version=self.model_version,
            outputs=outputs,
            vote_window_s=self.vote_window_s,
            missing_keypoints=0,
            window_steps=5,
        )


class PolicyFactory:
    """Makes one policy per robot from the settings (the bundle is loaded once, shared)."""

    def __init__(
        self,
        kind: str,
        model_path: Path | None,
        thresholds: dict[str, list[float]],
        vote_window_s: float | None,
    ):
        self.kind, self._thresholds, self._vote_window_s = kind, thresholds, vote_window_s
        self.bundle = None
        self.model_path: Path | None = None
        if kind == "bundle":
            from policy.bundle import default_bundle_path, load_bundle

            self.model_path = Path(model_path) if model_path else default_bundle_path()
            self.bundle = load_bundle(self.model_path)  # raises BundleError with a clear message

    @property
    def model_version(self) -> str:
        return self.bundle.version if self.bundle is not None else ConstantPolicy.model_version

    def for_robot(self, robot_id: str) -> PolicyLike:
        if self.bundle is None:
            policy: PolicyLike = ConstantPolicy(robot_id, vote_window_s=self._vote_window_s or 0.5)
            return policy
        from policy.runner import PolicyRunner

        runner = PolicyRunner(self.bundle, robot_id, vote_window_s=self._vote_window_s)
        for classifier, values in self._thresholds.items():
            runner.set_thresholds(classifier, values)
        return runner
