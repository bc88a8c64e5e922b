"""One study database and one name for it: every command (serve, demo, import, export, db info,
train --from-db, shadow, personalise) reads `--db`, else HANDOVER_DATABASE, else data/handover.db."""

from __future__ import annotations

import pytest

from policy.fact_csv import fact_csv_bytes
from server.cli import build_parser, main
from server.cli.records import database_arg
from server.cli.serve import _settings_from
from server.settings import SettingsError, database_path, load_settings
from tests.conftest import make_fact_session


@pytest.fixture(autouse=True)
def clean_environment(monkeypatch, tmp_path):
    monkeypatch.delenv("HANDOVER_DATABASE", raising=False)
    monkeypatch.delenv("HANDOVER_DB", raising=False)
    monkeypatch.chdir(tmp_path)


def server_database(command: str) -> str:
    args = build_parser().parse_args([command, "--no-scene"] + (["--no-open"] if command == "demo" else []))
    return str(_settings_from(args).database)


def test_the_demo_and_the_server_use_the_database_the_other_commands_read():
    assert server_database("demo") == server_database("serve") == str(database_path()) == "data/handover.db"


def test_one_variable_moves_every_command(monkeypatch, tmp_path):
    monkeypatch.setenv("HANDOVER_DATABASE", str(tmp_path / "elsewhere.db"))
    assert server_database("demo") == server_database("serve") == str(tmp_path / "elsewhere.db")
    for command in ("import", "export", "db info", "train", "shadow", "personalise"):
        assert database_arg(command, None) == tmp_path / "elsewhere.db"
    assert database_arg("export", "given.db").name == "given.db"  # --db wins


def test_the_old_variable_is_refused_not_ignored(monkeypatch):
    monkeypatch.setenv("HANDOVER_DB", "old.db")
    with pytest.raises(SettingsError, match="HANDOVER_DB is no longer read.*HANDOVER_DATABASE"):
        load_settings()
    with pytest.raises(SettingsError, match="HANDOVER_DB is no longer read"):
        database_path("given.db")
    with pytest.raises(SystemExit, match="handover-console shadow: error: HANDOVER_DB is no longer read"):
        database_arg("shadow", None)
    with pytest.raises(SystemExit, match="handover-console demo: error: HANDOVER_DB is no longer read"):
        server_database("demo")


def test_import_export_and_info_find_the_same_sessions_by_the_variable(monkeypatch, tmp_path, capsys):
    source = tmp_path / "p1_2022-07-25.csv"
    source.write_bytes(fact_csv_bytes(make_fact_session(rows=60, episodes=1)))
    assert main(["import", str(source)]) == 0  # the README's commands, no --db
    assert (tmp_path / "data" / "handover.db").is_file()
    assert main(["export", "1", "--out", "back.csv"]) == 0
    assert (tmp_path / "back.csv").read_bytes() == source.read_bytes()

    monkeypatch.setenv("HANDOVER_DATABASE", str(tmp_path / "study2.db"))
    assert main(["import", str(source)]) == 0  # another database: not a duplicate there
    assert main(["db", "info"]) == 0
    out = capsys.readouterr().out
    assert f"database: {tmp_path / 'study2.db'}" in out and "imported" in out
