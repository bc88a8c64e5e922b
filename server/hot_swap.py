"""Hot swap: switch a robot's live policy to another model version without a restart.

The LiveSession keeps its window-free state (mode, lease, proposal); the
runner keeps its pose window and restarts its votes with the new version's
thresholds (`PolicyRunner.set_bundle`). Every prediction after the swap
records the new version, and the swap itself is an `events` row
(kind `model_swap`, details: robot, old and new version, the proposal floor in force after it). The
floor comes with the bundle: with `proposal_min_confidence` unset the console reads the running bundle's
recommended floor (server.proposals.proposal_floor), so the new one applies from the next step. Call it on the
server's event loop, where pose frames are handled, so no step sees half a swap.
"""

from __future__ import annotations

import time
from pathlib import Path

from policy.bundle import PolicyBundle, load_bundle
from server.proposals import proposal_floors
from server.store import as_json

_EVENT_SQL = "INSERT INTO events (session_id, robot_id, created_at, time_s, kind, details) VALUES (?, ?, ?, ?, 'model_swap', ?)"


class HotSwapError(ValueError):
    """The robot's policy cannot take a model (e.g. the scripted constant policy); the message says why."""


def ensure_swappable(live) -> None:
    """Raise HotSwapError unless `live`'s policy can take another model (checked before loading one)."""
    policy = live.policy
    if policy.bundle is None:
        raise HotSwapError(
            f"robot {live.robot_id!r} runs {type(policy).__name__}, which has no model to swap"
        )


def hot_swap(live, bundle: PolicyBundle, by: str | None = None) -> str:
    """Give `live` (a server.live.LiveSession) the model `bundle`; returns the version it replaced.

    `by`: who asked (a client id), recorded in the event.
    """
    ensure_swappable(live)
    policy = live.policy
    old = policy.bundle.version
    policy.set_bundle(bundle)
    live.model_version = bundle.version
    details = {
        "robot_id": live.robot_id,
        "old_version": old,
        "new_version": bundle.version,
        "path": str(bundle.path),
        "proposal_floor": proposal_floors(live.settings, bundle),
    }
    if by is not None:
        details["by"] = by
    live.recorder.telemetry(
        _EVENT_SQL, (live.session_id, live.robot_id, time.time(), live.session_time(), as_json(details))
    )
    return old


def load_for_swap(path: str | Path) -> PolicyBundle:
    """Load and check a bundle before swapping (raises policy.bundle.BundleError with the reason)."""
    return load_bundle(path)
