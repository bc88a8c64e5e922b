"""A simulated study's results tabulated like the paper (`server.studies.runner` runs the study).

Per session and overall: OTP % (transfers on the participant's preferred
side), the handover type mix, quality (% BAD: interrupted, waited, wrong side),
mean episode length and mean pauses at the work and storage desks. Paper,
autonomous condition: 37.3 % bad, episode length 89.4 s, pauses 21.1 s (work
desk) and 25.6 s (storage desk).
"""

from __future__ import annotations

import numpy as np

from robot_bridge.sim.outcomes import DECISIONS
from server.studies.session import SessionResult

PAPER_AUTONOMOUS = {"bad_pct": 37.3, "episode_length_s": 89.4, "pause_work_s": 21.1, "pause_storage_s": 25.6}


def _pct(part: int, whole: int) -> float | None:
    return 100.0 * part / whole if whole else None


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def _median(values: list[float]) -> float | None:
    return float(np.median(values)) if values else None


def summary_row(results: list[SessionResult]) -> dict:
    episodes = sum(r.episodes for r in results)
    types: dict[str, int] = {}
    for r in results:
        for k, v in r.types.items():
            types[k] = types.get(k, 0) + v
    actions: dict[str, int] = {}
    for r in results:
        for k, v in r.actions.items():
            actions[k] = actions.get(k, 0) + v
    return {
        "sessions": len(results),
        "episodes": episodes,
        "otp_pct": _pct(sum(r.otp_correct for r in results), sum(r.episodes - r.aborted for r in results)),
        "type_pct": {k: _pct(v, episodes) for k, v in sorted(types.items())},
        "bad_pct": _pct(sum(r.bad for r in results), episodes),
        "interrupted_pct": _pct(sum(r.interrupted for r in results), episodes),
        "waited_pct": _pct(sum(r.waited for r in results), episodes),
        "wrong_side_pct": _pct(sum(r.wrong_side for r in results), episodes),
        "episode_length_s": _mean([v for r in results for v in r.episode_length_s]),
        "pause_work_s": _mean([v for r in results for v in r.pause_work_s]),
        "pause_storage_s": _mean([v for r in results for v in r.pause_storage_s]),
        "start_minus_ready_median_s": _median([v for r in results for v in r.start_minus_ready_s]),
        "started_while_crafting_pct": _pct(
            sum(r.started_while_crafting for r in results), sum(len(r.start_minus_ready_s) for r in results)
        ),
        "interrupted_at_pct": {
            name: _pct(sum(r.interruptions.get(name, 0) for r in results), episodes) for name in DECISIONS
        },
        "actions": actions,
        "workload": workload(actions, episodes),
        "sim_seconds": float(sum(r.seconds for r in results)),
        "by_fifth": by_fifth([r.episode_log for r in results]),
    }


def by_fifth(episode_logs: list[list[dict]]) -> dict | None:
    """Episodes, BAD % and wrong side % by fifth of each participant's episodes (`personalise-eval`'s fifths),
    and over the last three fifths (what online personalisation is for), from the sessions'
    `SessionResult.episode_log`; None without any."""
    from policy.personalise_eval import fifth_of_episodes

    counts = np.zeros((3, 5), np.int64)  # episodes, bad, wrong side
    for log in episode_logs:
        fifth = fifth_of_episodes(np.array([e["episode"] for e in log]))
        for e in log:
            counts[:, fifth[e["episode"]]] += (1, e["bad"], e["wrong_side"])
    if not counts[0].sum():
        return None
    last = counts[:, 2:].sum(axis=1)
    return {
        "episodes": counts[0].tolist(),
        "bad_pct": [_pct(int(b), int(n)) for b, n in zip(counts[1], counts[0], strict=True)],
        "wrong_side_pct": [_pct(int(w), int(n)) for w, n in zip(counts[2], counts[0], strict=True)],
        "bad_pct_last_three": _pct(int(last[1]), int(last[0])),
        "wrong_side_pct_last_three": _pct(int(last[2]), int(last[0])),
    }


def workload(actions: dict[str, int], episodes: int) -> dict[str, float | None]:
    """The operator's work per episode: proposals answered, rejections, OTP corrections, manual commands;
    and the % of proposals rejected."""
    per = {
        key: (actions.get(key, 0) / episodes if episodes else None)
        for key in ("proposals", "rejected", "otp_changed", "manual")
    }
    return {
        **{f"{k}_per_episode": v for k, v in per.items()},
        "rejected_pct": _pct(actions.get("rejected", 0), actions.get("proposals", 0)),
    }


def _cell(v: float | None, digits: int = 1) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


TABLE_HEAD = (
    "| run | sessions | episodes | OTP % | R2H / H2R / both % | bad % | interrupted % | waited % | wrong side % "
    "| episode length s | pause work s | pause storage s |"
)


