"""`import`, `export` and `db info` with bad files, bad paths and bad databases: one-line errors, no harm.

Real FACT files, real SQLite files and the real command line (`server.cli.main`, and a subprocess for
what a user sees on the terminal). Each case was measured on the code before the fix (CHANGELOG).
"""

from __future__ import annotations

import sqlite3
import subprocess
import sys

import pytest

from policy.fact_csv import FactFormatError, fact_csv_bytes
from server.cli import main
from server.fact_io import DuplicateImport, import_fact_file
from server.store import open_store
from tests.conftest import make_fact_session, with_cell


@pytest.fixture
def good(tmp_path):
    path = tmp_path / "p1_2022-07-25.csv"
    path.write_bytes(fact_csv_bytes(make_fact_session(rows=120, episodes=2)))
    return path


@pytest.fixture(autouse=True)
def no_database_variable(monkeypatch):
    monkeypatch.delenv("HANDOVER_DATABASE", raising=False)
    monkeypatch.delenv("HANDOVER_DB", raising=False)


def run(*argv: str) -> None:
    assert main(list(argv)) == 0


def fails(*argv: str) -> str:
    """`handover-console ARGV` fails with a one-line message (SystemExit) and no traceback."""
    with pytest.raises(SystemExit) as exit_:
        main(list(argv))
    message = str(exit_.value.code)
    assert "\n" not in message and message.startswith("handover-console ")
    return message


def counts(db) -> dict[str, int]:
    store = open_store(db)
    try:
        return store.counts()
    finally:
        store.close()


# ---------------------------------------------------------------- import


def test_the_same_file_twice_is_refused_unless_asked_for(tmp_path, good, capsys):
    db = str(tmp_path / "study.db")
    run("import", str(good), "--db", db)
    copy = tmp_path / "p1_copy.csv"  # same bytes under another name: still the same recording
    copy.write_bytes(good.read_bytes())
    message = fails("import", str(copy), "--db", db)
    assert "1 of 1 files not imported" in message
    out = capsys.readouterr().out
    assert f"not imported: {copy}: already imported as session 1" in out and "--allow-duplicate" in out
    assert counts(db)["sessions"] == 1 and counts(db)["frames"] == 120

    run("import", str(good), "--db", db, "--allow-duplicate")
    assert "as session 2 (120 rows)" in capsys.readouterr().out
    assert counts(db)["frames"] == 240


def test_a_duplicate_is_refused_by_the_library_too(tmp_path, good):
    store = open_store(tmp_path / "study.db")
    import_fact_file(store, good)
    with pytest.raises(DuplicateImport, match="already imported as session 1"):
        import_fact_file(store, good, participant_code="P2")
    assert store.counts()["participants"] == 1  # the refused import created nobody


