"""A Hypothesis state machine over modes, proposals, leases and the e-stop of one LiveSession.

Invariants after every step: no command but ESTOP/RESET is ever published while the e-stop is
latched; every command an operator causes comes from the lease holder (never two commanders);
no proposal waits while e-stopped, in teleop, or in auto mode not armed; the policy acts only
while armed; while latched nothing changes (mode, policy, arming) but the reset.
"""

from __future__ import annotations

import asyncio
import time

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule

from policy.fact_schema import BaseStatus, Otp, Status
from policy.vocabulary import Control, Primitive
from server import live_record as rec
from server.api_models import Mode, ProposalStatus
from server.control import ActionError
from server.hub import Hub
from server.live import LiveSession
from server.policy_port import ConstantPolicy
from server.recorder import Recorder
from server.settings import Settings
from tests.server.live_fakes import AT_PARTICIPANT, AT_STORAGE, HOLDING_OUT, FakeLink, pose, state

CLIENTS = st.sampled_from(["tab-a", "tab-b"])
PLACES = {
    "storage": AT_STORAGE,
    "participant": AT_PARTICIPANT,
    "holding": HOLDING_OUT,
    "driving": dict(
        status=Status.TO_PARTICIPANT,
        base=BaseStatus.TO_PARTICIPANT,
        primitive=Primitive.APPROACH,
        progress=0.4,
    ),
}
SAFETY = {Control.ESTOP.value, Control.RESET.value}


class RequesterLink(FakeLink):
    requester: str | None = None

    def publish(self, command) -> None:
        super().publish(command)
        self.sent[-1] = (*self.sent[-1], self.requester, self.live.mode, self.live.armed_at is not None)


