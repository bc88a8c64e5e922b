"""Episodes, labels, people and modes as they happened (issue 12 section 5), end to end: a real server process,
a sim bridge process, Zenoh on loopback, the study record in a SQLite file, the exports read back."""

# ruff: noqa: F811 (pytest fixtures imported from test_server_live are taken as parameters of the same name)

from __future__ import annotations

import csv
import io
import json
import time

import pytest

from tests.integration.bridge_rig import wait_until
from tests.integration.server_rig import SimBridge, robot_state

# The live tests' module fixtures (a server process per module, a WebSocket per test); tests take them by name.
from tests.integration.test_server_live import db_rows, server, ws  # noqa: F401

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def named(server, person: str, role: str = "operator", client: str = "tab1") -> dict:
    return {**server.headers(role, client), "X-Person": person}


class Driver:
    """Operator actions on one robot, as one named person in one tab."""

    def __init__(self, server, ws, robot_id: str, person: str = "Ada Lovelace"):
        self.server, self.ws, self.robot_id = server, ws, robot_id
        self.headers = named(server, person)
        self.mark = 0  # states before this index of the collected messages are past

    def post(self, path: str, body: dict | None = None):
        r = self.server.http.post(path, json=body or {}, headers=self.headers)
        assert r.status_code in (200, 201), r.text
        return r.json()

    def primitive(self, name: str, otp: str | None = None) -> None:
        self.post(f"/api/robots/{self.robot_id}/primitive", {"primitive": name, "otp": otp})
        self.state(lambda s: s["primitive"] == name, f"{name} running")

    def control(self, name: str) -> None:
        self.post(f"/api/robots/{self.robot_id}/control", {"control": name})

    def state(self, predicate, what: str, timeout: float = 60.0) -> dict:
        """The first state after the last one waited for that matches (the robot's story in order).
        The deadline is generous: the sim's return leg alone takes ~14 s at 2x, more on a loaded CPU."""
        match, start = robot_state(self.robot_id, predicate), self.mark

        def find():
            items = self.ws.messages.snapshot()
            return next(((i, m) for i, m in enumerate(items[start:], start) if match(m)), None)

        index, message = wait_until(find, timeout, what)
        self.mark = index + 1
        return message["state"]

    def idle(self, status: str) -> None:
        self.state(lambda s: s["primitive"] is None and s["status"] == status, f"the robot idle in {status}")

    def hold_and_resume(self, primitive: str) -> None:
        self.state(
            lambda s: s["primitive"] == primitive and 0.1 < s["progress"] < 0.6, f"{primitive} under way"
        )
        self.control("HOLD")
        self.state(lambda s: s["held"], f"{primitive} held")
        self.control("RESUME")
        self.state(lambda s: s["primitive"] == primitive and not s["held"], f"{primitive} resumed")


