"""The study report over the record: its tables as JSON and its figures as PNG (any role; docs/REPORT.md)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response

from server.api_models.questionnaires import ReportView
from server.control import ActionError
from server.deps import AnyRole, RuntimeDep
from server.report.plots import PLOTS
from server.store import StoreError

router = APIRouter(tags=["report"])
Sessions = Annotated[
    list[str] | None,
    Query(
        max_length=200, description="session ids, ranges (3-7), participant codes or conditions; none = all"
    ),
]
PNG = {200: {"content": {"image/png": {}}, "description": "PNG image"}}


async def _record(runtime, sessions: list[str] | None):
    from server.report.record import load_record

    await runtime.recorder.durable(lambda s: None)  # everything queued so far is in the report
    try:
        return await run_in_threadpool(runtime.read, lambda s: load_record(s, sessions))
    except StoreError as exc:
        raise ActionError(404, str(exc)) from None


@router.get("/report", response_model=ReportView)
async def get_report(runtime: RuntimeDep, principal: AnyRole, sessions: Sessions = None) -> ReportView:
    from server.report.output import report_dict

    record = await _record(runtime, sessions)
    return ReportView(**await run_in_threadpool(report_dict, record))


@router.get("/report/plots/{name}.png", response_class=Response, responses=PNG)
async def get_plot(name: str, runtime: RuntimeDep, principal: AnyRole, sessions: Sessions = None) -> Response:
    from server.report.plots import plot_png

    if name not in PLOTS:
        raise ActionError(404, f"no plot {name!r}; plots: {', '.join(PLOTS)}")
    record = await _record(runtime, sessions)
    return Response(await run_in_threadpool(plot_png, name, record), media_type="image/png")
