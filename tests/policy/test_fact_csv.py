"""FACT CSV reader/writer: headers, byte-exact round trips, and clear errors for files that are not FACT."""

from __future__ import annotations

import csv
import io
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from policy.fact_csv import (
    CHUNK_ROWS,
    FactFormatError,
    fact_csv_bytes,
    fact_csv_parts,
    read_fact_bytes,
    read_fact_csv,
    write_fact_chunks,
    write_fact_csv,
)
from policy.fact_schema import CLEAN_HEADER_LINE, COLUMNS, QUIRKY_HEADER_LINE, Otp, Status
from policy.float_text import format_floats
from tests.conftest import make_fact_session, with_cell


def test_quirky_header_splits_like_the_published_files():
    # With '|' quoting the header has 146 fields; with pandas' '"' quoting it has 148 names.
    assert "|gripper (z), gripper (qx)|" in QUIRKY_HEADER_LINE
    assert "|handover_goal (z), handover_goal (qx)|" in QUIRKY_HEADER_LINE
    assert len(next(csv.reader([QUIRKY_HEADER_LINE], quotechar="|"))) == 146
    names = next(csv.reader([QUIRKY_HEADER_LINE], quotechar='"'))
    assert len(names) == 148
    assert "|gripper (z)" in names and " gripper (qx)|" in names


@pytest.mark.parametrize("header", ["quirky", "clean"])
def test_both_header_styles_read_to_the_same_values(tmp_path, fact_session, header):
    path = tmp_path / "p1_2022-07-25.csv"
    write_fact_csv(fact_session, path, header=header)
    first_line = path.read_bytes().split(b"\r\n", 1)[0].decode()
    assert first_line == (QUIRKY_HEADER_LINE if header == "quirky" else CLEAN_HEADER_LINE)
    back = read_fact_csv(path)
    assert back.name == "p1_2022-07-25"
    assert np.array_equal(back.numeric, fact_session.numeric)
    assert np.array_equal(back.categories, fact_session.categories)
    assert np.array_equal(back.episode, fact_session.episode)
    assert back.category("status", 0) is Status.TO_PARTICIPANT
    assert back.category("handover status", 0) is Otp.MIDDLE


def test_rows_are_written_as_pythons_csv_module_writes_them(fact_session):
    data = fact_csv_bytes(fact_session).decode()
    reference = io.StringIO()
    writer = csv.writer(reference, quotechar="|", quoting=csv.QUOTE_MINIMAL)
    for i in range(len(fact_session)):
        row = fact_session.row_dict(i)
        writer.writerow(
            ["N/A" if v is None else v.value if hasattr(v, "value") else v for v in (row[c] for c in COLUMNS)]
        )
    assert data.split("\r\n", 1)[1] == reference.getvalue()
    assert "0.30000000000000004" in data  # time (s) as Python float repr


def test_quirky_file_round_trips_byte_for_byte(tmp_path, fact_session):
    text = fact_csv_bytes(fact_session)
    # Cells a float64 alone cannot reproduce: an int in a float column, N/A and blank numbers, 1.50.
    lines = text.split(b"\r\n")
    fields = lines[3].split(b",")
    fields[60], fields[61], fields[62], fields[1] = b"0", b"N/A", b"", b"0.30"
    lines[3] = b",".join(fields)
    odd = b"\r\n".join(lines)
    session = read_fact_bytes(odd, "p1")
    assert math.isnan(session.numeric[2, 61 - 8])
    assert fact_csv_bytes(session, header="source") == odd
    assert fact_csv_bytes(session) == odd  # the source header is the quirky one


def test_a_last_row_without_a_line_ending_is_written_back_without_one(fact_session):
    data = fact_csv_bytes(fact_session).removesuffix(b"\r\n")
    back = read_fact_bytes(data, "x")
    assert not back.final_newline and len(back) == len(fact_session)
    assert fact_csv_bytes(back) == data
    assert b"".join(fact_csv_parts(back.row_chunks(7))) == data  # the last chunk's row, wherever it falls


def test_unix_line_endings_are_kept(fact_session):
    fact_session.line_terminator = "\n"
    data = fact_csv_bytes(fact_session)
    assert b"\r" not in data
    assert fact_csv_bytes(read_fact_bytes(data, "x")) == data