def test_hold_resume_reverse_stay_in_their_episode_with_the_otp_type_people_and_modes(server, ws):
    robot_id = "episodes-robot"
    bridge = SimBridge(robot_id, server.zenoh_endpoint, 3.0)
    try:
        server.wait_robot(robot_id)
        op = Driver(server, ws, robot_id)
        sid = op.post(
            "/api/sessions", {"participant_code": "P-ep", "condition": "assist", "robot_id": robot_id}
        )["id"]
        op.post(f"/api/robots/{robot_id}/lease", {"take_over": True})
        r = server.http.put(f"/api/robots/{robot_id}/mode", json={"mode": "teleop"}, headers=op.headers)
        assert r.status_code == 200, r.text
        # Episode 0: the approach held and resumed twice, the reach held and resumed, reach to LEFT, full cycle.
        op.primitive("APPROACH", "MIDDLE")
        op.hold_and_resume("APPROACH")
        op.hold_and_resume("APPROACH")
        op.idle("TO PARTICIPANT")
        op.primitive("REACH", "LEFT")
        op.hold_and_resume("REACH")
        op.state(lambda s: s["primitive"] is None and s["gripper"][1] > 0.3, "the arm at the LEFT OTP")
        op.primitive("RETRACT")
        op.hold_and_resume("RETRACT")
        op.idle("ROTATE TO PARTICIPANT")  # the sim's experimenter runs the storage exchange by itself
        # Episode 1, in assist mode: the approach is reversed back to the storage desk - aborted, no reach.
        r = server.http.put(f"/api/robots/{robot_id}/mode", json={"mode": "assist"}, headers=op.headers)
        assert r.status_code == 200, r.text
        switched = (
            time.time()
        )  # let a few 0.1 s rows of episode 0 pass in assist (the policy proposes meanwhile)
        ws.wait(
            lambda m: (
                m["type"] == "proposal"
                and m["proposal"]["robot_id"] == robot_id
                and m["proposal"]["mode"] == "assist"
                and m["_received"] > switched + 0.3
            ),
            what="assist proposals",
        )
        op.primitive("APPROACH", "RIGHT")
        op.state(lambda s: s["primitive"] == "APPROACH" and 0.2 < s["progress"] < 0.7, "approach under way")
        op.control("REVERSE")
        op.idle("ROTATE TO PARTICIPANT")
        r = server.http.post(
            f"/api/robots/{robot_id}/estop", headers=named(server, "Alan Turing", client="tab2")
        )
        assert r.status_code == 200, r.text
        # The observer labels both episodes under their own name.
        for number, kind in ((0, "ROBOT TO HUMAN"), (1, "HUMAN TO ROBOT")):
            r = server.http.post(
                f"/api/sessions/{sid}/episodes/{number}/annotations",
                json={"handover_type": kind, "quality": "GOOD"},
                headers=named(server, "Grace Hopper", "observer", "obs-tab"),
            )
            assert r.status_code == 201, r.text
            assert r.json()["person"] == "Grace Hopper"
        op.post(f"/api/sessions/{sid}/end")
    finally:
        bridge.stop()

    episodes = db_rows(
        server,
        "SELECT number, handover_type, otp, mode, modes FROM episodes WHERE session_id = ? ORDER BY number",
        [sid],
    )
    # The switch to assist came while episode 0 waited at the storage desk (FACT: its last phase).
    assert episodes == [
        (0, "ROBOT TO HUMAN", "LEFT", "teleop", "teleop+assist"),
        (1, "HUMAN TO ROBOT", None, "assist", "assist"),
    ], episodes
    assert {
        n for (n,) in db_rows(server, "SELECT DISTINCT episode FROM frames WHERE session_id = ?", [sid])
    } == {0, 1}
    condition = db_rows(server, "SELECT condition FROM sessions WHERE id = ?", [sid])[0][0]
    assert condition == "assist"  # the planned condition is kept; the modes in force are recorded per row
    decisions = db_rows(
        server, "SELECT action, mode, person, actor FROM decisions WHERE session_id = ? ORDER BY id", [sid]
    )
    assert [d[0] for d in decisions].count("hold") == 4 and decisions[-2][:2] == ("reverse", "assist")
    assert decisions[-1] == ("estop", "assist", "Alan Turing", "tab2")
    operator = [
        d for d in decisions[:-1] if d[3] != "server"
    ]  # the server expires unanswered assist proposals
    assert {(m, p, a) for _, m, p, a in operator} == {
        ("teleop", "Ada Lovelace", "tab1"),
        ("assist", "Ada Lovelace", "tab1"),
    }
    estop = [
        json.loads(d)
        for (d,) in db_rows(
            server, "SELECT details FROM events WHERE session_id = ? AND kind = 'estop'", [sid]
        )
    ]
    assert [e["person"] for e in estop] == ["Alan Turing"]
    lease = [
        json.loads(d)
        for (d,) in db_rows(
            server, "SELECT details FROM events WHERE session_id = ? AND kind = 'lease'", [sid]
        )
    ]
    assert lease and all(e["person"] == "Ada Lovelace" for e in lease)
    authors = db_rows(server, "SELECT DISTINCT person FROM annotations WHERE session_id = ?", [sid])
    assert authors == [("Grace Hopper",)]

    text = server.get(f"/api/sessions/{sid}/export/corrections.csv").text
    rows = list(csv.DictReader(io.StringIO(text)))
    assert rows and {(r["person"], r["mode"]) for r in rows if r["action"] == "hold"} == {
        ("Ada Lovelace", "teleop")
    }
    assert [r["episode"] for r in rows if r["action"] == "reverse"] == ["1"]
    fact = list(
        csv.reader(io.StringIO(server.get(f"/api/sessions/{sid}/export/fact.csv").text), quotechar="|")
    )
    assert len(fact[1]) == 148 and {row[0] for row in fact[1:]} == {"0", "1"}
