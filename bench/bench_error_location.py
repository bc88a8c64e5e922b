"""Where a timing classifier's misclassified windows sit: at the label boundaries (within 0.5 s of the
first "go" step or of the decision), inside the "go" span before the participant's crafting winds
down (prep onset), between that and the cue onset, or from the cue onset, just after the decision,
during a distractor, or elsewhere. Scores the same models on the same
windows as bench/bench_temporal_context.py (its folds, seeds and serving code) and prints its `ACC` and
`FOLD` lines, then one `LOC` line per model and location.

    .venv/bin/python bench/bench_error_location.py DATA... [--heldout DIR] [--context RULE ...]
        [--classifier NAME] [--labels published|exchange] [--seed 0] [--drop-before-prep] [--json FILE]

Without `--heldout`: 5-fold participant CV on DATA (inside that population; DATA are folders or FACT
files, concatenated in order); with it: trained on all of DATA, tested on every session of DIR. The
prep and cue onsets and the distractors come from the synthesis' truth sidecars (`*.truth.json`) of
the test sessions; a session without one counts its errors by label position only (its "go" inside
as "from the cue onset", no distractors). `--drop-before-prep` leaves out of training and test the
"go" windows that end before their episode's prep onset (a label read from the participant, measured
without changing policy.labels).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from bench_temporal_context import fit_all, make_from, scored, splits

from policy.dataset import PolicyData, resolve_data_paths
from policy.labels import CLASSIFIERS, EXCHANGE_LABELS, GO, LABEL_RULES, WINDOW_STEPS, SampleSet, classes_of
from policy.temporal import CONTEXT_RULES
from policy.train import set_torch_threads
from policy.vocabulary import STEP_S

BAND = 5  # rows: 0.5 s each side of a label boundary
AFTER = 50  # rows after the decision still counted as "after the decision" (5 s: the robot is on its way)
LOCATIONS: tuple[str, ...] = (
    "go, first 0.5 s",  # the label boundary where "go" begins (5 s before the decision, published rule)
    "go, before the prep onset",  # nothing to see yet: the crafting has not begun to wind down
    "go, prep to cue onset",
    "go, from the cue onset",
    "go, last 0.5 s",  # the decision itself
    "wait, 0.5 s before go",  # the other side of the first boundary
    "wait, 0.5 s after the decision",  # the other side of the second
    "wait, 0.5-5 s after the decision",
    "wait, during a distractor",
    "wait, elsewhere",
)
TRUTH_PHASE = {"episode_start": "start", "transfer_start": "transfer", "transfer_complete": "complete"}
UNKNOWN = -(2**62)  # an onset row that is not known: every row counts as after it


def go_runs(go_rows: np.ndarray) -> np.ndarray:
    """(n, 2) [first go row, row after the last] of each run of consecutive "go" rows (sorted input)."""
    if len(go_rows) == 0:
        return np.zeros((0, 2), np.int64)
    breaks = np.flatnonzero(np.diff(go_rows) > 1)
    firsts = np.concatenate([go_rows[:1], go_rows[breaks + 1]])
    lasts = np.concatenate([go_rows[breaks], go_rows[-1:]])
    return np.stack([firsts, lasts + 1], axis=1).astype(np.int64)


def locate(rows: np.ndarray, runs: np.ndarray, onsets: np.ndarray, distractors: np.ndarray) -> np.ndarray:
    """Index into LOCATIONS of each window ending at `rows` of one session, from its "go" `runs`
    (go_runs), the (prep onset, cue onset) rows of each run's episode (UNKNOWN where not known; an
    onset may lie outside the run) and the distractors' [start, end) rows.

    The boundary bands come first (a window within 0.5 s of either end of a run, on either side),
    then a run's inside split at the prep and cue onsets, then the 5 s after the decision; a "wait"
    window elsewhere is "during a distractor" when any of its 5 steps falls inside one."""
    rows = np.asarray(rows, np.int64)
    out = np.full(len(rows), LOCATIONS.index("wait, elsewhere"), np.int64)
    if len(distractors):
        starts, ends = np.asarray(distractors, np.int64).T
        overlap = (rows[:, None] >= starts) & (rows[:, None] - (WINDOW_STEPS - 1) < ends)
        out[overlap.any(axis=1)] = LOCATIONS.index("wait, during a distractor")
    for (first, end), (prep, cue) in zip(runs, np.asarray(onsets, np.int64).reshape(-1, 2), strict=True):
        inside = (rows >= first) & (rows < end)
        placed = np.zeros(len(rows), bool)
        for condition, name in (
            (inside & (rows < first + BAND), "go, first 0.5 s"),
            (inside & (rows >= end - BAND), "go, last 0.5 s"),
            (inside & (rows < prep), "go, before the prep onset"),
            (inside & (rows < cue), "go, prep to cue onset"),
            (inside, "go, from the cue onset"),
            ((rows >= first - BAND) & (rows < first), "wait, 0.5 s before go"),
            ((rows >= end) & (rows < end + BAND), "wait, 0.5 s after the decision"),
            ((rows >= end) & (rows < end + AFTER), "wait, 0.5-5 s after the decision"),
        ):
            hit = condition & ~placed
            out[hit] = LOCATIONS.index(name)
            placed |= hit
    return out


def _row(t: float | None) -> int:
    return UNKNOWN if t is None else int(np.ceil(t / STEP_S - 1e-9))


def truth_of(path: Path, classifier: str, runs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(prep onset, cue onset) rows per run (UNKNOWN where not known) and the distractors' [start, end)
    rows of one session, from its truth sidecar (none: nothing known). A run belongs to the episode
    whose decision (`action`) is the run's end row, to within 0.2 s."""
    sidecar = path.with_suffix(".truth.json")
    onsets = np.full((len(runs), 2), UNKNOWN, np.int64)
    if not sidecar.is_file():
        return onsets, np.zeros((0, 2), np.int64)
    truth = json.loads(sidecar.read_text())
    phases = [e.get(TRUTH_PHASE[classifier]) or {} for e in truth["episodes"]]
    phases = [p for p in phases if p.get("action") is not None]
    actions = np.array([p["action"] / STEP_S for p in phases])
    for j, (_, end) in enumerate(runs):
        if len(actions) and np.abs(actions - end).min() <= 2:
            phase = phases[int(np.abs(actions - end).argmin())]
            onsets[j] = _row(phase.get("prep_onset")), _row(phase.get("cue_onset"))
    spans = [
        (int(np.floor(d["start"] / STEP_S)), int(np.ceil((d["start"] + d["duration"]) / STEP_S)))
        for d in truth["distractors"]
    ]
    return onsets, np.array(spans, np.int64).reshape(-1, 2)