@pytest.mark.parametrize(
    "mutate, expected",
    [
        (lambda d: with_cell(d, 5, 2, b"FLYING"), "line 5, column 'status': unknown status value 'FLYING'"),
        (lambda d: with_cell(d, 7, 50, b"abc"), "line 7, column 'nose (z)': 'abc' is not a number"),
        (lambda d: with_cell(d, 9, 0, b"one"), "line 9, column 'episode': episode 'one' is not an integer"),
        (
            lambda d: with_cell(d, 4, 7, b"UP"),
            "line 4, column 'handover status': unknown handover status value 'UP'",
        ),
        (lambda d: with_cell(d, 12, 147, b"0.5,0.7"), "line 12: expected 148 fields, found 149"),
        (
            lambda d: d.replace(b"base (theta)", b"base (phi)", 1),
            "line 1, column 'base (phi)': header field 14 is 'base (phi)'",
        ),
        (
            lambda d: d.split(b"\r\n", 1)[0].rsplit(b",", 3)[0] + b"\r\n",
            "header has 145 column names, expected 148",
        ),
        (lambda d: b"", "no header line"),
        (lambda d: with_cell(d, 5, 2, b"TO \xff"), "line 5, column 'status': not UTF-8 text (byte 0xff)"),
        (lambda d: with_cell(d, 6, 50, b"|0.5|"), "line 6, column 'nose (z)': a quoted cell ('|')"),
        (lambda d: d.replace(b"\r\n", b"\r\n\r\n", 3), "line 2: an empty line"),
        (lambda d: d + b"\r\n", "line 302: an empty line"),
        (lambda d: d.replace(b"\r\n", b"\n", 3), "line 4: the line ends with \\r\\n, the header with \\n"),
        (lambda d: with_cell(d, 8, 70, b"1\r5"), "line 8, column 'right_eye (z)': a carriage return (\\r)"),
        (lambda d: b"\xef\xbb\xbf" + d, "line 1: the file starts with a byte-order mark"),
    ],
    ids=[
        "status",
        "keypoint",
        "episode",
        "otp",
        "columns",
        "header-name",
        "header-count",
        "empty",
        "utf8",
        "quoted",
        "blank-line",
        "blank-last-line",
        "mixed-endings",
        "stray-cr",
        "bom",
    ],
)
def test_files_that_are_not_fact_are_refused_with_file_line_and_column(
    tmp_path, fact_session, mutate, expected
):
    path = tmp_path / "bad.csv"
    path.write_bytes(mutate(fact_csv_bytes(fact_session)))
    with pytest.raises(FactFormatError) as err:
        read_fact_csv(path)
    assert str(err.value).startswith(str(path))
    assert expected in str(err.value)


@pytest.mark.parametrize(
    "line, column, value, expected",
    [
        (2790, 2, b"FLYING", "line 2790, column 'status': unknown status value 'FLYING'"),
        (2999, 100, b"x1", "line 2999, column 'left_elbow (x)': 'x1' is not a number"),
        (2001, 147, b"0.5,0.7", "line 2001: expected 148 fields, found 149"),
    ],
)
def test_errors_deep_in_a_long_file_name_the_right_line(tmp_path, line, column, value, expected):
    # The body is parsed in pieces on threads; line numbers must still count from the top of the file.
    data = fact_csv_bytes(make_fact_session(rows=3000, episodes=6, seed=1))
    path = tmp_path / "deep.csv"
    path.write_bytes(with_cell(data, line, column, value))
    with pytest.raises(FactFormatError) as err:
        read_fact_csv(path)
    assert str(err.value).startswith(f"{path}, {expected}")


def test_missing_file_is_a_format_error(tmp_path):
    with pytest.raises(FactFormatError, match="cannot read file"):
        read_fact_csv(tmp_path / "nope.csv")


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=1, max_size=50))
def test_vectorised_float_text_matches_python_repr(values):
    assert format_floats(np.array(values)).to_pylist() == [repr(v) for v in values]


@settings(max_examples=100, deadline=None)
@given(
    st.lists(
        st.one_of(
            st.integers(-(10**8), 10**8).map(float), st.floats(allow_nan=True, allow_infinity=True, width=64)
        ),
        min_size=1,
        max_size=80,
    )
)
def test_float_text_matches_repr_in_mostly_integral_columns(values):
    # Columns of zeros and integers (control inputs at rest) take the whole-column path.
    assert format_floats(np.array(values)).to_pylist() == [repr(v) for v in values]


def test_long_session_round_trips(tmp_path):
    session = make_fact_session(rows=3000, episodes=10, seed=3)
    data = fact_csv_bytes(session)
    assert fact_csv_bytes(read_fact_bytes(data, "p")) == data


def test_odd_cells_at_chunk_boundaries_round_trip(tmp_path):
    # The writer formats rows in chunks on threads; cells kept verbatim must land in the right chunk and row.
    session = make_fact_session(rows=2 * CHUNK_ROWS + 7, episodes=5, seed=4)
    lines = fact_csv_bytes(session).split(b"\r\n")
    odd_cells = [(CHUNK_ROWS - 1, 0, b"0001"), (CHUNK_ROWS, 9, b"N/A"), (2 * CHUNK_ROWS + 6, 147, b"1e-3")]
    for row, column, text in odd_cells:
        fields = lines[row + 1].split(b",")
        fields[column] = text
        lines[row + 1] = b",".join(fields)
    odd = b"\r\n".join(lines)
    back = read_fact_bytes(odd, "p")
    assert set(back.verbatim) == {(CHUNK_ROWS - 1, 0), (CHUNK_ROWS, 9), (2 * CHUNK_ROWS + 6, 147)}
    assert fact_csv_bytes(back) == odd
    write_fact_chunks(back.row_chunks(333), tmp_path / "small_chunks.csv")
    assert (tmp_path / "small_chunks.csv").read_bytes() == odd


def test_empty_session_writes_only_the_header():
    from policy.fact_session import FactSession

    assert fact_csv_bytes(FactSession.empty("p", 0), header="clean") == (CLEAN_HEADER_LINE + "\r\n").encode()


def test_a_failing_chunk_leaves_no_partial_file(tmp_path):
    session = make_fact_session(rows=50)

    def chunks():
        yield session
        raise OSError("database went away")

    out = tmp_path / "partial.csv"
    with pytest.raises(OSError, match="went away"):
        write_fact_chunks(chunks(), out)
    assert not out.exists()
    with pytest.raises(IsADirectoryError):
        write_fact_csv(session, tmp_path)  # the error is the user's path, and the directory stays
    assert tmp_path.is_dir()
