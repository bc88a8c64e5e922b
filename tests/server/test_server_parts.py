"""Settings, tokens, the study-record writer and the WebSocket hub, each on its own."""

from __future__ import annotations

import asyncio
import json
import sqlite3

import pytest

from server.api_models import PongMsg, RobotStateMsg, Role
from server.auth import hash_token, login_urls, prepare_tokens
from server.hub import MAX_QUEUED, Hub
from server.recorder import Recorder
from server.settings import Settings, SettingsError, load_settings
from server.store import open_store

# ------------------------------------------------------------ settings


def test_settings_precedence_file_then_environment_then_overrides(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('port = 9000\ngrace_period_s = 1.5\nzenoh_connect = ["tcp/10.0.0.5:7447"]\n')
    env = {"HANDOVER_PORT": "9100", "HANDOVER_ZENOH_LISTEN": '["tcp/127.0.0.1:7448"]'}
    s = load_settings(path, env=env, grace_period_s=0.5)
    assert (s.port, s.grace_period_s, s.zenoh_connect, s.zenoh_listen) == (
        9100,
        0.5,
        ["tcp/10.0.0.5:7447"],
        ["tcp/127.0.0.1:7448"],
    )
    assert s.host == "127.0.0.1"  # loopback unless asked


@pytest.mark.parametrize(
    "text, env, message",
    [
        ("prot = 1\n", {}, "unknown setting(s) prot"),
        ("", {"HANDOVER_ZENOH_CONNECT": "tcp/1.2.3.4:7447"}, "HANDOVER_ZENOH_CONNECT: expected JSON"),
        ('zenoh_connect = ["localhost"]\n', {}, "expected <proto>/<address>"),
        ("max_prediction_age_s = 2\n", {}, "max_prediction_age_s"),
        ("port = \n", {}, "settings file"),
    ],
)
def test_bad_settings_say_what_is_wrong(tmp_path, text, env, message):
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(SettingsError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_settings(path, env=env)


# ------------------------------------------------------------ tokens


def test_tokens_generated_once_stored_hashed_and_rotated(tmp_path):
    store = open_store(tmp_path / "t.db")
    settings = Settings(database=tmp_path / "t.db", observer_token="my-observer-secret")
    first = prepare_tokens(store, settings)
    assert set(first.new_tokens) == set(Role)
    assert first.role_of(first.new_tokens[Role.OPERATOR]) == Role.OPERATOR
    assert first.role_of("my-observer-secret") == Role.OBSERVER and first.role_of("nope") is None
    stored = {h for (h,) in store.db.execute("SELECT token_hash FROM auth_tokens")}
    assert hash_token(first.new_tokens[Role.OPERATOR]) in stored
    assert not any(first.new_tokens[Role.OPERATOR] in h for h in stored)  # never the token itself
    second = prepare_tokens(store, settings)
    assert Role.OPERATOR not in second.new_tokens  # nothing new to print on a later start
    assert second.role_of(first.new_tokens[Role.OPERATOR]) == Role.OPERATOR
    rotated = prepare_tokens(store, settings, rotate=True)
    assert rotated.role_of(first.new_tokens[Role.OPERATOR]) is None
    assert rotated.role_of(rotated.new_tokens[Role.OPERATOR]) == Role.OPERATOR
    urls = login_urls("http://127.0.0.1:8000", rotated.new_tokens)
    assert urls[Role.OBSERVER] == "http://127.0.0.1:8000/observer.html?token=my-observer-secret"


# ------------------------------------------------------------ the writer thread


def test_durable_writes_commit_earlier_telemetry_and_fail_alone(tmp_path):
    db = tmp_path / "r.db"
    recorder = Recorder(db, flush_s=10.0).start()  # telemetry would wait 10 s on its own
    recorder.telemetry("INSERT INTO events (robot_id, created_at, kind) VALUES ('r1', 1, 'telemetry')")
    recorder.telemetry("INSERT INTO no_such_table VALUES (1)")  # a bad statement is logged and dropped

    def bad(store):
        store.conn.execute("INSERT INTO events (robot_id, created_at, kind) VALUES ('r1', 2, 'rolled back')")
        raise ValueError("refused")

    with pytest.raises(ValueError):
        recorder.durable_future(bad).result(5)
    recorder.durable_future(
        lambda s: s.conn.execute(
            "INSERT INTO events (robot_id, created_at, kind) VALUES ('r1', 3, 'durable')"
        )
    ).result(5)
    with sqlite3.connect(db) as conn:  # committed now, without waiting for the telemetry interval
        kinds = [k for (k,) in conn.execute("SELECT kind FROM events ORDER BY created_at")]
    assert kinds == ["telemetry", "durable"] and recorder.dropped == 1
    recorder.close()


def test_telemetry_is_committed_within_the_flush_interval(tmp_path):
    db = tmp_path / "r.db"
    recorder = Recorder(db, flush_s=0.05).start()
    recorder.telemetry("INSERT INTO events (robot_id, created_at, kind) VALUES ('r1', 1, 'x')")

    def count():
        with sqlite3.connect(db) as conn:
            return conn.execute("SELECT count(*) FROM events").fetchone()[0]

    from tests.integration.bridge_rig import wait_until

    wait_until(count, 2, "the batch commit")
    recorder.close()


# ------------------------------------------------------------ the hub


def test_hub_numbers_messages_per_client_and_drops_old_telemetry_first():
    async def scenario():
        hub = Hub()
        client = hub.add("tab1", Role.OPERATOR)
        hub.publish(PongMsg(id=1, client_time=0.0))
        for _ in range(MAX_QUEUED + 10):
            hub.publish(RobotStateMsg.model_construct(type="robot_state", robot_id="r1", state=None))
        first = json.loads(await client.next_text())
        second = json.loads(await client.next_text())
        return first, second, client.dropped

    first, second, dropped = asyncio.run(scenario())
    assert (first["type"], first["seq"], second["seq"]) == (
        "pong",
        1,
        2,
    )  # the pong survived; telemetry was dropped
    assert dropped == 11 and first["server_time"] > 0
