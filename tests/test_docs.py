"""Docs that cannot drift: every table, FACT column and CLI command is documented."""

from __future__ import annotations

import re
import tomllib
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


def _subcommand_parsers() -> dict:
    return build_parser()._subparsers._group_actions[0].choices


def _readme_command_rows() -> list[str]:
    readme = (ROOT / "README.md").read_text()
    return re.findall(r"^\| `([a-z][^`]*)` \|", readme, re.M)


def test_readme_command_flags_and_choices_are_the_parsers():
    parsers = _subcommand_parsers()
    for row in _readme_command_rows():
        words = row.replace("\\|", "|").replace("[", " ").replace("]", " ").split()
        name = " ".join(words[:2]) if words[:2] == ["db", "info"] else words[0]
        parser = parsers[words[0]]
        if name == "db info":
            continue
        options = {s: a for a in parser._actions for s in a.option_strings}
        for i, word in enumerate(words):
            if not word.startswith("--"):
                continue
            assert word in options, f"README: `{name} {word}` is not an option of `{name}`"
            choices = options[word].choices
            if choices and i + 1 < len(words) and "|" in words[i + 1]:
                documented = set(words[i + 1].split("|"))
                assert documented == set(choices), (
                    f"README: `{name} {word}` lists {documented}, the parser {set(choices)}"
                )


def _settings_table_rows() -> list[tuple[list[str], list[str]]]:
    api = (ROOT / "docs/API.md").read_text()
    section = api.split("## Settings", 1)[1].split("\n## ", 1)[0]
    rows = []
    for names, default in re.findall(r"^\| ((?:`\w+`(?: / )?)+) \| ([^|]*) \|", section, re.M):
        rows.append((re.findall(r"`(\w+)`", names), re.findall(r"`([^`]*)`", default)))
    return rows


def _as_python(text: str):
    try:
        return tomllib.loads(f"x = {text}")["x"]
    except tomllib.TOMLDecodeError:
        return text


def test_settings_table_defaults_are_the_settings_defaults():
    from server.settings import Settings

    rows = _settings_table_rows()
    assert len(rows) > 20
    for names, defaults in rows:
        if len(defaults) != len(names):
            continue  # a default in words ("generated", "the bundle's")
        for name, text in zip(names, defaults):
            field = Settings.model_fields[name]
            actual = field.default_factory() if field.default_factory else field.default
            actual = getattr(actual, "value", actual)
            if isinstance(actual, Path):  # an absolute default is documented by its folder's name
                actual = actual.name + "/" if actual.is_absolute() else str(actual)
            assert _as_python(text) == actual, f"docs/API.md: `{name}` default `{text}`, the code {actual!r}"


def test_every_toml_example_in_the_docs_is_accepted_by_the_settings(tmp_path):
    from server.settings import load_settings

    blocks = [
        block
        for doc in sorted((ROOT / "docs").glob("*.md"))
        for block in re.findall(r"```toml\n(.*?)```", doc.read_text(), re.S)
    ]
    assert blocks, "docs/API.md shows a settings file"
    for i, block in enumerate(blocks):
        path = tmp_path / f"example{i}.toml"
        path.write_text(block)
        load_settings(path, env={})  # raises SettingsError naming an unknown or invalid key


def test_the_heartbeat_hold_time_in_the_docs_is_the_watchdogs():
    from robot_bridge.protocol import HEARTBEAT_TIMEOUT_S

    for doc in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for said in re.findall(r"holds after ([0-9.]+) s without", doc.read_text()):
            assert float(said) == HEARTBEAT_TIMEOUT_S, f"{doc.name}: 'holds after {said} s without'"


def test_every_environment_variable_in_the_docs_exists():
    from server.settings import ENV_PREFIX, Settings

    known = {ENV_PREFIX + name.upper() for name in Settings.model_fields}
    sources = [
        p.read_text() for d in ("server", "policy", "robot_bridge", "tests") for p in (ROOT / d).rglob("*.py")
    ]
    known |= {v for text in sources for v in re.findall(r"\"(HANDOVER_[A-Z_]+)\"", text)}
    for doc in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for variable in re.findall(r"\b(HANDOVER_[A-Z][A-Z_]*[A-Z])\b", doc.read_text()):
            assert variable in known, f"{doc.name} names {variable}, which nothing reads"
