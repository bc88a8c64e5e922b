"""Populations of simulated participants: the ranges `ParticipantProfile.sample` draws from.

A population is a config (a frozen dataclass, or a JSON file with the same
fields) of body sizes and proportions, camera placement (shift, depth, roll,
aspect), handedness, cue strength and timing, idiosyncratic cues, distractor
rate and detector dropouts. Three are built in:

- `default`: the simulator's participants as they were before populations
  (its draws are the same and its truth sidecars carry no population fields),
  with the exchange and crafting times calibrated to the published study's
  autonomous condition (issue 14: `work_mean_s` here, the exchange time in
  participant.py; docs/SIMULATION.md, "Calibration");
- `train`: a broader population to train on (bodies 0.75-1.3 x, the camera
  shifted, rolled and at other depths, more left-handers, weaker and
  later cues, idiosyncratic cues in a third of the participants);
- `heldout`: drawn with DIFFERENT settings, to test on people and set-ups
  not trained on (smaller and larger bodies and other proportions than
  `train`, the camera elsewhere, other cue timings, other idiosyncratic cues,
  more distractors). It was written once, before any model was evaluated on
  it, and is not tuned to.

Ranges are (low, high) of a uniform draw.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path

Range = tuple[float, float]
IDIOSYNCRATIC_CUES: tuple[str, ...] = ("nod", "sit_up", "lean", "scratch", "drink")


@dataclass(frozen=True)
class Population:
    name: str
    right_handed: float = 0.88  # share of right-handed participants
    subtle_share: float = 0.2  # share with subtle cues
    cue_strength: Range = (0.65, 1.0)
    subtle_cue_strength: Range = (0.35, 0.65)
    cue_lead_s: Range = (0.8, 2.3)
    prep_s: Range = (5.5, 7.5)
    raise_prob: Range = (0.15, 0.85)
    work_mean_s: Range = (36.0, 56.0)  # calibrated: the paper's robot waited 25.6 s at the storage desk
    transfer_delay_s: Range = (-1.5, 1.0)
    grasp_scale: Range = (0.8, 1.3)
    distractor_rate_per_min: Range = (0.5, 3.0)
    dropout_rate: Range = (0.003, 0.04)
    body_scale: Range = (0.88, 1.12)  # size in the image (body size and camera distance)
    offset_x: Range = (-0.08, 0.08)  # camera placement: where the body sits in the image
    offset_y: Range = (-0.06, 0.06)
    depth: Range = (0.0, 0.0)  # added to z
    roll_deg: Range = (0.0, 0.0)  # camera roll
    aspect: Range = (1.0, 1.0)  # x stretched by it, y by its inverse
    shoulder_scale: Range = (1.0, 1.0)  # shoulder width against the template
    arm_scale: Range = (1.0, 1.0)  # arm length against the template
    idiosyncratic_share: float = 0.0  # share of participants with an idiosyncratic start cue
    idiosyncratic_cues: tuple[str, ...] = IDIOSYNCRATIC_CUES
    idiosyncratic_amplitude: Range = (0.2, 0.5)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("name", "idiosyncratic_cues"):
                continue
            if isinstance(value, tuple):
                if len(value) != 2 or value[0] > value[1]:
                    raise ValueError(f"population {self.name!r}: {f.name} must be (low, high), got {value}")
            elif not 0.0 <= value <= 1.0:
                raise ValueError(f"population {self.name!r}: {f.name} must be a share in [0, 1], got {value}")
        unknown = [c for c in self.idiosyncratic_cues if c not in IDIOSYNCRATIC_CUES]
        if unknown or not self.idiosyncratic_cues:
            raise ValueError(
                f"population {self.name!r}: idiosyncratic_cues must be some of {', '.join(IDIOSYNCRATIC_CUES)}"
            )

    def as_dict(self) -> dict:
        out = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}

    @classmethod
    def from_dict(cls, raw: dict) -> Population:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(raw) - known)
        if unknown:
            raise ValueError(f"population: unknown setting(s) {', '.join(unknown)}")
        if "name" not in raw:
            raise ValueError("population: needs a name")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in raw.items()})


DEFAULT = Population("default")
TRAIN = Population(
    "train",
    right_handed=0.8,
    subtle_share=0.3,
    cue_strength=(0.55, 1.0),
    subtle_cue_strength=(0.3, 0.6),
    cue_lead_s=(0.6, 2.8),
    prep_s=(4.5, 8.0),
    raise_prob=(0.1, 0.9),
    transfer_delay_s=(-1.8, 1.3),
    grasp_scale=(0.75, 1.4),
    distractor_rate_per_min=(0.5, 3.5),
    dropout_rate=(0.003, 0.05),
    body_scale=(0.75, 1.3),
    offset_x=(-0.18, 0.18),
    offset_y=(-0.15, 0.12),
    depth=(-0.2, 0.2),
    roll_deg=(-6.0, 6.0),
    aspect=(0.93, 1.07),
    shoulder_scale=(0.88, 1.12),
    arm_scale=(0.9, 1.1),
    idiosyncratic_share=0.35,
    idiosyncratic_cues=("nod", "sit_up", "lean"),
)
HELDOUT = Population(
    "heldout",
    right_handed=0.7,
    subtle_share=0.35,
    cue_strength=(0.5, 0.95),
    subtle_cue_strength=(0.3, 0.55),
    cue_lead_s=(0.4, 3.2),
    prep_s=(4.0, 9.0),
    raise_prob=(0.05, 0.7),
    work_mean_s=(70.0, 140.0),
    transfer_delay_s=(-2.0, 1.6),
    grasp_scale=(0.7, 1.5),
    distractor_rate_per_min=(1.5, 4.5),
    dropout_rate=(0.01, 0.07),
    body_scale=(0.6, 0.8),  # smaller in the image than anything in `train` (a farther camera) ...
    offset_x=(-0.25, 0.25),
    offset_y=(0.05, 0.25),  # ... and lower in it
    depth=(0.15, 0.45),
    roll_deg=(-10.0, 10.0),
    aspect=(0.9, 1.1),
    shoulder_scale=(0.8, 1.2),
    arm_scale=(0.85, 1.2),
    idiosyncratic_share=0.5,
    idiosyncratic_cues=("scratch", "drink", "nod"),
    idiosyncratic_amplitude=(0.25, 0.6),
)
POPULATIONS: dict[str, Population] = {p.name: p for p in (DEFAULT, TRAIN, HELDOUT)}


def population_named(name: str) -> Population:
    """A built-in population by name, or a JSON file of population settings."""
    if name in POPULATIONS:
        return POPULATIONS[name]
    path = Path(name)
    if path.suffix == ".json":
        try:
            return Population.from_dict(json.loads(path.read_text()))
        except OSError as exc:
            raise ValueError(f"population file {path}: {exc.strerror}") from None
        except (json.JSONDecodeError, TypeError) as exc:
            raise ValueError(f"population file {path}: {exc}") from None
    raise ValueError(f"unknown population {name!r}; expected one of {', '.join(POPULATIONS)} or a .json file")
