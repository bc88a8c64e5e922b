"""Key times, samples, balancing, over-sampling and mirroring on hand-built sessions."""

from __future__ import annotations

import numpy as np
import pytest

from policy.fact_schema import ArmStatus, BaseStatus, Otp, Status
from policy.fact_session import FactSession
from policy.keypoints import KEYPOINT_INDEX, MIRROR_PERMUTATION
from policy.labels import (
    GO,
    LEFT,
    MIDDLE,
    RIGHT,
    WAIT,
    balance,
    build_samples,
    key_times,
    mirror_windows,
    oversample_otp,
    session_samples,
    windows,
)
from tests.policy.fake_sessions import (
    LEAD_IN_ROWS,
    TRANSFER_COMPLETE_OFFSET,
    TRANSFER_START_OFFSET,
    make_session,
)


def _session(status, base, arm) -> FactSession:
    s = FactSession.empty("hand", len(status))
    s.codes("status")[:] = [x.code for x in status]
    s.codes("base status")[:] = [x.code for x in base]
    s.codes("arm status")[:] = [x.code for x in arm]
    return s


def test_key_times_on_a_hand_built_sequence():
    P, H, O = Status.TO_PARTICIPANT, Status.PARTICIPANT_HANDOVER, Status.OPERATOR_HANDOVER  # noqa: E741
    S, T = BaseStatus.STATIONARY, BaseStatus.TO_PARTICIPANT
    st, re, tu = ArmStatus.STATIONARY, ArmStatus.REACHING, ArmStatus.TUCKING
    # row:     0   1   2   3   4   5   6   7   8   9
    status = [O, O, O, P, P, H, H, H, H, H]
    base = [S, S, S, T, T, S, S, S, S, S]
    arm = [re, tu, st, st, st, st, re, re, tu, tu]  # the reach/tuck at storage (rows 0-1) is not a transfer
    k = key_times(_session(status, base, arm))
    assert k.episode_start.tolist() == [3]
    assert k.transfer_start.tolist() == [6]
    assert k.transfer_complete.tolist() == [8]


def test_a_state_already_true_at_row_zero_is_not_a_key_time():
    s = _session([Status.TO_PARTICIPANT] * 3, [BaseStatus.TO_PARTICIPANT] * 3, [ArmStatus.REACHING] * 3)
    k = key_times(s)
    assert len(k.episode_start) == len(k.transfer_start) == 0


def test_positives_are_the_50_steps_before_each_key_time():
    s = make_session("p1", episodes=2)
    starts = key_times(s).episode_start
    samples = session_samples(s, 0, "episode_start")
    pos = samples.row[samples.label == GO]
    expected = np.concatenate([np.arange(k - 50, k) for k in starts])
    assert pos.tolist() == expected.tolist()
    # every other step with a full window is a negative
    assert len(samples) == len(s) - 4
    assert set(samples.row[samples.label == WAIT].tolist()).isdisjoint(expected.tolist())


def test_positives_belong_to_the_episode_they_lead_up_to():
    s = make_session("p1", episodes=3)
    samples = session_samples(s, 0, "episode_start")
    starts = key_times(s).episode_start
    for e, k in enumerate(starts):
        at = (samples.label == GO) & (samples.row < k) & (samples.row >= k - 50)
        assert set(samples.episode[at].tolist()) == {e}


def test_windows_never_cross_a_session_boundary():
    a, b = make_session("a", 1, seed=1), make_session("b", 1, seed=2)
    a.pose[:] = 1.0
    b.pose[:] = 2.0
    samples = build_samples([a, b], "transfer_start")
    assert samples.row.min() >= 4  # the first window ends at the fifth row of its session
    w = windows([a.pose, b.pose], samples)
    for s_index, value in ((0, 1.0), (1, 2.0)):
        assert np.all(w[samples.session == s_index] == value)


def test_windows_are_the_step_and_the_four_before_it():
    s = make_session("a", 1)
    s.pose[:, 0] = np.arange(len(s))
    samples = session_samples(s, 0, "transfer_complete")
    w = windows([s.pose], samples)
    assert w[10, :, 0].tolist() == list(range(samples.row[10] - 4, samples.row[10] + 1))


