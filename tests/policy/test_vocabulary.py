"""policy/vocabulary.py: the one definition of the primitives, decision points, their tables and the step."""

from __future__ import annotations

import ast
import inspect

from policy import vocabulary
from policy.labels import CLASSIFIERS, TIMING_CLASSIFIERS
from policy.vocabulary import (
    CLASSIFIERS_AT,
    DECISION_FOR_PRIMITIVE,
    NEEDS_OTP,
    PRIMITIVE_FOR_DECISION,
    TIMING_CLASSIFIER,
    Control,
    DecisionAction,
    DecisionPoint,
    Primitive,
)


def test_every_decision_point_has_its_primitive_and_classifiers_as_published():
    assert set(PRIMITIVE_FOR_DECISION) == set(TIMING_CLASSIFIER) == set(CLASSIFIERS_AT) == set(DecisionPoint)
    assert CLASSIFIERS_AT == {
        DecisionPoint.START_EPISODE: ("episode_start", "otp"),
        DecisionPoint.START_TRANSFER: ("transfer_start", "otp"),
        DecisionPoint.TRANSFER_COMPLETE: ("transfer_complete",),
    }
    assert {DECISION_FOR_PRIMITIVE[p]: p for p in DECISION_FOR_PRIMITIVE} == PRIMITIVE_FOR_DECISION
    assert Primitive.STORAGE_EXCHANGE not in DECISION_FOR_PRIMITIVE  # not learned: no decision point
    assert NEEDS_OTP == (Primitive.APPROACH, Primitive.REACH)
    assert TIMING_CLASSIFIERS == tuple(TIMING_CLASSIFIER.values()) and set(CLASSIFIERS) == {
        c for cs in CLASSIFIERS_AT.values() for c in cs
    }


def test_members_equal_their_text_so_tables_answer_a_column_value():
    assert CLASSIFIERS_AT["TRANSFER_COMPLETE"] == ("transfer_complete",)  # e.g. predictions.decision_point
    assert DECISION_FOR_PRIMITIVE.get("REACH") == DecisionPoint.START_TRANSFER  # decisions.executed_primitive
    assert "expire" in {DecisionAction.EXPIRE} and DecisionAction("expire") is DecisionAction.EXPIRE


def test_every_control_the_operator_sends_records_its_own_action():
    assert {DecisionAction.of_control(c) for c in Control} == {
        DecisionAction.HOLD,
        DecisionAction.RESUME,
        DecisionAction.REVERSE,
        DecisionAction.ESTOP,
        DecisionAction.RESET,
    }


def test_the_vocabulary_sits_at_the_bottom_of_the_import_graph():
    tree = ast.parse(inspect.getsource(vocabulary))
    imported = {(n.module or "").split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)} | {
        a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names
    }
    assert imported <= {"__future__", "enum"}
