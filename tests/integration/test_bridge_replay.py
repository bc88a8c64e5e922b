"""Replaying a synthesised FACT file over the link reproduces it row for row: state sequence and pose values."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from policy.fact_csv import read_fact_csv, write_fact_csv
from policy.vocabulary import Control
from tests.integration.bridge_rig import start_bridge_and_observer

pytestmark = pytest.mark.integration
GRIPPER = tuple(f"gripper ({a})" for a in ("x", "y", "z", "qx", "qy", "qz", "qw"))


def _synthesised_file(path):
    from robot_bridge.sim.synth import simulate_session

    session, _truth = simulate_session(index=0, minutes=2.0, seed=0)
    write_fact_csv(session, path)
    return read_fact_csv(path)  # what the file holds, as the replay reads it


def _distinct_in_order(items, key):
    """Drop the repeats a paused or finished replay publishes (same row again)."""
    return [next(group) for _, group in itertools.groupby(items, key=key)]


@pytest.mark.slow
def test_replay_of_a_synthesised_file_reproduces_it_row_for_row(tmp_path):
    path = tmp_path / "p2_sim.csv"
    session = _synthesised_file(path)
    statuses = {session.category("status", i) for i in range(len(session))}
    assert len(statuses) >= 4  # a file with real phase changes (one episode and the start of the next)
    bridge, observer = start_bridge_and_observer("fetch1", "replay", "--file", str(path), "--speed", "30")
    try:
        observer.states.wait_for(lambda s: s.held, 5.0, "the paused replay")
        assert observer.client.send_and_wait(Control.RESUME, timeout=2.0).accepted
        last_t = float(session.time[-1])
        observer.states.wait_for(lambda s: s.t >= last_t, 30.0, "the end of the recording")
        observer.poses.wait_for(lambda f: f.t >= last_t, 5.0, "the last pose frame")
        states = _distinct_in_order(observer.states.snapshot(), key=lambda s: s.t)
        poses = _distinct_in_order(observer.poses.snapshot(), key=lambda f: f.t)
    finally:
        observer.close()
        bridge.stop()
    # every recorded row arrived once, in order
    assert [s.t for s in states] == session.time.tolist()
    assert [s.seq for s in states] == sorted(s.seq for s in states)
    expected = [
        (
            int(session.episode[i]),
            session.category("status", i),
            session.category("arm status", i),
            session.category("base status", i),
            session.category("handover status", i),
        )
        for i in range(len(session))
    ]
    assert [(s.episode, s.status, s.arm_status, s.base_status, s.otp) for s in states] == expected
    for row, state in enumerate(states):  # float64 values survive the wire exactly
        assert (
            state.base_x == session.values("base (x)")[row]
            and state.base_theta == session.values("base (theta)")[row]
        )
        assert state.gripper == tuple(session.values(name)[row] for name in GRIPPER)
    assert [f.t for f in poses] == session.time.tolist()
    for row, frame in enumerate(poses):
        if frame.detected:
            assert np.array_equal(frame.keypoints.reshape(-1), session.pose[row])
        else:
            assert not session.pose[row].any()
