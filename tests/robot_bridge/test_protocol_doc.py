"""docs/PROTOCOL.md stays honest: every message, field, key and enum value is there; examples parse."""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import pytest
from pydantic import BaseModel

from robot_bridge import protocol as p

DOC = (Path(__file__).resolve().parents[2] / "docs" / "PROTOCOL.md").read_text()


def _sections() -> dict[str, str]:
    """`### \\`Name\\`` heading -> its text up to the next heading."""
    parts = re.split(r"^(#{2,3} .*)$", DOC, flags=re.M)
    out = {}
    for heading, body in zip(parts[1::2], parts[2::2]):
        match = re.fullmatch(r"### `(\w+)`", heading.strip())
        if match:
            out[match.group(1)] = body
    return out


SECTIONS = _sections()


def test_protocol_package_lists_every_message_class():
    defined = {
        name
        for name, obj in vars(p).items()
        if inspect.isclass(obj)
        and obj.__module__.startswith(f"{p.__name__}.")  # defined in the protocol package
        and (
            issubclass(obj, p.JsonMessage) and obj is not p.JsonMessage or obj in (p.PoseFrame, p.CameraFrame)
        )
    }
    assert defined == {cls.__name__ for cls in p.MESSAGE_CLASSES}


@pytest.mark.parametrize("cls", p.MESSAGE_CLASSES, ids=lambda c: c.__name__)
def test_every_message_has_a_section(cls):
    assert cls.__name__ in SECTIONS, f"docs/PROTOCOL.md has no '### `{cls.__name__}`' section"


@pytest.mark.parametrize(
    "cls", [c for c in p.MESSAGE_CLASSES if issubclass(c, BaseModel)], ids=lambda c: c.__name__
)
def test_every_field_is_described_in_its_section(cls):
    section = SECTIONS.get(cls.__name__, "")
    missing = [name for name in cls.model_fields if f"`{name}`" not in section]
    assert not missing, f"{cls.__name__} fields not in docs/PROTOCOL.md: {missing}"
    type_value = cls.model_fields["type"].default
    assert f'"{type_value}"' in section


def test_every_key_function_is_in_the_key_table():
    key_functions = [
        name
        for name, obj in vars(p).items()
        if callable(obj) and name.endswith("_key") and name != "robot_id_from_key"
    ]
    assert len(key_functions) >= 10
    missing = [name for name in key_functions if f"`{name}`" not in DOC]
    assert not missing, missing
    assert p.pose_key("<robot>") in DOC and p.controller_alive_key("<robot>", "<server>") in DOC


@pytest.mark.parametrize("enum", [p.RefusalReason, p.EventKind, p.HoldReason], ids=lambda e: e.__name__)
def test_every_enum_value_is_explained(enum):
    missing = [member.value for member in enum if f"`{member.value}`" not in DOC]
    assert not missing, f"{enum.__name__} values not in docs/PROTOCOL.md: {missing}"


def test_every_json_example_parses_as_the_message_of_its_section():
    checked = 0
    for name, section in SECTIONS.items():
        for block in re.findall(r"```json\n(.*?)```", section, flags=re.S):
            cls = getattr(p, name)
            if cls in (p.PrimitiveCommand, p.ControlCommand, p.Heartbeat):
                message = p.parse_server_message(block)
            elif cls is p.BridgeCounters:
                message = p.BridgeCounters.model_validate_json(block)
            else:
                message = p.parse_robot_message(block)
            assert type(message) is cls, f"example under {name} is a {type(message).__name__}"
            checked += 1
    assert checked >= 8


def test_pose_layout_in_the_doc_matches_the_code():
    assert f"`{p.POSE_HEADER.format}`" in DOC
    assert (
        f"{p.POSE_FRAME_SIZES[1]} bytes (float32)" in DOC and f"{p.POSE_FRAME_SIZES[2]} bytes (float64" in DOC
    )
    assert f"is `{p.PROTOCOL_VERSION}`" in DOC
