"""Write FACT-processed CSV files (see docs/DATA.md), fast and byte-exact.

Rows are formatted in Arrow's C++ code, chunk by chunk on a thread pool (the
formatter releases the GIL), so a one-hour session (36,000 rows x 148
columns, ~5 million numbers) is written in about a second on two cores, and a
caller that produces the chunks (an export reading them from the database)
works meanwhile.
"""

from __future__ import annotations

from collections import defaultdict, deque
from collections.abc import Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from enum import Enum
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from policy.fact_schema import (
    CATEGORICAL_COLUMNS,
    CLEAN_HEADER_LINE,
    FIRST_NUMERIC,
    MISSING_TEXT,
    QUIRKY_HEADER_LINE,
)
from policy.fact_session import FactSession
from policy.float_text import format_floats, format_ints, replace_cells, string_buffers

THREADS = 2  # the lab machines have 2 cores


class HeaderStyle(str, Enum):
    QUIRKY = "quirky"  # as in the published files (byte-compatible with their tools)
    CLEAN = "clean"  # 148 plain names
    SOURCE = "source"  # whatever header line the session was read with


# Rows formatted per task: small enough that a producer (the database read of
# an export) overlaps with formatting, large enough that Arrow's per-call
# overhead does not show (measured: 2,000-row chunks cost ~5% more CPU).
CHUNK_ROWS = 4000


def write_fact_csv(
    session: FactSession, path: str | Path, header: HeaderStyle | str = HeaderStyle.QUIRKY
) -> None:
    write_fact_chunks(session.row_chunks(CHUNK_ROWS), path, header)


def fact_csv_bytes(session: FactSession, header: HeaderStyle | str = HeaderStyle.QUIRKY) -> bytes:
    return b"".join(fact_csv_parts(session.row_chunks(CHUNK_ROWS), header))


def write_fact_chunks(
    chunks: Iterable[FactSession], path: str | Path, header: HeaderStyle | str = HeaderStyle.QUIRKY
) -> None:
    """Write a session that arrives as consecutive row chunks (e.g. read from a database).

    At least one chunk (it may be empty); header line and line terminator are the
    first chunk's. If a chunk fails, no partial file is left behind.
    """
    path = Path(path)
    out = open(path, "wb")  # a path that cannot be written fails here, untouched
    try:
        with out:
            for part in fact_csv_parts(chunks, header):
                out.write(part)
    except BaseException:
        path.unlink(missing_ok=True)
        raise


def fact_csv_parts(
    chunks: Iterable[FactSession], header: HeaderStyle | str = HeaderStyle.QUIRKY
) -> Iterator[bytes | memoryview]:
    """The file's bytes in order: the header line, then each chunk's rows.

    Chunks are formatted on a thread pool (Arrow's formatter releases the GIL)
    while the caller's iterator produces the next ones.
    """
    chunks = iter(chunks)
    first = next(chunks, None)
    if first is None:
        raise ValueError("a FACT file needs at least one chunk of rows (it may be empty)")
    parts = _formatted_parts(first, chunks, header)
    if first.final_newline:
        yield from parts
    else:  # the source's last row had no line ending
        yield from _without_final_terminator(parts, first.line_terminator.encode())


def _without_final_terminator(
    parts: Iterator[bytes | memoryview], terminator: bytes
) -> Iterator[bytes | memoryview]:
    """`parts`, each held back until a later non-empty one shows it is not the last; the last one trimmed."""
    held: bytes | memoryview = b""
    for part in parts:
        if len(part):
            if len(held):
                yield held
            held = part
    yield held[: len(held) - len(terminator)] if bytes(held[-len(terminator) :]) == terminator else held


def _formatted_parts(
    first: FactSession, chunks: Iterator[FactSession], header: HeaderStyle | str
) -> Iterator[bytes | memoryview]:
    yield _header_line(first, HeaderStyle(header)).encode() + first.line_terminator.encode()
    with ThreadPoolExecutor(THREADS) as pool:
        pending: deque[Future] = deque([pool.submit(fact_csv_body, first)])
        for chunk in chunks:
            pending.append(pool.submit(fact_csv_body, chunk))
            if len(pending) > 2 * THREADS:  # bound the memory held by finished chunks
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()


def _header_line(session: FactSession, style: HeaderStyle) -> str:
    return {
        HeaderStyle.QUIRKY: QUIRKY_HEADER_LINE,
        HeaderStyle.CLEAN: CLEAN_HEADER_LINE,
        HeaderStyle.SOURCE: session.header_line,
    }[style]


def fact_csv_body(session: FactSession) -> memoryview:
    """The session's rows as file bytes, each ending with its line terminator (no header).

    The 140 numbers of all rows are formatted in one call, row-major, and
    joined per row as a list; the eight leading cells are joined on the side.
    The value buffer of the final string array is the file body: no Python
    string per row or cell.
    """
    n, width = session.numeric.shape
    if n == 0:
        return memoryview(b"")
    lead, numbers = _text_cells(session)
    row_offsets = pa.array(np.arange(0, n * width + 1, width, dtype=np.int32))
    number_rows = pc.binary_join(pa.ListArray.from_arrays(row_offsets, numbers), ",")
    lead_rows = pc.binary_join_element_wise(*lead, ",")
    rows = pc.binary_join_element_wise(lead_rows, ",", number_rows, session.line_terminator, "")
    offsets, data = string_buffers(rows)
    return data[offsets[0] : offsets[-1]]


def _text_cells(session: FactSession) -> tuple[list[pa.Array], pa.Array]:
    """The eight leading columns' texts, and every number's text in row-major order."""
    lead: list[pa.Array] = [format_ints(session.episode), format_floats(session.time)]
    for k, (_, enum) in enumerate(CATEGORICAL_COLUMNS):
        lookup = pa.array(enum.texts() + [MISSING_TEXT])
        codes = session.categories[:, k].astype(np.int64)
        codes[codes < 0] = len(lookup) - 1
        lead.append(lookup.take(pa.array(codes)))
    numbers = format_floats(session.numeric.ravel())
    # Verbatim cells: by column among the leading eight, by flat index among the numbers.
    lead_cells: dict[int, dict[int, str]] = defaultdict(dict)
    number_cells: dict[int, str] = {}
    width = session.numeric.shape[1]
    for (row, j), text in session.verbatim.items():
        if j < FIRST_NUMERIC:
            lead_cells[j][row] = text
        else:
            number_cells[row * width + j - FIRST_NUMERIC] = text
    for j, cells in lead_cells.items():
        lead[j] = _with_verbatim(lead[j], cells)
    return lead, _with_verbatim(numbers, number_cells)


def _with_verbatim(text: pa.Array, cells: dict[int, str]) -> pa.Array:
    rows = sorted(cells)
    return replace_cells(text, np.array(rows, np.int64), [_quoted(cells[r]) for r in rows])


def _quoted(text: str) -> str:
    """csv.QUOTE_MINIMAL with quotechar '|', as the published files were written."""
    if any(ch in text for ch in ",|\r\n"):
        return "|" + text.replace("|", "||") + "|"
    return text
