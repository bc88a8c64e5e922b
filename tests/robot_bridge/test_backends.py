"""The replay and sim backends behind the `RobotBackend` interface (real sim world, real FACT file)."""

from __future__ import annotations

import numpy as np
import pytest

from policy.fact_csv import write_fact_csv
from policy.fact_schema import Otp, Status
from policy.vocabulary import Control, Primitive
from robot_bridge.backend import BackendRefusal, RobotBackend
from robot_bridge.protocol import RefusalReason, new_command
from robot_bridge.replay_backend import ReplayBackend
from robot_bridge.runtime import RobotRuntime
from tests.conftest import make_fact_session


@pytest.fixture
def replay(tmp_path) -> ReplayBackend:
    path = tmp_path / "p1.csv"
    write_fact_csv(make_fact_session(rows=140, episodes=2), path)
    return ReplayBackend.from_file(path)


def test_replay_starts_paused_and_plays_recorded_rows_exactly(replay):
    session = replay.session
    replay.step(5.0)
    assert replay.row == 0 and replay.state().held
    replay.resume()
    replay.step(3.05)
    row = replay.row
    assert row == 30
    state = replay.state()
    assert state.t == session.time[row] and state.episode == session.episode[row]
    assert state.status is session.category("status", row)
    assert state.base_theta == session.values("base (theta)")[row]
    assert np.array_equal(replay.pose().reshape(-1), session.pose[row])


def test_replay_reports_no_pose_before_the_first_pose_message(replay):
    assert replay.pose() is None  # rows 0-4 hold zeros in the fixture session


def test_replay_hold_pauses_and_stops_at_the_last_row(replay):
    replay.resume()
    replay.step(1.0)
    replay.hold()
    replay.step(1.0)
    assert replay.row == 10
    replay.resume()
    replay.step(100.0)
    assert replay.finished and replay.row == len(replay.session) - 1


def test_replay_refuses_primitives_as_unsupported(replay):
    runtime = RobotRuntime(replay, "r")
    ack = runtime.handle_command(
        new_command(Primitive.APPROACH, sender="s", seq=1, command_id="c", otp=Otp.LEFT)
    )
    assert ack.reason is RefusalReason.UNSUPPORTED
    with pytest.raises(BackendRefusal):
        replay.reverse()


def test_replay_of_an_empty_session_is_a_clear_error(tmp_path):
    from policy.fact_session import FactSession

    with pytest.raises(ValueError, match="no rows"):
        ReplayBackend(FactSession.empty("empty", 0))


# ---------------------------------------------------------------- sim


@pytest.fixture
def sim() -> RobotBackend:
    from robot_bridge.sim.backend import SimBackend

    return SimBackend.create(seed=2)


def test_sim_approach_drives_to_the_participant(sim):
    start = sim.state()
    sim.execute(Primitive.APPROACH, Otp.RIGHT)
    sim.step(2.0)
    mid = sim.state()
    assert mid.moving and mid.primitive is Primitive.APPROACH and 0 < mid.progress < 1
    sim.step(6.0)
    end = sim.state()
    assert end.primitive is None and end.otp is Otp.RIGHT and end.status is Status.TO_PARTICIPANT
    assert end.base_x < start.base_x - 1.0  # drove along -x toward the participant
    keypoints = sim.pose()
    assert keypoints is not None and keypoints.shape == (25, 4)


def test_sim_hold_freezes_and_resume_continues(sim):
    sim.execute(Primitive.APPROACH, Otp.MIDDLE)
    sim.step(1.0)
    sim.hold()
    frozen = sim.state()
    sim.step(1.0)
    assert sim.state().held and sim.state().base_x == frozen.base_x
    sim.resume()
    sim.step(0.5)
    assert sim.state().base_x != frozen.base_x


def test_sim_refusal_is_a_backend_refusal_with_the_reason(sim):
    with pytest.raises(BackendRefusal) as info:
        sim.execute(Primitive.REACH, Otp.MIDDLE)
    assert "REACH" in info.value.reason


def test_sim_estop_through_the_runtime_latches(sim):
    runtime = RobotRuntime(sim, "r")
    seq = iter(range(1, 100))

    def send(action, otp=None):
        return runtime.handle_command(new_command(action, sender="s", seq=next(seq), command_id="c", otp=otp))

    assert send(Primitive.APPROACH, Otp.LEFT).accepted
    runtime.tick(1.0)
    assert send(Control.ESTOP).accepted
    x = sim.state().base_x
    runtime.tick(1.0)
    assert sim.state().base_x == x
    assert send(Control.RESUME).reason is RefusalReason.ESTOP_LATCHED
    assert send(Control.RESET).accepted


def test_replay_samples_hand_out_every_played_row_once(replay):
    assert [s.t for s, _ in replay.samples()] == [0.0]  # paused: the current row
    replay.resume()
    replay.step(1.0)
    rows = [s.t for s, _ in replay.samples()]
    assert rows == [float(t) for t in replay.session.time[1:11]]
    assert [s.t for s, _ in replay.samples()] == [
        float(replay.session.time[10])
    ]  # nothing new: current again
    replay.step(0.25)
    states = replay.samples()
    assert [s.t for s, _ in states] == [float(t) for t in replay.session.time[11:13]]
    assert np.array_equal(states[-1][1].reshape(-1), replay.session.pose[12])
