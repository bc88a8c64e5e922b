"""Cross-validation folds: published layout and no test-fold leakage."""

from __future__ import annotations

import numpy as np
import pytest

from policy.cv import fold_split
from policy.dataset import PolicyData
from policy.folds import episode_fifth, participant_fold_of_session
from policy.labels import CLASSIFIERS, LEFT, RIGHT
from tests.policy.fake_sessions import make_session, make_sessions


def test_participant_folds_are_4_of_20_sessions_in_file_order():
    fold = participant_fold_of_session(20)
    assert fold.tolist() == [n for n in range(5) for _ in range(4)]


def test_participant_cv_needs_five_sessions():
    with pytest.raises(ValueError, match="at least 5 sessions"):
        participant_fold_of_session(3)


def test_episode_fifths_split_each_participants_episodes_in_order():
    data = PolicyData.from_sessions([make_session("a", 10), make_session("b", 5, seed=1)])
    samples = data.samples["otp"]
    fifth = episode_fifth(samples, data.session_episodes)
    for s, per_fifth in ((0, 2), (1, 1)):
        at = samples.session == s
        for n in range(5):
            episodes = set(samples.episode[at & (fifth == n)].tolist())
            assert episodes == set(range(n * per_fifth, (n + 1) * per_fifth))


@pytest.fixture(scope="module")
def data() -> PolicyData:
    return PolicyData.from_sessions(make_sessions(5, episodes=5))


@pytest.mark.parametrize("classifier", CLASSIFIERS)
def test_participant_folds_test_on_unseen_participants(data, classifier):
    for fold in range(5):
        train, test = fold_split(data, classifier, "participant", fold)
        assert set(test.session.tolist()) == {fold}
        assert fold not in set(train.session.tolist())
        assert len(train) + len(test) == len(data.samples[classifier])


@pytest.mark.parametrize("classifier", CLASSIFIERS)
def test_episode_folds_test_on_unseen_episodes_of_every_participant(data, classifier):
    for fold in range(5):
        train, test = fold_split(data, classifier, "episode", fold)
        test_keys = set(zip(test.session.tolist(), test.episode.tolist()))
        train_keys = set(zip(train.session.tolist(), train.episode.tolist()))
        assert test_keys and test_keys.isdisjoint(train_keys)
        assert {s for s, _ in test_keys} == set(range(5))


def test_only_the_training_set_is_over_sampled(data):
    rng = np.random.default_rng(0)
    train, test = fold_split(data, "otp", "participant", 0)
    x_test, y_test = data.arrays("otp", test, rng, training=False)
    assert len(y_test) == len(test) and y_test.tolist() == test.label.tolist()
    x_train, y_train = data.arrays("otp", train, rng, training=True)
    n_left = int(np.sum(train.label == LEFT))
    n_right = int(np.sum(train.label == RIGHT))
    assert np.bincount(y_train, minlength=3)[[LEFT, RIGHT]].tolist() == [2 * n_left, n_right + 2 * n_left]