@pytest.mark.parametrize(
    "mutate, expected",
    [
        (lambda d: d.split(b"\r\n", 1)[0] + b"\r\n", "line 2: no data rows (the file has only a header)"),
        (
            lambda d: with_cell(d, 6, 1, b"nan"),
            "line 6, column 'time (s)': time 'nan' is not a finite number",
        ),
        (lambda d: with_cell(d, 9, 1, b"-inf"), "line 9, column 'time (s)': time '-inf' is not a finite"),
        (lambda d: with_cell(d, 4, 1, b"N/A"), "line 4, column 'time (s)': time 'N/A' is not a finite"),
        (
            lambda d: with_cell(d, 7, 60, b"1" * (20 << 20)),
            "line 7, column 'left_eye_outer (x)': a 20,971,520",
        ),
        (lambda d: with_cell(d, 5, 60, b"x" * 300_000), "line 5, column 'left_eye_outer (x)': 'xxxx"),
        (lambda d: with_cell(d, 8, 9, b" 0.5"), "line 8, column 'base (angular)': ' 0.5' is not a number"),
        (lambda d: with_cell(d, 3, 20, b"1_000"), "line 3, column 'gripper (qw)': '1_000' is not a number"),
        (lambda d: with_cell(d, 10, 0, b"99999999999999999999"), "line 10, column 'episode': episode '9999"),
    ],
    ids=[
        "header-only",
        "nan-time",
        "inf-time",
        "missing-time",
        "20MB-cell",
        "300kB-cell",
        "blank",
        "underscore",
        "huge-episode",
    ],
)
def test_bad_files_are_refused_with_file_line_and_column(tmp_path, good, capsys, mutate, expected):
    db = tmp_path / "study.db"
    bad = tmp_path / "p3_bad.csv"
    bad.write_bytes(mutate(good.read_bytes()))
    fails("import", str(bad), "--db", str(db))
    out = capsys.readouterr().out.splitlines()
    assert (
        out[1].startswith(f"not imported: {bad}, {expected}") and len(out[1]) < 300
    )  # a huge cell is not echoed
    assert out[2] == f"removed the empty study database {db}" and not db.exists()
    run("import", str(good), "--db", str(db))  # into an existing database: the refused file left nothing
    fails("import", str(bad), "--db", str(db))
    assert counts(db)["sessions"] == counts(db)["participants"] == 1 and db.exists()


def test_the_library_names_an_empty_file_too(tmp_path, good):
    header_only = tmp_path / "p9.csv"
    header_only.write_bytes(good.read_bytes().split(b"\r\n", 1)[0] + b"\r\n")
    with pytest.raises(FactFormatError, match="no data rows"):
        import_fact_file(open_store(tmp_path / "study.db"), header_only)


# ---------------------------------------------------------------- export


@pytest.fixture
def imported(tmp_path, good):
    db = str(tmp_path / "study.db")
    run("import", str(good), "--db", db)
    return db


@pytest.mark.parametrize(
    "out, expected",
    [
        (
            "{tmp}/nonexistent/dir/x.csv",
            "{tmp}/nonexistent/dir/x.csv: cannot write there, {tmp}/nonexistent/dir does not exist",
        ),
        ("{tmp}", "{tmp}: is a directory (name the file to write)"),
        ("{tmp}/p1_2022-07-25.csv/x.csv", "{tmp}/p1_2022-07-25.csv is not a directory"),
        ("/proc/version/x.csv", "/proc/version/x.csv: cannot write there, /proc/version is not a directory"),
    ],
    ids=["missing-directory", "a-directory", "under-a-file", "under-proc"],
)
def test_export_to_a_path_that_cannot_be_written_is_one_line(tmp_path, imported, out, expected):
    before = sorted(tmp_path.rglob("*"))
    message = fails("export", "1", "--db", imported, "--out", out.format(tmp=tmp_path))
    assert message == f"handover-console export: error: {expected.format(tmp=tmp_path)}" or (
        expected.format(tmp=tmp_path) in message
    )
    assert sorted(tmp_path.rglob("*")) == before  # no file, no directory made


def test_a_bad_corrections_path_leaves_no_fact_file(tmp_path, imported):
    out = tmp_path / "export.csv"
    message = fails(
        "export", "1", "--db", imported, "--out", str(out), "--corrections", str(tmp_path / "no" / "c.csv")
    )
    assert f"{tmp_path / 'no' / 'c.csv'}: cannot write there" in message
    same = fails("export", "1", "--db", imported, "--out", str(out), "--corrections", str(out))
    assert "must be different files" in same
    assert not out.exists() and not list(tmp_path.glob(".*.part"))


def test_a_failure_while_writing_leaves_neither_file(tmp_path, imported, monkeypatch):
    import server.corrections as corrections

    def full_disk(*_args):
        raise OSError(28, "No space left on device", "export.corrections.csv")

    monkeypatch.setattr(corrections, "write_corrections", full_disk)
    message = fails("export", "1", "--db", imported, "--out", str(tmp_path / "export.csv"))
    assert message == "handover-console export: error: export.corrections.csv: No space left on device"
    assert not list(tmp_path.glob("export*")) and not list(tmp_path.glob(".*.part"))


