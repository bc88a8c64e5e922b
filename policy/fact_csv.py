"""Read FACT-processed CSV files (see docs/DATA.md and FACT_FORMAT); the writer is in `fact_csv_write`.

Parsing and checking run in Arrow's C++ code, piece by piece on a thread pool:
a one-hour session is 36,000 rows x 148 columns (~5 million numbers, ~100 MB),
far too slow to do cell by cell in Python. The slow, precise Python path runs
only to explain a bad file.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv

from policy.fact_csv_write import (  # noqa: F401  (the writer's API, re-exported)
    CHUNK_ROWS,
    THREADS,
    HeaderStyle,
    fact_csv_body,
    fact_csv_bytes,
    fact_csv_parts,
    write_fact_chunks,
    write_fact_csv,
)
from policy.fact_schema import (
    CATEGORICAL_COLUMNS,
    COLUMNS,
    FIRST_NUMERIC,
    MERGED_HEADER_PAIRS,
    MISSING_TEXT,
    NUM_COLUMNS,
    canonical_name,
)
from policy.fact_session import FactSession
from policy.float_text import format_floats, format_ints

_MERGED_FIELDS = {f"{a}, {b}": (a, b) for a, b in MERGED_HEADER_PAIRS}
_FLOAT_COLUMNS = (1, *range(FIRST_NUMERIC, NUM_COLUMNS))
# The body is parsed in pieces of about this size (at least 2 per thread), so
# that pieces parse on both cores while the importer inserts earlier ones.
_PIECE_BYTES = 8 << 20
_MIN_PIECES = 2 * THREADS


class FactFormatError(ValueError):
    """A file is not FACT: names the file, the 1-based line and the column."""

    def __init__(self, path: str, problem: str, line: int | None = None, column: str | None = None):
        self.path, self.problem, self.line, self.column = path, problem, line, column
        where = [path]
        if line is not None:
            where.append(f"line {line}")
        if column is not None:
            where.append(f"column {column!r}")
        super().__init__(f"{': '.join([', '.join(where)])}: {problem}")


class _BadCell(Exception):
    """A bad value at a row of a piece; turned into a FactFormatError with the file's line."""

    def __init__(self, problem: str, row: int, column: str | None):
        super().__init__(problem)
        self.problem, self.row, self.column = problem, row, column


def read_fact_csv(path: str | Path) -> FactSession:
    return read_fact_bytes(read_file_bytes(path), name=Path(path).stem, source=str(path))


def read_file_bytes(path: str | Path) -> bytes:
    try:
        return Path(path).read_bytes()
    except OSError as exc:
        raise FactFormatError(str(path), f"cannot read file ({exc.strerror})") from exc


def read_fact_bytes(data: bytes, name: str, source: str | None = None) -> FactSession:
    with ThreadPoolExecutor(THREADS) as pool:
        _, reading = start_reading(data, name, source, pool)
        chunks = list(reading)
        for chunk in chunks:
            chunk.session.verbatim = chunk.verbatim.result()
    return FactSession.concat([c.session for c in chunks])


@dataclass
class ParsedChunk:
    """Consecutive rows of a file, every value parsed and checked.

    `verbatim` (the cells whose text is not the canonical formatting of their
    value, rows counted from the chunk's first) is still being found on the
    pool: finding them means formatting every number back to text, the slowest
    part of reading, and an importer inserts the values meanwhile.
    """

    session: FactSession
    verbatim: Future[dict[tuple[int, int], str]]


def start_reading(
    data: bytes, name: str, source: str | None, pool: ThreadPoolExecutor
) -> tuple[FactSession, Iterator[ParsedChunk]]:
    """Check the header now, then parse the body in pieces on `pool`.

    Returns a session without rows that carries the name, header line and line
    ending, and the chunks in file order. A bad row raises FactFormatError when
    its chunk is reached, so a consumer that stops there has seen only the
    rows before it.
    """
    source = source or name
    header_end = data.find(b"\n")
    if header_end < 0:
        raise FactFormatError(source, "no header line (file is empty or has no line break)", line=1)
    raw_header = data[:header_end]
    terminator = "\r\n" if raw_header.endswith(b"\r") else "\n"
    try:
        header_line = raw_header.rstrip(b"\r").decode("utf-8")
    except UnicodeDecodeError as exc:
        raise FactFormatError(source, "header is not UTF-8 text", line=1) from exc
    _check_header(header_line, source)
    template = FactSession.empty(name, 0)
    template.header_line, template.line_terminator = header_line, terminator
    template.final_newline = data.endswith(b"\n")
    pieces = _split_lines(data, header_end + 1)
    jobs = [pool.submit(_parse_piece, data, start, stop, template, source, pool) for start, stop in pieces]
    return template, _in_order(jobs)


