"""Synthesise FACT sessions: simulated participants driven by the scripted teleoperator.

`synthesize(participants=20, minutes=60, out_dir=..., seed=0)` writes one FACT CSV
per participant (`p01_sim.csv`, ...) plus a sidecar `p01_sim.truth.json` with
the hidden truth (profile, OTP preference over time, cue and ready times,
the robot's action times, outcomes, distractors). The same seed gives the same
bytes. Participants run in parallel processes.
"""

from __future__ import annotations

import json
import multiprocessing
from pathlib import Path

import numpy as np

from policy.fact_csv import write_fact_csv
from policy.fact_schema import CATEGORICAL_COLUMNS, NUMERIC_INDEX, HandoverType
from policy.fact_session import CATEGORY_INDEX, FactSession
from policy.vocabulary import STEP_S  # one FACT row
from robot_bridge.sim.body import NUM_CHANNELS
from robot_bridge.sim.participant import ParticipantProfile
from robot_bridge.sim.population import DEFAULT, Population
from robot_bridge.sim.teleoperator import ScriptedTeleoperator
from robot_bridge.sim.world import SimWorld

_ROBOT_FIRST = NUMERIC_INDEX["base (linear)"]  # 20 robot values: controls, base, gripper, goal
_EMOTION_FIRST = NUMERIC_INDEX["neutral (global)"]
# (enum, member) -> FACT code. Keyed by the enum too: str enums with the same text are equal and hash alike
# (Status.TO_PARTICIPANT == BaseStatus.TO_PARTICIPANT), so a member alone would take the other enum's code.
_CODES = {(enum, member): i for _, enum in CATEGORICAL_COLUMNS for i, member in enumerate(enum)}


def _code(member) -> int:
    return _CODES[type(member), member]


_EMOTION_MEANS = np.array([-4.0, -22.0, -38.0, -35.0, -45.0, -48.0, -44.0, -42.0])


def session_seed(seed: int, index: int) -> int:
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def simulate_session(
    index: int, minutes: float, seed: int, population: Population = DEFAULT
) -> tuple[FactSession, dict]:
    """Run one participant of `population` with the scripted teleoperator; returns the FACT rows and the truth."""
    s = session_seed(seed, index)
    profile = ParticipantProfile.sample(np.random.default_rng([s, 0]), index, population)
    world = SimWorld(profile, s)
    teleop = ScriptedTeleoperator(world, s)
    rows = int(round(minutes * 60 / STEP_S))
    session = FactSession.empty(f"{profile.code}_sim", rows)
    robot = np.empty((rows, 20))
    categories = session.categories
    channels = np.empty((rows, NUM_CHANNELS))
    frames = np.empty(rows, np.int64)
    participant = world.participant
    for i in range(rows):
        teleop.step()
        snap = world.robot()
        session.episode[i] = snap.episode
        categories[i, 0] = _code(snap.status)
        categories[i, 3] = _code(snap.arm_status)
        categories[i, 4] = _code(snap.base_status)
        categories[i, 5] = _code(snap.otp) if snap.otp is not None else -1
        robot[i, :9] = (
            snap.base_linear,
            snap.base_angular,
            snap.arm_linear,
            snap.base_x,
            snap.base_y,
            snap.base_theta,
            *snap.gripper[:3],
        )
        robot[i, 9:] = (*snap.gripper[3:], *snap.handover_goal)
        channels[i] = participant.channels  # rendered below in one go: same frames as world.pose()
        frames[i] = participant.camera_frame(world.t)
        world.step(STEP_S)
    session.numeric[:, _ROBOT_FIRST : _ROBOT_FIRST + 20] = robot
    session.pose[:] = participant.body.render_many(channels, frames).reshape(rows, -1)
    _label_episodes(session, world)
    _fill_emotions(session, np.random.default_rng([s, 5]))
    # Four decimals: ample for normalised keypoints and metres, and halves the file and the write time.
    np.round(session.numeric, 4, out=session.numeric)
    truth = world.truth()
    truth["teleoperator_errors"] = teleop.errors
    truth["file"] = f"{session.name}.csv"
    truth["rows"] = rows
    if population != DEFAULT:  # the default population's sidecars keep their bytes
        truth["population"] = population.as_dict()
    return session, truth


