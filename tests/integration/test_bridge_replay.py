"""Replaying a FACT file over the link reproduces its state sequence and its pose values exactly."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from policy.fact_csv import read_fact_csv
from robot_bridge.primitives import Control
from tests.integration.bridge_rig import start_bridge_and_observer, write_fact_file

pytestmark = pytest.mark.integration


def _runs(rows):
    """Run-length-compress a sequence of state tuples to the order in which they occur."""
    return [key for key, _ in itertools.groupby(rows)]


def test_replay_of_a_fact_file_reproduces_its_state_sequence(tmp_path):
    path = write_fact_file(tmp_path / "p3_2022-07-27.csv", rows=420, episodes=3)  # 20 rows per phase
    session = read_fact_csv(path)
    expected = _runs(
        (int(session.episode[i]), session.category("status", i), session.category("arm status", i),
         session.category("base status", i), session.category("handover status", i))
        for i in range(len(session))
    )
    bridge, observer = start_bridge_and_observer("fetch1", "replay", "--file", str(path), "--speed", "10")
    try:
        observer.states.wait_for(lambda s: s.held, 5.0, "the paused replay")
        assert observer.client.send_and_wait(Control.RESUME, timeout=2.0).accepted
        last_t = float(session.time[-1])
        observer.states.wait_for(lambda s: s.t >= last_t, 20.0, "the end of the recording")
        states = [s for s in observer.states.snapshot() if not s.held or s.t >= last_t]
        poses = observer.poses.snapshot()
    finally:
        observer.close()
        bridge.stop()
    got = _runs((s.episode, s.status, s.arm_status, s.base_status, s.otp) for s in states)
    assert got == expected
    # every state is exactly a recorded row (float64 survives the wire)
    rows = np.searchsorted(session.time, [s.t for s in states])
    for state, row in zip(states, rows):
        assert state.t == session.time[row]
        assert state.base_x == session.values("base (x)")[row]
        assert state.gripper == tuple(session.values(f"gripper ({a})")[row] for a in ("x", "y", "z", "qx", "qy", "qz", "qw"))
    # pose frames carry the recorded keypoints bit for bit, in sequence order
    detected = [f for f in poses if f.detected and f.t > 0]
    assert len(detected) > 50
    assert [f.seq for f in poses] == sorted(f.seq for f in poses)
    for frame in detected:
        row = int(np.searchsorted(session.time, frame.t))
        assert np.array_equal(frame.keypoints.reshape(-1), session.pose[row])
