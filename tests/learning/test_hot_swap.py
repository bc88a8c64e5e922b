"""Hot swap mid-session: the live loop's predictions switch to the new version, and the swap is recorded.

Runs the server's real `LiveSession` on a real study-record file, with the
server tests' fake command link (no robot needed: only predictions matter).
"""

from __future__ import annotations

import json
import sqlite3

import pytest

from policy.bundle import load_bundle
from policy.runner import PolicyRunner
from server.hot_swap import HotSwapError, hot_swap
from tests.learning.bundles import eager_bundle
from tests.server.live_fakes import AT_STORAGE, Rig, make_settings


@pytest.fixture
def rig(tmp_path):
    rig = Rig(make_settings(tmp_path))
    yield rig
    rig.close()


def _rows(rig: Rig, sql: str):
    rig.recorder.flush()
    with sqlite3.connect(rig.settings.database) as conn:
        return conn.execute(sql).fetchall()


def test_hot_swap_changes_the_version_recorded_on_predictions(rig, tmp_path):
    first = load_bundle(eager_bundle(tmp_path / "a", seed=1))
    second = load_bundle(eager_bundle(tmp_path / "b", seed=2))
    assert first.version != second.version
    rig.live.policy = PolicyRunner(first, "r1")
    rig.feed(8, **AT_STORAGE)
    assert hot_swap(rig.live, second) == first.version
    rig.feed(8, **AT_STORAGE)
    versions = [v for (v,) in _rows(rig, "SELECT model_version FROM predictions ORDER BY time_s, id")]
    swap_at = versions.index(second.version)
    assert (
        swap_at > 0
        and set(versions[:swap_at]) == {first.version}
        and set(versions[swap_at:]) == {second.version}
    )
    assert rig.live.model_version == second.version
    (details,) = [
        json.loads(d) for (d,) in _rows(rig, "SELECT details FROM events WHERE kind = 'model_swap'")
    ]
    assert details["old_version"] == first.version and details["new_version"] == second.version


def test_scripted_policy_cannot_be_swapped(rig, tmp_path):
    with pytest.raises(HotSwapError, match="ConstantPolicy"):
        hot_swap(rig.live, load_bundle(eager_bundle(tmp_path / "a")))
