"""Robots: state, autonomy mode and arming, control lease, e-stop, primitive controls, manual primitives, veto.

Every state change goes through `server.actions.act` (the same function the WebSocket's action messages call)."""

from fastapi import APIRouter

from server.actions import ReleaseLeaseAction, SetPolicyAction, act
from server.api_models import (
    ActionResult,
    ControlIn,
    ControlMsg,
    EstopMsg,
    EstopResetMsg,
    LeaseIn,
    LeaseMsg,
    LeaseView,
    ManualMsg,
    ManualPrimitiveIn,
    ModeIn,
    PolicySettingsIn,
    PolicyView,
    RobotView,
    SetModeMsg,
    VetoMsg,
)
from server.api_models.ws_client import ArmMsg
from server.deps import AnyRole, RobotId, RuntimeDep, may

router = APIRouter(prefix="/robots", tags=["robots"])


@router.get("", response_model=list[RobotView])
async def list_robots(runtime: RuntimeDep, principal: AnyRole) -> list[RobotView]:
    return [live.view() for _, live in sorted(runtime.lives.items())]


@router.get("/{robot_id}", response_model=RobotView)
async def get_robot(robot_id: RobotId, runtime: RuntimeDep, principal: AnyRole) -> RobotView:
    return runtime.live(robot_id).view()


@router.put("/{robot_id}/mode", response_model=RobotView)
async def set_mode(
    robot_id: RobotId, body: ModeIn, runtime: RuntimeDep, principal: may("set_mode")
) -> RobotView:
    await act(runtime, principal, SetModeMsg(robot_id=robot_id, mode=body.mode))
    return runtime.live(robot_id).view()


@router.post("/{robot_id}/arm", response_model=RobotView)
async def arm(robot_id: RobotId, runtime: RuntimeDep, principal: may("arm")) -> RobotView:
    """Auto mode acts only once armed: the operator says the participant is ready (recorded)."""
    await act(runtime, principal, ArmMsg(robot_id=robot_id, armed=True))
    return runtime.live(robot_id).view()


@router.delete("/{robot_id}/arm", response_model=RobotView)
async def disarm(robot_id: RobotId, runtime: RuntimeDep, principal: may("arm")) -> RobotView:
    await act(runtime, principal, ArmMsg(robot_id=robot_id, armed=False))
    return runtime.live(robot_id).view()


@router.get("/{robot_id}/policy", response_model=PolicyView)
async def get_policy(robot_id: RobotId, runtime: RuntimeDep, principal: AnyRole) -> PolicyView:
    return runtime.live(robot_id).policy_view()


@router.put("/{robot_id}/policy", response_model=PolicyView)
async def set_policy(
    robot_id: RobotId, body: PolicySettingsIn, runtime: RuntimeDep, principal: may("set_policy")
) -> PolicyView:
    action = SetPolicyAction(robot_id=robot_id, thresholds=body.thresholds, vote_window_s=body.vote_window_s)
    await act(runtime, principal, action)
    return runtime.live(robot_id).policy_view()


@router.post("/{robot_id}/lease", response_model=LeaseView)
async def take_lease(
    robot_id: RobotId, body: LeaseIn, runtime: RuntimeDep, principal: may("lease")
) -> LeaseView:
    await act(runtime, principal, LeaseMsg(robot_id=robot_id, take_over=body.take_over))
    return runtime.live(robot_id).lease.view()


@router.delete("/{robot_id}/lease", response_model=LeaseView)
async def release_lease(robot_id: RobotId, runtime: RuntimeDep, principal: may("release_lease")) -> LeaseView:
    await act(runtime, principal, ReleaseLeaseAction(robot_id=robot_id))
    return runtime.live(robot_id).lease.view()


@router.post("/{robot_id}/estop", response_model=ActionResult)
async def estop(robot_id: RobotId, runtime: RuntimeDep, principal: may("estop")) -> ActionResult:
    return await act(runtime, principal, EstopMsg(robot_id=robot_id))


@router.post("/{robot_id}/estop/reset", response_model=ActionResult)
async def estop_reset(robot_id: RobotId, runtime: RuntimeDep, principal: may("estop_reset")) -> ActionResult:
    return await act(runtime, principal, EstopResetMsg(robot_id=robot_id))


@router.post("/{robot_id}/control", response_model=ActionResult)
async def control(
    robot_id: RobotId, body: ControlIn, runtime: RuntimeDep, principal: may("control")
) -> ActionResult:
    return await act(runtime, principal, ControlMsg(robot_id=robot_id, control=body.control))


@router.post("/{robot_id}/primitive", response_model=ActionResult)
async def manual_primitive(
    robot_id: RobotId, body: ManualPrimitiveIn, runtime: RuntimeDep, principal: may("manual")
) -> ActionResult:
    return await act(runtime, principal, ManualMsg(robot_id=robot_id, primitive=body.primitive, otp=body.otp))


@router.post("/{robot_id}/veto", response_model=ActionResult)
async def veto(robot_id: RobotId, runtime: RuntimeDep, principal: may("veto")) -> ActionResult:
    return await act(runtime, principal, VetoMsg(robot_id=robot_id))
