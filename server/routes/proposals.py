"""Proposals: read one, approve (optionally with another OTP), reject ("not now") - through server.actions.act."""

from fastapi import APIRouter

from server import study
from server.actions import act, current_owner
from server.api_models import ActionResult, ApproveIn, ApproveMsg, ProposalView, RejectMsg
from server.deps import AnyRole, ProposalId, RuntimeDep, may

router = APIRouter(prefix="/proposals", tags=["proposals"])


@router.get("/{proposal_id}", response_model=ProposalView)
async def get_proposal(proposal_id: ProposalId, runtime: RuntimeDep, principal: AnyRole) -> ProposalView:
    live = current_owner(runtime, proposal_id)
    if live is not None:
        return live.proposal
    return runtime.read(lambda s: study.proposal(s, proposal_id))


@router.post("/{proposal_id}/approve", response_model=ActionResult)
async def approve(
    proposal_id: ProposalId, body: ApproveIn, runtime: RuntimeDep, principal: may("approve")
) -> ActionResult:
    return await act(runtime, principal, ApproveMsg(proposal_id=proposal_id, otp=body.otp))


@router.post("/{proposal_id}/reject", response_model=ActionResult)
async def reject(proposal_id: ProposalId, runtime: RuntimeDep, principal: may("reject")) -> ActionResult:
    return await act(runtime, principal, RejectMsg(proposal_id=proposal_id))
