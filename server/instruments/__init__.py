"""Questionnaire instruments as data files (one JSON file each, shipped as package data; docs/REPORT.md).

An instrument has scales (one screen each on the participant's tablet); a scale has `points` answer
points (1..points), `anchors` (two end labels or one label per point, or per item `left`/`right` for
semantic differentials) and items, some `reverse`-scored. A scale's score is the mean of its items with
reverse items mirrored (`points + 1 - value`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path

WHEN = ("before", "stage", "end")


class InstrumentError(ValueError):
    pass


@dataclass(frozen=True)
class Item:
    id: str
    text: str = ""
    left: str = ""
    right: str = ""
    reverse: bool = False


@dataclass(frozen=True)
class Scale:
    id: str
    title: str
    prompt: str
    points: int
    anchors: tuple[str, ...]
    items: tuple[Item, ...]

    def score(self, answers: dict[str, float]) -> float | None:
        """Mean item score with reverse items mirrored; None unless every item is answered."""
        if any(item.id not in answers for item in self.items):
            return None
        values = [(self.points + 1 - answers[i.id]) if i.reverse else answers[i.id] for i in self.items]
        return sum(values) / len(values)


@dataclass(frozen=True)
class Instrument:
    id: str
    title: str
    when: str
    scales: tuple[Scale, ...]

    def scale(self, scale_id: str) -> Scale:
        for s in self.scales:
            if s.id == scale_id:
                return s
        raise InstrumentError(f"instrument {self.id!r} has no scale {scale_id!r}")

    def as_dict(self) -> dict:
        return {
            "id": self.id,
            "title": self.title,
            "when": self.when,
            "scales": [
                {
                    "id": s.id,
                    "title": s.title,
                    "prompt": s.prompt,
                    "points": s.points,
                    "anchors": list(s.anchors),
                    "items": [
                        {"id": i.id, "text": i.text, "left": i.left, "right": i.right, "reverse": i.reverse}
                        for i in s.items
                    ],
                }
                for s in self.scales
            ],
        }


def parse_instrument(data: dict, source: str) -> Instrument:
    def need(cond: bool, what: str) -> None:
        if not cond:
            raise InstrumentError(f"{source}: {what}")

    need(isinstance(data, dict) and isinstance(data.get("id"), str), "needs a string 'id'")
    need(data.get("when") in WHEN, f"'when' must be one of {', '.join(WHEN)}")
    scales, seen = [], set()
    for s in data.get("scales") or []:
        sid = s.get("id")
        need(isinstance(sid, str) and sid not in seen, f"scale id {sid!r} missing or repeated")
        seen.add(sid)
        points = s.get("points")
        need(isinstance(points, int) and 2 <= points <= 11, f"scale {sid!r}: 'points' must be 2..11")
        anchors = tuple(s.get("anchors") or ())
        items = []
        for it in s.get("items") or []:
            need(
                isinstance(it.get("id"), str) and it["id"] not in seen,
                f"scale {sid!r}: item id missing or repeated",
            )
            seen.add(it["id"])
            need(
                bool(it.get("text")) or (bool(it.get("left")) and bool(it.get("right"))),
                f"item {it['id']!r}: needs 'text' or both 'left' and 'right'",
            )
            items.append(
                Item(
                    it["id"],
                    it.get("text", ""),
                    it.get("left", ""),
                    it.get("right", ""),
                    bool(it.get("reverse", False)),
                )
            )
        need(bool(items), f"scale {sid!r} has no items")
        need(
            len(anchors) in (2, points) or all(i.left for i in items),
            f"scale {sid!r}: 'anchors' needs 2 or {points} labels (or left/right on every item)",
        )
        scales.append(Scale(sid, s.get("title", sid), s.get("prompt", ""), points, anchors, tuple(items)))
    need(bool(scales), "has no scales")
    return Instrument(data["id"], data.get("title", data["id"]), data["when"], tuple(scales))


def load_instrument_file(path: str | Path) -> Instrument:
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InstrumentError(f"{path}: not a readable JSON instrument ({exc})") from None
    return parse_instrument(data, str(path))


@cache
def instruments() -> dict[str, Instrument]:
    """The shipped instruments by id, in file-name order."""
    out = {}
    for entry in sorted(resources.files(__package__).iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".json"):
            inst = parse_instrument(json.loads(entry.read_text(encoding="utf-8")), entry.name)
            out[inst.id] = inst
    return out
