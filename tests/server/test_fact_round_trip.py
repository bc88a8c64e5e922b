"""FACT files come back from the study database byte for byte: every text a float cell can hold.

Through the real store (a SQLite file): SQLite's REAL columns give -0.0 back as 0.0 and NaN as NULL,
which the CSV layer alone never sees.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from policy.fact_csv import fact_csv_bytes
from policy.fact_schema import FIRST_NUMERIC, NUM_COLUMNS
from server.fact_io import export_fact_file, import_fact_file, load_fact_session
from server.store import open_store
from tests.conftest import make_fact_session, with_cell

ROWS = 12
# Texts Python's csv module writes for floats, and the other spellings a float cell can hold.
SPECIAL_TEXTS = [
    "-0.0",
    "-0",
    "0",
    "0.0",
    "-0e0",
    "5e-324",
    "-5e-324",
    "4.9e-324",
    "2.2250738585072014e-308",
    "1e-320",
    "inf",
    "-inf",
    "nan",
    "-nan",
    "NaN",
    "Inf",
    "+inf",
    "-Infinity",
    "1e400",
    "-1e400",
    "1e-400",
    "-1e-400",
    "1E5",
    "1e+300",
    "1.7976931348623157e+308",
    "3",
    "-7",
    "3.0",
    "+3",
    ".5",
    "5.",
    "00.5",
    "1.50",
    "0.30000000000000004",
    "1e-05",
    "123456789012345678",
]
FLOATS = st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True, width=64)
FLOAT_TEXT = st.one_of(
    st.sampled_from(SPECIAL_TEXTS),
    FLOATS.map(repr),
    FLOATS.map(lambda v: f"{v:.17g}"),
    FLOATS.map(lambda v: f"{v:e}"),
    FLOATS.map(lambda v: f"{v:E}"),
    st.integers(-(10**18), 10**18).map(str),
)
FINITE_TEXT = FLOAT_TEXT.filter(lambda t: math.isfinite(float(t)))  # `time (s)` must be a finite number
BASE_FILE = fact_csv_bytes(make_fact_session(rows=ROWS, episodes=1))
FLOAT_COLUMNS = [1, *range(FIRST_NUMERIC, NUM_COLUMNS)]
# Columns 1 and 8-27 are SQLite REAL columns, 28-147 float64 blobs: draw from both often.
COLUMN = st.one_of(st.sampled_from([1, 8, 9, 10, 27]), st.sampled_from(FLOAT_COLUMNS))


@st.composite
def cells(draw) -> dict[tuple[int, int], str]:
    chosen = draw(st.dictionaries(st.tuples(st.integers(0, ROWS - 1), COLUMN), st.none(), max_size=40))
    return {(r, c): draw(FINITE_TEXT if c == 1 else FLOAT_TEXT) for r, c in chosen}


def file_with(texts: dict[tuple[int, int], str]) -> bytes:
    data = BASE_FILE
    for (row, column), text in texts.items():
        data = with_cell(data, row + 2, column, text.encode())  # line 1 is the header
    return data


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    folder = tmp_path_factory.mktemp("round_trip")
    store = open_store(folder / "study.db")
    yield store, folder
    store.close()


def same_float(got: float, want: float) -> bool:
    if math.isnan(want):
        return math.isnan(got)
    return got == want and math.copysign(1, got) == math.copysign(1, want)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(texts=cells(), ending=st.sampled_from([b"\r\n", b"\n"]), final_newline=st.booleans())
def test_every_float_text_survives_import_and_export(study, texts, ending, final_newline):
    store, folder = study
    data = file_with(texts).replace(b"\r\n", ending)
    data = data if final_newline else data.removesuffix(ending)
    source = folder / "p1_2022-07-25.csv"
    source.write_bytes(data)
    session_id = import_fact_file(store, source, allow_duplicate=True)  # hypothesis may replay an example

    assert export_fact_file(store, session_id, folder / "back.csv").read_bytes() == data
    loaded = load_fact_session(store, session_id)  # the values too, signed zeros included
    for (row, column), text in texts.items():
        value = loaded.time[row] if column == 1 else loaded.numeric[row, column - FIRST_NUMERIC]
        assert same_float(float(value), float(text)), (row, column, text, value)


def test_signed_zeros_of_a_real_recording_come_back(study):
    # Real files hold -0.0 in the control inputs when the joystick rests just left of centre.
    store, folder = study
    session = make_fact_session("p7_2022-08-03", rows=400, episodes=2)
    session.numeric[::3, 0] = -0.0  # base (linear)
    session.numeric[1::4, 1] = -0.0  # base (angular)
    session.numeric[2::5, 39] = -0.0  # a keypoint (blob column)
    data = fact_csv_bytes(session)
    source = folder / "p7_2022-08-03.csv"
    source.write_bytes(data)
    session_id = import_fact_file(store, source)
    out = export_fact_file(store, session_id, folder / "p7_back.csv")
    assert out.read_bytes() == data and data.count(b",-0.0,") >= 200
    loaded = load_fact_session(store, session_id)
    assert np.signbit(loaded.numeric[::3, 0]).all() and np.signbit(loaded.numeric[1::4, 1]).all()
    # The REAL column holds the number (0.0 == -0.0) for SQL readers; the sign is kept beside it.
    stored = store.db.execute(
        "SELECT base_linear FROM frames WHERE session_id = ? AND step = 0", [session_id]
    )
    assert stored.fetchone()[0] == 0.0


@pytest.mark.parametrize("ending", [b"\r\n", b"\n"])
def test_a_file_without_a_final_line_ending_comes_back_without_one(study, ending):
    store, folder = study
    data = fact_csv_bytes(make_fact_session("p8_2022-08-04", rows=30, episodes=1)).replace(b"\r\n", ending)
    source = folder / "p8_2022-08-04.csv"
    source.write_bytes(data.removesuffix(ending))
    session_id = import_fact_file(store, source)
    assert export_fact_file(store, session_id, folder / "p8_back.csv").read_bytes() == source.read_bytes()
