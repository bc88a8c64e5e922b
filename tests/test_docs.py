"""Docs that cannot drift: every table, FACT column and CLI command is documented."""

from __future__ import annotations

from pathlib import Path

from migrations.m001_study_record import ROBOT_STATE_COLUMNS
from policy.fact_schema import COLUMNS, sql_name
from server.cli import build_parser
from server.store import STUDY_TABLES

ROOT = Path(__file__).resolve().parents[1]


def test_every_table_is_described_in_data_md():
    data = (ROOT / "docs/DATA.md").read_text()
    for table in (*STUDY_TABLES, "auth_tokens"):
        assert f"| `{table}` |" in data, table


def test_every_fact_column_is_mapped_in_data_md():
    data = (ROOT / "docs/DATA.md").read_text()
    for i, column in enumerate(COLUMNS):
        assert f"| {i} | `{column}` |" in data, column


def test_robot_state_columns_are_the_fact_names_made_readable():
    assert tuple(sql_name(c) for c in COLUMNS[8:28]) == ROBOT_STATE_COLUMNS


def test_every_cli_command_is_in_the_readme():
    readme = (ROOT / "README.md").read_text()
    parser = build_parser()
    commands = parser._subparsers._group_actions[0].choices  # argparse keeps no public accessor
    for name in commands:
        assert f"`{name}" in readme, f"README's command table lacks `{name}`"