class LiveSessionMachine(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self.loop = asyncio.new_event_loop()
        s = Settings(
            database=":memory:",
            zenoh_enabled=False,
            scene_enabled=False,
            policy="constant",
            grace_period_s=0.2,
            proposal_expiry_s=0.3,
            reject_cooldown_s=0.0,
        )
        self.recorder = Recorder(":memory:", 0.05).start()
        hub = Hub()
        self.link = RequesterLink()
        self.live = LiveSession(
            "r1", settings=s, recorder=self.recorder, hub=hub, policy=ConstantPolicy("r1"), link=self.link
        )
        self.link.live = self.live
        sid, started = self._run(
            self.recorder.durable(lambda st_: rec.start_live_session(st_, "r1", "assist", None, "c"))
        )
        self.live.bind_session(sid, started)
        self.live.on_alive(True)
        self.seq, self.t = 0, 0.0

    def _run(self, coro):
        return self.loop.run_until_complete(coro)

    def _act(self, client: str | None, coro_fn):
        self.link.requester = client
        try:
            self._run(coro_fn())
        except ActionError:
            pass  # refusals are part of the rules; the invariants say whether they were right
        finally:
            self.link.requester = None

    # ------------------------------------------------------------ the robot

    @rule(place=st.sampled_from(sorted(PLACES)), steps=st.integers(1, 3))
    def robot_at(self, place, steps):
        for _ in range(steps):
            self.seq += 1
            self.live.on_state(
                state(self.seq, t=self.t, estopped=self.live.estop.robot_confirmed, **PLACES[place])
            )
            self.live.on_pose(pose(self.seq, self.t))
            self.t += 0.1

    @rule(accepted=st.booleans())
    def robot_acks_last_command(self, accepted):
        if self.link.sent:
            self.link.ack(accepted)

    @rule(alive=st.booleans())
    def robot_liveliness(self, alive):
        self.live.on_alive(alive)

    @rule(later=st.floats(0.0, 1.0))
    def time_passes(self, later):
        self.live.tick(time.time() + later)
        self._run(
            asyncio.sleep(0)
        )  # an auto execution starts and waits on its write: later rules interleave with it

    # ------------------------------------------------------------ operators

    @rule(client=CLIENTS, take_over=st.booleans())
    def take_lease(self, client, take_over):
        self._act(client, lambda: self.live.acquire_lease(client, take_over))

    @rule(client=CLIENTS, mode=st.sampled_from(list(Mode)))
    def set_mode(self, client, mode):
        self._act(client, lambda: self.live.set_mode(client, mode))

    @rule(client=CLIENTS, armed=st.booleans())
    def arm(self, client, armed):
        self._act(client, lambda: self.live.arm(client) if armed else self.live.disarm(client))

    @precondition(lambda self: self.live.proposal is not None)
    @rule(client=CLIENTS, otp=st.sampled_from([None, *Otp]))
    def approve(self, client, otp):
        pid = self.live.proposal.id
        self._act(client, lambda: self.live.approve(client, pid, otp))

    @precondition(lambda self: self.live.proposal is not None)
    @rule(client=CLIENTS)
    def reject(self, client):
        pid = self.live.proposal.id
        self._act(client, lambda: self.live.reject(client, pid))

    @rule(client=CLIENTS)
    def veto(self, client):
        self._act(client, lambda: self.live.veto(client))

    @rule(client=CLIENTS, primitive=st.sampled_from(list(Primitive)))
    def manual(self, client, primitive):
        self._act(client, lambda: self.live.manual(client, primitive, Otp.MIDDLE))

    @rule(client=CLIENTS, control=st.sampled_from([Control.HOLD, Control.RESUME, Control.REVERSE]))
    def control(self, client, control):
        self._act(client, lambda: self.live.control(client, control))

    @rule(client=CLIENTS)
    def estop(self, client):
        self._act(client, lambda: self.live.estop_now(client))

    @rule(client=CLIENTS)
    def reset(self, client):
        self._act(client, lambda: self.live.reset_estop(client))

    # ------------------------------------------------------------ invariants

    @invariant()
    def nothing_moves_while_estopped(self):
        for command, latched, *_ in self.link.sent:
            name = getattr(command, "control", None)
            if latched:
                assert name is not None and name.value in SAFETY, f"{command} sent while e-stopped"

    @invariant()
    def one_commander(self):
        for command, _, holder, requester, mode, armed in self.link.sent:
            name = getattr(command, "control", None)
            if name is not None and name.value == Control.ESTOP.value:
                continue  # any operator may e-stop
            if requester is None:
                assert mode == Mode.AUTO, f"{command} sent by nobody outside auto mode"
                assert armed, f"{command} sent by the policy while autonomy was not armed"
            else:
                assert holder == requester, (
                    f"{command} requested by {requester} while {holder} held the lease"
                )

    @invariant()
    def latched_means_latched(self):
        """While e-stopped the mode, the policy and arming do not change (only the reset does)."""
        now = (self.live.mode, self.live.armed_at, dict(self.live.policy.thresholds))
        if not self.live.estop.latched:
            self._latched_as = None
        elif getattr(self, "_latched_as", None) is None:
            self._latched_as = now
        else:
            assert now == self._latched_as, f"changed while latched: {self._latched_as} -> {now}"
            assert self.live.armed_at is None, "armed while e-stopped"

    @invariant()
    def no_waiting_proposal_when_it_could_not_run(self):
        p = self.live.proposal
        if p is not None and p.status == ProposalStatus.PENDING:
            assert not self.live.estop.latched
            assert self.live.mode != Mode.TELEOP
            assert self.live.mode != Mode.AUTO or self.live.armed_at is not None, (
                "auto proposal while not armed"
            )

    def teardown(self) -> None:
        self.recorder.close()
        self.loop.close()


LiveSessionMachine.TestCase.settings = settings(
    max_examples=40,
    stateful_step_count=25,
    deadline=None,
    suppress_health_check=list(HealthCheck),
    database=None,
)
test_live_session_rules = LiveSessionMachine.TestCase
