"""The live episode rule (server/live_episodes.py) and login names (server/people.py), without a robot."""

from __future__ import annotations

from policy.fact_schema import ArmStatus, BaseStatus, Otp, Status
from server.live_episodes import EpisodeTracker
from server.people import PersonBook, clean_person
from tests.server.live_fakes import state

IDLE = dict(status=Status.ROTATE_TO_PARTICIPANT)
DRIVE = dict(status=Status.TO_PARTICIPANT, base=BaseStatus.TO_PARTICIPANT)
HELD = dict(status=Status.TO_PARTICIPANT, held=True)
AT_PARTICIPANT = dict(status=Status.TO_PARTICIPANT)
REACH = dict(status=Status.PARTICIPANT_HANDOVER, arm=ArmStatus.REACHING)
TUCK = dict(status=Status.PARTICIPANT_HANDOVER, arm=ArmStatus.TUCKING)
BACK = dict(status=Status.TO_OPERATOR, base=BaseStatus.TO_OPERATOR)
BACK_REVERSED = dict(status=Status.TO_OPERATOR, base=BaseStatus.TO_PARTICIPANT)  # the return drive reversed
APPROACH_REVERSED = dict(status=Status.TO_PARTICIPANT, base=BaseStatus.TO_OPERATOR)


def run(*phases: tuple[dict, int], otp: Otp = Otp.MIDDLE) -> tuple[list[int], list]:
    """Feeds each phase for n rows; returns the started episode numbers and the finished summaries."""
    tracker, started, finished, t = EpisodeTracker(), [], [], 0.0
    for fields, rows in phases:
        s = state(**fields).model_copy(update={"otp": otp if fields is REACH else Otp.MIDDLE})
        for _ in range(rows):
            begun, ended = tracker.observe(round(t, 1), s)
            started += [] if begun is None else [begun]
            finished += [] if ended is None else [ended]
            t += 0.1
    finished.append(tracker.finish())
    return started, finished


CYCLE = [(DRIVE, 5), (AT_PARTICIPANT, 2), (REACH, 4), (TUCK, 3), (BACK, 5), (IDLE, 3)]


def test_holds_and_resumes_inside_the_approach_stay_in_one_episode():
    held_twice = [(IDLE, 2), (DRIVE, 3), (HELD, 4), (DRIVE, 2), (HELD, 2), (DRIVE, 2), *CYCLE[1:]]
    started, finished = run(*held_twice, *CYCLE, otp=Otp.LEFT)
    assert started == [0, 1]
    assert [f.number for f in finished] == [0, 1] and [f.otp for f in finished] == ["LEFT", "LEFT"]


def test_a_reversed_return_drive_is_no_new_episode():
    started, _ = run((IDLE, 1), *CYCLE[:5], (BACK_REVERSED, 3), (BACK, 4), (IDLE, 2))
    assert started == [0]


def test_an_approach_reversed_back_to_storage_is_an_aborted_episode_without_otp():
    aborted = [(DRIVE, 4), (APPROACH_REVERSED, 4), (IDLE, 3)]
    started, finished = run((IDLE, 1), *aborted, *CYCLE, otp=Otp.RIGHT)
    assert started == [0, 1]
    assert [(f.number, f.otp) for f in finished] == [(0, None), (1, "RIGHT")]


def test_an_approach_partly_reversed_then_resumed_stays_one_episode():
    started, _ = run((IDLE, 1), (DRIVE, 3), (APPROACH_REVERSED, 2), (HELD, 2), (DRIVE, 4), *CYCLE[1:])
    assert started == [0]


def test_login_names_are_cleaned_and_stamped_on_events():
    assert clean_person("Ada%20Lovelace") == "Ada Lovelace"
    assert clean_person("  J\u00f6rg \n\t M\u00fcller  ") == "J\u00f6rg M\u00fcller"
    assert clean_person("x" * 100) == "x" * 64 and clean_person("") is None and clean_person("%0A") is None
    book = PersonBook()
    book.note("tab1", "Ada")
    book.note("tab2", None)  # a script without a name: nothing remembered
    assert book.names("tab1", "tab2", None) == {"tab1": "Ada"}
    assert book.stamp({"holder": "tab1", "taken_from": "tab2"}) == {
        "holder": "tab1",
        "taken_from": "tab2",
        "person": "Ada",
        "taken_from_person": None,
    }
    assert book.stamp({"holder": None, "released_by": "tab1"})["person"] == "Ada"
    assert book.stamp({"running_primitive": "REACH"}) == {"running_primitive": "REACH"}  # no actor, no person