def _in_order(jobs: list[Future]) -> Iterator[ParsedChunk]:
    try:
        for job in jobs:
            yield job.result()
    finally:
        for job in jobs:  # the consumer stopped early (a bad row): drop pieces not started
            job.cancel()


def _split_lines(data: bytes, body_start: int) -> list[tuple[int, int]]:
    """Byte ranges of whole lines covering the body; one empty range for an empty body."""
    size = len(data) - body_start
    target = max(1, min(_PIECE_BYTES, size // _MIN_PIECES))
    pieces, start = [], body_start
    while start < len(data):
        cut = data.find(b"\n", start + target)
        stop = len(data) if cut < 0 else cut + 1
        pieces.append((start, stop))
        start = stop
    return pieces or [(body_start, body_start)]


def _check_header(header_line: str, source: str) -> None:
    if header_line.startswith("\ufeff"):
        raise FactFormatError(
            source,
            "the file starts with a byte-order mark (U+FEFF, as Excel saves CSV); FACT files have none",
            line=1,
        )
    try:
        fields = next(csv.reader([header_line], delimiter=",", quotechar="|"), [])
    except csv.Error as exc:  # e.g. a field past the csv module's size limit
        raise FactFormatError(source, f"header is not a FACT header ({exc})", line=1) from None
    names: list[str] = []
    for field in fields:
        names.extend(_MERGED_FIELDS.get(field.strip(), (field,)))
    names = [canonical_name(n) for n in names]
    for i, (got, want) in enumerate(zip(names, COLUMNS)):
        if got != want:
            raise FactFormatError(
                source, f"header field {i + 1} is {got!r}, expected {want!r}", line=1, column=got
            )
    if len(names) != NUM_COLUMNS:
        raise FactFormatError(source, f"header has {len(names)} column names, expected {NUM_COLUMNS}", line=1)


def _parse_piece(
    data: bytes, start: int, stop: int, template: FactSession, source: str, pool: ThreadPoolExecutor
) -> ParsedChunk:
    piece = memoryview(data)[start:stop]
    try:
        _check_lines(data, start, stop, template.line_terminator)
        columns = _parse_body(piece).columns
        episode = _parse_episode(columns[0])
        categories = np.empty((len(episode), len(CATEGORICAL_COLUMNS)), np.int8)
        for k, (col_name, enum) in enumerate(CATEGORICAL_COLUMNS):
            categories[:, k] = _parse_categorical(columns[2 + k], col_name, enum)
        texts, floats = _parse_floats(columns)
        _check_times(columns[1], floats[0])
    except _BadCell as bad:
        line = data.count(b"\n", 0, start) + 1 + bad.row
        raise FactFormatError(source, bad.problem, line, bad.column) from None
    except (pa.ArrowInvalid, UnicodeDecodeError) as exc:
        _explain_bad_rows(piece, source, first_line=data.count(b"\n", 0, start) + 1)
        raise FactFormatError(source, f"not a valid CSV body ({exc})") from exc
    session = FactSession(
        name=template.name,
        episode=episode,
        time=floats[0].copy(),
        categories=categories,
        numeric=np.ascontiguousarray(floats[1:].T),  # rows x columns, writable
        header_line=template.header_line,
        line_terminator=template.line_terminator,
        final_newline=template.final_newline,
    )
    return ParsedChunk(session, pool.submit(_verbatim_cells, columns[0], episode, texts, floats))


def _check_lines(data: bytes, start: int, stop: int, terminator: str) -> None:
    """What the fast parser would pass over silently and a writer could not give back: a blank line, a
    line ending unlike the header's, a quoted cell (Python's csv module quotes none of FACT's values)."""
    quote = data.find(b"|", start, stop)
    if quote >= 0:
        raise _cell_at(data, start, quote, "a quoted cell ('|'): FACT rows quote no values")
    body = np.frombuffer(data, np.uint8, count=stop - start, offset=start)
    ends = np.flatnonzero(body == 10)
    crlf = terminator == "\r\n"
    returns = np.count_nonzero(body == 13)
    content = np.diff(ends, prepend=-1) - 1 - crlf  # length of each line without its ending
    if (
        returns == (len(ends) if crlf else 0)
        and (not crlf or (body[ends - 1] == 13).all())
        and (content > 0).all()
    ):
        return
    for row, end in enumerate(ends.tolist()):  # slow path: say which line is wrong
        line_start = start + (int(ends[row - 1]) + 1 if row else 0)
        text = data[line_start : start + end + 1]
        if text in (b"\n", b"\r\n"):
            raise _BadCell("an empty line", row, None)
        if text.endswith(b"\r\n") != crlf:
            ending, expected = ("\\r\\n", "\\n") if not crlf else ("\\n", "\\r\\n")
            raise _BadCell(f"the line ends with {ending}, the header with {expected}", row, None)
        stray = text.find(b"\r", 0, len(text) - 1 - crlf)
        if stray >= 0:
            raise _cell_at(data, start, line_start + stray, "a carriage return (\\r) inside the line")
    last_line = start + int(ends[-1]) + 1 if len(ends) else start  # the last line, without an ending
    stray = data.find(b"\r", last_line, stop)
    if stray < 0:
        raise _BadCell("line endings unlike the header's", len(ends), None)
    raise _cell_at(data, start, stray, "a carriage return (\\r) inside the line")


def _cell_at(data: bytes, piece_start: int, offset: int, problem: str) -> _BadCell:
    """A `_BadCell` for the byte at `offset`: its row in the piece and the column it falls in."""
    line_start = data.rfind(b"\n", piece_start, offset) + 1 or piece_start
    row = data.count(b"\n", piece_start, offset)
    k = data.count(b",", line_start, offset)
    return _BadCell(problem, row, COLUMNS[k] if k < NUM_COLUMNS else None)


def _parse_body(piece: memoryview) -> pa.Table:
    names = [f"c{i}" for i in range(NUM_COLUMNS)]
    if len(piece) == 0:
        return pa.table({n: pa.array([], pa.string()) for n in names})
    return pacsv.read_csv(
        pa.BufferReader(pa.py_buffer(piece)),
        read_options=pacsv.ReadOptions(column_names=names, use_threads=False),  # pieces run in parallel
        parse_options=pacsv.ParseOptions(delimiter=",", quote_char="|", newlines_in_values=False),
        convert_options=pacsv.ConvertOptions(
            column_types={n: pa.string() for n in names},
            strings_can_be_null=False,
            quoted_strings_can_be_null=False,
        ),
    )


def _explain_bad_rows(piece: memoryview, source: str, first_line: int) -> None:
    """Slow path: find the first row the fast parser choked on and say what is wrong with it."""
    try:
        text = bytes(piece).decode("utf-8")
    except UnicodeDecodeError as exc:
        raw = bytes(piece)
        bad = _cell_at(raw, 0, exc.start, f"not UTF-8 text (byte 0x{raw[exc.start]:02x})")
        raise FactFormatError(source, bad.problem, first_line + bad.row, bad.column) from None
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=",", quotechar="|")
    try:
        for row in reader:
            if row and len(row) != NUM_COLUMNS:
                raise FactFormatError(
                    source,
                    f"expected {NUM_COLUMNS} fields, found {len(row)}",
                    line=first_line + reader.line_num - 1,
                )
    except csv.Error:  # a cell past the csv module's field limit (Arrow: a row larger than its block)
        line = first_line + reader.line_num - 1
        fields = text.splitlines()[reader.line_num - 1].split(",")
        k = max(range(len(fields)), key=lambda i: len(fields[i]))
        column = COLUMNS[k] if k < NUM_COLUMNS else None
        raise FactFormatError(
            source, f"a {len(fields[k]):,}-character cell: not a FACT value", line, column
        ) from None


def _parse_episode(column: pa.ChunkedArray) -> np.ndarray:
    try:
        values = pc.cast(column, pa.int64())
    except pa.ArrowInvalid:
        bad = pc.invert(pc.match_substring_regex(column, r"^-?[0-9]{1,18}$"))
        row = pc.indices_nonzero(bad)[0].as_py() if pc.any(bad).as_py() else 0
        raise _BadCell(f"episode {_shown(column[row].as_py())} is not an integer", row, COLUMNS[0]) from None
    return values.to_numpy()


def _parse_categorical(column: pa.ChunkedArray, col_name: str, enum: type) -> np.ndarray:
    texts = enum.texts()
    codes = pc.index_in(column, value_set=pa.array(texts + [MISSING_TEXT]))
    unknown = pc.is_null(codes)
    if pc.any(unknown).as_py():
        row = pc.indices_nonzero(unknown)[0].as_py()
        bad = column[row].as_py()
        raise _BadCell(
            f"unknown {col_name} value {_shown(bad)} (expected one of {', '.join(texts + [MISSING_TEXT])})",
            row,
            col_name,
        )
    out = codes.to_numpy().astype(np.int8)
    out[out == len(texts)] = -1
    return out


def _parse_floats(columns: list[pa.ChunkedArray]) -> tuple[pa.Array, np.ndarray]:
    """The texts of the 141 float columns end to end (column after column) and their values, (141, rows).

    One Arrow call per piece instead of one per column: at ~10 us per call from
    Python, per-column calls cost more than the work on a few thousand rows.
    """
    rows = len(columns[0])
    chunks = [chunk for j in _FLOAT_COLUMNS for chunk in columns[j].chunks]
    texts = pa.concat_arrays(chunks or [pa.array([], pa.string())])
    try:
        values = pc.cast(texts, pa.float64()).to_numpy()  # fast path: no missing values
    except pa.ArrowInvalid:  # N/A, blanks or a bad cell: column by column, which names a bad one
        values = np.concatenate([_parse_numeric(columns[j], j) for j in _FLOAT_COLUMNS])
    return texts, values.reshape(len(_FLOAT_COLUMNS), rows)


def _parse_numeric(column: pa.ChunkedArray, j: int) -> np.ndarray:
    try:
        floats = pc.cast(column, pa.float64())  # fast path: no missing values
    except pa.ArrowInvalid:
        floats = _parse_numeric_with_missing(column, j)
    values = floats.to_numpy(zero_copy_only=False)
    if values.dtype != np.float64 or floats.null_count:
        values = pc.fill_null(floats, np.nan).to_numpy(zero_copy_only=False)
    return values


def _parse_numeric_with_missing(column: pa.ChunkedArray, j: int) -> pa.ChunkedArray:
    missing = pc.or_(pc.equal(column, MISSING_TEXT), pc.equal(column, ""))
    cleaned = pc.if_else(missing, pa.scalar(None, pa.string()), column)
    try:
        return pc.cast(cleaned, pa.float64())
    except pa.ArrowInvalid:
        for row, text in enumerate(cleaned.to_pylist()):
            if text is not None and not _is_number(text):
                raise _BadCell(f"{_shown(text)} is not a number", row, COLUMNS[j]) from None
        raise


def _is_number(text: str) -> bool:
    """What the fast parser reads as a float (Python's `float` also takes blanks and `_`, Arrow does not)."""
    try:
        float(text)
    except ValueError:
        return False
    return text.strip() == text and "_" not in text


def _shown(text: str, limit: int = 40) -> str:
    """A cell's text for an error message: quoted, and cut if long."""
    return repr(text) if len(text) <= limit else f"{text[:limit]!r}... ({len(text):,} characters)"


def _check_times(texts: pa.ChunkedArray, times: np.ndarray) -> None:
    """`time (s)` is a session time: a finite number (the database's REAL column cannot hold NaN)."""
    bad = ~np.isfinite(times)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise _BadCell(f"time {_shown(texts[row].as_py())} is not a finite number", row, COLUMNS[1])


def _verbatim_cells(
    episode_texts: pa.ChunkedArray, episode: np.ndarray, float_texts: pa.Array, floats: np.ndarray
) -> dict[tuple[int, int], str]:
    """(row, file column) -> source text, for every cell not written as its value's canonical text."""
    cells: dict[tuple[int, int], str] = {}
    rows = len(episode)
    for texts, canonical, column_of in [
        (episode_texts, format_ints(episode), lambda _: 0),
        (float_texts, format_floats(floats.ravel()), lambda k: _FLOAT_COLUMNS[k]),
    ]:
        differs = pc.not_equal(texts, canonical)
        if pc.any(differs).as_py():
            at = pc.indices_nonzero(differs)
            for i, text in zip(at.to_pylist(), pc.take(texts, at).to_pylist()):
                cells[(i % rows, column_of(i // rows))] = text
    return cells
