"""Model versions: the registered ones, switching a robot's model live (hot swap), retraining jobs."""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter
from fastapi.concurrency import run_in_threadpool

from policy.bundle import MANIFEST_FILE, WEIGHTS_FILE, BundleError
from server.api_models import ModelSwapIn, ModelVersionIn, ModelView, PolicyView, RetrainIn, RetrainJobView
from server.control import ActionError
from server.deps import AnyRole, JobId, Operator, RobotId, RuntimeDep
from server.hot_swap import HotSwapError, ensure_swappable, load_for_swap
from server.model_store import model_views, registered_path

router = APIRouter(tags=["models"])


@router.get("/models", response_model=list[ModelView])
async def list_models(runtime: RuntimeDep, principal: AnyRole) -> list[ModelView]:
    running: dict[str, list[str]] = {}
    for robot_id, live in runtime.lives.items():
        if live.model_version:
            running.setdefault(live.model_version, []).append(robot_id)
    default = runtime.policies.model_version if runtime.policies else None
    return runtime.read(lambda s: model_views(s, running, default))


@router.put("/robots/{robot_id}/model", response_model=PolicyView)
async def set_model(
    robot_id: RobotId, body: ModelSwapIn, runtime: RuntimeDep, principal: Operator
) -> PolicyView:
    live = runtime.live(robot_id)
    live.refuse_if_latched("switching the model")  # latched means latched: 409 before anything else
    try:
        ensure_swappable(live)  # 409 before any file is read
    except HotSwapError as exc:
        raise ActionError(409, str(exc)) from None
    version = body.version if isinstance(body, ModelVersionIn) else None
    path = runtime.read(lambda s: registered_path(s, version)) if version else Path(body.path)
    if not all((path / name).is_file() for name in (MANIFEST_FILE, WEIGHTS_FILE)):
        raise ActionError(
            404, f"no model bundle at {path} on the server (needs {MANIFEST_FILE} and {WEIGHTS_FILE})"
        )
    try:
        bundle = await run_in_threadpool(load_for_swap, path)  # npz + hash checks: off the event loop
    except BundleError as exc:
        raise ActionError(422, f"cannot use that model: {exc}") from None
    if version and bundle.version != version:
        raise ActionError(409, f"{path} now holds version {bundle.version}, not the registered {version}")
    from server.training_data import register_model

    await runtime.recorder.durable(lambda s: register_model(s, bundle))  # a no-op if already registered
    return await live.set_model(principal.client_id, bundle)


@router.post("/models/retrain", response_model=RetrainJobView, status_code=202)
async def start_retrain(body: RetrainIn, runtime: RuntimeDep, principal: Operator) -> RetrainJobView:
    base_version = body.base or runtime.deployed_model_version()
    base_path = runtime.read(lambda s: registered_path(s, base_version)) if base_version else None
    return runtime.retrain_jobs.start(body, base_version, base_path).view()


@router.get("/models/retrain", response_model=list[RetrainJobView])
async def list_retrain_jobs(runtime: RuntimeDep, principal: AnyRole) -> list[RetrainJobView]:
    return [
        job.view()
        for job in sorted(runtime.retrain_jobs.jobs.values(), key=lambda j: j.created_at, reverse=True)
    ]


@router.get("/models/retrain/{job_id}", response_model=RetrainJobView)
async def get_retrain_job(job_id: JobId, runtime: RuntimeDep, principal: AnyRole) -> RetrainJobView:
    return runtime.retrain_jobs.get(job_id).view()
