"""The experimenter at the storage desk: takes what the robot brings back and loads the next object."""

from __future__ import annotations

import numpy as np

from policy.fact_schema import HandoverType

_CARRIES_BACK = (HandoverType.HUMAN_TO_ROBOT, HandoverType.BOTH)  # the robot returns with an object
_NEEDS_LOADING = (HandoverType.ROBOT_TO_HUMAN, HandoverType.BOTH)  # the next episode brings one


class Experimenter:
    """Decides whether an operator handover happens and how long it takes."""

    def __init__(self, rng: np.random.Generator):
        self._rng = rng

    def exchange_seconds(self, finished: HandoverType | None, upcoming: HandoverType | None) -> float | None:
        """Time spent at the robot's gripper, or None when there is nothing to exchange (skipped)."""
        carrying = finished in _CARRIES_BACK
        loading = upcoming in _NEEDS_LOADING
        if not (carrying or loading):
            return None
        base = 4.0 + (2.0 if carrying and loading else 0.0)
        return float(base + self._rng.gamma(4.0, 0.5))