def _label_episodes(session: FactSession, world: SimWorld) -> None:
    """Quality and type: each episode's final label on all its rows (an unfinished episode: type only)."""
    n_episodes = int(session.episode.max()) + 1
    quality = np.full(n_episodes, -1, np.int8)
    kind = np.full(n_episodes, -1, np.int8)
    for outcome in world.outcomes:
        if outcome.episode < n_episodes:
            quality[outcome.episode] = outcome.quality.code
            kind[outcome.episode] = outcome.type.code
    current = world.participant.plan
    if current.episode < n_episodes and kind[current.episode] < 0:
        kind[current.episode] = HandoverType(current.type).code
    session.categories[:, CATEGORY_INDEX["handover quality"]] = quality[session.episode]
    session.categories[:, CATEGORY_INDEX["handover type"]] = kind[session.episode]


def _smooth_noise(rng: np.random.Generator, rows: int, dims: int, window: int) -> np.ndarray:
    white = rng.standard_normal((rows + window, dims))
    csum = np.cumsum(white, axis=0)
    return (csum[window:] - csum[:-window]) / np.sqrt(window)


def _fill_emotions(session: FactSession, rng: np.random.Generator) -> None:
    """Face-emotion columns: slowly varying noise in their documented ranges (not modelled further)."""
    rows = len(session)
    for camera in range(2):
        noise = _smooth_noise(rng, rows, 10, 30)
        first = _EMOTION_FIRST + 10 * camera
        scores = _EMOTION_MEANS + 6.0 * noise[:, :8]
        session.numeric[:, first : first + 8] = np.clip(scores, -59.9, 0.0)
        session.numeric[:, first + 8 : first + 10] = np.clip(0.25 * noise[:, 8:], -1.0, 1.0)


def _write_one(job: tuple[int, float, int, str, str, Population]) -> str:
    index, minutes, seed, out_dir, header, population = job
    session, truth = simulate_session(index, minutes, seed, population)
    path = Path(out_dir) / f"{session.name}.csv"
    write_fact_csv(session, path, header=header)
    truth_path = path.with_suffix(".truth.json")
    truth_path.write_text(json.dumps(truth, sort_keys=True, indent=1) + "\n")
    return str(path)


def synthesize(
    participants: int = 20,
    minutes: float = 60,
    out_dir: str | Path = "synth",
    seed: int = 0,
    header: str = "quirky",
    workers: int = 2,
    progress: bool = True,
    population: Population = DEFAULT,
) -> list[Path]:
    """Write `participants` FACT CSV files of `minutes` each (plus truth sidecars) into `out_dir`,
    participants drawn from `population` (robot_bridge.sim.population)."""
    if participants < 1:
        raise ValueError(f"participants must be at least 1, got {participants}")
    if minutes <= 0:
        raise ValueError(f"minutes must be positive, got {minutes}")
    if header not in ("quirky", "clean"):
        raise ValueError(f"header must be 'quirky' or 'clean', got {header!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(i, minutes, seed, str(out), header, population) for i in range(participants)]
    from tqdm import tqdm
    from tqdm.contrib.concurrent import process_map

    bar = dict(desc="synth", unit="participant", disable=not progress)
    if workers <= 1 or participants == 1:
        paths = [_write_one(job) for job in tqdm(jobs, **bar)]
    else:
        fork = multiprocessing.get_context("fork")  # the workers inherit the loaded modules
        paths = process_map(
            _write_one, jobs, max_workers=min(workers, participants), chunksize=1, mp_context=fork, **bar
        )
    return sorted(Path(p) for p in paths)
