"""Model versions: the registered ones, switching a robot's model live (hot swap), retraining and
personalisation jobs (polled through the same `/models/retrain/{job_id}` routes)."""

from __future__ import annotations

from fastapi import APIRouter

from server.actions import SetModelAction, act
from server.api_models import ModelSwapIn, ModelView, PersonaliseIn, PolicyView, RetrainIn, RetrainJobView
from server.control import ActionError
from server.deps import AnyRole, JobId, Operator, RobotId, RuntimeDep, may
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
    robot_id: RobotId, body: ModelSwapIn, runtime: RuntimeDep, principal: may("set_model")
) -> PolicyView:
    await act(runtime, principal, SetModelAction(robot_id=robot_id, swap=body))  # server.actions: one path
    return runtime.live(robot_id).policy_view()


@router.post("/models/retrain", response_model=RetrainJobView, status_code=202)
async def start_retrain(body: RetrainIn, runtime: RuntimeDep, principal: Operator) -> RetrainJobView:
    base_version = body.base or runtime.deployed_model_version()
    base_path = runtime.read(lambda s: registered_path(s, base_version)) if base_version else None
    return runtime.retrain_jobs.start(body, base_version, base_path).view()


@router.post("/models/personalise", response_model=RetrainJobView, status_code=202)
async def start_personalise(body: PersonaliseIn, runtime: RuntimeDep, principal: Operator) -> RetrainJobView:
    known = runtime.read(
        lambda s: s.db.execute("SELECT 1 FROM participants WHERE code = ?", [body.participant]).fetchone()
    )
    if known is None:
        raise ActionError(404, f"no participant {body.participant!r} in the study record")
    base_version = body.base or runtime.deployed_model_version()
    if base_version is None:
        raise ActionError(409, "personalisation adapts a model bundle: the robots run the scripted policy")
    base_path = runtime.read(lambda s: registered_path(s, base_version))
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