def table_row(label: str, row: dict) -> str:
    types = row["type_pct"]
    mix = " / ".join(_cell(types.get(k), 0) for k in ("ROBOT TO HUMAN", "HUMAN TO ROBOT", "BOTH"))
    return (
        f"| {label} | {row['sessions']} | {row['episodes']} | {_cell(row['otp_pct'])} | {mix} | {_cell(row['bad_pct'])} "
        f"| {_cell(row['interrupted_pct'])} | {_cell(row['waited_pct'])} | {_cell(row['wrong_side_pct'])} "
        f"| {_cell(row['episode_length_s'])} | {_cell(row['pause_work_s'])} | {_cell(row['pause_storage_s'])} |"
    )


def paper_row() -> str:
    p = PAPER_AUTONOMOUS
    return (
        f"| paper, autonomous | 16 | - | - | - | {p['bad_pct']} | - | - | - | {p['episode_length_s']} "
        f"| {p['pause_work_s']} | {p['pause_storage_s']} |"
    )


ACTIONS_HEAD = (
    "| run | interrupted at start / transfer / complete % | start - ready median s | started while crafting % | proposals | approved | OTP changed | rejected "
    "| manual | timeouts | hot swaps |"
)
_ACTION_KEYS = ("proposals", "approved", "otp_changed", "rejected", "manual", "timeouts", "hot_swaps")


def actions_row(label: str, row: dict) -> str:
    """How the robot's episode starts were timed and what the operator (or the loop) did."""
    counts = " | ".join(str(row["actions"].get(k, 0)) for k in _ACTION_KEYS)
    lead = row.get("start_minus_ready_median_s")
    lead_cell = "-" if lead is None else f"{lead:+.1f}"
    at = row.get("interrupted_at_pct", {})
    where = " / ".join(_cell(at.get(name), 0) for name in DECISIONS)
    return f"| {label} | {where} | {lead_cell} | {_cell(row.get('started_while_crafting_pct'))} | {counts} |"


WORKLOAD_HEAD = (
    "| run | proposals / episode | rejections / episode | OTP corrections / episode | manual / episode "
    "| proposals rejected % |"
)


def workload_row(label: str, row: dict) -> str:
    w = row.get("workload") or workload(row.get("actions", {}), row["episodes"])
    return (
        f"| {label} | {_cell(w['proposals_per_episode'], 2)} | {_cell(w['rejected_per_episode'], 2)} "
        f"| {_cell(w['otp_changed_per_episode'], 2)} | {_cell(w['manual_per_episode'], 2)} "
        f"| {_cell(w['rejected_pct'])} |"
    )


FIFTHS_HEAD = (
    "| run | wrong side %, fifths 1-5 | wrong side %, last three | bad %, fifths 1-5 | bad %, last three "
    "| episodes per fifth |"
)


def fifths_row(label: str, fifths: dict) -> str:
    """Wrong side and BAD by fifth of each participant's episodes (`by_fifth`)."""
    return (
        f"| {label} | {' / '.join(_cell(v) for v in fifths['wrong_side_pct'])} "
        f"| {_cell(fifths['wrong_side_pct_last_three'])} | {' / '.join(_cell(v) for v in fifths['bad_pct'])} "
        f"| {_cell(fifths['bad_pct_last_three'])} | {' / '.join(str(n) for n in fifths['episodes'])} |"
    )


def comparison_markdown(rows: list[tuple[str, dict]]) -> str:
    """The study table, the timing/actions table and the operator's workload for several runs side by side;
    then, for the runs whose JSON has episode logs, wrong side and BAD by fifth of the participants' episodes."""
    lines = [TABLE_HEAD, "|---" * 12 + "|", paper_row()] + [table_row(label, row) for label, row in rows]
    lines += ["", ACTIONS_HEAD, "|---" * 11 + "|"] + [actions_row(label, row) for label, row in rows]
    lines += ["", WORKLOAD_HEAD, "|---" * 6 + "|"] + [workload_row(label, row) for label, row in rows]
    fifths = [(label, row["by_fifth"]) for label, row in rows if row.get("by_fifth")]
    if fifths:
        lines += ["", FIFTHS_HEAD, "|---" * 6 + "|"] + [fifths_row(label, f) for label, f in fifths]
    return "\n".join(lines) + "\n"


def study_markdown(label: str, results: list[SessionResult], per_session: bool = True) -> str:
    lines = [TABLE_HEAD, "|---" * 12 + "|", paper_row(), table_row(label, summary_row(results))]
    lines += ["", ACTIONS_HEAD, "|---" * 11 + "|", actions_row(label, summary_row(results))]
    lines += ["", WORKLOAD_HEAD, "|---" * 6 + "|", workload_row(label, summary_row(results))]
    if per_session:
        lines += ["", TABLE_HEAD.replace("| run |", "| participant |"), "|---" * 12 + "|"]
        lines += [table_row(r.participant, summary_row([r])) for r in results]
    return "\n".join(lines) + "\n"
