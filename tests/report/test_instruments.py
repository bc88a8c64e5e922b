"""Questionnaire instrument files: the shipped ones load; a broken one is refused in one line naming the file."""

import json

import pytest

from server.instruments import InstrumentError, instruments, load_instrument_file


def test_shipped_instruments():
    known = instruments()
    assert set(known) == {"self_efficacy", "perception", "collaboration", "autonomy_belief"}
    reversed_items = {i.id for inst in known.values() for s in inst.scales for i in s.items if i.reverse}
    assert reversed_items == {"li3", "sa3", "fl3", "tr2"}
    assert all(
        len(s.anchors) in (2, s.points) or all(i.left for i in s.items)
        for inst in known.values()
        for s in inst.scales
    )


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda d: d.update(when="later"), "'when' must be one of"),
        (lambda d: d["scales"][0].update(points=1), "'points' must be 2..11"),
        (
            lambda d: (
                d["scales"][0]["items"].append({"id": "x1", "text": "a"})
                or d["scales"][0]["items"].append({"id": "x1", "text": "b"})
            ),
            "item id missing or repeated",
        ),
        (lambda d: d["scales"][0]["items"].append({"id": "x2", "left": "only left"}), "needs 'text' or both"),
        (lambda d: d["scales"][0].update(anchors=["a", "b", "c"]), "'anchors' needs 2 or 7 labels"),
    ],
)
def test_a_broken_file_is_refused_in_one_line(tmp_path, change, message):
    data = instruments()["self_efficacy"].as_dict()
    change(data)
    path = tmp_path / "broken.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InstrumentError, match=message) as error:
        load_instrument_file(path)
    assert str(path) in str(error.value) and "\n" not in str(error.value)


def test_not_json_is_refused(tmp_path):
    path = tmp_path / "x.json"
    path.write_text("{not json")
    with pytest.raises(InstrumentError, match="not a readable JSON instrument"):
        load_instrument_file(path)
