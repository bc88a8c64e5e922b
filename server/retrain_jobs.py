"""Model jobs started from the console, in a worker thread: retraining (`policy.retrain.retrain_bundle` on
the study record) and personalisation for one participant (`policy.personalise.personalise_bundle` on
their finished episodes; kind `personalise`).

One job at a time (training takes the CPU the live loop shares). A job reads
the record through its own read connection, trains into a new folder under
the models directory (`models_dir`, default `models/` next to the database),
and the new bundle is registered in `models` by the recorder's writer thread
(with its parent and the sessions it learned from, and a personalised one's
participant). A job never swaps a robot's model: that stays the operator's
`PUT /api/robots/{id}/model`. Any failure - no finished
sessions, no whole episodes, a broken base bundle - ends the job as `failed`
with the reason; nothing escapes to the server. Jobs live in memory: a
restarted server forgets them (their bundles stay registered).
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
import uuid
from concurrent.futures import Future
from dataclasses import dataclass, field, replace
from pathlib import Path

from server.api_models import PersonaliseIn, RetrainIn, RetrainJobView, RetrainState
from server.control import ActionError
from server.store import StoreError

log = logging.getLogger(__name__)
KEEP_JOBS = 20
KIND_NAMES = {"retrain": "retraining", "personalise": "personalisation"}


def job_kind(request: RetrainIn | PersonaliseIn) -> str:
    return "personalise" if isinstance(request, PersonaliseIn) else "retrain"


@dataclass
class RetrainJob:
    job_id: str
    request: RetrainIn | PersonaliseIn
    base_version: str | None
    base_path: Path | None
    out_dir: Path
    created_at: float = field(default_factory=time.time)
    state: RetrainState = RetrainState.QUEUED
    stage: str = "queued"
    progress: float = 0.0
    sessions: list[str] = field(default_factory=list)
    started_at: float | None = None
    finished_at: float | None = None
    new_version: str | None = None
    path: str | None = None
    error: str | None = None

    @property
    def kind(self) -> str:
        return job_kind(self.request)

    @property
    def participant(self) -> str | None:
        return self.request.participant if isinstance(self.request, PersonaliseIn) else None

    @property
    def active(self) -> bool:
        return self.state in (RetrainState.QUEUED, RetrainState.RUNNING)

    def view(self) -> RetrainJobView:
        return RetrainJobView(
            job_id=self.job_id,
            kind=self.kind,
            participant=self.participant,
            state=self.state,
            stage=self.stage,
            progress=round(self.progress, 4),
            request=self.request,
            base_version=self.base_version,
            sessions=list(self.sessions),
            created_at=self.created_at,
            started_at=self.started_at,
            finished_at=self.finished_at,
            new_version=self.new_version,
            path=self.path,
            error=self.error,
        )


def train_job(job: RetrainJob, database: Path, threads: int):
    """The worker thread's part: read the record, label, train, write the bundle (returns it). Raises on failure."""
    from policy.bundle import load_bundle
    from server.model_store import finished_sessions_with_frames
    from server.recorder import read_store
    from server.training_data import decision_logs

    request = job.request
    parent = None
    if job.base_path is not None:
        job.stage = "loading the base model"
        parent = load_bundle(job.base_path)
    job.stage = "reading the study record"
    store = read_store(database)
    try:
        selectors = request.sessions
        if selectors is None:
            finished = finished_sessions_with_frames(store)
            if not finished:
                raise ValueError(
                    f"no finished session with recorded frames in {database}: end a recorded session "
                    "(or import FACT files) first; the open session is still being recorded"
                )
            selectors = [str(i) for i in finished]
        logs = decision_logs(store, selectors)
    finally:
        store.close()
    job.sessions = [log_.name for log_ in logs]
    from policy.retrain import LabelRules, RetrainProgress, retrain_bundle  # torch: only once there is data
    from policy.train import preset_named

    quality = {"GOOD": 1.0, "NEUTRAL": 1.0, "BAD": 1.0 if request.keep_bad else 0.0}
    rules = LabelRules(quality_weight=quality, correction_weight=request.correction_weight)
    preset = preset_named(request.preset)
    if request.max_epochs is not None:
        preset = replace(preset, max_epochs=request.max_epochs)

    def on_progress(p: RetrainProgress) -> None:
        job.progress = p.fraction
        job.stage = f"training {p.classifier} ({p.classifier_index + 1}/{p.classifiers}), epoch {p.epoch}/{p.max_epochs}"

    job.stage = f"labelling {len(logs)} session(s)"
    job.out_dir.parent.mkdir(parents=True, exist_ok=True)
    command = f"POST /api/models/retrain {request.model_dump_json(exclude_defaults=True)} (job {job.job_id})"
    return retrain_bundle(
        logs,
        job.out_dir,
        preset,
        parent=parent,
        rules=rules,
        seed=request.seed,
        command=command,
        progress=False,
        threads=threads,
        on_progress=on_progress,
    )


