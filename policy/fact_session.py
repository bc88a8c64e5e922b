"""`FactSession`: one FACT-processed session held as typed column arrays.

Values are float64 (numeric columns), int64 (episode) and int8 enum codes
(categorical columns, -1 for `N/A`). `verbatim` keeps the source text of the
rare cells whose text is not the canonical formatting of their value (an
integer written as `0` in a float column, `N/A` in a numeric column), so a
file read and written back is byte-identical.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field, replace

import numpy as np

from policy.fact_schema import (
    CATEGORICAL_COLUMNS,
    COLUMNS,
    FIRST_NUMERIC,
    FIRST_POSE,
    NUMERIC_COLUMNS,
    NUMERIC_INDEX,
    QUIRKY_HEADER_LINE,
    FactEnum,
)
from policy.vocabulary import STEP_S

CATEGORY_INDEX = {name: i for i, (name, _) in enumerate(CATEGORICAL_COLUMNS)}
POSE_SLICE = slice(FIRST_POSE - FIRST_NUMERIC, FIRST_POSE - FIRST_NUMERIC + 100)


@dataclass
class FactSession:
    name: str
    episode: np.ndarray  # int64 (n,)
    time: np.ndarray  # float64 (n,)
    categories: np.ndarray  # int8 (n, 6), CATEGORICAL_COLUMNS order, -1 = N/A
    numeric: np.ndarray  # float64 (n, 140), NUMERIC_COLUMNS order
    verbatim: dict[tuple[int, int], str] = field(default_factory=dict)  # (row, file column) -> text
    header_line: str = QUIRKY_HEADER_LINE
    line_terminator: str = "\r\n"
    final_newline: bool = True  # False: the source's last row had no line ending (written back so)

    def __post_init__(self) -> None:
        n = len(self.episode)
        shapes = {
            "time": (self.time.shape, (n,)),
            "categories": (self.categories.shape, (n, len(CATEGORICAL_COLUMNS))),
            "numeric": (self.numeric.shape, (n, len(NUMERIC_COLUMNS))),
        }
        for what, (got, want) in shapes.items():
            if got != want:
                raise ValueError(f"FactSession {self.name!r}: {what} has shape {got}, expected {want}")

    def __len__(self) -> int:
        return len(self.episode)

    @classmethod
    def empty(cls, name: str, rows: int) -> FactSession:
        """A session of `rows` steps, all values zero and categoricals N/A."""
        return cls(
            name=name,
            episode=np.zeros(rows, np.int64),
            time=np.arange(rows, dtype=np.float64) * STEP_S,
            categories=np.full((rows, len(CATEGORICAL_COLUMNS)), -1, np.int8),
            numeric=np.zeros((rows, len(NUMERIC_COLUMNS)), np.float64),
        )

    @classmethod
    def concat(cls, parts: list[FactSession]) -> FactSession:
        """Consecutive chunks as one session; name, header and line ending from the first."""
        verbatim: dict[tuple[int, int], str] = {}
        first = 0
        for part in parts:
            verbatim.update({(first + row, j): text for (row, j), text in part.verbatim.items()})
            first += len(part)
        return replace(
            parts[0],
            episode=np.concatenate([p.episode for p in parts]),
            time=np.concatenate([p.time for p in parts]),
            categories=np.concatenate([p.categories for p in parts]),
            numeric=np.concatenate([p.numeric for p in parts]),
            verbatim=verbatim,
        )

    def row_slice(self, start: int, stop: int) -> FactSession:
        """Rows [start, stop) as a session of their own (array views; verbatim rows renumbered)."""
        verbatim = {(row - start, j): text for (row, j), text in self.verbatim.items() if start <= row < stop}
        return replace(
            self,
            episode=self.episode[start:stop],
            time=self.time[start:stop],
            categories=self.categories[start:stop],
            numeric=self.numeric[start:stop],
            verbatim=verbatim,
        )

    def row_chunks(self, rows: int) -> Iterator[FactSession]:
        """Consecutive row slices of at most `rows` rows; one empty chunk for an empty session."""
        for start in range(0, max(len(self), 1), rows):
            yield self.row_slice(start, start + rows)

    def codes(self, column: str) -> np.ndarray:
        """Enum codes (int8, -1 = N/A) of a categorical column."""
        return self.categories[:, CATEGORY_INDEX[column]]

    def values(self, column: str) -> np.ndarray:
        """float64 values of a numeric column (a view)."""
        return self.numeric[:, NUMERIC_INDEX[column]]

    def category(self, column: str, row: int) -> FactEnum | None:
        enum = CATEGORICAL_COLUMNS[CATEGORY_INDEX[column]][1]
        return enum.from_code(int(self.codes(column)[row]))

    @property
    def pose(self) -> np.ndarray:
        """(n, 100) view of the 25 keypoints x (x, y, z, confidence)."""
        return self.numeric[:, POSE_SLICE]

    def row_dict(self, row: int) -> dict[str, object]:
        """One row as {canonical column name: typed value}; handy in tests and debugging."""
        out: dict[str, object] = {COLUMNS[0]: int(self.episode[row]), COLUMNS[1]: float(self.time[row])}
        for name, _ in CATEGORICAL_COLUMNS:
            out[name] = self.category(name, row)
        for i, name in enumerate(NUMERIC_COLUMNS):
            out[name] = float(self.numeric[row, i])
        return out
