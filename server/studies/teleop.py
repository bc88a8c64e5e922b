"""The reference condition: the synthesis teleoperator (`robot_bridge.sim.teleoperator`) alone drives the
simulated Fetch; no policy, no console rules (the console in teleop mode only forwards manual commands)."""

from __future__ import annotations

import time

from policy.vocabulary import STEP_S
from robot_bridge.sim.teleoperator import ScriptedTeleoperator
from server.studies.session import SessionResult, StudyConfig, StudyRecorder, session_result, study_world


def run_teleop_session(index: int, config: StudyConfig, seed: int = 0) -> SessionResult:
    """Study participant `index`'s session with the scripted teleoperator."""
    started = time.perf_counter()
    world, s = study_world(seed, index)
    recorder = StudyRecorder(f"{world.profile.code}_study", config.rows)
    teleop = ScriptedTeleoperator(world, s)
    for _ in range(config.rows):
        recorder.add(world, world.pose())
        teleop.step()
        world.step(STEP_S)
    return session_result(config, world, recorder, {}, ["teleoperator"], time.perf_counter() - started)
