"""Where each label rule puts the "transfer complete" positives relative to the exchange.

    python -m policy.label_report DATA... [--json FILE]

For every FACT file (or folder of them) and every label rule (policy.labels.LABEL_RULES):
the positives and negatives of `transfer_complete` (before balancing), the transfers where the
exchange rule fell back (no withdrawal seen in the keypoints), and where the positives sit: the
share of them before the exchange and the median offset of the first positive of each transfer
from the exchange (negative = before it). The exchange is the participant's withdrawal onset from
the synthesis' truth sidecar (`*.truth.json` next to the file) when there is one, otherwise the
row the keypoints show it at (policy.label_exchange), so the report also runs on the published
dataset's files.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from policy.fact_schema import ArmStatus
from policy.fact_session import FactSession
from policy.label_exchange import exchange_rows
from policy.labels import LABEL_RULES, key_times, timing_positives
from policy.vocabulary import STEP_S


@dataclass
class RuleFigures:
    rule: str
    positives: int = 0
    negatives: int = 0
    transfers: int = 0
    fallbacks: int = 0
    before_exchange: int = 0  # positive rows before the exchange
    waiting_rows: int = 0  # rows with the gripper at the OTP before the exchange
    waiting_go: int = 0  # of those, labelled "go"
    first_offsets_s: list[float] | None = None

    def row(self) -> dict:
        offsets = np.array(self.first_offsets_s or [np.nan])
        out = asdict(self)
        out.pop("first_offsets_s")
        out["before_exchange_pct"] = round(100.0 * self.before_exchange / max(self.positives, 1), 1)
        out["waiting_go_pct"] = round(100.0 * self.waiting_go / max(self.waiting_rows, 1), 1)
        out["first_positive_median_s"] = (
            None if np.isnan(offsets).all() else round(float(np.nanmedian(offsets)), 2)
        )
        return out


def _truth_exchange(path: Path, session: FactSession, tucks: np.ndarray) -> np.ndarray | None:
    """Withdrawal onset rows of the tucks from the truth sidecar, or None without one."""
    sidecar = path.with_suffix(".truth.json")
    if not sidecar.is_file():
        return None
    episodes = {e["episode"]: e for e in json.loads(sidecar.read_text())["episodes"]}
    out = np.full(len(tucks), -1, np.int64)
    for i, tuck in enumerate(tucks):
        onset = episodes.get(int(session.episode[tuck]), {}).get("complete", {}).get("cue_onset")
        if onset is not None:
            out[i] = int(round(onset / STEP_S))
    return out


def label_figures(files: list[Path]) -> tuple[list[dict], str]:
    """Figures per rule over all files, and what the exchange was taken from."""
    from policy.dataset import resolve_data_paths
    from policy.fact_csv import read_fact_csv

    figures = {rule: RuleFigures(rule, first_offsets_s=[]) for rule in LABEL_RULES}
    sources = set()
    for path in resolve_data_paths(files):
        session = read_fact_csv(path)
        keys = key_times(session)
        tucks = keys.transfer_complete
        detected = exchange_rows(np.asarray(session.pose), keys.transfer_start, tucks)
        truth = _truth_exchange(path, session, tucks)
        exchange = detected.exchange if truth is None else truth
        sources.add("detected" if truth is None else "truth")
        previous = np.concatenate([[0], tucks[:-1] + 1]) if len(tucks) else tucks
        arm = session.codes("arm status")
        still = arm == ArmStatus.STATIONARY.code
        for rule in LABEL_RULES:
            positive = timing_positives(session, "transfer_complete", rule, keys)
            f = figures[rule]
            valid = np.arange(len(session)) >= 4  # a full window, as session_samples counts
            f.positives += int((positive & valid).sum())
            f.negatives += int((~positive & valid).sum())
            f.transfers += len(tucks)
            f.fallbacks += detected.fallbacks if rule != "published" else 0
            for start, tuck, at in zip(previous, tucks, exchange):
                rows = np.flatnonzero(positive[start:tuck]) + start
                if at < 0 or len(rows) == 0:
                    continue
                f.before_exchange += int((rows < at).sum())
                reach = keys.transfer_start[(keys.transfer_start >= start) & (keys.transfer_start < tuck)]
                if len(reach):  # the gripper at the OTP: the arm still after the reach, up to the exchange
                    at_otp = np.flatnonzero(still[reach[-1] : min(at, tuck)]) + reach[-1]
                    f.waiting_rows += len(at_otp)
                    f.waiting_go += int(positive[at_otp].sum())
                f.first_offsets_s.append(float(rows[0] - at) * STEP_S)
    return [f.row() for f in figures.values()], "+".join(sorted(sources))


def markdown(rows: list[dict], source: str) -> str:
    lines = [
        f"Exchange from: {source}.",
        "",
        "| label rule | positives | negatives | transfers | fallbacks | positives before the exchange % "
        "| first positive - exchange, median s | gripper at the OTP before the exchange: go % |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        median = "-" if r["first_positive_median_s"] is None else f"{r['first_positive_median_s']:+.2f}"
        lines.append(
            f"| {r['rule']} | {r['positives']} | {r['negatives']} | {r['transfers']} | {r['fallbacks']} "
            f"| {r['before_exchange_pct']:.1f} | {median} | {r['waiting_go_pct']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m policy.label_report", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument(
        "data", nargs="+", type=Path, metavar="DATA", help="FACT CSV files or folders of them"
    )
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write the figures as JSON")
    args = parser.parse_args(argv)
    try:
        rows, source = label_figures(args.data)
    except (OSError, ValueError) as exc:
        print(f"label_report: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        args.json.write_text(json.dumps({"exchange_from": source, "rules": rows}, indent=2) + "\n")
    print(markdown(rows, source), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
