"""The stacked trainer on two cores: the fits split into two stacks of about equal time, the second
trained in a forked process that sends each finished fit back as arrays and JSON (never a pickle).

policy.stacked calls `train_in_two` with its one-process trainer; every fit is the same as in one
process (tests/policy/test_stacked_step.py).
"""

from __future__ import annotations

import builtins
import io
import json
import multiprocessing as mp
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np
import torch

from policy.model import HandoverCNN
from policy.train import TrainedClassifier, TrainPreset

if TYPE_CHECKING:  # policy.stacked imports this module
    from policy.stacked import StackJob

STEP_COST_PER_FIT = 0.1  # a stacked step costs ~(1 + 0.1 K) of a one-fit step (dispatch-bound)


def split_for_workers(jobs: Sequence[StackJob], preset: TrainPreset) -> tuple[list[int], list[int]]:
    """Job indices for this process and for a second one. A stack runs as many steps as its longest fit
    (epochs x batches per epoch) at a cost per step of ~(1 + 0.1 K); the fits are ordered by length and
    cut where the slower of the two stacks is fastest, so the longest fits share one stack."""

    def length(job: StackJob) -> int:
        n_train = len(job.labels) - int(round(len(job.labels) * preset.validation_fraction))
        return max(1, -(-n_train // preset.batch_size))

    order = sorted(range(len(jobs)), key=lambda i: (jobs[i].progress is None, -length(jobs[i]), i))

    def cost(group: list[int]) -> float:
        return max((length(jobs[i]) for i in group), default=0) * (1 + STEP_COST_PER_FIT * len(group))

    pinned = sum(1 for j in jobs if j.progress is not None)  # callbacks run here, not in a child
    cuts = range(max(1, pinned), len(order))
    if not cuts:
        return order, []
    cut = min(cuts, key=lambda c: max(cost(order[:c]), cost(order[c:])))
    return sorted(order[:cut]), sorted(order[cut:])


def train_in_two(
    jobs: list[StackJob],
    here: list[int],
    there: list[int],
    preset: TrainPreset,
    progress: bool,
    desc: str,
    on_done: Callable[[int, TrainedClassifier], None] | None,
    train_here: Callable[..., list[TrainedClassifier]],
) -> list[TrainedClassifier]:
    """Jobs `here` trained in this process and `there` in a forked one, each stack by `train_here`
    (policy.stacked's one-process trainer); results in the jobs' order."""
    context = mp.get_context("fork")  # the child reads the jobs' arrays from the parent's memory
    receive, send = context.Pipe(duplex=False)

    def child() -> None:
        try:
            train_here(
                [jobs[i] for i in there],
                preset,
                False,
                desc,
                lambda i, r: send.send_bytes(_encode(there[i], r)),
            )
            send.send_bytes(_DONE)
        except BaseException as exc:  # noqa: BLE001 - reported to the parent, which raises it
            send.send_bytes(_encode_error(exc))

    process = context.Process(target=child, name="stacked-training", daemon=True)
    process.start()
    send.close()
    results: list[TrainedClassifier | None] = [None] * len(jobs)
    child_done = False

    def take(message: bytes) -> None:
        nonlocal child_done
        if message == _DONE:
            child_done = True
            return
        index, trained = _decode(message)  # raises the child's error as training here would have
        results[index] = trained
        if on_done is not None:
            on_done(index, trained)

    def poll() -> None:
        while not child_done and receive.poll():
            take(receive.recv_bytes())

    def done_here(i: int, trained: TrainedClassifier) -> None:
        results[here[i]] = trained
        if on_done is not None:
            on_done(here[i], trained)
        poll()

    mine = [jobs[i] for i in here]
    jobs.clear()  # the child has its own copy; here the second stack's training sets can go
    try:
        train_here(
            mine, preset, progress, f"{desc} (+{len(there)} fits in a second process)", done_here, poll
        )
        while not child_done:
            try:
                take(receive.recv_bytes())
            except EOFError:
                raise RuntimeError(
                    f"stacked training in the second process stopped (exit code {process.exitcode})"
                ) from None
    finally:
        process.join(timeout=5)
        if process.is_alive():
            process.terminate()
    return results  # type: ignore[return-value]


# What the second process sends back: arrays and JSON only (np.load with allow_pickle=False), so the parent
# never unpickles bytes from another process. A frame is a tag byte and its body.
_DONE, _RESULT, _ERROR = b"D", b"R", b"E"


def _encode(index: int, trained: TrainedClassifier) -> bytes:
    """A finished fit: the model's whole state dict, its normalisation and the fit's figures."""
    model = trained.model
    meta = {
        "index": index,
        "shape": [model.num_classes, model.window, model.features],
        "epochs": trained.epochs,
        "best_validation_loss": trained.best_validation_loss,
        "seconds": trained.seconds,
    }
    state = {f"state/{k}": v.detach().cpu().numpy() for k, v in model.state_dict().items()}
    out = io.BytesIO()
    np.savez(
        out,
        meta=np.frombuffer(json.dumps(meta).encode(), np.uint8),
        mean=trained.mean,
        std=trained.std,
        **state,
    )
    return _RESULT + out.getvalue()


def _encode_error(exc: BaseException) -> bytes:
    return _ERROR + json.dumps({"type": type(exc).__name__, "message": str(exc)}).encode()


def _decode(message: bytes) -> tuple[int, TrainedClassifier]:
    tag, body = message[:1], message[1:]
    if tag == _ERROR:
        error = json.loads(body)
        kind = getattr(builtins, error["type"], None)  # a built-in error keeps its type (ValueError, ...)
        if isinstance(kind, type) and issubclass(kind, Exception):
            raise kind(error["message"])
        raise RuntimeError(f"{error['type']}: {error['message']}")
    with np.load(io.BytesIO(body), allow_pickle=False) as arrays:
        meta = json.loads(arrays["meta"].tobytes())
        model = HandoverCNN(*meta["shape"])
        prefix = "state/"
        model.load_state_dict(
            {k[len(prefix) :]: torch.from_numpy(arrays[k]) for k in arrays.files if k.startswith(prefix)}
        )
        trained = TrainedClassifier(
            model.eval(),
            arrays["mean"],
            arrays["std"],
            meta["epochs"],
            meta["best_validation_loss"],
            meta["seconds"],
        )
    return meta["index"], trained
