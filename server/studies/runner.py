"""A whole simulated study: every participant's session of one condition, in parallel processes."""

from __future__ import annotations

import multiprocessing
from dataclasses import dataclass
from pathlib import Path

from policy.bundle import PolicyBundle
from server.studies.session import SessionResult, StudyConfig


def run_session(
    index: int, bundle: PolicyBundle | None, config: StudyConfig, seed: int = 0, personalise_config=None
) -> SessionResult:
    """Study participant `index`'s session: teleop by the scripted teleoperator, auto and assist through the
    console (`server.studies.console`); `bundle` is unused for teleop."""
    if config.condition == "teleop":
        from server.studies.teleop import run_teleop_session

        return run_teleop_session(index, config, seed)
    from server.studies.console import run_console_session

    return run_console_session(index, bundle, config, seed, personalise_config)


@dataclass(frozen=True)
class StudyJob:
    index: int
    model: str | None  # bundle folder
    config: StudyConfig
    seed: int


def _run(job: StudyJob) -> SessionResult:
    bundle = None
    if job.model is not None:
        from policy.bundle import load_bundle

        bundle = load_bundle(job.model)
    return run_session(job.index, bundle, job.config, job.seed)


def run_study(
    participants: int,
    model: str | Path | None,
    config: StudyConfig,
    seed: int = 0,
    workers: int = 2,
    progress: bool = True,
) -> list[SessionResult]:
    """Every participant's session (in parallel processes); results in participant order."""
    if participants < 1:
        raise ValueError(f"participants must be at least 1, got {participants}")
    if config.condition != "teleop" and model is None:
        raise ValueError(f"condition {config.condition!r} needs a model")
    if config.condition == "teleop" and config.personalises:
        raise ValueError("online personalisation needs a policy in the loop (condition auto or assist)")
    jobs = [StudyJob(i, str(model) if model else None, config, seed) for i in range(participants)]
    from tqdm import tqdm
    from tqdm.contrib.concurrent import process_map

    bar = dict(desc=f"simstudy {config.condition}", unit="participant", disable=not progress)
    if workers <= 1 or participants == 1:
        return [_run(job) for job in tqdm(jobs, **bar)]
    fork = multiprocessing.get_context("fork")  # as before: the workers inherit the loaded modules
    return process_map(
        _run, jobs, max_workers=min(workers, participants), chunksize=1, mp_context=fork, **bar
    )
