"""Proposals: read one, approve (optionally with another OTP), reject ("not now")."""

from fastapi import APIRouter

from server import study
from server.api_models import ActionResult, ApproveIn, ProposalView
from server.deps import AnyRole, Operator, ProposalId, RuntimeDep

router = APIRouter(prefix="/proposals", tags=["proposals"])


def _owner(runtime, proposal_id: str):
    """The LiveSession whose current proposal this is (404 if it is not current anywhere and unknown)."""
    for live in runtime.lives.values():
        if live.proposal is not None and live.proposal.id == proposal_id:
            return live
    runtime.read(lambda s: study.proposal(s, proposal_id))  # 404 if unknown
    from server.control import ActionError

    raise ActionError(409, f"proposal {proposal_id} is no longer current")


@router.get("/{proposal_id}", response_model=ProposalView)
async def get_proposal(proposal_id: ProposalId, runtime: RuntimeDep, principal: AnyRole) -> ProposalView:
    for live in runtime.lives.values():
        if live.proposal is not None and live.proposal.id == proposal_id:
            return live.proposal
    return runtime.read(lambda s: study.proposal(s, proposal_id))


@router.post("/{proposal_id}/approve", response_model=ActionResult)
async def approve(
    proposal_id: ProposalId, body: ApproveIn, runtime: RuntimeDep, principal: Operator
) -> ActionResult:
    return await _owner(runtime, proposal_id).approve(principal.client_id, proposal_id, body.otp)


@router.post("/{proposal_id}/reject", response_model=ActionResult)
async def reject(proposal_id: ProposalId, runtime: RuntimeDep, principal: Operator) -> ActionResult:
    return await _owner(runtime, proposal_id).reject(principal.client_id, proposal_id)