def personalise_job(job: RetrainJob, database: Path, threads: int):
    """The worker thread's part of a personalisation: the participant's finished episodes -> the adapted bundle."""
    from policy.bundle import load_bundle
    from server.recorder import read_store
    from server.training_data import participant_logs

    request = job.request
    if job.base_path is None:
        raise ValueError("personalisation adapts a model bundle: there is no base version")
    job.stage = "loading the base model"
    base = load_bundle(job.base_path)
    job.stage = "reading the study record"
    store = read_store(database)
    try:
        logs, limits = participant_logs(store, request.participant, request.sessions)
    finally:
        store.close()
    job.sessions = [log_.name for log_ in logs]
    from policy.personalise import PersonaliseConfig, personalise_bundle  # torch: only once there is data

    job.stage = f"adapting to {request.participant} ({len(logs)} session(s))"
    job.out_dir.parent.mkdir(parents=True, exist_ok=True)
    command = (
        f"POST /api/models/personalise {request.model_dump_json(exclude_defaults=True)} (job {job.job_id})"
    )
    config = PersonaliseConfig(threads=threads)
    return personalise_bundle(base, logs, job.out_dir, request.participant, limits, config, command=command)


JOB_FUNCTIONS = {"retrain": train_job, "personalise": personalise_job}


class RetrainJobs:
    """The server's model jobs (retraining, personalisation): start one (409 while another runs), look them up."""

    def __init__(self, database: Path, models_dir: Path, recorder, threads: int = 1):
        self.database, self.models_dir, self.recorder, self.threads = (
            Path(database),
            Path(models_dir),
            recorder,
            threads,
        )
        self.jobs: dict[str, RetrainJob] = {}
        self._tasks: set[asyncio.Task] = set()

    def get(self, job_id: str) -> RetrainJob:
        job = self.jobs.get(job_id)
        if job is None:
            raise ActionError(
                404,
                f"no retraining or personalisation job {job_id!r} (jobs are kept in memory until the server restarts)",
            )
        return job

    def active(self) -> RetrainJob | None:
        return next((j for j in self.jobs.values() if j.active), None)

    def start(
        self, request: RetrainIn | PersonaliseIn, base_version: str | None, base_path: Path | None
    ) -> RetrainJob:
        """Queue a job on the running event loop; returns at once."""
        running = self.active()
        if running is not None:
            raise ActionError(
                409,
                f"{KIND_NAMES[running.kind]} job {running.job_id} is still {running.state.value} ({running.stage}): "
                "one job at a time",
            )
        job_id = uuid.uuid4().hex[:12]
        out_dir = self.models_dir / f"{job_kind(request)}-{time.strftime('%Y%m%d-%H%M%S')}-{job_id}"
        job = RetrainJob(job_id, request, base_version, base_path, out_dir)
        self.jobs[job_id] = job
        for old in [j for j in self.jobs.values() if not j.active][:-KEEP_JOBS]:
            self.jobs.pop(old.job_id, None)
        task = asyncio.get_running_loop().create_task(self._run(job))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return job

    async def _run(self, job: RetrainJob) -> None:
        try:
            await self.recorder.durable(lambda s: None)  # everything recorded so far is in the file it reads
            job.state, job.started_at = RetrainState.RUNNING, time.time()
            bundle = await asyncio.wrap_future(
                _in_daemon_thread(JOB_FUNCTIONS[job.kind], job, self.database, self.threads)
            )
            job.stage, job.progress = "registering", 1.0
            from server.training_data import register_model

            await self.recorder.durable(lambda s: register_model(s, bundle, job.participant))
            job.new_version, job.path = bundle.version, str(bundle.path)
            job.state, job.stage = RetrainState.DONE, f"done: {bundle.version}"
        except Exception as exc:  # every failure ends the job, never the server
            expected = isinstance(exc, (ValueError, OSError, StoreError))  # BundleError is a ValueError
            if not expected:
                log.exception("%s job %s failed", KIND_NAMES[job.kind], job.job_id)
            job.error = str(exc) if expected else f"{type(exc).__name__}: {exc}"
            job.state, job.stage = RetrainState.FAILED, "failed"
        finally:
            job.finished_at = time.time()


def _in_daemon_thread(fn, *args) -> Future:
    """Run `fn(*args)` in a daemon thread (a shutdown does not wait for a half-trained model)."""
    future: Future = Future()

    def work() -> None:
        try:
            future.set_result(fn(*args))
        except BaseException as exc:  # handed to the awaiting coroutine
            future.set_exception(exc)

    threading.Thread(target=work, name="retrain", daemon=True).start()
    return future