def test_otp_samples_are_the_5_s_before_episode_and_transfer_starts_with_their_label():
    s = make_session("p1", episodes=2, otps=[Otp.LEFT, Otp.RIGHT])
    samples = session_samples(s, 0, "otp")
    first = LEAD_IN_ROWS
    expected = list(range(first - 50, first)) + list(
        range(first + TRANSFER_START_OFFSET - 50, first + TRANSFER_START_OFFSET)
    )
    assert samples.row[samples.episode == 0].tolist() == expected
    assert set(samples.label[samples.episode == 0].tolist()) == {LEFT}
    assert set(samples.label[samples.episode == 1].tolist()) == {RIGHT}
    assert len(samples) == 4 * 50
    assert TRANSFER_COMPLETE_OFFSET not in samples.row  # transfer complete is not an OTP decision


def test_balance_downsamples_negatives_to_the_number_of_positives_reproducibly():
    s = make_session("p1", episodes=3)
    samples = session_samples(s, 0, "episode_start")
    n_pos = int(np.sum(samples.label == GO))
    a = balance(samples, np.random.default_rng(5))
    b = balance(samples, np.random.default_rng(5))
    c = balance(samples, np.random.default_rng(6))
    assert a.counts(2) == [n_pos, n_pos] == [150, 150]
    assert a.row.tolist() == b.row.tolist()
    assert a.row.tolist() != c.row.tolist()
    assert np.all(np.diff(a.row) > 0)


def _otp_windows(n_left: int, n_middle: int, n_right: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    labels = np.array([LEFT] * n_left + [MIDDLE] * n_middle + [RIGHT] * n_right, np.int64)
    return rng.normal(size=(len(labels), 5, 100)).astype(np.float32), labels


def test_oversampling_doubles_left_then_mirrors_all_left_into_right():
    w, labels = _otp_windows(30, 60, 2)
    out_w, out_labels = oversample_otp(w, labels, np.random.default_rng(0))
    counts = np.bincount(out_labels, minlength=3).tolist()
    assert counts == [60, 60, 2 + 60]
    assert np.array_equal(out_w[: len(w)], w)  # originals first, unchanged
    left_all = out_w[out_labels == LEFT]
    new_right = out_w[len(w) + 30 :]
    assert np.array_equal(new_right, mirror_windows(left_all))


def test_gaussian_left_samples_follow_the_left_feature_statistics():
    w, labels = _otp_windows(2000, 10, 0)
    w[labels == LEFT, :, 7] = 3.0 + 0.5 * w[labels == LEFT, :, 7]
    out_w, out_labels = oversample_otp(w, labels, np.random.default_rng(1))
    drawn = out_w[len(w) : len(w) + 2000]
    assert abs(drawn[:, :, 7].mean() - 3.0) < 0.05
    assert abs(drawn[:, :, 7].std() - 0.5) < 0.05


def test_oversampling_without_left_samples_changes_nothing():
    w, labels = _otp_windows(0, 10, 3)
    out_w, out_labels = oversample_otp(w, labels, np.random.default_rng(0))
    assert out_w is w and out_labels is labels


def test_mirroring_is_an_involution():
    w, _ = _otp_windows(5, 0, 0)
    assert np.array_equal(mirror_windows(mirror_windows(w)), w)


def test_mirroring_swaps_left_and_right_keypoints_and_negates_x():
    frame = np.zeros(100, np.float32)
    lw, rw, nose = KEYPOINT_INDEX["left_wrist"], KEYPOINT_INDEX["right_wrist"], KEYPOINT_INDEX["nose"]
    frame[4 * lw : 4 * lw + 4] = [0.3, 0.2, 0.1, 0.9]
    frame[4 * nose : 4 * nose + 4] = [0.05, -0.4, 0.0, 1.0]
    m = mirror_windows(frame)
    assert m[4 * rw : 4 * rw + 4].tolist() == pytest.approx([-0.3, 0.2, 0.1, 0.9])
    assert m[4 * lw : 4 * lw + 4].tolist() == [0, 0, 0, 0]
    assert m[4 * nose : 4 * nose + 4].tolist() == pytest.approx([-0.05, -0.4, 0.0, 1.0])
    assert MIRROR_PERMUTATION[KEYPOINT_INDEX["mouth_left"]] == KEYPOINT_INDEX["mouth_right"]