def test_export_keeps_an_existing_file_until_the_new_one_is_complete(tmp_path, imported, good):
    out = tmp_path / "export.csv"
    out.write_text("an older export")
    run("export", "1", "--db", imported, "--out", str(out))
    assert out.read_bytes() == good.read_bytes() and (tmp_path / "export.corrections.csv").is_file()
    assert oct(out.stat().st_mode & 0o777) != oct(0o600)  # ordinary permissions, not a temp file's


# ---------------------------------------------------------------- read-only commands never create a database


def test_export_and_db_info_do_not_create_a_missing_database(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    missing = tmp_path / "missing.db"
    message = fails("export", "1", "--db", str(missing), "--out", str(tmp_path / "x.csv"))
    assert message == (
        f"handover-console export: error: no study database at {missing} (give --db FILE or set HANDOVER_DATABASE)"
    )
    assert "no study database at data/handover.db" in fails("db", "info")
    assert "no study database at" in fails("db", "info", "--db", str(missing))
    assert list(tmp_path.iterdir()) == []


def test_another_programs_database_is_left_untouched(tmp_path):
    other = tmp_path / "other.db"
    with sqlite3.connect(other) as conn:
        conn.execute("CREATE TABLE readings (value REAL)")
    conn.close()
    empty = tmp_path / "empty.db"
    empty.touch()
    for db in (other, empty):
        before = (db.read_bytes(), db.stat().st_mode)
        assert fails("db", "info", "--db", str(db)) == (
            f"handover-console db info: error: {db}: not a study database (no handover-console schema in it)"
        )
        assert "not a study database" in fails(
            "export", "1", "--db", str(db), "--out", str(tmp_path / "x.csv")
        )
        assert (db.read_bytes(), db.stat().st_mode) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty.db", "other.db"]


def test_a_file_that_is_not_a_database_is_named(tmp_path, good):
    message = fails("db", "info", "--db", str(good))
    assert (
        message
        == f"handover-console db info: error: {good}: not a usable study database (file is not a database)"
    )
    assert "is a directory" in fails("import", str(good), "--db", str(tmp_path))


# ---------------------------------------------------------------- what a user sees on the terminal


def test_the_terminal_shows_one_line_per_problem_and_no_traceback(tmp_path, good):
    header_only = tmp_path / "p9_header.csv"
    header_only.write_bytes(good.read_bytes().split(b"\r\n", 1)[0] + b"\r\n")
    nan_time = tmp_path / "p3_nan.csv"
    nan_time.write_bytes(with_cell(good.read_bytes(), 6, 1, b"nan"))
    db = tmp_path / "study.db"
    cli = [sys.executable, "-m", "server.cli"]
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    result = subprocess.run(
        [*cli, "import", str(good), str(good), str(header_only), str(nan_time), "--db", str(db)],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert result.returncode == 1
    assert result.stderr == "handover-console import: error: 3 of 4 files not imported\n"
    assert result.stdout.splitlines() == [
        f"created the study database {db}",
        f"imported {good} as session 1 (120 rows)",
        f"not imported: {good}: already imported as session 1 (p1_2022-07-25, same content, sha256 "
        + result.stdout.split("sha256 ")[1].split(")")[0]
        + "); --allow-duplicate imports it again",
        f"not imported: {header_only}, line 2: no data rows (the file has only a header)",
        f"not imported: {nan_time}, line 6, column 'time (s)': time 'nan' is not a finite number",
    ]
    result = subprocess.run(
        [
            *cli,
            "export",
            "1",
            "--db",
            str(db),
            "--out",
            str(tmp_path / "x.csv"),
            "--corrections",
            "/proc/version/c.csv",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert result.stderr.count("\n") == 1 and not (tmp_path / "x.csv").exists()