def session_truth(data: PolicyData, paths: list[Path], classifier: str) -> list[tuple]:
    """Per session of `data` its "go" runs, their (prep, cue) onset rows and its distractor rows."""
    every = data.samples[classifier]
    out = []
    for s, path in enumerate(paths):
        runs = go_runs(np.sort(every.row[(every.session == s) & (every.label == GO)]).astype(np.int64))
        out.append((runs, *truth_of(path, classifier, runs)))
    return out


def locations_of(samples: SampleSet, truth: list[tuple]) -> np.ndarray:
    """LOCATIONS index of every sample (its session's `session_truth`)."""
    out = np.empty(len(samples), np.int64)
    for s in np.unique(samples.session):
        at = np.flatnonzero(samples.session == s)
        out[at] = locate(samples.row[at], *truth[s])
    return out


def before_prep(samples: SampleSet, truth: list[tuple]) -> np.ndarray:
    """True for the "go" samples whose window ends before their episode's prep onset (whatever band they
    are in): nothing in the participant shows the coming start yet."""
    out = np.zeros(len(samples), bool)
    for s in np.unique(samples.session):
        at = np.flatnonzero(samples.session == s)
        rows = samples.row[at].astype(np.int64)
        runs, onsets, _ = truth[s]
        for (first, end), (prep, _) in zip(runs, onsets, strict=True):
            out[at] |= (rows >= first) & (rows < end) & (rows < prep)
    return out


PROFILE_FIELDS = ("idiosyncratic_cue", "cue_strength", "cue_lead_s", "distractor_rate_per_min", "body_scale")


def profile_of(path: Path) -> dict:
    """The few profile fields of a simulated participant that bear on a start cue (empty: no sidecar)."""
    sidecar = path.with_suffix(".truth.json")
    if not sidecar.is_file():
        return {}
    profile = json.loads(sidecar.read_text())["profile"]
    return {k: profile.get(k) for k in PROFILE_FIELDS}


