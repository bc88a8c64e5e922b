"""Robots: state, autonomy mode and arming, control lease, e-stop, primitive controls, manual primitives, veto."""

from fastapi import APIRouter

from robot_bridge.primitives import Control
from server.api_models import (
    ActionResult,
    ControlIn,
    LeaseIn,
    LeaseView,
    ManualPrimitiveIn,
    ModeIn,
    PolicySettingsIn,
    PolicyView,
    RobotView,
)  # fmt: skip
from server.deps import AnyRole, Operator, RobotId, RuntimeDep

router = APIRouter(prefix="/robots", tags=["robots"])


@router.get("", response_model=list[RobotView])
async def list_robots(runtime: RuntimeDep, principal: AnyRole) -> list[RobotView]:
    return [live.view() for _, live in sorted(runtime.lives.items())]


@router.get("/{robot_id}", response_model=RobotView)
async def get_robot(robot_id: RobotId, runtime: RuntimeDep, principal: AnyRole) -> RobotView:
    return runtime.live(robot_id).view()


@router.put("/{robot_id}/mode", response_model=RobotView)
async def set_mode(robot_id: RobotId, body: ModeIn, runtime: RuntimeDep, principal: Operator) -> RobotView:
    live = runtime.live(robot_id)
    await live.set_mode(principal.client_id, body.mode)
    return live.view()


@router.post("/{robot_id}/arm", response_model=RobotView)
async def arm(robot_id: RobotId, runtime: RuntimeDep, principal: Operator) -> RobotView:
    """Auto mode acts only once armed: the operator says the participant is ready (recorded)."""
    live = runtime.live(robot_id)
    await live.arm(principal.client_id)
    return live.view()


@router.delete("/{robot_id}/arm", response_model=RobotView)
async def disarm(robot_id: RobotId, runtime: RuntimeDep, principal: Operator) -> RobotView:
    live = runtime.live(robot_id)
    await live.disarm(principal.client_id)
    return live.view()


@router.get("/{robot_id}/policy", response_model=PolicyView)
async def get_policy(robot_id: RobotId, runtime: RuntimeDep, principal: AnyRole) -> PolicyView:
    return runtime.live(robot_id).policy_view()


@router.put("/{robot_id}/policy", response_model=PolicyView)
async def set_policy(
    robot_id: RobotId, body: PolicySettingsIn, runtime: RuntimeDep, principal: Operator
) -> PolicyView:
    return await runtime.live(robot_id).set_policy(principal.client_id, body.thresholds, body.vote_window_s)


@router.post("/{robot_id}/lease", response_model=LeaseView)
async def take_lease(robot_id: RobotId, body: LeaseIn, runtime: RuntimeDep, principal: Operator) -> LeaseView:
    live = runtime.live(robot_id)
    await live.acquire_lease(principal.client_id, body.take_over)
    return live.lease.view()


@router.delete("/{robot_id}/lease", response_model=LeaseView)
async def release_lease(robot_id: RobotId, runtime: RuntimeDep, principal: Operator) -> LeaseView:
    live = runtime.live(robot_id)
    await live.release_lease(principal.client_id)
    return live.lease.view()


@router.post("/{robot_id}/estop", response_model=ActionResult)
async def estop(robot_id: RobotId, runtime: RuntimeDep, principal: Operator) -> ActionResult:
    return await runtime.live(robot_id).estop_now(principal.client_id)


@router.post("/{robot_id}/estop/reset", response_model=ActionResult)
async def estop_reset(robot_id: RobotId, runtime: RuntimeDep, principal: Operator) -> ActionResult:
    return await runtime.live(robot_id).reset_estop(principal.client_id)


@router.post("/{robot_id}/control", response_model=ActionResult)
async def control(
    robot_id: RobotId, body: ControlIn, runtime: RuntimeDep, principal: Operator
) -> ActionResult:
    return await runtime.live(robot_id).control(principal.client_id, Control(body.control))


@router.post("/{robot_id}/primitive", response_model=ActionResult)
async def manual_primitive(
    robot_id: RobotId, body: ManualPrimitiveIn, runtime: RuntimeDep, principal: Operator
) -> ActionResult:
    return await runtime.live(robot_id).manual(principal.client_id, body.primitive, body.otp)


@router.post("/{robot_id}/veto", response_model=ActionResult)
async def veto(robot_id: RobotId, runtime: RuntimeDep, principal: Operator) -> ActionResult:
    return await runtime.live(robot_id).veto(principal.client_id)
