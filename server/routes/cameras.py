"""Cameras: the newest frame of each of a robot's cameras (JPEG), with its stamp and age in headers."""

import time

from fastapi import APIRouter, HTTPException, Response
from pydantic import BaseModel

from server.deps import AnyRole, RobotId, RuntimeDep

router = APIRouter(prefix="/robots", tags=["cameras"])


class CameraView(BaseModel):
    camera: str
    seq: int
    stamp: float  # robot wall clock at capture, s since the Unix epoch
    age_s: float  # server wall clock now - stamp
    width: int
    height: int
    bytes: int
    url: str  # where the newest JPEG is


@router.get("/{robot_id}/cameras", response_model=list[CameraView])
async def list_cameras(robot_id: RobotId, runtime: RuntimeDep, principal: AnyRole) -> list[CameraView]:
    now = time.time()
    return [
        CameraView(
            camera=f.camera,
            seq=f.seq,
            stamp=f.stamp,
            age_s=round(now - f.stamp, 3),
            width=f.width,
            height=f.height,
            bytes=len(f.data),
            url=f"/api/robots/{robot_id}/cameras/{f.camera}.jpg",
        )
        for f in (stored.frame for stored in runtime.cameras.cameras(robot_id))
    ]


@router.get(
    "/{robot_id}/cameras/{camera}.jpg",
    response_class=Response,
    responses={200: {"content": {"image/jpeg": {}}, "description": "the newest frame"}},
)
async def camera_frame(robot_id: RobotId, camera: str, runtime: RuntimeDep, principal: AnyRole) -> Response:
    """The newest JPEG; `X-Frame-Stamp` (robot clock), `X-Frame-Seq`, `X-Frame-Age` (s, server clock - stamp)."""
    stored = runtime.cameras.get(robot_id, camera)
    if stored is None:
        raise HTTPException(404, f"robot {robot_id!r} has sent no frame of a camera {camera!r}")
    frame = stored.frame
    headers = {
        "X-Frame-Stamp": f"{frame.stamp:.6f}",
        "X-Frame-Seq": str(frame.seq),
        "X-Frame-Age": f"{time.time() - frame.stamp:.3f}",
        "X-Frame-Size": f"{frame.width}x{frame.height}",
    }
    return Response(frame.data, media_type="image/jpeg", headers=headers)