def location_table(where: np.ndarray, wrong: np.ndarray) -> list[dict]:
    """Per location: windows, errors, share of all errors (%), error rate there (%)."""
    total = max(int(wrong.sum()), 1)
    rows = []
    for i, name in enumerate(LOCATIONS):
        at = where == i
        errors = int((wrong & at).sum())
        rows.append(
            {
                "location": name,
                "windows": int(at.sum()),
                "errors": errors,
                "share_of_errors_pct": round(100.0 * errors / total, 1),
                "error_rate_pct": round(100.0 * errors / max(int(at.sum()), 1), 1),
            }
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", nargs="+", help="folders or FACT files (participant CV, or the training set)")
    parser.add_argument("--heldout", help="folder of FACT files of another population to test on")
    parser.add_argument("--context", action="append", choices=tuple(CONTEXT_RULES), default=[])
    parser.add_argument("--classifier", choices=CLASSIFIERS[:-1], default="episode_start")
    parser.add_argument("--labels", choices=LABEL_RULES, default=EXCHANGE_LABELS)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--drop-before-prep",
        action="store_true",
        help="leave out of training and test the go windows that end before the prep onset (truth sidecars)",
    )
    parser.add_argument("--json", help="write the accuracies and location tables here")
    args = parser.parse_args()
    set_torch_threads(1)
    started = time.perf_counter()
    train = PolicyData.load(args.data, progress=False, labels=args.labels)
    held = PolicyData.load([args.heldout], progress=False, labels=args.labels) if args.heldout else None
    test_paths = resolve_data_paths([args.heldout] if held else args.data)
    truth = session_truth(held or train, test_paths, args.classifier)
    train_truth = session_truth(train, resolve_data_paths(args.data), args.classifier) if held else truth
    where = "held-out" if held else "participant CV"
    classifier, rules = args.classifier, args.context
    print(
        f"# {where}, train {train.fingerprint} ({len(train.names)} sessions), {classifier}, context {rules}"
    )
    accuracy: dict[str, list[float]] = {}
    wrong: dict[str, list[np.ndarray]] = {}
    places: list[np.ndarray] = []
    sessions: list[np.ndarray] = []
    for fold, (rng, train_s, test_s, test_data, seed) in enumerate(
        splits(train, held, classifier, 0, args.seed)
    ):
        if args.drop_before_prep:  # a label read from the participant: no "go" before the wind-down
            train_s = train_s.take(np.flatnonzero(~before_prep(train_s, train_truth)))
            test_s = test_s.take(np.flatnonzero(~before_prep(test_s, truth)))
        fit = make_from(train, scored(classifier, train_s, rng), rng, True, rules)
        test = scored(classifier, test_s, rng)
        tw, tc, ty = make_from(test_data, test, rng, False, rules)
        places.append(locations_of(test, truth))
        sessions.append(test.session)
        for name, p in fit_all(fit, (tw, tc), len(classes_of(classifier)), seed, rules).items():
            accuracy.setdefault(name, []).append(float(np.mean(p.argmax(axis=1) == ty)))
            wrong.setdefault(name, []).append(p.argmax(axis=1) != ty)
        done = " ".join(f"{n}={100 * v[-1]:.1f}" for n, v in accuracy.items())
        print(f"FOLD {classifier} {fold + 1} {time.perf_counter() - started:.0f}s {done}", flush=True)
    report = {"where": where, "classifier": classifier, "train_sessions": len(train.names)}
    report |= {"seed": args.seed, "context": rules, "drop_before_prep": args.drop_before_prep}
    report |= {"locations": list(LOCATIONS), "models": {}}
    all_places = np.concatenate(places)
    for name, values in accuracy.items():
        folds = " ".join(f"{100 * v:.1f}" for v in values)
        print(f"ACC {where} {classifier} {name} {100 * np.mean(values):.1f} [{folds}]", flush=True)
        table = location_table(all_places, np.concatenate(wrong[name]))
        report["models"][name] = {"accuracy_pct": [round(100 * v, 1) for v in values], "locations": table}
    for name in accuracy:
        for row in report["models"][name]["locations"]:
            print(
                f"LOC {name} {row['location']!r} windows={row['windows']} errors={row['errors']} "
                f"share={row['share_of_errors_pct']} rate={row['error_rate_pct']}"
            )
    all_sessions = np.concatenate(sessions)
    report["sessions"] = []
    for s in np.unique(all_sessions):
        at = all_sessions == s
        errors = {
            name: [int(((all_places == i) & at & np.concatenate(w)).sum()) for i in range(len(LOCATIONS))]
            for name, w in wrong.items()
        }
        entry = {"name": test_paths[s].name, "windows": int(at.sum()), "errors_by_location": errors}
        report["sessions"].append(entry | profile_of(test_paths[s]))
    report["seconds"] = round(time.perf_counter() - started)
    print(f"# {report['seconds']} s")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
