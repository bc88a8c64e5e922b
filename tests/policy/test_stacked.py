"""The stacked trainer gives each fit what `train_classifier` gives it alone (up to float rounding).

Not bit-exact: a stacked layer is one `torch.baddbmm` over the model axis and batch norm runs
on a wider (rows, K * channels) input, which sum in a different order than `nn.Linear` and a
one-model batch norm; the differences are ~1e-7 per step. Adam is elementwise and bit-exact.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from policy.cv import cross_validate
from policy.dataset import PolicyData
from policy.model import HandoverCNN
from policy.report import report_json
from policy.stacked import StackJob, prefers_stacking, train_stacked
from policy.stacked_model import FlatAdam, StackedCNN, forward, forward_backward
from policy.train import TrainPreset, preset_named, train_classifier
from tests.policy.fake_sessions import make_sessions

TOLERANCE = 1e-5
SMALL_BATCH = TrainPreset("small-batch", learning_rate=3e-3, batch_size=8, max_epochs=4, patience=2)
# For checks of what reaches a trainer on nearly degenerate data (see the bundle test below).
WIRING = TrainPreset("wiring", learning_rate=0.0, batch_size=8, max_epochs=1, patience=2)


def _cue_data(n: int, num_classes: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    labels = rng.integers(0, num_classes, n)
    x = rng.normal(0, 1, size=(n, 5, 100)).astype(np.float32)
    x[:, :, 61] += 0.7 * labels[:, None]
    return x, labels


def _assert_same_fit(stacked, alone, windows):
    assert stacked.epochs == alone.epochs
    assert stacked.best_validation_loss == pytest.approx(alone.best_validation_loss, abs=TOLERANCE)
    a, b = stacked.model.weights(), alone.model.weights()
    assert a.keys() == b.keys()
    for key in a:
        assert a[key].shape == b[key].shape, key
        assert np.allclose(a[key], b[key], atol=TOLERANCE, rtol=0), (key, np.abs(a[key] - b[key]).max())
    assert np.allclose(stacked.probabilities(windows), alone.probabilities(windows), atol=TOLERANCE, rtol=0)
    assert np.array_equal(stacked.mean, alone.mean) and np.array_equal(stacked.std, alone.std)


def test_each_stacked_fit_equals_training_it_alone():
    # Sizes give last batches of 5, 6 and 1 (skipped) samples and, for 7 samples, no validation
    # split (early stopping on the training loss); binary and 3-class fits share the stack.
    specs = [(121, 2, 11), (60, 3, 12), (19, 2, 13), (7, 3, 14)]
    jobs = [StackJob(*_cue_data(n, c, s), num_classes=c, seed=s) for n, c, s in specs]
    results = train_stacked(jobs, SMALL_BATCH)
    for job, stacked in zip(jobs, results):
        alone = train_classifier(job.windows, job.labels, job.num_classes, SMALL_BATCH, seed=job.seed)
        assert stacked.model.num_classes == job.num_classes
        _assert_same_fit(stacked, alone, job.windows)


def test_early_stopping_is_per_fit_and_matches_train_classifier():
    preset = TrainPreset("stopping", learning_rate=2e-2, batch_size=8, max_epochs=12, patience=2)
    rng = np.random.default_rng(5)
    noise = rng.normal(size=(90, 5, 100)).astype(np.float32), rng.integers(0, 2, 90)  # overfits at once
    jobs = [StackJob(*noise, num_classes=2, seed=1), StackJob(*_cue_data(150, 3, 2), num_classes=3, seed=2)]
    losses: list[list[float]] = [[], []]
    for job, seen in zip(jobs, losses):
        job.progress = lambda epoch, train, val, seen=seen: seen.append(val)
    results = train_stacked(jobs, preset)
    alone = [train_classifier(j.windows, j.labels, j.num_classes, preset, seed=j.seed) for j in jobs]
    assert [r.epochs for r in results] == [a.epochs for a in alone]
    assert results[0].epochs < preset.max_epochs  # the noise fit stopped early while the other went on
    assert results[0].epochs != results[1].epochs
    assert [len(s) for s in losses] == [r.epochs for r in results]
    for job, stacked, single in zip(jobs, results, alone):
        _assert_same_fit(stacked, single, job.windows)


def test_stacked_training_is_deterministic():
    jobs = [
        StackJob(*_cue_data(50, 2, 1), num_classes=2, seed=3),
        StackJob(*_cue_data(40, 3, 2), num_classes=3, seed=4),
    ]
    preset = TrainPreset("p", 3e-3, 8, 2, 2)
    first, second = train_stacked(jobs, preset), train_stacked(jobs, preset)
    for a, b in zip(first, second):
        for key, value in a.model.weights().items():
            assert np.array_equal(value, b.model.weights()[key]), key


def test_padded_logit_gets_no_gradient_and_its_weights_never_move():
    torch.manual_seed(0)
    stack = StackedCNN.from_models([HandoverCNN(2), HandoverCNN(3)], torch.device("cpu"))
    before, learner = (stack.params["out.weight"][row, :, 2].clone() for row in (0, 1))
    optimiser = FlatAdam(stack, lr=1e-2)
    x, y = torch.randn(2, 8, 5, 100), torch.stack([torch.randint(0, 2, (8,)), torch.randint(0, 3, (8,))])
    for _ in range(5):
        forward_backward(stack.params, stack.buffers, x, y, stack.flat.grad)
        assert torch.all(stack.grads["out.weight"][0, :, 2] == 0)
        assert torch.all(stack.grads["out.bias"][0, :, 2] == 0)
        optimiser.step()
    assert torch.equal(stack.params["out.weight"][0, :, 2], before)
    assert torch.any(stack.params["out.weight"][1, :, 2] != learner)  # the 3-class row did learn


def test_stacking_and_unstacking_round_trips_a_model():
    torch.manual_seed(1)
    model = HandoverCNN(2).eval()
    stack = StackedCNN.from_models([HandoverCNN(3), model], torch.device("cpu"))
    back = stack.model(1)
    for key, value in model.weights().items():
        assert np.array_equal(value, back.weights()[key]), key
    x = torch.randn(6, 5, 100)
    params, buffers = stack.row_view(1)
    with torch.no_grad():
        stacked_logits = forward(params, buffers, x.unsqueeze(0), training=False)[0, :, :2]
        assert torch.allclose(stacked_logits, model(x), atol=1e-5)


@pytest.mark.slow
def test_cv_uses_the_stacked_trainer_for_the_paper_preset_with_the_same_figures():
    assert prefers_stacking(preset_named("paper")) and not prefers_stacking(preset_named("fast"))
    data = PolicyData.from_sessions(make_sessions(5, episodes=2))
    # Learning rate 0 (see WIRING): the folds, samples and seeds reaching each trainer must match;
    # probabilities then agree to float32 rounding, so no test window can change side.
    args = dict(classifiers=["transfer_start", "otp"], folds=[0, 3], progress=False, threads=1)
    stacked = cross_validate(data, "participant", WIRING, stacked=True, **args)
    separate = cross_validate(data, "participant", WIRING, stacked=False, **args)
    for classifier in ("transfer_start", "otp"):
        a, b = stacked.scores[classifier], separate.scores[classifier]
        assert a.fold_epochs == b.fold_epochs and a.fold_test_sizes == b.fold_test_sizes
        assert a.fold_accuracies == b.fold_accuracies
    assert stacked.otp_fifth_total == separate.otp_fifth_total


def test_cv_command_trainer_flag_selects_the_trainer(tmp_path, monkeypatch):
    # Which trainer ran is what the flag decides; that both trainers fit alike is checked above on
    # well-conditioned data (on these degenerate sessions fast-preset figures differ by CPU).
    import policy.cv
    from policy.fact_csv import write_fact_csv
    from server.cli import main

    stacks: list[int] = []

    def counting_train_stacked(jobs, *args, **kwargs):
        jobs = list(jobs)
        stacks.append(len(jobs))
        return train_stacked(jobs, *args, **kwargs)

    monkeypatch.setattr(policy.cv, "train_stacked", counting_train_stacked)
    for session in make_sessions(5, episodes=2):
        write_fact_csv(session, tmp_path / f"{session.name}.csv")
    reports = {}
    for trainer in ("stacked", "separate"):
        out = tmp_path / f"{trainer}.json"
        args = ["cv", str(tmp_path), "--by", "both", "--classifier", "transfer_complete", "--fold", "1"]
        args += ["--trainer", trainer, "--quiet", "--threads", "1", "--json", str(out)]
        stacks_before = len(stacks)
        assert main(args) == 0
        assert len(stacks) - stacks_before == (1 if trainer == "stacked" else 0), trainer
        reports[trainer] = json.loads(out.read_text())
    assert stacks == [2]  # one stack of both schemes' fold-1 fits
    for scheme in ("episode", "participant"):
        a, b = (
            reports["stacked"]["transfer_complete"][scheme],
            reports["separate"]["transfer_complete"][scheme],
        )
        assert a["fold_test_sizes"] == b["fold_test_sizes"]
        assert 0.0 <= a["mean_accuracy"] <= 1.0 and 0.0 <= b["mean_accuracy"] <= 1.0


def test_train_bundle_with_the_stacked_trainer_matches_fit_by_fit_training(tmp_path):
    # The hand-built sessions are nearly degenerate: parameters whose gradient is ~0 get an Adam
    # first step of +-lr whose sign is float rounding, so trained weights may differ by ~lr on
    # another CPU. What must hold everywhere is the wiring: the same windows, labels, seeds,
    # normalisation and batches reach both trainers. At learning rate 0 Adam leaves every weight
    # exactly at its seeded initial value; only batch norm's running statistics (sums over the
    # same batches in another order) may differ by float32 rounding.
    from policy.bundle import load_bundle
    from policy.fit import train_bundle

    data = PolicyData.from_sessions(make_sessions(4, episodes=2))
    bundles = {
        stacked: load_bundle(
            train_bundle(data, tmp_path / str(stacked), WIRING, progress=False, stacked=stacked).path
        )
        for stacked in (True, False)
    }
    assert (
        bundles[True].weights.keys()
        == bundles[False].weights.keys()
        == set(bundles[True].manifest.classifiers)
    )
    for classifier, entry in bundles[True].manifest.classifiers.items():
        assert entry.epochs == bundles[False].manifest.classifiers[classifier].epochs == 1
        stacked_weights, alone_weights = (bundles[s].weights[classifier] for s in (True, False))
        assert stacked_weights.keys() == alone_weights.keys()
        for key, value in stacked_weights.items():
            if _is_running_statistic(key):
                assert np.allclose(value, alone_weights[key], rtol=1e-5, atol=1e-6), (classifier, key)
            else:
                assert np.array_equal(value, alone_weights[key]), (classifier, key)
        windows, _ = data.arrays(
            classifier, data.samples[classifier], np.random.default_rng(1), training=False
        )
        stacked, alone = (bundles[s].numpy_models[classifier].probabilities(windows) for s in (True, False))
        assert np.allclose(stacked, alone, atol=1e-5, rtol=0), classifier


def _is_running_statistic(key: str) -> bool:
    return key.endswith(("running_mean", "running_var", "num_batches_tracked"))


def test_on_done_reports_each_fit_as_it_finishes():
    jobs = [StackJob(*_cue_data(200, 2, seed), num_classes=2, seed=seed) for seed in range(3)]
    preset = TrainPreset("uneven", learning_rate=3e-3, batch_size=8, max_epochs=3, patience=1)
    seen: list[int] = []
    train_stacked(jobs, preset, on_done=lambda index, trained: seen.append(index))
    assert sorted(seen) == [0, 1, 2]


@pytest.mark.slow
@pytest.mark.parametrize("trainer", ["stacked", "separate"])
def test_partial_reports_keep_finished_fits_and_go_when_the_run_ends(trainer):
    data = PolicyData.from_sessions(make_sessions(5, episodes=2))
    preset = TrainPreset("small-batch", learning_rate=3e-3, batch_size=8, max_epochs=2, patience=2)
    snapshots = []

    def keep(results):
        snapshots.append({c: (list(s.folds), list(s.fold_accuracies)) for c, s in results[0].scores.items()})
        json.dumps(
            report_json(results), allow_nan=False
        )  # a classifier with no finished fold is left out, not NaN

    final = cross_validate(
        data,
        "participant",
        preset,
        classifiers=["transfer_start", "otp"],
        folds=[0, 3],
        progress=False,
        threads=1,
        stacked=trainer == "stacked",
        on_partial=keep,
    )
    assert len(snapshots) == 3  # after each of the 4 fits but the last
    done = [sum(len(folds) for folds, _ in snap.values()) for snap in snapshots]
    assert done == [1, 2, 3]
    for snap in snapshots:  # a partial figure is the final figure of that fit, listed in fold order
        for classifier, (folds, accuracies) in snap.items():
            assert folds == sorted(folds)
            final_by_fold = dict(
                zip(final.scores[classifier].folds, final.scores[classifier].fold_accuracies)
            )
            assert all(final_by_fold[f] == a for f, a in zip(folds, accuracies))


def test_cv_command_writes_partial_reports_beside_the_final_ones_and_removes_them(tmp_path, monkeypatch):
    import policy.report
    from policy.fact_csv import write_fact_csv
    from server.cli import main

    for session in make_sessions(5, episodes=2):
        write_fact_csv(session, tmp_path / f"{session.name}.csv")
    out, report = tmp_path / "out" / "cv.json", tmp_path / "out" / "cv.md"
    args = [
        "cv",
        str(tmp_path),
        "--by",
        "participant",
        "--classifier",
        "transfer_complete",
        "--fold",
        "1",
        "--fold",
        "2",
        "--trainer",
        "stacked",
        "--quiet",
        "--threads",
        "1",
        "--json",
        str(out),
        "--report",
        str(report),
    ]
    with pytest.raises(SystemExit, match="folder .*out does not exist"):
        main(args)  # refused before any training
    out.parent.mkdir()
    written = []
    real_write = policy.report.write_reports

    def spy(results, json_path, markdown_path, command, partial=None):
        real_write(results, json_path, markdown_path, command, partial)
        if partial is not None:
            written.append((json.loads(json_path.read_text()), markdown_path.read_text()))

    monkeypatch.setattr(policy.report, "write_reports", spy)
    assert main(args) == 0
    assert len(written) == 1
    partial_json, partial_md = written[0]
    assert (
        partial_json["partial"] == "1 of 2 fits done"
        and len(partial_json["transfer_complete"]["participant"]["folds"]) == 1
    )
    assert partial_md.startswith("**Partial report of an unfinished run: 1 of 2 fits done.**")
    assert sorted(p.name for p in out.parent.iterdir()) == ["cv.json", "cv.md"]
    assert "partial" not in json.loads(out.read_text())


def test_the_cv_stacks_every_preset_when_it_has_two_processes_and_train_only_small_batches(monkeypatch):
    import threading

    import policy.stacked as stacked

    fast, paper = preset_named("fast"), preset_named("paper")
    monkeypatch.setattr(stacked.os, "cpu_count", lambda: 2)
    assert stacked.cv_prefers_stacking(fast) and stacked.cv_prefers_stacking(paper)
    assert not prefers_stacking(fast) and prefers_stacking(paper)  # train_bundle's default
    seen: list[bool] = []
    thread = threading.Thread(target=lambda: seen.append(stacked.cv_prefers_stacking(fast)))
    thread.start()
    thread.join()
    assert seen == [False]  # one process from a worker thread: fold by fold
    monkeypatch.setattr(stacked.os, "cpu_count", lambda: 1)
    assert not stacked.cv_prefers_stacking(fast) and stacked.cv_prefers_stacking(paper)
