"""The FACT-processed CSV schema: 148 canonical column names and the categorical enums.

See docs/DATA.md for the full mapping. Canonical names are the names of a clean
148-field header; the published files' quirky header is reproduced by
`QUIRKY_HEADER_LINE`.
"""

from __future__ import annotations

from enum import Enum

from policy.keypoints import KEYPOINT_FIELDS, KEYPOINT_NAMES


class FactEnum(str, Enum):
    """A categorical FACT value; `.value` is the exact text written in the CSV."""

    @classmethod
    def texts(cls) -> list[str]:
        return [member.value for member in cls]

    @property
    def code(self) -> int:
        """Small integer code (position in the enum) used in arrays and the store."""
        return list(type(self)).index(self)

    @classmethod
    def from_code(cls, code: int) -> FactEnum | None:
        return None if code < 0 else list(cls)[code]


class Status(FactEnum):
    """Episode phase, in the order the phases follow."""

    TO_PARTICIPANT = "TO PARTICIPANT"
    PARTICIPANT_HANDOVER = "PARTICIPANT HANDOVER"
    ROTATE_TO_OPERATOR = "ROTATE TO OPERATOR"
    TO_OPERATOR = "TO OPERATOR"
    OPERATOR_HANDOVER = "OPERATOR HANDOVER"
    ROTATE_TO_PARTICIPANT = "ROTATE TO PARTICIPANT"


class Quality(FactEnum):
    """Handover quality. Files write `N/A` (code -1) for unlabelled or neutral episodes."""

    GOOD = "GOOD"
    BAD = "BAD"
    NEUTRAL = "NEUTRAL"


class HandoverType(FactEnum):
    ROBOT_TO_HUMAN = "ROBOT TO HUMAN"
    HUMAN_TO_ROBOT = "HUMAN TO ROBOT"
    BOTH = "BOTH"


class ArmStatus(FactEnum):
    STATIONARY = "STATIONARY"
    REACHING = "REACHING"
    TUCKING = "TUCKING"


class BaseStatus(FactEnum):
    STATIONARY = "STATIONARY"
    TO_OPERATOR = "TO OPERATOR"
    ROTATING = "ROTATING"
    TO_PARTICIPANT = "TO PARTICIPANT"


class Otp(FactEnum):
    """Object transfer position, from the robot's view (LEFT is the participant's right)."""

    LEFT = "LEFT"
    MIDDLE = "MIDDLE"
    RIGHT = "RIGHT"


MISSING_TEXT = "N/A"
MISSING_CODE = -1

EPISODE_COLUMN = "episode"
TIME_COLUMN = "time (s)"

# Categorical columns 2-7, in file order, with their enums.
CATEGORICAL_COLUMNS: tuple[tuple[str, type[FactEnum]], ...] = (
    ("status", Status),
    ("handover quality", Quality),
    ("handover type", HandoverType),
    ("arm status", ArmStatus),
    ("base status", BaseStatus),
    ("handover status", Otp),
)

_EMOTIONS = (
    "neutral",
    "happy",
    "sad",
    "surprise",
    "fear",
    "disgust",
    "anger",
    "contempt",
    "valence",
    "arousal",
)


def _pose_columns(fields: tuple[str, ...]) -> list[str]:
    return [f"{kp} ({field})" for kp in KEYPOINT_NAMES for field in fields]


# Numeric (float64) columns 8-147, in file order.
NUMERIC_COLUMNS: tuple[str, ...] = tuple(
    ["base (linear)", "base (angular)", "arm (linear)", "base (x)", "base (y)", "base (theta)"]
    + [f"gripper ({a})" for a in ("x", "y", "z", "qx", "qy", "qz", "qw")]
    + [f"handover_goal ({a})" for a in ("x", "y", "z", "qx", "qy", "qz", "qw")]
    + [f"{e} (global)" for e in _EMOTIONS]
    + [f"{e} (fetch)" for e in _EMOTIONS]
    + _pose_columns(KEYPOINT_FIELDS)
)

COLUMNS: tuple[str, ...] = (
    (EPISODE_COLUMN, TIME_COLUMN) + tuple(name for name, _ in CATEGORICAL_COLUMNS) + NUMERIC_COLUMNS
)
NUM_COLUMNS = len(COLUMNS)
FIRST_NUMERIC = 8  # file index of the first numeric column
FIRST_POSE = COLUMNS.index("nose (x)")  # 48
NUMERIC_INDEX = {name: i for i, name in enumerate(NUMERIC_COLUMNS)}

assert NUM_COLUMNS == 148 and FIRST_POSE == 48

# Pairs the published files wrote as one header field each.
MERGED_HEADER_PAIRS: tuple[tuple[str, str], ...] = (
    ("gripper (z)", "gripper (qx)"),
    ("handover_goal (z)", "handover_goal (qx)"),
)


def _quirky_header_line() -> str:
    fields: list[str] = []
    skip = {second for _, second in MERGED_HEADER_PAIRS}
    firsts = dict(MERGED_HEADER_PAIRS)
    for name in COLUMNS:
        if name in skip:
            continue
        fields.append(f"|{name}, {firsts[name]}|" if name in firsts else name)
    return ",".join(fields)


QUIRKY_HEADER_LINE = _quirky_header_line()
CLEAN_HEADER_LINE = ",".join(COLUMNS)


def canonical_name(header_field: str) -> str:
    """Map a header field of any accepted style (`|gripper (z)`, ` gripper (qx)|`) to its canonical name."""
    return header_field.strip().strip("|").strip()


def sql_name(column: str) -> str:
    """Readable SQL identifier for a FACT column: `gripper (qx)` -> `gripper_qx`, `time (s)` -> `time_s`."""
    out = column.replace(" (", "_").replace(")", "").replace(" ", "_")
    return out
